"""Smoothing of the operator's retargeted joint angles before they become the manual command.

**Why.** The retargeted angles carry the mocap's noise: on the synthetic operators (quaternion
noise up to 1 deg per axis) 0.02-0.05 rad from frame to frame at the shoulder and elbow. Sent
as they are, at 100 Hz, their second difference is a commanded pocket acceleration of +-20-50 g,
and the arm (the firmware's PD) shook the head at +-5-9 g from tick to tick: more than the
net's 2 g hold, so the ball lifted off the net under manual control before a throw (seed 23's
fifth operator: 52 % slow, its plan throwing a ball that floated; ``docs/handover.md``).

**What.** :class:`OneEuroFilter` (Casiez, Roussel and Vogel, "1 Euro filter", CHI 2012), per
joint, at the frame rate: a first-order low-pass whose cutoff rises with the filtered speed,
``f_c = min_cutoff + beta |dx|``, so a still or slow arm is smoothed hard (2 Hz: 80 ms time
constant) and a throw is passed almost as it is (5 rad/s: 22 Hz, 7 ms). The speed itself is
low-passed at ``d_cutoff``. Frames further apart than ``max_gap_s`` (occlusion, a stalled
source) restart it at the new frame: no smoothing across a gap; a non-finite sample passes
through unchanged and restarts it too (the retargeter holds the last angles for a frame without
a pose, so none should come).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from throwopt.errors import ConfigError

__all__ = ["OneEuroConfig", "OneEuroFilter"]


@dataclass(frozen=True, slots=True)
class OneEuroConfig:
    """Tuning of :class:`OneEuroFilter`.

    Attributes:
        min_cutoff_hz: Cutoff at rest [Hz].
        beta_hz_per_rad_s: Cutoff added per rad/s of the filtered speed [Hz/(rad/s)].
        d_cutoff_hz: Cutoff of the speed estimate [Hz].
        max_gap_s: Frames further apart restart the filter [s].
    """

    min_cutoff_hz: float = 2.0
    beta_hz_per_rad_s: float = 4.0
    d_cutoff_hz: float = 5.0
    max_gap_s: float = 0.05

    def __post_init__(self) -> None:
        for name in ("min_cutoff_hz", "d_cutoff_hz", "max_gap_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"OneEuroConfig.{name}={value} must be finite and > 0")
        beta = self.beta_hz_per_rad_s
        if not (math.isfinite(beta) and beta >= 0.0):
            raise ConfigError(f"OneEuroConfig.beta_hz_per_rad_s={beta} must be finite and >= 0")


class OneEuroFilter:
    """A 1 Euro filter on a vector signal sampled at irregular times (one cutoff per element)."""

    def __init__(self, config: OneEuroConfig | None = None) -> None:
        self.config = config if config is not None else OneEuroConfig()
        self._x: np.ndarray | None = None
        self._dx: np.ndarray | None = None
        self._t_s = math.nan

    def reset(self) -> None:
        """Forget the past: the next sample passes as it is."""
        self._x = None
        self._dx = None
        self._t_s = math.nan

    def __call__(self, x: np.ndarray, t_s: float) -> np.ndarray:
        """The filtered value of the sample ``x`` taken at ``t_s`` [s] (a new array)."""
        x = np.asarray(x, dtype=float)
        if not (np.all(np.isfinite(x)) and math.isfinite(t_s)):
            self.reset()  # never carry a NaN in the state: start again at the next good sample
            return x.copy()
        dt = t_s - self._t_s
        if self._x is None or self._dx is None or not (0.0 < dt <= self.config.max_gap_s):
            self._x = x.copy()
            self._dx = np.zeros_like(x)
            self._t_s = float(t_s)
            return x.copy()
        c = self.config
        self._dx = self._dx + _alpha(c.d_cutoff_hz, dt) * ((x - self._x) / dt - self._dx)
        cutoff = c.min_cutoff_hz + c.beta_hz_per_rad_s * np.abs(self._dx)
        self._x = self._x + _alpha(cutoff, dt) * (x - self._x)
        self._t_s = float(t_s)
        return self._x.copy()


def _alpha(cutoff_hz: float | np.ndarray, dt_s: float) -> float | np.ndarray:
    """The smoothing factor of a first-order low-pass at ``cutoff_hz`` over a step ``dt_s``."""
    tau = 1.0 / (2.0 * math.pi * np.asarray(cutoff_hz))
    return 1.0 / (1.0 + tau / dt_s)
