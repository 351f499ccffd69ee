"""Tests of throwopt.sim.joints: the firmware law on held commands, and the hard stops and the
friction as torque at zero acceleration plus its implicit coefficient, against the formulas."""

from __future__ import annotations

import math

import numpy as np
import pytest

from throwopt.errors import SimulationError
from throwopt.motors.command import MotorCommand
from throwopt.robot.model import RobotModel
from throwopt.sim.joints import FirmwareLaw, HardStops, PassiveJoints

DT_S = 5e-4


def test_firmware_law_is_the_pd_law_at_the_end_of_the_step() -> None:
    law = FirmwareLaw(4)
    commands = [
        MotorCommand(p_rad=0.5, v_rad_s=-1.0, kp=40.0, kd=1.5, tau_ff_nm=0.3),
        MotorCommand(tau_ff_nm=-2.0),
        MotorCommand(p_rad=-0.2, kp=500.0, kd=5.0),
        MotorCommand(v_rad_s=2.0, kd=0.5),
    ]
    for i, command in enumerate(commands):
        law.hold(i, command)
    assert law.commands == tuple(commands)
    q, v = np.array([0.1, 0.2, -0.3, 0.4]), np.array([0.5, -0.6, 0.7, -0.8])
    expected = [
        c.kp * (c.p_rad - (q[i] + DT_S * v[i])) + c.kd * (c.v_rad_s - v[i]) + c.tau_ff_nm
        for i, c in enumerate(commands)
    ]
    np.testing.assert_allclose(law.torque(q, v, DT_S), expected, rtol=1e-14, atol=1e-14)
    # d tau / d a over the step: q+ = q + dt (v + dt a), v+ = v + dt a.
    gains = [DT_S * c.kd + DT_S**2 * c.kp for c in commands]
    np.testing.assert_allclose(law.gain(DT_S), gains, rtol=1e-15)


def test_firmware_law_refuses_bad_commands() -> None:
    law = FirmwareLaw(4)
    with pytest.raises(SimulationError, match="joint_index"):
        law.hold(4, MotorCommand())
    with pytest.raises(SimulationError, match="non-finite"):
        law.hold(0, MotorCommand(v_rad_s=math.inf))
    with pytest.raises(SimulationError, match="gains"):
        law.hold(0, MotorCommand(kd=-0.1))
    assert law.commands == (MotorCommand(),) * 4  # nothing was held


def test_a_stop_pushes_never_pulls_and_counts_each_contact(model: RobotModel) -> None:
    stops = HardStops()
    joints = PassiveJoints(
        model, stops, damping_nm_s_rad=0.0, friction_nm=0.0, friction_velocity_rad_s=0.05
    )
    upper = float(model.max_q_rad[3])
    inside = np.array(model.min_q_rad) + 0.5 * (np.array(model.max_q_rad) - model.min_q_rad)
    q = inside.copy()
    q[3] = upper + 0.01
    v = np.array([0.0, 0.0, 0.0, 0.2])  # further in
    passive, gain = joints.torques(q, v, DT_S, 0.0)
    k, c = stops.stiffness_nm_rad, stops.damping_nm_s_rad
    assert passive[3] == pytest.approx(-k * 0.01 - c * 0.2 - DT_S * k * 0.2, rel=1e-14)
    assert gain[3] == pytest.approx(DT_S * c + DT_S**2 * k, rel=1e-14)
    assert np.all(passive[:3] == 0.0) and np.all(gain[:3] == 0.0)
    joints.torques(q, v, DT_S, DT_S)
    assert joints.stop_contacts == (0, 0, 0, 1)  # one contact while it stays in
    # Leaving fast enough that the damper would hold it in: no force (a stop never pulls).
    leaving = np.array([0.0, 0.0, 0.0, -5.0])
    passive, gain = joints.torques(q, leaving, DT_S, 2 * DT_S)
    assert passive[3] == 0.0 and gain[3] == 0.0
    joints.torques(q, v, DT_S, 3 * DT_S)
    assert joints.stop_contacts == (0, 0, 0, 2)
    free, free_gain = joints.torques(inside, v, DT_S, 4 * DT_S)
    assert np.all(free == 0.0) and np.all(free_gain == 0.0)


def test_friction_is_viscous_plus_coulomb_linear_when_slow(model: RobotModel) -> None:
    joints = PassiveJoints(
        model,
        HardStops(),
        damping_nm_s_rad=[0.01, 0.02, 0.0, 0.03],
        friction_nm=0.05,
        friction_velocity_rad_s=0.05,
    )
    inside = np.array(model.min_q_rad) + 0.5 * (np.array(model.max_q_rad) - model.min_q_rad)
    v = np.array([0.02, -0.3, 1.0, -0.01])
    passive, gain = joints.torques(inside, v, DT_S, 0.0)
    damping = np.array([0.01, 0.02, 0.0, 0.03])
    slow = np.abs(v) < 0.05
    coulomb = np.where(slow, 0.05 / 0.05 * v, 0.05 * np.sign(v))
    np.testing.assert_allclose(passive, -damping * v - coulomb, rtol=1e-14)
    np.testing.assert_allclose(gain, DT_S * damping + np.where(slow, DT_S * 1.0, 0.0), rtol=1e-14)
    with pytest.raises(SimulationError, match="friction_nm"):
        PassiveJoints(
            model, HardStops(), damping_nm_s_rad=0.0, friction_nm=-1.0, friction_velocity_rad_s=0.05
        )
