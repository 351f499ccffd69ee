"""The compiled forecast kernel against the numpy reference (a fast path against a slow one).

Every forecast the detector issues on seeded synthetic throws (random operators: arm lengths,
120/240/360 Hz, noise, dropouts, jitter) and the baseline beside the first one must agree
between ``compiled_forecast=True`` (the C kernel) and ``False`` (numpy) to rounding. The
tolerances are far below the brief's (speed 0.1 %, directions 0.05 deg): the kernel evaluates
the same operations in the same order, so the two differ by ~1e-13 (measured), and any larger
difference means a changed algorithm (a different grid point, sample or fast phase).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from throwopt.operator.config import DetectorConfig
from throwopt.operator.events import ForecastUpdated, ThrowStarted
from throwopt.operator.forecast import Forecast, forecaster, kernel
from throwopt.operator.forecast.kernel import load_kernel
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.recording import ArmFrame, Recording
from throwopt.operator.synthetic import (
    NON_THROW_KINDS,
    OperatorSpec,
    ThrowSpec,
    random_operator,
    random_throw,
    synthesize_non_throw,
    synthesize_throw,
)

SPEED_REL = 1e-9
ANGLE_DEG = 1e-7
TIME_S = 1e-9
RMS_DEG = 1e-9
PREDICTION_STEP_S = 0.0025  # the chain's prediction grid

pytestmark = pytest.mark.skipif(load_kernel() is None, reason="no C compiler: numpy path only")


def _forecasts(recording: Recording, config: DetectorConfig) -> list[tuple[Forecast, float]]:
    """Every forecast (first, its baseline, refits) with the chain fit's RMS residual [deg]."""
    detector = ThrowDetector(config)
    out: list[tuple[Forecast, float]] = []
    for frame in recording.frames():
        for event in detector.update(frame):
            if isinstance(event, ThrowStarted):
                out.append((event.forecast, detector.chain_fit_rms_deg))
                out.append((event.baseline, math.nan))
            elif isinstance(event, ForecastUpdated):
                out.append((event.forecast, detector.chain_fit_rms_deg))
    return out


def _assert_same(fast: Forecast, slow: Forecast, label: object) -> bool:
    """Both forecasts agree to rounding; returns whether their peak times were a tie."""
    assert fast.method == slow.method, (label, fast, slow)
    assert fast.t_s == slow.t_s, label
    assert fast.n_samples == slow.n_samples, (label, fast, slow)
    assert fast.peak_speed_mps == pytest.approx(slow.peak_speed_mps, rel=SPEED_REL), label
    steps = (fast.t_peak_s - slow.t_peak_s) / PREDICTION_STEP_S
    # the peak's time: equal, or -- where the predicted speed is flat to rounding (a tie
    # between prediction samples, e.g. a fit that sees no movement yet) -- whole steps apart
    # with the same peak speed (checked above)
    assert abs(steps - round(steps)) * PREDICTION_STEP_S < TIME_S, (label, fast, slow)
    is_tie = abs(steps) > 0.5
    assert fast.azimuth_deg == pytest.approx(slow.azimuth_deg, abs=ANGLE_DEG), label
    assert fast.elevation_deg == pytest.approx(slow.elevation_deg, abs=ANGLE_DEG), label
    if math.isnan(slow.duration_s):
        assert math.isnan(fast.duration_s), label
    else:
        assert fast.duration_s == pytest.approx(slow.duration_s, rel=SPEED_REL), label
    return is_tie


def _compare(recording: Recording, config: DetectorConfig, label: object) -> int:
    fast = _forecasts(recording, config)
    slow = _forecasts(recording, DetectorConfig(**{**_fields(config), "compiled_forecast": False}))
    assert len(fast) == len(slow), label
    for k, ((f, rms_f), (s, rms_s)) in enumerate(zip(fast, slow, strict=True)):
        assert not _assert_same(f, s, (label, k)), (label, k, f, s)  # no tie on these
        if not math.isnan(rms_s):
            assert rms_f == pytest.approx(rms_s, abs=RMS_DEG), (label, k)
    return len(fast)


