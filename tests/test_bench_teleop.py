"""The teleop benchmark's figures and its report; no assertion on how fast the machine is."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

from throwopt.benchmarks import teleop
from throwopt.benchmarks.teleop import (
    TARGET_P99_MS,
    median_of_runs,
    period_errors_ms,
    summarize_ms,
    verdict,
)
from throwopt.errors import ConfigError
from throwopt.teleop.clock import DEFAULT_SPIN_S, RealtimeSettings


def test_period_errors_of_an_exact_grid_are_zero_and_a_late_tick_shows_twice() -> None:
    period = 0.01
    grid = 5.0 + period * np.arange(20)
    np.testing.assert_allclose(period_errors_ms(grid, period), 0.0, atol=1e-9)
    late = grid.copy()
    late[7] += 0.003  # tick 7 starts 3 ms late, tick 8 is back on the grid
    errors = period_errors_ms(late, period)
    assert errors.shape == (19,)
    np.testing.assert_allclose(errors[[6, 7]], [3.0, 3.0], atol=1e-9)
    np.testing.assert_allclose(np.delete(errors, [6, 7]), 0.0, atol=1e-9)
    assert period_errors_ms([1.0], period).size == 0


def test_summary_percentiles_by_hand() -> None:
    values = np.arange(1.0, 101.0)  # 1..100: linear interpolation between order statistics
    figures = summarize_ms(values)
    assert figures == pytest.approx({"p50": 50.5, "p90": 90.1, "p99": 99.01, "max": 100.0})
    empty = summarize_ms([])
    assert set(empty) == {"p50", "p90", "p99", "max"}
    assert all(math.isnan(v) for v in empty.values())


def test_median_of_runs_is_element_wise_and_keeps_labels() -> None:
    runs = [
        {"ticks": 10, "jitter": {"p99": 5.0, "max": 9.0}, "name": "a", "ok": True},
        {"ticks": 30, "jitter": {"p99": 1.0, "max": 2.0}, "name": "a", "ok": True},
        {"ticks": 20, "jitter": {"p99": 3.0, "max": 7.0}, "name": "a", "ok": True},
    ]
    median = median_of_runs(runs)
    assert median == {"ticks": 20.0, "jitter": {"p99": 3.0, "max": 7.0}, "name": "a", "ok": True}
    with pytest.raises(ConfigError):
        median_of_runs([])


def test_verdict_names_what_sets_the_p99() -> None:
    met = verdict(0.4, 0.2, TARGET_P99_MS)
    assert met["is_met"] and met["is_met_by_empty_loop"] and met["verdict"].startswith("met")
    floor = verdict(12.0, 10.0, TARGET_P99_MS)
    assert not floor["is_met"] and not floor["is_met_by_empty_loop"]
    assert "machine's floor" in floor["verdict"] and "10.000" in floor["verdict"]
    ours = verdict(3.0, 0.3, TARGET_P99_MS)
    assert not ours["is_met"] and ours["is_met_by_empty_loop"]
    assert "loop body" in ours["verdict"]
    assert verdict(1.0, 1.0, 1.0)["is_met"]  # the bound itself passes


def test_cli_defaults_follow_the_clock_default() -> None:
    parser = argparse.ArgumentParser()
    teleop.add_arguments(parser)
    args = parser.parse_args([])
    assert args.spin_ms == pytest.approx(DEFAULT_SPIN_S * 1e3)
    assert args.repeats == 3 and args.cpu is None and args.fifo_priority is None
    args = parser.parse_args(["--cpu", "1", "--cpu", "0", "--fifo-priority", "50"])
    assert args.cpu == [1, 0] and args.fifo_priority == 50


def test_measure_refuses_bad_settings_before_starting_anything() -> None:
    with pytest.raises(ConfigError, match="repeats"):
        teleop.measure(repeats=0)
    with pytest.raises(ConfigError, match="robot"):
        teleop.measure(robot="bus")
    with pytest.raises(ConfigError, match="duration_s"):
        teleop.measure(duration_s=0.0)


@pytest.mark.timeout(120)
@pytest.mark.slow
def test_a_short_run_reports_both_loops_per_repeat_and_their_medians() -> None:
    result = teleop.measure(
        duration_s=0.3,
        repeats=2,
        robot="thread",
        realtime=RealtimeSettings(freeze_gc=False, disable_gc=False),
    )
    assert result["repeats"] == 2 and len(result["runs"]) == 2
    for run in result["runs"]:
        for loop in ("teleop", "empty_loop"):
            figures = run[loop]
            assert figures["ticks"] >= 10
            for key in ("period_jitter_ms", "tick_work_ms", "wake_error_ms"):
                assert set(figures[key]) == {"p50", "p90", "p99", "max"}
                assert figures[key]["p50"] <= figures[key]["p99"] <= figures[key]["max"]
        assert set(run["teleop"]["latency_ms"]) == {"median", "p90", "p99", "max"}
    p99s = sorted(run["teleop"]["period_jitter_ms"]["p99"] for run in result["runs"])
    assert result["period_jitter_ms"]["p99"] == pytest.approx(np.median(p99s))
    target = result["target"]
    assert target["p99_ms"] == TARGET_P99_MS
    assert target["is_met"] == (result["period_jitter_ms"]["p99"] <= TARGET_P99_MS)
    assert target["is_met_by_empty_loop"] == (
        result["empty_loop"]["period_jitter_ms"]["p99"] <= TARGET_P99_MS
    )
    assert result["realtime"]["refused"] == ()
