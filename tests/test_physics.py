"""Tests of throwopt.physics: the integrator against a fine reference and energy conservation,
the firmware law and its saturation, consistency with inverse dynamics, hard stops, and the ball
in the lacrosse net (held at rest in any orientation and under gentle motion, never released by
lateral loads, released at once when the head brakes along the normal beyond F_hold / m, with
the pocket point's velocity, felt exactly by the arm)."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from throwopt.ball import fly
from throwopt.command import MotorCommand
from throwopt.model import RobotModel, load_model
from throwopt.physics import ArmSimulator, PocketContact, SimulationError

#: A raised pose with the pocket facing forward and up (normal ~ (0.57, 0, 0.82)).
RAISED_Q = np.array([2.6, 0.0, 0.0, 1.5])
#: The zero pose: the arm hangs, the pocket faces back (normal (-1, 0, 0)), the net carries the
#: ball's weight laterally.
HANGING_Q = np.zeros(4)
#: The arm held forward, elbow straight: the pocket faces the floor (normal ~ (0, 0, -1)), the
#: ball hangs in the net (tension).
FACING_DOWN_Q = np.array([1.57, 0.0, 0.0, 0.0])
#: Every orientation the net must hold the ball in, with the sign of the normal offset.
HOLDING_POSES = {
    "raised": (RAISED_Q, -1),
    "hanging": (HANGING_Q, 0),
    "facing_down": (FACING_DOWN_Q, 1),
}
#: A cocked elbow for the throw test (pocket facing up and slightly back).
COCKED_Q = np.array([2.6, 0.0, 0.0, 2.3])


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return load_model()


def _hold(
    model: RobotModel, q: np.ndarray, *, kp: float = 50.0, kd: float = 2.0, loaded: bool = True
):
    tau = model.gravity_torque(q, loaded=loaded)
    return [
        MotorCommand(p_rad=float(q[i]), kp=kp, kd=kd, tau_ff_nm=float(tau[i]))
        for i in range(model.nv)
    ]


def _schedule(k: int) -> np.ndarray:
    """Setpoints of a smooth swing, one row per 10 ms frame."""
    t = 0.01 * k
    return np.array(
        [
            1.0 + 0.4 * math.sin(6 * t),
            0.3 + 0.2 * math.sin(4 * t),
            0.2 * math.sin(9 * t),
            1.0 + 0.5 * t,
        ]
    )


def _run_swing(model: RobotModel, dt_s: float, frames: int) -> ArmSimulator:
    sim = ArmSimulator(model, [1.0, 0.3, 0.0, 1.0], dt_s=dt_s, with_ball=False)
    for k in range(frames):
        target = _schedule(k)
        sim.set_commands([MotorCommand(p_rad=float(target[i]), kp=30.0, kd=1.0) for i in range(4)])
        sim.advance(0.01)
    return sim


def _reference_swing(model: RobotModel, frames: int) -> np.ndarray:
    """The same swing with the law evaluated continuously, by DOP853 at rtol 1e-11."""
    pm = model.pin_model
    data = pm.createData()
    peak = np.asarray(model.max_tau_nm)
    y = np.concatenate([[1.0, 0.3, 0.0, 1.0], np.zeros(4)])
    for k in range(frames):
        target = _schedule(k)

        def rhs(_t: float, state: np.ndarray, target: np.ndarray = target) -> np.ndarray:
            q, v = state[:4], state[4:]
            tau = np.clip(30.0 * (target - q) + 1.0 * (0.0 - v), -peak, peak)
            return np.concatenate([v, pin.aba(pm, data, q, v, tau)])

        y = solve_ivp(rhs, (0.0, 0.01), y, method="DOP853", rtol=1e-11, atol=1e-12).y[:, -1]
    return y


def test_integrator_converges_to_a_fine_reference(model: RobotModel) -> None:
    frames = 30
    reference = _reference_swing(model, frames)
    errors = []
    for dt_s in (5e-4, 2.5e-4):
        sim = _run_swing(model, dt_s, frames)
        assert sim.stop_contacts == (0, 0, 0, 0)
        errors.append(
            (
                float(np.max(np.abs(sim.q_rad - reference[:4]))),
                float(np.max(np.abs(sim.dq_rad_s - reference[4:]))),
            )
        )
    (q_err, dq_err), (q_err_half, dq_err_half) = errors
    # At the default 0.5 ms the swing (0.3 s, up to ~3 rad/s) is within 1 mrad and 20 mrad/s ...
    assert q_err < 1e-3 and dq_err < 2e-2, errors
    # ... and the error is first order: halving dt halves it (it converges to the reference).
    assert 1.6 < q_err / q_err_half < 2.4, errors
    assert 1.6 < dq_err / dq_err_half < 2.4, errors


def test_energy_is_conserved_with_zero_torque(model: RobotModel) -> None:
    # Stops moved out of reach, so that only the integrator acts on the free (chaotic) arm.
    unlimited = dataclasses.replace(model, min_q_rad=np.full(4, -1e3), max_q_rad=np.full(4, 1e3))
    pm = model.pin_model
    data = pm.createData()
    worst = []
    for dt_s in (5e-4, 2.5e-4):
        sim = ArmSimulator(
            unlimited, [1.2, 0.6, 0.3, 1.2], [1.0, -0.5, 2.0, -1.0], dt_s=dt_s, with_ball=False
        )
        drift, kinetic = [], []
        e0 = pin.computeKineticEnergy(
            pm, data, sim.q_rad, sim.dq_rad_s
        ) + pin.computePotentialEnergy(pm, data, sim.q_rad)
        for _ in range(100):  # 0.5 s, the arm falls and swings through ~5 J of kinetic energy
            sim.advance(0.005)
            kinetic.append(pin.computeKineticEnergy(pm, data, sim.q_rad, sim.dq_rad_s))
            drift.append(kinetic[-1] + pin.computePotentialEnergy(pm, data, sim.q_rad) - e0)
        assert max(kinetic) > 4.0
        worst.append(max(abs(d) for d in drift) / max(kinetic))
    # Within 2 % of the kinetic energy at the default step, and first order: halving the step
    # halves the error (the scheme conserves energy in the limit; a wrong force would not).
    assert worst[0] < 0.02, worst
    assert 1.7 < worst[0] / worst[1] < 2.3, worst


def test_viscous_damping_only_takes_energy_out(model: RobotModel) -> None:
    sim = ArmSimulator(
        model, [1.2, 0.6, 0.3, 1.2], [1.0, -0.5, 2.0, -1.0], with_ball=False, damping_nm_s_rad=0.05
    )
    pm = model.pin_model
    data = pm.createData()
    energies = []
    for _ in range(60):
        sim.advance(0.005)
        energies.append(
            pin.computeKineticEnergy(pm, data, sim.q_rad, sim.dq_rad_s)
            + pin.computePotentialEnergy(pm, data, sim.q_rad)
        )
    assert np.all(np.diff(energies) < 1e-4)
    assert energies[-1] < energies[0] - 0.05


def test_firmware_law_at_the_end_of_each_step_and_saturation(model: RobotModel) -> None:
    rng = np.random.default_rng(3)
    peak = np.asarray(model.max_tau_nm)
    sim = ArmSimulator(model, RAISED_Q, with_ball=False)
    saturated_seen = unsaturated_seen = 0
    for _ in range(60):
        commands = [
            MotorCommand(
                p_rad=float(RAISED_Q[i] + rng.uniform(-0.4, 0.4)),
                v_rad_s=float(rng.uniform(-2, 2)),
                kp=float(rng.uniform(0, 120)),
                kd=float(rng.uniform(0, 5)),
                tau_ff_nm=float(rng.uniform(-8, 8)),
            )
            for i in range(4)
        ]
        sim.set_commands(commands)
        for _ in range(4):
            sim.advance(sim.dt_s)
            q, dq, tau = sim.q_rad, sim.dq_rad_s, sim.tau_nm
            law = np.array(
                [
                    c.kp * (c.p_rad - q[i]) + c.kd * (c.v_rad_s - dq[i]) + c.tau_ff_nm
                    for i, c in enumerate(commands)
                ]
            )
            assert np.all(np.abs(tau) <= peak + 1e-12), (tau, peak)
            free = np.abs(law) < peak - 1e-6
            np.testing.assert_allclose(tau[free], law[free], atol=1e-9)
            clipped = np.abs(law) > peak + 1e-6
            np.testing.assert_allclose(
                tau[clipped], np.sign(law[clipped]) * peak[clipped], atol=1e-12
            )
            saturated_seen += int(clipped.sum())
            unsaturated_seen += int(free.sum())
        if sim.stop_contacts != (0, 0, 0, 0):
            sim = ArmSimulator(model, RAISED_Q, with_ball=False)
    assert saturated_seen > 20 and unsaturated_seen > 200, (saturated_seen, unsaturated_seen)


def test_command_is_held_between_calls(model: RobotModel) -> None:
    command = MotorCommand(p_rad=1.7, v_rad_s=0.5, kp=40.0, kd=1.5, tau_ff_nm=0.3)
    one = ArmSimulator(model, RAISED_Q)
    two = ArmSimulator(model, RAISED_Q)
    for sim in (one, two):
        sim.set_commands(_hold(model, RAISED_Q))
        sim.set_command(3, command)
    one.advance(0.03)
    for _ in range(3):
        two.advance(0.01)
    assert one.t_s == pytest.approx(0.03) and two.t_s == pytest.approx(0.03)
    np.testing.assert_array_equal(one.q_rad, two.q_rad)
    np.testing.assert_array_equal(one.dq_rad_s, two.dq_rad_s)
    assert one.commands[3] == command
    assert one.commands[0] == _hold(model, RAISED_Q)[0]
    # A torque-only command keeps acting: a constant 2 N m on a limp elbow keeps accelerating it.
    limp = ArmSimulator(model, [1.57, 0, 0, 1.0], with_ball=False)
    limp.set_command(3, MotorCommand(tau_ff_nm=2.0))
    limp.advance(0.01)
    assert limp.tau_nm[3] == 2.0
    limp.advance(0.01)
    assert limp.tau_nm[3] == 2.0


def test_high_gains_on_the_lightest_joint_are_stable(model: RobotModel) -> None:
    # Shoulder yaw with the elbow straight has ~1e-3 kg m^2: kd dt / I = 2.5 breaks explicit Euler.
    q0 = np.array([0.0, 0.0, 0.0, 0.0])
    sim = ArmSimulator(model, q0, with_ball=False)
    sim.set_commands(_hold(model, q0, kp=500.0, kd=5.0, loaded=False))
    sim.set_command(2, MotorCommand(p_rad=0.3, kp=500.0, kd=5.0))
    sim.advance(0.3)
    assert sim.q_rad[2] == pytest.approx(0.3, abs=1e-3)
    assert abs(sim.dq_rad_s[2]) < 1e-2


def _throw(
    model: RobotModel, *, record: bool = False, dt_s: float = 5e-4
) -> tuple[ArmSimulator, float]:
    """Elbow extension at peak torque from the cocked pose, then full braking. Returns the
    simulator (1.5 s later) and the time the braking started."""
    sim = ArmSimulator(model, COCKED_Q, dt_s=dt_s, record=record)
    sim.set_commands(_hold(model, COCKED_Q))
    sim.set_command(3, MotorCommand(tau_ff_nm=-float(model.max_tau_nm[3])))
    brake_t_s = math.nan
    while sim.t_s < 1.5:
        sim.advance(0.01)
        if math.isnan(brake_t_s) and sim.q_rad[3] < 1.0:
            sim.set_command(
                3, MotorCommand(p_rad=0.5, kp=20.0, kd=2.0, tau_ff_nm=float(model.max_tau_nm[3]))
            )
            brake_t_s = sim.t_s
    return sim, brake_t_s


def _pocket_need_n(model: RobotModel, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> float:
    """Normal force [N] the net must apply to carry the ball with the pocket point (negative:
    tension), from the pocket point's classical acceleration (computed here by Pinocchio)."""
    pm = model.pin_model
    data = pm.createData()
    pin.forwardKinematics(pm, data, q, dq, ddq)
    pin.updateFramePlacements(pm, data)
    frame = model.ball_frame_id
    acceleration = pin.getFrameClassicalAcceleration(
        pm, data, frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    ).linear
    normal = data.oMf[frame].rotation @ np.asarray(model.arm.pocket_normal_local)
    return float(model.arm.ball_mass_kg * (acceleration - pm.gravity.linear) @ normal)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    cosine = float(a @ b) / float(np.linalg.norm(a) * np.linalg.norm(b))
    return math.degrees(math.acos(min(1.0, cosine)))


