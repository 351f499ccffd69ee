"""The hand's peak speed, measured: afterwards from a whole recording (:func:`hand_motion`, the
truth a forecast is judged by), and while the throw goes on (:class:`PeakMeter`).

The forecast (:mod:`throwopt.operator.forecast`) says about 30 ms before the hand's peak how
fast the operator is about to throw; on synthetic operators its speed is off by ~3.4 % (sd),
which is most of what separates the assisted ball's speed from the intent. About 30 ms after
the peak the peak itself can be *measured*, and the robot's release is still ~100 ms away: the
teleop client then re-plans the running plan to that speed (``ClientConfig.replan``).

:class:`PeakMeter` measures it with the estimator an operator's peak speed is judged by
(:func:`hand_motion`: the speed of a centred least-squares cubic over +-25 ms of hand positions
at each sample), causally: a sample's speed is computed once the samples 25 ms after it have
arrived, and the peak is reported once a later sample's speed has fallen ``drop_fraction``
below it. On the same samples it is the same number as ``hand_motion``'s
(``tests/test_handpeak.py`` checks it against that reference on synthetic throws).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from throwopt.errors import ConfigError
from throwopt.operator.forecast.path import direction_deg
from throwopt.operator.recording import Recording

__all__ = [
    "HAND_SPEED_DEGREE",
    "HAND_SPEED_HALF_WINDOW_S",
    "HandMotion",
    "PeakMeasured",
    "PeakMeter",
    "PeakMeterConfig",
    "centred_speed_at",
    "hand_motion",
]


@dataclass(frozen=True, slots=True)
class HandMotion:
    """What the hand actually did around one throw, read from the whole recording.

    Attributes:
        peak_speed_mps: Peak hand speed [m/s] (centred local cubic fit, see :func:`hand_motion`).
        t_peak_s: Its time [s].
        azimuth_deg, elevation_deg: Direction of the hand's displacement over the fast phase
            (the contiguous interval around the peak with speed >= half the peak) [deg].
        fast_phase_s: That interval (start, end) [s].
    """

    peak_speed_mps: float
    t_peak_s: float
    azimuth_deg: float
    elevation_deg: float
    fast_phase_s: tuple[float, float] = field(default=(math.nan, math.nan))


#: The hand-speed estimator of :func:`hand_motion` (what an operator's peak speed is measured by).
HAND_SPEED_HALF_WINDOW_S = 0.025
HAND_SPEED_DEGREE = 3


def _centred_speed(
    t: np.ndarray, pos: np.ndarray, half_window_s: float, degree: int = 2
) -> np.ndarray:
    """Speed at each sample from a least-squares polynomial of ``degree`` in time fitted to
    the positions within ``half_window_s`` of it (where the window holds too few, the
    ``degree + 1`` or so nearest samples); NaN where even those are too few."""
    return np.array([centred_speed_at(t, pos, k, half_window_s, degree) for k in range(len(t))])


def centred_speed_at(
    t: np.ndarray, pos: np.ndarray, k: int, half_window_s: float, degree: int = 2
) -> float:
    """The speed at sample ``k`` of :func:`_centred_speed` (NaN where too few samples)."""
    n = len(t)
    m = np.abs(t - t[k]) <= half_window_s + 1e-9
    if m.sum() < degree + 1:
        half = (degree + 1) // 2
        m = np.zeros(n, dtype=bool)
        m[max(k - half, 0) : k + half + 1] = True
    d = t[m] - t[k]
    if d.size < degree + 1:
        return math.nan
    A = np.vander(d, degree + 1, increasing=True)
    coef = np.linalg.lstsq(A, pos[m], rcond=None)[0]
    return float(np.linalg.norm(coef[1]))


def hand_motion(
    recording: Recording,
    start_s: float = -math.inf,
    stop_s: float = math.inf,
    *,
    half_window_s: float = HAND_SPEED_HALF_WINDOW_S,
    degree: int = HAND_SPEED_DEGREE,
    fast_fraction: float = 0.5,
) -> HandMotion:
    """The hand's peak speed and fast-phase direction between ``start_s`` and ``stop_s`` [s].

    The speed is that of a centred least-squares polynomial of ``degree`` in time over
    ``half_window_s`` either side of each sample (default: a cubic over +-25 ms, a
    Savitzky-Golay differentiator). Against the generator's noise-free truth on 80 seeds of 8
    synthetic operators (seeds 1000-1079; 120-360 Hz, marker noise, jitter) its peak is off by
    -1.6 % (mean) +- 1.4 % (sd); a quadratic over +-12.5 ms (three samples at 120 Hz) by
    -3.7 +- 2.1 %. Occluded frames are bridged by linear interpolation of the hand
    positions.
    """
    seen = ~np.isnan(recording.hand_m[:, 0])
    t_all = recording.t_s
    keep = seen & (t_all >= start_s - 0.05) & (t_all <= stop_s + 0.05)
    t = t_all[keep]
    pos = recording.hand_m[keep]
    nan = math.nan
    if t.size < degree + 1:
        return HandMotion(nan, nan, nan, nan)
    speed = _centred_speed(t, pos, half_window_s, degree)
    inside = (t >= start_s) & (t <= stop_s) & np.isfinite(speed)
    if not np.any(inside):
        return HandMotion(nan, nan, nan, nan)
    speed_in = np.where(inside, speed, -np.inf)
    k = int(np.nanargmax(speed_in))
    peak = float(speed[k])
    lo = hi = k
    while lo > 0 and speed[lo - 1] >= fast_fraction * peak:
        lo -= 1
    while hi < len(t) - 1 and speed[hi + 1] >= fast_fraction * peak:
        hi += 1
    d = pos[hi] - pos[lo]
    az, el = direction_deg(float(d[0]), float(d[1]), float(d[2]))
    return HandMotion(peak, float(t[k]), az, el, (float(t[lo]), float(t[hi])))


@dataclass(frozen=True, slots=True)
class PeakMeterConfig:
    """Settings of :class:`PeakMeter`.

    Attributes:
        half_window_s: Half the width of the centred fit [s] (the judged estimator's).
        degree: Degree of the fitted polynomial (the judged estimator's).
        drop_fraction: The peak is reported once a later sample's speed is this fraction
            below it. A minimum-jerk hand's speed is flat at its peak (3 % lower ~0.07 of the
            movement time away, 6 ms of an 80 ms throw): a smaller drop reports noise
            wiggles before the peak, a larger one reports later.
        min_peak_speed_mps: A peak slower than this is not a throw's (the hand at rest, or
            cocking back, wiggles too) [m/s]; the detector's start rule asks for 7 m/s.
        lookback_s: Samples evaluated before the throw's start [s]: a throw detected late (the
            hand already near its peak) still has its peak.
        max_span_s: No peak this long after the throw's start [s]: none is reported.
    """

    half_window_s: float = HAND_SPEED_HALF_WINDOW_S
    degree: int = HAND_SPEED_DEGREE
    drop_fraction: float = 0.03
    min_peak_speed_mps: float = 5.0
    lookback_s: float = 0.06
    max_span_s: float = 0.4

    def __post_init__(self) -> None:
        if not (math.isfinite(self.half_window_s) and 0.0 < self.half_window_s <= 0.2):
            raise ConfigError(f"half_window_s={self.half_window_s} must be in (0, 0.2] s")
        if not (isinstance(self.degree, int) and 1 <= self.degree <= 5):
            raise ConfigError(f"degree={self.degree} must be an int in [1, 5]")
        if not (math.isfinite(self.drop_fraction) and 0.0 < self.drop_fraction < 1.0):
            raise ConfigError(f"drop_fraction={self.drop_fraction} must be in (0, 1)")
        if not (math.isfinite(self.min_peak_speed_mps) and self.min_peak_speed_mps >= 0.0):
            raise ConfigError(f"min_peak_speed_mps={self.min_peak_speed_mps} must be >= 0 m/s")
        for name in ("lookback_s", "max_span_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 5.0):
                raise ConfigError(f"{name}={value} must be in [0, 5] s")


@dataclass(frozen=True, slots=True)
class PeakMeasured:
    """The hand's peak was measured at ``t_s``: ``peak_speed_mps`` [m/s] at ``t_peak_s``."""

    t_s: float
    peak_speed_mps: float
    t_peak_s: float


