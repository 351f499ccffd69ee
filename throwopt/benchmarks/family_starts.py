"""The plan requests detection really makes, for ``throwopt bench plan --starts families``.

``bench plan``'s own mid-throw share starts near the ready pose at up to 1 rad/s: a start the
planner rarely meets. The requests a live client sends start where the arm is when a throw is
detected, moving at many rad/s, in the posture of whoever throws. :func:`collect_requests` gets
them from the client itself: operators of the generator's families
(:mod:`throwopt.operator.synthetic_families`, ``seed`` 8000-8999, a range the detector is not
tuned or judged on) throw sessions through ``simulate`` in assist mode, with a planner that
records each request and answers ``failed`` (so every throw asks once more, as a live client
whose plan failed does, and no plan changes the arm's motion). The first request of each throw
is kept (the retry starts from the same predicted state).

``throwopt/data/family_starts.json`` holds a set made so (:func:`write_requests`;
``throwopt bench plan --write-family-starts PATH`` makes a new one); :func:`family_requests`
reads it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any

from throwopt.errors import ConfigError
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan, PlanStatus

__all__ = [
    "DEFAULT_FILE",
    "collect_requests",
    "family_requests",
    "recording_solve",
    "write_requests",
]

DEFAULT_FILE = "family_starts.json"
_FIELDS = ("azimuth_deg", "elevation_deg", "speed_mps", "start_q_rad", "start_dq_rad_s")


def recording_solve(asked: list[PlanRequest]) -> Callable[[PlanRequest, float], Plan]:
    """A lock-step planner that appends each request to ``asked`` and answers ``failed``
    (``message="recorded"``): the client's own requests, collected without planning."""

    def record(request: PlanRequest, deadline_s: float) -> Plan:
        asked.append(request)
        return Plan(
            status=PlanStatus.FAILED,
            message="recorded",
            solve_time_ms=math.nan,
            request=request,
            joint_names=(),
            urdf="",
            ball_frame="",
        )

    return record


def collect_requests(
    seed: int = 8000,
    *,
    operators_per_family: int = 2,
    throws_each: int = 4,
    families: tuple[str, ...] | None = None,
) -> list[dict[str, Any]]:
    """Each detected throw's first plan request, with the family and operator it came from
    (the module docstring says how); ``families``: those only (default: every one)."""
    from throwopt.operator.synthetic_families import FAMILIES, session_recording
    from throwopt.sim.lockstep import constant_envelope, simulate
    from throwopt.sim.segments import throw_windows

    out: list[dict[str, Any]] = []
    for family in FAMILIES if families is None else families:
        for index in range(operators_per_family):
            session = session_recording(family, seed, index, throws_each)
            asked: list[PlanRequest] = []
            record = recording_solve(asked)

            for window in throw_windows(session.recording):
                before = len(asked)
                part = session.recording.between(window.start_s, window.stop_s)
                simulate(
                    part,
                    mode="assist",
                    solve=record,
                    envelope=constant_envelope(7.0),
                    planner_latency_s=0.0,
                )
                if len(asked) > before:
                    first = asked[before]
                    out.append(
                        {"family": family, "operator": index}
                        | {name: getattr(first, name) for name in _FIELDS}
                    )
    return out


def write_requests(path: str | Path, requests: list[dict[str, Any]], *, seed: int) -> None:
    """Write a request set (JSON: ``seed`` and ``requests``)."""
    payload = {"seed": seed, "requests": [_jsonable(r) for r in requests]}
    Path(path).write_text(json.dumps(payload, indent=1) + "\n")


def _jsonable(request: dict[str, Any]) -> dict[str, Any]:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in request.items()}


def family_requests(path: str | Path | None = None) -> list[PlanRequest]:
    """The request set at ``path`` (default: the shipped one) as plan requests.

    Raises:
        ConfigError: the file is missing or not a request set.
    """
    try:
        if path is None:
            text = resources.files("throwopt.data").joinpath(DEFAULT_FILE).read_text()
        else:
            text = Path(path).read_text()
        payload = json.loads(text)
        return [
            PlanRequest(
                float(r["azimuth_deg"]),
                float(r["elevation_deg"]),
                float(r["speed_mps"]),
                tuple(float(x) for x in r["start_q_rad"]),
                tuple(float(x) for x in r["start_dq_rad_s"]),
            )
            for r in payload["requests"]
        ]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"family starts {path or DEFAULT_FILE}: {exc}") from exc


def describe(requests: list[PlanRequest]) -> dict[str, Any]:
    """How fast the set's starts move: the largest joint speed per request, median and max."""
    import numpy as np

    speeds = [float(np.max(np.abs(r.start_dq_rad_s or (0.0,)))) for r in requests]
    return {
        "n": len(requests),
        "max_joint_speed_rad_s": {
            "median": float(np.median(speeds)) if speeds else math.nan,
            "max": float(np.max(speeds)) if speeds else math.nan,
        },
    }
