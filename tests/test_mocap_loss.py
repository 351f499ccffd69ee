"""The client when the mocap stream stops and comes back (``ClientConfig.mocap_timeout_s``):
lock-step on a fake clock, the real driver and codec on a virtual bus, simulated AK80s and arm,
a source that stops delivering frames for a while (a mocap bridge that stopped)."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from plan_double import DoublePlannerPort
from test_client import UNTUNED_SEEDS, recording_for, run_client
from test_replan import SEED as REPLAN_SEED
from test_replan import ReplanPort

from throwopt.operator.events import ThrowStarted
from throwopt.operator.handpeak import PeakMeasured
from throwopt.teleop.config import ClientConfig
from throwopt.teleop.inflight import PlanOutcome
from throwopt.teleop.intake import MocapLost, MocapRestored
from throwopt.teleop.source import ReceivedFrame


class _PausedStream:
    """A recording on the client's clock whose frames arriving in ``[pause_from_s,
    pause_until_s)`` are lost (a mocap bridge stopped, then started again)."""

    def __init__(self, recording, start_s: float, pause_from_s: float, pause_until_s: float):
        t0 = float(recording.t_s[0])
        self.schedule = [(start_s + f.t_s - t0, f) for f in recording.frames()]
        self.pause = (pause_from_s, pause_until_s)
        self._index = 0

    @property
    def is_exhausted(self) -> bool:
        return self._index >= len(self.schedule)

    def poll(self, now_s: float):
        out = []
        while self._index < len(self.schedule) and self.schedule[self._index][0] <= now_s:
            arrival_s, frame = self.schedule[self._index]
            self._index += 1
            if not self.pause[0] <= arrival_s < self.pause[1]:
                out.append(ReceivedFrame(frame, arrival_s))
        return out


class _HeldStream(_PausedStream):
    """A recording on the client's clock whose frames are held up while the client polls in
    ``[pause_from_s, pause_until_s)`` and then come all at once (a stalled machine or network
    delivering late): none is lost."""

    def poll(self, now_s: float):
        if self.pause[0] <= now_s < self.pause[1]:
            return []
        out = []
        while self._index < len(self.schedule) and self.schedule[self._index][0] <= now_s:
            arrival_s, frame = self.schedule[self._index]
            self._index += 1
            out.append(ReceivedFrame(frame, arrival_s))
        return out


def _paused(recording, pause_from_s: float, pause_until_s: float):
    """A ``run_client`` source: the pause is given from the recording's start [s]."""
    return lambda t0: _PausedStream(recording, t0, t0 + pause_from_s, t0 + pause_until_s)


def _held(recording, pause_from_s: float, pause_until_s: float):
    """A ``run_client`` source whose frames are held up in the pause (from the recording's
    start [s]) and then delivered in a burst."""
    return lambda t0: _HeldStream(recording, t0, t0 + pause_from_s, t0 + pause_until_s)


def _mocap_events(reports):
    return [
        (k, e)
        for k, r in enumerate(reports)
        for e in r.events
        if isinstance(e, MocapLost | MocapRestored)
    ]


