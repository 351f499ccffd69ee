"""The person's forecast model: which of the forecast's variants suits their way of throwing,
picked on their practice throws by how well it forecasts them once corrected.

The chain forecast can run the arm on one minimum-jerk clock (``chain_clocks`` 1), on two
coupled clocks for a distal lag (2), or choose per throw (0, the default: the two clocks give
the direction where they explain the angles better). Which one forecasts a person best is not
seen in one throw: a lagging elbow makes the one-clock speed miss by a fraction that is much
the person's own, and the two-clock fit can be right in direction and scatter in speed. Five
practice throws can tell, once the person's correction
(:mod:`throwopt.operator.calibrate_correct`) is applied, since a constant bias is what the
correction removes. So :func:`select_model` fits the correction for each candidate and judges
each by its **held-out** score: every practice throw forecast by the candidate and corrected
by the correction fitted on the other throws only (``CorrectionFit.score_with``, in units of
the bar; a throw missed or forecast after its peak scores
:data:`~throwopt.operator.calibrate_select.MISS_SCORE`).

A candidate replaces the current model when its held-out score is lower by at least the
margin and it forecasts no fewer held-out throws within the bar; of several, the lowest
score. Each candidate costs one detector run over the practice throws.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from throwopt.operator.calibrate_correct import CorrectionFit, fit_correction
from throwopt.operator.calibrate_select import ThrowTarget
from throwopt.operator.config import DetectorConfig

__all__ = ["MODEL_CANDIDATES", "ModelSelection", "select_model"]

#: The forecast models tried besides the current one: ``(name, DetectorConfig settings)``.
MODEL_CANDIDATES: tuple[tuple[str, Mapping[str, Any]], ...] = (
    ("one clock", {"chain_clocks": 1}),
    ("two clocks", {"chain_clocks": 2}),
)


@dataclass(frozen=True, slots=True)
class ModelSelection:
    """What :func:`select_model` kept.

    Attributes:
        settings: The kept model's ``DetectorConfig`` settings (empty: the current model).
        correction: The correction fitted with the kept model.
        trials: ``(name, held-out score, held-out throws within the bar, kept)`` of the
            current model (``"current"``) and of each candidate tried.
    """

    settings: dict[str, Any]
    correction: CorrectionFit
    trials: tuple[tuple[str, float, int, bool], ...]

    def to_json(self) -> dict[str, Any]:
        """The selection as JSON (``throwopt calibrate --json``'s ``model``)."""
        return {
            "settings": dict(self.settings),
            "trials": [
                {"model": n, "held_out_score": s, "within_bar": c, "kept": k}
                for n, s, c, k in self.trials
            ],
        }


def _held_out(fit: CorrectionFit) -> tuple[float, int]:
    """A correction fit's held-out score and count within the bar (NaN score: too few first
    forecasts to fit on, as bad as every throw missed)."""
    score = fit.score_with
    return (score if math.isfinite(score) else math.inf), fit.within_with


def select_model(
    targets: Sequence[ThrowTarget],
    config: DetectorConfig,
    margin: float,
    candidates: Sequence[tuple[str, Mapping[str, Any]]] = MODEL_CANDIDATES,
    correct: Callable[[Sequence[ThrowTarget], DetectorConfig], CorrectionFit] = fit_correction,
) -> ModelSelection:
    """The forecast model the person's practice throws ``targets`` are forecast best with, on
    top of ``config`` (the settings calibration kept), and its correction (the module
    docstring). ``margin``: how much lower a candidate's held-out score must be (bar units).
    A candidate whose settings ``config`` already has, or that names a field
    ``DetectorConfig`` lacks, is not tried. ``correct``: fits the correction of a model (the
    practice throws, the model's configuration), :func:`fit_correction` but in tests."""
    known = {item.name for item in dataclasses.fields(DetectorConfig)}
    current = correct(targets, config)
    reference_score, reference_within = _held_out(current)
    tried: list[tuple[str, dict[str, Any], CorrectionFit]] = []
    for name, settings in candidates:
        changes = dict(settings)
        if not changes or any(key not in known for key in changes):
            continue
        if all(getattr(config, key) == value for key, value in changes.items()):
            continue
        tried.append((name, changes, correct(targets, dataclasses.replace(config, **changes))))

    def passes(fit: CorrectionFit) -> bool:
        score, within = _held_out(fit)
        return score < math.inf and score <= reference_score - margin and within >= reference_within

    passing = [item for item in tried if passes(item[2])]
    winner = min(passing, key=lambda item: _held_out(item[2])[0]) if passing else None
    trials = [("current", current.score_with, current.within_with, winner is None)]
    for item in tried:
        trials.append((item[0], item[2].score_with, item[2].within_with, item is winner))
    if winner is None:
        return ModelSelection({}, current, tuple(trials))
    return ModelSelection(dict(winner[1]), winner[2], tuple(trials))
