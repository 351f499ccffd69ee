"""``throwopt simulate``: the JSON contract; manual via the CLI, assist with a planner double."""

from __future__ import annotations

import json

import numpy as np
import pytest
from plan_double import NOT_AIMED_CHECK, make_double_plan

from throwopt.cli import main
from throwopt.cli.simulate import _synthetic_recording
from throwopt.robot.model import load_model
from throwopt.sim.lockstep import simulate
from throwopt.teleop.config import ClientConfig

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
        config=ClientConfig(plan_check=NOT_AIMED_CHECK),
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


def _args(*extra: str):
    from throwopt.cli import build_parser

    return build_parser().parse_args(["simulate", "--synthetic", "3", *extra])


def test_the_default_clock_is_the_work_clock_with_the_deadline_as_latency() -> None:
    from throwopt.cli.simulate import planner_latency_s

    assert planner_latency_s(_args()) == pytest.approx(0.010, abs=1e-15)
    assert planner_latency_s(_args("--deadline-ms", "25")) == pytest.approx(0.025, abs=1e-15)
    assert planner_latency_s(_args("--planner-latency-ms", "4")) == pytest.approx(0.004, abs=1e-15)
    assert planner_latency_s(_args("--measured-latency")) is None


def test_a_measured_latency_and_a_fixed_one_are_refused_together(capsys) -> None:
    assert (
        main(["simulate", "--synthetic", "3", "--measured-latency", "--planner-latency-ms", "5"])
        == 2
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--measured-latency" in err and "--planner-latency-ms" in err


@pytest.mark.slow
def test_simulate_assists_by_default_and_says_it_planned_on_the_work_clock(tmp_path, capsys):
    """The real planner in process, as a user runs it: the throw is assisted, on the work clock
    (the budget is priced work, the plan counted as arriving one deadline after the request)."""
    out = tmp_path / "assist.json"
    assert main(["simulate", "--synthetic", "3", "--mode", "assist", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "  plan: accepted (planned on the work clock" in text, text
    assert "10 ms latency counted" in text, text
    payload = json.loads(out.read_text())
    assert payload["planner_clock"] == "work" and payload["planner_latency_ms"] == 10.0
    assert payload["plan"]["outcome"] == "accepted"
    assert max(payload["commands"]["alpha"]) > 0.99


def test_the_output_names_the_clock_and_the_solve_time() -> None:
    from throwopt.cli.simulate import clock_phrase

    wall = {"planner_clock": "wall", "planner_latency_ms": None, "plan": {"solve_time_ms": 6.25}}
    assert clock_phrase(wall) == (
        "planned on the wall clock: the measured solve time counted; the solve took 6.2 ms of "
        "wall time"
    )
    work = {"planner_clock": "work", "planner_latency_ms": 7.5, "plan": {"solve_time_ms": None}}
    assert (
        clock_phrase(work)
        == "planned on the work clock: a budget of priced work, 7.5 ms latency counted"
    )
