"""The blender: alpha's course, the velocity limit per tick, continuity at both hand-overs."""

from __future__ import annotations

import numpy as np
import pytest
from plan_double import make_double_plan

from throwopt.errors import ConfigError, StateError
from throwopt.planner.request import PlanRequest
from throwopt.teleop.blend import BlendConfig, Blender, BlendPhase, ManualTarget

PERIOD_S = 0.01
START = (1.5, 0.3, 1.0, 1.2)


@pytest.fixture(scope="module")
def plan(model):
    return make_double_plan(
        model, PlanRequest(0.0, 10.0, 5.0, start_q_rad=START, start_dq_rad_s=(0.0,) * 4)
    )


def manual_path(seed: int, model):
    """A smooth random manual target near START within 0.8 of the velocity limit."""
    rng = np.random.default_rng(seed)
    amplitude = rng.uniform(0.05, 0.3, 4)
    omega = rng.uniform(1.0, 6.0, 4)
    phase = rng.uniform(0, 2 * np.pi, 4)

    def at(t: float) -> ManualTarget:
        q = np.array(START) + amplitude * (np.sin(omega * t + phase) - np.sin(phase))
        dq = amplitude * omega * np.cos(omega * t + phase)
        return ManualTarget(q, dq, np.zeros(4), np.full(4, 40.0), np.full(4, 1.5))

    return at


def run(blender: Blender, manual, plan, *, engage_tick: int | None = 20, ticks: int = 200):
    outputs = []
    for k in range(ticks):
        t = k * PERIOD_S
        if engage_tick is not None and k == engage_tick:
            blender.engage(plan, start_s=t)
        outputs.append(blender.step(t, manual(t)))
    return outputs


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_alpha_engages_returns_and_the_command_is_manual_after(model, plan, seed) -> None:
    blender = Blender(model.max_dq_rad_s)
    manual = manual_path(seed, model)
    out = run(blender, manual, plan)
    alpha = np.array([o.alpha for o in out])
    assert np.all((alpha >= 0.0) & (alpha <= 1.0))
    assert alpha.max() == pytest.approx(1.0, abs=1e-9), "alpha must reach alpha_max"
    assert alpha[-1] == 0.0 and blender.phase is BlendPhase.MANUAL
    back = max(k for k, o in enumerate(out) if o.phase is not BlendPhase.MANUAL) + 1
    assert back < len(out) - 5
    for o in out[back:]:
        np.testing.assert_array_equal(o.q_cmd_rad, o.q_manual_rad)
        np.testing.assert_array_equal(o.dq_cmd_rad_s, manual(o.t_s).dq_rad_s)
    # the blend identity holds on every tick
    for o in out:
        expected = (1 - o.alpha) * o.q_manual_rad + o.alpha * o.q_auto_rad
        np.testing.assert_allclose(o.q_cmd_rad, expected, atol=1e-12)
    assert blender.seamless_report().handovers == 1


@pytest.mark.parametrize("seed", [21, 22, 23, 24])
def test_command_never_steps_faster_than_the_velocity_limit(model, plan, seed) -> None:
    # a manual target far from the plan's start makes alpha's rise push the command hard
    rng = np.random.default_rng(seed)
    offset = rng.uniform(-0.6, 0.6, 4)
    base = manual_path(seed, model)

    def manual(t: float) -> ManualTarget:
        m = base(t)
        q = np.clip(m.q_rad + offset, model.min_q_rad, model.max_q_rad)
        return ManualTarget(q, m.dq_rad_s, m.tau_ff_nm, m.kp_nm_rad, m.kd_nm_s_rad)

    blender = Blender(model.max_dq_rad_s)
    out = run(blender, manual, plan)
    q = np.array([o.q_cmd_rad for o in out])
    ratio = np.abs(np.diff(q, axis=0)) / (model.max_dq_rad_s * PERIOD_S)
    assert ratio.max() <= 1.0 + 1e-9, f"a step uses {ratio.max():.3f} of the velocity limit"
    assert max(o.alpha for o in out) > 0.99
    assert out[-1].alpha == 0.0


def test_alpha_is_held_back_when_the_rise_would_break_the_limit(model, plan) -> None:
    far = np.clip(
        np.array(START) - np.array([1.0, 0.0, 1.2, 1.0]), model.min_q_rad, model.max_q_rad
    )

    def manual(t: float) -> ManualTarget:
        return ManualTarget(far, np.zeros(4), np.zeros(4), np.full(4, 40.0), np.full(4, 1.5))

    blender = Blender(model.max_dq_rad_s)
    out = run(blender, manual, plan)
    q = np.array([o.q_cmd_rad for o in out])
    assert np.max(np.abs(np.diff(q, axis=0)) / (model.max_dq_rad_s * PERIOD_S)) <= 1.0 + 1e-9
    assert blender.seamless_report().alpha_limited_ticks > 0
    assert any(o.is_alpha_limited for o in out)


