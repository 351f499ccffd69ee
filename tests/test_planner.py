"""The throw planner: plans for unseen intents re-checked independently on their 1 ms samples.

Every check recomputes from the samples with Pinocchio (RNEA, forward kinematics), not from the
planner's own numbers; tolerances are the contract's (1 % speed, 0.5 deg direction) or the
numerical ones the exact per-frame quadratics allow.
"""

from __future__ import annotations

import dataclasses
import gc
import time

import numpy as np
import pinocchio as pin
import pytest

from throwopt.planner import READY_POSE_RAD, Plan, Planner, PlannerConfig, PlanRequest, PlanStatus
from throwopt.planner.ocp import OcpSettings, build_ocp
from throwopt.robot.model import example_robot_urdf, load_model

RNG_SEED = 20261212


def _unseen_requests() -> list[PlanRequest]:
    rng = np.random.default_rng(RNG_SEED)
    requests = []
    for i in range(6):
        az, el = float(rng.uniform(-40, 40)), float(rng.uniform(0, 30))
        speed = float(rng.uniform(4.0, 6.5))
        if i % 2:
            q = np.asarray(READY_POSE_RAD) + rng.uniform(-0.08, 0.08, 4)
            dq = rng.uniform(-0.8, 0.8, 4)
            requests.append(PlanRequest(az, el, speed, tuple(q), tuple(dq)))
        else:
            requests.append(PlanRequest(az, el, speed))
    return requests


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(
        np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))
    )


def _check_plan(model, request: PlanRequest, plan: Plan) -> None:
    assert plan.status.is_usable, plan.message
    t, q, dq, ddq, tau = plan.t_s, plan.q_rad, plan.dq_rad_s, plan.ddq_rad_s2, plan.tau_nm
    assert np.allclose(np.diff(t), 1e-3, atol=1e-12), "samples every millisecond"
    assert q.shape == (t.size, model.nq) and tau.shape == (t.size, model.nq)
    # start state as requested
    q0 = np.asarray(request.start_q_rad if request.start_q_rad is not None else READY_POSE_RAD)
    dq0 = (
        np.zeros(model.nq) if request.start_dq_rad_s is None else np.asarray(request.start_dq_rad_s)
    )
    np.testing.assert_allclose(q[0], q0, atol=1e-8)
    np.testing.assert_allclose(dq[0], dq0, atol=1e-8)
    # at rest at the end
    np.testing.assert_allclose(dq[-1], 0.0, atol=1e-6)
    # limits on every sample
    assert np.all(q >= model.min_q_rad - 1e-9) and np.all(q <= model.max_q_rad + 1e-9)
    assert np.all(np.abs(dq) <= model.max_dq_rad_s + 1e-9)
    # q, dq, ddq consistent: integrate the samples' accelerations (piecewise constant per frame)
    h = np.diff(t)[:, None]
    np.testing.assert_allclose(dq[1:], dq[:-1] + h * ddq[:-1], atol=1e-7)
    np.testing.assert_allclose(q[1:], q[:-1] + h * dq[:-1] + 0.5 * h**2 * ddq[:-1], atol=1e-8)
    # torques: an independent RNEA, with the ball before the release
    loaded = model.loaded_model()
    data_loaded, data_free = loaded.createData(), model.create_data()
    assert plan.release is not None
    for i in range(t.size):
        before = t[i] < plan.release.t_s - 1e-9
        pm, data = (loaded, data_loaded) if before else (model.pin_model, data_free)
        expected = pin.rnea(pm, data, q[i], dq[i], ddq[i])
        np.testing.assert_allclose(tau[i], expected, atol=1e-8)
        assert np.all(np.abs(expected) <= model.max_tau_nm + 1e-9), f"torque limit at t={t[i]:.3f}"
    # the net keeps the ball until the release: on every 1 ms sample before it the pocket pulls
    # away from the ball by at most hold_max (bounded at 3 points per frame; between them the
    # quadratic motion may dip a little further, but nowhere near the net's 2 g)
    hold = OcpSettings().hold_max_mps2
    pulls = []
    world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    gravity = np.array([0.0, 0.0, -9.81])
    for i in range(int(round(plan.release.t_s / 1e-3))):
        pin.forwardKinematics(model.pin_model, data_free, q[i], dq[i], ddq[i])
        pin.updateFramePlacements(model.pin_model, data_free)
        acc = pin.getFrameClassicalAcceleration(
            model.pin_model, data_free, model.ball_frame_id, world
        ).linear
        n = data_free.oMf[model.ball_frame_id].rotation @ np.asarray(model.arm.pocket_normal_local)
        pulls.append(float((acc - gravity) @ n))
    assert min(pulls) >= -1.15 * hold, f"the pocket pulls away at {min(pulls):.1f} m/s^2"
    # the ball at release: forward kinematics of the sample at the release time
    i_rel = int(round(plan.release.t_s / 1e-3))
    data = model.create_data()
    pin.forwardKinematics(model.pin_model, data, q[i_rel], dq[i_rel])
    pin.updateFramePlacements(model.pin_model, data)
    v = pin.getFrameVelocity(
        model.pin_model, data, model.ball_frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    ).linear
    target = request.target_velocity_mps()
    assert abs(np.linalg.norm(v) / request.speed_mps - 1) < 0.01
    assert _angle_deg(v, target) < 0.5
    # the pocket faces the throw (the ball leaves through the head's opening)
    normal = data.oMf[model.ball_frame_id].rotation @ np.asarray(model.arm.pocket_normal_local)
    assert _angle_deg(normal, target) < 0.5
    # frames: one per control period, within the AK80 ranges
    assert plan.frames is not None
    assert plan.frames.count == round(plan.duration_s / plan.frames.period_s) + 1
    assert np.all(np.abs(plan.frames.tau_ff_nm) <= model.max_tau_nm + 1e-9)


