"""Figures and ``report.md`` of the experiment (matplotlib, Agg backend: no display needed).

Figures, in the study's style (:func:`write_report` writes them all):

* ``fan.png`` — each trial's flight seen from above, manual and assisted, the intended direction
  dashed and the target marked (the study's Fig. 8);
* ``speeds.png`` — ball speed per trial, manual against assist, from the slowest operator's hand
  to the fastest, with where the plan aimed (Fig. 9);
* ``alpha_pitch.png`` — the blend weight alpha and the shoulder pitch over time, one assisted trial;
* ``detection.png`` — the hand speed over time with the detection and the forecast marked;
* ``errors.png`` — direction error against the hand per trial, manual against assist;
* ``throw.png`` — one assisted throw as an image sequence of the arm, the ball, the executed
  and the planned ball path and the operator (:mod:`throwopt.sim.sceneplot`): the arm the
  experiment ran (``write_report``'s ``model``; ``throwopt evaluate --robot`` and the demo give
  the robot file's).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from throwopt.experiment.result import Experiment, TrialResult
from throwopt.experiment.throw import angle_difference_deg
from throwopt.robot.model import RobotModel, load_model
from throwopt.sim.scene import SceneTrack, executed_plan
from throwopt.sim.sceneplot import plot_throw_frames, throw_instants

__all__ = [
    "FIGURES",
    "plot_alpha_pitch",
    "plot_detection",
    "plot_errors",
    "plot_fan",
    "plot_speeds",
    "plot_throw",
    "write_report",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

FIGURES = (
    "fan.png",
    "speeds.png",
    "alpha_pitch.png",
    "detection.png",
    "errors.png",
    "throw.png",
)
MANUAL_COLOUR = "#8c8c8c"
ASSIST_COLOUR = "#d62728"
INTENT_COLOUR = "#1f77b4"


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_fan(results: Sequence[TrialResult], path: Path) -> Path:
    """The flights from above, one panel per trial (x forward, y left; the robot at the origin)."""
    count = max(len(results), 1)
    columns = min(4, count)
    rows = math.ceil(count / columns)
    fig, axes = plt.subplots(rows, columns, figsize=(3.2 * columns, 3.2 * rows), squeeze=False)
    for ax in axes.flat[count:]:
        ax.axis("off")
    for ax, result in zip(axes.flat, results, strict=False):
        reach = 1.0
        for outcome, colour, label in (
            (result.manual, MANUAL_COLOUR, "manual"),
            (result.assist, ASSIST_COLOUR, "assist"),
        ):
            if outcome is None or outcome.samples_xy_m.size == 0:
                continue
            xy = outcome.samples_xy_m
            # plot with y to the left as seen from above: horizontal axis -y, vertical x
            ax.plot(-xy[:, 1], xy[:, 0], ".-", color=colour, ms=2.5, lw=1.2, label=label)
            if outcome.is_thrown:
                land = outcome.landing_position_m
                ax.plot(-land[1], land[0], "x", color=colour, ms=7)
            reach = max(reach, float(np.nanmax(np.abs(xy))) if xy.size else 0.0)
        target = result.target_m
        if np.all(np.isfinite(target)):
            ax.plot(-target[1], target[0], "o", mfc="none", mec="k", ms=10, label="target")
            reach = max(reach, float(np.hypot(target[0], target[1])))
        hand_az = result.trial.hand.azimuth_deg
        if math.isfinite(hand_az):
            r = 1.15 * reach
            a = math.radians(hand_az)
            ax.plot(
                [0, -r * math.sin(a)],
                [0, r * math.cos(a)],
                "--",
                color=INTENT_COLOUR,
                lw=1.2,
                label="intended",
            )
        ax.plot(0, 0, "ks", ms=5)
        ax.set_aspect("equal")
        ax.set_xlim(-1.2 * reach, 1.2 * reach)
        ax.set_ylim(-0.3 * reach, 1.25 * reach)
        ax.set_title(result.trial.name, fontsize=9)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=7, loc="lower right")
    fig.suptitle("Throws seen from above (x forward, up; y left): intended direction dashed")
    fig.supxlabel("-y [m]")
    fig.supylabel("x [m]")
    return _save(fig, path)


def plot_speeds(results: Sequence[TrialResult], path: Path) -> Path:
    """Bars of the ball speed (study's average velocity) per trial, manual and assist, the
    trials in the order of their operators' hand speeds (the order the assisted balls should
    keep; hands without a measured peak last)."""

    def hand_speed(result: TrialResult) -> float:
        speed = result.trial.hand.peak_speed_mps
        return speed if math.isfinite(speed) else math.inf

    results = sorted(results, key=hand_speed)
    names = [f"{r.trial.name}\nhand {r.trial.hand.peak_speed_mps:.1f}" for r in results]
    manual = [r.manual.speed_mps if r.manual else math.nan for r in results]
    assist = [r.assist.speed_mps if r.assist else math.nan for r in results]
    x = np.arange(len(results))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.7 * len(results) + 2), 3.8))
    ax.bar(x - 0.2, np.nan_to_num(manual), 0.4, color=MANUAL_COLOUR, label="manual")
    ax.bar(x + 0.2, np.nan_to_num(assist), 0.4, color=ASSIST_COLOUR, label="assist")
    plan = [r.plan_speed_mps for r in results]
    ax.plot(x + 0.2, plan, "k_", ms=14, mew=2, label="plan aimed")
    ax.set_xticks(x, names, rotation=45, ha="right", fontsize=8)
    ax.set_ylabel("ball speed [m/s] (release to landing)")
    ax.set_title(
        "Ball speed per trial, manual vs assist\n"
        "(the operators from the slowest hand to the fastest)",
        fontsize=10,
    )
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, path)


def _pick(results: Sequence[TrialResult]) -> TrialResult | None:
    for result in results:
        if result.assist is not None and result.assist.plan_outcome == "accepted":
            return result
    return results[0] if results else None


def plot_alpha_pitch(results: Sequence[TrialResult], path: Path) -> Path:
    """alpha and the shoulder pitch over time for one assisted trial (the first accepted plan)."""
    result = _pick(results)
    fig, (ax_a, ax_q) = plt.subplots(2, 1, figsize=(7.5, 5.0), sharex=True)
    if result is not None and result.assist is not None:
        a = result.assist
        m = result.manual
        ax_a.plot(a.t_s, a.alpha, color=ASSIST_COLOUR, label="alpha (assist)")
        ax_a.set_ylim(-0.05, 1.1)
        ax_a.set_ylabel("alpha")
        ax_q.plot(a.t_s, np.degrees(a.pitch_manual_rad), color=MANUAL_COLOUR, label="manual target")
        ax_q.plot(a.t_s, np.degrees(a.pitch_cmd_rad), color=ASSIST_COLOUR, label="commanded")
        ax_q.plot(a.t_s, np.degrees(a.pitch_measured_rad), "k:", label="measured (assist)")
        if m is not None:
            ax_q.plot(
                m.t_s,
                np.degrees(m.pitch_measured_rad),
                ":",
                color=MANUAL_COLOUR,
                label="measured (manual)",
            )
        for ax in (ax_a, ax_q):
            if math.isfinite(result.detected_t_s):
                ax.axvline(result.detected_t_s, color=INTENT_COLOUR, ls="--", lw=1)
            if math.isfinite(a.release_t_s):
                ax.axvline(a.release_t_s, color="k", ls="-.", lw=0.8)
        ax_a.set_title(
            f"{result.trial.name}: blend and shoulder pitch (dashed: detection, "
            "dash-dot: ball release)",
            fontsize=9,
        )
        ax_a.legend(fontsize=8)
        ax_q.legend(fontsize=8)
    ax_q.set_xlabel("time [s]")
    ax_q.set_ylabel("shoulder pitch [deg]")
    for ax in (ax_a, ax_q):
        ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_throw(
    results: Sequence[TrialResult], path: Path, *, model: RobotModel | None = None
) -> Path:
    """One assisted trial (the first accepted plan) as four instants of the arm, from 0.3 s
    before the plan's start to just after the release (``model``: the robot, default the
    agile arm)."""
    result = _pick(results)
    a = None if result is None else result.assist
    if result is None or a is None or a.q_measured_rad.size == 0:
        fig, ax = plt.subplots(figsize=(6.0, 1.5))
        ax.axis("off")
        ax.text(0.5, 0.5, "no assisted trial to show", ha="center", va="center")
        return _save(fig, path)
    model = model or load_model()
    plan = executed_plan(model, a.t_s, a.q_auto_rad, a.phase)
    track = SceneTrack.build(
        model,
        a.t_s,
        a.q_measured_rad,
        alpha=a.alpha,
        mode=a.phase,
        operator=result.trial.recording,
        plans=() if plan is None else (plan,),
        flight_t_s=a.ball_t_s,
        flight_m=a.ball_position_m,
    )
    start = a.plan_start_t_s if math.isfinite(a.plan_start_t_s) else result.detected_t_s
    if not math.isfinite(start):
        start = float(a.t_s[len(a.t_s) // 2])
    times = throw_instants(track, start_s=start, release_s=a.release_t_s)
    return plot_throw_frames(
        model,
        track,
        times,
        path,
        title=f"{result.trial.name}, assisted (plan {a.plan_outcome or '-'}): arm, ball (yellow), "
        "planned path (green), executed (grey to red with alpha), operator (blue)",
    )


def plot_detection(results: Sequence[TrialResult], path: Path, *, panels: int = 4) -> Path:
    """Hand speed over time; detection (dashed), the forecast peak (triangle), the true peak."""
    from throwopt.operator.handpeak import (
        HAND_SPEED_DEGREE,
        HAND_SPEED_HALF_WINDOW_S,
        _centred_speed,
    )

    chosen = list(results[:panels])
    fig, axes = plt.subplots(
        len(chosen) or 1, 1, figsize=(7.5, 2.0 * max(len(chosen), 1)), squeeze=False
    )
    for ax, result in zip(axes[:, 0], chosen, strict=False):
        rec = result.trial.recording
        seen = ~np.isnan(rec.hand_m[:, 0])
        t = rec.t_s[seen]
        speed = (  # as the hand's peak is measured (evaluate's hand_motion)
            _centred_speed(t, rec.hand_m[seen], HAND_SPEED_HALF_WINDOW_S, HAND_SPEED_DEGREE)
            if t.size >= HAND_SPEED_DEGREE + 1
            else np.zeros(0)
        )
        ax.plot(t[: speed.size], speed, color="k", lw=1, label="hand speed")
        hand = result.trial.hand
        if math.isfinite(hand.peak_speed_mps):
            ax.plot(hand.t_peak_s, hand.peak_speed_mps, "k*", ms=9, label="true peak")
        if math.isfinite(result.detected_t_s):
            ax.axvline(result.detected_t_s, color=INTENT_COLOUR, ls="--", label="detected")
            ax.plot(
                result.detected_t_s,
                result.forecast_hand_speed_mps,
                "v",
                color=INTENT_COLOUR,
                ms=9,
                label="forecast peak",
            )
            error = angle_difference_deg(result.forecast_azimuth_deg, hand.azimuth_deg)
            ax.text(
                0.01,
                0.85,
                f"forecast direction error {error:+.1f} deg",
                transform=ax.transAxes,
                fontsize=8,
            )
        ax.set_ylabel("[m/s]")
        ax.set_title(result.trial.name, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc="upper left", ncol=4, bbox_to_anchor=(0.0, 0.8))
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle("Detection: hand speed, the moment the detector fired and its forecast")
    return _save(fig, path)


def plot_errors(results: Sequence[TrialResult], path: Path) -> Path:
    """Direction error against the hand's direction per trial, manual vs assist."""
    names = [r.trial.name for r in results]
    x = np.arange(len(results))

    def err(r: TrialResult, mode: str) -> float:
        outcome = r.manual if mode == "manual" else r.assist
        if outcome is None:
            return math.nan
        return abs(angle_difference_deg(outcome.azimuth_deg, r.trial.hand.azimuth_deg))

    fig, ax = plt.subplots(figsize=(max(6.0, 0.7 * len(results) + 2), 3.6))
    ax.bar(
        x - 0.2,
        np.nan_to_num([err(r, "manual") for r in results]),
        0.4,
        color=MANUAL_COLOUR,
        label="manual",
    )
    ax.bar(
        x + 0.2,
        np.nan_to_num([err(r, "assist") for r in results]),
        0.4,
        color=ASSIST_COLOUR,
        label="assist",
    )
    ax.axhline(3.0, color="k", ls=":", lw=1, label="3 deg")
    ax.set_xticks(x, names, rotation=45, ha="right", fontsize=8)
    ax.set_ylabel("|direction error| [deg]")
    ax.set_title("Where the ball went vs where the hand went")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, path)