@pytest.mark.parametrize("seed", [31, 32])
def test_position_and_velocity_are_continuous_at_both_handovers(model, plan, seed) -> None:
    blender = Blender(model.max_dq_rad_s)
    manual = manual_path(seed, model)
    out = run(blender, manual, plan)
    phases = [o.phase for o in out]
    entry = phases.index(BlendPhase.AUTO)
    back = max(k for k, p in enumerate(phases) if p is not BlendPhase.MANUAL) + 1
    # alpha's rise starts from rest at the last manual tick before the plan (by default; with
    # first_tick_manual at the plan's first tick), and the hand-back ends at rest: there the
    # command is exactly the manual one
    for k in (entry - 1, back):
        o = out[k]
        target = manual(o.t_s)
        assert o.alpha == 0.0
        np.testing.assert_allclose(o.q_cmd_rad, target.q_rad, atol=1e-12, err_msg=f"tick {k}")
        np.testing.assert_allclose(o.dq_cmd_rad_s, target.dq_rad_s, atol=1e-12, err_msg=f"tick {k}")
    assert 0.0 < out[entry].alpha < 1.0, "the plan's first tick is already blended"
    delayed = run(Blender(model.max_dq_rad_s, BlendConfig(first_tick_manual=True)), manual, plan)
    assert delayed[entry].phase is BlendPhase.AUTO and delayed[entry].alpha == 0.0
    np.testing.assert_allclose(delayed[entry].q_cmd_rad, manual(delayed[entry].t_s).q_rad)
    # commanded velocity vs. the finite difference of the commanded position: consistent
    q = np.array([o.q_cmd_rad for o in out])
    v = np.array([o.dq_cmd_rad_s for o in out])
    # around each hand-over, the velocity changes per tick no more than the inputs' own
    # accelerations allow (plan frames and manual target), plus the alpha term, bounded by
    # the rise/fall limits
    for k in list(range(entry - 2, entry + 3)) + list(range(back - 3, back + 2)):
        jump = np.abs(v[k + 1] - v[k])
        assert np.all(jump < 0.6 * model.max_dq_rad_s), f"velocity jump {jump} at tick {k}"
        step = np.abs(q[k + 1] - q[k])
        assert np.all(step <= model.max_dq_rad_s * PERIOD_S + 1e-12)
    # the hand-back's alpha falls gradually: its steps are bounded by the fall rate
    alpha = np.array([o.alpha for o in out])
    fall = np.diff(alpha[entry + 40 : back + 1])
    assert (
        np.all(fall <= 1e-12)
        and np.max(-fall) <= BlendConfig().fall_max_rate_per_s * PERIOD_S + 1e-9
    )


def test_seamless_figure_is_the_third_difference_in_the_windows(model, plan) -> None:
    blender = Blender(model.max_dq_rad_s)
    manual = manual_path(41, model)
    out = run(blender, manual, plan)
    q = np.array([o.q_cmd_rad for o in out])
    jerk = np.abs(np.diff(q, n=3, axis=0)) / PERIOD_S**3  # row i uses ticks i..i+3
    phases = [o.phase for o in out]
    entry = phases.index(BlendPhase.AUTO)
    alpha = np.array([o.alpha for o in out])
    full = int(np.flatnonzero(alpha >= 1.0 - 1e-9)[0])
    report = blender.seamless_report()
    expected = jerk[entry - 3 : full + 2 - 2].max(axis=0)
    np.testing.assert_allclose(report.entry_max_jerk_rad_s3, expected, rtol=1e-9)
    assert report.max_jerk_rad_s3 >= expected.max() * (1.0 - 1e-12)  # to rounding


def test_alpha_max_below_one_leaves_the_operator_a_share(model, plan) -> None:
    blender = Blender(model.max_dq_rad_s, BlendConfig(alpha_max=0.4))
    out = run(blender, manual_path(51, model), plan)
    alpha = np.array([o.alpha for o in out])
    assert alpha.max() == pytest.approx(0.4, abs=1e-9)
    assert alpha[-1] == 0.0


def test_without_a_plan_alpha_stays_zero(model, plan) -> None:
    blender = Blender(model.max_dq_rad_s)
    out = run(blender, manual_path(61, model), plan, engage_tick=None, ticks=50)
    assert all(o.alpha == 0.0 and o.phase is BlendPhase.MANUAL for o in out)


def test_bad_use_raises(model, plan) -> None:
    blender = Blender(model.max_dq_rad_s)
    blender.engage(plan, start_s=0.0)
    with pytest.raises(StateError):
        blender.engage(plan, start_s=0.0)
    with pytest.raises(StateError):
        Blender(model.max_dq_rad_s, BlendConfig(period_s=0.02)).engage(plan, start_s=0.0)
    with pytest.raises(ConfigError):
        BlendConfig(alpha_max=1.5)
    with pytest.raises(StateError):
        ManualTarget(np.full(4, np.nan), np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4))