@pytest.mark.parametrize("index", range(6))
def test_unseen_intents_are_planned_within_every_limit(model, planner, index: int) -> None:
    request = _unseen_requests()[index]
    _check_plan(model, request, planner.solve(request))


@pytest.mark.parametrize(
    ("request_", "fragment"),
    [
        (PlanRequest(float("nan"), 10, 5), "azimuth_deg=nan"),
        (PlanRequest(0, 10, -2.0), "speed_mps=-2 m/s is outside [0, 100] m/s"),
        (PlanRequest(400, 10, 5), "azimuth_deg=400"),
        (PlanRequest(0, 95, 5), "elevation_deg=95"),
        (PlanRequest(0, 10, 150.0), "speed_mps=150 m/s is outside [0, 100] m/s"),
        (
            PlanRequest(0, 10, 5, start_q_rad=(0, 0, 0, 3.0)),
            "q_rad[3] (elbow) = 3.0000 rad is outside",
        ),
        (PlanRequest(0, 10, 5, start_q_rad=(0, 0, 0)), "start_q_rad has 3 values; expected 4"),
        (
            PlanRequest(0, 10, 5, start_dq_rad_s=(0, 0, float("inf"), 0)),
            "start_dq_rad_s[2]=inf is not finite",
        ),
        # 0 was read as "no deadline" (the 10 s default), NaN as none at all, -1 as "timeout"
        # a speed this small underflowed in the direction's norm: NaN bounds, an internal error
        (PlanRequest(0, 10, 1e-200), "speed_mps=1e-200 is below 0.1 m/s"),
        (PlanRequest(0, 10, 0.09), "speed_mps=0.09 is below 0.1 m/s"),
        (PlanRequest(0, 10, 5, timeout_ms=0.0), "timeout_ms=0 ms is outside (0, 60000] ms"),
        (PlanRequest(0, 10, 5, timeout_ms=float("nan")), "timeout_ms=nan is not finite"),
        (PlanRequest(0, 10, 5, timeout_ms=-1.0), "timeout_ms=-1 ms is outside (0, 60000] ms"),
        (PlanRequest(0, 10, 5, release_frames=0), "release_frames=0 frames is outside [1, 60]"),
        (PlanRequest(0, 10, 5, release_frames=61), "release_frames=61 frames is outside [1, 60]"),
        (PlanRequest(0, 10, 5, release_frames=True), "release_frames is True; expected an integer"),
        (PlanRequest(0, 10, 5, warm_start_ddq_rad_s2=((1.0, 2.0),)), "has shape [1, 2]"),
        (
            PlanRequest(0, 10, 5, warm_start_ddq_rad_s2=((0.0, float("nan"), 0.0, 0.0),)),
            "must be finite",
        ),
    ],
)
def test_bad_requests_are_invalid_with_a_message(
    planner, request_: PlanRequest, fragment: str
) -> None:
    plan = planner.solve(request_)
    assert plan.status is PlanStatus.INVALID
    assert fragment in plan.message
    assert plan.t_s.size == 0 and plan.frames is None


