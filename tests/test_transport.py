"""Zenoh session configuration, key names, and a router joining peers on loopback."""

from __future__ import annotations

import argparse
import json

import pytest
import zenoh
from service_doubles import endpoint, free_port, planner_process, poll, session

from throwopt.errors import ConfigError
from throwopt.net.planclient import ZenohPlanner
from throwopt.net.transport import (
    PLAN_KEY,
    SessionSettings,
    add_zenoh_arguments,
    build_config,
    listen_endpoints,
    mocap_key,
    settings_from_args,
    status_key,
    telemetry_key,
)
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import PlanStatus

pytestmark = pytest.mark.timeout(90)


def _get(config, key: str):
    return json.loads(config.get_json(key))


def test_keys_live_under_throwopt_v1() -> None:
    assert PLAN_KEY == "throwopt/v1/plan"
    assert telemetry_key("c1") == "throwopt/v1/telemetry/c1"
    assert status_key("c1") == "throwopt/v1/status/c1"
    assert mocap_key("alice") == "throwopt/v1/mocap/alice"
    for bad in ("", "a/b", "*", "x$", " a"):
        with pytest.raises(ConfigError):
            mocap_key(bad)


def test_defaults_are_peer_on_loopback_without_multicast() -> None:
    config = build_config(SessionSettings())
    assert _get(config, "mode") == "peer"
    assert _get(config, "scouting/multicast/enabled") is False
    assert _get(config, "listen/endpoints") == []
    assert _get(config, "connect/endpoints") == []
    config = build_config(
        SessionSettings(listen=("tcp/127.0.0.1:7001",), connect=("tcp/127.0.0.1:7002",))
    )
    assert _get(config, "listen/endpoints") == ["tcp/127.0.0.1:7001"]
    assert _get(config, "connect/endpoints") == ["tcp/127.0.0.1:7002"]


def test_config_file_is_applied_and_flags_override_it(tmp_path) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text(
        '{ // a comment, JSON5\n mode: "client", connect: { endpoints: ["tcp/127.0.0.1:7010"] } }'
    )
    config = build_config(SessionSettings(config_path=str(path)))
    assert _get(config, "mode") == "client"
    assert _get(config, "connect/endpoints") == ["tcp/127.0.0.1:7010"]
    assert _get(config, "scouting/multicast/enabled") is False
    config = build_config(
        SessionSettings(config_path=str(path), mode="peer", connect=("tcp/127.0.0.1:7011",))
    )
    assert _get(config, "mode") == "peer"
    assert _get(config, "connect/endpoints") == ["tcp/127.0.0.1:7011"]
    with pytest.raises(ConfigError):
        build_config(SessionSettings(config_path=str(tmp_path / "missing.json5")))
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(ConfigError):
        build_config(SessionSettings(config_path=str(bad)))


def test_a_config_file_without_listen_endpoints_listens_on_none(tmp_path) -> None:
    """Zenoh's own default is every interface (``tcp/[::]:0`` for a peer): a file of only
    ``{mode: "peer"}`` had the planner service listen on ``*:<random port>`` while its ready
    line said it listened nowhere."""
    path = tmp_path / "peer.json5"
    path.write_text('{ mode: "peer" }')
    settings = SessionSettings(config_path=str(path))
    assert _get(build_config(settings), "listen/endpoints") == []
    assert listen_endpoints(settings) == []
    # endpoints the file sets, per mode or as a list, are kept and announced
    per_mode = tmp_path / "per_mode.json5"
    per_mode.write_text(
        '/* a block comment */ { mode: "router", listen: { endpoints: { router: '
        '["tcp/127.0.0.1:7012"], peer: ["tcp/127.0.0.1:7013"] } } }'
    )
    assert listen_endpoints(SessionSettings(config_path=str(per_mode))) == ["tcp/127.0.0.1:7012"]
    assert listen_endpoints(SessionSettings(config_path=str(per_mode), mode="peer")) == [
        "tcp/127.0.0.1:7013"
    ]
    listed = tmp_path / "listed.json5"
    listed.write_text('{ listen: { endpoints: ["tcp/127.0.0.1:7014"] } }')
    assert listen_endpoints(SessionSettings(config_path=str(listed))) == ["tcp/127.0.0.1:7014"]
    assert listen_endpoints(
        SessionSettings(config_path=str(listed), listen=("tcp/127.0.0.1:7015",))
    ) == ["tcp/127.0.0.1:7015"]


def test_a_config_file_that_names_zenohs_default_listen_endpoints_keeps_them(tmp_path) -> None:
    """Which endpoints a file sets is read from its keys, not from whether their value is
    Zenoh's default: written out, the default is the file's choice."""
    path = tmp_path / "everywhere.json5"
    path.write_text(
        '\ufeff{ "mode": "peer", /* listen: nowhere */ "listen": { "endpoints": '
        '{ "router": ["tcp/[::]:7447"], "peer": ["tcp/[::]:0"] } }, '
        'metadata: { note: "listen: in a string" } }'
    )
    settings = SessionSettings(config_path=str(path))
    assert listen_endpoints(settings) == ["tcp/[::]:0"]
    # a key "listen" only in a comment or a string does not count
    quiet = tmp_path / "quiet.json5"
    quiet.write_text(
        '{ mode: "peer", // listen: { endpoints: [...] }\n metadata: { n: "listen: no" } }'
    )
    assert listen_endpoints(SessionSettings(config_path=str(quiet))) == []


