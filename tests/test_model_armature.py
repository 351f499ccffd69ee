"""The motors' reflected rotor inertia (armature) in the model, the symbolic dynamics and the
simulator.

The expected figures are computed here from the AK80 data (rotor inertia 6.0719e-5 kg m^2 behind
9:1 at the shoulder, 6:1 at the elbow) and from a bare Pinocchio model of the URDF, not read back
from the code under test.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from throwopt.errors import ModelError
from throwopt.motors.command import MotorCommand
from throwopt.robot.config import DEFAULT_ARM, DEFAULT_URDF
from throwopt.robot.model import RobotModel, example_robot_urdf, load_model
from throwopt.robot.symbolic import SymbolicModel
from throwopt.sim.physics import ArmSimulator

ROTOR_KGM2 = 6.0719e-5
EXPECTED_ARMATURE = np.array([81.0, 81.0, 81.0, 36.0]) * ROTOR_KGM2  # AK80-9 x3, AK80-6
TOL = 1e-9


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return load_model()


def _bare() -> pin.Model:
    """The URDF as Pinocchio reads it: no armature."""
    return pin.buildModelFromUrdf(str(DEFAULT_URDF))


def _states(pm: pin.Model, seed: int, count: int = 20):
    rng = np.random.default_rng(seed)
    low = np.where(np.isfinite(pm.lowerPositionLimit), pm.lowerPositionLimit, -np.pi)
    high = np.where(np.isfinite(pm.upperPositionLimit), pm.upperPositionLimit, np.pi)
    for _ in range(count):
        yield (
            rng.uniform(low, high),
            rng.uniform(-8.0, 8.0, pm.nv),
            rng.uniform(-60.0, 60.0, pm.nv),
            rng.uniform(-15.0, 15.0, pm.nv),
        )


def _full(mass: np.ndarray) -> np.ndarray:
    mass = np.asarray(mass)
    return np.triu(mass) + np.triu(mass, 1).T


# ---------------------------------------------------------------------- the model
def test_default_armature_is_the_ak80_rotors_reflected(model: RobotModel) -> None:
    assert model.actuators == ("AK80-9", "AK80-9", "AK80-9", "AK80-6")
    np.testing.assert_allclose(model.armature_kgm2, EXPECTED_ARMATURE, rtol=1e-12, atol=0)
    np.testing.assert_allclose(np.array(model.pin_model.armature), EXPECTED_ARMATURE, rtol=1e-12)
    # carried over to the model with the ball
    np.testing.assert_allclose(
        np.array(model.loaded_model().armature), EXPECTED_ARMATURE, rtol=1e-12
    )
    # the AK80-6 figure of the spec sheet: 36 * 6.0719e-5 = 2.186e-3 kg m^2
    assert abs(model.armature_kgm2[3] - 2.186e-3) < 1e-6


def test_armature_is_configurable_and_checked() -> None:
    measured = (1e-3, 2e-3, 3e-3, 4e-3)
    custom = load_model(arm=dataclasses.replace(DEFAULT_ARM, armature_kgm2=measured))
    np.testing.assert_array_equal(custom.armature_kgm2, measured)
    with pytest.raises(ModelError, match="4 joints"):
        load_model(arm=dataclasses.replace(DEFAULT_ARM, armature_kgm2=(1e-3,) * 3))
    with pytest.raises(ModelError, match=r"armature_kgm2\[2\] \(shoulder_yaw\)"):
        load_model(arm=dataclasses.replace(DEFAULT_ARM, armature_kgm2=(0.0, 0.0, -1e-3, 0.0)))
    # a URDF without AK80 transmissions gets none
    ur5 = load_model(example_robot_urdf("ur5"), ball_frame="tool0", fingertip_frame="tool0")
    assert not np.any(ur5.armature_kgm2)


def test_perturbed_scales_masses_and_armature(model: RobotModel) -> None:
    heavier = model.perturbed(mass_scale=1.1)
    bare = model.perturbed(armature_scale=0.0)
    q = np.array([1.2, 0.4, -0.3, 1.1])
    # gravity is linear in the link masses at fixed centres of mass
    np.testing.assert_allclose(
        heavier.gravity_torque(q), 1.1 * model.gravity_torque(q), rtol=1e-12, atol=1e-12
    )
    moving = sum(i.mass for i in model.pin_model.inertias[1:])
    moving_heavier = sum(i.mass for i in heavier.pin_model.inertias[1:])
    assert abs(moving_heavier - 1.1 * moving) < 1e-12
    np.testing.assert_allclose(heavier.armature_kgm2, EXPECTED_ARMATURE, rtol=1e-12)
    assert not np.any(bare.armature_kgm2) and bare.arm.armature_kgm2 == (0.0,) * 4
    # the bare model's mass matrix is the URDF's; the original model is untouched
    pm = _bare()
    np.testing.assert_allclose(
        _full(pin.crba(bare.pin_model, bare.create_data(), q)),
        _full(pin.crba(pm, pm.createData(), q)),
        atol=TOL,
    )
    np.testing.assert_allclose(model.armature_kgm2, EXPECTED_ARMATURE, rtol=1e-12)
    # per-joint scales and the checks on them
    mixed = model.perturbed(mass_scale=(1.0, 1.0, 1.0, 2.0))
    forearm = model.pin_model.inertias[4].mass
    assert abs(mixed.pin_model.inertias[4].mass - 2 * forearm) < 1e-12
    assert mixed.pin_model.inertias[3].mass == model.pin_model.inertias[3].mass
    with pytest.raises(ModelError, match="mass_scale"):
        model.perturbed(mass_scale=(1.0, 1.0))
    with pytest.raises(ModelError, match=r"armature_scale\[0\]"):
        model.perturbed(armature_scale=-1.0)


# ---------------------------------------------------------------------- symbolic dynamics
@pytest.mark.parametrize("loaded", [False, True], ids=["free", "loaded"])
def test_symbolic_dynamics_with_armature_match_pinocchio(model: RobotModel, loaded: bool) -> None:
    pm = model.loaded_model() if loaded else model.pin_model
    fns = SymbolicModel(pm).functions()
    data = pm.createData()
    # Independent reference: the bare URDF's dynamics plus diag(N^2 I_r).
    bare = _bare()
    if loaded:
        bare_loaded = pin.Model(bare)
        frame = bare_loaded.frames[model.ball_frame_id]
        ball = pin.Inertia.FromSphere(model.arm.ball_mass_kg, model.arm.ball_radius_m)
        bare_loaded.inertias[frame.parentJoint] = bare_loaded.inertias[
            frame.parentJoint
        ] + frame.placement.act(ball)
        bare = bare_loaded
    bare_data = bare.createData()
    for q, dq, ddq, tau in _states(pm, seed=3):
        expected_tau = pin.rnea(bare, bare_data, q, dq, ddq) + EXPECTED_ARMATURE * ddq
        got_tau = np.array(fns["rnea"](q, dq, ddq)).reshape(-1)
        np.testing.assert_allclose(got_tau, expected_tau, atol=TOL, rtol=0, err_msg="rnea")
        np.testing.assert_allclose(got_tau, pin.rnea(pm, data, q, dq, ddq), atol=TOL, rtol=0)
        expected_mass = _full(pin.crba(bare, bare_data, q)) + np.diag(EXPECTED_ARMATURE)
        got_mass = np.array(fns["mass"](q))
        np.testing.assert_allclose(got_mass, expected_mass, atol=TOL, rtol=0, err_msg="M(q)")
        np.testing.assert_allclose(got_mass, _full(pin.crba(pm, data, q)), atol=TOL, rtol=0)
        h = pin.rnea(bare, bare_data, q, dq, np.zeros(pm.nv))
        expected_ddq = np.linalg.solve(expected_mass, tau - h)
        got_ddq = np.array(fns["aba"](q, dq, tau)).reshape(-1)
        np.testing.assert_allclose(got_ddq, expected_ddq, atol=1e-8, rtol=1e-9, err_msg="aba")
        np.testing.assert_allclose(got_ddq, pin.aba(pm, data, q, dq, tau), atol=1e-8, rtol=1e-9)


def test_without_armature_the_symbolic_dynamics_differ(model: RobotModel) -> None:
    """The check above can fail: the bare model's dynamics miss the rotors by O(armature ddq)."""
    bare_fns = SymbolicModel(model.perturbed(armature_scale=0.0).pin_model).functions()
    pm = model.pin_model
    data = pm.createData()
    for q, dq, ddq, tau in _states(pm, seed=5, count=5):
        gap = pin.rnea(pm, data, q, dq, ddq) - np.array(bare_fns["rnea"](q, dq, ddq)).reshape(-1)
        np.testing.assert_allclose(gap, EXPECTED_ARMATURE * ddq, atol=TOL, rtol=0)
        assert np.max(np.abs(gap)) > 1e-3
        accel_gap = pin.aba(pm, data, q, dq, tau) - np.array(bare_fns["aba"](q, dq, tau))
        assert np.max(np.abs(accel_gap)) > 1e-2


