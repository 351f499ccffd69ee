"""The coupled two-clock fit (``throwopt.operator.forecast.lagged``): it recovers the lag and
the duration ratio of joint angles made with known ones, the model choice keeps one clock for
angles on one clock, and the detector's forecast follows a lagging elbow."""

from __future__ import annotations

import math

import numpy as np
import pytest

from throwopt.operator.config import DetectorConfig
from throwopt.operator.events import ThrowStarted
from throwopt.operator.forecast.chain import ChainGrid, fit_clock
from throwopt.operator.forecast.lagged import fit_lagged_clocks, prefers_lagged
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.synthetic import OperatorSpec, ThrowSpec, synthesize_throw

CONFIG = DetectorConfig()
GRID = ChainGrid.from_config(CONFIG)
GRID_ARRAYS = (GRID.grid_log_durations, GRID.grid_phases, GRID.log_step, GRID.phase_step)
# a cocked pose and a release pose of the chain (pitch, roll, yaw, elbow) [rad]
START = np.array([2.6, 0.2, 0.5, 1.9])
END = np.array([1.2, 0.05, -0.6, 0.15])


def _progress(tau: np.ndarray) -> np.ndarray:
    # minimum jerk, written out here (not the module's): 10 x^3 - 15 x^4 + 6 x^5
    x = np.clip(tau, 0.0, 1.0)
    return 10.0 * x**3 - 15.0 * x**4 + 6.0 * x**5


def _angles(t: np.ndarray, onset: float, duration: float, lag: float, ratio: float) -> np.ndarray:
    """Pitch and roll on (onset, duration), yaw and elbow on (onset + lag, ratio duration)."""
    near = _progress((t - onset) / duration)
    far = _progress((t - onset - lag) / (ratio * duration))
    progress = np.column_stack((near, near, far, far))
    return START + (END - START) * progress


@pytest.mark.parametrize(
    ("duration", "lag", "ratio"), [(0.2, 0.03, 0.8), (0.15, 0.045, 0.65), (0.25, 0.012, 0.95)]
)
def test_the_fit_recovers_known_lags(duration: float, lag: float, ratio: float) -> None:
    # 240 Hz samples from 20 ms before the onset to "now", 90 % into the shoulder's movement
    # (the fit's phases reach 0.95 of a clock: a forecast is made during the movement)
    onset = -0.9 * duration
    t = np.arange(0.0, -onset + 0.02, 1.0 / 240.0)[::-1] * -1.0
    rng = np.random.default_rng(3)
    q = _angles(t, onset, duration, lag, ratio) + rng.normal(0.0, 0.002, (t.size, 4))
    durations, onsets, start, move, rms, ssr = fit_lagged_clocks(CONFIG, GRID_ARRAYS, t, q)
    assert onsets[0] == onsets[1] and onsets[2] == onsets[3]
    assert durations[0] == durations[1] and durations[2] == durations[3]
    assert onsets[2] - onsets[0] == pytest.approx(lag, abs=0.004)
    assert durations[2] / durations[0] == pytest.approx(ratio, abs=0.05)
    assert durations[0] == pytest.approx(duration, rel=0.05)
    assert onsets[0] == pytest.approx(onset, abs=0.005)
    np.testing.assert_allclose(start + move, END, atol=0.03)
    # near the noise (the grid's resolution adds a little), far below one clock's misfit
    assert 0.0015 < rms < 0.004 and rms < 0.5 * fit_clock(CONFIG, GRID, t, q)[4]
    assert ssr == pytest.approx(rms * rms * q.size)


def test_one_clock_angles_keep_one_clock_and_lagged_ones_do_not() -> None:
    # the model choice: the two extra parameters must pay for themselves. Angles on one
    # clock (lag 0, ratio 1) with noise: one clock; with a 30 ms lag: the two clocks
    duration = 0.2
    onset = -0.7 * duration  # now: 70 % into the shoulder's movement
    t = np.arange(onset - 0.02, 0.0, 1.0 / 240.0)
    for seed in range(4):
        rng = np.random.default_rng(seed)
        noise = rng.normal(0.0, 0.004, (t.size, 4))
        for lag, ratio, expected in ((0.0, 1.0, False), (0.03, 0.8, True)):
            q = _angles(t, onset, duration, lag, ratio) + noise
            rms_one = fit_clock(CONFIG, GRID, t, q)[4]
            ssr_lagged = fit_lagged_clocks(CONFIG, GRID_ARRAYS, t, q)[5]
            ssr_one = rms_one**2 * q.size
            ratio = CONFIG.chain_two_clock_ratio
            assert prefers_lagged(ssr_one, ssr_lagged, q.size, ratio) is expected, (seed, lag)


def test_prefers_lagged_refuses_degenerate_fits() -> None:
    assert not prefers_lagged(0.0, 0.0, 40)
    assert not prefers_lagged(1.0, 0.0, 40)
    assert not prefers_lagged(1.0, 0.5, 1)
    assert not prefers_lagged(1.0, 1.0, 40)  # no better: the penalty is not paid
    assert prefers_lagged(1.0, 0.5, 40)
    assert not prefers_lagged(1.0, 0.5, 40, rms_ratio=1.5)  # sqrt 2 is not 1.5
    assert prefers_lagged(1.0, 0.5, 40, rms_ratio=1.4)


def _first_forecast(spec: ThrowSpec, config: DetectorConfig, seed: int):
    sample = synthesize_throw(spec, OperatorSpec(rate_hz=240.0), np.random.default_rng(seed))
    detector = ThrowDetector(config)
    for frame in sample.recording.frames():
        for event in detector.update(frame):
            if isinstance(event, ThrowStarted):
                return event.forecast, sample.truth
    raise AssertionError("no throw detected")


def test_the_default_forecast_follows_a_lagging_elbow() -> None:
    # yaw and elbow 30 ms behind the shoulder: the one-clock direction is off by tens of
    # degrees, the default (the two clocks' direction) within a few
    errors = {}
    for clocks in (1, 0):
        config = DetectorConfig(chain_clocks=clocks)
        worst = 0.0
        for seed in (1, 2, 3):
            spec = ThrowSpec(peak_speed_mps=12.0, distal_lag_s=0.03, distal_duration_ratio=0.8)
            forecast, truth = _first_forecast(spec, config, seed)
            error = abs((forecast.azimuth_deg - truth.azimuth_deg + 180.0) % 360.0 - 180.0)
            worst = max(worst, error)
            if clocks == 0:
                assert forecast.method == "chain_two_clock_min_jerk"
        errors[clocks] = worst
    assert errors[0] < 5.0 < errors[1], errors


def test_one_clock_throws_keep_the_one_clock_forecast() -> None:
    for seed in (1, 2, 3):
        forecast, _ = _first_forecast(ThrowSpec(peak_speed_mps=12.0), DetectorConfig(), seed)
        assert forecast.method == "chain_min_jerk"
        assert math.isfinite(forecast.peak_speed_mps)
