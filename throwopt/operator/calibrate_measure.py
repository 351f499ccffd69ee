"""What :mod:`throwopt.operator.calibrate` measures on a recording: derivatives by the peak
meter's estimator, the practice-throw candidates and their measurements (:class:`PracticeThrow`),
the hand's height when the start rules first hold."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from throwopt.operator.config import DetectorConfig
from throwopt.operator.handpeak import HAND_SPEED_HALF_WINDOW_S, hand_motion
from throwopt.operator.recording import Recording

__all__ = [
    "MAX_DURATION_S",
    "MIN_DURATION_S",
    "MIN_JERK_HALF_WIDTH",
    "THROW_WINDOW_S",
    "PracticeThrow",
    "first_posture_height_m",
    "local_derivative",
    "throws_of",
    "to_forward",
    "wrap_deg",
]

#: The half-peak width of a minimum-jerk speed profile, as a share of its duration ``T``
#: (speed ~ tau^2 (1 - tau)^2 is half its peak at tau = 0.5 +- 0.2706).
MIN_JERK_HALF_WIDTH = 0.5412
#: The search window around a hand-speed peak [s].
THROW_WINDOW_S = 0.4
#: The window :func:`~throwopt.operator.handpeak.hand_motion` measures a peak in [s] (either
#: side; the fast phase of a 0.4 s throw spans about 0.11 s either side of its peak).
_MOTION_WINDOW_S = 0.2
#: The range a throw's measured duration ``T`` is kept in [s].
MIN_DURATION_S = 0.03
MAX_DURATION_S = 0.6


@dataclass(frozen=True, slots=True)
class PracticeThrow:
    """One practice throw as measured (forward frame; NaN where it could not be measured).

    Attributes:
        source: Its recording. t_peak_s: time of the hand's peak [s].
        peak_speed_mps: Peak hand speed [m/s]. azimuth_deg: its direction from forward [deg].
        duration_s: Its fast phase's duration ``T`` [s] (see :data:`MIN_JERK_HALF_WIDTH`).
        posture_speed_mps: The fastest the hand moved while behind the elbow, raised and moving
            forward [m/s] (the highest start speed that still detects it; NaN: never).
        elbow_end_deg: The elbow's smallest flexion after the peak [deg].
        cocked_deg: The elbow's largest flexion in the 0.4 s before the peak [deg].
        extension_deg: How far it extended from there: ``cocked_deg`` less its smallest
            flexion in the ``max(0.6 T, 0.1 s)`` after the peak [deg].
        distal_lag_s: The elbow's extension-rate peak after the upper arm's swing-rate peak [s].
        path_turn_deg: The turn of the hand's velocity over the fast phase [deg].
        elevation_deg: The fast-phase displacement's elevation above the horizontal [deg].
    """

    source: str
    t_peak_s: float
    peak_speed_mps: float
    azimuth_deg: float
    duration_s: float
    posture_speed_mps: float
    elbow_end_deg: float
    cocked_deg: float
    extension_deg: float
    distal_lag_s: float
    path_turn_deg: float
    elevation_deg: float = math.nan


def local_derivative(t: np.ndarray, values: np.ndarray, half_window_s: float) -> np.ndarray:
    """d values / dt at every sample from a centred least-squares cubic over ``half_window_s``
    either side (the hand-speed estimator of :func:`throwopt.operator.handpeak.hand_motion`),
    all samples at once (batched normal equations in ``(t - t_k) / half``). Where the window
    holds fewer than 5 samples (dropouts at 120 Hz) it is widened, twice at most, to double
    the width; NaN where even that is too few."""
    flat = np.asarray(values, dtype=float).reshape(len(t), -1)
    out = np.full(flat.shape, np.nan)
    todo = np.arange(len(t))
    half = half_window_s
    powers = np.arange(4)
    for _ in range(3):
        if todo.size == 0 or len(t) < 5:
            break
        lo = np.searchsorted(t, t[todo] - half - 1e-9, side="left")
        hi = np.searchsorted(t, t[todo] + half + 1e-9, side="right")
        index = lo[:, None] + np.arange(int(np.max(hi - lo)))[None, :]
        inside = index < hi[:, None]
        index = np.minimum(index, len(t) - 1)
        d = np.where(inside, (t[index] - t[todo][:, None]) / half, 0.0)
        basis = d[:, :, None] ** powers * inside[:, :, None]
        normal = np.einsum("mwi,mwj->mij", basis, basis)
        rhs = np.einsum("mwi,mwc->mic", basis, flat[index])
        good = hi - lo >= 5
        good[good] = np.abs(np.linalg.det(normal[good])) > 1e-9
        if np.any(good):
            out[todo[good]] = np.linalg.solve(normal[good], rhs[good])[:, 1, :] / half
        todo = todo[~good]
        half *= 2.0
    return out.reshape(np.shape(values))


def to_forward(points: np.ndarray, azimuth_deg: float) -> np.ndarray:
    a = math.radians(azimuth_deg)
    c, s = math.cos(a), math.sin(a)
    out = points.copy()
    out[:, 0] = c * points[:, 0] + s * points[:, 1]
    out[:, 1] = -s * points[:, 0] + c * points[:, 1]
    return out


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    cos = float(a @ b) / (float(np.linalg.norm(a)) * float(np.linalg.norm(b)))
    return math.degrees(math.acos(min(1.0, max(-1.0, cos))))


def wrap_deg(angle_deg: float) -> float:
    return (angle_deg + 180.0) % 360.0 - 180.0


def throws_of(
    recording: Recording,
    forward_azimuth_deg: float,
    config: DetectorConfig,
    min_throw_speed_mps: float,
    max_azimuth_deg: float,
    min_extension_deg: float = 0.0,
) -> tuple[list[PracticeThrow], list[str]]:
    """The throw candidates in one recording (peaks within ``max_azimuth_deg`` [deg] of
    ``forward_azimuth_deg``, overhand), and the motions left out (one line each). Every field
    of a candidate is finite but ``posture_speed_mps`` and ``distal_lag_s`` (NaN: not
    measurable on this throw). A peak whose elbow extends less than ``min_extension_deg`` is
    left out (a reach, a raised arm)."""
    seen = np.all(np.isfinite(recording.hand_m), axis=1)
    seen &= np.all(np.isfinite(recording.elbow_m), axis=1)
    seen &= np.all(np.isfinite(recording.shoulder_m), axis=1)
    t = recording.t_s[seen]
    if t.size < 8:
        return [], []
    shoulder = to_forward(recording.shoulder_m[seen], forward_azimuth_deg)
    elbow = to_forward(recording.elbow_m[seen], forward_azimuth_deg)
    hand = to_forward(recording.hand_m[seen], forward_azimuth_deg)
    half = HAND_SPEED_HALF_WINDOW_S
    velocity = local_derivative(t, hand, half)
    speed = np.linalg.norm(velocity, axis=1)
    upper = elbow - shoulder
    fore = hand - elbow
    upper_norm = np.maximum(np.linalg.norm(upper, axis=1), 1e-9)
    fore_norm = np.maximum(np.linalg.norm(fore, axis=1), 1e-9)
    swing_rate = np.linalg.norm(local_derivative(t, upper / upper_norm[:, None], half), axis=1)
    cos_flex = np.sum(upper * fore, axis=1) / (upper_norm * fore_norm)
    flexion = np.arccos(np.clip(cos_flex, -1.0, 1.0))
    extension_rate = -local_derivative(t, flexion, half)
    behind = hand[:, 0] - elbow[:, 0] < config.max_hand_ahead_of_elbow_m
    raised = hand[:, 2] - shoulder[:, 2] > config.min_hand_height_m
    forward = velocity[:, 0] > config.min_forward_speed_mps
    posture = behind & raised & forward

    throws: list[PracticeThrow] = []
    rejected: list[str] = []
    finite_speed = np.where(np.isfinite(speed), speed, -np.inf)
    for k in np.flatnonzero(finite_speed >= min_throw_speed_mps):
        inside = np.flatnonzero(np.abs(t - t[k]) <= THROW_WINDOW_S)
        if int(inside[int(np.argmax(finite_speed[inside]))]) != k:
            continue  # not the largest within the window (of a plateau: its first sample)
        where = f"{recording.source or 'recording'} at {t[k]:.3f} s"
        motion = hand_motion(recording, t[k] - _MOTION_WINDOW_S, t[k] + _MOTION_WINDOW_S)
        if not (math.isfinite(motion.peak_speed_mps) and math.isfinite(motion.azimuth_deg)):
            rejected.append(f"{where}: {speed[k]:.1f} m/s, its peak could not be measured")
            continue
        azimuth = wrap_deg(motion.azimuth_deg - forward_azimuth_deg)
        before = (t >= t[k] - THROW_WINDOW_S) & (t <= t[k])
        if not abs(azimuth) <= max_azimuth_deg:
            rejected.append(f"{where}: {speed[k]:.1f} m/s towards {azimuth:+.0f} deg, not forward")
            continue
        if not np.any(before & (hand[:, 2] > shoulder[:, 2])):
            rejected.append(f"{where}: {speed[k]:.1f} m/s, the hand never above the shoulder")
            continue
        lo = k
        while lo > 0 and finite_speed[lo - 1] >= 0.5 * speed[k]:
            lo -= 1
        hi = k
        while hi < len(t) - 1 and finite_speed[hi + 1] >= 0.5 * speed[k]:
            hi += 1
        width = max(float(t[hi] - t[lo]), float(t[min(k + 1, len(t) - 1)] - t[max(k - 1, 0)]))
        duration = _elbow_duration_s(t, extension_rate, float(t[k]), width)
        held = before & posture & np.isfinite(speed)
        posture_speed = float(np.max(speed[held])) if np.any(held) else math.nan
        # the peak sample and the next one at least: a window never empty
        after = (t >= t[k]) & (t <= t[k] + 0.6 * duration)
        after[k : k + 2] = True
        end = float(np.min(flexion[after]))
        late = (t >= t[k]) & (t <= t[k] + max(0.6 * duration, 0.1))
        cocked = math.degrees(float(np.max(flexion[before])))
        extended = math.degrees(float(np.min(flexion[late | after])))
        if not cocked - extended >= min_extension_deg:
            rejected.append(
                f"{where}: {speed[k]:.1f} m/s, the elbow goes from {cocked:.0f} to "
                f"{extended:.0f} deg flexion, not a throw's extension"
            )
            continue
        around = (t >= t[k] - duration) & (t <= t[k] + 0.5 * duration)
        swing = np.where(around & np.isfinite(swing_rate), swing_rate, -np.inf)
        extend = np.where(around & np.isfinite(extension_rate), extension_rate, -np.inf)
        lag = (
            float(t[int(np.argmax(extend))] - t[int(np.argmax(swing))])
            if np.isfinite(np.max(swing)) and np.isfinite(np.max(extend))
            else math.nan
        )
        turn = (
            _angle_deg(velocity[lo], velocity[hi])
            if np.all(np.isfinite(velocity[[lo, hi]])) and hi > lo
            else 0.0
        )
        throws.append(
            PracticeThrow(
                source=recording.source,
                t_peak_s=motion.t_peak_s,
                peak_speed_mps=motion.peak_speed_mps,
                azimuth_deg=azimuth,
                duration_s=duration,
                posture_speed_mps=posture_speed,
                elbow_end_deg=math.degrees(end),
                cocked_deg=cocked,
                extension_deg=cocked - extended,
                distal_lag_s=lag,
                path_turn_deg=turn,
                elevation_deg=motion.elevation_deg,
            )
        )
    return throws, rejected


def _elbow_duration_s(t: np.ndarray, rate: np.ndarray, t_peak_s: float, width_s: float) -> float:
    """The duration ``T`` [s] of the elbow's extension around the hand's peak at ``t_peak_s``:
    the half-peak width of its extension rate over :data:`MIN_JERK_HALF_WIDTH`; the hand's
    half-peak width ``width_s`` [s] instead when the elbow's rate has no clear peak there.
    Always finite and within [:data:`MIN_DURATION_S`, :data:`MAX_DURATION_S`]."""
    fallback = width_s / MIN_JERK_HALF_WIDTH
    finite = np.where(np.isfinite(rate), rate, -np.inf)
    near = np.flatnonzero((np.abs(t - t_peak_s) <= 2.0 * width_s) & np.isfinite(rate))
    k = int(near[int(np.argmax(rate[near]))]) if near.size >= 3 else -1
    peak = float(rate[k]) if k >= 0 else math.nan
    if not peak > 0.0:
        return float(np.clip(fallback, MIN_DURATION_S, MAX_DURATION_S))
    lo = hi = k
    while lo > 0 and finite[lo - 1] >= 0.5 * peak:
        lo -= 1
    while hi < len(t) - 1 and finite[hi + 1] >= 0.5 * peak:
        hi += 1
    # the half-peak crossings, interpolated between finite samples
    start, end = float(t[lo]), float(t[hi])
    if lo > 0 and np.isfinite(rate[lo - 1]):
        start = float(np.interp(0.5 * peak, [rate[lo - 1], rate[lo]], [t[lo - 1], t[lo]]))
    if hi < len(t) - 1 and np.isfinite(rate[hi + 1]):
        end = float(np.interp(0.5 * peak, [rate[hi + 1], rate[hi]], [t[hi + 1], t[hi]]))
    duration = (end - start) / MIN_JERK_HALF_WIDTH
    if not (math.isfinite(duration) and duration > 0.0):
        duration = fallback
    return float(np.clip(duration, MIN_DURATION_S, MAX_DURATION_S))


def first_posture_height_m(
    recording: Recording,
    forward_azimuth_deg: float,
    config: DetectorConfig,
    t_peak_s: float,
) -> float:
    """The hand's height above the shoulder [m] when the start rules of ``config`` first hold
    (centred velocities) in the 0.4 s before ``t_peak_s``; NaN when they never do."""
    piece = recording.between(t_peak_s - THROW_WINDOW_S - 0.05, t_peak_s + 0.05)
    seen = np.all(np.isfinite(piece.hand_m), axis=1) & np.all(np.isfinite(piece.elbow_m), axis=1)
    seen &= np.all(np.isfinite(piece.shoulder_m), axis=1)
    t = piece.t_s[seen]
    if t.size < 8:
        return math.nan
    hand = to_forward(piece.hand_m[seen], forward_azimuth_deg)
    elbow = to_forward(piece.elbow_m[seen], forward_azimuth_deg)
    shoulder = to_forward(piece.shoulder_m[seen], forward_azimuth_deg)
    velocity = local_derivative(t, hand, HAND_SPEED_HALF_WINDOW_S)
    speed = np.linalg.norm(velocity, axis=1)
    height = hand[:, 2] - shoulder[:, 2]
    holds = (
        (t >= t_peak_s - THROW_WINDOW_S)
        & (t <= t_peak_s)
        & (hand[:, 0] - elbow[:, 0] < config.max_hand_ahead_of_elbow_m)
        & (height > config.min_hand_height_m)
        & (velocity[:, 0] > config.min_forward_speed_mps)
        & (speed > config.min_start_speed_mps)
    )
    return float(height[int(np.flatnonzero(holds)[0])]) if np.any(holds) else math.nan