def test_symbolic_refuses_a_bad_armature(model: RobotModel) -> None:
    pm = pin.Model(model.pin_model)
    pm.armature = np.array([0.0, np.nan, 0.0, 0.0])
    with pytest.raises(ModelError, match="armature"):
        SymbolicModel(pm)


# ---------------------------------------------------------------------- the simulator
def test_simulator_accelerates_the_rotors_too(model: RobotModel) -> None:
    """A feed-forward torque from rest: the first step's acceleration is
    (M_urdf + diag(armature))^-1 (tau - g), with M_urdf from the bare URDF."""
    q0 = np.array([1.0, 0.3, 0.2, 1.0])
    tau = np.array([3.0, -2.0, 1.5, 1.0])
    commands = [MotorCommand(p_rad=0.0, v_rad_s=0.0, kp=0.0, kd=0.0, tau_ff_nm=t) for t in tau]
    bare = _bare()
    bare_data = bare.createData()
    g = pin.computeGeneralizedGravity(bare, bare_data, q0)
    mass = _full(pin.crba(bare, bare_data, q0))
    for plant, armature in ((model, EXPECTED_ARMATURE), (model.perturbed(armature_scale=0), 0)):
        sim = ArmSimulator(plant, q0, with_ball=False)
        sim.set_commands(commands)
        sim.advance(sim.dt_s)
        expected = np.linalg.solve(mass + np.diag(np.zeros(4) + armature), tau - g)
        np.testing.assert_allclose(sim.ddq_rad_s2, expected, rtol=1e-9, atol=1e-9)


