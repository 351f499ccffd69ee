"""The 1 Euro filter on the retargeted angles: against a scalar transcription of the paper's
algorithm, its ramp lag against the closed form, noise, gaps, bad settings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from throwopt.errors import ConfigError
from throwopt.operator.filters import OneEuroConfig, OneEuroFilter


def _reference(xs: list[float], ts: list[float], c: OneEuroConfig) -> list[float]:
    """Casiez et al.'s algorithm for one scalar, written out as in the paper."""

    def alpha(cutoff: float, te: float) -> float:
        tau = 1.0 / (2.0 * math.pi * cutoff)
        return 1.0 / (1.0 + tau / te)

    out = [xs[0]]
    x_hat, dx_hat = xs[0], 0.0
    for i in range(1, len(xs)):
        te = ts[i] - ts[i - 1]
        dx = (xs[i] - x_hat) / te
        dx_hat = dx_hat + alpha(c.d_cutoff_hz, te) * (dx - dx_hat)
        cutoff = c.min_cutoff_hz + c.beta_hz_per_rad_s * abs(dx_hat)
        x_hat = x_hat + alpha(cutoff, te) * (xs[i] - x_hat)
        out.append(x_hat)
    return out


def test_it_is_the_papers_filter_on_each_joint() -> None:
    rng = np.random.default_rng(7)
    t = np.cumsum(rng.uniform(0.002, 0.004, 400))  # irregular frame times
    x = np.column_stack([np.sin(3.0 * t), 2.0 * t, rng.normal(0.0, 0.05, t.size), 0 * t])
    config = OneEuroConfig()
    f = OneEuroFilter(config)
    got = np.array([f(row, ti) for row, ti in zip(x, t, strict=True)])
    for j in range(x.shape[1]):
        np.testing.assert_allclose(
            got[:, j], _reference(list(x[:, j]), list(t), config), atol=1e-12
        )


def test_a_ramp_lags_by_the_time_constant_its_speed_gives() -> None:
    """On a ramp at ``v`` sampled every ``h`` the filter settles to a lag ``L = v tau``, the
    time constant ``tau = 1 / (2 pi f_c)`` of a cutoff ``f_c = min_cutoff + beta s`` set by the
    speed it sees, ``s = (L + v h) / h`` (the sample against the last filtered value, as in
    the paper): solved here as a fixed point, independently of the filter's recursion."""
    config = OneEuroConfig()
    h = 1.0 / 360.0
    for v in (0.5, 5.0, 20.0):
        t = np.arange(0.0, 2.0, h)
        f = OneEuroFilter(config)
        out = [f(np.array([v * ti]), ti)[0] for ti in t]
        lag = v * t[-1] - out[-1]
        expected = 0.0
        for _ in range(200):
            cutoff = config.min_cutoff_hz + config.beta_hz_per_rad_s * (expected + v * h) / h
            expected = v / (2.0 * math.pi * cutoff)
        assert lag == pytest.approx(expected, rel=1e-3), (v, lag, expected)
        assert lag < 0.03  # a throw at 20 rad/s passes 1.3 ms late


def test_noise_at_rest_is_smoothed() -> None:
    """0.01 rad of frame-to-frame noise at 240 Hz (the synthetic operators' retargeted angles
    carry 0.02-0.05 rad at most) comes out at about a quarter."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 2.0, 1.0 / 240.0)
    noisy = 1.0 + rng.normal(0.0, 0.01, (t.size, 4))
    f = OneEuroFilter()
    out = np.array([f(row, ti) for row, ti in zip(noisy, t, strict=True)])
    assert np.std(out[t > 0.5] - 1.0) < 0.35 * 0.01


def test_a_gap_or_a_nan_restarts_it_and_bad_settings_are_refused() -> None:
    f = OneEuroFilter()
    f(np.zeros(4), 0.0)
    f(np.zeros(4), 0.004)
    after_gap = f(np.full(4, 0.7), 0.2)  # 196 ms later: no smoothing across the gap
    np.testing.assert_array_equal(after_gap, np.full(4, 0.7))
    f(np.full(4, 0.7), 0.204)
    nan = f(np.full(4, math.nan), 0.208)  # passed through, and not kept
    assert np.all(np.isnan(nan))
    np.testing.assert_array_equal(f(np.full(4, 0.5), 0.212), np.full(4, 0.5))
    for bad in ({"min_cutoff_hz": 0.0}, {"beta_hz_per_rad_s": -1.0}, {"max_gap_s": math.nan}):
        with pytest.raises(ConfigError):
            OneEuroConfig(**bad)
