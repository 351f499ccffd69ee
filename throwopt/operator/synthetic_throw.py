"""One synthetic overhand throw with its truth (:func:`synthesize_throw`).

The throw: ``still_s`` of the arm hanging still, a 0.7 s wind-up to the cocked pose (upper arm
raised, elbow flexed, hand behind the elbow and above the shoulder), a pause, the fast phase of
duration ``T`` and a follow-through back towards hanging (0.9 s; the wind-up and follow-through take longer for throws slower than
10 m/s, up to 4 times as long, so that they stay slower than the throw). The fast phase is one minimum-jerk
profile of every joint (``hand_path="joint"``), optionally with the yaw and elbow starting later
and moving faster (``distal_lag_s``, ``distal_duration_ratio``), or the hand along a straight or
bowed Cartesian line (``hand_path="line"``). The trunk may carry the shoulder forward
(``shoulder_travel_m``). ``T`` is chosen so that the hand's peak speed (shoulder motion included)
is the requested one.
"""

from __future__ import annotations

import math

import numpy as np

from throwopt.operator.synthetic_motion import (
    TRUTH_RATE_HZ,
    JointPath,
    ShoulderPath,
    arm,
    arm_ik,
    joint_path,
    min_jerk,
    sample,
    speed_profile,
    swivel_of,
    world_hand,
)
from throwopt.operator.synthetic_specs import (
    HAND_PATHS,
    ONSET_SPEED_FRACTION,
    OperatorSpec,
    SyntheticRecording,
    ThrowSpec,
    ThrowTruth,
)

__all__ = ["synthesize_throw", "throw_truth"]

_MIN_DURATION_S, _MAX_DURATION_S = 0.05, 3.0
_WIND_S, _FOLLOW_S = 0.7, 0.9
#: Below this peak hand speed [m/s] the wind-up and the follow-through slow down in proportion
#: (up to 4 times as long), so that they stay slower than the throw itself.
_SLOW_BELOW_MPS = 10.0
#: The trunk starts carrying the shoulder at most this long before the fast phase [s].
_MAX_CARRY_LEAD_S = 0.25


def throw_truth(t: np.ndarray, hand: np.ndarray, duration_s: float) -> ThrowTruth:
    """The truth read from a densely sampled noise-free hand path ``hand`` (n, 3) [m] at ``t``
    (n,) [s]: peak speed and time, direction of the displacement while the speed is at least half
    the peak, onset (:data:`~throwopt.operator.synthetic_specs.ONSET_SPEED_FRACTION`)."""
    speed = speed_profile(t, hand)
    k = int(np.argmax(speed))
    peak = float(speed[k])
    lo = hi = k
    while lo > 0 and speed[lo - 1] >= 0.5 * peak:
        lo -= 1
    while hi < len(t) - 1 and speed[hi + 1] >= 0.5 * peak:
        hi += 1
    onset = lo
    while onset > 0 and speed[onset] > ONSET_SPEED_FRACTION * peak:
        onset -= 1
    d = hand[hi] - hand[lo]
    return ThrowTruth(
        peak_speed_mps=peak,
        t_peak_s=float(t[k]),
        azimuth_deg=math.degrees(math.atan2(d[1], d[0])),
        elevation_deg=math.degrees(math.atan2(d[2], math.hypot(d[0], d[1]))),
        fast_phase_s=(float(t[lo]), float(t[hi])),
        duration_s=duration_s,
        t_onset_s=float(t[onset]),
    )


