"""The experiment's trials: one operator input each, synthetic, a real pitch or a recorded
teleop session's throw.

Synthetic trials are seeded operators (:mod:`throwopt.operator.synthetic`; the default seed is not
one any part was tuned on). Recorded trials are the real pitches in the project's shared data
folder beside the checkout (``shared/data/mocap/csv_throwaligned``, :data:`DEFAULT_MOCAP_DIR`) or
in another folder given, read in place (never copied into the project). Session trials are the
throws of folders written by ``throwopt teleop --record DIR`` (:func:`session_trials`): the
mocap the client received (``DIR/mocap.csv``), cut into one window per detected throw as
``throwopt simulate DIR`` cuts it (:func:`throwopt.sim.segments.throw_windows`), each window run
with the whole session's segment calibration (from its still start, else the ideal one).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from throwopt.errors import RecordingError, ThrowoptError
from throwopt.operator.config import DetectorConfig
from throwopt.operator.handpeak import HandMotion, hand_motion
from throwopt.operator.recording import DEFAULT_MOCAP_DIR, Recording, read_recording
from throwopt.operator.retarget import Calibration
from throwopt.sim.segments import throw_windows

__all__ = [
    "DEFAULT_SEED",
    "DEFAULT_TRIALS",
    "SESSION_MOCAP_FILE",
    "EvaluationError",
    "Trial",
    "read_session_mocap",
    "recorded_trials",
    "session_trials",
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
#: The mocap of a recorded teleop session, in its folder (``throwopt.services.session``).
SESSION_MOCAP_FILE = "mocap.csv"


class EvaluationError(ThrowoptError):
    """The experiment could not be set up (no trials, a bad trial count...)."""


@dataclass(frozen=True, slots=True)
class Trial:
    """One operator input, run once per mode.

    Attributes:
        name: Short label (``"syn-03"``, ``"cmu_124_01"``, ``"run1#2"``: a session's second
            throw).
        kind: ``"synthetic"``, ``"recorded"`` or ``"session"``.
        recording: The operator's arm.
        hand: What the hand actually did (the intent's truth).
        calibration: The operator's segment calibration (``None``: from the recording's own
            still start, else the ideal one; a session's throw carries the whole session's).
    """

    name: str
    kind: str
    recording: Recording = field(repr=False)
    hand: HandMotion
    calibration: Calibration | None = field(default=None, repr=False)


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


def session_trials(
    directories: Sequence[str | Path], *, detector_config: DetectorConfig | None = None
) -> tuple[list[Trial], list[str]]:
    """The throws of recorded teleop sessions (``teleop --record DIR``), one trial each, named
    ``DIR`` (a session of one throw) or ``DIR#k`` (its k-th of several), in the given order.

    Each session's mocap is cut into one window per throw the detector finds (with
    ``detector_config``, as the client and ``throwopt simulate`` do); the hand's truth is read
    in the window. A session that cannot be used (not a folder, no ``mocap.csv``, a corrupt
    one, no throw in it) is left out and named.

    Returns the trials and one line per session left out, naming it and why.
    """
    trials: list[Trial] = []
    left_out: list[str] = []
    for directory in directories:
        try:
            recording = read_session_mocap(directory)
        except ThrowoptError as exc:
            logger.warning("left out %s", exc)
            left_out.append(str(exc))
            continue
        windows = throw_windows(recording, detector_config)
        if len(windows) == 1 and not np.isfinite(windows[0].t_rules_s):
            message = f"session {directory}: no throw detected in its {SESSION_MOCAP_FILE}"
            logger.warning("left out %s", message)
            left_out.append(message)
            continue
        try:
            calibration = Calibration.from_still(recording)
        except RecordingError:
            calibration = Calibration.ideal()
        label = Path(directory).name or str(directory)
        for k, window in enumerate(windows):
            part = (
                recording if len(windows) == 1 else recording.between(window.start_s, window.stop_s)
            )
            name = label if len(windows) == 1 else f"{label}#{k + 1}"
            trials.append(Trial(name, "session", part, hand_motion(part), calibration))
    return trials, left_out


def read_session_mocap(directory: str | Path) -> Recording:
    """The mocap of a recorded teleop session ``directory`` (its ``mocap.csv``).

    Raises:
        EvaluationError: ``directory`` is not a folder, or holds no ``mocap.csv``.
        RecordingError: the ``mocap.csv`` is corrupt (the message names its line).
    """
    folder = Path(directory)
    if not folder.is_dir():
        raise EvaluationError(f"session {directory}: not a folder (give a `teleop --record` DIR)")
    path = folder / SESSION_MOCAP_FILE
    if not path.is_file():
        raise EvaluationError(
            f"session {directory}: no {SESSION_MOCAP_FILE} (not a recorded session, or the "
            "client received no mocap frame)"
        )
    recording = read_recording(path)
    if len(recording) < 2:
        raise EvaluationError(f"session {directory}: its {SESSION_MOCAP_FILE} holds no throw")
    return recording
