"""The fast path's evaluation and constraint Jacobian in compiled C: the rows of
:meth:`~throwopt.planner.condensed.CondensedProblem.evaluate` and the chain rule of
:meth:`~throwopt.planner.condensed.CondensedProblem.add_jacobians`, as plain loops.

``kernel.c`` (package data beside this module) holds two entry points. ``throwopt_evaluate``
rolls the frame accelerations out, forms the state at every point, calls the CasADi-generated
point function (:func:`~throwopt.planner.condensed.point_function`, compiled by
:mod:`throwopt.compiled`) once per point through its function pointer, and writes every
constraint row and cost residual. ``throwopt_jacobian`` chains the point function's Jacobians
(wrt ``z = (q, dq, ddq)``) to the reduced unknowns, skipping the zeros of ``d z / d theta`` (a
hat of the basis touches a few frames). Measured on the 2-core VM for the 45-frame problem: an
evaluation 0.18-0.21 ms against numpy's 0.38, with its Jacobian 0.30 ms against 0.77-0.95 ms.

The loops compute the same rows in the same layout as the numpy code, summed in another order,
so the results agree to rounding (``tests/test_planner_kernel.py``). The numpy code stays the
reference: it runs with ``SqpOptions(compiled_jacobian=False)``, without a compiler, and when
the point function runs in CasADi's virtual machine.

**Building.** As :mod:`throwopt.operator.forecast.kernel`: compiled with ``gcc -O2`` on first
use on a machine (about 0.3 s) into :func:`throwopt.compiled.cache_dir`, keyed by the source's
SHA-256, and loaded with :mod:`ctypes`; one library for every discretisation (the sizes and
constants are bound per discretisation in :class:`ProblemKernel`). Without a compiler
:func:`load_problem_kernel` returns ``None`` with a warning.
"""

from __future__ import annotations

import ctypes
import logging
import threading
from pathlib import Path
from typing import Any

import numpy as np

from throwopt.compiled import cache_dir, compile_library
from throwopt.robot.config import GRAVITY_MPS2

logger = logging.getLogger(__name__)

__all__ = ["ProblemKernel", "load_problem_kernel"]

_SOURCE_PATH = Path(__file__).with_name("kernel.c")
_FLAGS = ("-O2", "-fPIC", "-shared")
_LOCK = threading.Lock()
_LOADED: dict[tuple[str, str], ctypes.CDLL | None] = {}


class _Setup(ctypes.Structure):
    _fields_ = [
        ("P", ctypes.c_int),
        ("nq", ctypes.c_int),
        ("nb", ctypes.c_int),
        ("ny", ctypes.c_int),
        ("split", ctypes.c_int),
        ("n_hold", ctypes.c_int),
        ("push_pt", ctypes.c_int),
        ("rel_pt", ctypes.c_int),
        ("g0", ctypes.c_double),
        ("hold_pts", ctypes.c_void_p),
        ("G", ctypes.c_void_p),
        ("tau_limit", ctypes.c_void_p),
        ("effort", ctypes.c_void_p),
        ("gravity", ctypes.c_void_p),
        ("N", ctypes.c_int),
        ("h", ctypes.c_double),
        ("offset", ctypes.c_void_p),
        ("q_mid", ctypes.c_void_p),
        ("q_half", ctypes.c_void_p),
        ("dq_limit", ctypes.c_void_p),
        ("vel_scale", ctypes.c_void_p),
        ("point", ctypes.c_void_p),
        ("iw", ctypes.c_void_p),
        ("w", ctypes.c_void_p),
    ]