def test_a_listen_key_under_another_section_is_not_the_files_listen_endpoints(tmp_path) -> None:
    """Only the top-level ``listen/endpoints`` are the file's listen endpoints: a ``listen``
    key inside ``scouting`` (the multicast listener switch) sets none, so the session listens on
    no interface, not on Zenoh's default of every one."""
    path = tmp_path / "scouting.json5"
    path.write_text('{ mode: "peer", scouting: { multicast: { listen: false } } }')
    settings = SessionSettings(config_path=str(path))
    config = build_config(settings)
    assert _get(config, "listen/endpoints") == []
    assert _get(config, "scouting/multicast/listen") is False
    assert listen_endpoints(settings) == []
    assert _listening_locators(config) == [], "the session listens on an interface"
    # the reader of locators sees a listener where there is one
    loopback = endpoint(free_port())
    assert _listening_locators(build_config(SessionSettings(listen=(loopback,)))) == [loopback]


def test_a_listen_section_without_endpoints_sets_none(tmp_path) -> None:
    """``listen: {timeout_ms: ...}`` tunes the listener but names no endpoint: the session
    listens on none (not on Zenoh's default of every interface)."""
    path = tmp_path / "listen_timeout.json5"
    path.write_text('{ mode: "peer", listen: { timeout_ms: 1000 } }')
    settings = SessionSettings(config_path=str(path))
    assert _get(build_config(settings), "listen/endpoints") == []
    assert listen_endpoints(settings) == []


def _listening_locators(config) -> list[str]:
    """The locators a peer session opened with ``config`` listens on, read from its own admin
    space (``@/<zid>/peer``), which is switched on for this read only."""
    config.insert_json5("adminspace", "{ enabled: true, permissions: { read: true } }")
    zsession = zenoh.open(config)
    try:
        replies = list(zsession.get(f"@/{zsession.info.zid()}/peer", timeout=5.0))
    finally:
        zsession.close()
    found = [json.loads(r.ok.payload.to_bytes()) for r in replies if r.ok is not None]
    assert len(found) == 1, f"the session's admin space answered {len(found)} times"
    return [str(locator) for locator in found[0]["locators"]]


@pytest.mark.parametrize("text", ["[]", "// only a comment\n", "", '"peer"'])
def test_a_config_file_that_is_not_an_object_is_refused(tmp_path, text: str) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text(text)
    with pytest.raises(ConfigError, match="must hold a JSON5 object"):
        build_config(SessionSettings(config_path=str(path)))


def test_bad_settings_raise() -> None:
    with pytest.raises(ConfigError):
        SessionSettings(mode="satellite")
    with pytest.raises(ConfigError):
        SessionSettings(connect=("127.0.0.1:7447",))


def test_command_line_options() -> None:
    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser, default_connect=("tcp/127.0.0.1:7447",))
    settings = settings_from_args(parser.parse_args([]))
    assert settings.connect == ("tcp/127.0.0.1:7447",) and settings.mode is None
    settings = settings_from_args(
        parser.parse_args(
            [
                "--zenoh-mode",
                "client",
                "--connect",
                "tcp/127.0.0.1:1",
                "--connect",
                "tcp/127.0.0.1:2",
            ]
        )
    )
    assert settings.mode == "client"
    assert settings.connect == ("tcp/127.0.0.1:1", "tcp/127.0.0.1:2")
    settings = settings_from_args(parser.parse_args(["--config", "z.json5"]))
    assert settings.connect == () and settings.config_path == "z.json5"


def test_two_peers_talk_on_loopback() -> None:
    port = free_port()
    listener = session(listen=[endpoint(port)])
    try:
        talker = session(connect=[endpoint(port)])
        try:
            received: list[bytes] = []
            subscriber = listener.declare_subscriber(
                "throwopt/v1/test/ping", lambda s: received.append(s.payload.to_bytes())
            )

            def ping() -> bool:
                talker.put("throwopt/v1/test/ping", b"ping")
                return bool(received)

            assert poll(ping, timeout_s=10.0), "the peers never connected"
            subscriber.undeclare()
        finally:
            talker.close()
    finally:
        listener.close()


@pytest.mark.slow
def test_a_router_joins_a_planner_and_clients_that_only_know_the_router() -> None:
    """Router on one port; the planner service (a peer) and a client-mode session and a
    peer-mode session connect only to the router: plans flow through it."""
    router_port, planner_port = free_port(), free_port()
    router = session(listen=[endpoint(router_port)], mode="router")
    try:
        with planner_process(planner_port, "--connect", endpoint(router_port)) as planner:
            planner.wait_event("ready", 60.0)
            for mode in ("client", "peer"):
                zsession = session(connect=[endpoint(router_port)], mode=mode)
                try:
                    remote = ZenohPlanner(zsession, timeout_s=0.5)

                    def served(r: ZenohPlanner = remote) -> bool:
                        return r.plan(PlanRequest(0.0, 20.0, 3.0)).status.is_usable

                    plan = poll(served, timeout_s=15.0)
                    assert plan, f"no plan through the router for a {mode}-mode session"
                    assert remote.plan(PlanRequest(0.0, 20.0, 3.0)).status is PlanStatus.OK
                finally:
                    zsession.close()
    finally:
        router.close()
