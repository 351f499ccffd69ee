"""The fast path's dense QP called directly (``DirectQp``): its answer checked against the KKT
conditions and against DAQP through CasADi's ``conic`` (``DenseQp``); what it refuses. On the
fast path's own QPs both are compared in ``tests/test_sqp.py``."""

from __future__ import annotations

import numpy as np
import pytest

from throwopt.planner.denseqp import DenseQp, DirectQp, load_direct_qp, whitening

SEED = 7373

needs_direct = pytest.mark.skipif(
    load_direct_qp() is None, reason="no C compiler or no DAQP headers: conic path only"
)


@needs_direct
def test_the_direct_qp_solves_active_rows_and_equalities_and_refuses_the_rest() -> None:
    """A QP whose optimum holds several rows at a bound and two equalities: the direct answer
    satisfies the KKT conditions (checked here, not by DAQP); an infeasible one and one stopped
    at an iteration limit are no answer."""
    rng = np.random.default_rng(SEED)
    n, m = 10, 40
    C = rng.normal(size=(m, n))
    L = rng.normal(size=(n, n))
    H = L @ L.T + n * np.eye(n)
    g = -60.0 * rng.normal(size=n)  # the unconstrained optimum lies far outside the rows
    lo, hi = np.full(m, -1.0), np.full(m, 1.0)
    lo[:2] = hi[:2] = [0.3, -0.2]  # two equalities
    lo[2], hi[2] = -np.inf, np.inf  # a free row
    qp = DirectQp(load_direct_qp(), n)
    solved = qp.solve(H, g, C, lo, hi)
    assert solved is not None
    x = solved[0]
    lin = C @ x
    active = np.isclose(lin, lo, atol=1e-8) | np.isclose(lin, hi, atol=1e-8)
    assert active[:2].all() and active.sum() >= 5, active.sum()
    assert np.all(lin >= lo - 1e-8) and np.all(lin <= hi + 1e-8)
    # stationarity: H x + g = -C_active^T lam for some lam, with the signs of the bounds held
    A = C[active]
    lam, *_ = np.linalg.lstsq(A.T, -(H @ x + g), rcond=None)
    np.testing.assert_allclose(A.T @ lam, -(H @ x + g), atol=1e-7 * np.abs(g).max())
    at_hi = np.isclose(lin[active], hi[active], atol=1e-8) & ~np.isclose(
        lin[active], lo[active], atol=1e-8
    )
    at_lo = np.isclose(lin[active], lo[active], atol=1e-8) & ~at_hi
    at_lo &= ~np.isclose(lo[active], hi[active])
    assert np.all(lam[at_hi] >= -1e-7) and np.all(lam[at_lo] <= 1e-7)
    # x within 1e-9 of the conic path's
    reference = DenseQp(n, 64).solve(H, g, C, lo, hi)
    assert reference is not None
    np.testing.assert_allclose(x, reference[0], rtol=0.0, atol=1e-9 * (1 + np.abs(x).max()))
    # infeasible: two rows that cannot both hold
    C_bad = np.vstack([C[:1], -C[:1]])
    assert qp.solve(H, g, C_bad, np.array([1.0, 1.0]), np.array([2.0, 2.0])) is None
    stopped = DirectQp(load_direct_qp(), n, iter_limit=2)
    assert stopped.solve(H, g, C, lo, hi) is None
    assert stopped.iterations <= 2


