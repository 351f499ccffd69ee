"""A dense convex QP of a fixed size, solved through CasADi's buffer API: the QP of one step of
the fast path (:mod:`throwopt.planner.sqp`)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

__all__ = ["QP_MIN_ROWS", "DenseQp", "next_qp_rows"]


#: The smallest dense QP (rows). The sizes above it are 25 % apart (:func:`next_qp_rows`): a working
#: set is padded to the next size, and a DAQP solve costs about in proportion to its rows, padded
#: ones included (powers of two padded a third on average; on the mid-throw requests that fail,
#: the QPs took 12 % longer that way).
QP_MIN_ROWS = 64


def next_qp_rows(cap: int) -> int:
    """The QP size after ``cap``: 25 % more, rounded up to a multiple of 16."""
    return int(math.ceil(cap * 1.25 / 16.0)) * 16


class DenseQp:
    """A dense QP solver (DAQP, a dual active-set method, by default; qpOASES prints a licence
    banner per instance) on a dense QP of a fixed size (``n`` unknowns, ``rows`` constraint rows; fewer
    rows are padded with free ones), called through the buffer API."""

    _BIG = 1e20

    def __init__(
        self, n: int, rows: int, solver: str = "daqp", *, iter_limit: int | None = None
    ) -> None:
        self.n, self.rows = n, rows
        daqp: dict[str, float | int] = {"primal_tol": 1e-9}
        if iter_limit is not None:
            daqp["iter_limit"] = int(iter_limit)
        self.function = ca.conic(
            f"throw_qp_{rows}",
            solver,
            {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(rows, n)},
            {"error_on_fail": False}
            | ({"printLevel": "none"} if solver == "qpoases" else {"daqp": daqp}),
        )
        f = self.function
        self._buf, self._eval = f.buffer()
        self._in = {f.name_in(i): np.zeros(f.nnz_in(i)) for i in range(f.n_in())}
        self._out = {f.name_out(i): np.zeros(f.nnz_out(i)) for i in range(f.n_out())}
        self._in["lbx"][:] = -self._BIG
        self._in["ubx"][:] = self._BIG
        for i in range(f.n_in()):
            self._buf.set_arg(i, memoryview(self._in[f.name_in(i)]))  # type: ignore[call-arg, arg-type]
        for i in range(f.n_out()):
            self._buf.set_res(i, memoryview(self._out[f.name_out(i)]))  # type: ignore[call-arg, arg-type]

    def solve(
        self, H: np.ndarray, g: np.ndarray, C: np.ndarray, lba: np.ndarray, uba: np.ndarray
    ) -> tuple[np.ndarray, float] | None:
        m = C.shape[0]
        big = self._BIG
        self._in["h"][:] = H.T.reshape(-1)
        self._in["g"][:] = g
        a = self._in["a"].reshape(self.n, self.rows)  # column-major (rows, n), as a view
        a[:, :m] = C.T
        a[:, m:] = 0.0
        lo = self._in["lba"]
        hi = self._in["uba"]
        lo[:] = -big
        hi[:] = big
        lo[:m] = np.where(np.isinf(lba), -big, lba)
        hi[:m] = np.where(np.isinf(uba), big, uba)
        self._eval()
        if not self._buf.stats()["success"]:
            # infeasible, or stopped at the iteration limit: then DAQP leaves x = 0 and lam_a
            # unset, and a zero step that happens to keep every row would pass the check below
            return None
        x = self._out["x"].copy()
        if not np.all(np.isfinite(x)):
            return None
        # and judge the answer by its feasibility too (DAQP's own tolerance is relative)
        lin = C @ x
        tol = 1e-6 * (1.0 + float(np.max(np.abs(lin), initial=0.0)))
        if np.any(lin < lba - tol) or np.any(lin > uba + tol):
            return None
        lam = float(np.max(np.abs(self._out["lam_a"][:m]), initial=0.0))
        return x, lam