def test_manual_control_holds_while_mocap_is_lost_and_follows_again_without_a_jump(
    model, caplog
) -> None:
    """The bridge stops before the operator's wind-up and comes back after the throw: the
    command holds where it was (it stayed frozen on the last target before, with nothing said),
    the loss is reported once, and when frames return the command goes to the operator's new
    pose at the manual rate limit."""
    caplog.set_level(logging.INFO, logger="throwopt.teleop")
    recording = recording_for(UNTUNED_SEEDS[0])
    t0 = float(recording.t_s[0])
    client, reports, _, _ = run_client(
        model, recording, mode="manual", source=_paused(recording, 1.2, 2.4)
    )
    timeout_s = ClientConfig().mocap_timeout_s
    assert timeout_s == pytest.approx(0.1)
    # lost once in the pause, back once after it, and lost again when the recording is over
    (lost_k, lost), (back_k, back), (_, end) = _mocap_events(reports)
    assert isinstance(lost, MocapLost) and not lost.is_stream_over
    assert lost.t_s - lost.last_arrival_s > timeout_s
    assert lost.t_s - (t0 + 1.2) == pytest.approx(timeout_s, abs=0.011)
    assert isinstance(back, MocapRestored) and back.t_s == pytest.approx(t0 + 2.4, abs=0.011)
    assert back.lost_for_s == pytest.approx(back.t_s - lost.t_s)
    assert isinstance(end, MocapLost) and end.is_stream_over
    assert client.counters.mocap_losses == 2
    assert [r.is_mocap_lost for r in reports[lost_k - 1 : lost_k + 1]] == [False, True]
    assert all(r.is_mocap_lost for r in reports[lost_k:back_k])
    assert not reports[back_k].is_mocap_lost
    # one warning for the loss, one for the return; the recording's end only at INFO
    warned = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    assert sum("mocap lost" in m for m in warned) == 1, warned
    assert sum("mocap restored" in m for m in warned) == 1, warned
    assert any("recording is over" in r.getMessage() for r in caplog.records)
    # held: the command stays at the last one before the loss was noticed
    q = np.array([r.output.q_cmd_rad for r in reports])
    held = q[lost_k:back_k]
    np.testing.assert_array_equal(held, np.broadcast_to(q[lost_k - 1], held.shape))
    # the operator moved on meanwhile; the command goes there, a manual step at a time
    step = client.config.manual_velocity_share * model.max_dq_rad_s * client.config.period_s
    steps = np.abs(np.diff(q, axis=0))
    assert np.all(steps <= step + 1e-9), f"a tick stepped {np.max(steps / step):.3f} of the limit"
    assert np.max(np.abs(q[back_k] - q[back_k - 1])) > 0.05, "it follows at once"
    # and it follows the operator to the end as it does without the pause
    _, unpaused, _, _ = run_client(model, recording, mode="manual")
    np.testing.assert_allclose(q[-1], unpaused[-1].output.q_cmd_rad, atol=1e-3)
    assert np.all(np.isfinite(q))


@pytest.mark.slow
def test_no_new_plan_starts_while_mocap_is_lost(model) -> None:
    """The stream stops just after the throw is detected, and the plan (a 200 ms deadline)
    falls due once the loss is known: it is dropped, not run, and not asked for again."""
    recording = recording_for(UNTUNED_SEEDS[0])
    t0 = float(recording.t_s[0])
    port = DoublePlannerPort(model)
    _, reports, _, _ = run_client(model, recording, port=port, deadline_s=0.2)
    detected_s = next(r.t_s for r in reports if any(isinstance(e, ThrowStarted) for e in r.events))
    port = DoublePlannerPort(model)
    pause = (detected_s - t0 + 0.001, recording.duration_s + 1.0)
    client, reports, _, _ = run_client(
        model, recording, port=port, deadline_s=0.2, source=_paused(recording, *pause)
    )
    c = client.counters
    assert c.throws_detected == 1 and c.mocap_losses == 1
    assert len(port.requests) == 1 and c.plans_retried == 0
    assert (c.plans_accepted, c.plans_rejected) == (0, 1), c
    (dropped,) = [r for r in reports if r.plan_outcome is not None]
    assert dropped.plan_outcome is PlanOutcome.REJECTED and dropped.is_mocap_lost
    assert "mocap lost" in dropped.plan_message
    assert all(r.output.alpha == 0.0 for r in reports)


