"""What the synthetic operator is asked to do: who is recorded (:class:`OperatorSpec`), what is
thrown (:class:`ThrowSpec`), what the hand actually did (:class:`ThrowTruth`) and the result
(:class:`SyntheticRecording`). The generator is :mod:`throwopt.operator.synthetic`."""

from __future__ import annotations

from dataclasses import dataclass

from throwopt.operator.recording import Recording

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
]

#: The motions that must not trigger the detector (the original set).
NON_THROW_KINDS = ("slow_reach", "underhand_swing", "raise_arm", "wave")
#: Everyday motions that must not trigger either: a fast wave with a raised hand, a reach up to
#: a shelf, a hand scratching the back of the head, a slow rehearsal of the throwing motion.
EVERYDAY_NON_THROW_KINDS = ("fast_wave", "shelf_reach", "head_scratch", "rehearsal")
ALL_NON_THROW_KINDS = NON_THROW_KINDS + EVERYDAY_NON_THROW_KINDS
#: The line between a rehearsal and a throw, in peak hand speed [m/s]: a throwing motion whose
#: hand peaks below ``REHEARSAL_MAX_SPEED_MPS`` is a rehearsal (no ball would leave the hand
#: with intent), one at ``GENTLE_TOSS_MIN_SPEED_MPS`` or more is a throw (a gentle toss). The
#: generator makes nothing in between; a detector may call that band either way.
REHEARSAL_MAX_SPEED_MPS = 1.5
GENTLE_TOSS_MIN_SPEED_MPS = 3.0
#: How the hand travels in the fast phase: ``"joint"`` (every joint along a minimum-jerk profile:
#: a curved hand path) or ``"line"`` (the hand along a straight line, optionally bowed, in
#: Cartesian space, the joints by inverse kinematics).
HAND_PATHS = ("joint", "line")
#: The throw's onset is the last moment before the peak with the hand speed at most this share
#: of its peak.
ONSET_SPEED_FRACTION = 0.1

Vector3 = tuple[float, float, float]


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
        ua_cluster_offset_deg, fa_cluster_offset_deg: Constant rotation of the upper-arm and
            forearm marker clusters off the bone, as a rotation vector in the segment's own frame
            (x along the bone) [deg]: the recorded quaternion is the bone's rotation composed
            with this one.
        elbow_marker_offset_m, hand_marker_offset_m: Constant offset of the elbow marker (in the
            upper arm's frame) and of the hand marker (in the forearm's frame) from the joint
            centre [m].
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
    ua_cluster_offset_deg: Vector3 = (0.0, 0.0, 0.0)
    fa_cluster_offset_deg: Vector3 = (0.0, 0.0, 0.0)
    elbow_marker_offset_m: Vector3 = (0.0, 0.0, 0.0)
    hand_marker_offset_m: Vector3 = (0.0, 0.0, 0.0)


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
            default, as :func:`~throwopt.operator.synthetic.random_throw` draws). Joint paths
            only.
        distal_duration_ratio: Their fast phase lasts this times the shoulder's (1: the same).
        hand_path: ``"joint"`` or ``"line"`` (:data:`HAND_PATHS`): with ``"line"`` the hand
            moves from the cocked to the release position along a straight line on one
            minimum-jerk profile, the joints by inverse kinematics with the swivel angle
            interpolated linearly between its values at the two poses
            (:mod:`throwopt.operator.synthetic_motion`).
        path_bow_m: A ``"line"`` path bowed by this much [m]: the hand is displaced from the
            straight chord by ``path_bow_m * sin(pi * s)`` (s: the profile's progress), so its
            largest distance from the chord, at mid-path, is ``path_bow_m`` (0: straight).
        path_bow_angle_deg: Direction of the bow about the chord [deg]: 0 = upwards (in the
            vertical plane through the chord), 90 = to the left of the throw.
        shoulder_travel_m: The trunk carries the shoulder this far [m], horizontally along the
            throw's azimuth, on a minimum-jerk profile from ``min(T, 0.25 s)`` before the fast
            phase to its end (``T``: the fast phase's duration); 0: the shoulder stays put.
        excursion: Scale of the fast phase's joint excursion: the cocked pose is
            ``release + excursion * (cocked - release)`` (1: the full overhand wind-up; gentle
            tosses use less).
        release_elbow_rad: Elbow flexion at the end of the fast phase [rad] (0 = straight; the
            default 0.15 rad is 8.6 deg; the real pitches of ``shared/data/mocap`` end their
            extension at 19-34 deg).
    """

    azimuth_deg: float = 0.0
    peak_speed_mps: float = 14.0
    release_pitch_rad: float = 1.3
    cocked_yaw_rad: float = 0.3
    pause_s: float = 0.05
    distal_lag_s: float = 0.0
    distal_duration_ratio: float = 1.0
    hand_path: str = "joint"
    path_bow_m: float = 0.0
    path_bow_angle_deg: float = 0.0
    shoulder_travel_m: float = 0.0
    excursion: float = 1.0
    release_elbow_rad: float = 0.15


@dataclass(frozen=True, slots=True)
class ThrowTruth:
    """What the hand actually did in one throw (noise-free, world frame, the hand's joint centre
    whatever the markers' offsets).

    Attributes:
        peak_speed_mps: Peak hand speed [m/s]; t_peak_s its time [s].
        azimuth_deg, elevation_deg: Direction of the fast-phase displacement [deg].
        fast_phase_s: (start, end) where speed >= half the peak [s].
        duration_s: Duration ``T`` of the minimum-jerk fast phase [s].
        t_onset_s: The throw's onset [s]: the last time before the peak at which the hand
            speed is at most a tenth of its peak (:data:`ONSET_SPEED_FRACTION`).
    """

    peak_speed_mps: float
    t_peak_s: float
    azimuth_deg: float
    elevation_deg: float
    fast_phase_s: tuple[float, float]
    duration_s: float
    t_onset_s: float = float("nan")


@dataclass(frozen=True, slots=True)
class SyntheticRecording:
    """A generated recording and what it holds (``kind``: ``"throw"`` or a non-throw kind)."""

    recording: Recording
    kind: str
    operator: OperatorSpec
    throw: ThrowSpec | None = None
    truth: ThrowTruth | None = None