def _fmt(value: Any, digits: int = 2) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "**no**"
    if isinstance(value, (int, np.integer)):
        return str(value)
    number = float(value)
    return "-" if not math.isfinite(number) else f"{number:.{digits}f}"


def _markdown(
    experiment: Experiment,
    figures: Sequence[str],
    extra: str,
    title: str,
    extra_checks: Mapping[str, Mapping[str, Any]] | None = None,
) -> str:
    s = experiment.summary
    lines = [f"# {title}", ""]
    lines += [
        "The same operator input, once in manual mode (alpha = 0) and once in assist mode "
        "(alpha = 1 once a throw is detected), through the client and the simulated robot. "
        "The ball is filmed at 140 Hz and measured as in the original study: direction from the "
        "least-squares line of the flight on the floor plane, speed as the average velocity from "
        "release to landing. Intent = what the hand did (direction of its fast phase, peak "
        "speed).",
        "",
    ]
    for message in experiment.skipped:
        lines.append(f"> {message}")
    if experiment.skipped:
        lines.append("")
    lines += ["## Summary", "", "| figure | median | worst | n |", "|---|---|---|---|"]
    rows = [
        ("assisted vs plan: direction [deg]", s["assist_vs_plan"]["direction_deg"]),
        ("assisted vs plan: speed [%]", s["assist_vs_plan"]["speed_pct"]),
        ("assisted vs plan: launch speed [%]", s["assist_vs_plan"]["launch_speed_pct"]),
        ("assisted vs hand: direction [deg]", s["assist_vs_hand"]["direction_deg"]),
        ("manual vs hand: direction [deg]", s["manual_vs_hand"]["direction_deg"]),
        ("assisted vs intended: launch speed [%]", s["assist_vs_hand"]["launch_speed_pct"]),
        ("manual vs intended: launch speed [%]", s["manual_vs_hand"]["launch_speed_pct"]),
        ("assisted: distance to target [m]", s["target_distance_m"]["assist"]),
        ("manual: distance to target [m]", s["target_distance_m"]["manual"]),
    ]
    for name, stats in rows:
        lines.append(
            f"| {name} | {_fmt(stats['median'])} | {_fmt(stats['worst'])} | {stats['count']} |"
        )
    lines += [
        "",
        f"Spearman rank correlation, operator hand speed vs assisted ball speed: "
        f"**{_fmt(s['speed_rank_correlation'])}**.",
        "",
        "Counts: " + ", ".join(f"{k} {v}" for k, v in s["counts"].items()) + ".",
        "",
    ]
    lost = s.get("ball_lost_before_assist") or []
    if lost:
        lines += [
            f"Left out of every figure: {', '.join(lost)}. The copied wind-up flung the ball out "
            "of the head before the throw was detected (or its plan started), in both modes.",
            "",
        ]
    empty = s.get("ball_never_loaded") or []
    if empty:
        lines += [
            f"Left out of every figure: {', '.join(empty)}. The ball never went into the head: "
            "the operator's posture, copied, never turned the pocket up far enough to place it "
            "(nothing was thrown in either mode).",
            "",
        ]
    lines += [
        "## Checks",
        "",
        "| check | value | bound | holds |",
        "|---|---|---|---|",
    ]
    for name, check in {**s["checks"], **(extra_checks or {})}.items():
        lines.append(
            f"| {name} | {_fmt(check['value'])} | {_fmt(check['bound'])} | {_fmt(check['holds'])} |"
        )
    lines += [
        "",
        "## Trials",
        "",
        "| trial | kind | hand az [deg] | hand peak [m/s] | intended [m/s] | plan | "
        "manual az | manual [m/s] | assist az | assist [m/s] | assist launch [m/s] | "
        "target dist manual / assist [m] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in experiment.results:
        m, a = r.manual, r.assist
        lines.append(
            "| "
            + " | ".join(
                [
                    r.trial.name,
                    r.trial.kind,
                    _fmt(r.trial.hand.azimuth_deg, 1),
                    _fmt(r.trial.hand.peak_speed_mps, 1),
                    _fmt(r.intended_speed_mps),
                    a.plan_outcome if a is not None and a.plan_outcome else "-",
                    _fmt(m.azimuth_deg if m else None, 1),
                    _fmt(m.speed_mps if m else None),
                    _fmt(a.azimuth_deg if a else None, 1),
                    _fmt(a.speed_mps if a else None),
                    _fmt(a.launch_speed_mps if a else None),
                    f"{_fmt(r.target_distance_m('manual'))} / "
                    f"{_fmt(r.target_distance_m('assist'))}",
                ]
            )
            + " |"
        )
    lines += ["", "## Figures", ""]
    captions = {
        "fan.png": "Flights from above; dashed: the hand's direction; circle: the target.",
        "speeds.png": (
            "Ball speed per trial, manual vs assist, from the slowest operator's hand [m/s] to "
            "the fastest; bar marks: where the plan aimed."
        ),
        "alpha_pitch.png": "alpha and shoulder pitch over time in one assisted trial.",
        "detection.png": "Hand speed, detection and forecast.",
        "errors.png": "Direction error against the hand, per trial.",
        "throw.png": "One assisted throw, four instants of the arm.",
        "live.png": (
            "The live run: alpha and the commanded shoulder pitch over time; dashed: a throw "
            "detected, green: a plan accepted."
        ),
    }
    for name in figures:
        lines += [f"### {captions.get(name, name)}", "", f"![{name}]({name})", ""]
    if extra:
        lines += [extra, ""]
    return "\n".join(lines)


def write_report(
    experiment: Experiment,
    out_dir: str | Path,
    *,
    title: str = "throwopt: manual vs assisted throwing",
    extra_markdown: str = "",
    extra_figures: Sequence[str] = (),
    extra_checks: Mapping[str, Mapping[str, Any]] | None = None,
    model: RobotModel | None = None,
) -> Path:
    """Write the figures and ``report.md`` into ``out_dir``; returns the report's path.

    ``model`` is the robot the experiment ran (``run_experiment``'s; default: the agile arm),
    drawn in ``throw.png``. ``extra_figures`` (already in ``out_dir``) are linked after the
    experiment's own;
    ``extra_checks`` (name -> ``value``, ``bound``, ``holds``, as the experiment's) are rows of
    the checks table after the experiment's own (the demo's live run).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = experiment.results
    plot_fan(results, out / "fan.png")
    plot_speeds(results, out / "speeds.png")
    plot_alpha_pitch(results, out / "alpha_pitch.png")
    plot_detection(results, out / "detection.png")
    plot_errors(results, out / "errors.png")
    plot_throw(results, out / "throw.png", model=model)
    report = out / "report.md"
    report.write_text(
        _markdown(experiment, [*FIGURES, *extra_figures], extra_markdown, title, extra_checks)
        + "\n"
    )
    logger.info("report written to %s", report)
    return report