def test_ball_leaves_at_once_when_the_head_brakes_with_the_pocket_velocity(
    model: RobotModel,
) -> None:
    # A fine step, so that the comparison measures the net, not the integrator's O(dt) lag.
    sim, brake_t_s = _throw(model, record=True, dt_s=1e-4)
    ball = sim.ball
    assert ball is not None and ball.release is not None
    release = ball.release
    record = sim.record()
    retention_n = PocketContact().retention_weights * model.arm.ball_mass_kg * 9.81
    assert sim.retention_force_n == pytest.approx(retention_n, rel=1e-12)
    # The first instant the head's motion needs more tension than F_hold (independently of the
    # simulator's own test): the braking along n beyond F_hold / m.
    needs = np.array(
        [
            _pocket_need_n(model, record.q_rad[k], record.dq_rad_s[k], record.ddq_rad_s2[k])
            for k in range(record.t_s.size)
        ]
    )
    onset = int(np.flatnonzero(needs < -retention_n)[0])
    onset_t_s = float(record.t_s[onset])
    assert brake_t_s - 1e-3 <= onset_t_s <= brake_t_s + 1e-3  # the braking frame started it
    # Pushed all through the acceleration (several newtons), held until the onset ...
    held_rows = record.t_s < release.t_s - 1e-12
    pushed = np.einsum("ij,ij->i", record.contact_force_n[:onset], _normals(model, record, onset))
    assert pushed.max() > 5.0 and np.all(pushed[20:] > 0.0)
    assert np.all(held_rows[:onset])
    # ... and released within 2 ms of it, by the retention limit, at that very instant.
    assert onset_t_s - 1e-12 <= release.t_s <= onset_t_s + 2e-3, (onset_t_s, release.t_s)
    assert release.cause == "retention" and release.separation_t_s == release.t_s
    # With the velocity the pocket point had at the onset (0.5 %, 0.2 deg).
    _, pocket_velocity, normal = model.ball_state(record.q_rad[onset], record.dq_rad_s[onset])
    speed = float(np.linalg.norm(pocket_velocity))
    assert speed > 4.0
    assert abs(release.speed_mps / speed - 1.0) < 5e-3, (release.speed_mps, speed)
    assert _angle_deg(release.velocity_mps, pocket_velocity) < 0.2
    assert float(release.velocity_mps @ normal) > 0.95 * release.speed_mps  # out of the pocket
    # Then it flies to the floor, the same flight as ball.fly from the release.
    assert ball.has_landed and ball.landing_position_m is not None
    assert ball.landing_position_m[2] == pytest.approx(sim.floor_z_m)
    flight = sim.ball_flight()
    assert flight is not None
    assert flight.t_s[0] == release.t_s
    np.testing.assert_allclose(flight.landing_position_m, ball.landing_position_m, atol=0.01)
    # Free for good: no contact force after the release.
    assert np.all(record.contact_force_n[record.t_s >= release.t_s - 1e-12] == 0.0)


