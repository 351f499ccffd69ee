"""The fast path: the condensed problem's maths against Pinocchio and finite differences, and its
SQP against the full-space solver (IPOPT) on intents it has not seen."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pinocchio as pin
import pytest

from throwopt.planner import PlanRequest
from throwopt.planner.condensed import hat_basis, point_function
from throwopt.planner.denseqp import DenseQp, load_direct_qp
from throwopt.planner.factory import default_planner
from throwopt.planner.ocp import OcpSettings
from throwopt.planner.sqp import CondensedThrow, _padded_rows
from throwopt.robot.config import GRAVITY_MPS2

SEED = 4242


def sqp_start(planner, request: PlanRequest) -> tuple[object, np.ndarray, np.ndarray, np.ndarray]:
    """What the planner's fast path starts ``request`` from: its discretisation (the
    preferred horizon), start state, warm start from the tables and release velocity."""
    nq = planner.model.nq
    q0 = planner.config.ready_pose_rad if request.start_q_rad is None else request.start_q_rad
    dq0 = np.zeros(nq) if request.start_dq_rad_s is None else request.start_dq_rad_s
    x0 = np.concatenate([q0, dq0])
    disc = planner._discretisation(planner._horizon(request.agility, x0[nq:]))
    a = planner._warm_start("sqp", disc, request, x0)
    assert a is not None
    return disc, x0, a, request.target_velocity_mps()


def test_point_function_matches_pinocchio(model) -> None:
    f = point_function(model)
    loaded = model.loaded_model()
    d_loaded, d_free = loaded.createData(), model.create_data()
    rng = np.random.default_rng(SEED)
    nq = model.nq
    for _ in range(20):
        q = rng.uniform(model.min_q_rad, model.max_q_rad)
        dq, ddq = rng.normal(scale=5.0, size=nq), rng.normal(scale=200.0, size=nq)
        y, jac = (np.array(v) for v in f(np.concatenate([q, dq, ddq])))
        y = y.ravel()
        np.testing.assert_allclose(y[:nq], pin.rnea(loaded, d_loaded, q, dq, ddq), atol=1e-9)
        np.testing.assert_allclose(
            y[nq : 2 * nq], pin.rnea(model.pin_model, d_free, q, dq, ddq), atol=1e-9
        )
        pin.forwardKinematics(model.pin_model, d_free, q, dq, ddq)
        pin.updateFramePlacements(model.pin_model, d_free)
        frame = model.ball_frame_id
        world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        v = pin.getFrameVelocity(model.pin_model, d_free, frame, world).linear
        acc = pin.getFrameClassicalAcceleration(model.pin_model, d_free, frame, world).linear
        normal = d_free.oMf[frame].rotation @ np.asarray(model.arm.pocket_normal_local)
        np.testing.assert_allclose(y[2 * nq : 2 * nq + 3], v, atol=1e-9)
        np.testing.assert_allclose(y[2 * nq + 3 : 2 * nq + 6], normal, atol=1e-12)
        np.testing.assert_allclose(y[2 * nq + 6 :], acc, atol=1e-8)
        # the Jacobian against central differences
        z = np.concatenate([q, dq, ddq])
        eps = 1e-6
        for j in rng.choice(3 * nq, 4, replace=False):
            zp, zm = z.copy(), z.copy()
            zp[j] += eps
            zm[j] -= eps
            fd = (np.array(f(zp)[0]) - np.array(f(zm)[0])).ravel() / (2 * eps)
            np.testing.assert_allclose(jac[:, j], fd, rtol=1e-6, atol=1e-5)


def test_hat_basis_spans_each_phase_separately() -> None:
    B = hat_basis(20, 8, 3, 5)
    np.testing.assert_allclose(B.sum(axis=1), 1.0)  # a partition of unity on every frame
    throw, brake = B[:, B[:8].any(axis=0)], B[:, B[8:].any(axis=0)]
    assert throw.shape[1] + brake.shape[1] == B.shape[1], "no hat crosses the release"
    assert np.all(B >= 0.0) and np.all(B <= 1.0)
    # piecewise linear: the second difference vanishes away from the knots of each column
    assert np.linalg.matrix_rank(B) == B.shape[1]


def test_hat_basis_can_free_the_first_frames() -> None:
    plain = hat_basis(20, 8, 3, 5)
    free = hat_basis(20, 8, 3, 5, start_knot_frames=2)
    np.testing.assert_allclose(free.sum(axis=1), 1.0)
    assert free.shape[1] == plain.shape[1] + 1
    # frames 0..2 lie on one linear piece of the plain basis, so only 2 of their 3
    # accelerations are free; with a knot on frames 0 and 1 all 3 are
    assert np.linalg.matrix_rank(plain[:3]) == 2
    assert np.linalg.matrix_rank(free[:3]) == 3
    # after the first frames the knots keep their spacing, and the brake family is unchanged
    np.testing.assert_array_equal(free[8:, -3:], plain[8:, -3:])


def test_condensed_jacobians_match_finite_differences(model) -> None:
    settings = dataclasses.replace(OcpSettings(), n_throw=10, n_brake=8)
    problem = CondensedThrow(model, settings)
    rng = np.random.default_rng(SEED + 1)
    a = rng.normal(scale=30.0, size=(problem.N, model.nq))
    x0 = np.concatenate([[2.0, 0.1, -0.1, 2.3], rng.normal(size=model.nq)])
    v_target = np.array([5.0, 1.0, 2.0])
    ev = problem.evaluate(a, x0, v_target)
    nb = problem.basis.shape[1]
    eps = 1e-4
    for col in rng.choice(problem.n_unknowns, 8, replace=False):
        theta = np.zeros(problem.n_unknowns)
        theta[col] = 1.0
        da = problem.basis @ theta.reshape(nb, model.nq)
        plus = problem.evaluate(a + eps * da, x0, v_target, jacobians=False)
        minus = problem.evaluate(a - eps * da, x0, v_target, jacobians=False)
        np.testing.assert_allclose(
            ev["C"][:, col], (plus["c"] - minus["c"]) / (2 * eps), rtol=1e-5, atol=1e-7
        )
        np.testing.assert_allclose(
            ev["Jr"][:, col], (plus["r"] - minus["r"]) / (2 * eps), rtol=1e-5, atol=1e-7
        )
    # the release rows mean what they say: ball velocity minus the target, from the roll-out
    R = problem.R
    X = ev["X"]
    _, v_ball, _ = model.ball_state(X[R, : model.nq], X[R, model.nq :])
    assert problem.hold_points.tolist() == list(range(3 * R - 1)), "every carried point"
    rows = 3 * problem.N * model.nq + len(problem.hold_points) + 1
    np.testing.assert_allclose(ev["c"][rows : rows + 3], v_ball - v_target, atol=1e-9)
    # and the hold row at the start is the pocket's pull in g
    q, dq = X[0, : model.nq], X[0, model.nq :]
    data = model.create_data()
    pin.forwardKinematics(model.pin_model, data, q, dq, a[0])
    pin.updateFramePlacements(model.pin_model, data)
    world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    acc = pin.getFrameClassicalAcceleration(model.pin_model, data, model.ball_frame_id, world)
    n = data.oMf[model.ball_frame_id].rotation @ np.asarray(model.arm.pocket_normal_local)
    hold = (acc.linear - np.array([0, 0, -GRAVITY_MPS2])) @ n / GRAVITY_MPS2
    assert ev["c"][3 * problem.N * model.nq] == pytest.approx(hold, abs=1e-9)
    # ... and the third is the pull at the end of the first frame (the roll-out's next node,
    # still with the first frame's acceleration)
    q, dq = X[1, : model.nq], X[1, model.nq :]
    pin.forwardKinematics(model.pin_model, data, q, dq, a[0])
    pin.updateFramePlacements(model.pin_model, data)
    acc = pin.getFrameClassicalAcceleration(model.pin_model, data, model.ball_frame_id, world)
    n = data.oMf[model.ball_frame_id].rotation @ np.asarray(model.arm.pocket_normal_local)
    hold_end = (acc.linear - np.array([0, 0, -GRAVITY_MPS2])) @ n / GRAVITY_MPS2
    assert ev["c"][3 * problem.N * model.nq + 2] == pytest.approx(hold_end, abs=1e-9)


def _unseen(seed: int) -> list[PlanRequest]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(3):
        az, el = float(rng.uniform(-40, 40)), float(rng.uniform(0, 28))
        speed = float(rng.uniform(4.0, 6.0))
        if i == 2:
            q = (2.0 + rng.uniform(-0.08, 0.08), rng.uniform(-0.08, 0.08), 0.05, 2.35)
            out.append(PlanRequest(az, el, speed, q, tuple(rng.uniform(-0.8, 0.8, 4))))
        else:
            out.append(PlanRequest(az, el, speed))
    return out


def _cost(planner, request: PlanRequest, plan) -> float:
    disc = planner._discretisation(planner._n_throw(request.agility))
    steps = int(round(disc.settings.period_s / 1e-3))
    a = plan.ddq_rad_s2[: disc.sqp.N * steps : steps]
    x0 = np.concatenate([plan.q_rad[0], plan.dq_rad_s[0]])
    ev = disc.sqp.evaluate(a, x0, request.target_velocity_mps(), jacobians=False)
    # every row within the fast path's tolerance (its own scale: 1e-3 is 1 mm/s of release
    # velocity, 0.1 % of a torque limit)
    assert disc.sqp.violation(ev) <= disc.sqp.options.feasibility_tol
    return ev["cost"]


@pytest.mark.parametrize("index", range(3))
@pytest.mark.slow
def test_fast_path_is_near_the_full_space_optimum(model, planner, index: int) -> None:
    request = _unseen(SEED + 2)[index]
    fast = planner.solve(request)
    assert fast.solver == "sqp", fast.message
    reference = default_planner(model, use_sqp=False, use_fatrop=False).solve(request)
    assert reference.solver == "ipopt" and reference.status.is_usable, reference.message
    c_fast, c_ref = _cost(planner, request, fast), _cost(planner, request, reference)
    # the reduced space and the stop on a small predicted gain cost at most a few per cent
    assert c_ref * 0.98 <= c_fast <= c_ref * 1.05, (c_fast, c_ref)
    target = request.target_velocity_mps()
    for plan in (fast, reference):
        assert plan.release is not None
        np.testing.assert_allclose(
            plan.release.ball_velocity_mps, target, atol=planner.config.sqp.feasibility_tol
        )


def test_a_passed_deadline_stops_the_sqp(model, planner) -> None:
    disc = planner._discretisation(planner._n_throw(0.5))
    request = _unseen(SEED + 3)[0]
    x0 = np.concatenate([np.asarray(planner.config.ready_pose_rad), np.zeros(model.nq)])
    a = planner._warm_start("sqp", disc, request, x0)
    assert a is not None
    result = disc.sqp.solve(a, x0, request.target_velocity_mps(), deadline_s=time.perf_counter())
    assert not result.success and result.message == "deadline"


def test_stopping_short_within_acceptable_tol_counts_as_converged(model, planner) -> None:
    """Iterations stopped before ``feasibility_tol`` (here never reachable) return a plan whose
    violation is within ``acceptable_tol``, ending exactly at rest; with ``acceptable_tol=0``
    the same run fails."""
    disc = planner._discretisation(planner._n_throw(0.5))
    request = _unseen(SEED + 3)[0]
    x0 = np.concatenate([np.asarray(planner.config.ready_pose_rad), np.zeros(model.nq)])
    a = planner._warm_start("sqp", disc, request, x0)
    target = request.target_velocity_mps()
    runs = {}
    for tol in (0.0, 1e-3):
        options = dataclasses.replace(disc.sqp.options, feasibility_tol=-1.0, acceptable_tol=tol)
        problem = CondensedThrow(model, disc.settings, planner._point, options)
        runs[tol] = problem.solve(a, x0, target)
    assert not runs[0.0].success
    loose = runs[1e-3]
    assert loose.success and "acceptable_tol" in loose.message, loose.message
    assert loose.violation <= 1e-3
    np.testing.assert_allclose(loose.states[-1, model.nq :], 0.0, atol=1e-9)
    ev = disc.sqp.evaluate(loose.accelerations, x0, target, jacobians=False)
    assert disc.sqp.violation(ev) <= 1e-3


def test_a_qp_stopped_short_is_no_answer() -> None:
    """The SQP's dense QP: a QP with many active rows is solved (the same point as CasADi's own
    qrqp, an independent solver); stopped at an iteration limit, DAQP leaves ``x = 0``, which here
    keeps every row and passed the feasibility check alone as a "solution" (with ``lam_a``
    unset): it must be no answer."""
    import casadi as ca

    from throwopt.planner.denseqp import DenseQp

    rng = np.random.default_rng(3)
    n, rows = 12, 64
    C = rng.normal(size=(rows, n))
    H = np.eye(n)
    g = -40.0 * rng.normal(size=n)  # the unconstrained optimum lies far outside the rows
    lo, hi = np.full(rows, -1.0), np.full(rows, 1.0)
    solved = DenseQp(n, rows).solve(H, g, C, lo, hi)
    assert solved is not None
    reference = ca.conic(
        "reference",
        "qrqp",
        {"h": ca.DM(H).sparsity(), "a": ca.DM(C).sparsity()},
        {"print_iter": False, "print_header": False},
    )
    x_ref = np.array(reference(h=H, g=g, a=C, lba=lo, uba=hi)["x"]).reshape(-1)
    active = int(np.sum(np.isclose(np.abs(C @ x_ref), 1.0, atol=1e-6)))
    assert active >= 4  # a QP that needs several active-set changes
    np.testing.assert_allclose(solved[0], x_ref, atol=1e-6)
    stopped = DenseQp(n, rows, iter_limit=2)
    assert stopped.solve(H, g, C, lo, hi) is None
    assert np.all(stopped._out["x"] == 0.0)  # what the old check alone let through


@pytest.mark.skipif(load_direct_qp() is None, reason="no C compiler or DAQP headers")
def test_the_direct_qp_gives_the_conic_paths_solves(model, planner) -> None:
    """From the same warm starts, the SQP with DAQP called directly (on the least-distance form)
    and through CasADi's ``conic`` at padded sizes (the reference): the same iterations and
    accelerations to 1e-9; and every QP the direct run solved, solved by both, agrees to 1e-9."""
    from throwopt.benchmarks.plan_requests import random_requests

    recorded: list[tuple[np.ndarray, ...]] = []
    for request in random_requests(6, SEED + 5, planner.max_speed_mps):
        disc, x0, a, target = sqp_start(planner, request)
        results = []
        for direct in (True, False):
            options = dataclasses.replace(disc.sqp.options, direct_qp=direct)
            problem = CondensedThrow(
                model, disc.settings, planner._point, options, planner._point_value
            )
            assert (problem._direct_qp is not None) == direct
            if direct:
                solve_qp = problem._solve_qp

                def record(H, g, C, lba, uba, rows, solve_qp=solve_qp):
                    recorded.append(tuple(np.array(v, dtype=float) for v in (H, g, C, lba, uba)))
                    return solve_qp(H, g, C, lba, uba, rows)

                problem._solve_qp = record  # type: ignore[method-assign]
            results.append(problem.solve(a, x0, target))
        fast, reference = results
        assert fast.success and reference.success, (fast.message, reference.message)
        assert fast.iterations == reference.iterations
        top = float(np.max(np.abs(reference.accelerations)))
        np.testing.assert_allclose(
            fast.accelerations, reference.accelerations, rtol=0.0, atol=1e-9 * top
        )
    assert len(recorded) >= 6
    n = recorded[0][0].shape[0]
    direct_qp = planner._discretisation(20).sqp._direct_qp
    assert direct_qp is not None
    conic: dict[tuple[int, int], DenseQp] = {}
    solved = 0
    for H, g, C, lo, hi in recorded:
        n = H.shape[0]
        key = (n, _padded_rows(C.shape[0]))
        want = conic.setdefault(key, DenseQp(*key)).solve(H, g, C, lo, hi)
        got = (direct_qp if n == direct_qp.n else _direct(n)).solve(H, g, C, lo, hi)
        assert (got is None) == (want is None)
        if got is None or want is None:
            continue
        solved += 1
        np.testing.assert_allclose(
            got[0], want[0], rtol=0.0, atol=1e-9 * (1.0 + float(np.max(np.abs(want[0]))))
        )
        assert got[1] == pytest.approx(want[1], rel=1e-9, abs=1e-12)
    assert solved >= len(recorded) // 2, f"{solved} of {len(recorded)} QPs solved"


def _direct(n: int):
    from throwopt.planner.denseqp import DirectQp

    return DirectQp(load_direct_qp(), n)