def test_the_whitening_factor_whitens_h_by_triangular_solves() -> None:
    """``W = U^-1`` applied three ways (rows ``A W``, ``W y``, ``W^T g``), against the matrix
    itself formed the slow obvious way: ``W^T H W = I``, ``W W^T = H^-1``, ``W`` upper
    triangular."""
    rng = np.random.default_rng(SEED + 1)
    L = rng.normal(size=(12, 12))
    H = L @ L.T + 0.1 * np.eye(12)
    factor = whitening(H)
    assert factor is not None
    W = factor.rows(np.eye(12))  # I W
    np.testing.assert_allclose(W.T @ H @ W, np.eye(12), atol=1e-10)
    np.testing.assert_allclose(W @ W.T, np.linalg.inv(H), rtol=1e-9, atol=1e-12)
    assert np.all(np.tril(W, -1) == 0.0)
    A, y = rng.normal(size=(5, 12)), rng.normal(size=12)
    np.testing.assert_allclose(factor.rows(A), A @ W, rtol=0.0, atol=1e-12 * np.abs(A @ W).max())
    out = np.zeros((5, 12))
    assert factor.rows(A, out=out) is out
    np.testing.assert_array_equal(out, factor.rows(A))
    in_place = A.copy()
    factor.rows(in_place, out=in_place)
    np.testing.assert_array_equal(in_place, out)
    np.testing.assert_allclose(factor.times(y), W @ y, rtol=0.0, atol=1e-12 * np.abs(W @ y).max())
    np.testing.assert_allclose(
        factor.transpose_times(y), W.T @ y, rtol=0.0, atol=1e-12 * np.abs(W.T @ y).max()
    )
    assert factor.rows(np.zeros((0, 12))).shape == (0, 12)
    assert whitening(-H) is None


@needs_direct
def test_a_warm_started_qp_has_the_cold_optimum_in_fewer_iterations() -> None:
    """Started from the active rows of its own cold solve, the QP ends at the cold optimum (to
    DAQP's tolerance) in fewer active-set iterations; started from a wrong set (every row
    active, more rows than unknowns: overdetermined) it is solved again from cold, with the
    cold answer; an infeasible QP stays no answer."""
    rng = np.random.default_rng(SEED + 2)
    n, m = 10, 40
    C = rng.normal(size=(m, n))
    L = rng.normal(size=(n, n))
    H = L @ L.T + n * np.eye(n)
    g = -60.0 * rng.normal(size=n)
    lo, hi = np.full(m, -1.0), np.full(m, 1.0)
    qp = DirectQp(load_direct_qp(), n)
    cold = qp.solve(H, g, C, lo, hi)
    assert cold is not None
    cold_iterations = qp.iterations
    active = qp.active_rows(m)
    assert cold_iterations >= 3 and 3 <= np.count_nonzero(active) <= n
    lin = C @ cold[0]
    np.testing.assert_allclose(lin[active == 1], hi[active == 1], atol=1e-9)
    np.testing.assert_allclose(lin[active == 3], lo[active == 3], atol=1e-9)
    warm = qp.solve(H, g, C, lo, hi, active)
    assert warm is not None
    assert qp.iterations < cold_iterations
    scale = 1e-9 * (1.0 + float(np.abs(cold[0]).max()))
    np.testing.assert_allclose(warm[0], cold[0], rtol=0.0, atol=scale)
    assert warm[1] == pytest.approx(cold[1], rel=1e-8)
    wrong = qp.solve(H, g, C, lo, hi, np.full(m, 1, dtype=np.intc))
    assert wrong is not None
    np.testing.assert_array_equal(wrong[0], cold[0])
    C_bad = np.vstack([C[:1], -C[:1]])
    bounds = np.array([1.0, 1.0]), np.array([2.0, 2.0])
    assert qp.solve(H, g, C_bad, *bounds, np.array([1, 1], dtype=np.intc)) is None
    with pytest.raises(ValueError, match="start has shape"):
        qp.solve(H, g, C, lo, hi, active[:-1])


def test_without_a_compiler_or_the_headers_the_conic_path_runs(tmp_path, monkeypatch, caplog):
    """No compiler, or a CasADi without DAQP's headers: no direct QP, with a warning (the SQP
    then takes the ``conic`` path, ``test_sqp.py``)."""
    import casadi as ca

    from throwopt.planner import denseqp

    assert denseqp.load_direct_qp(directory=tmp_path, compiler="no-such-compiler") is None
    monkeypatch.setattr(ca, "__file__", str(tmp_path / "casadi" / "__init__.py"))
    with caplog.at_level("WARNING", logger="throwopt.planner.denseqp"):
        assert denseqp._build(tmp_path, "gcc") is None
    assert "no DAQP headers" in caplog.text