def _normals(model: RobotModel, record, rows: int) -> np.ndarray:
    return np.array([model.ball_state(record.q_rad[k], record.dq_rad_s[k])[2] for k in range(rows)])


def test_release_at_the_default_step(model: RobotModel) -> None:
    # At 0.5 ms the release is the same instant; its velocity is within the integrator's
    # first-order lag of the pocket point's (J(q_k) v_k at the step's start state).
    sim, brake_t_s = _throw(model)
    release = sim.ball.release  # type: ignore[union-attr]
    assert release is not None and release.cause == "retention"
    assert brake_t_s - 1e-3 <= release.t_s <= brake_t_s + 2e-3
    _, pocket_velocity, _ = model.ball_state(release.q_rad, release.dq_rad_s)
    assert abs(release.speed_mps / float(np.linalg.norm(pocket_velocity)) - 1.0) < 5e-3
    assert _angle_deg(release.velocity_mps, pocket_velocity) < 0.7


def test_release_converges_with_the_step(model: RobotModel) -> None:
    coarse, _ = _throw(model, dt_s=5e-4)
    fine, _ = _throw(model, dt_s=1e-4)
    a, b = coarse.ball.release, fine.ball.release  # type: ignore[union-attr]
    assert a is not None and b is not None
    assert abs(a.speed_mps - b.speed_mps) < 0.005 * b.speed_mps, (a.speed_mps, b.speed_mps)
    assert _angle_deg(a.velocity_mps, b.velocity_mps) < 0.3
    assert abs(a.t_s - b.t_s) < 1e-3


