"""Which fitted settings a profile keeps: each is tried with the detector on the practice throws
themselves, and kept only when it forecasts them clearly better than the defaults.

A setting measured on five throws can be measured well and still hurt the forecast: the priors
act on the forecast's fitted joint chain, not on the quantity the calibration measures (the
elbow's smallest flexion after the peak is not the asymptote a minimum-jerk fit ends at), and
a forward direction read off one still arm can sit 30 deg away from where the person throws.
So :func:`select_settings` runs :class:`~throwopt.operator.intent.ThrowDetector` over each
practice throw (the stretch from :data:`LEAD_IN_S` before its peak to :data:`TAIL_S` after it, the frames
built once: :meth:`ThrowTarget.of`)
and scores its first forecast against the throw's measured peak speed and direction
(:func:`throw_score`). Starting from the defaults, it tries the forward-direction candidates,
then the fitted start rules (they only ever raise a threshold, which keeps other motions further
from starting a throw, but a raised one can cost the lead or miss a slower throw), then each
group of fitted priors in turn, keeping a group only when it lowers the mean score by at least a margin, forecasts more throws within the bar and makes no single
throw much worse (a change the five throws do not clearly support stays at the default: the
estimate is shrunk all the way back).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from throwopt.operator.config import DetectorConfig
from throwopt.operator.events import ThrowStarted
from throwopt.operator.forecast import Forecast
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.recording import ArmFrame, Recording

__all__ = [
    "BAR_AZIMUTH_DEG",
    "BAR_SPEED",
    "LEAD_IN_S",
    "MAX_WORSE",
    "MIN_LEAD_S",
    "MISS_SCORE",
    "TAIL_S",
    "Selection",
    "ThrowTarget",
    "first_forecast",
    "select_settings",
    "throw_score",
]

#: The bar a forecast is scored against: relative peak-speed error, azimuth error [deg].
BAR_SPEED = 0.10
BAR_AZIMUTH_DEG = 3.0
#: The score of a throw missed, detected twice, or forecast too late (in units of the bar).
MISS_SCORE = 3.0
#: A first forecast needs this lead before the peak [s] (or a quarter of the throw's ``T``).
MIN_LEAD_S = 0.03
#: The detector runs from this long before a practice throw's peak ... [s]
LEAD_IN_S = 0.7
#: ... to this long after it [s].
TAIL_S = 0.3


@dataclass(frozen=True, slots=True)
class ThrowTarget:
    """A practice throw as the forecast is judged on it: the time [s], peak hand speed [m/s]
    and fast-phase azimuth (recording frame) [deg] of its measured peak, its duration ``T``
    [s], the frames the detector runs over (:meth:`of`) and the fast phase's elevation [deg]
    (NaN: not measured)."""

    t_peak_s: float
    peak_speed_mps: float
    azimuth_deg: float
    duration_s: float
    frames: tuple[ArmFrame, ...]
    elevation_deg: float = math.nan

    @classmethod
    def of(
        cls,
        recording: Recording,
        t_peak_s: float,
        peak_speed_mps: float,
        azimuth_deg: float,
        duration_s: float,
        elevation_deg: float = math.nan,
    ) -> ThrowTarget:
        """The throw peaking at ``t_peak_s`` in ``recording``, with the frames from
        :data:`LEAD_IN_S` before its peak to :data:`TAIL_S` after it."""
        piece = recording.between(t_peak_s - LEAD_IN_S, t_peak_s + TAIL_S)
        return cls(
            t_peak_s, peak_speed_mps, azimuth_deg, duration_s, tuple(piece.frames()), elevation_deg
        )


@dataclass(frozen=True, slots=True)
class Selection:
    """What :func:`select_settings` kept: the settings (``DetectorConfig`` field names), the
    mean score of the defaults and of the kept settings, each trial as ``(name, score,
    within-bar count, kept)``."""

    settings: dict[str, Any]
    default_score: float
    score: float
    trials: tuple[tuple[str, float, int, bool], ...]


def _wrap_deg(angle_deg: float) -> float:
    return (angle_deg + 180.0) % 360.0 - 180.0


def first_forecast(
    target: ThrowTarget, config: DetectorConfig, *, is_lead_required: bool = True
) -> Forecast | None:
    """The detector's first forecast of ``target`` with ``config``; None when the throw is
    missed, detected more than once, or first forecast less than the lead before its peak
    (:data:`MIN_LEAD_S`, or a quarter of its ``T``; ``is_lead_required`` False: at or after
    its peak)."""
    detector = ThrowDetector(config)
    starts: list[ThrowStarted] = []
    for frame in target.frames:
        for event in detector.update(frame):
            if isinstance(event, ThrowStarted):
                starts.append(event)
    near = [s for s in starts if target.t_peak_s - 0.5 <= s.t_s <= target.t_peak_s + 0.05]
    if len(near) != 1:
        return None
    forecast = near[0].forecast
    lead = target.t_peak_s - forecast.t_s
    need = min(MIN_LEAD_S, 0.25 * target.duration_s) if is_lead_required else 0.0
    if not (lead >= need and lead > 0.0):
        return None
    return forecast


def throw_score(target: ThrowTarget, config: DetectorConfig) -> float:
    """The first forecast's error on ``target`` in units of the bar: the larger of the speed
    error over :data:`BAR_SPEED` and the azimuth error over :data:`BAR_AZIMUTH_DEG` (at most
    :data:`MISS_SCORE`); :data:`MISS_SCORE` when the throw is missed, detected more than once,
    or first forecast less than the lead before its peak (:func:`first_forecast`)."""
    forecast = first_forecast(target, config)
    if forecast is None:
        return MISS_SCORE
    speed = abs(forecast.peak_speed_mps / target.peak_speed_mps - 1.0) / BAR_SPEED
    azimuth = abs(_wrap_deg(forecast.azimuth_deg - target.azimuth_deg)) / BAR_AZIMUTH_DEG
    score = max(speed, azimuth)
    return min(score, MISS_SCORE) if math.isfinite(score) else MISS_SCORE


#: A change is refused when it makes any one practice throw's score worse by more than this.
MAX_WORSE = 1.0


def _evaluate(targets: Sequence[ThrowTarget], config: DetectorConfig) -> list[float]:
    return [throw_score(t, config) for t in targets]


def _mean(scores: Sequence[float]) -> float:
    return sum(scores) / len(scores)


def _within(scores: Sequence[float]) -> int:
    return sum(s <= 1.0 for s in scores)


def _better(trial: Sequence[float], current: Sequence[float], margin: float, *, gain: bool) -> bool:
    """Whether ``trial``'s scores beat ``current``'s: a mean lower by at least ``margin``, no
    throw worse by more than :data:`MAX_WORSE`, and more throws within the bar (``gain``
    False: no fewer)."""
    gained = _within(trial) - _within(current)
    return (
        _mean(trial) <= _mean(current) - margin
        and gained >= (1 if gain else 0)
        and max(a - b for a, b in zip(trial, current, strict=True)) <= MAX_WORSE
    )


def select_settings(
    targets: Sequence[ThrowTarget],
    base: DetectorConfig,
    forward_candidates: Sequence[float],
    groups: Sequence[tuple[str, Mapping[str, Any], float]],
) -> Selection:
    """The settings a profile keeps (the module docstring).

    Args:
        targets: The practice throws.
        base: The defaults.
        forward_candidates: Forward directions to try [deg] (recording frame), besides
            ``base.forward_azimuth_deg``; the best is kept when it lowers the mean score by at
            least the largest group margin, forecasts no fewer throws within the bar and makes
            no throw's score worse by more than :data:`MAX_WORSE`.
        groups: ``(name, settings, margin)``, tried one after the other on top of what was
            kept: a group is kept when it lowers the mean score by at least ``margin``,
            forecasts more throws within the bar, and makes no throw's score worse by more
            than :data:`MAX_WORSE` (``margin`` 0: when it raises neither the mean score nor
            the count of throws outside the bar).
    """
    known = {item.name for item in dataclasses.fields(DetectorConfig)}
    settings: dict[str, Any] = {}
    config = base
    best = _evaluate(targets, config)
    default_score = _mean(best)
    trials: list[tuple[str, float, int, bool]] = [("defaults", default_score, _within(best), True)]
    forward_margin = max((m for _, _, m in groups), default=0.1)
    forward_best: tuple[list[float], float] | None = None
    for azimuth in forward_candidates:
        if abs(_wrap_deg(azimuth - base.forward_azimuth_deg)) < 0.5:
            continue
        scores = _evaluate(targets, dataclasses.replace(config, forward_azimuth_deg=azimuth))
        keep = _better(scores, best, forward_margin, gain=False)
        trials.append((f"forward {azimuth:+.1f} deg", _mean(scores), _within(scores), keep))
        if keep and (forward_best is None or _mean(scores) < _mean(forward_best[0])):
            forward_best = (scores, float(azimuth))
    if forward_best is not None:
        best, azimuth = forward_best
        config = dataclasses.replace(config, forward_azimuth_deg=azimuth)
        settings["forward_azimuth_deg"] = azimuth
    for name, group, margin in groups:
        changes = {k: v for k, v in group.items() if k in known}
        if not changes:
            continue
        trial = dataclasses.replace(config, **changes)
        scores = _evaluate(targets, trial)
        keep = _better(scores, best, margin, gain=margin > 0.0)
        trials.append((name, _mean(scores), _within(scores), keep))
        if keep:
            best, config = scores, trial
            settings.update(changes)
    return Selection(settings, default_score, _mean(best), tuple(trials))