class ProblemKernel:
    """The compiled evaluation and chain rule of one discretisation (its constants bound once).

    Args:
        dll: The loaded library (:func:`load_problem_kernel`).
        problem: The :class:`~throwopt.planner.condensed.CondensedProblem` whose rows it
            computes (its linear maps, limits and scales are read once).
        point_library, point_name: The compiled point function's shared library and symbol
            (:func:`~throwopt.planner.condensed.point_function`, one point per call).
        ny: Outputs of the point function.
    """

    def __init__(
        self,
        dll: ctypes.CDLL,
        problem: Any,
        point_library: Path,
        point_name: str,
        ny: int,
    ) -> None:
        nq, N, R = problem.nq, problem.N, problem.R
        P, _, nb = problem._G.shape
        point_dll = ctypes.CDLL(str(point_library))
        work = getattr(point_dll, f"{point_name}_work")
        sizes = [ctypes.c_longlong() for _ in range(4)]
        work.restype = ctypes.c_int
        if work(*[ctypes.byref(v) for v in sizes]) != 0:
            raise RuntimeError(f"{point_name}_work failed")
        if getattr(point_dll, f"{point_name}_casadi_int_size")() != ctypes.sizeof(
            ctypes.c_longlong
        ):
            raise RuntimeError(f"{point_name} was generated with another casadi_int size")
        self._point_dll = point_dll  # kept loaded: the kernel calls into it
        # kept referenced: the C side holds their addresses
        keep = {
            "G": np.ascontiguousarray(problem._G, dtype=float),
            "hold": np.ascontiguousarray(problem.hold_points, dtype=np.intc),
            "tau": np.ascontiguousarray(problem.tau_limit, dtype=float),
            "effort": np.ascontiguousarray(problem._effort_scale, dtype=float),
            "gravity": np.ascontiguousarray(problem._gravity, dtype=float),
            "offset": np.ascontiguousarray(problem.point_offset, dtype=float),
            "q_mid": np.ascontiguousarray(problem._q_mid, dtype=float),
            "q_half": np.ascontiguousarray(problem._q_half, dtype=float),
            "dq_limit": np.ascontiguousarray(problem.dq_limit, dtype=float),
            "vel_scale": np.ascontiguousarray(problem._vel_scale, dtype=float),
            "iw": np.zeros(max(int(sizes[2].value), 1), dtype=np.int64),
            "w": np.zeros(max(int(sizes[3].value), 1)),
        }
        self._keep = keep
        self._scratch = np.zeros(3 * nq)
        self._z = np.zeros(3 * nq)
        point = ctypes.cast(getattr(point_dll, point_name), ctypes.c_void_p).value
        self._setup = _Setup(
            P,
            nq,
            nb,
            ny,
            3 * R,
            len(keep["hold"]),
            3 * (R - 1) + 2,
            3 * R,
            GRAVITY_MPS2,
            *(keep[k].ctypes.data for k in ("hold", "G", "tau", "effort", "gravity")),
            N,
            problem.h,
            *(keep[k].ctypes.data for k in ("offset", "q_mid", "q_half", "dq_limit")),
            keep["vel_scale"].ctypes.data,
            point,
            keep["iw"].ctypes.data,
            keep["w"].ctypes.data,
        )
        self._setup_ref = ctypes.byref(self._setup)
        self._jacobian = dll.throwopt_jacobian
        self._evaluate = dll.throwopt_evaluate
        self.N, self.nq, self.P, self.ny = N, nq, P, ny
        self.n_rows = P * nq + len(keep["hold"]) + 8
        self.n_c = self.n_rows + (2 * N) * nq
        self.n_r = N * nq + (N + 1) * nq
        self.n_cols = nb * nq
        self.n_effort = N * nq

    def evaluate(
        self, a: np.ndarray, x0: np.ndarray, v_target: np.ndarray, frame: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(X, c, r, y, jac)``: the node states ``(N + 1, 2 nq)``, every constraint row, the
        cost residuals, the point function's outputs ``(P, ny)`` and its Jacobians' column-major
        data, for the accelerations ``a`` ``(N, nq)`` [rad/s^2] from ``x0``."""
        a = np.ascontiguousarray(a, dtype=float)
        if a.shape != (self.N, self.nq):
            raise ValueError(f"a has shape {a.shape}, needs {(self.N, self.nq)}")
        x0 = np.ascontiguousarray(x0, dtype=float)
        v_target = np.ascontiguousarray(v_target, dtype=float)
        frame = np.ascontiguousarray(frame, dtype=float)
        X = np.empty((self.N + 1, 2 * self.nq))
        c, r = np.empty(self.n_c), np.empty(self.n_r)
        y = np.empty((self.P, self.ny))
        jac = np.empty(self.P * self.ny * 3 * self.nq)
        status = self._evaluate(
            self._setup_ref,
            *(ctypes.c_void_p(v.ctypes.data) for v in (a, x0, v_target, frame, X, c, r, y, jac)),
            ctypes.c_void_p(self._z.ctypes.data),
        )
        if status != 0:
            raise RuntimeError(f"the point function returned {status}")
        return X, c, r, y, jac

    def jacobian(
        self, y: np.ndarray, jac: np.ndarray, frame: np.ndarray, C: np.ndarray, Jr: np.ndarray
    ) -> None:
        """Fill ``C[:n_rows]`` (row-major, at least ``n_rows`` rows) and ``Jr``
        ``(n_effort, n_cols)`` from the point function's outputs ``y`` ``(P, ny)`` and its
        Jacobians' column-major data ``jac``, for the release ``frame`` ``[e1; e2; d]``."""
        y = np.ascontiguousarray(y, dtype=float)
        jac = np.ascontiguousarray(jac, dtype=float)
        frame = np.ascontiguousarray(frame, dtype=float)
        for name, array in (("C", C), ("Jr", Jr)):
            if not (array.flags.c_contiguous and array.dtype == np.float64):
                raise ValueError(f"{name} must be C-contiguous float64")
        if C.shape[0] < self.n_rows or C.shape[1] != self.n_cols:
            raise ValueError(f"C has shape {C.shape}, needs ({self.n_rows}+, {self.n_cols})")
        if Jr.shape != (self.n_effort, self.n_cols):
            raise ValueError(f"Jr has shape {Jr.shape}, needs ({self.n_effort}, {self.n_cols})")
        self._jacobian(
            self._setup_ref,
            ctypes.c_void_p(y.ctypes.data),
            ctypes.c_void_p(jac.ctypes.data),
            ctypes.c_void_p(frame.ctypes.data),
            ctypes.c_void_p(C.ctypes.data),
            ctypes.c_void_p(Jr.ctypes.data),
            ctypes.c_void_p(self._scratch.ctypes.data),
        )


def load_problem_kernel(
    *, directory: Path | None = None, compiler: str = "gcc"
) -> ctypes.CDLL | None:
    """The compiled library (built on first use on a machine, then loaded from the cache; once
    per process), or ``None`` with a warning when it cannot be built."""
    directory = directory or cache_dir()
    key = (str(directory), compiler)
    with _LOCK:
        if key not in _LOADED:
            _LOADED[key] = _build(directory, compiler)
        return _LOADED[key]


def _build(directory: Path, compiler: str) -> ctypes.CDLL | None:
    library, _ = compile_library(
        "throwopt_problem",
        _SOURCE_PATH.read_bytes(),
        directory=directory,
        compiler=compiler,
        flags=_FLAGS,
        timeout_s=120.0,
        fallback="the fast path's Jacobians run in numpy (slower)",
    )
    if library is None:
        return None
    try:
        dll = ctypes.CDLL(str(library))
    except OSError as exc:
        logger.warning("loading %s failed (%s): the Jacobians run in numpy", library, exc)
        return None
    dll.throwopt_jacobian.restype = ctypes.c_int
    dll.throwopt_evaluate.restype = ctypes.c_int
    return dll
