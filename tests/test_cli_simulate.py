"""``throwopt simulate``: the JSON contract; manual via the CLI, assist with a planner double."""

from __future__ import annotations

import json

import numpy as np
import pytest
from plan_double import make_double_plan

from throwopt.cli import main
from throwopt.cli.simulate import _synthetic_recording
from throwopt.robot.model import load_model
from throwopt.sim.lockstep import simulate

KEYS = {"intent", "commands", "velocity_limit_rad_s", "ball", "measured"}
COMMAND_KEYS = {"t_s", "alpha", "q_manual_rad", "q_auto_rad", "q_cmd_rad"}


def check_contract(payload: dict) -> None:
    assert KEYS <= set(payload)
    assert COMMAND_KEYS <= set(payload["commands"])
    assert set(payload["intent"]) >= {"azimuth_deg", "elevation_deg", "speed_mps"}
    commands = payload["commands"]
    ticks = len(commands["t_s"])
    assert ticks > 100
    assert np.allclose(np.diff(commands["t_s"]), 0.01, atol=1e-9)
    for key in ("q_manual_rad", "q_auto_rad", "q_cmd_rad"):
        assert np.array(commands[key]).shape == (ticks, 4)
    limit = np.array(payload["velocity_limit_rad_s"])
    q = np.array(commands["q_cmd_rad"])
    assert np.all(np.abs(np.diff(q, axis=0)) <= limit * 0.01 + 1e-9)
    ball = payload["ball"]
    assert ball["release_t_s"] is not None
    samples = ball["samples"]
    assert np.allclose(np.diff(samples["t_s"]), 1 / 140, atol=1e-9)
    assert np.array(samples["position_m"]).shape == (len(samples["t_s"]), 3)
    assert set(payload["measured"]) >= {"azimuth_deg", "speed_mps"}


@pytest.mark.slow
def test_manual_mode_through_the_cli(tmp_path) -> None:
    out = tmp_path / "manual.json"
    assert main(["simulate", "--synthetic", "8301", "--mode", "manual", "--json", str(out)]) == 0
    payload = json.loads(out.read_text())
    check_contract(payload)
    assert all(a == 0.0 for a in payload["commands"]["alpha"])
    assert payload["commands"]["q_cmd_rad"] == payload["commands"]["q_manual_rad"]


@pytest.mark.slow
def test_assist_mode_with_a_planner_double() -> None:
    model = load_model()
    payload = simulate(
        _synthetic_recording(8302),
        mode="assist",
        model=model,
        solve=lambda request, deadline_s: make_double_plan(model, request),
        planner_latency_s=0.002,
    )
    json.dumps(payload, default=float)  # serialisable (write_json converts numpy)
    check_contract(payload)
    alpha = np.array(payload["commands"]["alpha"])
    assert alpha.max() > 0.99 and alpha[-1] == 0.0
    assert payload["plan"]["outcome"] == "accepted"
    assert payload["counters"]["plans_accepted"] == 1
    assert payload["seamless"]["handovers"] == 1


def test_no_recording_is_an_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--mode", "manual"]) == 2
    assert "RECORDING" in capsys.readouterr().err