def _fields(config: DetectorConfig) -> dict:
    return {name: getattr(config, name) for name in config.__slots__}


@pytest.mark.parametrize("seed", [2, 11])
def test_kernel_matches_the_reference_on_random_operators(seed: int) -> None:
    rng = np.random.default_rng(seed)
    compared = 0
    methods: set[str] = set()
    for k in range(20):
        sample = synthesize_throw(random_throw(rng), random_operator(rng), rng)
        compared += _compare(sample.recording, DetectorConfig(), (seed, k))
        methods.update(f.method for f, _ in _forecasts(sample.recording, DetectorConfig()))
    assert compared >= 60  # first forecast, baseline and refits of every throw
    assert {"chain_min_jerk", "constant_acceleration"} <= methods


@pytest.mark.parametrize("clocks", [1, 2])
def test_kernel_matches_the_reference_with_one_or_two_clocks(clocks: int) -> None:
    # the default (chain_clocks=0) chooses per forecast; one clock alone and the coupled two
    # clocks alone (both their speed and direction), on throws whose yaw and elbow lag the
    # shoulder by 10-45 ms and on one-clock throws
    rng = np.random.default_rng(40 + clocks)
    config = DetectorConfig(chain_clocks=clocks)
    compared = 0
    methods: set[str] = set()
    for k in range(8):
        spec = random_throw(rng)
        if k % 4:
            lag, ratio = float(rng.uniform(0.01, 0.045)), float(rng.uniform(0.6, 1.0))
            spec = dataclasses.replace(spec, distal_lag_s=lag, distal_duration_ratio=ratio)
        sample = synthesize_throw(spec, random_operator(rng), rng)
        compared += _compare(sample.recording, config, (clocks, k))
        methods.update(f.method for f, _ in _forecasts(sample.recording, config))
    assert compared >= 24
    expected = "chain_min_jerk" if clocks == 1 else "chain_two_clock_min_jerk"
    assert expected in methods


def test_the_default_takes_the_two_clocks_direction_on_lagged_throws_alike() -> None:
    # chain_clocks=0 on lagged throws (5-40 ms): both paths make the same choice on every
    # forecast, and both choices occur
    rng = np.random.default_rng(47)
    methods: list[str] = []
    for k in range(6):
        spec = dataclasses.replace(
            random_throw(rng), distal_lag_s=0.005 + 0.007 * k, distal_duration_ratio=0.8
        )
        sample = synthesize_throw(spec, random_operator(rng), rng)
        _compare(sample.recording, DetectorConfig(), ("default", k))
        methods += [f.method for f, _ in _forecasts(sample.recording, DetectorConfig())]
    assert {"chain_min_jerk", "chain_two_clock_min_jerk"} <= set(methods)


@pytest.mark.parametrize("rate_hz", [120.0, 240.0, 360.0])
def test_kernel_matches_the_reference_at_any_time(rate_hz: float) -> None:
    # detector.forecast(t) and baseline(t) on every frame from 150 ms before the true peak to
    # 100 ms after it: early, ill-conditioned fits, fits before the movement shows (the peak
    # time can then be a tie: see _assert_same), and fits after the peak
    operator = OperatorSpec(rate_hz=rate_hz, noise_m=0.002, dropout_probability=0.05)
    rng = np.random.default_rng(int(rate_hz))
    sample = synthesize_throw(random_throw(rng), operator, rng)
    fast = ThrowDetector(DetectorConfig(min_start_speed_mps=1e9))  # never starts: no refits
    slow = ThrowDetector(DetectorConfig(min_start_speed_mps=1e9, compiled_forecast=False))
    assert fast.is_forecast_compiled and not slow.is_forecast_compiled
    truth = sample.truth
    assert truth is not None
    checked = 0
    ties = []
    for frame in sample.recording.frames():
        fast.update(frame)
        slow.update(frame)
        if math.isnan(fast.velocity_mps[0]) or frame.t_s < truth.t_peak_s - 0.15:
            continue
        if frame.t_s > truth.t_peak_s + 0.1:
            break
        forecast = fast.forecast(frame.t_s)
        if _assert_same(forecast, slow.forecast(frame.t_s), frame.t_s):
            ties.append(forecast)
        assert fast.chain_fit_rms_deg == pytest.approx(slow.chain_fit_rms_deg, abs=RMS_DEG)
        assert not _assert_same(fast.baseline(frame.t_s), slow.baseline(frame.t_s), frame.t_s)
        checked += 1
    assert checked > 0.2 * rate_hz
    # ties only where the fit predicts no throw yet (a flat, slow speed profile), and rarely
    assert len(ties) <= 2 and all(f.peak_speed_mps < 2.0 for f in ties), ties


