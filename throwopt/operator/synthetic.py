"""A synthetic operator with known truth: overhand throws and motions that must not trigger.

The arm is generated kinematically with the robot's own chain (``throwopt.operator.retarget``: pitch about
-y, roll about -x, yaw about -z, elbow about -y; zero = hanging) scaled to the operator's segment
lengths, so positions and segment quaternions are consistent by construction (unless the
operator's marker clusters sit off the bone: ``OperatorSpec.*_offset_*``). The shoulder is the
origin unless the trunk carries it (``ThrowSpec.shoulder_travel_m``). A throw towards azimuth
``a`` is the throw towards +x turned about the vertical through the shoulder by ``a``.

Every recording starts with ``still_s`` of the arm hanging still (calibration). An overhand throw
then has: a wind-up to the cocked pose (upper arm raised, elbow flexed, hand behind the elbow and
above the shoulder), a short pause, the fast phase (all joints along a minimum-jerk profile of
duration ``T``: the forearm whips over the top and the hand moves forward), and a follow-through
back towards hanging. ``T`` is chosen so that the hand's peak speed is the requested one. By
default all four joints share that one clock; ``ThrowSpec.distal_lag_s`` and
``distal_duration_ratio`` start the yaw and elbow later and make them faster (the
proximal-to-distal sequencing of real throws); ``ThrowSpec.hand_path="line"`` moves the hand
along a straight (or, with ``path_bow_m``, bowed) Cartesian line instead
(:mod:`throwopt.operator.synthetic_throw`). :func:`random_throw` draws one-clock joint paths; the
operator families of :mod:`throwopt.operator.synthetic_families` draw the other styles.

Truth (:class:`ThrowTruth`) is what the hand actually did, computed from the noise-free hand path
(the joint centre, in the world frame) sampled at 2 kHz: peak speed and its time, the onset, and
the azimuth/elevation of the hand's displacement over the fast phase (speed >= half the peak),
exactly as :func:`throwopt.operator.handpeak.hand_motion` reads a recording.

Then the recording is degraded: timestamp jitter, Gaussian marker noise, a small random rotation
on each quaternion, single-frame dropouts and occlusion bursts (NaN rows).

The pieces: :mod:`throwopt.operator.synthetic_specs` (the value objects),
:mod:`throwopt.operator.synthetic_motion` (kinematics, inverse kinematics, sampling),
:mod:`throwopt.operator.synthetic_throw` and :mod:`throwopt.operator.synthetic_non_throws`.
"""

from __future__ import annotations

import numpy as np

from throwopt.operator.synthetic_motion import arm, quats
from throwopt.operator.synthetic_non_throws import synthesize_non_throw
from throwopt.operator.synthetic_specs import (
    ALL_NON_THROW_KINDS,
    EVERYDAY_NON_THROW_KINDS,
    GENTLE_TOSS_MIN_SPEED_MPS,
    HAND_PATHS,
    NON_THROW_KINDS,
    ONSET_SPEED_FRACTION,
    REHEARSAL_MAX_SPEED_MPS,
    OperatorSpec,
    SyntheticRecording,
    ThrowSpec,
    ThrowTruth,
)
from throwopt.operator.synthetic_throw import synthesize_throw

__all__ = [
    "ALL_NON_THROW_KINDS",
    "EVERYDAY_NON_THROW_KINDS",
    "GENTLE_TOSS_MIN_SPEED_MPS",
    "HAND_PATHS",
    "NON_THROW_KINDS",
    "ONSET_SPEED_FRACTION",
    "REHEARSAL_MAX_SPEED_MPS",
    "OperatorSpec",
    "SyntheticRecording",
    "ThrowSpec",
    "ThrowTruth",
    "random_operator",
    "random_throw",
    "synthesize_non_throw",
    "synthesize_throw",
    "synthetic_set",
]


def _arm(q: np.ndarray, operator: OperatorSpec, azimuth_rad: float) -> tuple[np.ndarray, ...]:
    """Elbow, hand (n, 3) and upper-arm/forearm segment rotations (n, 3, 3) of joint angles
    (n, 4) [rad] for ``operator``'s segment lengths, turned by ``azimuth_rad``."""
    return arm(q, operator.upper_arm_m, operator.forearm_m, azimuth_rad)


def _quats(rotations: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z) of rotation matrices (n, 3, 3), the sign continuous."""
    return quats(rotations)


def random_operator(
    rng: np.random.Generator,
    *,
    upper_arm_m: tuple[float, float] = (0.26, 0.36),
    forearm_m: tuple[float, float] = (0.23, 0.31),
) -> OperatorSpec:
    """An operator drawn at random: arm lengths (uniform in the ranges given [m]), frame rate,
    noise, dropouts, jitter."""
    rate = float(rng.choice([120.0, 240.0, 360.0]))
    return OperatorSpec(
        upper_arm_m=float(rng.uniform(*upper_arm_m)),
        forearm_m=float(rng.uniform(*forearm_m)),
        rate_hz=rate,
        noise_m=float(rng.uniform(0.0, 0.002)),
        noise_deg=float(rng.uniform(0.0, 1.0)),
        dropout_probability=float(rng.uniform(0.0, 0.05)),
        burst_s=float(rng.choice([0.0, 0.0, 0.03])),
        jitter_s=float(rng.uniform(0.0, 0.3)) / rate,
    )


def random_throw(rng: np.random.Generator) -> ThrowSpec:
    """A throw drawn at random: azimuth, speed, release height, sideways curve, pause."""
    return ThrowSpec(
        azimuth_deg=float(rng.uniform(-30.0, 30.0)),
        peak_speed_mps=float(rng.uniform(11.0, 22.0)),
        release_pitch_rad=float(rng.uniform(0.9, 1.6)),
        cocked_yaw_rad=float(rng.uniform(0.0, 0.6)),
        pause_s=float(rng.uniform(0.0, 0.15)),
    )


def synthetic_set(
    seed: int, *, n_throws: int = 20, n_non_throws_each: int = 2
) -> list[SyntheticRecording]:
    """A seeded set: ``n_throws`` throws by random operators and ``n_non_throws_each`` of each
    non-throw kind. Different seeds give disjoint operators (tune on one, evaluate on another)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_throws):
        operator = random_operator(rng)
        out.append(synthesize_throw(random_throw(rng), operator, rng))
    for kind in NON_THROW_KINDS:
        for _ in range(n_non_throws_each):
            operator = random_operator(rng)
            azimuth = float(rng.uniform(-30.0, 30.0))
            out.append(synthesize_non_throw(kind, operator, rng, azimuth_deg=azimuth))
    return out
