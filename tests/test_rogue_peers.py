"""Nobody but the operator moves the arm: rogue peers on loopback Zenoh, without access control.

A rogue planner (the only queryable on ``throwopt/v1/plan``) answers the teleop client's plan
queries with plans that are wrong in ways the client can find out from the plan itself; a
stranger publishes mocap frames beside the bridge, some stamped far in the future. The client
runs in lock-step on a synthetic operator, its plans over Zenoh, and none of it moves the arm.
"""

from __future__ import annotations

import dataclasses
import functools
import threading
from collections.abc import Callable, Sequence

import numpy as np
import pytest
import zenoh
from fixtures_bus import SimulatedMotorBus
from service_doubles import endpoint, poll, session

from throwopt.motors.driver import AK80Driver
from throwopt.net.planclient import ZenohPlanner
from throwopt.net.transport import PLAN_KEY
from throwopt.net.wire import decode_request, encode_plan
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.recording import Recording
from throwopt.operator.retarget import Calibration, Retargeter
from throwopt.operator.synthetic import random_operator, random_throw, synthesize_throw
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan
from throwopt.services.bridge import MocapBridge
from throwopt.services.mocap import ZenohMocapSource
from throwopt.sim.lockstep import LockstepMotors
from throwopt.sim.physics import ArmSimulator
from throwopt.teleop.client import TeleopClient, TickReport
from throwopt.teleop.clock import FakeClock, MonotonicClock
from throwopt.teleop.config import ClientConfig
from throwopt.teleop.plannerport import InProcessPlannerPort
from throwopt.teleop.source import ReceivedFrame, RecordingSource
from throwopt.teleop.speedmap import SpeedMap

pytestmark = pytest.mark.timeout(300)

#: This file's loopback ports.
ROGUE_PORT, MOCAP_PORT = 7751, 7752
#: An operator seed whose throw the planner can serve at the test's speed.
SEED = 7101
#: The AK80 codec's torque range per joint (AK80-9, -9, -9, -6) [N m].
CODEC_T_NM = np.array([18.0, 18.0, 18.0, 12.0])


def _recording(seed: int = SEED) -> Recording:
    rng = np.random.default_rng(seed)
    return synthesize_throw(random_throw(rng), random_operator(rng), rng).recording


def _run(
    model,
    recording: Recording,
    *,
    port=None,
    source: Callable[[float], object] | None = None,
    mode: str = "assist",
) -> tuple[TeleopClient, list[TickReport]]:
    """The client on ``recording`` in lock-step (10 ms ticks, simulated motors and arm)."""
    t0 = float(recording.t_s[0])
    calibration = Calibration.from_still(recording)
    q0 = Retargeter(model, calibration).retarget(recording.frame(0))
    clock = FakeClock(t0)
    simulator = ArmSimulator(model, q0, t0_s=t0)
    rig = SimulatedMotorBus(
        simulator, name="rogue", can_ids=model.arm.can_ids, models=model.actuators
    )
    try:
        sink = LockstepMotors(AK80Driver.for_robot(rig.host_bus, model), rig.motors)
        sink.enter_motor_mode()
        client = TeleopClient(
            model,
            source=RecordingSource(recording, start_s=t0) if source is None else source(t0),
            motors=sink,
            clock=clock,
            retargeter=Retargeter(model, calibration),
            detector=ThrowDetector(),
            speed_map=SpeedMap(lambda az, el: 4.0),
            planner=port,
            config=ClientConfig(mode=mode, replan=False),
            initial_q_rad=q0,
        )
        reports = []
        for k in range(round((recording.duration_s + 0.6) / 0.01)):
            now = t0 + 0.01 * k
            clock.set(now)
            reports.append(client.tick(now))
            simulator.advance(0.01)
    finally:
        rig.close()
    return client, reports


def _assert_manual_throughout(model, reports: Sequence[TickReport]) -> None:
    """Alpha 0 at every tick, every command finite, no step past the velocity limit."""
    q_cmd = np.array([r.output.q_cmd_rad for r in reports])
    assert np.all(np.isfinite(q_cmd)), "a non-finite command"
    assert all(r.output.alpha == 0.0 for r in reports), "a plan took the arm"
    steps = np.abs(np.diff(q_cmd, axis=0))
    assert np.all(steps <= model.max_dq_rad_s * 0.01 + 1e-9), f"a jump of {steps.max():.4f} rad"


# ---------------------------------------------------------------- the rogue planner
def _another_direction(planner, request: PlanRequest) -> bytes:
    """A genuine plan solved 40 deg away in azimuth, its echo forged to the request."""
    other = dataclasses.replace(request, azimuth_deg=request.azimuth_deg + 40.0)
    plan = planner.solve(other)
    return encode_plan(dataclasses.replace(plan, request=request))


def _frames_changed(planner, request: PlanRequest, **changes: Callable[[Plan], object]) -> bytes:
    plan = planner.solve(request)
    if plan.frames is not None:
        values = {name: change(plan) for name, change in changes.items()}
        plan = dataclasses.replace(plan, frames=dataclasses.replace(plan.frames, **values))
    return encode_plan(plan)