def test_the_planner_judges_within_the_request_schema(planner) -> None:
    """The schema's bounds are the wire's sanity bounds; the planner's own lie inside them. A speed
    above 50 m/s or an elevation beyond 80 deg passes the schema and is ``invalid`` here, with the
    planner's bound; within them a speed beyond reach is ``infeasible`` with the reachable speed."""
    absurd = planner.solve(PlanRequest(0.0, 20.0, 60.0))
    assert absurd.status is PlanStatus.INVALID
    assert "speed_mps=60.0 is absurd (above 50.0 m/s)" in absurd.message
    steep = planner.solve(PlanRequest(0.0, 85.0, 3.0))
    assert steep.status is PlanStatus.INVALID
    assert "elevation_deg=85.0 is outside [-80.0, 80.0] deg" in steep.message
    fast = planner.solve(PlanRequest(0.0, 20.0, 40.0))
    assert fast.status is PlanStatus.INFEASIBLE, fast.message
    assert fast.max_speed_mps is not None and fast.max_speed_mps < 40.0


def test_fatrop_and_ipopt_are_kept_for_a_bounded_number_of_discretisations(model) -> None:
    """A built fatrop/IPOPT pair holds ~480 MB: a service asked for many release frames
    without a short deadline grew without bound. Beyond ``max_nlp_discretisations`` the least
    recently used are released (rebuilt on their next use); their SQP stays."""
    planner = Planner(model, PlannerConfig(max_nlp_discretisations=2))
    discs = {n: planner._discretisation(n) for n in (30, 31, 32)}
    for disc in discs.values():
        disc._fast = disc._fallback = object()  # stand-ins for built solvers (building: ~6 s)
        planner._use_nlp(disc)
    assert [discs[n].has_nlp for n in (30, 31, 32)] == [False, True, True]
    planner._use_nlp(discs[31])  # used again: now 32 is the least recent
    planner._use_nlp(discs[30])
    discs[30]._fast = object()  # rebuilt on this use
    assert [discs[n].has_nlp for n in (30, 31, 32)] == [True, True, False]
    assert all(d.sqp is planner._discretisation(n).sqp for n, d in discs.items())
    with pytest.raises(ValueError, match="max_nlp_discretisations"):
        PlannerConfig(max_nlp_discretisations=0)


@pytest.mark.parametrize("agility", [0.0, 0.25])
def test_a_slow_agility_gets_a_plan_from_the_fast_path(model, planner, agility: float) -> None:
    """The warm-start table holds 24-frame throws: a longer horizon (agility below 0.5) had
    no warm start, so only fatrop and IPOPT could plan it, and under a deadline below their
    4-5.5 s they were skipped: ``failed``. The table's throw now waits at rest first."""
    request = PlanRequest(10.0, 20.0, 3.5, agility=agility, timeout_ms=1000.0)
    plan = planner.solve(request)
    assert plan.status is PlanStatus.OK, plan.message
    assert plan.solver == "sqp" and plan.frames is not None
    assert plan.frames.release_index == planner._n_throw(agility) > 24
    _check_plan(model, request, plan)


def test_beyond_the_envelope_is_infeasible_with_the_reachable_speed(planner) -> None:
    reachable = planner.max_speed_mps(0.0, 10.0)
    assert reachable is not None and 3.0 < reachable < 15.0
    plan = planner.solve(PlanRequest(0.0, 10.0, reachable * 1.3))
    assert plan.status is PlanStatus.INFEASIBLE
    assert plan.max_speed_mps == pytest.approx(reachable)
    assert f"{reachable:.2f}" in plan.message


def test_the_ocp_is_inspectable(model) -> None:
    settings = OcpSettings(n_throw=10, n_brake=8)
    ocp = build_ocp(model, settings)
    assert ocp.layout.size == 18 * 12 + 8
    assert ocp.nlp["g"].shape[0] == len(ocp.lbg) == len(ocp.ubg)
    assert sum(ocp.equality) > 0 and ocp.n_params == 17


