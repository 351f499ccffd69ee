"""The experiment's trials: one operator input each, synthetic or a real pitch.

Synthetic trials are seeded operators (:mod:`throwopt.operator.synthetic`; the default seed is not
one any part was tuned on). Recorded trials are the real pitches in the project's shared data
folder beside the checkout (``shared/data/mocap/csv_throwaligned``, :data:`DEFAULT_MOCAP_DIR`) or
in another folder given, read in place (never copied into the project).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from throwopt.errors import RecordingError, ThrowoptError
from throwopt.operator.handpeak import HandMotion, hand_motion
from throwopt.operator.recording import DEFAULT_MOCAP_DIR, Recording, read_recording

__all__ = [
    "DEFAULT_SEED",
    "DEFAULT_TRIALS",
    "EvaluationError",
    "Trial",
    "recorded_trials",
    "synthetic_trials",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

#: The real recordings: the project's shared data folder beside the checkout
#: (``shared/data/mocap``), read in place, never copied.
#: Seed of the synthetic operators: no detector, speed map or planner setting was tuned on it.
DEFAULT_SEED = 20240607
#: Synthetic operators in ``throwopt evaluate``. The speed-rank check is a Spearman correlation,
#: and over 8 operators it is mostly luck of the draw: with the forecast's speed error (about
#: 3.4 % sd against the truth) it fell below 0.9 on 10 % of 120 seeds at 8 operators, 3 % at 16
#: (the forecast alone, against the measured hands; docs/handover.md).
DEFAULT_TRIALS = 16


class EvaluationError(ThrowoptError):
    """The experiment could not be set up (no trials, a bad trial count...)."""


@dataclass(frozen=True, slots=True)
class Trial:
    """One operator input, run once per mode.

    Attributes:
        name: Short label (``"syn-03"``, ``"cmu_124_01"``).
        kind: ``"synthetic"`` or ``"recorded"``.
        recording: The operator's arm.
        hand: What the hand actually did (the intent's truth).
    """

    name: str
    kind: str
    recording: Recording = field(repr=False)
    hand: HandMotion


def synthetic_trials(count: int, seed: int = DEFAULT_SEED) -> list[Trial]:
    """``count`` throws, each by a new random operator drawn from ``seed``.

    Raises:
        EvaluationError: ``count`` is negative.
    """
    from throwopt.operator.synthetic import random_operator, random_throw, synthesize_throw

    if count < 0:
        raise EvaluationError(f"synthetic trial count={count} must be >= 0")
    rng = np.random.default_rng(seed)
    trials = []
    for index in range(count):
        operator = random_operator(rng)
        made = synthesize_throw(random_throw(rng), operator, rng)
        recording = made.recording
        trials.append(Trial(f"syn-{index:02d}", "synthetic", recording, hand_motion(recording)))
    return trials


def recorded_trials(
    mocap_dir: str | Path | None = None, *, limit: int | None = None
) -> tuple[list[Trial], str | None]:
    """The real pitches of ``mocap_dir/csv_throwaligned`` (default :data:`DEFAULT_MOCAP_DIR`),
    read in place, at most ``limit`` of them.

    Returns the trials and a message when there are none (the folder is absent) or some files
    were left out because they cannot be read (each named with its error); else ``None``.
    """
    root = Path(mocap_dir) if mocap_dir is not None else DEFAULT_MOCAP_DIR
    folder = root / "csv_throwaligned"
    if not folder.is_dir():
        return [], f"no real recordings: {folder} is absent (skipped)"
    paths = sorted(folder.glob("*.csv"))
    if limit is not None:
        paths = paths[:limit]
    trials, unreadable = [], []
    for path in paths:
        try:
            recording = read_recording(path)
        except RecordingError as exc:  # one corrupt file does not cost the others
            logger.warning("left out %s", exc)
            unreadable.append(str(exc))
            continue
        trials.append(Trial(path.stem, "recorded", recording, hand_motion(recording)))
    notes = []
    if unreadable:
        notes.append(
            f"left out {len(unreadable)} unreadable recording(s): " + "; ".join(unreadable)
        )
    if not trials:
        notes.append(f"no real recordings: {folder} holds no readable CSV (skipped)")
    return trials, "; ".join(notes) or None