# ---------------------------------------------------------------------- the planner's dynamics
def test_the_planners_torques_count_the_rotors(model: RobotModel) -> None:
    """The functions the planner constrains and samples with (``rnea_pair``, ``model_functions``)
    give Pinocchio's torques with armature, with and without the ball."""
    from throwopt.planner.condensed import rnea_pair_function
    from throwopt.planner.ocp import model_functions

    pair = rnea_pair_function(model)
    fns = model_functions(model)
    loaded, free = model.loaded_model(), model.pin_model
    loaded_data, free_data = loaded.createData(), free.createData()
    bare = model.perturbed(armature_scale=0.0)
    bare_pair = rnea_pair_function(bare)
    for q, dq, ddq, _ in _states(free, seed=9, count=5):
        z = np.concatenate([q, dq, ddq])
        tau = np.array(pair(z)).reshape(-1)
        expected = np.concatenate(
            [pin.rnea(loaded, loaded_data, q, dq, ddq), pin.rnea(free, free_data, q, dq, ddq)]
        )
        np.testing.assert_allclose(tau, expected, atol=TOL, rtol=0)
        np.testing.assert_allclose(
            np.array(fns["rnea_loaded"](q, dq, ddq)).reshape(-1), expected[:4], atol=TOL, rtol=0
        )
        np.testing.assert_allclose(
            np.array(fns["rnea_free"](q, dq, ddq)).reshape(-1), expected[4:], atol=TOL, rtol=0
        )
        gap = tau - np.array(bare_pair(z)).reshape(-1)
        np.testing.assert_allclose(gap, np.tile(EXPECTED_ARMATURE * ddq, 2), atol=TOL, rtol=0)
