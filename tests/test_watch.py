"""Telemetry with values (``Telemetry.values``: each event's numbers) and ``throwopt watch``,
over loopback Zenoh sessions."""

from __future__ import annotations

import json
import math

import pytest
from service_doubles import endpoint, free_port, poll, session

from throwopt.cli import main
from throwopt.net.transport import status_key, telemetry_key
from throwopt.net.wire import (
    Telemetry,
    WireError,
    decode_telemetry,
    encode_status,
    encode_telemetry,
)
from throwopt.operator.events import ThrowStarted
from throwopt.operator.forecast import Forecast
from throwopt.services.telemetry import event_values
from throwopt.services.watch import Watcher


def _forecast(speed: float = 12.5, azimuth: float = 7.0) -> Forecast:
    return Forecast(
        t_s=2.0,
        peak_speed_mps=speed,
        t_peak_s=2.04,
        azimuth_deg=azimuth,
        elevation_deg=-30.0,
        method="chain_min_jerk",
        speed_error_bound=0.08,
        azimuth_error_bound_deg=3.0,
    )


def test_a_throws_values_carry_its_forecast() -> None:
    started = ThrowStarted(2.0, _forecast(), _forecast(99.0), t_rules_s=1.98)
    values = event_values(started)
    assert values["forecast.peak_speed_mps"] == 12.5
    assert values["forecast.azimuth_deg"] == 7.0 and values["t_rules_s"] == 1.98
    assert not any(key.startswith("baseline") for key in values)


def test_values_go_over_the_wire_and_old_senders_still_decode() -> None:
    sample = Telemetry(
        "c",
        1.0,
        0.5,
        (0.0, 0.1, 0.2, 0.3),
        "assist",
        ("throw_started", "plan_accepted"),
        ({"forecast.peak_speed_mps": 12.5, "method": "chain"}, {"solve_ms": math.nan}),
    )
    back = decode_telemetry(encode_telemetry(sample))
    assert back.values == ({"forecast.peak_speed_mps": 12.5, "method": "chain"}, {"solve_ms": None})
    old = json.loads(encode_telemetry(sample))
    del old["values"]
    assert decode_telemetry(json.dumps(old).encode()).values == ({}, {})


@pytest.mark.parametrize(
    "values",
    [[{}], [{"a": {"nested": 1}}, {}], [{"a": [1, 2]}, {}], "values"],
)
def test_malformed_values_are_refused(values) -> None:
    sample = Telemetry("c", 1.0, 0.0, (0.0,) * 4, "manual", ("fault", "plan_late"))
    payload = json.loads(encode_telemetry(sample))
    payload["values"] = values
    with pytest.raises(WireError, match="value"):
        decode_telemetry(json.dumps(payload).encode())


def test_watch_shows_each_clients_forecast_and_plan() -> None:
    port = free_port()
    publisher = session(listen=[endpoint(port)])
    observer = session(connect=[endpoint(port)])
    watcher = Watcher(observer)
    try:
        forecast = event_values(ThrowStarted(2.0, _forecast(), _forecast(), t_rules_s=1.98))
        ticks = [
            Telemetry("arm-a", 2.0, 0.0, (0.0,) * 4, "manual", ("throw_started",), (forecast,)),
            Telemetry(
                "arm-a",
                2.01,
                0.3,
                (0.0,) * 4,
                "assist",
                ("plan_reply:ok", "plan_accepted"),
                ({"solve_ms": 4.2, "roundtrip_ms": 6.5, "deadline_ms": 25.0}, {"message": ""}),
            ),
        ]

        def publish() -> None:
            for tick in ticks:
                publisher.put(telemetry_key("arm-a"), encode_telemetry(tick))
            publisher.put(status_key("arm-b"), encode_status("arm-b", "safe", fault="motor 2"))

        assert poll(lambda: publish() or len(watcher.clients) == 2, timeout_s=10.0)
        lines = watcher.lines()
        a = next(line for line in lines if line.startswith("arm-a"))
        assert "forecast 12.5 m/s (+-8%) at +7.0 deg (+-3.0), 40 ms ahead" in a
        assert "reply ok solve 4.2 ms, round trip 6.5 of 25 ms" in a and "plan accepted" in a
        b = next(line for line in lines if line.startswith("arm-b"))
        assert b.startswith("arm-b: safe") and "fault: motor 2" in b
        assert watcher.rejected == 0
    finally:
        watcher.close()
        observer.close()
        publisher.close()


def test_watch_runs_for_its_duration_and_says_when_nobody_is_there(capsys) -> None:
    argv = ["watch", "--listen", endpoint(free_port()), "--duration", "0.3", "--every-s", "0.1"]
    assert main(argv) == 0
    assert "(no teleop client heard yet)" in capsys.readouterr().out