def test_too_few_arm_samples_fall_back_like_the_reference() -> None:
    # only the hand is seen: no arm samples, so the chain (and the arm) forecast cannot run and
    # both paths use the grid forecast
    for config in (DetectorConfig(), DetectorConfig(compiled_forecast=False)):
        detector = ThrowDetector(config)
        for k in range(40):
            t = 0.01 * k
            detector.update(ArmFrame(t, hand_m=(t, 0.0, 0.3)))
        assert detector.forecast(0.39).method == "min_jerk_grid"


def test_the_residual_check_still_falls_back_to_the_arm_forecast() -> None:
    # with a residual bound no fit meets, the kernel's chain fit hands over to the (numpy)
    # swing-twist arm forecast exactly as the reference does, and its residual is reported
    # (the hand-path fallback off: this joint-driven hand path starts straight enough for it)
    sample = synthesize_throw(ThrowSpec(), OperatorSpec(rate_hz=240.0), np.random.default_rng(6))
    strict = DetectorConfig(chain_max_rms_deg=1e-6, line_max_rms_m=0.0)
    n = _compare(sample.recording, strict, "strict")
    methods = [f.method for f, _ in _forecasts(sample.recording, strict)]
    assert n >= 3 and methods[0] == "arm_min_jerk", methods
    # and a bound at the fitted residual itself: the comparison is the same on both paths
    # (ungated: the first forecast on the same frame whichever forecast the bound picks)
    rms = _forecasts(sample.recording, DetectorConfig(is_first_forecast_gated=False))[0][1]
    chosen = []
    for bound in (rms * (1.0 - 1e-9), rms * (1.0 + 1e-9)):
        config = DetectorConfig(
            chain_max_rms_deg=bound, is_first_forecast_gated=False, line_max_rms_m=0.0
        )
        _compare(sample.recording, config, bound)
        chosen.append(_forecasts(sample.recording, config)[0][0].method)
    assert chosen == ["arm_min_jerk", "chain_min_jerk"]


def test_non_throws_and_the_waiting_first_forecast_match() -> None:
    # the non-throws (nothing may fire on either path) and a throw whose first forecast waits
    # for the elbow to extend (a larger extension threshold: the kernel's flexion check runs on
    # several frames)
    rng = np.random.default_rng(5)
    for kind in NON_THROW_KINDS:
        sample = synthesize_non_throw(kind, OperatorSpec(rate_hz=240.0), rng)
        assert _compare(sample.recording, DetectorConfig(), kind) == 0
    waiting = DetectorConfig(first_forecast_min_extension_deg=25.0)
    sample = synthesize_throw(ThrowSpec(), OperatorSpec(rate_hz=240.0), np.random.default_rng(8))
    fast = [e for e in _run(sample.recording, waiting) if isinstance(e, ThrowStarted)]
    assert len(fast) == 1 and fast[0].t_s > fast[0].t_rules_s  # it did wait
    assert _compare(sample.recording, waiting, "waiting") >= 2


def _run(recording: Recording, config: DetectorConfig) -> list:
    detector = ThrowDetector(config)
    events = []
    for frame in recording.frames():
        events += detector.update(frame)
    return events