@pytest.mark.slow
def test_another_arm_with_its_own_limits() -> None:
    ur5 = load_model(example_robot_urdf("ur5"), ball_frame="tool0", fingertip_frame="tool0")
    ready = (0.0, -2.0, 1.5, -1.0, -1.57, 0.0)
    planner = Planner(
        ur5,
        PlannerConfig(
            ready_pose_rad=ready, n_throw_by_agility=(30, 30), n_brake=30, use_fallback=False
        ),
    )
    request = PlanRequest(0.0, 20.0, 2.0)
    plan = planner.solve(request)
    assert plan.status is PlanStatus.OK, plan.message
    assert np.all(np.abs(plan.dq_rad_s) <= ur5.max_dq_rad_s + 1e-9)
    assert plan.release is not None
    loaded = ur5.loaded_model()
    models = {True: (loaded, loaded.createData()), False: (ur5.pin_model, ur5.create_data())}
    for i in range(0, plan.t_s.size, 7):
        pm, data = models[bool(plan.t_s[i] < plan.release.t_s)]
        tau = pin.rnea(pm, data, plan.q_rad[i], plan.dq_rad_s[i], plan.ddq_rad_s2[i])
        assert np.all(np.abs(tau) <= ur5.max_tau_nm + 1e-9)
    v = plan.release.ball_velocity_mps
    assert (
        abs(np.linalg.norm(v) / 2.0 - 1) < 0.01
        and _angle_deg(v, request.target_velocity_mps()) < 0.5
    )


#: Two detection states of synthetic operators (`synthetic_trials(8, 31)`, logged from
#: `run_experiment`): the shoulder pitch already fast (late in the throw), and still slow with the
#: arm cocked back (early) -- that one has no throw in 16 frames, the horizon before 20.
LATE_START = PlanRequest(
    37.544, -34.919, 4.527, (2.4759, -0.0315, 1.097, 1.5831), (-5.4651, -0.2967, -5.2413, -4.6131)
)
EARLY_START = PlanRequest(
    -1.9, -35.656, 5.782, (3.0215, 0.3092, -0.0136, 1.8477), (-1.2325, -0.5215, 0.11, -4.311)
)


@pytest.mark.parametrize("request_", [EARLY_START, LATE_START], ids=["early", "late"])
def test_a_mid_throw_start_gets_the_shorter_horizon_within_every_limit(
    model, planner, request_
) -> None:
    request = request_
    plan = planner.solve(request)
    _check_plan(model, request, plan)
    assert plan.release is not None
    x0 = np.concatenate([request.start_q_rad, request.start_dq_rad_s])
    far = planner._far_horizon(request, x0, request.target_velocity_mps(), 20)
    n = planner.config.n_throw_moving if far is None else far
    assert plan.release.t_s == pytest.approx(n * planner.config.settings.period_s)
    assert plan.solver == "sqp" and plan.status is PlanStatus.OK, plan.message
    # a start at rest keeps the agility's horizon (the faithful one's is longer)
    rest = planner.solve(PlanRequest(5.0, -5.0, 5.0, agility=0.0))
    assert rest.release is not None and rest.release.t_s > plan.release.t_s
    # the mid-throw table's own horizon plans them too
    twenty = Planner(model, dataclasses.replace(planner.config, n_throw_moving_far=None))
    short = twenty.solve(request)
    _check_plan(model, request, short)
    assert short.release is not None and short.solver == "sqp", short.message
    n = planner.config.n_throw_moving
    assert short.release.t_s == pytest.approx(n * planner.config.settings.period_s)


def test_an_early_mid_throw_start_has_no_throw_in_16_frames(model, planner) -> None:
    """Why ``n_throw_moving`` is 20: from the cocked-back start the fast path finds no throw in
    16 frames (the pocket-hold rows stay broken; fatrop and IPOPT found none either), in 20 it
    has one."""
    only = dataclasses.replace(
        planner.config, n_throw_moving_far=None, use_fallback=False, use_fatrop=False
    )
    sixteen = Planner(model, dataclasses.replace(only, n_throw_moving=16))
    request = dataclasses.replace(EARLY_START, timeout_ms=2000.0)
    assert not sixteen.solve(request).status.is_usable
    assert Planner(model, only).solve(request).status is PlanStatus.OK


