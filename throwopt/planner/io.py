"""Plans and requests as the CLI's JSON (the ``throwopt plan`` contract)."""

from __future__ import annotations

from typing import Any

from throwopt.planner.request import MalformedRequestError, PlanRequest, request_from_fields
from throwopt.planner.result import Plan

__all__ = ["plan_to_json", "request_from_json"]


def request_from_json(item: Any, index: int | None = None) -> PlanRequest:
    """A request from one JSON object of a batch file (``index``: its place in the file), by
    the request schema (:mod:`throwopt.planner.request`): ``{"azimuth_deg", "elevation_deg",
    "speed_mps", ["start_q_rad"], ["start_dq_rad_s"], ["agility"], ["timeout_ms"],
    ["release_frames"], ["warm_start_ddq_rad_s2"]}``, the warm start as a list of rows.

    Raises:
        RequestError: one line naming the request, the field, the value and the bound.
    """
    what = f"request {index}" if index is not None else ""
    if not isinstance(item, dict):
        where = f"{what}: " if what else ""
        raise MalformedRequestError(f"{where}expected an object, got {type(item).__name__}")
    return request_from_fields(item, what)


def plan_to_json(plan: Plan) -> dict[str, Any]:
    """The ``throwopt plan`` result keys (arrays as lists, URDF joint order)."""
    release = None
    if plan.release is not None:
        release = {
            "t_s": plan.release.t_s,
            "q_rad": plan.release.q_rad,
            "dq_rad_s": plan.release.dq_rad_s,
            "ball_position_m": plan.release.ball_position_m,
            "ball_velocity_mps": plan.release.ball_velocity_mps,
        }
    frames = None
    if plan.frames is not None:
        f = plan.frames
        frames = {
            "period_s": f.period_s,
            "t_s": f.t_s,
            "q_rad": f.q_rad,
            "dq_rad_s": f.dq_rad_s,
            "tau_ff_nm": f.tau_ff_nm,
            "kp_nm_rad": f.kp_nm_rad,
            "kd_nm_s_rad": f.kd_nm_s_rad,
            "release_index": f.release_index,
        }
    return {
        "status": plan.status.value,
        "message": plan.message,
        "solve_time_ms": plan.solve_time_ms,
        "urdf": plan.urdf,
        "ball_frame": plan.ball_frame,
        "joint_names": list(plan.joint_names),
        "t_s": plan.t_s,
        "q_rad": plan.q_rad,
        "dq_rad_s": plan.dq_rad_s,
        "ddq_rad_s2": plan.ddq_rad_s2,
        "tau_nm": plan.tau_nm,
        "release": release,
        "frames": frames,
        "max_speed_mps": plan.max_speed_mps,
        "solver": plan.solver,
        "iterations": plan.iterations,
    }