@pytest.mark.parametrize("pose", sorted(HOLDING_POSES))
def test_ball_is_held_at_rest_in_any_orientation(model: RobotModel, pose: str) -> None:
    q0, offset_sign = HOLDING_POSES[pose]
    sim = ArmSimulator(model, q0)
    sim.set_commands(_hold(model, q0))
    sim.advance(2.0)
    ball = sim.ball
    assert ball is not None and ball.is_held and ball.release is None, pose
    pocket, _, normal = model.ball_state(sim.q_rad, sim.dq_rad_s)
    assert np.linalg.norm(ball.position_m - pocket) < 1e-4
    # The net carries exactly the ball's weight ...
    weight_n = model.arm.ball_mass_kg * 9.81
    np.testing.assert_allclose(ball.contact_force_n, [0.0, 0.0, weight_n], atol=1e-6)
    # ... pushing (ball pressed in), laterally, or pulling (ball hanging in the net).
    along = float(ball.contact_force_n @ normal)
    if offset_sign < 0:
        assert along > 0.99 * weight_n * abs(normal[2]) and ball.normal_offset_m < 0
    elif offset_sign > 0:
        assert along < -0.99 * weight_n and ball.normal_offset_m > 0
    else:
        assert abs(along) < 1e-3 * weight_n
    assert weight_n < sim.retention_force_n  # the weight alone is within F_hold