def _check(throw: ThrowSpec) -> None:
    problems = []
    if not (math.isfinite(throw.peak_speed_mps) and throw.peak_speed_mps > 0.0):
        problems.append(f"peak_speed_mps={throw.peak_speed_mps} must be > 0")
    if not (throw.distal_lag_s >= 0.0 and throw.distal_duration_ratio > 0.0):
        problems.append(
            f"distal_lag_s={throw.distal_lag_s} s must be >= 0 and "
            f"distal_duration_ratio={throw.distal_duration_ratio} > 0"
        )
    if throw.hand_path not in HAND_PATHS:
        problems.append(f"hand_path={throw.hand_path!r} is not one of {HAND_PATHS}")
    elif throw.hand_path == "line" and (throw.distal_lag_s or throw.distal_duration_ratio != 1.0):
        problems.append("distal_lag_s/distal_duration_ratio need hand_path='joint'")
    elif throw.hand_path == "joint" and throw.path_bow_m:
        problems.append(f"path_bow_m={throw.path_bow_m} needs hand_path='line'")
    if not (0.0 <= throw.path_bow_m <= 0.3):
        problems.append(f"path_bow_m={throw.path_bow_m} m must be within [0, 0.3]")
    if not (0.0 <= throw.shoulder_travel_m <= 0.6):
        problems.append(f"shoulder_travel_m={throw.shoulder_travel_m} m must be within [0, 0.6]")
    if not (0.2 <= throw.excursion <= 1.2):
        problems.append(f"excursion={throw.excursion} must be within [0.2, 1.2]")
    if not (0.0 <= throw.release_elbow_rad <= 1.0):
        problems.append(f"release_elbow_rad={throw.release_elbow_rad} must be within [0, 1]")
    if problems:
        raise ValueError("ThrowSpec: " + "; ".join(problems))


def _line_fast_phase(
    throw: ThrowSpec, operator: OperatorSpec, cocked: np.ndarray, release: np.ndarray
) -> JointPath:
    """Joint angles (n, 4) over the progress ``s`` in [0, 1] of a Cartesian hand line (bowed by
    ``path_bow_m``) from the cocked to the release hand position."""
    poses = np.stack([cocked, release])
    elbows, hands, _, _ = arm(poses, operator.upper_arm_m, operator.forearm_m, 0.0)
    swivel_from, swivel_to = swivel_of(elbows, hands)
    swivel_to = swivel_from + (swivel_to - swivel_from + math.pi) % (2.0 * math.pi) - math.pi
    chord = hands[1] - hands[0]
    along = chord / np.linalg.norm(chord)
    up = np.array([0.0, 0.0, 1.0]) - along[2] * along
    up /= np.linalg.norm(up)
    left = np.cross(up, along)
    angle = math.radians(throw.path_bow_angle_deg)
    bow = throw.path_bow_m * (math.cos(angle) * up + math.sin(angle) * left)

    def q_of_s(s: np.ndarray) -> np.ndarray:
        hand = hands[0] + s[:, None] * chord + np.sin(math.pi * s)[:, None] * bow
        swivel = swivel_from + s * (swivel_to - swivel_from)
        return arm_ik(hand, swivel, operator.upper_arm_m, operator.forearm_m)

    return q_of_s


