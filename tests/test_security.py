"""Mutual TLS and access control on loopback (``throwopt security init`` and the shipped role
configurations), ``--config`` for the programs, and the planner fail-over on SIGTERM.

The TLS sessions are shared within the module (handshakes cost): one genuine planner, teleop
and bridge, and rogues that try what an attacker on the network would.
"""

from __future__ import annotations

import json
import os
import stat
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import json5
import pytest
import zenoh
from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.x509.oid import NameOID
from service_doubles import (
    SERVED_REQUEST,
    ServiceProcess,
    cli_popen,
    endpoint,
    free_port,
    planner_process,
    poll,
    run_cli,
    session,
)

from throwopt.cli import main
from throwopt.errors import ConfigError
from throwopt.net.planclient import ZenohPlanner
from throwopt.net.security import ROLES, SecurityFiles, init_security_dir, template_text
from throwopt.net.transport import (
    PLAN_KEY,
    SessionSettings,
    build_config,
    endpoints_in_effect,
    mocap_key,
    open_session,
    telemetry_key,
)

MOCAP = mocap_key("operator")
#: How long a rogue keeps trying once it is (or would be) connected [s].
ATTACK_S = 1.0


def tls(port: int) -> str:
    return f"tls/127.0.0.1:{port}"


@pytest.fixture(scope="module")
def keys(tmp_path_factory) -> SecurityFiles:
    return init_security_dir(tmp_path_factory.mktemp("keys"))


@pytest.fixture(scope="module")
def other_ca(tmp_path_factory) -> SecurityFiles:
    return init_security_dir(tmp_path_factory.mktemp("other_ca"))


