"""Families of synthetic operators: people of other sizes and throwing styles than the one-clock
operator of :func:`~throwopt.operator.synthetic.random_throw`, for judging a detector on people
it was not tuned on.

An operator of a family (:class:`FamilyOperator`) is drawn once, :func:`draw_operator`: their
body and recording (arm lengths: upper arm 0.24-0.36 m, forearm 0.22-0.32 m; 120, 240 or 360 Hz;
marker noise, dropouts, jitter), their way of throwing (a :class:`ThrowSpec` template: the style
fields the family sets) and their range of peak hand speeds. Their throws
(:func:`draw_throw`) vary around that style: azimuth -30..30 deg, a speed within their range,
release height, sideways curve, pause; the style's own parameters by +-10 %. Gentle throws use
a shorter wind-up (``ThrowSpec.excursion`` 0.8 at 3 m/s, 1 from 6 m/s on).

The families (:data:`FAMILIES`) and the parameter that makes each:

* ``one_clock``: all four joints on one minimum-jerk clock (no style parameter);
* ``distal_lag``: the upper arm leads, the yaw and elbow follow ``ThrowSpec.distal_lag_s`` =
  10-50 ms later and faster (``distal_duration_ratio`` 0.6-1.0);
* ``straight_line``: the hand on a straight Cartesian line, ``ThrowSpec.hand_path="line"``;
* ``curved_path``: the line bowed by ``ThrowSpec.path_bow_m`` = 5-15 cm, in a direction
  ``path_bow_angle_deg`` of -90..90 deg (up to either side);
* ``trunk_carry``: the trunk carries the shoulder ``ThrowSpec.shoulder_travel_m`` = 10-30 cm
  forward during the throw;
* ``marker_offset``: the marker clusters 2-6 deg off the bone
  (``OperatorSpec.ua_cluster_offset_deg``, ``fa_cluster_offset_deg``: random axes) and the
  elbow and hand markers 0.5-2 cm off the joint centres (``elbow_marker_offset_m``,
  ``hand_marker_offset_m``);
* ``slow_fast``: gentle tossers (3-5 m/s) and hard throwers (14-18 m/s), half each;
* ``mixed``: many styles and sizes, each operator a random combination of the above (but
  ``bent_elbow``);
* ``bent_elbow``: the elbow's extension ends at ``ThrowSpec.release_elbow_rad`` = 10-35 deg of
  flexion (the other families: 8.6 deg; the real pitches of ``shared/data/mocap``: 19-34 deg),
  one clock.

Every family but ``slow_fast`` draws each operator's speed range within 3-18 m/s (its low end
3-10 m/s, its high end at least 4 m/s above, at most 18). Sets are seeded
(:func:`family_set`): a seed gives the same operators and throws, and different seeds give
different operators (tune on one seed range, judge on another).

One operator's session as one recording (:func:`session_recording`, ``throwopt synthesize``):
their throws back to back, each starting with the hanging arm, as
:class:`throwopt.services.mocap.SyntheticSource` plays the one-clock operator.

A calibration session (:func:`practice_session`) is one operator's practice throws: the first
recording starts with the still hanging arm (``OperatorSpec.still_s``, 1 s); the others with
0.3 s of hanging only.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from throwopt.operator.recording import ArmFrame, Recording
from throwopt.operator.synthetic import (
    OperatorSpec,
    SyntheticRecording,
    ThrowSpec,
    random_operator,
)
from throwopt.operator.synthetic_non_throws import synthesize_non_throw
from throwopt.operator.synthetic_specs import ALL_NON_THROW_KINDS, ThrowTruth
from throwopt.operator.synthetic_throw import synthesize_throw

__all__ = [
    "FAMILIES",
    "NON_THROW_STREAM",
    "FamilyOperator",
    "FamilySession",
    "draw_operator",
    "draw_throw",
    "family_non_throws",
    "family_set",
    "operator_rng",
    "practice_session",
    "session_recording",
    "throws_of",
]

FAMILIES = (
    "one_clock",
    "distal_lag",
    "straight_line",
    "curved_path",
    "trunk_carry",
    "marker_offset",
    "slow_fast",
    "mixed",
    "bent_elbow",
)
#: Streams of the non-throw sets (:func:`family_non_throws`, and the calibrated operators' in
#: ``throwopt.benchmarks.detect_families``): fixed, so that a family added to
#: :data:`FAMILIES` leaves them as they are.
NON_THROW_STREAM = 8
#: The release elbow of every family but ``bent_elbow`` [rad] (not varied: the other families'
#: throws stay as they were drawn before it).
_DEFAULT_RELEASE_ELBOW_RAD = ThrowSpec().release_elbow_rad
#: Peak hand speeds the families span [m/s].
MIN_SPEED_MPS, MAX_SPEED_MPS = 3.0, 18.0
#: Still arm at the start of the later recordings of a practice session [s].
_LATER_STILL_S = 0.3


@dataclass(frozen=True, slots=True)
class FamilyOperator:
    """One operator of a family.

    Attributes:
        family: The family's name (:data:`FAMILIES`).
        operator: Body and recording.
        style: The throw template: the style fields (path, lags, bow, shoulder travel), the
            operator's usual release pitch [rad] and cocked yaw [rad].
        speed_range_mps: The operator's slowest and fastest peak hand speed [m/s].
    """

    family: str
    operator: OperatorSpec
    style: ThrowSpec
    speed_range_mps: tuple[float, float]


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _vector(rng: np.random.Generator, low: float, high: float) -> tuple[float, float, float]:
    x, y, z = _unit(rng) * rng.uniform(low, high)
    return (float(x), float(y), float(z))


def _body(rng: np.random.Generator) -> OperatorSpec:
    return random_operator(rng, upper_arm_m=(0.24, 0.36), forearm_m=(0.22, 0.32))


def _style(family: str, rng: np.random.Generator) -> dict[str, float | str]:
    if family == "distal_lag":
        return {
            "distal_lag_s": float(rng.uniform(0.01, 0.05)),
            "distal_duration_ratio": float(rng.uniform(0.6, 1.0)),
        }
    if family == "straight_line":
        return {"hand_path": "line"}
    if family == "curved_path":
        return {
            "hand_path": "line",
            "path_bow_m": float(rng.uniform(0.05, 0.15)),
            "path_bow_angle_deg": float(rng.uniform(-90.0, 90.0)),
        }
    if family == "trunk_carry":
        return {"shoulder_travel_m": float(rng.uniform(0.1, 0.3))}
    if family == "bent_elbow":
        return {"release_elbow_rad": float(np.radians(rng.uniform(10.0, 35.0)))}
    if family == "mixed":
        path = str(rng.choice(["one_clock", "distal_lag", "straight_line", "curved_path"]))
        style = _style(path, rng)
        if rng.random() < 0.5:
            style.update(_style("trunk_carry", rng))
        return style
    return {}


def _markers(operator: OperatorSpec, rng: np.random.Generator) -> OperatorSpec:
    return dataclasses.replace(
        operator,
        ua_cluster_offset_deg=_vector(rng, 2.0, 6.0),
        fa_cluster_offset_deg=_vector(rng, 2.0, 6.0),
        elbow_marker_offset_m=_vector(rng, 0.005, 0.02),
        hand_marker_offset_m=_vector(rng, 0.005, 0.02),
    )


def draw_operator(family: str, rng: np.random.Generator) -> FamilyOperator:
    """An operator of ``family`` drawn at random (the module docstring gives the ranges).

    Raises:
        ValueError: an unknown ``family``.
    """
    if family not in FAMILIES:
        raise ValueError(f"unknown operator family {family!r}; expected one of {FAMILIES}")
    operator = _body(rng)
    if family == "marker_offset" or (family == "mixed" and rng.random() < 0.5):
        operator = _markers(operator, rng)
    style = ThrowSpec(
        release_pitch_rad=float(rng.uniform(0.9, 1.6)),
        cocked_yaw_rad=float(rng.uniform(0.0, 0.6)),
        **_style(family, rng),  # type: ignore[arg-type]
    )
    if family == "slow_fast":
        speed_range = (3.0, 5.0) if rng.random() < 0.5 else (14.0, 18.0)
    else:
        low = float(rng.uniform(MIN_SPEED_MPS, 10.0))
        speed_range = (low, float(rng.uniform(min(low + 4.0, MAX_SPEED_MPS), MAX_SPEED_MPS)))
    return FamilyOperator(family, operator, style, speed_range)


def _jitter(rng: np.random.Generator, value: float) -> float:
    return float(value * rng.uniform(0.9, 1.1))


def draw_throw(person: FamilyOperator, rng: np.random.Generator) -> ThrowSpec:
    """One throw of ``person``: their style, varied (the module docstring says how)."""
    style = person.style
    speed = float(rng.uniform(*person.speed_range_mps))
    return dataclasses.replace(
        style,
        azimuth_deg=float(rng.uniform(-30.0, 30.0)),
        peak_speed_mps=speed,
        release_pitch_rad=float(np.clip(style.release_pitch_rad + rng.normal(0.0, 0.08), 0.8, 1.7)),
        cocked_yaw_rad=float(np.clip(style.cocked_yaw_rad + rng.normal(0.0, 0.08), -0.1, 0.7)),
        pause_s=float(rng.uniform(0.0, 0.15)),
        distal_lag_s=_jitter(rng, style.distal_lag_s),
        distal_duration_ratio=min(_jitter(rng, style.distal_duration_ratio), 1.0)
        if style.distal_duration_ratio != 1.0
        else 1.0,
        path_bow_m=_jitter(rng, style.path_bow_m),
        shoulder_travel_m=_jitter(rng, style.shoulder_travel_m),
        excursion=min(1.0, 0.6 + speed / 15.0),
        release_elbow_rad=style.release_elbow_rad
        if style.release_elbow_rad == _DEFAULT_RELEASE_ELBOW_RAD
        else _jitter(rng, style.release_elbow_rad),
    )


def _throw(
    person: FamilyOperator, operator: OperatorSpec, rng: np.random.Generator
) -> SyntheticRecording:
    """A throw of ``person``; a bowed line out of the arm's reach is drawn again with less bow."""
    spec = draw_throw(person, rng)
    for _ in range(6):
        try:
            return synthesize_throw(spec, operator, rng)
        except ValueError as exc:
            if spec.path_bow_m == 0.0 or "out of reach" not in str(exc):
                raise
            spec = dataclasses.replace(spec, path_bow_m=0.6 * spec.path_bow_m)
    return synthesize_throw(dataclasses.replace(spec, path_bow_m=0.0), operator, rng)