def test_without_a_compiler_the_detector_runs_the_reference(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # no compiler: load_kernel says so (None, a warning) and the detector's forecasts are the
    # numpy reference's
    assert load_kernel(directory=tmp_path, compiler="no-such-compiler-throwopt") is None
    monkeypatch.setattr(forecaster, "load_kernel", lambda: None)
    sample = synthesize_throw(ThrowSpec(), OperatorSpec(rate_hz=240.0), np.random.default_rng(9))
    assert not ThrowDetector().is_forecast_compiled
    without = _forecasts(sample.recording, DetectorConfig())
    monkeypatch.undo()
    reference = _forecasts(sample.recording, DetectorConfig(compiled_forecast=False))
    assert [f for f, _ in without] == [f for f, _ in reference]
    assert without[0][0].method == "chain_min_jerk"


def test_the_kernel_is_built_once_and_reloaded_from_the_cache(tmp_path: Path) -> None:
    first = load_kernel(directory=tmp_path)
    assert first is not None and first.library.parent == tmp_path
    assert first.compile_s > 0.0
    assert load_kernel(directory=tmp_path) is first  # once per process
    kernel._LOADED.clear()  # a new process: loaded from the cache, not compiled
    again = load_kernel(directory=tmp_path)
    assert again is not None and again.library == first.library and again.compile_s == 0.0
    kernel._LOADED.clear()


def test_bound_kernel_checks_its_buffers() -> None:
    loaded = load_kernel()
    assert loaded is not None
    with pytest.raises(ValueError, match="arm ring"):
        loaded.bind(np.zeros((9, 256)), np.zeros((11, 512)), np.zeros(46))
    with pytest.raises(ValueError, match="history ring"):
        loaded.bind(np.zeros((10, 256)), np.zeros((11, 512)).T.copy().T, np.zeros(46))
    with pytest.raises(ValueError, match="parameters"):
        loaded.bind(np.zeros((10, 256)), np.zeros((11, 512)), np.zeros(10))
    assert ThrowDetector().is_forecast_compiled
    assert not ThrowDetector(DetectorConfig(compiled_forecast=False)).is_forecast_compiled


def _event_log(recording: Recording, config: DetectorConfig) -> list[str]:
    """Every event and the chain residual after it, as text (exact floats, NaN-safe)."""
    detector = ThrowDetector(config)
    out = []
    for frame in recording.frames():
        for event in detector.update(frame):
            out.append(f"{event!r} rms={detector.chain_fit_rms_deg!r}")
    return out


def test_warming_the_kernel_changes_no_event(monkeypatch: pytest.MonkeyPatch) -> None:
    # the warm frames before a throw (ThrowDetector._warm) run the kernel and read its
    # results, which the detector then discards: every event is the same with and without
    # them, on throws (120-360 Hz, noise, dropouts) and on the non-throws
    rng = np.random.default_rng(21)
    recordings = [
        synthesize_throw(random_throw(rng), random_operator(rng), rng).recording for _ in range(8)
    ]
    recordings += [
        synthesize_non_throw(kind, OperatorSpec(rate_hz=240.0), rng).recording
        for kind in NON_THROW_KINDS
    ]
    ThrowDetector(DetectorConfig())  # the process's warm-up (its own warm frame) done first
    warm_frames: list[float] = []
    original = ThrowDetector._warm

    def counting(self: ThrowDetector, t: float) -> None:
        warm_frames.append(t)
        original(self, t)

    monkeypatch.setattr(ThrowDetector, "_warm", counting)
    warmed = [_event_log(recording, DetectorConfig()) for recording in recordings]
    skipped: list[float] = []
    monkeypatch.setattr(ThrowDetector, "_warm", lambda self, t: skipped.append(t))
    cold = [_event_log(recording, DetectorConfig()) for recording in recordings]
    assert len(warm_frames) >= 8, warm_frames  # at least one per throw
    # the same frames would have warmed (and more: a skipped warm does not reset the interval)
    assert set(warm_frames) <= set(skipped)
    assert warmed == cold
    assert sum(len(events) for events in warmed) >= 8 * 3


def test_a_warm_frame_comes_just_before_the_first_forecast() -> None:
    # at 240 Hz the detector warms the kernel on a frame at most 20 ms before each first
    # forecast (so that the first forecast's frame runs at the kernel's warm cost)
    rng = np.random.default_rng(22)
    for k in range(10):
        operator = dataclasses.replace(random_operator(rng), rate_hz=240.0)
        sample = synthesize_throw(random_throw(rng), operator, rng)
        detector = ThrowDetector(DetectorConfig(min_start_speed_mps=7.0))
        starts = []
        for frame in sample.recording.frames():
            if any(isinstance(e, ThrowStarted) for e in detector.update(frame)):
                starts.append(frame.t_s - detector.last_warm_s)
        assert len(starts) == 1 and 0.0 < starts[0] <= 0.02, (k, starts)


def _same_bits(a: tuple[float, ...] | None, b: tuple[float, ...] | None) -> bool:
    """Both None, or the same values bit for bit (NaN equal to NaN)."""
    if a is None or b is None:
        return a is b
    return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)


