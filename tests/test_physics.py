"""Tests of throwopt.sim.physics, with its joints and head: the integrator against a fine reference
and energy conservation, the firmware law and its saturation, consistency with inverse dynamics, hard stops, and the ball
in the lacrosse head v3 (held at rest wherever gravity pulls it out by less than F_hold -- facing
down too with the default net of 2 ball weights -- lost facing down by a net weaker than the
weight, never lifted by lateral loads, lifted a few mm by a short spike of pull and re-captured,
lifted out by a sustained braking after sqrt(2 rim / a) with the pocket's lift-off velocity and
nothing touching it on the way out, felt exactly by the arm while pressed)."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from throwopt.errors import SimulationError
from throwopt.motors.command import MotorCommand
from throwopt.robot.model import RobotModel
from throwopt.sim.ball import fly
from throwopt.sim.head import PocketContact
from throwopt.sim.physics import ArmSimulator

#: A raised pose with the pocket facing forward and up (normal ~ (0.57, 0, 0.82)).
RAISED_Q = np.array([2.6, 0.0, 0.0, 1.5])
#: The zero pose: the arm hangs, the pocket faces back (normal (-1, 0, 0)), the net carries the
#: ball's weight laterally.
HANGING_Q = np.zeros(4)
#: The arm held forward, elbow straight: the pocket faces the floor (normal ~ (0, 0, -1)).
FACING_DOWN_Q = np.array([1.57, 0.0, 0.0, 0.0])
#: Slightly raised forward: the normal ~10 deg below horizontal, gravity pulls the ball out by
#: ~0.18 weights (< F_hold = 2 by default, and < 0.3 of the weak net below): held.
TILTED_Q = np.array([0.18, 0.0, 0.0, 0.0])
#: Further forward: the normal ~29 deg below horizontal, out by ~0.48 weights: held by the
#: default net, lost by the weak one.
TILTED_MORE_Q = np.array([0.5, 0.0, 0.0, 0.0])
#: Every orientation the default net must hold the ball in.
HOLDING_POSES = {
    "raised": RAISED_Q,
    "hanging": HANGING_Q,
    "tilted": TILTED_Q,
    "tilted_more": TILTED_MORE_Q,
    "facing_down": FACING_DOWN_Q,
}
#: A net weaker than the ball's weight (0.3 weights): it loses the ball where gravity pulls it
#: out by more than that.
WEAK_NET = PocketContact(retention_weights=0.3)
#: Forearm vertical, upper arm forward: the normal ~ +x (horizontal), elbow extension moves the
#: pocket along +n.
UPRIGHT_Q = np.array([1.57, 0.0, 0.0, 1.75])
#: The forearm's lever from the elbow axis to the pocket point [m].
ELBOW_LEVER_M = math.hypot(0.034, 0.26)
#: A cocked elbow for the throw test (pocket facing up and slightly back).
COCKED_Q = np.array([2.6, 0.0, 0.0, 2.3])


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
    armature = np.array(pm.armature)
    assert armature.min() > 0, armature  # the rotors' energy is part of the check

    def kinetic_energy(q: np.ndarray, dq: np.ndarray) -> float:
        # Pinocchio's counts the links only; the rotors add 1/2 armature dq^2.
        return pin.computeKineticEnergy(pm, data, q, dq) + 0.5 * float(armature @ dq**2)

    worst = []
    for dt_s in (5e-4, 2.5e-4):
        sim = ArmSimulator(
            unlimited, [1.2, 0.6, 0.3, 1.2], [1.0, -0.5, 2.0, -1.0], dt_s=dt_s, with_ball=False
        )
        drift, kinetic = [], []
        e0 = kinetic_energy(sim.q_rad, sim.dq_rad_s) + pin.computePotentialEnergy(
            pm, data, sim.q_rad
        )
        for _ in range(100):  # 0.5 s, the arm falls and swings through ~5 J of kinetic energy
            sim.advance(0.005)
            kinetic.append(kinetic_energy(sim.q_rad, sim.dq_rad_s))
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


def _retention_n(model: RobotModel) -> float:
    return PocketContact().retention_weights * model.arm.ball_mass_kg * 9.81


@pytest.mark.slow
def test_throw_lifts_off_at_the_braking_onset_with_the_pocket_velocity(
    model: RobotModel,
) -> None:
    # A fine step, so that the comparison measures the head, not the integrator's O(dt) lag.
    sim, brake_t_s = _throw(model, record=True, dt_s=1e-4)
    ball = sim.ball
    assert ball is not None and ball.release is not None
    release = ball.release
    record = sim.record()
    retention_n = _retention_n(model)
    assert sim.retention_force_n == pytest.approx(retention_n, rel=1e-12)
    # The first instant the head's motion needs more pull than F_hold (independently of the
    # simulator): the braking along n beyond F_hold / m.
    needs = np.array(
        [
            _pocket_need_n(model, record.q_rad[k], record.dq_rad_s[k], record.ddq_rad_s2[k])
            for k in range(record.t_s.size)
        ]
    )
    onset = int(np.flatnonzero(needs < -retention_n)[0])
    onset_t_s = float(record.t_s[onset])
    assert brake_t_s - 1e-3 <= onset_t_s <= brake_t_s + 1e-3  # the braking frame started it
    # Pushed all through the acceleration (several newtons) until the onset ...
    pushed = np.einsum("ij,ij->i", record.contact_force_n[:onset], _normals(model, record, onset))
    assert pushed.max() > 5.0 and np.all(pushed[20:] > 0.0)
    # ... lifted off (s > 0) within 1.5 ms of it (the net's preload unloads first: ~1 ms at
    # this peak-torque braking), and out over the rim later (it takes tens of ms).
    assert 0.0 <= release.separation_t_s - onset_t_s < 1.5e-3, (onset_t_s, release.separation_t_s)
    assert release.t_s > release.separation_t_s + 0.02
    assert release.cause == "rim"
    # Lift-off with the velocity the pocket point had then (0.5 %, 0.2 deg).
    pocket_velocity = _pocket_velocity_at(model, record, release.separation_t_s)
    k = int(np.searchsorted(record.t_s, release.separation_t_s))
    normal = model.ball_state(record.q_rad[k], record.dq_rad_s[k])[2]
    speed = float(np.linalg.norm(pocket_velocity))
    assert speed > 4.0
    assert abs(release.separation_speed_mps / speed - 1.0) < 5e-3
    assert _angle_deg(release.separation_velocity_mps, pocket_velocity) < 0.2
    assert float(release.separation_velocity_mps @ normal) > 0.95 * speed  # out of the pocket
    # Then it flies to the floor, the same flight as ball.fly from the release.
    assert ball.has_landed and ball.landing_position_m is not None
    assert ball.landing_position_m[2] == pytest.approx(sim.floor_z_m)
    flight = sim.ball_flight()
    assert flight is not None
    assert flight.t_s[0] == release.t_s
    np.testing.assert_allclose(flight.landing_position_m, ball.landing_position_m, atol=0.01)
    # Off the net after lift-off: nothing touches the ball, lifting or free.
    lifting = (record.t_s > release.separation_t_s + 1e-4) & (record.t_s < release.t_s - 1e-12)
    assert lifting.sum() > 10
    assert np.all(record.contact_force_n[record.t_s > release.separation_t_s + 1e-4] == 0.0)


def _pocket_velocity_at(model: RobotModel, record, t_s: float) -> np.ndarray:
    """The pocket point's velocity at ``t_s``, linear between the record's rows."""
    k = int(np.searchsorted(record.t_s, t_s))
    w = (t_s - record.t_s[k - 1]) / (record.t_s[k] - record.t_s[k - 1])
    pocket = [model.ball_state(record.q_rad[j], record.dq_rad_s[j])[1] for j in (k - 1, k)]
    return (1 - w) * pocket[0] + w * pocket[1]


def _normals(model: RobotModel, record, rows: int) -> np.ndarray:
    return np.array([model.ball_state(record.q_rad[k], record.dq_rad_s[k])[2] for k in range(rows)])


def test_release_at_the_default_step(model: RobotModel) -> None:
    # At 0.5 ms the lift-off is the same instant; its velocity is within the integrator's
    # first-order lag of the pocket point's.
    sim, brake_t_s = _throw(model, record=True)
    release = sim.ball.release  # type: ignore[union-attr]
    assert release is not None and release.cause == "rim"
    assert brake_t_s - 1e-3 <= release.separation_t_s <= brake_t_s + 2e-3
    record = sim.record()
    pocket_velocity = _pocket_velocity_at(model, record, release.separation_t_s)
    assert abs(release.separation_speed_mps / float(np.linalg.norm(pocket_velocity)) - 1) < 5e-3
    assert _angle_deg(release.separation_velocity_mps, pocket_velocity) < 0.7


def test_release_converges_with_the_step(model: RobotModel) -> None:
    coarse, _ = _throw(model, dt_s=5e-4)
    fine, _ = _throw(model, dt_s=1e-4)
    a, b = coarse.ball.release, fine.ball.release  # type: ignore[union-attr]
    assert a is not None and b is not None
    speeds = (a.separation_speed_mps, b.separation_speed_mps)
    assert abs(speeds[0] - speeds[1]) < 0.005 * speeds[1], speeds
    assert _angle_deg(a.separation_velocity_mps, b.separation_velocity_mps) < 0.6
    assert abs(a.separation_t_s - b.separation_t_s) < 1e-3
    assert abs(a.t_s - b.t_s) < 1e-3
    assert abs(a.speed_mps - b.speed_mps) < 0.005 * b.speed_mps


@pytest.mark.parametrize("pose", sorted(HOLDING_POSES))
def test_ball_is_held_at_rest_where_gravity_pulls_out_less_than_f_hold(
    model: RobotModel, pose: str
) -> None:
    q0 = HOLDING_POSES[pose]
    sim = ArmSimulator(model, q0)
    sim.set_commands(_hold(model, q0))
    sim.advance(2.0)
    ball = sim.ball
    assert ball is not None and ball.is_held and ball.release is None, pose
    assert not ball.is_lifting and ball.normal_offset_m <= 0.0  # pressed on the net
    pocket, _, normal = model.ball_state(sim.q_rad, sim.dq_rad_s)
    assert np.linalg.norm(ball.position_m - pocket) < 1e-4
    weight_n = model.arm.ball_mass_kg * 9.81
    outward_n = -weight_n * normal[2]  # gravity's pull out along n
    assert outward_n < sim.retention_force_n
    # The net carries exactly the ball's weight.
    np.testing.assert_allclose(ball.contact_force_n, [0.0, 0.0, weight_n], atol=1e-6)


@pytest.mark.parametrize("q0", [FACING_DOWN_Q, TILTED_MORE_Q], ids=["facing_down", "tilted_more"])
def test_a_weak_net_facing_down_loses_the_ball(model: RobotModel, q0: np.ndarray) -> None:
    sim = ArmSimulator(model, q0, drag=None, contact=WEAK_NET)
    sim.set_commands(_hold(model, q0, kp=300.0, kd=6.0))
    sim.advance(0.5)
    release = sim.ball.release  # type: ignore[union-attr]
    assert release is not None and release.cause == "rim"
    # Lifted at once (gravity's pull out along n beats F_hold), then nothing holds it: out after
    # s = 1/2 g_out t^2 = rim.
    _, _, normal = model.ball_state(q0, np.zeros(4))
    assert -9.81 * normal[2] * model.arm.ball_mass_kg > sim.retention_force_n
    out_mps2 = -9.81 * normal[2]
    expected_s = math.sqrt(2 * WEAK_NET.rim_depth_m / out_mps2)
    assert release.separation_t_s < 1e-3
    assert release.t_s == pytest.approx(expected_s, abs=3e-3), (release.t_s, expected_s)


@pytest.mark.parametrize(("pose", "scale"), [("raised", 1.0), ("hanging", 0.4)])
def test_ball_stays_in_the_pocket_under_gentle_motion(
    model: RobotModel, pose: str, scale: float
) -> None:
    # Hanging, the weight is lateral: only F_hold / m ~ 20 m/s^2 of pull along n is allowed
    # before the ball lifts and drifts out of the (vertical) opening, so the motion is gentler.
    q0 = HOLDING_POSES[pose]
    sim = ArmSimulator(model, q0)
    deepest = 0.0
    for k in range(150):
        t = 0.01 * k
        target = q0 + scale * np.array(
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
        deepest = max(deepest, ball.normal_offset_m)
    assert deepest < PocketContact().rim_depth_m / 3
    assert np.max(np.abs(sim.q_rad - q0)) > 0.1 * scale  # the arm did move


def test_lateral_loads_alone_never_release_the_ball(model: RobotModel) -> None:
    # Hanging, the normal is -x; the shoulder roll (about x) swings the head in the y-z plane:
    # every load on the ball is lateral, and far beyond the weak net's F_hold.
    sim = ArmSimulator(model, HANGING_Q, record=True, contact=WEAK_NET)
    for k in range(100):
        t = 0.01 * k
        target = HANGING_Q + np.array([0.0, 0.4 + 0.4 * math.sin(4 * math.pi * t), 0.0, 0.0])
        sim.set_commands(_hold(model, target, kp=120.0, kd=3.0))
        sim.advance(0.01)
        assert sim.ball is not None and sim.ball.is_held, f"ball left at t={sim.t_s:.2f} s"
        assert not sim.ball.is_lifting and sim.ball.normal_offset_m <= 0.0
    record = sim.record()
    normals = _normals(model, record, record.t_s.size)
    along = np.einsum("ij,ij->i", record.contact_force_n, normals)
    lateral = np.linalg.norm(record.contact_force_n - along[:, None] * normals, axis=1)
    assert lateral.max() > 10 * sim.retention_force_n, lateral.max()
    # along n only the net's pull balanced by its push: never the push's loss (lift-off)
    assert np.all(along >= -sim.retention_force_n * (1 + 1e-9))


@pytest.mark.parametrize("pose", sorted(HOLDING_POSES))
def test_holding_the_ball_needs_the_loaded_gravity_torque(model: RobotModel, pose: str) -> None:
    q0 = HOLDING_POSES[pose]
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
    with caplog.at_level("INFO", logger="throwopt.sim.joints"):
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
    with pytest.raises(SimulationError, match="rim_depth_m"):
        PocketContact(rim_depth_m=0.0)
    with pytest.raises(SimulationError, match="recentre_time_s"):
        PocketContact(recentre_time_s=0.0)


def test_two_seconds_of_physics_run_faster_than_real_time(model: RobotModel) -> None:
    """The live run integrates the arm beside the client, so it must keep up with the clock: 2 s
    of a held ball cost less than 2 s of this thread's CPU. (What it costs is a benchmark's
    figure, ``docs/simulator.md``: 0.9-1.4 s on a loaded 2-core VM, so a tighter bound here would
    time the machine, not the code.)"""
    sim = ArmSimulator(model, RAISED_Q)
    sim.set_commands(_hold(model, RAISED_Q))
    start = time.thread_time()
    sim.advance(2.0)
    elapsed = time.thread_time() - start
    assert sim.ball is not None and sim.ball.is_held
    assert elapsed < 2.0, f"2 s of physics took {elapsed:.2f} s of CPU: slower than real time"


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


def _drive_elbow(
    sim: ArmSimulator, model: RobotModel, hold_q: np.ndarray, alpha_rad_s2: float
) -> None:
    """One 0.5 ms step: the shoulder held at ``hold_q`` by a stiff PD, the elbow driven by
    feed-forward torque alone at the angular acceleration ``alpha_rad_s2`` (inverse dynamics of
    the arm without the ball, a few grams' error)."""
    pm = model.pin_model
    q, dq = sim.q_rad, sim.dq_rad_s
    tau = pin.rnea(pm, pm.createData(), q, dq, np.array([0.0, 0.0, 0.0, alpha_rad_s2]))
    gravity = model.gravity_torque(q, loaded=True)
    commands = [
        MotorCommand(p_rad=float(hold_q[i]), kp=300.0, kd=6.0, tau_ff_nm=float(gravity[i]))
        for i in range(3)
    ]
    commands.append(MotorCommand(tau_ff_nm=float(tau[3])))
    sim.set_commands(commands)
    sim.advance(5e-4)


def test_a_short_spike_of_pull_lifts_the_ball_and_it_is_recaptured(model: RobotModel) -> None:
    # Raised pose, at rest; the elbow flexes (pocket along -n) at 100 m/s^2 for 15 ms, then
    # comes back to rest at 50 m/s^2 (a wind-up twitch), then holds.
    sim = ArmSimulator(model, RAISED_Q, record=True)
    sim.set_commands(_hold(model, RAISED_Q, kp=300.0, kd=6.0))
    sim.advance(0.1)
    start_t_s = sim.t_s
    deepest = 0.0
    while sim.t_s < start_t_s + 0.045 - 1e-9:
        pull = 100.0 if sim.t_s < start_t_s + 0.015 - 1e-9 else -50.0
        _drive_elbow(sim, model, RAISED_Q, pull / ELBOW_LEVER_M)
        deepest = max(deepest, sim.ball.normal_offset_m)  # type: ignore[union-attr]
    stop_q = sim.q_rad
    sim.set_commands(_hold(model, stop_q, kp=300.0, kd=6.0))
    lifted_steps = 0
    for _ in range(400):  # 0.2 s
        sim.advance(5e-4)
        ball = sim.ball
        assert ball is not None and ball.is_held, f"ball left at t={sim.t_s:.4f} s"
        deepest = max(deepest, ball.normal_offset_m)
        lifted_steps += ball.is_lifting
    sim.advance(0.3)
    ball = sim.ball
    assert ball is not None and ball.is_held and ball.release is None
    # The pull demanded of the net peaked near 100 m/s^2 (independently, from the record) ...
    record = sim.record()
    spike = (record.t_s >= start_t_s) & (record.t_s < start_t_s + 0.015)
    needs = [
        -_pocket_need_n(model, record.q_rad[k], record.dq_rad_s[k], record.ddq_rad_s2[k])
        / model.arm.ball_mass_kg
        for k in np.flatnonzero(spike)
    ]
    assert 90.0 < float(np.median(needs)) < 110.0, np.median(needs)
    # ... it lifted the ball by millimetres, not over the rim, and the ball fell back in.
    assert 2e-3 < deepest < PocketContact().rim_depth_m, deepest
    assert lifted_steps > 0
    assert not ball.is_lifting and ball.normal_offset_m <= 0.0
    np.testing.assert_allclose(
        ball.contact_force_n, [0.0, 0.0, model.arm.ball_mass_kg * 9.81], atol=1e-3
    )
    pocket, _, _ = model.ball_state(sim.q_rad, sim.dq_rad_s)
    assert np.linalg.norm(ball.position_m - pocket) < 1e-4


@pytest.mark.parametrize("brake_mps2", [40.0, 60.0])
def test_a_sustained_braking_lifts_the_ball_out_after_the_predicted_time(
    model: RobotModel, brake_mps2: float
) -> None:
    # The elbow extends at 8 rad/s (pocket ~2 m/s along n, normal near horizontal), coasts for
    # 20 ms (the ball pressed), then brakes along n at brake_mps2.
    sim = ArmSimulator(model, UPRIGHT_Q, [0.0, 0.0, 0.0, -8.0], record=True, drag=None)
    mass_kg = model.arm.ball_mass_kg
    while sim.ball.release is None and sim.t_s < 0.2:  # type: ignore[union-attr]
        alpha = brake_mps2 / ELBOW_LEVER_M if sim.t_s >= 0.02 - 1e-9 else 0.0
        _drive_elbow(sim, model, UPRIGHT_Q, alpha)
    release = sim.ball.release  # type: ignore[union-attr]
    assert release is not None and release.cause == "rim"
    record = sim.record()
    needs = np.array(
        [
            -_pocket_need_n(model, record.q_rad[k], record.dq_rad_s[k], record.ddq_rad_s2[k])
            / mass_kg
            for k in range(record.t_s.size)
        ]
    )
    # Lift-off at the braking onset (the demanded pull first beyond F_hold / m) ...
    retention_mps2 = sim.retention_force_n / mass_kg
    onset_t_s = float(record.t_s[np.flatnonzero(needs > retention_mps2)[0]])
    assert onset_t_s == pytest.approx(0.02, abs=1e-3)
    assert abs(release.separation_t_s - onset_t_s) < 1e-3
    # ... out over the rim after s = 1/2 a t^2 (nothing holds it once lifted), with a the
    # demanded pull measured over the lift (within 2 m/s^2 of the target).
    lifting = (record.t_s >= release.separation_t_s) & (record.t_s < release.t_s)
    pull = float(needs[lifting].mean())
    assert abs(pull - brake_mps2) < 2.0 and np.ptp(needs[lifting]) < 4.0
    expected_s = math.sqrt(2 * PocketContact().rim_depth_m / pull)
    lift_s = release.t_s - release.separation_t_s
    assert lift_s == pytest.approx(expected_s, abs=2e-3), (lift_s, expected_s)
    # The recorded lift-off velocity is the pocket point's then (interpolated between rows).
    pocket_velocity = _pocket_velocity_at(model, record, release.separation_t_s)
    assert abs(release.separation_speed_mps / np.linalg.norm(pocket_velocity) - 1) < 2e-3
    assert _angle_deg(release.separation_velocity_mps, pocket_velocity) < 0.1
    # The ball at the rim moves with the lift-off velocity carried as in flight from lift-off
    # (gravity only, drag is off here): 1.5 %, 0.5 deg -- so a flight measured from the rim is
    # the flight of a ball released at lift-off.
    expected = release.separation_velocity_mps + np.array([0.0, 0.0, -9.81]) * lift_s
    assert abs(release.speed_mps / np.linalg.norm(expected) - 1) < 0.015
    assert _angle_deg(release.velocity_mps, expected) < 0.5