@pytest.mark.parametrize("seed", [41, 42])
def test_applied_torque_is_the_blend_of_the_two_laws(model, plan, seed) -> None:
    """At any arm state, the firmware law on the blended command gives (1 - a) manual law +
    a plan law, through the whole rise (the laws evaluated separately, from the inputs)."""
    rng = np.random.default_rng(seed)
    manual = manual_path(seed, model)
    blender = Blender(model.max_dq_rad_s)
    out = run(blender, manual, plan, ticks=40)
    frames = plan.frames
    rising = [o for o in out if o.phase is BlendPhase.AUTO and 0.0 < o.alpha < 1.0]
    assert rising, "the rise must take at least one tick with 0 < alpha < 1"
    assert any(abs(o.alpha_rate_per_s) > 1.0 for o in rising)
    for o in rising:
        m = manual(o.t_s)
        k = o.plan_index
        for _ in range(5):
            q = o.q_auto_rad + rng.normal(0.0, 0.2, 4)
            dq = frames.dq_rad_s[k] + rng.normal(0.0, 3.0, 4)

            def law(p, v, kp, kd, ff, q=q, dq=dq):
                return kp * (p - q) + kd * (v - dq) + ff

            applied = law(o.q_cmd_rad, o.dq_cmd_rad_s, o.kp_nm_rad, o.kd_nm_s_rad, o.tau_ff_nm)
            manual_law = law(m.q_rad, m.dq_rad_s, m.kp_nm_rad, m.kd_nm_s_rad, m.tau_ff_nm)
            plan_law = law(
                frames.q_rad[k],
                frames.dq_rad_s[k],
                frames.kp_nm_rad,
                frames.kd_nm_s_rad,
                frames.tau_ff_nm[k],
            )
            expected = (1 - o.alpha) * manual_law + o.alpha * plan_law
            np.testing.assert_allclose(applied, expected, atol=1e-9)


def test_without_torque_blending_the_applied_torque_is_not_the_blend(model, plan) -> None:
    """The check above can fail: with plain command blending it does (different gains)."""
    manual = manual_path(41, model)
    blender = Blender(model.max_dq_rad_s, BlendConfig(blend_torques=False))
    out = run(blender, manual, plan, ticks=40)
    o = next(o for o in out if o.phase is BlendPhase.AUTO and 0.0 < o.alpha < 1.0)
    m = manual(o.t_s)
    frames = plan.frames
    k = o.plan_index
    q, dq = o.q_auto_rad, frames.dq_rad_s[k]
    applied = o.kp_nm_rad * (o.q_cmd_rad - q) + o.kd_nm_s_rad * (o.dq_cmd_rad_s - dq) + o.tau_ff_nm
    manual_law = m.kp_nm_rad * (m.q_rad - q) + m.kd_nm_s_rad * (m.dq_rad_s - dq) + m.tau_ff_nm
    plan_law = frames.kp_nm_rad * (frames.q_rad[k] - q) + frames.tau_ff_nm[k]
    plan_law = plan_law + frames.kd_nm_s_rad * (frames.dq_rad_s[k] - dq)
    expected = (1 - o.alpha) * manual_law + o.alpha * plan_law
    assert np.max(np.abs(applied - expected)) > 0.1


def test_a_switch_continues_alpha_and_runs_the_new_plan_from_its_first_frame(model, plan) -> None:
    """``Blender.switch`` (a re-plan): only while a plan runs; alpha goes on rising where it
    was, and the frames come from the new plan, its frame 0 at the switch."""
    manual = manual_path(31, model)
    blender = Blender(model.max_dq_rad_s)
    with pytest.raises(StateError, match="cannot switch plans while the blender is manual"):
        blender.switch(plan, start_s=0.0)
    other = make_double_plan(
        model,
        PlanRequest(0.0, 10.0, 5.0, start_q_rad=START, start_dq_rad_s=(0.0,) * 4),
        swing_rad=(1.0, 0.1, -1.0, -0.8),
    )
    blender.engage(plan, start_s=0.0)
    first = blender.step(0.0, manual(0.0))
    assert 0.0 < first.alpha < 1.0  # still rising
    blender.switch(other, start_s=PERIOD_S)
    out = [blender.step(k * PERIOD_S, manual(k * PERIOD_S)) for k in range(1, 6)]
    assert out[0].plan_index == 0 and [o.plan_index for o in out] == list(range(5))
    np.testing.assert_array_equal(out[0].q_auto_rad, other.frames.q_rad[0])
    assert out[0].alpha > first.alpha and out[-1].alpha == pytest.approx(1.0)
    with pytest.raises(StateError, match="frame period"):
        blender.switch(
            make_double_plan(model, PlanRequest(0.0, 10.0, 5.0), period_s=0.02), start_s=0.1
        )
    assert blender.plan is other  # a refused switch changes nothing