def _cert(path: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def test_init_makes_a_ca_and_a_certificate_per_role_named_by_the_role(keys, other_ca) -> None:
    ca = _cert(keys.ca_certificate)
    assert stat.S_IMODE(keys.directory.stat().st_mode) == 0o700
    assert stat.S_IMODE((keys.directory / "ca.key").stat().st_mode) == 0o600
    for role in ROLES:
        cert = _cert(keys.certificate(role))
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == role
        cert.verify_directly_issued_by(ca)  # raises unless the CA signed it
        with pytest.raises((ValueError, InvalidSignature)):  # nor does another CA's
            cert.verify_directly_issued_by(_cert(other_ca.ca_certificate))
        key = serialization.load_pem_private_key(keys.key(role).read_bytes(), None)
        assert key.public_key() == cert.public_key(), f"{role}.key is not {role}.pem's key"
        assert stat.S_IMODE(keys.key(role).stat().st_mode) == 0o600
        basic = cert.extensions.get_extension_for_class(x509.BasicConstraints).value
        assert not basic.ca, f"{role}.pem must not be a CA"
        text = keys.configs[role].read_text()
        assert "${keys}" not in text and str(keys.directory) in text


def test_init_refuses_to_overwrite_and_says_so_in_one_line(tmp_path, capsys) -> None:
    target = tmp_path / "keys"
    target.mkdir()
    (target / "teleop.key").write_text("precious")
    assert main(["security", "init", str(target)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "teleop.key" in err[0] and "overwrite" in err[0], err
    assert sorted(p.name for p in target.iterdir()) == ["teleop.key"], "wrote beside it"
    assert (target / "teleop.key").read_text() == "precious"
    assert main(["security", "init", str(target / "teleop.key")]) == 2  # a file, not a dir
    assert main(["security", "init", str(tmp_path / "new"), "--host", "two words"]) == 2
    assert not (tmp_path / "new").exists(), "a bad --host must be refused before writing"


def test_the_shipped_configs_deny_by_default_over_mutual_tls_only(keys) -> None:
    for role in ROLES:
        data = json5.loads(template_text(role))
        acl = data["access_control"]
        assert acl["enabled"] is True and acl["default_permission"] == "deny"
        assert data["scouting"]["multicast"]["enabled"] is False
        link = data["transport"]["link"]["tls"]
        assert link["enable_mtls"] is True
        endpoints = [
            *data.get("listen", {}).get("endpoints", []),
            *data.get("connect", {}).get("endpoints", []),
        ]
        assert endpoints and all(e.startswith("tls/") for e in endpoints), endpoints
        rules = {rule["id"] for rule in acl["rules"]}
        subjects = {subject["id"] for subject in acl["subjects"]}
        for policy in acl["policies"]:
            assert set(policy["rules"]) <= rules and set(policy["subjects"]) <= subjects
        for subject in acl["subjects"]:  # every subject is a role, matched by its common name
            assert subject["cert_common_names"] == [subject["id"]] and subject["id"] in ROLES
        build_config(SessionSettings(config_path=str(keys.configs[role])))  # Zenoh reads it


def test_a_template_or_a_missing_key_file_is_refused_with_what_to_do(tmp_path, keys) -> None:
    template = tmp_path / "teleop.json5"
    template.write_text(template_text("teleop"))
    with pytest.raises(ConfigError, match="security init"):
        build_config(SessionSettings(config_path=str(template)))
    moved = tmp_path / "moved.json5"
    moved.write_text(keys.configs["teleop"].read_text().replace("teleop.key", "gone.key"))
    with pytest.raises(ConfigError, match=r"gone\.key"):
        build_config(SessionSettings(config_path=str(moved)))


# -- the secured network on loopback --------------------------------------------------------


@dataclass
class Network:
    """A genuine planner (answering ``b"genuine"``), teleop (collecting mocap) and bridge."""

    planner_endpoint: str
    teleop_endpoint: str
    teleop: zenoh.Session
    bridge: zenoh.Session
    mocap: list[bytes] = field(default_factory=list)

    def plan_replies(self) -> list[bytes]:
        """What every queryable the teleop session reaches answers (target ALL)."""
        replies = self.teleop.get(
            PLAN_KEY, payload=b"{}", target=zenoh.QueryTarget.ALL, timeout=0.5
        )
        return [r.ok.payload.to_bytes() if r.ok else b"error" for r in replies]


def _open(config: Path | None, *, listen: tuple[str, ...] = (), connect: tuple[str, ...] = ()):
    """A session of ``config``, listening on ``listen`` only (none: nowhere, not on the
    file's endpoints)."""
    return open_session(
        SessionSettings(
            config_path=None if config is None else str(config),
            listen=listen,
            connect=connect,
            no_listen=not listen,
        )
    )


@pytest.fixture(scope="module")
def network(keys) -> Iterator[Network]:
    planner_ep, teleop_ep = tls(free_port()), tls(free_port())
    planner = _open(keys.configs["planner"], listen=(planner_ep,))
    teleop = bridge = None
    try:
        planner.declare_queryable(
            PLAN_KEY, lambda query: query.reply(PLAN_KEY, b"genuine"), complete=True
        )
        teleop = _open(keys.configs["teleop"], listen=(teleop_ep,), connect=(planner_ep,))
        bridge = _open(keys.configs["bridge"], connect=(teleop_ep,))
        net = Network(planner_ep, teleop_ep, teleop, bridge)
        teleop.declare_subscriber(MOCAP, lambda sample: net.mocap.append(sample.payload.to_bytes()))
        assert poll(lambda: net.plan_replies() == [b"genuine"], timeout_s=10.0), "no plan"
        assert poll(
            lambda: bridge.put(MOCAP, b"bridge") or b"bridge" in net.mocap, timeout_s=10.0
        ), "the bridge's mocap never reached the teleop session"
        yield net
    finally:
        for opened in (bridge, teleop, planner):
            if opened is not None:
                opened.close()


def _attack(net: Network, rogue: zenoh.Session, *, is_connected: bool) -> dict[str, object]:
    """The rogue serves plans, publishes mocap and asks for plans for :data:`ATTACK_S`, beside
    the genuine bridge; what got through."""
    rogue.declare_queryable(PLAN_KEY, lambda query: query.reply(PLAN_KEY, b"rogue"), complete=True)
    asked: list[bytes] = []
    if is_connected:  # the handshake passed: the rules, not TLS, must stop it
        assert poll(lambda: rogue.info.peers_zid(), timeout_s=5.0), "the rogue never connected"
    net.mocap.clear()
    teleop_saw: list[bytes] = []
    deadline = time.monotonic() + ATTACK_S
    while time.monotonic() < deadline:
        rogue.put(MOCAP, b"rogue")
        net.bridge.put(MOCAP, b"bridge")
        teleop_saw += net.plan_replies()
        asked += [
            r.ok.payload.to_bytes()
            for r in rogue.get(PLAN_KEY, payload=b"{}", target=zenoh.QueryTarget.ALL, timeout=0.2)
            if r.ok
        ]
    return {
        "mocap": set(net.mocap),
        "teleop_plans": set(teleop_saw),
        "rogue_plans": set(asked),
        "peers": len(rogue.info.peers_zid()),
    }


def _assert_nothing_through(got: dict[str, object]) -> None:
    assert got["mocap"] == {b"bridge"}, f"mocap at the teleop: {got['mocap']}"
    assert got["teleop_plans"] == {b"genuine"}, f"plans the teleop got: {got['teleop_plans']}"
    # the rogue's own queryable answers its own query locally; the planner never does
    assert b"genuine" not in got["rogue_plans"], "the planner answered the rogue"


def test_the_rogue_would_get_through_a_plain_network() -> None:
    """The control: the same attack on an unsecured pair moves the mocap and the plans."""
    port = free_port()
    teleop = session(listen=[endpoint(port)])
    bridge = rogue = None
    try:
        bridge = session(connect=[endpoint(port)])
        net = Network("", endpoint(port), teleop, bridge)
        teleop.declare_subscriber(MOCAP, lambda sample: net.mocap.append(sample.payload.to_bytes()))
        rogue = session(connect=[endpoint(port)])
        got = _attack(net, rogue, is_connected=True)
        assert b"rogue" in got["mocap"] and b"rogue" in got["teleop_plans"], got
    finally:
        for opened in (rogue, bridge, teleop):
            if opened is not None:
                opened.close()


def test_a_peer_without_a_certificate_gets_nothing_through(tmp_path, network, keys) -> None:
    """A peer that trusts the CA but shows no certificate, and one on plain TCP."""
    anonymous = tmp_path / "anonymous.json5"
    anonymous.write_text(
        json.dumps(
            {"transport": {"link": {"tls": {"root_ca_certificate": str(keys.ca_certificate)}}}}
        )
    )
    targets = (network.planner_endpoint, network.teleop_endpoint)
    for config, connect in (
        (anonymous, targets),
        (None, tuple(e.replace("tls/", "tcp/") for e in targets)),
    ):
        rogue = _open(config, connect=connect)
        try:
            got = _attack(network, rogue, is_connected=False)
        finally:
            rogue.close()
        _assert_nothing_through(got)
        assert got["peers"] == 0, "the handshake should have failed"


def test_a_peer_with_another_cas_certificate_gets_nothing_through(network, other_ca) -> None:
    for role in ("teleop", "bridge", "planner"):
        rogue = _open(
            other_ca.configs[role], connect=(network.planner_endpoint, network.teleop_endpoint)
        )
        try:
            got = _attack(network, rogue, is_connected=False)
        finally:
            rogue.close()
        _assert_nothing_through(got)
        assert got["peers"] == 0, f"a {role} certificate of another CA was accepted"


@pytest.mark.parametrize("role", ["monitor", "teleop", "bridge"])
def test_a_valid_certificate_of_the_wrong_role_gets_nothing_through(network, keys, role) -> None:
    """A monitor's key; a leaked teleop key (it gets plans, as a teleop does, but can neither
    serve plans nor publish mocap to the teleop); a bridge key used to serve plans (it does
    publish mocap: that is its role). The handshake passes, the rules refuse."""
    rogue = _open(keys.configs[role], connect=(network.planner_endpoint, network.teleop_endpoint))
    try:
        got = _attack(network, rogue, is_connected=True)
    finally:
        rogue.close()
    if role == "monitor":
        _assert_nothing_through(got)
        return
    assert got["teleop_plans"] == {b"genuine"}, got
    if role == "teleop":  # the planner answers a teleop key: what a leaked one allows
        assert got["mocap"] == {b"bridge"}, got
        assert b"genuine" in got["rogue_plans"], got
    else:
        assert b"genuine" not in got["rogue_plans"], got


def test_only_a_monitor_reads_the_telemetry(network, keys) -> None:
    key = telemetry_key("client")
    for role, expected in (("monitor", True), ("bridge", False)):
        reader = _open(keys.configs[role], connect=(network.teleop_endpoint,))
        try:
            seen: list[bytes] = []
            reader.declare_subscriber(key, lambda sample, s=seen: s.append(b"x"))
            got = poll(
                lambda s=seen: network.teleop.put(key, b"t") or s,
                timeout_s=5.0 if expected else ATTACK_S,
            )
        finally:
            reader.close()
        assert bool(got) is expected, f"{role} reading telemetry: {bool(got)}"


# -- the programs ---------------------------------------------------------------------------


def test_the_programs_take_config_and_announce_the_endpoints(tmp_path, keys) -> None:
    port = free_port()
    with ServiceProcess(
        [
            "serve",
            "planner",
            "--config",
            str(keys.configs["planner"]),
            "--listen",
            tls(port),
            "--planner-factory",
            "service_doubles:FakePlanner",
        ]
    ) as planner:
        ready = planner.wait_event("ready", 60.0)
        assert ready["listen"] == [tls(port)] and ready["connect"] == [], ready
        ask = [
            "plan",
            "--via",
            "zenoh",
            "--connect",
            tls(port),
            "--timeout-ms",
            "3000",
            "--azimuth-deg",
            str(SERVED_REQUEST.azimuth_deg),
            "--elevation-deg",
            str(SERVED_REQUEST.elevation_deg),
            "--speed-mps",
            str(SERVED_REQUEST.speed_mps),
        ]
        done = run_cli([*ask, "--config", str(keys.configs["teleop"])], timeout_s=60.0)
        assert done.returncode == 0 and " ok in " in done.stdout, done.stdout + done.stderr
        refused = run_cli([*ask, "--config", str(keys.configs["monitor"])], timeout_s=60.0)
        assert refused.returncode == 1 and "timeout" in refused.stdout, refused.stdout
        out = tmp_path / "bench.json"
        bench = [
            "bench",
            "plan",
            "--via",
            "zenoh",
            "--config",
            str(keys.configs["teleop"]),
            "--connect",
            tls(port),
            "--n",
            "4",
            "--no-stall-probe",
            "--json",
            str(out),
        ]
        done = run_cli(bench, timeout_s=90.0)
        assert done.returncode == 0, done.stderr
        figures = json.loads(out.read_text())
        assert figures["ok"] == 4 and figures["connect"] == [tls(port)], figures
        bridge = cli_popen(
            [
                "bridge",
                "--config",
                str(keys.configs["bridge"]),
                "--connect",
                tls(port),
                "--synthetic",
                "1",
                "--duration",
                "0.2",
            ]
        )
        stdout, stderr = bridge.communicate(timeout=60.0)
        events = [json.loads(line) for line in stdout.splitlines() if line.startswith("{")]
        assert events and events[0]["event"] == "ready", stderr
        assert events[0]["connect"] == [tls(port)] and events[0]["listen"] == [], events[0]


def test_a_querier_listens_nowhere_whatever_the_file_says(keys) -> None:
    """``plan`` and ``bench plan --via zenoh`` with the teleop's file, which listens: on the
    teleop client's own host they must not take its port."""
    path = str(keys.configs["teleop"])
    assert endpoints_in_effect(SessionSettings(config_path=path))["listen"] == [
        "tls/127.0.0.1:7448"
    ]
    queries = SessionSettings(config_path=path, connect=("tls/127.0.0.1:7901",), no_listen=True)
    assert endpoints_in_effect(queries) == {"listen": [], "connect": ["tls/127.0.0.1:7901"]}


def test_a_config_without_listen_endpoints_opens_no_listening_socket(tmp_path) -> None:
    """A scouting-only file: no socket of this process listens anywhere once it is open
    (Zenoh's own default would be every interface, ``tcp/[::]:0``)."""
    path = tmp_path / "scouting.json5"
    path.write_text("{ scouting: { multicast: { listen: false } } }")
    before = _listening_sockets()
    opened = open_session(SessionSettings(config_path=str(path)))
    try:
        new = _listening_sockets() - before
    finally:
        opened.close()
    assert not new, f"the session listens on {sorted(new)}"


def _listening_sockets() -> set[str]:
    """This process's listening TCP and bound UDP sockets, as ``proto address:port``."""
    inodes = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    found = set()
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        with open(f"/proc/net/{proto}") as table:
            for line in table.readlines()[1:]:
                fields = line.split()
                is_bound = fields[3] == "0A" if proto.startswith("tcp") else True
                if fields[9] in inodes and is_bound:
                    found.add(f"{proto} {fields[1]}")
    return found


# -- fail-over ------------------------------------------------------------------------------


def test_best_queries_fail_over_to_the_other_planner_when_one_stops_on_sigterm() -> None:
    """Two planners on the key; the one answering ``best`` queries gets SIGTERM. The other one
    must answer within 10 s (a service that undeclares its queryable before it closes its
    session leaves every ``best`` query unanswered for 45 s and more, on Zenoh 1.x)."""
    ports = (free_port(), free_port())
    planners = {port: planner_process(port) for port in ports}
    client = None
    try:
        for process in planners.values():
            process.wait_event("ready", 60.0)
        client = session(connect=[endpoint(p) for p in ports])
        remote = ZenohPlanner(client, timeout_s=0.3)
        names = {p: proc.wait_event("ready", 1.0)["name"] for p, proc in planners.items()}

        def served() -> str:
            plan, info = remote.plan_with_info(SERVED_REQUEST, timeout_s=0.3)
            return info.server.split("/")[0] if plan.status.is_usable else ""

        first = poll(served, timeout_s=20.0)
        assert first in names.values(), f"no plan before the stop ({first!r})"
        stopped = next(p for p, name in names.items() if name == first)
        survivor = names[next(p for p in ports if p != stopped)]
        assert planners[stopped].terminate() == 0
        answered_by = poll(served, timeout_s=10.0)
        assert answered_by == survivor, f"no plan within 10 s of the stop ({answered_by!r})"
        assert all(served() == survivor for _ in range(5))
    finally:
        if client is not None:
            client.close()
        for process in planners.values():
            process.kill()


def test_the_secure_demo_network_uses_tls_and_a_config_per_role() -> None:
    from throwopt.experiment.live import live_network

    plain = live_network(7901, 7902)
    assert plain.planner_endpoint == "tcp/127.0.0.1:7901" and plain.args("teleop") == []
    secure = live_network(7901, 7902, secure=True)
    assert secure.teleop_endpoint == "tls/127.0.0.1:7902"
    for role in ("planner", "teleop", "monitor"):
        flag, path = secure.args(role)
        assert flag == "--config" and Path(path).is_file() and path == secure.config(role)
        build_config(SessionSettings(config_path=path))
