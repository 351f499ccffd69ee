"""``throwopt bench plan`` (direct): its figures by kind of start and the solving thread's CPU
time, on a few requests."""

from __future__ import annotations

import argparse
import json

from throwopt.benchmarks.plan import add_arguments, run
from throwopt.benchmarks.plan_requests import random_requests, start_kind


def test_requests_alternate_rest_and_moving_starts() -> None:
    requests = random_requests(6, 3, lambda az, el: 6.0)
    assert [start_kind(r) for r in requests] == ["rest", "moving"] * 3
    assert all(3.0 <= r.speed_mps <= 5.4 for r in requests)
    # the moving starts move, slower than a mid-throw start of the planner (2 rad/s)
    for r in requests[1::2]:
        assert r.start_dq_rad_s is not None and 0.0 < max(map(abs, r.start_dq_rad_s)) <= 1.0


def test_bench_plan_reports_each_kind_of_start_and_thread_time(tmp_path, capsys) -> None:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    out = tmp_path / "bench.json"
    assert run(parser.parse_args(["--n", "4", "--toppra", "0", "--json", str(out)])) == 0
    result = json.loads(out.read_text())
    assert result["n"] == 4 and result["ok"] == 4
    assert {k: v["n"] for k, v in result["by_start"].items()} == {"rest": 2, "moving": 2}
    for figures in (result, *result["by_start"].values()):
        thread, wall = figures["solve_thread_ms"], figures["solve_time_ms"]
        # one thread's CPU time never exceeds the wall time it ran in
        assert 0.0 < thread["p50"] and thread["max"] <= wall["max"] + 0.1, (thread, wall)
    assert result["blas_threads"] == 1
    # the plans no machine stall touched: a subset of each share, their figures among its own
    stalls = result["stalls"]
    assert stalls is not None and result["n_untouched"] == 4 - stalls["touched"]
    for figures in (result, *result["by_start"].values()):
        assert 0 <= figures["n_untouched"] <= figures["n"]
        if figures["n_untouched"]:
            kept, every = figures["solve_time_untouched_ms"], figures["solve_time_ms"]
            assert every["p50"] is not None and kept["max"] <= every["max"]
    assert sum(v["n_untouched"] for v in result["by_start"].values()) == result["n_untouched"]
    assert "mid-throw share (2)" in capsys.readouterr().out


def test_bench_plan_without_the_stall_probe(tmp_path) -> None:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    out = tmp_path / "bench.json"
    args = ["--n", "2", "--toppra", "0", "--no-stall-probe", "--json", str(out)]
    assert run(parser.parse_args(args)) == 0
    result = json.loads(out.read_text())
    assert result["stalls"] is None and result["n_untouched"] is None
    assert result["by_start"]["moving"]["solve_time_untouched_ms"] is None
