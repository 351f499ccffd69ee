"""The manual command on its own: the step limit per unit of time, the soft limits, the lead
limit and the hold, fed with joint angles and tick times."""

from __future__ import annotations

import numpy as np
import pytest

from throwopt.teleop.config import ClientConfig
from throwopt.teleop.manual import ManualCommand


def _mid(model) -> np.ndarray:
    return 0.5 * (model.min_q_rad + model.max_q_rad)


def test_the_command_steps_at_most_its_share_of_the_velocity_limit_per_period(model) -> None:
    config = ClientConfig(manual_filter=None, manual_lead_max_rad=None)
    start = _mid(model)
    manual = ManualCommand(model, config, start)
    manual.follow(start + 1.0, t_s=0.0)
    step = config.manual_velocity_share * model.max_dq_rad_s * config.period_s
    assert np.all(2 * step < 1.0), "the target is more than two steps away"
    first = manual.step(0.0, None)
    np.testing.assert_allclose(first.q_rad - start, step, rtol=0, atol=1e-12)
    np.testing.assert_allclose(first.dq_rad_s, step / config.period_s, rtol=1e-12)
    # a tick half a period after the last one moves half a step; a late one no more than one
    half = manual.step(0.005, None)
    np.testing.assert_allclose(half.q_rad - first.q_rad, step / 2, rtol=0, atol=1e-12)
    late = manual.step(0.5, None)
    assert np.all(np.abs(late.q_rad - half.q_rad) <= step * (1 + 1e-12))


def test_the_target_stays_inside_the_soft_limits_and_near_the_measured_arm(model) -> None:
    config = ClientConfig(manual_filter=None, manual_lead_max_rad=0.15, limit_margin_rad=0.03)
    manual = ManualCommand(model, config, None)
    manual.follow(model.max_q_rad + 1.0, t_s=0.0)
    # no command yet: the first target is commanded as it is, within both limits
    measured = model.max_q_rad - 0.5
    target = manual.step(0.0, measured)
    expected = np.minimum(model.max_q_rad - 0.03, measured + 0.15)
    np.testing.assert_allclose(target.q_rad, expected, rtol=0, atol=1e-12)


def test_hold_freezes_the_target_where_the_command_is(model) -> None:
    config = ClientConfig(manual_filter=None, manual_lead_max_rad=None)
    start = _mid(model)
    manual = ManualCommand(model, config, start)
    manual.follow(start + 1.0, t_s=0.0)
    moved = manual.step(0.0, None).q_rad.copy()
    manual.hold()
    held = [manual.step(0.01 * k, None) for k in range(1, 4)]
    for target in held:
        np.testing.assert_array_equal(target.q_rad, moved)
        np.testing.assert_array_equal(target.dq_rad_s, np.zeros(model.nv))


def test_gravity_feed_forward_loses_the_ball_when_it_is_released(model) -> None:
    manual = ManualCommand(model, ClientConfig(manual_filter=None), _mid(model))
    q = _mid(model) + 0.2
    with_ball = manual.gravity_nm(q)
    manual.release_ball()
    without = manual.gravity_nm(q)
    assert not np.allclose(with_ball, without), "the ball weighs on the arm"
    assert manual.step(0.0, None).tau_ff_nm == pytest.approx(manual.gravity_nm(_mid(model)))