def test_a_net_weaker_than_the_weight_drops_the_ball_facing_down(model: RobotModel) -> None:
    weak = PocketContact(retention_force_n=0.5 * model.arm.ball_mass_kg * 9.81)
    sim = ArmSimulator(model, FACING_DOWN_Q, contact=weak)
    sim.set_commands(_hold(model, FACING_DOWN_Q))
    sim.advance(0.05)
    release = sim.ball.release  # type: ignore[union-attr]
    assert release is not None and release.cause == "retention" and release.t_s == 0.0
    # the same net holds the ball in the raised pose (it is pressed in, not pulled)
    raised = ArmSimulator(model, RAISED_Q, contact=weak)
    raised.set_commands(_hold(model, RAISED_Q))
    raised.advance(0.5)
    assert raised.ball is not None and raised.ball.is_held


@pytest.mark.parametrize("pose", ["raised", "hanging"])
def test_ball_stays_in_the_pocket_under_gentle_motion(model: RobotModel, pose: str) -> None:
    q0 = HOLDING_POSES[pose][0]
    sim = ArmSimulator(model, q0)
    deepest = 0.0
    for k in range(150):
        t = 0.01 * k
        target = q0 + np.array(
            [
                0.2 * math.sin(2 * math.pi * t),
                0.15 * math.sin(math.pi * t),
                0.2 * math.sin(2 * math.pi * t),
                0.2 * (1 - math.cos(math.pi * t)),
            ]
        )
        sim.set_commands(_hold(model, target))
        sim.advance(0.01)
        ball = sim.ball
        assert ball is not None and ball.is_held, f"ball left at t={sim.t_s:.2f} s"
        deepest = max(deepest, abs(ball.normal_offset_m))
    assert deepest < 1e-3
    assert np.max(np.abs(sim.q_rad - q0)) > 0.1  # the arm did move


