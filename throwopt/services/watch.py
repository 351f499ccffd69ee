"""``throwopt watch``: a live status of every teleop client on the network.

It subscribes to ``throwopt/v1/status/*`` and ``throwopt/v1/telemetry/*`` and prints, every
``--every-s``, one line per client heard from: its state (``running``, ``safe``, ``stopped``)
and mode, the ticks received in the last interval, alpha, and the last of each kind of event
with its numbers (telemetry ``values``): the throw's forecast (peak speed, direction, its
error bounds, how far ahead of the peak), the plan's fate and the query's solve time and round
trip against its deadline, the last fault. :class:`Watcher` keeps that state;
:func:`watch_line` renders it.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import zenoh

from throwopt.net.transport import KEY_PREFIX
from throwopt.net.wire import WireError, decode_status, decode_telemetry

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["ClientView", "Watcher", "watch_line"]


@dataclass
class ClientView:
    """What the watcher knows of one client."""

    name: str
    state: str = "?"
    mode: str = "?"
    mocap: str = "?"
    alpha: float = math.nan
    t_s: float = math.nan
    ticks: int = 0
    ticks_in_interval: int = 0
    throws: int = 0
    last: dict[str, tuple[str, dict[str, Any]]] = field(default_factory=dict)
    counters: dict[str, Any] = field(default_factory=dict)


def _kind(event: str) -> str | None:
    if event in ("throw_started", "forecast_updated"):
        return "forecast"
    if event.startswith("plan_reply") or event == "plan_no_reply":
        return "query"
    if event.startswith("plan_"):
        return "plan"
    if event.startswith("replan_") and event != "replan_requested":
        return "replan"
    if event in ("fault", "peak_measured", "mocap_lost", "mocap_restored"):
        return event
    return None


class Watcher:
    """The clients' states from their status and telemetry samples (thread-safe)."""

    def __init__(self, session: zenoh.Session) -> None:
        self._lock = threading.Lock()
        self.clients: dict[str, ClientView] = {}
        self.rejected = 0
        self._subscribers = [
            session.declare_subscriber(f"{KEY_PREFIX}/status/*", self._on_status),
            session.declare_subscriber(f"{KEY_PREFIX}/telemetry/*", self._on_telemetry),
        ]

    def _view(self, name: str) -> ClientView:
        view = self.clients.get(name)
        if view is None:
            view = self.clients[name] = ClientView(name)
        return view

    def _on_status(self, sample: zenoh.Sample) -> None:
        try:
            status = decode_status(sample.payload.to_bytes())
        except WireError as exc:
            self.rejected += 1
            logger.warning("status sample rejected: %s", exc)
            return
        with self._lock:
            view = self._view(str(status.get("client", "?")))
            view.state = str(status.get("state", "?"))
            view.mode = str(status.get("mode", view.mode))
            view.mocap = str(status.get("mocap", view.mocap))
            if isinstance(status.get("counters"), dict):
                view.counters = dict(status["counters"])
            if status.get("fault"):
                view.last["fault"] = ("fault", {"message": status["fault"]})

    def _on_telemetry(self, sample: zenoh.Sample) -> None:
        try:
            tick = decode_telemetry(sample.payload.to_bytes())
        except WireError as exc:
            self.rejected += 1
            logger.warning("telemetry sample rejected: %s", exc)
            return
        with self._lock:
            view = self._view(tick.client)
            view.ticks += 1
            view.ticks_in_interval += 1
            view.alpha = tick.alpha
            view.t_s = tick.t_s
            if view.state == "?":
                view.state = "running"
            for event, values in zip(tick.events, tick.values, strict=True):
                if event == "throw_started":
                    view.throws += 1
                kind = _kind(event)
                if kind is not None:
                    view.last[kind] = (event, values)

    def lines(self) -> list[str]:
        """One line per client (:func:`watch_line`); starts the next interval."""
        with self._lock:
            out = [watch_line(view) for _, view in sorted(self.clients.items())]
            for view in self.clients.values():
                view.ticks_in_interval = 0
        return out

    def close(self) -> None:
        for subscriber in self._subscribers:
            subscriber.undeclare()


def _num(values: dict[str, Any], key: str, fmt: str) -> str:
    value = values.get(key)
    return "?" if not isinstance(value, int | float) else format(value, fmt)


def watch_line(view: ClientView) -> str:
    """One client's status in words."""
    parts = [
        f"{view.name}: {view.state}",
        f"mode {view.mode}",
        f"{view.ticks_in_interval} ticks",
        f"alpha {view.alpha:.2f}" if math.isfinite(view.alpha) else "alpha -",
        f"throws {view.throws}",
    ]
    if view.mocap not in ("?", "ok"):
        parts.append(f"mocap {view.mocap}")
    forecast = view.last.get("forecast")
    if forecast is not None:
        _, v = forecast
        t_peak, t_made = v.get("forecast.t_peak_s"), v.get("forecast.t_s")
        ahead = (
            f", {1e3 * (t_peak - t_made):.0f} ms ahead"
            if isinstance(t_peak, int | float) and isinstance(t_made, int | float)
            else ""
        )
        parts.append(
            f"forecast {_num(v, 'forecast.peak_speed_mps', '.1f')} m/s "
            f"(+-{_num(v, 'forecast.speed_error_bound', '.0%')}) at "
            f"{_num(v, 'forecast.azimuth_deg', '+.1f')} deg "
            f"(+-{_num(v, 'forecast.azimuth_error_bound_deg', '.1f')}){ahead}"
        )
    query = view.last.get("query")
    if query is not None:
        event, v = query
        parts.append(
            f"{event.replace('plan_reply:', 'reply ')} solve {_num(v, 'solve_ms', '.1f')} ms, "
            f"round trip {_num(v, 'roundtrip_ms', '.1f')} of {_num(v, 'deadline_ms', '.0f')} ms"
        )
    plan = view.last.get("plan")
    if plan is not None:
        parts.append(plan[0].replace("_", " "))
    fault = view.last.get("fault")
    if fault is not None:
        parts.append(f"fault: {fault[1].get('message', '?')}")
    if view.state == "stopped" and view.counters:
        c = view.counters
        parts.append(
            f"ended: {c.get('throws_detected', '?')} throws, "
            f"{c.get('plans_accepted', '?')} plans accepted"
        )
    return ", ".join(parts)


def run_watch(
    session: zenoh.Session,
    *,
    duration_s: float | None,
    every_s: float,
    stop: threading.Event,
    say: Any = print,
) -> int:
    """Print the lines every ``every_s`` until ``duration_s`` or ``stop``; returns the
    number of clients heard from."""
    watcher = Watcher(session)
    try:
        start = time.monotonic()
        while not stop.wait(every_s):
            for line in watcher.lines() or ["(no teleop client heard yet)"]:
                say(line)
            if duration_s is not None and time.monotonic() - start >= duration_s:
                break
        return len(watcher.clients)
    finally:
        watcher.close()