def synthesize_throw(
    throw: ThrowSpec, operator: OperatorSpec, rng: np.random.Generator
) -> SyntheticRecording:
    """One overhand throw with its truth (see the module docstring).

    Raises:
        ValueError: a ``throw`` field out of its range (the message names it), or a hand line
            out of the operator's reach.
    """
    _check(throw)
    hanging = np.zeros(4)
    cocked = np.array([2.5, 0.25, throw.cocked_yaw_rad, 1.9])
    release = np.array([throw.release_pitch_rad, 0.1, -0.1, throw.release_elbow_rad])
    if throw.excursion != 1.0:
        cocked = release + throw.excursion * (cocked - release)
    rest = np.array([0.3, 0.05, 0.0, 0.3])
    slow = float(np.clip(_SLOW_BELOW_MPS / throw.peak_speed_mps, 1.0, 4.0))
    wind_s, follow_s = _WIND_S * slow, _FOLLOW_S * slow
    t_wind = operator.still_s + 0.2
    t_fast = t_wind + wind_s + throw.pause_s
    azimuth = math.radians(throw.azimuth_deg)
    line = _line_fast_phase(throw, operator, cocked, release) if throw.hand_path == "line" else None

    def one_clock(start_s: float, duration_s: float) -> JointPath:
        return joint_path(
            [
                (t_wind, wind_s, hanging, cocked),
                (start_s, duration_s, cocked, release),
                (start_s + duration_s, follow_s, release, rest),
            ]
        )

    def build(duration_s: float) -> JointPath:
        proximal = one_clock(t_fast, duration_s)
        if line is not None:

            def on_line(t: np.ndarray) -> np.ndarray:
                q = proximal(t)
                fast = (t >= t_fast) & (t < t_fast + duration_s)
                if np.any(fast):
                    q[fast] = line(min_jerk((t[fast] - t_fast) / duration_s))
                return q

            return on_line
        if throw.distal_lag_s == 0.0 and throw.distal_duration_ratio == 1.0:
            return proximal
        distal = one_clock(t_fast + throw.distal_lag_s, duration_s * throw.distal_duration_ratio)

        def q_of_t(t: np.ndarray) -> np.ndarray:
            q = proximal(t)
            q[:, 2:] = distal(t)[:, 2:]
            return q

        return q_of_t

    def carry(duration_s: float) -> ShoulderPath | None:
        if throw.shoulder_travel_m == 0.0:
            return None
        direction = throw.shoulder_travel_m * np.array([math.cos(azimuth), math.sin(azimuth), 0.0])

        def shoulder_of_t(t: np.ndarray) -> np.ndarray:
            lead_s = min(duration_s, _MAX_CARRY_LEAD_S)
            s = min_jerk((t - (t_fast - lead_s)) / (lead_s + duration_s))
            return s[:, None] * direction[None, :]

        return shoulder_of_t

    def window(duration_s: float) -> np.ndarray:
        late = max(throw.distal_lag_s + duration_s * throw.distal_duration_ratio - duration_s, 0)
        before = 0.2 + (min(duration_s, _MAX_CARRY_LEAD_S) if throw.shoulder_travel_m else 0.0)
        return np.arange(t_fast - before, t_fast + duration_s + late + 0.2, 1.0 / TRUTH_RATE_HZ)

    def peak_of(duration_s: float) -> float:
        t = window(duration_s)
        hand = world_hand(build(duration_s), carry(duration_s), t, operator, azimuth)
        return float(np.max(speed_profile(t, hand)))

    # the hand speed scales with 1/T for a fixed path: pick T for the requested peak
    probe_t = np.linspace(t_fast, t_fast + 1.0, 4001)
    _, probe_hand, _, _ = arm(
        build(1.0)(probe_t), operator.upper_arm_m, operator.forearm_m, azimuth
    )
    unit_peak = float(np.max(speed_profile(probe_t, probe_hand)))
    duration = float(np.clip(unit_peak / throw.peak_speed_mps, _MIN_DURATION_S, _MAX_DURATION_S))
    if (
        throw.hand_path != "joint"
        or throw.distal_lag_s != 0.0
        or throw.distal_duration_ratio != 1.0
        or throw.shoulder_travel_m != 0.0
    ):
        # lags, shoulder travel and lines do not scale exactly with 1/T: refine
        for _ in range(4):
            duration = float(
                np.clip(
                    duration * peak_of(duration) / throw.peak_speed_mps,
                    _MIN_DURATION_S,
                    _MAX_DURATION_S,
                )
            )
    q_of_t = build(duration)
    shoulder_of_t = carry(duration)
    dense_t = window(duration)
    truth = throw_truth(
        dense_t, world_hand(q_of_t, shoulder_of_t, dense_t, operator, azimuth), duration
    )
    late_s = max(throw.distal_lag_s + duration * throw.distal_duration_ratio - duration, 0.0)
    end_s = t_fast + duration + late_s + follow_s + 0.4
    recording = sample(q_of_t, end_s, operator, azimuth, rng, "synthetic throw", shoulder_of_t)
    return SyntheticRecording(recording, "throw", operator, throw, truth)