class PeakMeter:
    """Measures one throw's peak hand speed as the samples arrive (see the module docstring).

    Feed every mocap frame's hand position to :meth:`update`; :meth:`start` arms it for a
    throw (from the detector's ``ThrowStarted``). It reports at most once per throw.
    """

    def __init__(self, config: PeakMeterConfig | None = None) -> None:
        self.config = config if config is not None else PeakMeterConfig()
        keep_s = self.config.lookback_s + 2.0 * self.config.half_window_s + 0.05
        self._keep_s = keep_s
        self._t: deque[float] = deque()
        self._p: deque[np.ndarray] = deque()
        self._started_s = math.nan
        self._next_s = -math.inf  # the first sample time not yet evaluated
        self._best = -math.inf
        self._best_t = math.nan

    @property
    def is_armed(self) -> bool:
        return math.isfinite(self._started_s)

    def start(self, t_s: float) -> None:
        """Measure the throw that started at ``t_s`` [s] (its samples from ``lookback_s``
        before it)."""
        self._started_s = float(t_s)
        self._next_s = float(t_s) - self.config.lookback_s
        self._best = -math.inf
        self._best_t = math.nan

    def stop(self) -> None:
        """Stop measuring (the throw ended, or its peak was reported)."""
        self._started_s = math.nan

    def reset(self) -> None:
        """Forget every sample (a restarted stream)."""
        self.stop()
        self._t.clear()
        self._p.clear()

    def update(self, t_s: float, hand_m: Sequence[float] | np.ndarray) -> PeakMeasured | None:
        """Take one frame's hand position (NaN: occluded, skipped); the peak once measured."""
        hand = np.asarray(hand_m, dtype=float)
        if not (math.isfinite(t_s) and hand.shape == (3,) and np.all(np.isfinite(hand))):
            return None
        if self._t and t_s <= self._t[-1]:
            return None
        self._t.append(float(t_s))
        self._p.append(hand.copy())
        while self._t and self._t[0] < t_s - self._keep_s:
            self._t.popleft()
            self._p.popleft()
        if not self.is_armed:
            return None
        cfg = self.config
        if t_s > self._started_s + cfg.max_span_s + cfg.half_window_s:
            self.stop()
            return None
        # the samples whose +-half_window is complete and not yet evaluated
        complete_to = t_s - cfg.half_window_s
        if self._next_s > complete_to:
            return None
        t = np.fromiter(self._t, dtype=float, count=len(self._t))
        pos = np.array(self._p)
        for k in np.flatnonzero((t >= self._next_s) & (t <= complete_to + 1e-12)):
            self._next_s = float(t[k]) + 1e-9
            speed = centred_speed_at(t, pos, int(k), cfg.half_window_s, cfg.degree)
            if not math.isfinite(speed):
                continue
            if speed > self._best:
                self._best, self._best_t = speed, float(t[k])
            elif (
                self._best >= cfg.min_peak_speed_mps
                and speed < (1.0 - cfg.drop_fraction) * self._best
            ):
                self.stop()
                return PeakMeasured(float(t_s), float(self._best), self._best_t)
        return None