@pytest.mark.slow  # ~25 s: its last request lets fatrop and IPOPT run to the end
def test_a_short_deadline_skips_the_solvers_that_cannot_stop_early(planner) -> None:
    # a start no throw can come from in time: the arm spinning the wrong way near its limits
    # (a 320 ms release, PlannerConfig.n_throw_moving_later, plans it in 8 iterations: off here)
    planner = Planner(planner.model, dataclasses.replace(planner.config, n_throw_moving_later=()))
    request = PlanRequest(
        0.0,
        -30.0,
        4.5,
        (0.45, 2.7, 1.6, 0.1),
        (-5.6, 3.3, 21.0, 4.4),
        timeout_ms=10.0,
    )
    plan = planner.solve(request)
    assert plan.status in (PlanStatus.FAILED, PlanStatus.TIMEOUT)
    n = planner._horizon(request.agility, np.array(request.start_dq_rad_s))
    # fatrop and IPOPT never ran: skipped, or the deadline came first
    for slow in ("fatrop", "ipopt"):
        for ran in ("ok", "failed"):
            assert f"{slow} n_throw={n}: {ran}" not in plan.message, plan.message
    assert plan.t_s.size == 0 and plan.frames is None
    # nor with 1 s: started, fatrop ran 1.7-3.9 s on such starts (min_budget_ms); the fast
    # path's two horizons fail first, in up to 10 iterations each
    mid = planner.solve(dataclasses.replace(request, timeout_ms=1000.0))
    assert f"fatrop n_throw={n}: skipped" in mid.message, mid.message
    # with time to spare a slow solver does run (and the request is judged on its merits):
    # 4.5 s is fatrop's budget (4 s) and not IPOPT's (5.5 s)
    slow = planner.solve(dataclasses.replace(request, timeout_ms=4_500.0))
    assert f"fatrop n_throw={n}: skipped" not in slow.message, slow.message
    assert f"fatrop n_throw={n}: " in slow.message, slow.message  # it ran
    for ran in ("ok", "failed"):  # IPOPT did not: skipped, or the deadline came first
        assert f"ipopt n_throw={n}: {ran}" not in slow.message, slow.message


def test_an_early_mid_throw_start_frees_the_first_frames(model, planner) -> None:
    """A detection-like start near the mid-throw table's (shoulder pitch cocked back at 2.85 rad
    and turning at -3 rad/s, the elbow extending at -4.1 rad/s) in 16 frames: the warm start
    breaks the first frames' torque and pocket-hold rows, and the linearised rows have no step
    that repairs them all at once. With a knot on each of the first frames
    (``SqpOptions.start_knot_frames``) or partial recovery of the violated rows
    (``recover_shares``) the fast path converges, also at 0.98 and 1.02 times the speed;
    with neither the line search fails (violation 0.28).

    On 60 such starts (four detection states, positions +-0.08 rad, velocities +-20 %) without a
    deadline the two options converged 36 of 60 in 16 frames against 25 without, 41 against 41
    in 18, 54 against 53 in the default 20, and none converged only without them."""
    request = PlanRequest(
        -20.9143,
        -34.2299,
        5.2976,
        (2.8537, 0.2231, 0.3517, 1.7483),
        (-2.9856, -0.2111, -2.2602, -4.1156),
        timeout_ms=1000.0,
    )
    from throwopt.planner.sqp import SqpOptions

    sixteen = dataclasses.replace(
        planner.config,
        n_throw_moving=16,
        n_throw_moving_far=None,
        use_fatrop=False,
        use_fallback=False,
    )
    for factor in (1.0, 0.98, 1.02):
        varied = dataclasses.replace(request, speed_mps=factor * request.speed_mps)
        plan = Planner(model, sixteen).solve(varied)
        _check_plan(model, varied, plan)
        assert plan.solver == "sqp" and plan.status is PlanStatus.OK, plan.message
    plain = Planner(
        model,
        dataclasses.replace(
            sixteen,
            sqp=dataclasses.replace(SqpOptions(), start_knot_frames=0, recover_shares=()),
        ),
    )
    assert not plain.solve(request).status.is_usable


def _stall(kind: str, seconds: float) -> None:
    """Lose ``seconds`` [s] as another process would make the solver lose them: descheduled
    (``"sleep"``) or running slower (``"burn"``, CPU spent outside the solver's own work)."""
    if kind == "sleep":
        time.sleep(seconds)
        return
    end = time.thread_time() + seconds
    while time.thread_time() < end:
        pass


