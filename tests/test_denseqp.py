"""The fast path's dense QP called directly (``DirectQp``): its answer checked against the KKT
conditions and against DAQP through CasADi's ``conic`` (``DenseQp``); what it refuses. On the
fast path's own QPs both are compared in ``tests/test_sqp.py``."""

from __future__ import annotations

import numpy as np
import pytest

from throwopt.planner.denseqp import DenseQp, DirectQp, inverse_cholesky, load_direct_qp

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


def test_the_inverse_cholesky_factor_whitens_h() -> None:
    rng = np.random.default_rng(SEED + 1)
    L = rng.normal(size=(12, 12))
    H = L @ L.T + 0.1 * np.eye(12)
    W = inverse_cholesky(H)
    assert W is not None
    np.testing.assert_allclose(W.T @ H @ W, np.eye(12), atol=1e-10)
    np.testing.assert_allclose(W @ W.T, np.linalg.inv(H), rtol=1e-9, atol=1e-12)
    assert np.all(np.tril(W, -1) == 0.0)
    assert inverse_cholesky(-H) is None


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
