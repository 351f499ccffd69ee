"""A synthetic operator with known truth: overhand throws and motions that must not trigger.

The arm is generated kinematically with the robot's own chain (``throwopt.operator.retarget``: pitch about
-y, roll about -x, yaw about -z, elbow about -y; zero = hanging) scaled to the operator's segment
lengths, so positions and segment quaternions are consistent by construction. The shoulder is
the origin. A throw towards azimuth ``a`` is the throw towards +x turned about the vertical
through the shoulder by ``a``.

Every recording starts with ``still_s`` of the arm hanging still (calibration). An overhand throw
then has: a wind-up to the cocked pose (upper arm raised, elbow flexed, hand behind the elbow and
above the shoulder), a short pause, the fast phase (all joints along a minimum-jerk profile of
duration ``T``: the forearm whips over the top and the hand moves forward), and a follow-through
back towards hanging. ``T`` is chosen so that the hand's peak speed is the requested one. By
default all four joints share that one clock; ``ThrowSpec.distal_lag_s`` and
``distal_duration_ratio`` start the yaw and elbow later and make them faster (the
proximal-to-distal sequencing of real throws), for checking a forecast against motion that is
not one clock (``random_throw`` leaves them at one clock).

Truth (:class:`ThrowTruth`) is what the hand actually did, computed from the noise-free hand path
sampled at 2 kHz: peak speed and its time, and the azimuth/elevation of the hand's displacement
over the fast phase (speed >= half the peak), exactly as
:func:`throwopt.operator.handpeak.hand_motion` reads a recording.

Then the recording is degraded: timestamp jitter, Gaussian marker noise, a small random rotation
on each quaternion, single-frame dropouts and occlusion bursts (NaN rows).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from throwopt.operator.recording import Recording

__all__ = [
    "NON_THROW_KINDS",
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

#: The motions that must not trigger the detector.
NON_THROW_KINDS = ("slow_reach", "underhand_swing", "raise_arm", "wave")
_TRUTH_RATE_HZ = 2000.0
_SEGMENT_IN_LINK = np.array([[0.0, 0.0, -1.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]])


@dataclass(frozen=True, slots=True)
class OperatorSpec:
    """Who is recorded and how well.

    Attributes:
        upper_arm_m, forearm_m: Segment lengths [m].
        rate_hz: Frame rate [Hz].
        noise_m: Standard deviation of the marker noise per coordinate [m].
        noise_deg: Standard deviation of the quaternion noise (rotation angle per axis) [deg].
        dropout_probability: Chance that a frame is fully occluded.
        burst_s: Length of one occlusion burst of the hand and elbow somewhere in the recording
            [s] (0: none).
        jitter_s: Standard deviation of the timestamp jitter [s] (clipped to a third of a period).
        still_s: Length of the still calibration segment at the start [s].
    """

    upper_arm_m: float = 0.30
    forearm_m: float = 0.27
    rate_hz: float = 240.0
    noise_m: float = 0.0
    noise_deg: float = 0.0
    dropout_probability: float = 0.0
    burst_s: float = 0.0
    jitter_s: float = 0.0
    still_s: float = 1.0


@dataclass(frozen=True, slots=True)
class ThrowSpec:
    """What the synthetic operator throws.

    Attributes:
        azimuth_deg: Turn of the whole throw about the vertical [deg] (0 = towards +x).
        peak_speed_mps: Requested peak hand speed [m/s] (the truth says what was reached).
        release_pitch_rad: Shoulder pitch at the end of the fast phase [rad] (lower = the hand
            ends lower: more negative elevation).
        cocked_yaw_rad: External rotation in the cocked pose [rad] (curves the path sideways).
        pause_s: Pause in the cocked pose before the fast phase [s].
        distal_lag_s: The yaw and elbow start their fast phase this much after the shoulder's
            pitch and roll [s] (proximal-to-distal sequencing; 0: one clock for all joints, the
            default, as :func:`random_throw` draws).
        distal_duration_ratio: Their fast phase lasts this times the shoulder's (1: the same).
    """

    azimuth_deg: float = 0.0
    peak_speed_mps: float = 14.0
    release_pitch_rad: float = 1.3
    cocked_yaw_rad: float = 0.3
    pause_s: float = 0.05
    distal_lag_s: float = 0.0
    distal_duration_ratio: float = 1.0


@dataclass(frozen=True, slots=True)
class ThrowTruth:
    """What the hand actually did in one throw (noise-free).

    Attributes:
        peak_speed_mps: Peak hand speed [m/s]; t_peak_s its time [s].
        azimuth_deg, elevation_deg: Direction of the fast-phase displacement [deg].
        fast_phase_s: (start, end) where speed >= half the peak [s].
        duration_s: Duration ``T`` of the minimum-jerk fast phase [s].
    """

    peak_speed_mps: float
    t_peak_s: float
    azimuth_deg: float
    elevation_deg: float
    fast_phase_s: tuple[float, float]
    duration_s: float


@dataclass(frozen=True, slots=True)
class SyntheticRecording:
    """A generated recording and what it holds (``kind``: ``"throw"`` or a non-throw kind)."""

    recording: Recording
    kind: str
    operator: OperatorSpec
    throw: ThrowSpec | None = None
    truth: ThrowTruth | None = None


# ---------------------------------------------------------------------------------- kinematics
def _min_jerk(tau: np.ndarray) -> np.ndarray:
    x = np.clip(tau, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x * x)


Segment = tuple[float, float, np.ndarray, np.ndarray]  # (t_start, duration, q_from, q_to)


def _joint_path(segments: list[Segment]) -> Callable[[np.ndarray], np.ndarray]:
    def q_of_t(t: np.ndarray) -> np.ndarray:
        q = np.repeat(segments[0][2][None, :], len(t), axis=0)
        for start, duration, q_from, q_to in segments:
            s = _min_jerk((t - start) / duration)[:, None]
            active = (t >= start)[:, None]
            q = np.where(active, q_from[None, :] + s * (q_to - q_from)[None, :], q)
        return q

    return q_of_t


def _rot(axis: int, angles: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) about the coordinate ``axis`` (0 x, 1 y, 2 z) by ``angles``
    [rad] (scipy's ``Rotation.from_euler`` products take ~4x as long)."""
    c, s = np.cos(angles), np.sin(angles)
    out = np.zeros((len(angles), 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[:, axis, axis] = 1.0
    out[:, i, i] = c
    out[:, j, j] = c
    out[:, i, j] = -s
    out[:, j, i] = s
    return out


def _arm(q: np.ndarray, operator: OperatorSpec, azimuth_rad: float) -> tuple[np.ndarray, ...]:
    """Elbow, hand (n, 3) and upper-arm/forearm segment rotations (n, 3, 3)."""
    upper = _rot(1, -q[:, 0]) @ _rot(0, -q[:, 1]) @ _rot(2, -q[:, 2])
    fore = upper @ _rot(1, -q[:, 3])
    turn = _rot(2, np.full(len(q), azimuth_rad))
    upper = turn @ upper
    fore = turn @ fore
    down = np.array([0.0, 0.0, -1.0])
    elbow = operator.upper_arm_m * (upper @ down)
    hand = elbow + operator.forearm_m * (fore @ down)
    return elbow, hand, upper @ _SEGMENT_IN_LINK, fore @ _SEGMENT_IN_LINK


def _quats(rotations: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z) of the rotation matrices (n, 3, 3), w >= 0 at the first and
    the sign continuous along the rows."""
    quats = Rotation.from_matrix(rotations).as_quat(canonical=True)[:, [3, 0, 1, 2]]
    for k in range(1, len(quats)):  # keep the sign continuous, as the real files do
        if float(quats[k] @ quats[k - 1]) < 0.0:
            quats[k] = -quats[k]
    return quats


def _speed_profile(t: np.ndarray, hand: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.gradient(hand, t, axis=0), axis=1)


def _truth(t: np.ndarray, hand: np.ndarray, duration_s: float) -> ThrowTruth:
    speed = _speed_profile(t, hand)
    k = int(np.argmax(speed))
    peak = float(speed[k])
    lo = hi = k
    while lo > 0 and speed[lo - 1] >= 0.5 * peak:
        lo -= 1
    while hi < len(t) - 1 and speed[hi + 1] >= 0.5 * peak:
        hi += 1
    d = hand[hi] - hand[lo]
    return ThrowTruth(
        peak_speed_mps=peak,
        t_peak_s=float(t[k]),
        azimuth_deg=math.degrees(math.atan2(d[1], d[0])),
        elevation_deg=math.degrees(math.atan2(d[2], math.hypot(d[0], d[1]))),
        fast_phase_s=(float(t[lo]), float(t[hi])),
        duration_s=duration_s,
    )


def _sample(
    q_of_t: Callable[[np.ndarray], np.ndarray],
    end_s: float,
    operator: OperatorSpec,
    azimuth_rad: float,
    rng: np.random.Generator,
    source: str,
) -> Recording:
    period = 1.0 / operator.rate_hz
    n = int(end_s / period) + 1
    jitter = np.clip(rng.normal(0.0, operator.jitter_s, n), -period / 3.0, period / 3.0)
    t = np.arange(n) * period + (jitter if operator.jitter_s > 0.0 else 0.0)
    t[0] = 0.0
    elbow, hand, ua, fa = _arm(q_of_t(t), operator, azimuth_rad)
    shoulder = np.zeros((n, 3))
    ua_q, fa_q = _quats(ua), _quats(fa)
    if operator.noise_m > 0.0:
        for block in (shoulder, elbow, hand):
            block += rng.normal(0.0, operator.noise_m, block.shape)
    if operator.noise_deg > 0.0:
        sigma = math.radians(operator.noise_deg) / 2.0
        for block in (ua_q, fa_q):
            small = np.column_stack([np.ones(n), rng.normal(0.0, sigma, (n, 3))])
            block[:] = _quat_multiply(block, small / np.linalg.norm(small, axis=1)[:, None])
    lost = rng.random(n) < operator.dropout_probability
    lost[t < 0.2] = False  # keep the very start visible
    for block in (shoulder, elbow, hand, ua_q, fa_q):
        block[lost] = np.nan
    if operator.burst_s > 0.0:
        start = rng.uniform(operator.still_s, max(end_s - operator.burst_s, operator.still_s))
        burst = (t >= start) & (t < start + operator.burst_s)
        hand[burst] = np.nan
        elbow[burst] = np.nan
    return Recording(t, shoulder, elbow, hand, ua_q, fa_q, source=source)


def _quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamilton product of (n, 4) quaternions (w, x, y, z), norms kept (scipy's
    ``Rotation`` composition normalises and takes ~20x as long)."""
    w1, x1, y1, z1 = a.T
    w2, x2, y2, z2 = b.T
    return np.column_stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


# ---------------------------------------------------------------------------------- generators
def synthesize_throw(
    throw: ThrowSpec, operator: OperatorSpec, rng: np.random.Generator
) -> SyntheticRecording:
    """One overhand throw with its truth (see the module docstring).

    Raises:
        ValueError: ``throw.distal_lag_s`` < 0 or ``throw.distal_duration_ratio`` <= 0.
    """
    if not (throw.distal_lag_s >= 0.0 and throw.distal_duration_ratio > 0.0):
        raise ValueError(
            f"ThrowSpec.distal_lag_s={throw.distal_lag_s} s must be >= 0 and "
            f"distal_duration_ratio={throw.distal_duration_ratio} > 0"
        )
    hanging = np.zeros(4)
    cocked = np.array([2.5, 0.25, throw.cocked_yaw_rad, 1.9])
    release = np.array([throw.release_pitch_rad, 0.1, -0.1, 0.15])
    rest = np.array([0.3, 0.05, 0.0, 0.3])
    t_wind = operator.still_s + 0.2
    wind_s = 0.7
    t_fast = t_wind + wind_s + throw.pause_s
    azimuth = math.radians(throw.azimuth_deg)

    def one_clock(start_s: float, duration_s: float) -> Callable[[np.ndarray], np.ndarray]:
        return _joint_path(
            [
                (t_wind, wind_s, hanging, cocked),
                (start_s, duration_s, cocked, release),
                (start_s + duration_s, 0.9, release, rest),
            ]
        )

    def build(duration_s: float) -> Callable[[np.ndarray], np.ndarray]:
        proximal = one_clock(t_fast, duration_s)
        if throw.distal_lag_s == 0.0 and throw.distal_duration_ratio == 1.0:
            return proximal
        distal = one_clock(t_fast + throw.distal_lag_s, duration_s * throw.distal_duration_ratio)

        def q_of_t(t: np.ndarray) -> np.ndarray:
            q = proximal(t)
            q[:, 2:] = distal(t)[:, 2:]
            return q

        return q_of_t

    # the hand speed scales with 1/T for a fixed path: pick T for the requested peak
    probe_t = np.linspace(t_fast, t_fast + 1.0, 4001)
    _, probe_hand, _, _ = _arm(build(1.0)(probe_t), operator, azimuth)
    unit_peak = float(np.max(_speed_profile(probe_t, probe_hand)))
    duration = float(np.clip(unit_peak / throw.peak_speed_mps, 0.08, 0.45))
    q_of_t = build(duration)
    late_s = max(throw.distal_lag_s + duration * throw.distal_duration_ratio - duration, 0.0)
    end_s = t_fast + duration + late_s + 1.3
    dense_t = np.arange(t_fast - 0.2, t_fast + duration + late_s + 0.2, 1.0 / _TRUTH_RATE_HZ)
    _, dense_hand, _, _ = _arm(q_of_t(dense_t), operator, azimuth)
    truth = _truth(dense_t, dense_hand, duration)
    recording = _sample(q_of_t, end_s, operator, azimuth, rng, "synthetic throw")
    return SyntheticRecording(recording, "throw", operator, throw, truth)


def synthesize_non_throw(
    kind: str, operator: OperatorSpec, rng: np.random.Generator, *, azimuth_deg: float = 0.0
) -> SyntheticRecording:
    """One motion of ``kind`` (:data:`NON_THROW_KINDS`) that must not trigger the detector."""
    hanging = np.zeros(4)
    t1 = operator.still_s + 0.2
    if kind == "slow_reach":
        reach = np.array([1.4, 0.1, 0.0, 0.4])
        q_of_t = _joint_path([(t1, 1.0, hanging, reach), (t1 + 1.5, 1.0, reach, hanging)])
        end_s = t1 + 2.8
    elif kind == "underhand_swing":
        back = np.array([-0.9, 0.1, 0.0, 0.3])
        front = np.array([1.3, 0.1, 0.0, 0.4])
        q_of_t = _joint_path(
            [
                (t1, 0.6, hanging, back),
                (t1 + 0.7, 0.3, back, front),
                (t1 + 1.1, 0.8, front, hanging),
            ]
        )
        end_s = t1 + 2.2
    elif kind == "raise_arm":
        up = np.array([2.9, 0.2, 0.0, 0.2])
        q_of_t = _joint_path([(t1, 0.6, hanging, up), (t1 + 1.0, 0.8, up, hanging)])
        end_s = t1 + 2.2
    elif kind == "wave":
        raised = np.array([2.4, 0.4, 0.0, 1.2])
        base = _joint_path([(t1, 0.6, hanging, raised), (t1 + 2.8, 1.0, raised, hanging)])
        frequency_hz = rng.uniform(1.5, 3.0)

        def q_of_t(t: np.ndarray) -> np.ndarray:
            q = base(t)
            # a smooth envelope (sin^2 ramps of 0.25 s): an abrupt stop would jump the joints
            # (an unphysical 15+ m/s hand spike that fired the detector)
            ramp = np.clip(np.minimum(t - t1 - 0.7, t1 + 2.7 - t) / 0.25, 0.0, 1.0)
            on = np.sin(0.5 * math.pi * ramp) ** 2
            q[:, 2] += on * 0.6 * np.sin(2.0 * math.pi * frequency_hz * (t - t1 - 0.7))
            q[:, 3] += on * 0.3 * np.sin(2.0 * math.pi * frequency_hz * (t - t1 - 0.7))
            return q

        end_s = t1 + 4.2
    else:
        raise ValueError(f"unknown non-throw kind {kind!r}; expected one of {NON_THROW_KINDS}")
    recording = _sample(q_of_t, end_s, operator, math.radians(azimuth_deg), rng, kind)
    return SyntheticRecording(recording, kind, operator)


def random_operator(rng: np.random.Generator) -> OperatorSpec:
    """An operator drawn at random: arm lengths, frame rate, noise, dropouts, jitter."""
    rate = float(rng.choice([120.0, 240.0, 360.0]))
    return OperatorSpec(
        upper_arm_m=float(rng.uniform(0.26, 0.36)),
        forearm_m=float(rng.uniform(0.23, 0.31)),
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