@pytest.mark.parametrize(
    ("clock", "stall", "counts"),
    [
        ("wall", "sleep", True),
        ("thread", "sleep", False),
        ("thread", "burn", True),
        ("work", "burn", False),
    ],
)
def test_the_budget_clock_decides_what_a_stall_costs(
    model, planner, monkeypatch, clock: str, stall: str, counts: bool
) -> None:
    """``budget_clock``: an 80 ms stall inside the SQP (descheduled, or slowed by CPU spent
    elsewhere) times a 45 ms solve out on a clock that counts it (the request needs about 5 ms:
    the budget leaves room for a slow machine, and for this VM's own stalls, which its guest
    books as the running thread's CPU time: with 25 ms one full run of the suite failed the
    "thread" case, the test alone passing); ``"thread"`` (the solver's CPU time) ignores a
    descheduled thread, ``"work"`` (the SQP's own work, priced) ignores both: with it the same
    requests get the same plans on every machine. Every clock is still a budget: 0.2 ms is not
    enough for any plan. ``Plan.solve_time_ms`` is wall time."""
    from throwopt.planner.sqp import CondensedThrow

    fast_only = dataclasses.replace(
        planner.config, use_fatrop=False, use_fallback=False, budget_clock=clock
    )
    solver = Planner(model, fast_only)
    request = dataclasses.replace(LATE_START, timeout_ms=45.0)
    assert solver.solve(dataclasses.replace(request, timeout_ms=2000.0)).status.is_usable
    evaluate = CondensedThrow.evaluate
    stalls: list[int] = []

    def stalled(self, *args, **kwargs):
        if not stalls:
            stalls.append(1)
            _stall(stall, 0.080)
        return evaluate(self, *args, **kwargs)

    monkeypatch.setattr(CondensedThrow, "evaluate", stalled)
    # the collector's pauses are the solving thread's CPU time too: after most of the suite a
    # full collection took tens of ms inside this solve and the "thread" case timed out (it
    # passed alone); the stall, not the collector, is what this test is about
    gc.collect()
    gc.disable()
    try:
        plan = solver.solve(request)
    finally:
        gc.enable()
    assert stalls and plan.solve_time_ms > 80.0
    if counts:
        # stalled in the SQP (its deadline) or before it (the mid-throw start's choice of
        # horizon evaluates a warm start first): no time left either way
        assert plan.status is PlanStatus.TIMEOUT or "deadline" in plan.message, plan.message
        assert not plan.status.is_usable, plan.message
    else:
        assert plan.status is PlanStatus.OK, plan.message
        _check_plan(model, request, plan)
    monkeypatch.setattr(CondensedThrow, "evaluate", evaluate)
    short = solver.solve(dataclasses.replace(request, timeout_ms=0.2))
    assert not short.status.is_usable, short.message


def test_the_work_clock_gives_the_same_plan_every_time(model, planner) -> None:
    """Two planners with ``budget_clock="work"``: on a budget that cuts the SQP short (2 ms of
    work for the early start) both stop at the same iterate, on one that lets it finish (6 ms)
    both give the same trajectory, whatever else the machine was doing."""
    work = dataclasses.replace(
        planner.config, use_fatrop=False, use_fallback=False, budget_clock="work"
    )
    cut, enough = (
        [Planner(model, work).solve(dataclasses.replace(EARLY_START, timeout_ms=ms)) for _ in "ab"]
        for ms in (2.0, 6.0)
    )
    assert "deadline, violation" in cut[0].message and cut[0].message == cut[1].message
    assert enough[0].status is PlanStatus.OK and enough[1].status is PlanStatus.OK
    np.testing.assert_array_equal(enough[0].q_rad, enough[1].q_rad)
    with pytest.raises(ValueError, match="budget_clock"):
        PlannerConfig(budget_clock="cpu")


