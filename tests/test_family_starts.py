"""The plan requests detection makes for the generator's operator families
(``throwopt.benchmarks.family_starts``, ``bench plan --starts families``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from throwopt.benchmarks.family_starts import (
    collect_requests,
    describe,
    family_requests,
    write_requests,
)
from throwopt.benchmarks.plan_requests import random_requests
from throwopt.cli import main
from throwopt.errors import ConfigError


def test_the_shipped_starts_move_as_detection_starts_do() -> None:
    requests = family_requests()
    assert len(requests) >= 40
    fast = describe(requests)["max_joint_speed_rad_s"]
    # the benchmark's own mid-throw share moves at most 1 rad/s per joint
    benchmark = [r for r in random_requests(40, 1, None) if r.start_dq_rad_s is not None]
    assert max(np.max(np.abs(r.start_dq_rad_s)) for r in benchmark) <= 1.0
    assert fast["median"] > 1.0
    for request in requests:
        assert request.start_q_rad is not None and len(request.start_q_rad) == 4
        assert np.all(np.isfinite(request.start_dq_rad_s))


def test_collected_starts_come_from_the_clients_own_requests(tmp_path) -> None:
    one = collect_requests(8001, operators_per_family=1, throws_each=1, families=("distal_lag",))
    assert [r["family"] for r in one] == ["distal_lag"]  # the throw asks
    assert all(max(abs(v) for v in r["start_dq_rad_s"]) > 1.0 for r in one)  # mid-throw
    path = tmp_path / "starts.json"
    write_requests(path, one, seed=8001)
    back = family_requests(path)
    assert [r.speed_mps for r in back] == pytest.approx([r["speed_mps"] for r in one])
    assert json.loads(path.read_text())["seed"] == 8001


def test_a_bad_starts_file_is_one_error(tmp_path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"requests": [{"azimuth_deg": 1}]}')
    with pytest.raises(ConfigError, match="family starts"):
        family_requests(bad)


def test_bench_plan_on_the_family_starts(tmp_path, capsys) -> None:
    out = tmp_path / "bench.json"
    argv = ["bench", "plan", "--starts", "families", "--n", "4", "--toppra", "0"]
    assert main([*argv, "--no-stall-probe", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["starts"] == "families" and result["n"] == 4
    assert result["by_start"]["moving"]["n"] == 4
    assert main(["bench", "plan", "--starts", "families", "--via", "zenoh"]) == 2
    assert "direct only" in capsys.readouterr().err