ATTACKS: dict[str, tuple[Callable[..., bytes] | None, str]] = {
    "genuine": (lambda planner, request: encode_plan(planner.solve(request)), ""),
    "another direction, forged echo": (_another_direction, "target"),
    "kp 500, kd 5": (
        lambda planner, request: _frames_changed(
            planner,
            request,
            kp_nm_rad=lambda p: np.full(4, 500.0),
            kd_nm_s_rad=lambda p: np.full(4, 5.0),
        ),
        "gains",
    ),
    "saturated feed-forward": (
        lambda planner, request: _frames_changed(
            planner,
            request,
            tau_ff_nm=lambda p: 0.99 * CODEC_T_NM * np.where(p.frames.tau_ff_nm < 0, -1.0, 1.0),
        ),
        "frames",
    ),
    "garbage": (lambda planner, request: b"\x00\xffnot a plan" * 7, ""),
}


class _Untimed:
    """The planner without the request's deadline (the lock-step client's time is not real)."""

    def __init__(self, planner) -> None:
        self.planner = planner

    def solve(self, request: PlanRequest) -> Plan:
        return self.planner.solve(dataclasses.replace(request, timeout_ms=None))


class RoguePlanner:
    """A peer that declares a queryable on ``throwopt/v1/plan`` and answers with ``attack``."""

    def __init__(self, zsession: zenoh.Session, planner, attack: Callable[..., bytes]) -> None:
        self.planner = planner
        self.attack = attack
        self.answered = 0
        self.errors: list[str] = []
        self._lock = threading.Lock()
        self._queryable = zsession.declare_queryable(PLAN_KEY, self._on_query, complete=True)

    def _on_query(self, query: zenoh.Query) -> None:
        try:
            request = decode_request(query.payload.to_bytes())
            with self._lock:  # one solver, given all the time it needs (the client's is fake)
                payload = self.attack(_Untimed(self.planner), request)
            query.reply(PLAN_KEY, payload)
            self.answered += 1
        except Exception as exc:  # reported by the test: a callback cannot fail it
            self.errors.append(repr(exc))

    def close(self) -> None:
        self._queryable.undeclare()


@pytest.fixture(scope="module")
def rogue_link(planner):
    """A rogue peer (listening) and the client's session (connected to it), scouting off."""
    rogue_session = session(listen=[endpoint(ROGUE_PORT)])
    client_session = session(connect=[endpoint(ROGUE_PORT)])
    try:
        yield rogue_session, client_session
    finally:
        client_session.close()
        rogue_session.close()


@pytest.mark.parametrize("name", list(ATTACKS))
def test_a_rogue_planner_never_moves_the_arm(model, planner, rogue_link, name) -> None:
    attack, kind = ATTACKS[name]
    rogue_session, client_session = rogue_link
    rogue = RoguePlanner(rogue_session, planner, attack)
    try:
        remote = ZenohPlanner(client_session, timeout_s=10.0)
        assert poll(
            lambda: (
                remote.plan(PlanRequest(0.0, 15.0, 4.0)).frames is not None or name == "garbage"
            ),
            timeout_s=20.0,
        ), "the rogue never answered"
        # lock-step: the query's real time is not the client's; the rogue takes what it takes
        port = InProcessPlannerPort(
            lambda request, deadline_s: remote.plan(request, timeout_s=10.0), latency_s=0.003
        )
        client, reports = _run(model, _recording(), port=port)
    finally:
        rogue.close()
    assert not rogue.errors, rogue.errors
    counters = client.counters
    assert counters.plans_requested >= 1 and rogue.answered >= counters.plans_requested, counters
    if name == "genuine":  # the harness: a genuine plan over the same path runs
        assert counters.plans_accepted >= 1, counters
        assert max(r.output.alpha for r in reports) > 0.99
        return
    _assert_manual_throughout(model, reports)
    assert counters.plans_accepted == 0, counters
    if kind:
        assert counters.plans_rejected == counters.plans_requested, counters
        assert getattr(counters, f"rejected_{kind}") == counters.plans_requested, counters
        reasons = [r.plan_message for r in reports if r.plan_message]
        assert reasons and all("rejected by the client's check" in m for m in reasons), reasons
    else:  # garbage: no plan to check, a failed request with the decoder's reason
        assert counters.plans_failed == counters.plans_requested, counters
        assert all(
            getattr(counters, f"rejected_{k}") == 0
            for k in ("malformed", "limits", "gains", "request", "target", "frames")
        )


# ---------------------------------------------------------------- a mocap stranger
class _Collected:
    """Frames a Zenoh source received, handed over at their arrival (shifted by ``shift_s``
    onto the lock-step clock)."""

    def __init__(self, frames: Sequence[ReceivedFrame], shift_s: float) -> None:
        self._frames = [dataclasses.replace(f, arrival_s=f.arrival_s + shift_s) for f in frames]
        self._index = 0

    def poll(self, now_s: float) -> list[ReceivedFrame]:
        out = []
        while self._index < len(self._frames) and self._frames[self._index].arrival_s <= now_s:
            out.append(self._frames[self._index])
            self._index += 1
        return out


