"""The detector's per-frame work: a frame runs the forecast kernel's fit at most once (a pending
start that ends on the frame its candidate was tried reuses that candidate), and ``bench
detect``'s cost report counts the frames over the budget by what they ran."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import pytest

from throwopt.benchmarks import detect_cost
from throwopt.benchmarks.detect_cost import BUDGET_US, frame_kind, measure_family_cost
from throwopt.operator.config import DetectorConfig
from throwopt.operator.events import ForecastUpdated, ThrowEnded, ThrowStarted
from throwopt.operator.forecast import Forecast
from throwopt.operator.forecast.kernel import BoundKernel
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.synthetic_families import family_set

FORECAST = Forecast(1.0, 10.0, 1.03, 0.0, 0.0, "chain_min_jerk")


def test_frame_kind_names_what_the_frame_ran() -> None:
    started = ThrowStarted(1.0, FORECAST, FORECAST, t_rules_s=0.99)
    assert frame_kind([started], True, False, False) == "first"
    assert frame_kind([started, ThrowEnded(1.0, 0.99)], True, False, False) == "first"
    assert frame_kind([ForecastUpdated(1.0, FORECAST)], False, False, False) == "refit"
    assert frame_kind([], True, True, False) == "first_wait"
    assert frame_kind([], False, True, False) == "first_wait"  # the rules held on it
    assert frame_kind([], True, False, False) == "first_wait"  # the start was dropped
    assert frame_kind([], False, False, True) == "warm"
    assert frame_kind([], False, False, False) == "rules"


@pytest.fixture(scope="module")
def family_throws() -> list[Any]:
    """One throw of operator 0 of three families of seed 9000 (120, 240 and 360 Hz)."""
    out = []
    for family in ("slow_fast", "one_clock", "distal_lag"):
        (_, throws) = family_set(family, 9000, n_operators=1, n_throws_each=1)[0]
        out.append(throws[0])
    return out


def test_a_frame_runs_the_forecast_fit_at_most_once(
    family_throws: list[Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    detector = ThrowDetector(DetectorConfig())
    if not detector.is_forecast_compiled:
        pytest.skip("no C compiler: the numpy reference runs")
    fits = [0]
    issue_first, issue = BoundKernel.issue_first, BoundKernel.issue

    def counted_first(self: BoundKernel, *args: Any, **kwargs: Any) -> list[float]:
        values = issue_first(self, *args, **kwargs)
        warm = kwargs.get("warm", args[7] if len(args) > 7 else 0)
        if not warm and values[17]:  # the chain was fitted on this call
            fits[0] += 1
        return values

    def counted_issue(self: BoundKernel, *args: Any) -> list[float]:
        fits[0] += 1
        return issue(self, *args)

    monkeypatch.setattr(BoundKernel, "issue_first", counted_first)
    monkeypatch.setattr(BoundKernel, "issue", counted_issue)
    n_fitted = n_started = 0
    for throw in family_throws:
        detector = ThrowDetector(DetectorConfig())
        for frame in throw.recording.frames():
            fits[0] = 0
            events = detector.update(frame)
            assert fits[0] <= 1, (frame.t_s, events)
            n_fitted += fits[0]
            n_started += sum(isinstance(e, ThrowStarted) for e in events)
    assert n_started == len(family_throws)
    assert n_fitted > 3 * n_started  # the counter saw the pending starts' and refits' fits


def test_the_family_cost_counts_the_frames_over_budget_by_kind(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # every frame "costs" 1 us, but a throw's first forecast 80 us and every other frame of
    # its pending start 60 us: the report must find exactly those frames, in every repeat
    clock = [0]
    costs: list[int] = []
    update = ThrowDetector.update

    def timed_update(self: ThrowDetector, frame: Any) -> list[Any]:
        was_pending = self.is_throwing and not self.forecasts
        events = update(self, frame)
        is_first = any(isinstance(e, ThrowStarted) for e in events)
        is_pending = self.is_throwing and not self.forecasts
        costs.append(80_000 if is_first else 60_000 if (was_pending or is_pending) else 1_000)
        return events

    def thread_time_ns() -> int:
        # called before and after each update: the second call adds that frame's cost
        clock[0] += costs.pop() if costs else 0
        return clock[0]

    monkeypatch.setattr(ThrowDetector, "update", timed_update)
    monkeypatch.setattr(detect_cost.time, "thread_time_ns", thread_time_ns)
    report = measure_family_cost(DetectorConfig(), families=("one_clock",), repeats=2)
    row = report["families"]["one_clock"]
    assert report["repeats"] == 2
    kinds = row["over_budget_by_kind"]
    assert kinds.get("first") == 1, kinds
    assert set(kinds) <= {"first", "first_wait"}, kinds
    assert row["frames_over_budget"] == sum(kinds.values())
    assert row["frames_over_budget"] == row["frames_over_budget_any_repeat"]
    assert row["cpu_max_us"] == pytest.approx(80.0)
    assert row["max_by_kind_us"]["first"] == pytest.approx(80.0)
    assert row["max_by_kind_us"]["rules"] == pytest.approx(1.0)
    assert row["cpu_p50_us"] <= BUDGET_US


def test_a_first_forecast_the_gate_cannot_pass_fits_one_clock(
    family_throws: list[Any],
) -> None:
    """On every frame of the throws, the first forecast's call for the wait for the elbow
    (``is_path_only``: the chain's one clock only) against the full call: the same chain
    residual, duration, peak and its time, the same baseline, the same choice between the
    chain and its fallbacks and, where a fallback is chosen, the same forecast bit for bit;
    with the gate's lead window (``due_leads``), the full call's results where the one clock
    puts the peak in it, else the one clock's (``is_partial``). With the one clock's peak speed
    and time (``chain_two_clock_speed_weight=0``): the blend's default fits both clocks on every
    lead window's call (:func:`test_with_the_blend_the_lead_window_fits_both_clocks`)."""
    from throwopt.operator.forecast.settings import METHODS

    chain_codes = {METHODS.index("chain_min_jerk"), METHODS.index("chain_two_clock_min_jerk")}
    n_chain = n_two_clock = n_fallback = n_partial = 0
    one_clock = DetectorConfig(chain_two_clock_speed_weight=0.0)
    for frame, bound, rings in _kernel_frames(family_throws, one_clock):
        full = bound.issue_first(*rings)
        due = bound.issue_first(*rings, due_leads=(0.0, 0.05))
        is_partial = bound.is_partial
        one = bound.issue_first(*rings, is_path_only=True)
        # the gate's lead window: in it the full forecast, out of it the one clock
        if is_partial:
            assert _same(due, one) and not 0.0 < full[3] - frame.t_s <= 0.05, frame.t_s
            n_partial += 1
        else:
            assert _same(due, full), frame.t_s
        assert one[17] == full[17] and one[18] == full[18]
        if full[17]:
            assert one[0:4] == full[0:4], frame.t_s  # rms, duration, peak, t_peak
            assert one[7] == 0.0 and math.isnan(one[8])  # no coupled clocks
        assert one[10:14] == full[10:14]  # the baseline
        if full[38] in chain_codes:
            assert one[38] in chain_codes
            n_chain += 1
            n_two_clock += full[38] == METHODS.index("chain_two_clock_min_jerk")
        else:
            assert one[38:48] == full[38:48] or (
                math.isnan(one[47]) and one[38:47] == full[38:47]
            ), frame.t_s
            n_fallback += full[38] >= 0
    counts = (n_chain, n_two_clock, n_fallback, n_partial)
    assert n_chain > 30 and n_two_clock > 0 and n_fallback > 0, counts
    assert 0 < n_partial < n_chain, counts  # some in the lead window, some out of it


def test_with_the_blend_the_lead_window_fits_both_clocks(
    family_throws: list[Any],
) -> None:
    """With ``chain_two_clock_speed_weight`` above 0 (the default) the coupled clocks change
    the chain's peak and its time where they give its direction, so the gate's lead window
    (``due_leads``) makes the full call, bit for bit, never a partial one; the wait for the
    elbow's call (``is_path_only``) still fits the one clock only: the same residual and
    duration, the same choice between the chain and its fallbacks and, where a fallback is
    chosen, the same forecast bit for bit."""
    from throwopt.operator.forecast.settings import METHODS

    chain_codes = {METHODS.index("chain_min_jerk"), METHODS.index("chain_two_clock_min_jerk")}
    n_chain = n_blended = 0
    for frame, bound, rings in _kernel_frames(family_throws, DetectorConfig()):
        full = bound.issue_first(*rings)
        due = bound.issue_first(*rings, due_leads=(0.0, 0.05))
        assert not bound.is_partial and _same(due, full), frame.t_s
        one = bound.issue_first(*rings, is_path_only=True)
        assert one[17] == full[17] and one[18] == full[18]
        if full[17]:
            assert one[0:2] == full[0:2], frame.t_s  # rms, duration
            n_blended += full[7] == 1.0 and one[2:4] != full[2:4]
        if full[38] in chain_codes:
            assert one[38] in chain_codes
            n_chain += 1
        else:
            assert one[38:48] == full[38:48] or (
                math.isnan(one[47]) and one[38:47] == full[38:47]
            ), frame.t_s
    assert n_chain > 30 and n_blended > 0, (n_chain, n_blended)


def _kernel_frames(throws: list[Any], config: DetectorConfig) -> Iterator[tuple[Any, Any, tuple]]:
    """Each frame of ``throws`` fed to a detector with ``config``: the frame, the detector's
    bound kernel and its rings' state after the frame (``issue_first``'s arguments)."""
    for throw in throws:
        detector = ThrowDetector(config)
        bound = detector._forecaster.bound_kernel
        if bound is None:
            pytest.skip("no C compiler: the numpy reference runs")
        arm, history = detector._arm, detector._history
        for frame in throw.recording.frames():
            detector.update(frame)
            yield frame, bound, (frame.t_s, arm.head, arm.count, history.head, history.count)


def _same(a: list[float], b: list[float]) -> bool:
    """Whether two result lists are equal bit for bit (NaN equal to NaN)."""
    if len(a) != len(b):
        return False
    return all(x == y or (x != x and y != y) for x, y in zip(a, b, strict=True))
