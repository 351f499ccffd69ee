"""The client's re-plans to refined forecasts (``ClientConfig.replan_forecast_min_change``,
``replan_forecast_min_deg``) and their limits: one request in flight, a minimum interval, a
count per throw with the last one kept for the measured peak. Lock-step, the real planner on
its work clock, simulated AK80s on a virtual bus."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_client import recording_for, run_client
from test_replan import SEED, ReplanPort

from throwopt.operator.events import ForecastUpdated
from throwopt.teleop.inflight import PlanOutcome
from throwopt.teleop.replan import direction_change_deg


def _angle_by_law_of_cosines(a0: float, e0: float, a1: float, e1: float) -> float:
    a0, e0, a1, e1 = map(math.radians, (a0, e0, a1, e1))
    c = math.sin(e0) * math.sin(e1) + math.cos(e0) * math.cos(e1) * math.cos(a1 - a0)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def test_direction_change_is_the_angle_between_the_directions() -> None:
    rng = np.random.default_rng(5)
    for _ in range(200):
        a0, a1 = rng.uniform(-180.0, 180.0, 2)
        e0, e1 = rng.uniform(-80.0, 80.0, 2)
        expected = _angle_by_law_of_cosines(a0, e0, a1, e1)
        # acos loses digits near 0 and 180 deg; the cross/dot form does not
        assert direction_change_deg(a0, e0, a1, e1) == pytest.approx(expected, abs=1e-6)
    assert direction_change_deg(10.0, 20.0, 10.0, 20.0) == pytest.approx(0.0, abs=1e-12)
    assert direction_change_deg(0.0, 0.0, 0.0, 1e-4) == pytest.approx(1e-4, rel=1e-6)
    assert direction_change_deg(0.0, 0.0, 180.0, 0.0) == pytest.approx(180.0, abs=1e-9)


def _replan_requests(port: ReplanPort):
    return [r for r in port.requests if r.release_frames is not None]


def test_every_moved_forecast_is_replanned_within_the_limits(model) -> None:
    """Bounds so small that every refit counts: the re-plans are then held back only by
    the limits (one in flight, the interval, the count), and each is the forecast's."""
    port = ReplanPort(model)
    interval_s = 0.03
    client, reports, _, _ = run_client(
        model,
        recording_for(SEED),
        port=port,
        replan=True,
        replan_forecast_min_change=1e-6,
        replan_forecast_min_deg=1e-6,
        replan_min_interval_s=interval_s,
        replan_max_per_throw=3,
    )
    replans = client.replans
    forecasts = [r for r in replans if r.reason == "forecast"]
    assert forecasts, "no re-plan to a refined forecast"
    assert len(replans) <= 3 and len(forecasts) <= 2  # the last one is the peak's
    assert [r.reason for r in replans].count("peak") <= 1
    # each forecast re-plan aims where a forecast of that throw pointed, at its mapped speed
    updates = [e.forecast for r in reports for e in r.events if isinstance(e, ForecastUpdated)]
    for replan in forecasts:
        match = [
            f
            for f in updates
            if f.azimuth_deg == replan.request.azimuth_deg
            and f.elevation_deg == replan.request.elevation_deg
        ]
        assert match, replan
        speed = client.speed_map.robot_speed_mps(
            match[-1].peak_speed_mps, match[-1].azimuth_deg, match[-1].elevation_deg
        )
        assert replan.speed_mps == pytest.approx(speed, rel=1e-12)
    # never two requests in flight: each is sent no sooner than the one before was due (a
    # deadline, 10 ms on time, after it was sent)
    sent = sorted(
        [r.t_s for r in reports if r.intent is not None and r.intent.request is not None]
        + [r.t_s for r in replans]
    )
    assert all(b - a >= 0.01 - 1e-9 for a, b in zip(sent, sent[1:], strict=False)), sent
    # and at least the interval between two re-plan requests
    times = [r.t_s for r in replans]
    assert all(b - a >= interval_s - 1e-9 for a, b in zip(times, times[1:], strict=False)), times
    # what the arm ran: frames in their own limits, no step beyond the velocity limit
    q = np.array([r.output.q_cmd_rad for r in reports if r.output is not None])
    ratio = np.abs(np.diff(q, axis=0)) / (model.max_dq_rad_s * 0.01)
    assert ratio.max() <= 1.0 + 1e-9, ratio.max()
    assert client.counters.replans_requested == len(replans)
    taken = [r for r in reports if r.replan_outcome is not None]
    assert len(taken) == len(_replan_requests(port)) == len(replans)
    assert client.counters.replans_accepted >= 1


def test_forecasts_within_the_bounds_leave_the_plan_to_the_peak(model) -> None:
    port = ReplanPort(model)
    client, _, _, _ = run_client(
        model,
        recording_for(SEED),
        port=port,
        replan=True,
        replan_forecast_min_change=0.99,
        replan_forecast_min_deg=179.0,
    )
    assert all(r.reason == "peak" for r in client.replans), client.replans
    assert client.counters.replans_requested == len(client.replans) <= 1
    # the re-plan's direction is the running plan's, only the speed moves
    for replan in client.replans:
        first = client.accepted_plans[0].request
        assert first is not None
        assert replan.request.azimuth_deg == first.azimuth_deg
        assert replan.request.elevation_deg == first.elevation_deg
        assert replan.direction_change_deg == 0.0


def test_one_replan_per_throw_is_the_peaks(model) -> None:
    port = ReplanPort(model)
    client, reports, _, _ = run_client(
        model,
        recording_for(SEED),
        port=port,
        replan=True,
        replan_forecast_min_change=1e-6,
        replan_forecast_min_deg=1e-6,
        replan_max_per_throw=1,
    )
    assert [r.reason for r in client.replans] == ["peak"], client.replans
    assert any(r.replan_outcome is PlanOutcome.ACCEPTED for r in reports)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("replan_forecast_min_change", 0.0),
        ("replan_forecast_min_change", math.nan),
        ("replan_forecast_min_deg", -1.0),
        ("replan_min_interval_s", -0.01),
        ("replan_min_interval_s", math.inf),
        ("replan_max_per_throw", 0),
        ("late_join_ticks", -1),
        ("late_join_ticks", 1.5),
        ("late_join_ticks", 2),
    ],
)
def test_bad_replan_settings_say_which(field: str, value: float) -> None:
    from throwopt.errors import ConfigError
    from throwopt.teleop.config import ClientConfig

    with pytest.raises(ConfigError, match=field):
        ClientConfig(**{field: value})
