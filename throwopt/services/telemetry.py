"""What the teleop program tells the network: per-tick telemetry, its status, and the planner
port's wire events.

Telemetry goes on ``throwopt/v1/telemetry/<name>`` (:class:`throwopt.net.wire.Telemetry`), the
status on ``throwopt/v1/status/<name>``; :mod:`throwopt.services.teleop` says what each carries
and when. Each usable plan's path for a viewer (:func:`plan_path`, ``throwopt view``) goes on
``throwopt/v1/telemetry/<name>/plan`` as JSON, from the planner port's thread when its reply
came (never from the tick), while a viewer subscribes to it.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import re
from collections import deque
from typing import Any

import numpy as np
import zenoh

from throwopt.errors import ConfigError
from throwopt.net.planclient import PlanReplyInfo, ZenohPlanner
from throwopt.net.transport import status_key, telemetry_key
from throwopt.net.wire import Telemetry, encode_status, encode_telemetry
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan
from throwopt.services.statusline import QueryLog, QueryRecord
from throwopt.teleop.client import TickReport
from throwopt.teleop.clock import Clock

__all__ = [
    "PLAN_PATH_SCHEMA",
    "ReportingPlanner",
    "TelemetryPublisher",
    "event_values",
    "plan_path",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())


def _snake(name: str) -> str:
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


def _plain(value: Any) -> bool:
    return value is None or isinstance(value, bool | int | float | str)


def event_values(event: Any) -> dict[str, Any]:
    """An event's numbers for the telemetry: its dataclass fields that are numbers or
    strings, and those of a dataclass field one level down as ``field.name`` (a throw's
    ``forecast.peak_speed_mps``...); the constant-acceleration baseline is left out."""
    if not dataclasses.is_dataclass(event):
        return {}
    out: dict[str, Any] = {}
    for f in dataclasses.fields(event):
        if f.name == "baseline":
            continue
        value = getattr(event, f.name)
        if _plain(value):
            out[f.name] = value
        elif dataclasses.is_dataclass(value):
            for g in dataclasses.fields(value):
                inner = getattr(value, g.name)
                if _plain(inner):
                    out[f"{f.name}.{g.name}"] = inner
    return out


#: The ``schema`` of a plan's path for a viewer (:func:`plan_path`).
PLAN_PATH_SCHEMA = "throwopt.plan_path"


def plan_path(plan: Plan) -> dict[str, Any] | None:
    """A usable plan as a viewer draws it: ``{"schema", "version": 1, "status", "period_s",
    "q_rad": [K][n]`` (its frames' position setpoints), ``"release_index",
    "release_ball_position_m": [3], "release_ball_velocity_mps": [3]}`` (base frame; the
    release ones null without a release); None for a plan without frames."""
    frames = plan.frames
    if not plan.status.is_usable or frames is None or frames.count == 0:
        return None
    release = plan.release
    return {
        "schema": PLAN_PATH_SCHEMA,
        "version": 1,
        "status": plan.status.value,
        "period_s": float(frames.period_s),
        "q_rad": np.round(frames.q_rad, 6).tolist(),
        "release_index": int(frames.release_index),
        "release_ball_position_m": None
        if release is None
        else [float(v) for v in release.ball_position_m],
        "release_ball_velocity_mps": None
        if release is None
        else [float(v) for v in release.ball_velocity_mps],
    }


class TelemetryPublisher:
    """Publishes each tick and each state change of one client (session not owned)."""

    def __init__(self, session: zenoh.Session, name: str) -> None:
        self.name = name
        self._telemetry = session.declare_publisher(telemetry_key(name))
        self._status = session.declare_publisher(status_key(name))
        self._plan = session.declare_publisher(f"{telemetry_key(name)}/plan")
        self._extra: deque[tuple[str, dict[str, Any]]] = deque()
        self.published = 0
        #: a :class:`throwopt.services.session.SessionRecorder` that gets every tick, status
        #: and plan query too (``teleop --record``), or None
        self.recorder: Any = None

    def add_event(self, event: str, values: dict[str, Any] | None = None) -> None:
        """An event from another thread (the planner port), sent with the next tick."""
        self._extra.append((event, dict(values or {})))

    def tick(self, report: TickReport) -> None:
        events = [_snake(type(e).__name__) for e in report.events]
        values = [event_values(e) for e in report.events]
        if report.plan_outcome is not None:
            events.append(f"plan_{report.plan_outcome.value}")
            check = report.plan_check
            values.append(
                {"message": report.plan_message}
                | (
                    {}
                    if check is None
                    else {
                        "check_reason": check.reason,
                        "max_torque_ratio": check.max_torque_ratio,
                        "max_step_ratio": check.max_step_ratio,
                    }
                )
            )
        if report.replan is not None:
            events.append("replan_requested")
            values.append(event_values(report.replan))
        if report.replan_outcome is not None:
            events.append(f"replan_{report.replan_outcome.value}")
            values.append({"message": report.replan_message})
        while self._extra:
            event, extra = self._extra.popleft()
            events.append(event)
            values.append(extra)
        if report.fault is not None:
            events.append("fault")
            values.append({"message": report.fault})
        output = report.output
        if output is None:
            mode, alpha, q_cmd = "safe", math.nan, (math.nan,) * 4
            if report.hold_q_rad is not None:  # HOLD: nothing of a plan, the position held
                alpha, q_cmd = 0.0, tuple(report.hold_q_rad)
        else:
            mode, alpha, q_cmd = output.phase.value, output.alpha, tuple(output.q_cmd_rad)
        sample = Telemetry(
            self.name,
            report.t_s,
            alpha,
            tuple(map(float, q_cmd)),
            mode,
            tuple(events),
            tuple(values),
        )
        self._telemetry.put(encode_telemetry(sample))
        self.published += 1
        if self.recorder is not None:
            self.recorder.tick(sample, report.measured_q_rad)

    def status(self, state: str, **details: Any) -> None:
        self._status.put(encode_status(self.name, state, **details))
        if self.recorder is not None:
            self.recorder.status(state, details)

    @property
    def has_plan_viewer(self) -> bool:
        """Whether a subscriber (``throwopt view``) listens to the plan paths."""
        status: Any = self._plan.matching_status
        return bool(getattr(status, "matching", status))

    def plan(self, path: dict[str, Any]) -> None:
        """A plan's path (:func:`plan_path`) for the viewers."""
        self._plan.put(json.dumps(path, allow_nan=False).encode())

    def close(self) -> None:
        self._telemetry.undeclare()
        self._status.undeclare()
        self._plan.undeclare()


class ReportingPlanner:
    """The Zenoh planner as a planner function, reporting what the wire saw
    (``plan_reply:<status>`` or ``plan_no_reply``) as a telemetry event and, given ``queries``
    and ``clock``, each query's numbers (:class:`~throwopt.services.statusline.QueryRecord`:
    sent when on ``clock``, deadline, round trip, the service's solve time)."""

    def __init__(
        self,
        planner: ZenohPlanner,
        publisher: TelemetryPublisher,
        *,
        queries: QueryLog | None = None,
        clock: Clock | None = None,
    ) -> None:
        if (queries is None) != (clock is None):
            raise ConfigError("ReportingPlanner: give queries and clock together, or neither")
        self.planner = planner
        self.publisher = publisher
        self.queries = queries
        self.clock = clock

    def __call__(self, request: PlanRequest, deadline_s: float) -> Plan:
        if self.queries is None or self.clock is None:
            return self._plan(request, deadline_s)
        sent = QueryRecord(self.clock.now_s(), 1e3 * deadline_s)
        self.queries.sent(sent)
        plan, info = self.planner.plan_with_info(request, timeout_s=deadline_s)
        self._report(plan, info, deadline_s, request)
        solve_ms = plan.solve_time_ms if info.got_reply and not info.is_error_reply else math.nan
        self.queries.ended(
            QueryRecord(
                sent.sent_s,
                sent.deadline_ms,
                roundtrip_ms=info.roundtrip_ms,
                solve_ms=float(solve_ms) if solve_ms is not None else math.nan,
                status=plan.status.value,
                got_reply=info.got_reply,
                is_error_reply=info.is_error_reply,
                server=info.server,
                message=plan.message,
            )
        )
        return plan

    def _plan(self, request: PlanRequest, deadline_s: float) -> Plan:
        plan, info = self.planner.plan_with_info(request, timeout_s=deadline_s)
        self._report(plan, info, deadline_s, request)
        return plan

    def _report(
        self,
        plan: Plan,
        info: PlanReplyInfo,
        deadline_s: float = math.nan,
        request: PlanRequest | None = None,
    ) -> None:
        values = {
            "roundtrip_ms": info.roundtrip_ms,
            "solve_ms": plan.solve_time_ms,
            "deadline_ms": 1e3 * deadline_s,
            "server": info.server or None,
            "message": plan.message,
        }
        if info.got_reply:
            self.publisher.add_event(f"plan_reply:{plan.status.value}", values)
        else:
            self.publisher.add_event("plan_no_reply", values)
        recorder = self.publisher.recorder
        is_watched = self.publisher.has_plan_viewer
        # the path is made only for a viewer subscribed or a recording (~0.1 ms a plan)
        path = plan_path(plan) if is_watched or recorder is not None else None
        if path is not None and is_watched:
            self.publisher.plan(path)
        if recorder is not None:
            release = plan.release
            recorder.query(
                values
                | {
                    "status": plan.status.value,
                    "got_reply": info.got_reply,
                    "request": None if request is None else dataclasses.asdict(request),
                    "release_t_s": None if release is None else release.t_s,
                    "ball_velocity_mps": None
                    if release is None
                    else [float(v) for v in release.ball_velocity_mps],
                    "path": path,
                }
            )
        logger.info(
            "plan %s in %.1f ms from %s", plan.status.value, info.roundtrip_ms, info.server or "-"
        )
