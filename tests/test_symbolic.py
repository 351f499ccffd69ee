"""The CasADi expressions of throwopt.robot.symbolic against Pinocchio's own algorithms.

Three robots (the agile arm, UR5, Panda), random states, tolerance 1e-9: any sign, axis or frame
convention error shows up as an O(1) difference.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from throwopt.errors import ModelError
from throwopt.robot.model import example_robot_urdf, load_model
from throwopt.robot.symbolic import Reference, SymbolicModel

TOL = 1e-9
N_STATES = 25


def _robots() -> list[tuple[str, pin.Model, str]]:
    arm = load_model()
    ur5 = pin.buildModelFromUrdf(str(example_robot_urdf("ur5")))
    panda = pin.buildModelFromUrdf(str(example_robot_urdf("panda")))
    return [
        ("agile_arm", arm.pin_model, "ball"),
        ("ur5", ur5, "tool0"),
        ("panda", panda, "panda_hand_tcp"),
    ]


ROBOTS = _robots()


@pytest.fixture(params=ROBOTS, ids=[r[0] for r in ROBOTS])
def robot(request: pytest.FixtureRequest) -> tuple[str, pin.Model, str]:
    return request.param


def _random_states(pm: pin.Model, seed: int):
    rng = np.random.default_rng(seed)
    low = np.where(np.isfinite(pm.lowerPositionLimit), pm.lowerPositionLimit, -np.pi)
    high = np.where(np.isfinite(pm.upperPositionLimit), pm.upperPositionLimit, np.pi)
    for _ in range(N_STATES):
        yield (
            rng.uniform(low, high),
            rng.uniform(-6.0, 6.0, pm.nv),
            rng.uniform(-40.0, 40.0, pm.nv),
            rng.uniform(-20.0, 20.0, pm.nv),
        )


def _np(x) -> np.ndarray:
    return np.array(x, dtype=float).reshape(-1)


def test_rnea_mass_and_aba_match_pinocchio(robot) -> None:
    name, pm, frame = robot
    sym = SymbolicModel(pm)
    fns = sym.functions(frame)
    data = pm.createData()
    for q, dq, ddq, tau in _random_states(pm, seed=1):
        expected = pin.rnea(pm, data, q, dq, ddq)
        np.testing.assert_allclose(
            _np(fns["rnea"](q, dq, ddq)), expected, atol=TOL, rtol=0, err_msg=f"{name} rnea"
        )
        mass = pin.crba(pm, data, q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        np.testing.assert_allclose(
            np.array(fns["mass"](q)), mass, atol=TOL, rtol=0, err_msg=f"{name} M(q)"
        )
        np.testing.assert_allclose(
            _np(fns["aba"](q, dq, tau)),
            pin.aba(pm, data, q, dq, tau),
            atol=1e-8,
            rtol=1e-9,
            err_msg=f"{name} aba",
        )


@pytest.mark.parametrize("reference", list(Reference))
def test_frame_placement_and_velocity_match_pinocchio(robot, reference: Reference) -> None:
    name, pm, frame = robot
    sym = SymbolicModel(pm)
    q_s, dq_s = ca.SX.sym("q", pm.nq), ca.SX.sym("dq", pm.nv)
    placement = ca.Function("p", [q_s], list(sym.frame_placement(q_s, frame)))
    velocity = ca.Function("v", [q_s, dq_s], list(sym.frame_velocity(q_s, dq_s, frame, reference)))
    pin_reference = {
        Reference.LOCAL: pin.ReferenceFrame.LOCAL,
        Reference.WORLD: pin.ReferenceFrame.WORLD,
        Reference.LOCAL_WORLD_ALIGNED: pin.ReferenceFrame.LOCAL_WORLD_ALIGNED,
    }[reference]
    data = pm.createData()
    fid = pm.getFrameId(frame)
    for q, dq, _, _ in _random_states(pm, seed=2):
        pin.forwardKinematics(pm, data, q, dq)
        pin.updateFramePlacements(pm, data)
        R, p = placement(q)
        np.testing.assert_allclose(np.array(R), data.oMf[fid].rotation, atol=TOL, rtol=0)
        np.testing.assert_allclose(_np(p), data.oMf[fid].translation, atol=TOL, rtol=0)
        v, w = velocity(q, dq)
        expected = pin.getFrameVelocity(pm, data, fid, pin_reference)
        np.testing.assert_allclose(
            _np(v), expected.linear, atol=TOL, rtol=0, err_msg=f"{name} {reference}"
        )
        np.testing.assert_allclose(
            _np(w), expected.angular, atol=TOL, rtol=0, err_msg=f"{name} {reference}"
        )


def test_classical_acceleration_matches_pinocchio(robot) -> None:
    name, pm, frame = robot
    sym = SymbolicModel(pm)
    q_s, dq_s, ddq_s = ca.SX.sym("q", pm.nq), ca.SX.sym("dq", pm.nv), ca.SX.sym("ddq", pm.nv)
    fn = ca.Function(
        "a", [q_s, dq_s, ddq_s], [sym.frame_classical_acceleration(q_s, dq_s, ddq_s, frame)]
    )
    data = pm.createData()
    fid = pm.getFrameId(frame)
    for q, dq, ddq, _ in _random_states(pm, seed=3):
        pin.forwardKinematics(pm, data, q, dq, ddq)
        pin.updateFramePlacements(pm, data)
        expected = pin.getFrameClassicalAcceleration(
            pm, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        np.testing.assert_allclose(
            _np(fn(q, dq, ddq)), expected.linear, atol=1e-8, rtol=0, err_msg=name
        )


def test_rnea_jacobian_matches_finite_differences() -> None:
    """d tau / d q from CasADi's AD against central differences of Pinocchio's RNEA."""
    pm = load_model().pin_model
    sym = SymbolicModel(pm)
    q_s = ca.SX.sym("q", pm.nq)
    dq = np.array([1.0, -2.0, 3.0, 0.5])
    ddq = np.array([4.0, 1.0, -3.0, 2.0])
    jac = ca.Function("J", [q_s], [ca.jacobian(sym.rnea(q_s, ca.DM(dq), ca.DM(ddq)), q_s)])
    data = pm.createData()
    q = np.array([0.3, 0.4, -0.2, 1.1])
    step = 1e-6
    fd = np.column_stack(
        [
            (pin.rnea(pm, data, q + step * e, dq, ddq) - pin.rnea(pm, data, q - step * e, dq, ddq))
            / (2 * step)
            for e in np.eye(pm.nq)
        ]
    )
    np.testing.assert_allclose(np.array(jac(q)), fd, atol=1e-6, rtol=1e-6)


def test_wrong_sizes_and_unknown_frames_are_clear_errors() -> None:
    sym = SymbolicModel(load_model().pin_model)
    with pytest.raises(ModelError, match="q must have 4 entries"):
        sym.frame_placement(ca.SX.sym("q", 3), "ball")
    with pytest.raises(ModelError, match="frame 'nope'"):
        sym.frame_placement(ca.SX.sym("q", 4), "nope")


def test_unsupported_joint_is_refused() -> None:
    model = pin.Model()
    model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball_joint")
    with pytest.raises(ModelError, match="supported"):
        SymbolicModel(model)
