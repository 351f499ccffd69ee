"""The fast path's shortcuts against the long way round: an evaluation without the point
Jacobians against the full one, the samples' compiled states and torques against the numpy code,
the chord steps against plain SQP iterations, kept Jacobian arrays and warm-started QPs against
fresh arrays and cold QPs, and the envelope's bilinear lookup against SciPy's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator
from test_sqp import sqp_start

from throwopt.benchmarks.plan_requests import random_requests
from throwopt.planner.kernel import load_problem_kernel
from throwopt.planner.ocp import OcpSettings
from throwopt.planner.reach import envelope_from_table
from throwopt.planner.result import PlanStatus
from throwopt.planner.samples import PlanSampler
from throwopt.planner.sqp import CondensedThrow

SEED = 5151

needs_kernel = pytest.mark.skipif(
    load_problem_kernel() is None, reason="no C compiler: numpy path only"
)


@needs_kernel
def test_an_evaluation_without_jacobians_is_the_full_one(model) -> None:
    settings = dataclasses.replace(OcpSettings(), n_throw=9, n_brake=7)
    problem = CondensedThrow(model, settings)
    assert problem._kernel is not None and problem._kernel.has_value
    rng = np.random.default_rng(SEED)
    for _ in range(3):
        a = rng.normal(scale=40.0, size=(problem.N, model.nq))
        x0 = np.concatenate([rng.uniform(model.min_q_rad, model.max_q_rad), rng.normal(size=4)])
        v_target = rng.normal(size=3) * 4.0
        full = problem.evaluate(a, x0, v_target)
        value = problem.evaluate(a, x0, v_target, jacobians=False)
        assert value["_point"][0] is None, "the point Jacobians were computed anyway"
        for key in ("X", "c", "r"):
            scale = float(np.max(np.abs(full[key])))
            np.testing.assert_allclose(value[key], full[key], rtol=0.0, atol=1e-13 * scale)
        # and its Jacobians, added later, are those of the full evaluation
        problem.add_jacobians(value)
        for key in ("C", "Jr"):
            np.testing.assert_array_equal(value[key], full[key], err_msg=key)


def _trajectories(planner, count: int):
    for request in random_requests(count, SEED, planner.max_speed_mps):
        plan = planner.solve(request)
        assert plan.status is PlanStatus.OK and plan.frames is not None, plan.message
        disc = planner._discretisation(plan.frames.release_index)
        yield request, disc, disc.last


@needs_kernel
def test_the_compiled_samples_are_the_numpy_ones(model, planner) -> None:
    fast = planner._sampler
    assert fast._kernel is not None
    reference = PlanSampler(
        model, planner._rnea2, planner.config.kp_nm_rad, planner.config.kd_nm_s_rad
    )
    base = {"joint_names": model.joint_names, "urdf": "u", "ball_frame": "b"}
    for request, disc, (X, A) in _trajectories(planner, 4):
        # as planned, and with accelerations that break the torque limits
        for scale in (1.0, 3.0):
            A_s = A * scale
            X_s = disc.sqp.rollout(A_s, X[0])
            args = (disc.settings, X_s, A_s, 0.0, base | {"request": request}, 1, "sqp")
            got, got_problem = fast.plan(*args, PlanStatus.OK, None)
            want, want_problem = reference.plan(*args, PlanStatus.OK, None)
            assert got_problem == want_problem
            assert (want_problem is None) == (scale == 1.0), want_problem
            for name in ("t_s", "q_rad", "dq_rad_s", "ddq_rad_s2", "tau_nm"):
                top = float(np.max(np.abs(getattr(want, name))))
                np.testing.assert_allclose(
                    getattr(got, name), getattr(want, name), rtol=0.0, atol=1e-12 * top
                )
            assert got.frames is not None and want.frames is not None
            for name in ("q_rad", "dq_rad_s", "tau_ff_nm"):
                top = float(np.max(np.abs(getattr(want.frames, name))))
                np.testing.assert_allclose(
                    getattr(got.frames, name),
                    getattr(want.frames, name),
                    rtol=0.0,
                    atol=1e-12 * top,
                )


@needs_kernel
def test_the_compiled_limit_check_is_the_numpy_one(model, planner) -> None:
    """The sample check in C against ``limit_problem``'s numpy test: samples inside, each limit
    of each joint met exactly at its slack (inside) and broken by one ulp beyond it, a NaN and
    an infinite sample."""
    sampler = planner._sampler
    kernel = sampler._kernel
    assert kernel is not None
    tol = 1e-6
    rng = np.random.default_rng(SEED + 3)
    n, nq = 40, model.nq
    lo, hi, dq_max, tau_max = sampler._limits
    inside = (
        rng.uniform(lo, hi, (n, nq)),
        rng.uniform(-dq_max, dq_max, (n, nq)),
        rng.uniform(-tau_max, tau_max, (n, nq)),
    )
    t_s = np.arange(n) * 1e-3
    # (which array: q, dq, tau; joint; value; within the limits)
    cases: list[tuple[int, int, float, bool]] = []
    for j in range(nq):
        for which, edge, outward in (
            (0, lo[j] - tol, -np.inf),
            (0, hi[j] + tol, np.inf),
            (1, dq_max[j] + tol, np.inf),
            (1, -dq_max[j] - tol, -np.inf),
            (2, tau_max[j] + tol, np.inf),
            (2, -tau_max[j] - tol, -np.inf),
        ):
            cases += [(which, j, edge, True), (which, j, np.nextafter(edge, outward), False)]
    cases += [(0, 1, np.nan, False), (1, 2, np.nan, False), (2, 3, -np.inf, False)]
    verdicts = [kernel.within_limits(*inside, sampler._limits, tol)]
    assert verdicts[0] and sampler.limit_problem(t_s, *inside) is None
    for which, j, value, expected in cases:
        arrays = [v.copy() for v in inside]
        arrays[which][17, j] = value
        want = sampler.limit_problem(t_s, *arrays) is None
        assert want == expected, (which, j, value)
        assert kernel.within_limits(*arrays, sampler._limits, tol) == want, (which, j, value)


def test_chord_steps_save_iterations_and_keep_the_answer(model, planner) -> None:
    """From the same warm starts, with the chord steps and without: both converge, every row
    of the chord's answer holds within the tolerance (evaluated anew), the costs agree, and the
    chord steps take fewer SQP iterations (each a new Jacobian and QP)."""
    iterations = {True: 0, False: 0}
    requests = random_requests(12, SEED + 1, planner.max_speed_mps)
    for request in requests:
        disc, x0, a, target = sqp_start(planner, request)
        results = {}
        for chord in (True, False):
            options = dataclasses.replace(disc.sqp.options, chord_steps=2 if chord else 0)
            problem = CondensedThrow(
                model, disc.settings, planner._point, options, planner._point_value
            )
            result = problem.solve(a, x0, target)
            assert result.success, result.message
            iterations[chord] += result.iterations
            results[chord] = result
        ev = disc.sqp.evaluate(results[True].accelerations, x0, target, jacobians=False)
        assert disc.sqp.violation(ev) <= disc.sqp.options.feasibility_tol
        assert results[True].cost == pytest.approx(results[False].cost, rel=0.03)
    assert iterations[True] < iterations[False], iterations


def test_the_envelope_is_bilinear_and_clamped() -> None:
    rng = np.random.default_rng(SEED + 2)
    az = np.array([-60.0, -35.0, 0.0, 20.0, 60.0])
    el = np.array([-10.0, 0.0, 15.0, 35.0])
    table = rng.uniform(3.0, 8.0, (az.size, el.size))
    envelope = envelope_from_table(az, el, table)
    reference = RegularGridInterpolator((az, el), table)
    for a, e in rng.uniform(-90.0, 90.0, (500, 2)):
        clamped = (float(np.clip(a, az[0], az[-1])), float(np.clip(e, el[0], el[-1])))
        assert envelope(a, e) == pytest.approx(float(reference([clamped])[0]), abs=1e-12)
    for i, a in enumerate(az):
        for j, e in enumerate(el):
            assert envelope(a, e) == pytest.approx(table[i, j], abs=1e-12)


def test_kept_jacobians_and_warm_started_qps_keep_the_answer(model, planner) -> None:
    """On requests that take two and three SQP iterations: the solve that fills its two kept
    Jacobian sets in turn gives bit for bit what fresh arrays per evaluation give, and its QPs,
    warm-started from the last QP's active rows, the iterations and accelerations (to 1e-9) of
    cold QPs, in fewer DAQP iterations."""
    from throwopt.planner.denseqp import DirectQp

    requests = random_requests(200, 12345, planner.max_speed_mps)  # the bench's
    multi = 0
    daqp = {"kept": 0, "fresh": 0, "cold": 0}
    for index in (53, 132, 27, 26):
        disc, x0, a, target = sqp_start(planner, requests[index])
        results = {}
        for variant in ("kept", "fresh", "cold"):
            problem = CondensedThrow(
                model, disc.settings, planner._point, disc.sqp.options, planner._point_value
            )
            qp = problem._direct_qp
            if qp is None:
                pytest.skip("no direct QP")
            if variant == "fresh":
                problem._next_jacobians = problem.jacobian_buffers  # type: ignore[method-assign]
            solve = qp.solve

            def counted(H, g, C, lba, uba, start=None, solve=solve, qp=qp, variant=variant):
                solved = solve(H, g, C, lba, uba, None if variant == "cold" else start)
                daqp[variant] += qp.iterations
                return solved

            qp.solve = counted  # type: ignore[method-assign]
            results[variant] = problem.solve(a, x0, target)
            assert isinstance(qp, DirectQp)
        kept, fresh, cold = results["kept"], results["fresh"], results["cold"]
        assert kept.success and kept.iterations >= 2, (index, kept.message, kept.iterations)
        multi += 1
        assert kept.iterations == fresh.iterations == cold.iterations
        np.testing.assert_array_equal(kept.accelerations, fresh.accelerations)
        top = float(np.abs(cold.accelerations).max())
        np.testing.assert_allclose(kept.accelerations, cold.accelerations, rtol=0, atol=1e-9 * top)
    assert multi == 4
    assert daqp["kept"] < daqp["cold"], daqp
