"""The demo's live run as its telemetry showed it: :class:`TelemetryLog` collects the teleop
client's telemetry (alpha, the commanded shoulder pitch, the events) from a Zenoh subscriber,
and :func:`plot_live` draws it (``live.png``, matplotlib's Agg backend: no display needed).
"""

from __future__ import annotations

import math
import threading
from pathlib import Path
from typing import Any

__all__ = ["TelemetryLog", "plot_live"]


class TelemetryLog:
    """The live run's telemetry as it arrives (a Zenoh subscriber's callback, thread-safe):
    each tick's time, alpha and commanded shoulder pitch, and its events."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.t_s: list[float] = []
        self.alpha: list[float] = []
        self.pitch_rad: list[float] = []
        self.events: list[tuple[float, str]] = []

    def on_sample(self, sample: Any) -> None:
        """Take one telemetry sample (a wire message that does not decode is left out)."""
        from throwopt.net.wire import WireError, decode_telemetry

        try:
            tick = decode_telemetry(sample.payload.to_bytes())
        except WireError:
            return
        with self.lock:
            self.t_s.append(tick.t_s)
            self.alpha.append(tick.alpha)
            self.pitch_rad.append(tick.q_cmd_rad[0] if tick.q_cmd_rad else math.nan)
            for event in tick.events:
                self.events.append((tick.t_s, event))

    def counts(self) -> dict[str, int]:
        """Ticks, throws detected, plans accepted, plan replies and plans dropped so far."""
        with self.lock:
            names = [e for _, e in self.events]
        return {
            "ticks": len(self.t_s),
            "throws": sum(n == "throw_started" for n in names),
            "accepted": sum(n == "plan_accepted" for n in names),
            "replies": sum(n.startswith("plan_reply:") for n in names),
            "dropped": sum(n in ("plan_late", "plan_failed", "plan_rejected") for n in names),
        }


def plot_live(log: TelemetryLog, path: Path) -> Path:
    """``live.png``: alpha and the commanded shoulder pitch over the live run, the throws
    detected and the plans accepted marked; returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    with log.lock:
        t = np.array(log.t_s, dtype=float)
        alpha = np.array(log.alpha, dtype=float)
        pitch = np.degrees(np.array(log.pitch_rad, dtype=float))
        events = list(log.events)
    t0 = t[0] if t.size else 0.0
    fig, (ax_a, ax_q) = plt.subplots(2, 1, figsize=(9, 4.6), sharex=True)
    ax_a.plot(t - t0, alpha, color="#d62728")
    ax_a.set_ylabel("alpha")
    ax_a.set_ylim(-0.05, 1.1)
    ax_q.plot(t - t0, pitch, color="k", lw=1)
    ax_q.set_ylabel("shoulder pitch cmd [deg]")
    ax_q.set_xlabel("time since the client started [s]")
    styles = {"throw_started": ("#1f77b4", "--"), "plan_accepted": ("#2ca02c", "-")}
    for when, name in events:
        if name in styles:
            colour, ls = styles[name]
            for ax in (ax_a, ax_q):
                ax.axvline(when - t0, color=colour, ls=ls, lw=0.8)
    ax_a.set_title(
        "Live run (teleop and planner as separate processes over Zenoh): alpha and "
        "shoulder pitch\nblue dashed: throw detected, green: plan accepted",
        fontsize=9,
    )
    for ax in (ax_a, ax_q):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