def practice_session(
    person: FamilyOperator, rng: np.random.Generator, n_throws: int = 5
) -> list[SyntheticRecording]:
    """``n_throws`` practice throws of ``person``, one recording each: the first starts with the
    still hanging arm (``still_s``), the others with 0.3 s of hanging."""
    later = dataclasses.replace(
        person.operator, still_s=min(_LATER_STILL_S, person.operator.still_s)
    )
    return [_throw(person, person.operator if k == 0 else later, rng) for k in range(n_throws)]


def throws_of(
    person: FamilyOperator, rng: np.random.Generator, n_throws: int
) -> list[SyntheticRecording]:
    """``n_throws`` throws of ``person`` (:func:`draw_throw`), each recording starting with the
    operator's ``still_s`` of hanging arm."""
    return [_throw(person, person.operator, rng) for _ in range(n_throws)]


@dataclass(frozen=True, slots=True)
class FamilySession:
    """One operator's throws back to back as one recording (:func:`session_recording`).

    Attributes:
        person: The operator.
        recording: The frames.
        truths: What the hand did in each throw, in the recording's time.
        specs: Each throw's parameters.
    """

    person: FamilyOperator
    recording: Recording
    truths: tuple[ThrowTruth, ...]
    specs: tuple[ThrowSpec, ...]