@pytest.mark.parametrize("request_", [EARLY_START, LATE_START], ids=["early", "late"])
@pytest.mark.parametrize(("frame", "factor"), [(4, 1.04), (8, 0.95)])
def test_a_replan_continues_the_plan_to_another_speed_within_every_limit(
    model, planner, request_, frame: int, factor: float
) -> None:
    """A re-plan (``Plan.continuation``): from the running plan's own state at a later frame,
    the release at the same instant, another speed; checked like any plan."""
    first = planner.solve(request_)
    assert first.release is not None and first.frames is not None
    request = first.continuation(frame, speed_mps=factor * request_.speed_mps, timeout_ms=50.0)
    plan = planner.solve(request)
    assert plan.status is PlanStatus.OK and plan.solver == "sqp", plan.message
    _check_plan(model, request, plan)
    h = first.frames.period_s
    assert plan.release is not None and plan.frames is not None
    assert plan.frames.release_index == first.frames.release_index - frame
    assert frame * h + plan.release.t_s == pytest.approx(first.release.t_s, abs=1e-9)
    # it starts exactly where the running plan is at that frame's start
    i = round(frame * h / 1e-3)
    np.testing.assert_array_equal(plan.q_rad[0], first.q_rad[i])
    np.testing.assert_array_equal(plan.dq_rad_s[0], first.dq_rad_s[i])
    # and the switch is a step like any other between the running plan's frames
    step = np.abs(plan.frames.q_rad[0] - first.frames.q_rad[frame - 1])
    assert np.all(step <= model.max_dq_rad_s * h), step
    # the warm start is the running plan's own tail
    tail = np.array(request.warm_start_ddq_rad_s2)
    assert tail.shape == (first.frames.count - 1 - frame, model.nq)
    np.testing.assert_array_equal(tail[0], first.ddq_rad_s2[i])


def test_a_replan_at_the_same_speed_is_the_running_plan_again(model, planner) -> None:
    """Started from the running plan's own tail, the solver has little left to do: a
    continuation at the plan's own speed comes back in a few iterations, close to the plan and
    no worse than its tail. The cost is a sum over frames, so the tail of an optimum is the
    optimum of the continuation; the running plan is not quite one (the fast path stops after
    two iterations that trade cost against feasibility), and the re-plan spends its own two on
    the same remaining problem: lower cost, a slightly different path."""
    first = planner.solve(LATE_START)
    assert first.frames is not None and first.release is not None
    frame = 5
    plan = planner.solve(first.continuation(frame, timeout_ms=50.0))
    assert plan.status is PlanStatus.OK and plan.iterations <= 3, plan.message
    assert plan.release is not None
    # measured on both detection states and frames 3-8: the releases within 0.034 rad, the
    # paths within 0.042 rad (late start; the early one 0.002 rad), the same with
    # feasibility_tol 1e-5; on the model without armature 0.013 and 0.050 rad
    np.testing.assert_allclose(plan.release.q_rad, first.release.q_rad, atol=0.04)
    i = round(frame * first.frames.period_s / 1e-3)
    deviation = np.abs(plan.q_rad - first.q_rad[i : i + plan.q_rad.shape[0]])
    assert deviation.max() < 0.05, deviation.max()
    # the cost of both from the frame on, from the samples: the effort at every frame's middle,
    # the velocities at the nodes after the (fixed) start; measured 1.2-1.6 % lower
    weights, h = OcpSettings().weights, first.frames.period_s
    steps = round(h / 1e-3)

    def tail_cost(p: Plan, start: int) -> float:
        n, release = round(p.duration_s / h), round(p.release.t_s / h)
        mids = p.tau_nm[[steps * k + steps // 2 for k in range(start, n)]]
        effort = weights.effort * h * float(np.sum((mids / model.max_tau_nm) ** 2))
        nodes = np.arange(start + 1, n)
        w = np.where(nodes < release, weights.throw_velocity, weights.brake_velocity)
        speed = np.sum((p.dq_rad_s[steps * nodes] / model.max_dq_rad_s) ** 2, axis=1)
        return effort + h * float(w @ speed)

    assert tail_cost(plan, 0) <= tail_cost(first, frame) * (1 + 1e-3)


def test_only_a_usable_plan_before_its_release_can_be_continued(planner) -> None:
    first = planner.solve(LATE_START)
    assert first.frames is not None
    with pytest.raises(ValueError, match="before the release"):
        first.continuation(first.frames.release_index)
    with pytest.raises(ValueError, match="before the release"):
        first.continuation(-1)
    failed = planner.solve(PlanRequest(0, 10, -1.0))
    with pytest.raises(ValueError, match="invalid plan cannot be continued"):
        failed.continuation(0)


def test_a_warm_start_that_does_not_fit_is_not_used(planner) -> None:
    first = planner.solve(LATE_START)
    request = dataclasses.replace(
        first.continuation(6, timeout_ms=50.0),
        warm_start_ddq_rad_s2=((0.0, 0.0, 0.0, 0.0),) * 3,
    )
    plan = planner.solve(request)
    assert plan.status.is_usable, plan.message