def test_the_kernels_cpu_variants_agree_exactly(tmp_path: Path) -> None:
    # the grid evaluation has an AVX2 clone chosen at load time; without the clones (the
    # portable code only) every chain forecast and baseline is bitwise the same
    clones = "#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)"
    assert clones in kernel._SOURCE
    source = kernel._SOURCE.replace(clones, "#if 0")
    original = kernel._SOURCE
    try:
        kernel._SOURCE = source
        portable = kernel._build(tmp_path, "gcc")
    finally:
        kernel._SOURCE = original
    assert portable is not None
    config = DetectorConfig(min_start_speed_mps=1e9)  # never starts: forecasts on demand
    rng = np.random.default_rng(23)
    compared = 0
    for rate_hz in (120.0, 240.0, 360.0):
        operator = OperatorSpec(rate_hz=rate_hz, noise_m=0.002, dropout_probability=0.05)
        sample = synthesize_throw(random_throw(rng), operator, rng)
        detector = ThrowDetector(config)
        default = detector._forecaster.bound_kernel
        assert default is not None
        arm, history = detector._arm, detector._history
        assert arm.data is not None and history.data is not None
        other = portable.bind(arm.data, history.data, default._par)
        for frame in sample.recording.frames():
            detector.update(frame)
            rings = (frame.t_s, arm.head, arm.count, history.head, history.count)
            chain = default.chain(*rings)
            assert _same_bits(other.chain(*rings), chain), frame.t_s
            assert _same_bits(other.line(*rings), default.line(*rings)), frame.t_s
            assert _same_bits(other.arm(*rings), default.arm(*rings)), frame.t_s
            assert _same_bits(
                other.grid(frame.t_s, history.head, history.count),
                default.grid(frame.t_s, history.head, history.count),
            ), frame.t_s
            assert other.baseline(frame.t_s, history.head, history.count) == default.baseline(
                frame.t_s, history.head, history.count
            )
            compared += chain is not None
    assert compared > 100


def test_the_kernel_is_built_from_the_c_file_shipped_with_the_package() -> None:
    # one source: the C files beside the module, joined (pyproject ships throwopt/**/*.c as
    # package data)
    here = Path(kernel.__file__)
    names = ("kernel.c", "arm_kernel.c", "select_kernel.c", "velocity_kernel.c")
    shipped = [here.with_name(name).read_text(encoding="ascii") for name in names]
    assert kernel._SOURCE == "".join(shipped)
    entries = ("call_chain", "call_warm", "call_line", "call_arm", "call_grid", "call_forecast")
    for entry in (*entries, "call_velocity"):
        assert f"int {entry}(" in kernel._SOURCE, entry
    pyproject = (Path(__file__).resolve().parents[1] / "pyproject.toml").read_text()
    assert '"**/*.c"' in pyproject