#: The stranger's frames: every 3rd in time with the bridge's, every 7th 1000 s ahead (its own
#: source id), every 11th 1000 s ahead under the bridge's own ids and a sequence number ahead.
STRANGER_EVERY, AHEAD_EVERY, FORGED_EVERY = 3, 7, 11
#: Genuine frames before the stranger starts: the client locks onto the first publisher heard.
HEAD_START = 10


def test_a_mocap_stranger_beside_the_bridge_never_moves_the_arm(model) -> None:
    """The bridge publishes a throw; a stranger on the same key publishes the operator's frames
    moved 20 cm, in time with the bridge's and 1000 s ahead, under its own source id and under
    the bridge's (source, session, sequence numbers ahead). The client follows the bridge only:
    its commands are exactly those of the bridge's frames alone."""
    recording = _recording()
    frames = list(recording.frames())
    moved = [dataclasses.replace(f, hand_m=tuple(np.asarray(f.hand_m) + 0.2)) for f in frames]
    client_session = session(listen=[endpoint(MOCAP_PORT)])  # both publishers reach it
    bridge_session = session(connect=[endpoint(MOCAP_PORT)])
    stranger_session = session(connect=[endpoint(MOCAP_PORT)])
    clock = MonotonicClock()
    source = ZenohMocapSource(client_session, "alice", clock)
    bridge = MocapBridge(bridge_session, "alice", source_id="bridge")
    stranger = MocapBridge(stranger_session, "alice", source_id="stranger")
    forger = MocapBridge(stranger_session, "alice", source_id="bridge")
    received: list[ReceivedFrame] = []

    def collect(count: int) -> bool:
        received.extend(source.poll(clock.now_s()))
        return len(received) >= count

    try:
        for _ in range(100):  # until both publishers reach the client
            bridge.publish(frames[0])
            stranger.publish(frames[0])
            heard = poll(
                lambda: (
                    collect(0),
                    {r.origin.source for r in received if r.origin} >= {"bridge", "stranger"},
                )[-1],
                timeout_s=0.1,
            )
            if heard:
                break
        else:
            pytest.fail("the sessions never connected")
        poll(lambda: False, timeout_s=0.3)  # the last probes
        collect(0)
        # the throw: the bridge's session starts afresh, as when it is started again
        received.clear()
        bridge.session_id, bridge.published = "throw", 0
        forger.session_id = bridge.session_id
        sent = 0
        for k, frame in enumerate(frames):
            bridge.publish(frame)
            sent += 1
            if k == HEAD_START:
                head = functools.partial(collect, sent)
                assert poll(head, timeout_s=10.0), "the bridge's frames are late"
            if k < HEAD_START:
                continue
            if k % STRANGER_EVERY == 0:
                stranger.publish(moved[k])
                sent += 1
            if k % AHEAD_EVERY == 0:
                stranger.publish(dataclasses.replace(moved[k], t_s=moved[k].t_s + 1000.0))
                sent += 1
            if k % FORGED_EVERY == 0:
                forger.published = bridge.published + 1000
                forger.publish(dataclasses.replace(moved[k], t_s=moved[k].t_s + 1000.0))
                sent += 1
            if k % 50 == 0:
                collect(0)
        assert poll(lambda: collect(sent), timeout_s=20.0), f"{len(received)} of {sent} arrived"
    finally:
        for closing in (source, bridge, stranger, forger):
            closing.close()
        for zs in (client_session, stranger_session, bridge_session):
            zs.close()
    assert source.rejected == 0
    genuine = [
        r
        for r in received
        if r.origin is not None and r.origin.seq < 1000 and r.origin.source == "bridge"
    ]
    assert [r.frame.t_s for r in genuine] == [f.t_s for f in frames]
    shift_s = float(recording.t_s[0]) - received[0].arrival_s
    assert received[0] is genuine[0]
    both, reports = _run(
        model, recording, source=lambda t: _Collected(received, shift_s), mode="manual"
    )
    alone, expected = _run(
        model, recording, source=lambda t: _Collected(genuine, shift_s), mode="manual"
    )
    q_both = np.array([r.output.q_cmd_rad for r in reports])
    q_alone = np.array([r.output.q_cmd_rad for r in expected])
    np.testing.assert_array_equal(q_both, q_alone, err_msg="a stranger's frame moved the arm")
    assert np.ptp(q_alone, axis=0).max() > 0.1, "the operator's throw moves the arm"
    counters = both.counters
    strangers = sum(1 for r in received if r.origin is not None and r.origin.source == "stranger")
    forged = sum(1 for r in received if r.origin is not None and r.origin.seq >= 1000)
    assert strangers > 0 and forged > 0
    assert counters.frames == len(frames), counters
    assert counters.frames_foreign == strangers, counters
    assert counters.frames_ahead == forged, counters
    assert counters.frames_dropped == 0 and counters.stream_restarts == 0, counters
    assert alone.counters.frames == len(frames)