@pytest.mark.slow
def test_a_running_plan_finishes_while_mocap_is_lost(model) -> None:
    """A plan does not need the operator: the stream stops a tick after the plan engaged, the
    plan runs to its end and hands back to the held manual command within the velocity limit."""
    recording = recording_for(UNTUNED_SEEDS[0])
    t0 = float(recording.t_s[0])
    _, reports, _, _ = run_client(model, recording, port=DoublePlannerPort(model))
    engaged_s = next(r.t_s for r in reports if r.plan_outcome is PlanOutcome.ACCEPTED)
    pause = (engaged_s - t0 + 0.005, recording.duration_s + 1.0)
    client, reports, _, _ = run_client(
        model, recording, port=DoublePlannerPort(model), source=_paused(recording, *pause)
    )
    assert client.counters.mocap_losses == 1 and client.counters.plans_accepted == 1
    ((lost_k, _),) = _mocap_events(reports)
    alpha = np.array([r.output.alpha for r in reports])
    assert alpha[lost_k] > 0.99, "the plan runs on when the loss is noticed"
    assert alpha[-1] == 0.0 and client.blender.is_idle, "and hands back to manual"
    q = np.array([r.output.q_cmd_rad for r in reports])
    ratio = np.abs(np.diff(q, axis=0)) / (model.max_dq_rad_s * 0.01)
    assert ratio.max() <= 1.0 + 1e-9
    np.testing.assert_array_equal(q[-1], q[-2])  # and then holds


#: Frames held up from just after the throw was detected (1.97 s from the start, its plan
#: engaged at 1.98 s) until after its peak (measured at 2.04 s without the hold), long enough
#: for the stream to count as lost before they come (1.975-2.09 s: the re-detected throw;
#: 1.995-2.11 s: the peak's frames before the loss)
HOLDS_S = ((1.975, 2.09), (1.995, 2.11))


def _replan_run(model, caplog, source=None):
    caplog.clear()
    port = ReplanPort(model)
    options = {} if source is None else {"source": source}
    # one re-plan a throw: the measured peak's (the forecast's re-plans are
    # test_replan_forecast.py's)
    client, reports, _, _ = run_client(
        model,
        recording_for(REPLAN_SEED),
        port=port,
        replan=True,
        replan_max_per_throw=1,
        **options,
    )
    return client, reports


@pytest.mark.parametrize("hold_s", HOLDS_S)
@pytest.mark.slow
def test_frames_only_held_up_keep_the_throw_and_its_replan(model, caplog, hold_s) -> None:
    """Frames held up past mocap_timeout_s and delivered in a burst: nothing is missing. The
    loss reset the detector and the peak meter, and the burst then fed a fresh detector: the
    throw was detected a second time while its plan ran (resetting the throw's state), or its
    peak was gone and the re-plan with it. Now the throw is kept: one throw, and the re-plan
    of the undelayed run, asked for as soon as the burst brings the peak."""
    caplog.set_level(logging.INFO, logger="throwopt.teleop")
    recording = recording_for(REPLAN_SEED)
    t0 = float(recording.t_s[0])
    reference, _ = _replan_run(model, caplog)
    (ref_replan,) = reference.replans
    client, reports = _replan_run(model, caplog, source=_held(recording, *hold_s))
    c = client.counters
    (lost_k, lost), (back_k, back), (_, end) = _mocap_events(reports)
    assert isinstance(lost, MocapLost) and not lost.is_stream_over
    assert isinstance(back, MocapRestored) and back.t_s == pytest.approx(t0 + hold_s[1])
    assert end.is_stream_over and c.mocap_losses == 2
    # one throw, its one plan, and the re-plan of the undelayed run from the peak's frames
    assert c.throws_detected == 1 and len(client.intents) == 1, c
    assert c.plans_requested == 1 and c.plans_accepted == 1, c
    assert (c.replans_requested, c.replans_accepted) == (1, 1), c
    (replan,) = client.replans
    assert replan.t_peak_s == ref_replan.t_peak_s
    assert replan.hand_speed_mps == pytest.approx(ref_replan.hand_speed_mps, rel=1e-12)
    assert replan.speed_mps == pytest.approx(ref_replan.speed_mps, rel=1e-12)
    # as soon as the delay allows: at the tick the burst came, from a later frame
    assert replan.t_s == pytest.approx(back.t_s)
    assert replan.frame > ref_replan.frame
    assert any(isinstance(e, PeakMeasured) for e in reports[back_k].events)
    assert not any(isinstance(e, ThrowStarted) for r in reports[lost_k:] for e in r.events)
    q = np.array([r.output.q_cmd_rad for r in reports])
    assert np.all(np.isfinite(q))
    ratio = np.abs(np.diff(q, axis=0)) / (model.max_dq_rad_s * 0.01)
    assert ratio.max() <= 1.0 + 1e-9, f"a tick steps {ratio.max():.3f} of the velocity limit"
    # the frames were late, not missing: the spacing of two frames in a row, the throw kept
    spacing_s = np.diff(recording.t_s)
    assert back.frame_gap_s < 0.01 and np.any(np.abs(spacing_s - back.frame_gap_s) < 1e-12)
    assert back.is_throw_kept
    (line,) = [r.getMessage() for r in caplog.records if "mocap restored" in r.getMessage()]
    assert "only late" in line and "the throw under way is kept" in line, line