def session_recording(
    family: str, seed: int, index: int, n_throws: int, *, first_still_s: float | None = None
) -> FamilySession:
    """Operator ``index`` of ``family`` in the set of ``seed`` (the operators of
    :func:`family_set`) and ``n_throws`` throws of theirs back to back as one recording, each
    throw one frame period after the last one's final frame. The first throw starts with the
    operator's ``still_s`` of hanging arm (``first_still_s`` to change it), the others with
    0.3 s of hanging; between two throws the arm goes from the follow-through back to hanging
    within one frame, as in :class:`throwopt.services.mocap.SyntheticSource`.

    Raises:
        ValueError: an unknown ``family``, ``index < 0`` or ``n_throws < 1``.
    """
    if family not in FAMILIES:
        raise ValueError(f"unknown operator family {family!r}; expected one of {FAMILIES}")
    if index < 0 or n_throws < 1:
        raise ValueError(f"operator index {index} and {n_throws} throws: expected >= 0 and >= 1")
    rng = operator_rng(family, seed, index)
    person = draw_operator(family, rng)
    first = person.operator
    if first_still_s is not None:
        first = dataclasses.replace(first, still_s=float(first_still_s))
    later = dataclasses.replace(first, still_s=min(_LATER_STILL_S, person.operator.still_s))
    frames: list[ArmFrame] = []
    truths: list[ThrowTruth] = []
    specs: list[ThrowSpec] = []
    offset_s = 0.0
    for k in range(n_throws):
        throw = _throw(person, first if k == 0 else later, rng)
        shift = offset_s - float(throw.recording.t_s[0])
        frames += [dataclasses.replace(f, t_s=f.t_s + shift) for f in throw.recording.frames()]
        offset_s = frames[-1].t_s + 1.0 / throw.recording.rate_hz
        if throw.truth is not None and throw.throw is not None:
            truth = throw.truth
            truths.append(
                dataclasses.replace(
                    truth,
                    t_peak_s=truth.t_peak_s + shift,
                    fast_phase_s=(truth.fast_phase_s[0] + shift, truth.fast_phase_s[1] + shift),
                    t_onset_s=truth.t_onset_s + shift,
                )
            )
            specs.append(throw.throw)
    source = f"synthetic {family} operator {index} of seed {seed}, {n_throws} throws"
    recording = Recording.from_frames(frames, source=source)
    return FamilySession(person, recording, tuple(truths), tuple(specs))


