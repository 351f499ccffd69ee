"""The fast path's compiled pieces against their references: the C evaluation and chain rule
against the numpy code (a fast path against a slow one, on random states and on three
discretisations), and the BLAS thread limit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from throwopt.planner.kernel import ProblemKernel, load_problem_kernel
from throwopt.planner.ocp import OcpSettings
from throwopt.planner.sqp import CondensedThrow, SqpOptions

SEED = 9191

needs_kernel = pytest.mark.skipif(
    load_problem_kernel() is None, reason="no C compiler: numpy path only"
)


@needs_kernel
@pytest.mark.parametrize(
    "n_throw, n_brake, hold_every_point", [(20, 25, True), (7, 9, False), (3, 4, True)]
)
def test_compiled_kernel_equals_numpy(model, n_throw, n_brake, hold_every_point) -> None:
    settings = dataclasses.replace(
        OcpSettings(), n_throw=n_throw, n_brake=n_brake, hold_every_point=hold_every_point
    )
    fast = CondensedThrow(model, settings)
    slow = CondensedThrow(model, settings, options=SqpOptions(compiled_kernel=False))
    assert fast._kernel is not None and slow._kernel is None
    rng = np.random.default_rng(SEED + n_throw)
    for _ in range(3):
        a = rng.normal(scale=40.0, size=(fast.N, model.nq))
        x0 = np.concatenate([rng.uniform(model.min_q_rad, model.max_q_rad), rng.normal(size=4)])
        v_target = rng.normal(size=3) * 4.0
        ev_fast = fast.evaluate(a, x0, v_target)
        ev_slow = slow.evaluate(a, x0, v_target)
        assert ev_fast["cost"] == pytest.approx(ev_slow["cost"], rel=1e-13)
        # the violations the kernel sums with the rows, against numpy's on the numpy rows
        assert "violation" in ev_fast and "violation" not in ev_slow
        assert fast.violation(ev_slow) > 0.0
        assert fast.violation(ev_fast) == pytest.approx(slow.violation(ev_slow), rel=1e-12)
        assert fast._l1(ev_fast) == pytest.approx(slow._l1(ev_slow), rel=1e-12)
        for key in ("X", "c", "r", "C", "Jr"):
            scale = float(np.max(np.abs(ev_slow[key])))
            assert scale > 0.0
            np.testing.assert_allclose(
                ev_fast[key], ev_slow[key], rtol=0.0, atol=1e-13 * scale, err_msg=key
            )


@needs_kernel
def test_compiled_kernel_refuses_wrong_buffers(model) -> None:
    settings = dataclasses.replace(OcpSettings(), n_throw=5, n_brake=5)
    problem = CondensedThrow(model, settings)
    kernel = problem._kernel
    assert isinstance(kernel, ProblemKernel)
    x0 = np.array([2.0, 0.0, 0.0, 2.4, 0.0, 0.0, 0.0, 0.0])
    ev = problem.evaluate(np.zeros((problem.N, model.nq)), x0, np.ones(3))
    jac_raw, _, _, frame, y = ev["_point"]
    with pytest.raises(ValueError, match="a has shape"):
        kernel.evaluate(np.zeros((problem.N + 1, model.nq)), x0, np.ones(3), frame)
    C = np.zeros((kernel.n_rows - 1, kernel.n_cols))
    with pytest.raises(ValueError, match="C has shape"):
        kernel.jacobian(y, jac_raw, frame, C, np.zeros((kernel.n_effort, kernel.n_cols)))
    C = np.zeros((kernel.n_rows, kernel.n_cols), order="F")
    with pytest.raises(ValueError, match="C-contiguous"):
        kernel.jacobian(y, jac_raw, frame, C, np.zeros((kernel.n_effort, kernel.n_cols)))


@needs_kernel
def test_the_compiled_violations_are_nan_where_a_row_is(model) -> None:
    """A NaN row makes the largest violation and the l1 violation NaN, as numpy's max and sum
    do (so no NaN evaluation can pass a ``violation <= tol`` test)."""
    settings = dataclasses.replace(OcpSettings(), n_throw=5, n_brake=5)
    problem = CondensedThrow(model, settings)
    x0 = np.array([2.0, 0.0, 0.0, 2.4, 0.0, 0.0, 0.0, 0.0])
    a = np.zeros((problem.N, model.nq))
    a[3, 1] = np.nan
    ev = problem.evaluate(a, x0, np.ones(3), jacobians=False)
    assert np.isnan(ev["c"]).any()
    assert np.isnan(problem.violation(ev)) and np.isnan(problem._l1(ev))
    assert not problem.violation(ev) <= 1e-3


def test_the_point_parts_are_the_whole_function_where_they_compute(model) -> None:
    """Each part of the point function (carried points: torques with the ball, normal, ball
    acceleration; braking points: torques without) equals the whole function in its outputs
    and their Jacobian, and is NaN in the others (so a row read from them would show)."""
    import casadi as ca

    from throwopt.planner.condensed import point_function
    from throwopt.planner.pointparts import BRAKING, CARRIED, part_functions

    whole = point_function(model)
    nq = model.nq
    # the rows of each of the five outputs in the point function's y
    slices = [range(0, nq), range(nq, 2 * nq), range(2 * nq, 2 * nq + 3)]
    slices += [range(2 * nq + 3, 2 * nq + 6), range(2 * nq + 6, 2 * nq + 9)]
    rng = np.random.default_rng(SEED + 1)
    z = np.concatenate(
        [rng.uniform(model.min_q_rad, model.max_q_rad), rng.normal(size=nq), rng.normal(size=nq)]
    )
    y, J = (np.asarray(v) for v in whole(ca.DM(z)))
    for parts in (CARRIED, BRAKING):
        with_jacobian, value = part_functions(model, parts, "part")
        y_part, J_part = (np.asarray(v) for v in with_jacobian(ca.DM(z)))
        y_value = np.asarray(value(ca.DM(z)))
        for i, rows in enumerate(slices):
            rows = list(rows)
            if i in parts:
                np.testing.assert_allclose(y_part[rows], y[rows], rtol=1e-12, atol=1e-12)
                np.testing.assert_allclose(J_part[rows], J[rows], rtol=1e-12, atol=1e-10)
                np.testing.assert_allclose(y_value[rows], y[rows], rtol=1e-12, atol=1e-12)
            else:
                assert np.isnan(y_part[rows]).all() and np.isnan(J_part[rows]).all()
                assert np.isnan(y_value[rows]).all()


@needs_kernel
def test_the_compiled_kernel_evaluates_the_parts(model) -> None:
    """The kernel's evaluation calls the parts (the rows of ``test_compiled_kernel_equals_numpy``
    come from them): its outputs are NaN where a point's part computes nothing, and the rows are
    those of a kernel on the whole function."""
    from throwopt.compiled import compile_function
    from throwopt.planner.condensed import point_function

    settings = dataclasses.replace(OcpSettings(), n_throw=6, n_brake=5)
    problem = CondensedThrow(model, settings)
    kernel = problem._kernel
    assert kernel is not None and kernel._setup.carried and kernel._setup.braking_value
    point = compile_function(point_function(model))
    assert point.library is not None
    whole = ProblemKernel(
        load_problem_kernel(), problem, point.library, point.function.name(), kernel.ny
    )
    assert not whole._setup.carried
    rng = np.random.default_rng(SEED + 2)
    a = rng.normal(scale=40.0, size=(problem.N, model.nq))
    x0 = np.concatenate([rng.uniform(model.min_q_rad, model.max_q_rad), rng.normal(size=4)])
    v_target = rng.normal(size=3) * 4.0
    frame = problem._release_frame(v_target)
    split, nq = 3 * problem.R, model.nq
    for jacobians in (True, False):
        parts = kernel.evaluate(a, x0, v_target, frame, jacobians=jacobians)
        y = parts[3]
        assert np.isnan(y[:split, nq : 2 * nq]).all() and np.isnan(y[split + 1 :, :nq]).all()
        assert np.isfinite(y[split]).all()
        reference = whole.evaluate(a, x0, v_target, frame)
        for got, want in zip(parts[:3], reference[:3], strict=True):  # X, c, r
            np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-13 * np.abs(want).max())