def test_frames_missing_for_longer_than_the_timeout_forget_the_throw(model, caplog) -> None:
    """The same pause, its frames dropped (a bridge that stopped): frame time jumps by more
    than mocap_timeout_s, the throw under way is forgotten (no re-plan from half its frames),
    and the return says so."""
    caplog.set_level(logging.INFO, logger="throwopt.teleop")
    recording = recording_for(REPLAN_SEED)
    hold_s = HOLDS_S[0]
    client, reports = _replan_run(model, caplog, source=_paused(recording, *hold_s))
    c = client.counters
    (_, lost), (back_k, back), (_, end) = _mocap_events(reports)
    assert isinstance(lost, MocapLost) and not lost.is_stream_over and end.is_stream_over
    assert isinstance(back, MocapRestored) and not back.is_throw_kept
    assert back.frame_gap_s > client.config.mocap_timeout_s
    assert back.frame_gap_s == pytest.approx(hold_s[1] - hold_s[0], abs=0.01)
    (line,) = [r.getMessage() for r in caplog.records if "mocap restored" in r.getMessage()]
    assert "missing" in line and "the throw under way is forgotten" in line, line
    assert c.throws_detected == 1 and c.plans_accepted == 1, c
    assert c.replans_requested == 0 and client.replans == [], "no peak from half a throw"
    assert not any(isinstance(e, PeakMeasured) for r in reports[back_k:] for e in r.events)
    q = np.array([r.output.q_cmd_rad for r in reports])
    ratio = np.abs(np.diff(q, axis=0)) / (model.max_dq_rad_s * 0.01)
    assert np.all(np.isfinite(q)) and ratio.max() <= 1.0 + 1e-9


@pytest.mark.slow
def test_mocap_back_in_the_safe_state_does_not_say_manual_control_follows(model, caplog) -> None:
    """A motor fault, then the stream stops and comes back while the client is in its safe
    state: the return said "manual control follows the operator again"; it does not."""
    caplog.set_level(logging.INFO, logger="throwopt.teleop")
    recording = recording_for(UNTUNED_SEEDS[0])
    t0 = float(recording.t_s[0])
    client, reports, _, _ = run_client(
        model,
        recording,
        mode="manual",
        silent_at_s=t0 + 0.5,
        source=_paused(recording, 1.2, 2.4),
    )
    assert client.is_safe_state and client.counters.mocap_losses == 2
    (_, back) = _mocap_events(reports)[1]
    assert isinstance(back, MocapRestored) and reports[-1].is_safe_state
    lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("mocap ")]
    assert len(lines) == 3, lines
    for line in lines:
        assert "manual" not in line, line
        assert "safe state" in line, line
