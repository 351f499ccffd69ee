"""Plans and requests as the CLI's JSON (the ``throwopt plan`` contract)."""

from __future__ import annotations

from typing import Any

from throwopt.errors import RequestError
from throwopt.net.wire import REQUEST_FIELDS, REQUIRED_REQUEST_FIELDS
from throwopt.planner.result import Plan, PlanRequest

__all__ = ["plan_to_json", "request_from_json"]


def request_from_json(item: Any, index: int | None = None) -> PlanRequest:
    """A request from ``{"azimuth_deg", "elevation_deg", "speed_mps", ["start_q_rad"],
    ["start_dq_rad_s"], ["agility"]}``; :class:`RequestError` names the bad field."""
    where = f"request {index}: " if index is not None else ""
    if not isinstance(item, dict):
        raise RequestError(f"{where}expected an object, got {type(item).__name__}")
    unknown = set(item) - set(REQUEST_FIELDS)
    if unknown:
        raise RequestError(f"{where}unknown field(s) {sorted(unknown)}")
    values: dict[str, Any] = {}
    for name in REQUIRED_REQUEST_FIELDS:
        if name not in item:
            raise RequestError(f"{where}missing field {name!r}")
        values[name] = _number(item[name], f"{where}{name}")
    for name in ("start_q_rad", "start_dq_rad_s"):
        if item.get(name) is not None:
            if not isinstance(item[name], list):
                raise RequestError(f"{where}{name} must be a list of numbers")
            values[name] = tuple(
                _number(v, f"{where}{name}[{i}]") for i, v in enumerate(item[name])
            )
    for name in ("agility", "timeout_ms"):
        if item.get(name) is not None:
            values[name] = _number(item[name], f"{where}{name}")
    return PlanRequest(**values)


def _number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise RequestError(f"{what} must be a number, got {value!r:.40}")
    try:
        return float(value)
    except OverflowError:
        raise RequestError(f"{what} is an integer too large for a float") from None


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