def test_lateral_loads_alone_never_release_the_ball(model: RobotModel) -> None:
    # Hanging, the normal is -x; the shoulder roll (about x) swings the head in the y-z plane:
    # every load on the ball is lateral, and far beyond F_hold.
    # a light net (2 ball weights) so that the shake below loads it laterally at 3x its retention
    sim = ArmSimulator(model, HANGING_Q, record=True, contact=PocketContact(retention_weights=2.0))
    for k in range(100):
        t = 0.01 * k
        target = HANGING_Q + np.array([0.0, 0.4 + 0.4 * math.sin(4 * math.pi * t), 0.0, 0.0])
        sim.set_commands(_hold(model, target, kp=120.0, kd=3.0))
        sim.advance(0.01)
        assert sim.ball is not None and sim.ball.is_held, f"ball left at t={sim.t_s:.2f} s"
    record = sim.record()
    normals = _normals(model, record, record.t_s.size)
    along = np.einsum("ij,ij->i", record.contact_force_n, normals)
    lateral = np.linalg.norm(record.contact_force_n - along[:, None] * normals, axis=1)
    assert lateral.max() > 3 * sim.retention_force_n, lateral.max()
    # the normal force stays far from the limit (small, from the other joints' wobble)
    assert np.max(np.abs(along)) < 0.25 * sim.retention_force_n


@pytest.mark.parametrize("pose", sorted(HOLDING_POSES))
def test_holding_the_ball_needs_the_loaded_gravity_torque(model: RobotModel, pose: str) -> None:
    q0 = HOLDING_POSES[pose][0]
    # Feed-forward only the arm's own gravity: the PD must make up the ball's share.
    with_ball = ArmSimulator(model, q0)
    without = ArmSimulator(model, q0, with_ball=False)
    for sim in (with_ball, without):
        sim.set_commands(_hold(model, q0, kp=200.0, kd=4.0, loaded=False))
        sim.advance(1.6)
        assert np.max(np.abs(sim.ddq_rad_s2)) < 1e-4  # at rest (M ddq < 1e-5 N m)
    loaded = model.gravity_torque(with_ball.q_rad, loaded=True)
    unloaded = model.gravity_torque(with_ball.q_rad, loaded=False)
    assert np.max(np.abs(loaded - unloaded)) > 0.01  # the ball's share is visible
    # Motors plus stops (the elbow rests on its stop at 0 rad in two of the poses).
    held = with_ball.tau_nm + with_ball.tau_passive_nm
    np.testing.assert_allclose(held, loaded, atol=2e-5)
    free = without.tau_nm + without.tau_passive_nm
    np.testing.assert_allclose(free, model.gravity_torque(without.q_rad), atol=1e-6)


