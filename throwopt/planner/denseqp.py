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
from scipy.linalg import blas, lapack

from throwopt.compiled import load_library

logger = logging.getLogger(__name__)

__all__ = [
    "QP_MIN_ROWS",
    "DenseQp",
    "DirectQp",
    "Whitening",
    "load_direct_qp",
    "next_qp_rows",
    "whitening",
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


class Whitening:
    """``W = U^-1`` for ``H = U^T U`` (``U`` the upper Cholesky factor of a positive definite
    ``H``): ``W^T H W = I`` and ``H^-1 = W W^T``. ``W`` is never formed: it is applied by
    triangular solves with ``U`` (BLAS ``dtrsm``, LAPACK ``dtrtrs``), which cost no more than
    products with it and spare inverting ``U`` (``dtrtri``, about 25 us for 64 unknowns).

    Args:
        U: The upper Cholesky factor ``(n, n)``, Fortran-ordered (:func:`whitening` makes it).
    """

    def __init__(self, U: np.ndarray) -> None:
        if not (U.flags.f_contiguous and U.dtype == np.float64 and U.shape == U.shape[::-1]):
            raise ValueError(f"U must be a square Fortran-ordered float64 array, not {U.shape}")
        self.U = U
        self.n = U.shape[0]
        #: ``U``'s address, for the direct QP's shim
        self.address = U.ctypes.data

    def rows(self, A: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``A W`` ``(m, n)``, C-contiguous, for rows ``A`` ``(m, n)``; into ``out`` (a
        C-contiguous ``(m, n)`` array, which may be ``A`` itself) when given."""
        if out is None:
            out = np.array(A, dtype=float, order="C")
        elif out is not A:
            np.copyto(out, A)
        if out.shape[0]:
            # (A W)^T = U^-T A^T: the transposed rows, Fortran-ordered, solved in place
            blas.dtrsm(1.0, self.U, out.T, side=0, lower=0, trans_a=1, overwrite_b=1)
        return out

    def times(self, y: np.ndarray) -> np.ndarray:
        """``W y`` for a vector ``y`` ``(n,)``."""
        x, _ = lapack.dtrtrs(self.U, y, lower=0, trans=0)
        return x

    def transpose_times(self, g: np.ndarray) -> np.ndarray:
        """``W^T g`` for a vector ``g`` ``(n,)``."""
        v, _ = lapack.dtrtrs(self.U, g, lower=0, trans=1)
        return v


def whitening(H: np.ndarray) -> Whitening | None:
    """:class:`Whitening` of ``H`` (by LAPACK's Cholesky factorisation), or ``None`` when
    ``H`` is not positive definite or its factor is not finite."""
    U, info = lapack.dpotrf(H, lower=0, clean=1)
    if info != 0 or not np.isfinite(U).all():
        return None
    return Whitening(np.asfortranarray(U))


class DirectQp:
    """DAQP on a dense QP of ``n`` unknowns and any number of rows, called directly
    (``denseqp.c``, :func:`load_direct_qp`): the same solver, settings and answer as
    :class:`DenseQp`, without its simple bounds, padding rows and copies.

    DAQP turns a QP into a least-distance problem (``x = W w``, ``W^T H W = I``, rows
    ``A W``) before its active-set iterations, in plain loops that cost most of a solve (0.16 of
    0.2 ms on the fast path's QPs). Here that transformation runs in LAPACK and BLAS instead
    (:class:`Whitening`, kept for the last ``H``: the QPs of one SQP iteration share it) and
    DAQP gets the least-distance problem itself.

    Args:
        dll: The loaded library (:func:`load_direct_qp`).
        n: Unknowns.
        iter_limit: DAQP's iteration limit (``None``: its default, 1000).
    """

    _BIG = DenseQp._BIG
    _PRIMAL_TOL = 1e-9

    def __init__(self, dll: ctypes.CDLL, n: int, *, iter_limit: int | None = None) -> None:
        self.n = n
        self._solve = dll.throwopt_qp
        self._iter_limit = 0 if iter_limit is None else int(iter_limit)
        self._iterations = ctypes.c_int(0)
        self._iterations_ref = ctypes.byref(self._iterations)
        self._lam_max, self._holds = ctypes.c_double(0.0), ctypes.c_int(0)
        self._lam_max_ref, self._holds_ref = ctypes.byref(self._lam_max), ctypes.byref(self._holds)
        self._v = np.empty(n)  # the shim's scratch
        self._v_address = self._v.ctypes.data
        self._factor: tuple[np.ndarray, Whitening | None] | None = None
        self._w = np.empty(n)
        self._grow(QP_MIN_ROWS)

    def _grow(self, rows: int) -> None:
        # kept buffers, their addresses taken once (each ``ndarray.ctypes`` costs about a
        # microsecond): the least-distance rows, their bounds (scratch), and DAQP's senses,
        # answer and multipliers
        self._rows = np.empty((rows, self.n))
        self._bounds = np.empty((2, rows))
        self._lam = np.zeros(rows)
        self._sense = np.zeros(rows, dtype=np.intc)
        self._addresses = tuple(
            a.ctypes.data
            for a in (self._rows, self._bounds[0], self._bounds[1], self._sense, self._w, self._lam)
        )

    def factor(self, H: np.ndarray) -> Whitening | None:
        """:func:`whitening` of ``H``, kept for the last ``H``: asked again for the same
        read-only array (the SQP's iteration Hessian), or for an equal writable one, it is not
        computed again."""
        kept = self._factor
        # a read-only array that owns its data cannot change under the kept factor
        fixed = not H.flags.writeable and H.base is None
        if kept is not None and (
            (fixed and kept[0] is H) or (not fixed and np.array_equal(kept[0], H))
        ):
            return kept[1]
        H = H if fixed else np.array(H, dtype=float)
        self._factor = (H, whitening(H))
        return self._factor[1]

    def solve(
        self,
        H: np.ndarray,
        g: np.ndarray,
        C: np.ndarray,
        lba: np.ndarray,
        uba: np.ndarray,
        start: np.ndarray | None = None,
    ) -> tuple[np.ndarray, float] | None:
        """``(x, max |lam|)`` of ``min 0.5 x'Hx + g'x`` s.t. ``lba <= C x <= uba`` (infinite
        bounds allowed), or ``None`` when ``H`` is not positive definite, DAQP finds the QP
        infeasible or stops short of optimal, or its answer breaks a row (as
        :meth:`DenseQp.solve`).

        ``start`` warm-starts DAQP: each row's state to begin from (``m`` codes, as
        :meth:`active_rows` gives them: 0 inactive, 1 active at its upper bound, 3 at its
        lower), e.g. the active rows of a neighbouring QP. The QP's optimum is unique (``H``
        is positive definite), so it changes only the active-set iterations that find it; a
        warm start that does not end optimal (an overdetermined starting set, the iteration
        limit) is solved again from cold, so its outcome is the cold one's."""
        m = C.shape[0]
        if H.shape != (self.n, self.n) or g.shape != (self.n,) or C.shape != (m, self.n):
            raise ValueError(f"H {H.shape}, g {g.shape}, C {C.shape} do not fit n={self.n}")
        if start is not None and start.shape != (m,):
            raise ValueError(f"start has shape {start.shape}, needs ({m},)")
        if m > self._lam.size:
            self._grow(m)
        W = self.factor(H)
        if W is None:
            return None
        # the rows whitened, M = C W (BLAS); the rest of the least-distance problem, DAQP and
        # the check of its answer in one call of the shim
        W.rows(C, out=self._rows[:m])
        warm = start is not None and bool(start.any())
        if start is not None and warm:
            self._sense[:m] = start
        arrays = [np.ascontiguousarray(a, dtype=float) for a in (g, C, lba, uba)]
        x = np.empty(self.n)
        rows, lower, upper, sense, w, lam = self._addresses
        flag = self._solve(
            self.n,
            m,
            W.address,
            arrays[0].ctypes.data,
            rows,
            *(a.ctypes.data for a in arrays[1:]),
            sense,
            int(warm),
            self._PRIMAL_TOL,
            self._iter_limit,
            lower,
            upper,
            self._v_address,
            w,
            x.ctypes.data,
            lam,
            self._iterations_ref,
            self._lam_max_ref,
            self._holds_ref,
        )
        if flag != 1 or not self._holds.value:
            # infeasible, stopped at the iteration limit (w is then no answer), or an answer
            # that breaks a row
            return None
        return x, float(self._lam_max.value)

    def active_rows(self, m: int) -> np.ndarray:
        """The rows the last solve of ``m`` rows ended active on, as :meth:`solve`'s ``start``
        codes (from the signs of its multipliers: DAQP's are negative at a lower bound)."""
        lam = self._lam[:m]
        return np.where(lam > 0.0, 1, np.where(lam < 0.0, 3, 0)).astype(np.intc)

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
    dll.throwopt_qp.restype = ctypes.c_int
    dll.throwopt_qp.argtypes = [
        ctypes.c_int,
        ctypes.c_int,
        *([ctypes.c_void_p] * 7),
        ctypes.c_int,
        ctypes.c_double,
        ctypes.c_int,
        *([ctypes.c_void_p] * 9),
    ]
    return dll