def operator_rng(family: str, seed: int, index: int) -> np.random.Generator:
    """The random stream of operator ``index`` of ``family`` in the set of ``seed``: operators
    do not depend on how many throws the others made."""
    return np.random.default_rng([seed, FAMILIES.index(family), index])


def family_set(
    family: str, seed: int, *, n_operators: int = 8, n_throws_each: int = 4
) -> list[tuple[FamilyOperator, list[SyntheticRecording]]]:
    """Seeded: ``n_operators`` operators of ``family``, each with ``n_throws_each`` throws.

    Raises:
        ValueError: an unknown ``family``.
    """
    if family not in FAMILIES:
        raise ValueError(f"unknown operator family {family!r}; expected one of {FAMILIES}")
    out = []
    for index in range(n_operators):
        rng = operator_rng(family, seed, index)
        person = draw_operator(family, rng)
        out.append((person, throws_of(person, rng, n_throws_each)))
    return out


def family_non_throws(
    seed: int, *, n_each: int = 3, kinds: tuple[str, ...] = ALL_NON_THROW_KINDS
) -> list[SyntheticRecording]:
    """Seeded: ``n_each`` of each non-throw kind, by operators of the ``mixed`` family (sizes,
    rates, marker offsets; a rehearsal in the operator's own throwing style)."""
    rng = np.random.default_rng([seed, NON_THROW_STREAM])
    out = []
    for kind in kinds:
        for _ in range(n_each):
            person = draw_operator("mixed", rng)
            azimuth = float(rng.uniform(-30.0, 30.0))
            style = dataclasses.replace(person.style, azimuth_deg=azimuth)
            out.append(
                synthesize_non_throw(kind, person.operator, rng, azimuth_deg=azimuth, style=style)
            )
    return out