def test_simulated_samples_satisfy_inverse_dynamics(model: RobotModel) -> None:
    sim, _ = _throw(model, record=True)
    record = sim.record()
    pm = model.pin_model
    data = pm.createData()
    joint = pm.frames[model.ball_frame_id].parentJoint
    held_rows = 0
    for k in range(0, record.t_s.size, 7):
        q, dq, ddq = record.q_rad[k], record.dq_rad_s[k], record.ddq_rad_s2[k]
        force = record.contact_force_n[k]
        tau = pin.rnea(pm, data, q, dq, ddq).copy()
        if np.any(force != 0):
            held_rows += 1
            # The arm feels -force at the ball: add J_point^T force (point Jacobian by hand).
            pin.computeJointJacobians(pm, data, q)
            jacobian = pin.getJointJacobian(pm, data, joint, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            lever = record.ball_position_m[k] - data.oMi[joint].translation
            skew = np.array(
                [[0, -lever[2], lever[1]], [lever[2], 0, -lever[0]], [-lever[1], lever[0], 0]]
            )
            point_jacobian = jacobian[:3] - skew @ jacobian[3:]
            tau += point_jacobian.T @ force
        np.testing.assert_allclose(
            tau, record.tau_nm[k] + record.tau_passive_nm[k], atol=1e-8, err_msg=f"row {k}"
        )
    assert held_rows > 10


def test_hard_stop_holds_and_is_counted(
    model: RobotModel, caplog: pytest.LogCaptureFixture
) -> None:
    q0 = np.array([1.57, 0.0, 0.0, 2.4])
    sim = ArmSimulator(model, q0, with_ball=False)
    sim.set_commands(_hold(model, q0, loaded=False))
    sim.set_command(3, MotorCommand(p_rad=3.5, kp=30.0, kd=1.0))  # beyond the 2.6 rad limit
    with caplog.at_level("INFO", logger="throwopt.physics"):
        sim.advance(0.5)
    limit = float(model.max_q_rad[3])
    assert sim.stop_contacts[3] >= 1 and sum(sim.stop_contacts[:3]) == 0
    assert limit < sim.q_rad[3] < limit + 0.02  # held by a stiff spring
    assert any("hit its stop" in message for message in caplog.messages)


def test_bad_input_is_refused(model: RobotModel) -> None:
    sim = ArmSimulator(model, RAISED_Q)
    with pytest.raises(SimulationError, match="joint_index"):
        sim.set_command(4, MotorCommand())
    with pytest.raises(SimulationError, match="non-finite"):
        sim.set_command(0, MotorCommand(p_rad=math.nan))
    with pytest.raises(SimulationError, match="gains"):
        sim.set_command(0, MotorCommand(kp=-1.0))
    with pytest.raises(SimulationError, match="4 commands"):
        sim.set_commands([MotorCommand()])
    with pytest.raises(SimulationError, match="duration_s"):
        sim.advance(-0.01)
    with pytest.raises(SimulationError, match="dt_s"):
        ArmSimulator(model, RAISED_Q, dt_s=2e-3)
    with pytest.raises(SimulationError, match="record=True"):
        sim.record()
    with pytest.raises(SimulationError, match="retention_force_n"):
        PocketContact(retention_force_n=-1.0)
    with pytest.raises(SimulationError, match="rim_depth_m"):
        PocketContact(rim_depth_m=math.nan)


def test_two_seconds_cost_well_under_two_cpu_seconds(model: RobotModel) -> None:
    sim = ArmSimulator(model, RAISED_Q)
    sim.set_commands(_hold(model, RAISED_Q))
    start = time.process_time()
    sim.advance(2.0)
    elapsed = time.process_time() - start
    assert sim.ball is not None and sim.ball.is_held
    assert elapsed < 1.0, f"2 s of physics took {elapsed:.2f} s of CPU"


def test_flight_after_release_matches_ball_fly(model: RobotModel) -> None:
    sim, _ = _throw(model)
    release = sim.ball.release  # type: ignore[union-attr]
    assert release is not None
    flight = fly(
        release.position_m,
        release.velocity_mps,
        floor_z_m=-model.arm.shoulder_height_m,
        t0_s=release.t_s,
    )
    assert flight.t_s[-1] == pytest.approx(sim.ball.landing_t_s, abs=2e-3)  # type: ignore[union-attr]
