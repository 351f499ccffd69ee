"""A throw as an image sequence (matplotlib, Agg: no display or browser needed): a few
instants of one run, each a 3D panel with the arm (its chain of joints, Pinocchio's forward
kinematics), the ball, the executed ball path so far (grey to red with alpha), the plan's ball
path (green) and the operator's arm beside it (blue). The demo's report shows one assisted
throw so (``throw.png``); :mod:`throwopt.services.viewer` is the interactive view.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from mpl_toolkits.mplot3d.art3d import Line3DCollection

from throwopt.robot.model import RobotModel
from throwopt.sim.scene import SceneTrack, chain_points

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["plot_throw_frames", "throw_instants"]

_ARM = "#262626"
_BALL = "#f2d91a"
_PLAN = "#2ca02c"
_OPERATOR = "#1f77b4"
_MANUAL = np.array([140, 140, 140]) / 255.0
_ASSIST = np.array([214, 39, 40]) / 255.0


def throw_instants(
    track: SceneTrack, *, start_s: float, release_s: float, count: int = 4
) -> list[float]:
    """``count`` instants from 0.3 s before ``start_s`` (the plan's start) to 0.15 s after
    ``release_s`` (the release), evenly spaced and inside the track [s]; a ``release_s`` that
    is not finite counts as 0.3 s after the start."""
    if not math.isfinite(release_s):
        release_s = start_s + 0.3
    first = max(start_s - 0.3, float(track.t_s[0]))
    last = min(release_s + 0.15, float(track.t_s[-1]))
    return [float(t) for t in np.linspace(first, max(last, first), count)]


def _ball_at(track: SceneTrack, t_s: float) -> np.ndarray:
    if track.flight_t_s.size and t_s >= track.flight_t_s[0]:
        return track.flight_m[int(np.searchsorted(track.flight_t_s, t_s, side="right")) - 1]
    return track.ball_m[track.index_at(t_s)]


def plot_throw_frames(
    model: RobotModel,
    track: SceneTrack,
    times_s: Sequence[float],
    path: str | Path,
    *,
    title: str = "",
) -> Path:
    """One 3D panel per instant of ``times_s`` [s] in a row, written to ``path`` (PNG)."""
    count = max(len(times_s), 1)
    fig = plt.figure(figsize=(3.0 * count, 3.4))
    shown = [track.index_at(t) for t in times_s]
    everything = [track.ball_m[shown], track.operator_m.reshape(-1, 3) + track.operator_offset_m]
    everything += [np.vstack([_ball_at(track, t) for t in times_s])]
    everything += [p.ball_m for p in track.plans]
    points = np.vstack([np.zeros((1, 3)), *[e for e in everything if e.size]])
    points = points[np.all(np.isfinite(points), axis=1)]
    lo, hi = points.min(axis=0) - 0.1, points.max(axis=0) + 0.1
    centre, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo))
    for i, t in enumerate(times_s):
        ax = fig.add_subplot(1, count, i + 1, projection="3d")
        k = track.index_at(t)
        chain = chain_points(model, track.q_rad[k])
        ax.plot(*chain[:-1].T, "-o", color=_ARM, lw=3, ms=3)
        ball = _ball_at(track, t)
        ax.scatter(*ball, s=40, color=_BALL, edgecolors="k", linewidths=0.5, depthshade=False)
        plan = track.plan_at(t)
        if plan is not None:
            ax.plot(*plan.ball_m.T, "--", color=_PLAN, lw=1.2)
        start = int(np.searchsorted(track.t_s, track.t_s[k] - 1.0, side="left"))
        trail, alpha = track.ball_m[start : k + 1], track.alpha[start : k + 1]
        if trail.shape[0] > 1:
            a = np.clip(np.nan_to_num(alpha[1:], nan=0.0), 0.0, 1.0)[:, None]
            segments = np.stack([trail[:-1], trail[1:]], axis=1)
            ax.add_collection3d(
                Line3DCollection(segments, colors=(1.0 - a) * _MANUAL + a * _ASSIST, lw=1.5)
            )
        operator = track.operator_at(t)
        if np.any(np.isfinite(operator)):
            ax.plot(*operator.T, "-o", color=_OPERATOR, lw=2.5, ms=3)
        for axis, c in zip(("x", "y", "z"), centre, strict=True):
            getattr(ax, f"set_{axis}lim")(c - half, c + half)
        ax.set_box_aspect((1.0, 1.0, 1.0))
        ax.view_init(elev=15.0, azim=-60.0)
        ax.set_xticklabels([])
        ax.set_yticklabels([])
        ax.set_zticklabels([])
        a_k = track.alpha[k]
        since = t - float(track.t_s[0])  # both titles count from the track's first tick
        ax.set_title(
            f"t {since:.2f} s, alpha {a_k:.2f}" if math.isfinite(a_k) else f"t {since:.2f} s",
            fontsize=9,
        )
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out
