"""The experiment's figures and checks: errors against the plan and the hand, median and worst,
the speed-rank correlation, and the bars the assistance must clear."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.stats import spearmanr

from throwopt.experiment.result import TrialResult
from throwopt.experiment.throw import angle_difference_deg

__all__ = ["THRESHOLDS", "spearman", "summarize"]

#: The bars the experiment's checks hold the assistance to (:func:`summarize`, ``checks``).
THRESHOLDS: dict[str, float] = {
    "plan_direction_median_deg": 1.0,
    "plan_direction_worst_deg": 2.0,
    "plan_speed_median_pct": 3.0,
    "plan_speed_worst_pct": 5.0,
    "hand_direction_median_deg": 3.0,
    "speed_rank_correlation_min": 0.9,
}


def spearman(x: Sequence[float], y: Sequence[float]) -> float:
    """Spearman's rank correlation of the finite pairs, ties sharing their average rank
    (:func:`scipy.stats.spearmanr`); NaN with fewer than 3 pairs or a constant side."""
    a = np.asarray(x, dtype=float)
    b = np.asarray(y, dtype=float)
    keep = np.isfinite(a) & np.isfinite(b)
    a, b = a[keep], b[keep]
    if a.size < 3 or np.all(a == a[0]) or np.all(b == b[0]):
        return math.nan
    return float(spearmanr(a, b).statistic)


def _stats(values: Sequence[float]) -> dict[str, float | int]:
    array = np.abs(np.asarray(values, dtype=float))
    array = array[np.isfinite(array)]
    if array.size == 0:
        return {"median": math.nan, "worst": math.nan, "count": 0}
    return {"median": float(np.median(array)), "worst": float(np.max(array)), "count": array.size}


def summarize(results: Sequence[TrialResult]) -> dict[str, Any]:
    """The experiment's figures.

    Keys: ``assist_vs_plan`` (direction [deg] and speed [%] errors, median and worst, of the
    assisted throws against where their plan aimed), ``assist_vs_hand`` and ``manual_vs_hand``
    (direction errors against the hand's direction [deg]; ``launch_speed_pct``: the ball's
    launch speed against the intended robot speed [%], both speeds at the release;
    ``speed_pct``: the study's mean speed from release to landing against that same intended
    release speed [%], which the flight raises by 11-32 % whoever threw: not a measure of the
    throw, kept for comparison with the study's figure), ``speed_rank_correlation`` (Spearman, hand
    peak speeds vs assisted ball speeds;
    ``speed_rank_correlation_stages`` splits it: hand vs the intended robot speed, and that vs
    the assisted ball's speed; ``hand_to_launch`` is the rank against the launch speeds),
    ``target_distance_m`` (median and worst per mode), ``counts`` and ``checks`` (each bar with
    its value and whether it holds), ``ball_lost_before_assist`` (the trials whose ball
    left the head before the assistance could act, in both modes: left out of every figure and
    counted, see :attr:`TrialResult.ball_lost_before_assist`), ``ball_never_loaded`` (the trials
    whose ball never went into the head: left out and counted, see
    :attr:`TrialResult.ball_never_loaded`).
    """
    plan_dir, plan_speed, plan_launch = [], [], []
    hand_dir: dict[str, list[float]] = {"manual": [], "assist": []}
    hand_speed: dict[str, list[float]] = {"manual": [], "assist": []}
    hand_launch: dict[str, list[float]] = {"manual": [], "assist": []}
    target: dict[str, list[float]] = {"manual": [], "assist": []}
    thrown = {"manual": 0, "assist": 0}
    operator_speeds, intended_speeds, assisted_speeds, launch_speeds = [], [], [], []
    accepted = 0
    lost = [r.trial.name for r in results if r.ball_lost_before_assist]
    not_loaded = [r.trial.name for r in results if r.ball_never_loaded]
    for result in results:
        if result.ball_lost_before_assist or result.ball_never_loaded:
            continue  # the wind-up's ball, or no ball at all: nothing to compare (counted)
        hand = result.trial.hand
        for mode, outcome in (("manual", result.manual), ("assist", result.assist)):
            if outcome is None or not outcome.is_thrown:
                continue
            thrown[mode] += 1
            hand_dir[mode].append(angle_difference_deg(outcome.azimuth_deg, hand.azimuth_deg))
            intended = result.intended_speed_mps
            if math.isfinite(intended) and intended > 0:
                hand_speed[mode].append(100.0 * (outcome.speed_mps / intended - 1.0))
                if math.isfinite(outcome.launch_speed_mps):
                    hand_launch[mode].append(100.0 * (outcome.launch_speed_mps / intended - 1.0))
            target[mode].append(result.target_distance_m(mode))
        assist = result.assist
        if assist is not None and assist.plan_outcome == "accepted":
            accepted += 1
        if assist is not None and assist.is_thrown and math.isfinite(result.plan_azimuth_deg):
            plan_dir.append(angle_difference_deg(assist.azimuth_deg, result.plan_azimuth_deg))
            plan_speed.append(100.0 * (assist.speed_mps / result.plan_speed_mps - 1.0))
            plan_launch.append(100.0 * (assist.launch_speed_mps / result.plan_launch_speed_mps - 1))
        if assist is not None and assist.is_thrown:
            operator_speeds.append(hand.peak_speed_mps)
            intended_speeds.append(result.intended_speed_mps)
            assisted_speeds.append(assist.speed_mps)
            launch_speeds.append(assist.launch_speed_mps)
    rank = spearman(operator_speeds, assisted_speeds)
    # where the order is lost: the forecast and the speed mapping (hand -> the robot speed the
    # plan was asked for), or the throw and its measure (that speed -> the ball's mean speed)
    rank_stages = {
        "hand_to_intended": spearman(operator_speeds, intended_speeds),
        "intended_to_assisted": spearman(intended_speeds, assisted_speeds),
        # not a check: the same with the launch speed instead of the study's mean speed from
        # release to landing, which also depends on the direction (a ball thrown down gains
        # 11-32 % on its way): what the flight adds to the rank's noise
        "hand_to_launch": spearman(operator_speeds, launch_speeds),
    }
    summary: dict[str, Any] = {
        "counts": {
            "trials": len(results),
            "manual_thrown": thrown["manual"],
            "assist_thrown": thrown["assist"],
            "plans_accepted": accepted,
            "replans_accepted": sum(
                r.assist is not None and r.assist.replan_outcome == "accepted" for r in results
            ),
            "assist_compared_with_plan": len(plan_dir),
            "ball_lost_before_assist": len(lost),
            "ball_never_loaded": len(not_loaded),
        },
        "ball_lost_before_assist": lost,
        "ball_never_loaded": not_loaded,
        "assist_vs_plan": {
            "direction_deg": _stats(plan_dir),
            "speed_pct": _stats(plan_speed),
            "launch_speed_pct": _stats(plan_launch),
        },
        "assist_vs_hand": {
            "direction_deg": _stats(hand_dir["assist"]),
            "launch_speed_pct": _stats(hand_launch["assist"]),
            "speed_pct": _stats(hand_speed["assist"]),
        },
        "manual_vs_hand": {
            "direction_deg": _stats(hand_dir["manual"]),
            "launch_speed_pct": _stats(hand_launch["manual"]),
            "speed_pct": _stats(hand_speed["manual"]),
        },
        "speed_rank_correlation": rank,
        "speed_rank_correlation_stages": rank_stages,
        "target_distance_m": {
            "manual": _stats(target["manual"]),
            "assist": _stats(target["assist"]),
        },
    }
    summary["checks"] = _checks(summary)
    return summary


def _checks(summary: dict[str, Any]) -> dict[str, dict[str, Any]]:
    t = THRESHOLDS
    plan = summary["assist_vs_plan"]
    manual_dir = summary["manual_vs_hand"]["direction_deg"]["median"]
    assist_dir = summary["assist_vs_hand"]["direction_deg"]["median"]

    def at_most(value: float, bound: float) -> dict[str, Any]:
        return {"value": value, "bound": bound, "holds": bool(value <= bound)}

    rank = summary["speed_rank_correlation"]
    return {
        "plan_direction_median_deg": at_most(
            plan["direction_deg"]["median"], t["plan_direction_median_deg"]
        ),
        "plan_direction_worst_deg": at_most(
            plan["direction_deg"]["worst"], t["plan_direction_worst_deg"]
        ),
        "plan_speed_median_pct": at_most(plan["speed_pct"]["median"], t["plan_speed_median_pct"]),
        "plan_speed_worst_pct": at_most(plan["speed_pct"]["worst"], t["plan_speed_worst_pct"]),
        "hand_direction_median_deg": at_most(assist_dir, t["hand_direction_median_deg"]),
        "manual_clearly_worse": {
            "value": manual_dir,
            "bound": assist_dir,
            "holds": bool(manual_dir > 2.0 * assist_dir),
        },
        "speed_rank_correlation": {
            "value": rank,
            "bound": t["speed_rank_correlation_min"],
            "holds": bool(rank >= t["speed_rank_correlation_min"]),
        },
    }
