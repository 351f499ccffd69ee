"""The dense convex QP of one step of the fast path (:mod:`throwopt.planner.sqp`), solved by
DAQP, a dual active-set method: directly (:class:`DirectQp`, the rows as they are) or through
CasADi's ``conic`` interface and its buffer API (:class:`DenseQp`, a fixed size).

**Direct.** ``denseqp.c`` (package data beside this module) hands the QP to the ``libdaqp.so``
of the CasADi wheel, built once per machine with gcc against the DAQP headers the wheel ships
(``casadi/include/daqp``; the cache key holds their digest, so a new wheel builds anew). It
skips what the ``conic`` interface adds to every solve: 64 simple bounds at +-1e20 and the
padding rows of a fixed size (a DAQP solve costs about in proportion to its rows), the copies
into CasADi's column-major buffers, and the statistics dictionary read after each solve.
``tests/test_denseqp.py`` holds both equal on the fast path's own QPs. Without a compiler, or
without the headers, :func:`load_direct_qp` returns ``None`` and the ``conic`` path runs.
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import math
import threading
from pathlib import Path

import casadi as ca
import numpy as np
from scipy.linalg import lapack

from throwopt.compiled import load_library

logger = logging.getLogger(__name__)

__all__ = [
    "QP_MIN_ROWS",
    "DenseQp",
    "DirectQp",
    "inverse_cholesky",
    "load_direct_qp",
    "next_qp_rows",
]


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
        return _checked(self._out["x"].copy(), self._out["lam_a"][:m], C, lba, uba)


def _checked(
    x: np.ndarray, lam: np.ndarray, C: np.ndarray, lba: np.ndarray, uba: np.ndarray
) -> tuple[np.ndarray, float] | None:
    """``(x, max |lam|)`` of a QP solution DAQP called optimal, or ``None`` when ``x`` is not
    finite or breaks a row by more than ``1e-6`` relative (DAQP's own tolerance is relative)."""
    if not np.isfinite(x).all():
        return None
    lin = C @ x
    tol = 1e-6 * (1.0 + (float(np.abs(lin).max()) if lin.size else 0.0))
    if (lin < lba - tol).any() or (lin > uba + tol).any():
        return None
    return x, float(np.abs(lam).max()) if lam.size else 0.0


def inverse_cholesky(H: np.ndarray) -> np.ndarray | None:
    """``W`` upper triangular with ``W^T H W = I`` (the inverse of ``H``'s upper Cholesky
    factor; ``H^-1 = W W^T``), by LAPACK; ``None`` when ``H`` is not positive definite."""
    L, info = lapack.dpotrf(H, lower=1, clean=1)
    if info != 0:
        return None
    L_inv, info = lapack.dtrtri(L, lower=1)
    if info != 0 or not np.all(np.isfinite(L_inv)):
        return None
    return np.ascontiguousarray(L_inv.T)


class DirectQp:
    """DAQP on a dense QP of ``n`` unknowns and any number of rows, called directly
    (``denseqp.c``, :func:`load_direct_qp`): the same solver, settings and answer as
    :class:`DenseQp`, without its simple bounds, padding rows and copies.

    DAQP turns a QP into a least-distance problem (``x = W w``, ``W^T H W = I``, rows
    ``A W``) before its active-set iterations, in plain loops that cost most of a solve (0.16 of
    0.2 ms on the fast path's QPs). Here that transformation runs in LAPACK and BLAS instead
    (:func:`inverse_cholesky`, kept for the last ``H``: the QPs of one SQP iteration share it)
    and DAQP gets the least-distance problem itself.

    Args:
        dll: The loaded library (:func:`load_direct_qp`).
        n: Unknowns.
        iter_limit: DAQP's iteration limit (``None``: its default, 1000).
    """

    _BIG = DenseQp._BIG
    _PRIMAL_TOL = 1e-9

    def __init__(self, dll: ctypes.CDLL, n: int, *, iter_limit: int | None = None) -> None:
        self.n = n
        self._solve = dll.throwopt_daqp
        self._iter_limit = 0 if iter_limit is None else int(iter_limit)
        self._iterations = ctypes.c_int(0)
        self._factor: tuple[np.ndarray, np.ndarray | None] | None = None
        self._grow(QP_MIN_ROWS)

    def _grow(self, rows: int) -> None:
        self._lam = np.zeros(rows)
        self._sense = np.zeros(rows, dtype=np.intc)

    def factor(self, H: np.ndarray) -> np.ndarray | None:
        """:func:`inverse_cholesky` of ``H``, kept for the last ``H``: the same read-only array
        (the SQP's iteration Hessian), or an equal one."""
        kept = self._factor
        # a read-only array that owns its data cannot change under the kept factor
        fixed = not H.flags.writeable and H.base is None
        if kept is not None and ((fixed and kept[0] is H) or np.array_equal(kept[0], H)):
            return kept[1]
        H = H if fixed else np.array(H, dtype=float)
        self._factor = (H, inverse_cholesky(H))
        return self._factor[1]

    def solve(
        self, H: np.ndarray, g: np.ndarray, C: np.ndarray, lba: np.ndarray, uba: np.ndarray
    ) -> tuple[np.ndarray, float] | None:
        """``(x, max |lam|)`` of ``min 0.5 x'Hx + g'x`` s.t. ``lba <= C x <= uba`` (infinite
        bounds allowed), or ``None`` when ``H`` is not positive definite, DAQP finds the QP
        infeasible or stops short of optimal, or its answer breaks a row (as
        :meth:`DenseQp.solve`)."""
        m = C.shape[0]
        if H.shape != (self.n, self.n) or g.shape != (self.n,) or C.shape != (m, self.n):
            raise ValueError(f"H {H.shape}, g {g.shape}, C {C.shape} do not fit n={self.n}")
        if m > self._lam.size:
            self._grow(m)
        W = self.factor(H)
        if W is None:
            return None
        # x = W (w - v), v = W^T g: minimise 0.5 |w|^2 s.t. lba + M v <= M w <= uba + M v
        M = np.ascontiguousarray(C @ W)
        v = g @ W
        shift = M @ v
        lo = np.maximum(lba + shift, -self._BIG)
        hi = np.minimum(uba + shift, self._BIG)
        w = np.empty(self.n)
        flag = self._solve(
            self.n,
            m,
            None,
            None,
            M.ctypes.data,
            lo.ctypes.data,
            hi.ctypes.data,
            self._sense.ctypes.data,
            self._PRIMAL_TOL,
            self._iter_limit,
            w.ctypes.data,
            self._lam.ctypes.data,
            ctypes.byref(self._iterations),
        )
        if flag != 1:
            # infeasible, or stopped at the iteration limit (w is then no answer)
            return None
        # the least-distance problem's multipliers are the QP's (w + M^T lam = 0 is
        # H x + g + C^T lam = 0 multiplied by W^T)
        return _checked(W @ (w - v), self._lam[:m], C, lba, uba)

    @property
    def iterations(self) -> int:
        """DAQP's iterations in the last solve."""
        return int(self._iterations.value)


_LOCK = threading.Lock()
_LOADED: dict[tuple[str, str], ctypes.CDLL | None] = {}
_SOURCE_PATH = Path(__file__).with_name("denseqp.c")
#: the DAQP headers the shim is built against (their digest is part of the cache key)
_HEADERS = ("api.h", "types.h", "daqp.h", "constants.h")


def load_direct_qp(*, directory: Path | None = None, compiler: str = "gcc") -> ctypes.CDLL | None:
    """The direct DAQP library (built on first use on a machine, then loaded from the cache;
    once per process), or ``None`` with a warning when it cannot be built: no compiler, or a
    CasADi wheel without DAQP's headers or library. The ``conic`` path (:class:`DenseQp`)
    then runs."""
    key = (str(directory), compiler)
    with _LOCK:
        if key not in _LOADED:
            _LOADED[key] = _build(directory, compiler)
        return _LOADED[key]


def _build(directory: Path | None, compiler: str) -> ctypes.CDLL | None:
    casadi_dir = Path(ca.__file__).resolve().parent
    include = casadi_dir / "include" / "daqp"
    headers = [include / name for name in _HEADERS]
    if not (casadi_dir / "libdaqp.so").exists() or not all(h.exists() for h in headers):
        logger.warning(
            "no DAQP headers or libdaqp.so in %s: the fast path's QPs go through CasADi's conic",
            casadi_dir,
        )
        return None
    digest = hashlib.sha256(b"".join(h.read_bytes() for h in headers)).hexdigest()
    source = f"/* DAQP headers {digest} */\n".encode() + _SOURCE_PATH.read_bytes()
    dll, _, _ = load_library(
        "throwopt_daqp",
        source,
        directory=directory,
        compiler=compiler,
        flags=("-O2", "-fPIC", "-shared", f"-I{include}", f"-Wl,-rpath,{casadi_dir}"),
        libraries=(f"-L{casadi_dir}", "-ldaqp"),
        timeout_s=120.0,
        fallback="the fast path's QPs go through CasADi's conic (slower)",
    )
    if dll is None:
        return None
    dll.throwopt_daqp.restype = ctypes.c_int
    dll.throwopt_daqp.argtypes = [
        ctypes.c_int,
        ctypes.c_int,
        *([ctypes.c_void_p] * 6),
        ctypes.c_double,
        ctypes.c_int,
        ctypes.c_void_p,
        ctypes.c_void_p,
        ctypes.POINTER(ctypes.c_int),
    ]
    return dll
