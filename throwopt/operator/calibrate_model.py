"""The person's forecast model: which of the forecast's variants suits their way of throwing,
picked on their practice throws by how well it forecasts them once corrected.

The chain forecast can run the arm on one minimum-jerk clock (``chain_clocks`` 1), on two
coupled clocks for a distal lag (2), or choose per throw (0, the default: the two clocks give
the direction where they explain the angles better, and half the peak speed; with
``chain_two_clock_speed_weight`` 0 the one clock's speed and time stay). Which one
forecasts a person best is not seen in one throw: a lagging elbow makes the one-clock speed
miss by a fraction that is much the person's own, and the two-clock fit can be right in
direction and scatter in speed. Five practice throws can tell, once the person's correction
(:mod:`throwopt.operator.calibrate_correct`) is applied, since a constant bias is what the
correction removes. So :func:`select_model` fits the correction for each candidate and judges
each by its **held-out** score: every practice throw forecast by the candidate and corrected
by the correction fitted on the other throws only (``CorrectionFit.score_with``, in units of
the bar; a throw missed or forecast after its peak scores
:data:`~throwopt.operator.calibrate_select.MISS_SCORE`).

A candidate replaces the current model when its held-out score is lower by at least the
margin and it forecasts no fewer held-out throws within the bar, and when it is no later:
its timely score (below) no higher and no fewer throws within the bar in time than the
current model's; of several, the lowest score. Each candidate costs one detector run over
the practice throws, one more where it passes the held-out test (and the current model one,
once).

Then the person's **timing** (:data:`TIMING_CANDIDATES`): the first forecast's gate
(:mod:`throwopt.operator.firstgate`) waits until the predicted peak is near, because an
unsettled fit is off; but a person's early forecasts can be off by a bias of their own (a
lagging elbow makes the one-clock speed run high by much the same fraction on each throw), and
the correction removes a bias. So each gate setting that issues the first forecast earlier is
fitted its own correction and judged by the **timely** held-out score
(:func:`timely_score`): the held-out score with a throw whose first forecast comes less than
the lead before its peak (:data:`~throwopt.operator.calibrate_select.MIN_LEAD_S`, or a quarter
of its ``T``) scored as a miss, since a plan needs that lead. It is kept by the same rule (lower
by the margin, no fewer throws within the bar), against the kept model's timely score, and only
where that score is finite (too few practice throws forecast before their peak judge no
timing). Each costs two detector runs over the practice throws.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from throwopt.operator.calibrate_correct import (
    MIN_CORRECTED_THROWS,
    CorrectionFit,
    fit_correction,
    leave_one_out_medians,
)
from throwopt.operator.calibrate_select import (
    BAR_AZIMUTH_DEG,
    BAR_SPEED,
    MIN_LEAD_S,
    MISS_SCORE,
    ThrowTarget,
    first_forecast,
)
from throwopt.operator.config import DetectorConfig

__all__ = [
    "MODEL_CANDIDATES",
    "TIMING_CANDIDATES",
    "ModelSelection",
    "select_model",
    "timely_score",
]

#: The forecast models tried besides the current one: ``(name, DetectorConfig settings)``.
MODEL_CANDIDATES: tuple[tuple[str, Mapping[str, Any]], ...] = (
    ("one clock", {"chain_clocks": 1}),
    ("two clocks", {"chain_clocks": 2}),
    ("two clocks' direction, one clock's speed", {"chain_two_clock_speed_weight": 0.0}),
)
#: The first forecast's timings tried after the model: ``(name, DetectorConfig settings)``, gate
#: limits that let a forecast whose predicted peak is further ahead be issued (the default
#: ``first_forecast_max_early_lead_s`` is 50 ms).
TIMING_CANDIDATES: tuple[tuple[str, Mapping[str, Any]], ...] = (
    ("earlier first forecast", {"first_forecast_max_early_lead_s": 0.08}),
    ("earliest first forecast", {"first_forecast_max_early_lead_s": 0.12}),
)

Timely = Callable[[Sequence[ThrowTarget], DetectorConfig, CorrectionFit], tuple[float, int]]


@dataclass(frozen=True, slots=True)
class ModelSelection:
    """What :func:`select_model` kept.

    Attributes:
        settings: The kept model's ``DetectorConfig`` settings (empty: the current model).
        correction: The correction fitted with the kept model.
        trials: ``(name, held-out score, held-out throws within the bar, kept)`` of the
            current model (``"current"``) and of each candidate tried.
        timing_trials: ``(name, timely held-out score, throws within the bar in time,
            kept)`` of the kept model's timing (``"current"``) and of each timing tried
            (:data:`TIMING_CANDIDATES`; empty: none tried).
        in_time: ``(name, timely held-out score, throws within the bar in time)`` of the
            current model and of each candidate that passed the held-out test (empty: none
            did), the check that it is no later.
    """

    settings: dict[str, Any]
    correction: CorrectionFit
    trials: tuple[tuple[str, float, int, bool], ...]
    timing_trials: tuple[tuple[str, float, int, bool], ...] = ()
    in_time: tuple[tuple[str, float, int], ...] = ()

    def to_json(self) -> dict[str, Any]:
        """The selection as JSON (``throwopt calibrate --json``'s ``model``)."""
        return {
            "settings": dict(self.settings),
            "trials": [
                {"model": n, "held_out_score": s, "within_bar": c, "kept": k}
                for n, s, c, k in self.trials
            ],
            "timing_trials": [
                {"timing": n, "timely_score": s, "within_bar_in_time": c, "kept": k}
                for n, s, c, k in self.timing_trials
            ],
            "in_time": [
                {"model": n, "timely_score": s, "within_bar_in_time": c} for n, s, c in self.in_time
            ],
        }


def _held_out(fit: CorrectionFit) -> tuple[float, int]:
    """A correction fit's held-out score and count within the bar (NaN score: too few first
    forecasts to fit on, as bad as every throw missed)."""
    score = fit.score_with
    return (score if math.isfinite(score) else math.inf), fit.within_with


def timely_score(
    targets: Sequence[ThrowTarget], config: DetectorConfig, fit: CorrectionFit
) -> tuple[float, int]:
    """The timely held-out score of ``config`` on the practice throws ``targets`` (in units of
    the bar) and how many of them it forecasts within the bar in time: each throw's first
    forecast with ``config``, corrected by the median of the *other* throws' misses in the
    components ``fit`` kept (``forecast_speed_scale``, ``forecast_azimuth_offset_deg``), scores
    the larger of its speed and azimuth errors over the bar, at most
    :data:`~throwopt.operator.calibrate_select.MISS_SCORE`; a throw missed, detected twice or
    first forecast less than :data:`~throwopt.operator.calibrate_select.MIN_LEAD_S` (or a
    quarter of its ``T``) before its peak scores the miss. Infinite with fewer than
    :data:`~throwopt.operator.calibrate_correct.MIN_CORRECTED_THROWS` first forecasts."""
    if not targets:
        return math.inf, 0
    forecasts = [first_forecast(t, config, is_lead_required=False) for t in targets]
    pairs = [(t, f) for t, f in zip(targets, forecasts, strict=True) if f is not None]
    if len(pairs) < MIN_CORRECTED_THROWS:
        return math.inf, 0
    log_ratio = np.array([math.log(t.peak_speed_mps / f.peak_speed_mps) for t, f in pairs])
    azimuth = np.array([t.azimuth_deg - f.azimuth_deg for t, f in pairs])
    azimuth = (azimuth + 180.0) % 360.0 - 180.0
    if "forecast_speed_scale" in fit.settings:
        log_ratio = log_ratio - leave_one_out_medians(log_ratio)
    if "forecast_azimuth_offset_deg" in fit.settings:
        azimuth = (azimuth - leave_one_out_medians(azimuth) + 180.0) % 360.0 - 180.0
    speed_bar = np.abs(np.exp(-log_ratio) - 1.0) / BAR_SPEED
    azimuth_bar = np.abs(azimuth) / BAR_AZIMUTH_DEG
    scores = np.minimum(np.maximum(speed_bar, azimuth_bar), MISS_SCORE)
    late = np.array(
        [t.t_peak_s - f.t_s < min(MIN_LEAD_S, 0.25 * t.duration_s) for t, f in pairs], dtype=bool
    )
    scores[late | ~np.isfinite(scores)] = MISS_SCORE
    total = float(np.sum(scores)) + MISS_SCORE * (len(targets) - len(pairs))
    return total / len(targets), int(np.count_nonzero(scores <= 1.0))


def _is_better(trial: tuple[float, int], reference: tuple[float, int], margin: float) -> bool:
    """Whether a trial's (score, within) beats the reference's: a finite score lower by at
    least ``margin`` and no fewer throws within the bar."""
    score, within = trial
    return score < math.inf and score <= reference[0] - margin and within >= reference[1]


def _is_no_later(trial: tuple[float, int], reference: tuple[float, int]) -> bool:
    """Whether a trial's timely (score, within) is no worse than the reference's."""
    return trial[0] <= reference[0] and trial[1] >= reference[1]


def _untried(config: DetectorConfig, settings: Mapping[str, Any], known: set[str]) -> bool:
    """Whether ``settings`` are worth a trial on top of ``config``: all fields
    ``DetectorConfig`` has, and not all already ``config``'s."""
    changes = dict(settings)
    if not changes or any(key not in known for key in changes):
        return False
    return not all(getattr(config, key) == value for key, value in changes.items())


def select_model(
    targets: Sequence[ThrowTarget],
    config: DetectorConfig,
    margin: float,
    candidates: Sequence[tuple[str, Mapping[str, Any]]] = MODEL_CANDIDATES,
    correct: Callable[[Sequence[ThrowTarget], DetectorConfig], CorrectionFit] = fit_correction,
    timings: Sequence[tuple[str, Mapping[str, Any]]] = TIMING_CANDIDATES,
    timely: Timely = timely_score,
) -> ModelSelection:
    """The forecast model the person's practice throws ``targets`` are forecast best with, on
    top of ``config`` (the settings calibration kept), then the first forecast's timing, and
    the correction of the two (the module docstring). ``margin``: how much lower a
    candidate's held-out score must be (bar units). A candidate whose settings ``config``
    already has, or that names a field ``DetectorConfig`` lacks, is not tried. ``correct``:
    fits the correction of a model (the practice throws, the model's configuration),
    :func:`fit_correction` but in tests; ``timely``: a configuration's timely held-out score
    and count with its correction, :func:`timely_score` but in tests; ``timings``: the
    timings tried (none: the model alone)."""
    known = {item.name for item in dataclasses.fields(DetectorConfig)}
    current = correct(targets, config)
    reference = _held_out(current)
    tried: list[tuple[str, dict[str, Any], CorrectionFit]] = [
        (name, dict(settings), correct(targets, dataclasses.replace(config, **settings)))
        for name, settings in candidates
        if _untried(config, settings, known)
    ]
    passing = [item for item in tried if _is_better(_held_out(item[2]), reference, margin)]
    in_time: list[tuple[str, float, int]] = []
    # the timely scores already known (by model name), so the timing step does not run the
    # detector over the practice throws again for the model it keeps
    timely_of: dict[str, tuple[float, int]] = {}
    if passing:
        # and no worse in time: a model whose forecasts are better but later leaves a plan
        # less time (a lagging elbow's one clock: its first forecasts 9-15 ms before the peak)
        timely_of["current"] = timely(targets, config, current)
        in_time.append(("current", *timely_of["current"]))
        no_later = []
        for item in passing:
            timely_of[item[0]] = timely(targets, dataclasses.replace(config, **item[1]), item[2])
            in_time.append((item[0], *timely_of[item[0]]))
            if _is_no_later(timely_of[item[0]], timely_of["current"]):
                no_later.append(item)
        passing = no_later
    winner = min(passing, key=lambda item: _held_out(item[2])[0]) if passing else None
    trials = [("current", current.score_with, current.within_with, winner is None)]
    for item in tried:
        trials.append((item[0], item[2].score_with, item[2].within_with, item is winner))
    kept: dict[str, Any] = dict(winner[1]) if winner is not None else {}
    correction = winner[2] if winner is not None else current
    model = dataclasses.replace(config, **kept) if kept else config
    timed = [
        (name, dict(settings), correct(targets, dataclasses.replace(model, **settings)))
        for name, settings in timings
        if _untried(model, settings, known)
    ]
    if not timed:
        return ModelSelection(kept, correction, tuple(trials), (), tuple(in_time))
    kept_name = "current" if winner is None else winner[0]
    on_time = timely_of[kept_name] if kept_name in timely_of else timely(targets, model, correction)
    scored = [
        (item, timely(targets, dataclasses.replace(model, **item[1]), item[2])) for item in timed
    ]
    # an earlier timing is kept against a timing the practice throws could judge: where too
    # few of them were first forecast before their peak, a lower score is no evidence
    better = [
        pair
        for pair in scored
        if math.isfinite(on_time[0]) and _is_better(pair[1], on_time, margin)
    ]
    timing = min(better, key=lambda pair: pair[1][0])[0] if better else None
    timing_trials = [("current", on_time[0], on_time[1], timing is None)]
    for item, (score, within) in scored:
        timing_trials.append((item[0], score, within, item is timing))
    if timing is None:
        return ModelSelection(kept, correction, tuple(trials), tuple(timing_trials), tuple(in_time))
    return ModelSelection(
        {**kept, **timing[1]}, timing[2], tuple(trials), tuple(timing_trials), tuple(in_time)
    )
