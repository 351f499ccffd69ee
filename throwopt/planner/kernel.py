"""The fast path's evaluation and constraint Jacobian in compiled C: the rows of
:meth:`~throwopt.planner.condensed.CondensedProblem.evaluate` and the chain rule of
:meth:`~throwopt.planner.condensed.CondensedProblem.add_jacobians`, as plain loops.

``kernel.c`` (package data beside this module) holds four entry points. ``throwopt_evaluate``
rolls the frame accelerations out, forms the state at every point, calls the CasADi-generated
point function (:func:`~throwopt.planner.condensed.point_function`, compiled by
:mod:`throwopt.compiled`) once per point through its function pointer, and writes every
constraint row and cost residual, and the rows' largest and l1 violation; without Jacobians it
calls the point function's outputs alone
(:func:`~throwopt.planner.condensed.point_value_function`). Before and after the release point
it calls the parts of those functions with only the outputs the point's rows use
(:mod:`throwopt.planner.pointparts`): 0.078 ms for the 147 points of a 49-frame problem with the
Jacobians instead of 0.153, 0.034 without them instead of 0.040. ``throwopt_jacobian`` chains the point function's Jacobians (wrt ``z = (q, dq, ddq)``)
to the reduced unknowns, skipping the zeros of ``d z / d theta`` (a hat of the basis touches a
few frames). ``throwopt_samples`` forms a plan's states at its 1 ms samples and the frames'
points and their torques by the generated RNEA with or without the ball
(:func:`~throwopt.planner.condensed.rnea_split_functions`, :class:`SampleKernel`), and
``throwopt_within_limits`` says whether every sample is within the limits, for the planner's
sample check (:mod:`throwopt.planner.samples`). Measured on the 2-core VM for the 45-frame problem: an
evaluation 0.18-0.21 ms against numpy's 0.38, with its Jacobian 0.30 ms against 0.77-0.95 ms.

The loops compute the same rows in the same layout as the numpy code, summed in another order,
so the results agree to rounding (``tests/test_planner_kernel.py``). The numpy code stays the
reference: it runs with ``SqpOptions(compiled_kernel=False)``, without a compiler, and when
the point function runs in CasADi's virtual machine.

**Building.** As :mod:`throwopt.operator.forecast.kernel`: compiled with ``gcc -O2`` on first
use on a machine (about 0.3 s) into :func:`throwopt.compiled.cache_dir`, keyed by the source's
SHA-256, and loaded with :mod:`ctypes`; for the CPU it runs on (``-march=native``, keyed by
:func:`throwopt.compiled.cpu_identity` too; generic where that cannot be read); one library
for every discretisation (the sizes and constants are bound per discretisation in
:class:`ProblemKernel`). Without a compiler :func:`load_problem_kernel` returns ``None`` with a
warning.
"""

from __future__ import annotations

import ctypes
import logging
import threading
from pathlib import Path
from typing import Any

import numpy as np

from throwopt.compiled import cache_dir, load_library
from throwopt.robot.config import GRAVITY_MPS2

logger = logging.getLogger(__name__)

__all__ = ["ProblemKernel", "SampleKernel", "load_problem_kernel"]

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
        ("point_value", ctypes.c_void_p),
        ("n_c", ctypes.c_int),
        ("lo", ctypes.c_void_p),
        ("hi", ctypes.c_void_p),
        ("carried", ctypes.c_void_p),
        ("carried_value", ctypes.c_void_p),
        ("braking", ctypes.c_void_p),
        ("braking_value", ctypes.c_void_p),
    ]


def _load_point(library: Path, name: str) -> tuple[ctypes.CDLL, int, tuple[int, int]]:
    """A generated function's library, its entry point's address and its work sizes
    ``(iw, w)``."""
    point_dll = ctypes.CDLL(str(library))
    work = getattr(point_dll, f"{name}_work")
    sizes = [ctypes.c_longlong() for _ in range(4)]
    work.restype = ctypes.c_int
    if work(*[ctypes.byref(v) for v in sizes]) != 0:
        raise RuntimeError(f"{name}_work failed")
    if getattr(point_dll, f"{name}_casadi_int_size")() != ctypes.sizeof(ctypes.c_longlong):
        raise RuntimeError(f"{name} was generated with another casadi_int size")
    address = ctypes.cast(getattr(point_dll, name), ctypes.c_void_p).value
    if address is None:
        raise RuntimeError(f"{name} has no entry point")
    return point_dll, address, (int(sizes[2].value), int(sizes[3].value))


class ProblemKernel:
    """The compiled evaluation and chain rule of one discretisation (its constants bound once).

    Args:
        dll: The loaded library (:func:`load_problem_kernel`).
        problem: The :class:`~throwopt.planner.condensed.CondensedProblem` whose rows it
            computes (its linear maps, limits and scales are read once).
        point_library, point_name: The compiled point function's shared library and symbol
            (:func:`~throwopt.planner.condensed.point_function`, one point per call).
        ny: Outputs of the point function.
        value: The point function's outputs alone (library, symbol), if compiled.
        parts: The point function's parts for the carried and the braking points
            (:mod:`throwopt.planner.pointparts`), each ``(library, symbol)``: carried, its
            outputs alone, braking, its outputs alone; ``None``: the whole function at every
            point. The outputs-alone parts are used only with ``value``.
    """

    def __init__(
        self,
        dll: ctypes.CDLL,
        problem: Any,
        point_library: Path,
        point_name: str,
        ny: int,
        value: tuple[Path, str] | None = None,
        parts: tuple[tuple[Path, str], ...] | None = None,
    ) -> None:
        nq, N, R = problem.nq, problem.N, problem.R
        P, _, nb = problem._G.shape
        point_dll, point, (n_iw, n_w) = _load_point(point_library, point_name)
        # kept loaded: the kernel calls into them
        self._point_dlls = [point_dll]
        value_point = None
        if value is not None:
            value_dll, value_point, (v_iw, v_w) = _load_point(*value)
            self._point_dlls.append(value_dll)
            n_iw, n_w = max(n_iw, v_iw), max(n_w, v_w)
        #: whether :meth:`evaluate` can skip the Jacobians (``jacobians=False``)
        self.has_value = value_point is not None
        part_points: list[int | None] = [None] * 4
        for i, part in enumerate(parts or ()):
            if i % 2 and not self.has_value:
                continue  # no outputs-alone evaluation at the release point: none anywhere
            part_dll, part_points[i], (p_iw, p_w) = _load_point(*part)
            self._point_dlls.append(part_dll)
            n_iw, n_w = max(n_iw, p_iw), max(n_w, p_w)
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
            "lo": np.ascontiguousarray(problem._lo, dtype=float),
            "hi": np.ascontiguousarray(problem._hi, dtype=float),
            "iw": np.zeros(max(n_iw, 1), dtype=np.int64),
            "w": np.zeros(max(n_w, 1)),
        }
        self._keep = keep
        self._scratch = np.zeros(3 * nq)
        self._z = np.zeros(3 * nq)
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
            value_point,
            keep["lo"].size,
            keep["lo"].ctypes.data,
            keep["hi"].ctypes.data,
            *part_points,
        )
        self._setup_ref = ctypes.byref(self._setup)
        self._setup_address = ctypes.addressof(self._setup)
        self._z_address = self._z.ctypes.data
        self._scratch_address = self._scratch.ctypes.data
        self._jacobian = dll.throwopt_jacobian
        self._evaluate = dll.throwopt_evaluate
        self.N, self.nq, self.P, self.ny = N, nq, P, ny
        self.n_rows = P * nq + len(keep["hold"]) + 8
        self.n_c = self.n_rows + (2 * N) * nq
        # evaluate()'s buffers: the inputs a (N nq), x0 (2 nq), v_target (3), frame (9), and
        # the offsets of X, c, r, y and the two measures in its output block
        n_a, n_x = N * nq, N * nq + 2 * nq
        self._inputs = np.zeros(n_x + 12)
        base = self._inputs.ctypes.data
        self._input_addresses = (base, base + 8 * n_a, base + 8 * n_x, base + 8 * (n_x + 3))
        o_c = (N + 1) * 2 * nq
        o_r = o_c + self.n_c
        o_y = o_r + N * nq + (N + 1) * nq
        o_m = o_y + P * ny
        self._block_offsets = (o_c, o_r, o_y, o_m)
        self._block_size = o_m + 2
        if keep["lo"].size != self.n_c or keep["hi"].size != self.n_c:
            raise ValueError(f"bounds of {keep['lo'].size} rows, the kernel writes {self.n_c}")
        self.n_r = N * nq + (N + 1) * nq
        self.n_cols = nb * nq
        self.n_effort = N * nq

    def evaluate(
        self,
        a: np.ndarray,
        x0: np.ndarray,
        v_target: np.ndarray,
        frame: np.ndarray,
        *,
        jacobians: bool = True,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
        """``(X, c, r, y, jac, measures)``: the node states ``(N + 1, 2 nq)``, every constraint
        row, the cost residuals, the point function's outputs ``(P, ny)`` and its Jacobians'
        column-major data, for the accelerations ``a`` ``(N, nq)`` [rad/s^2] from ``x0``; and
        the rows' largest violation and their l1 violation (both in the rows' scale, NaN when a
        row is). Without ``jacobians`` (and with the outputs' own function, :attr:`has_value`)
        ``jac`` is ``None``: the point function's outputs alone cost about a fifth of the
        whole."""
        a = np.asarray(a, dtype=float)
        if a.shape != (self.N, self.nq):
            raise ValueError(f"a has shape {a.shape}, needs {(self.N, self.nq)}")
        # the inputs copied into one kept buffer, the outputs views of one new block: two
        # addresses to take instead of thirteen (each costs about a microsecond)
        np.concatenate(
            (a.reshape(-1), np.reshape(x0, -1), np.reshape(v_target, -1), np.reshape(frame, -1)),
            out=self._inputs,
        )
        block = np.empty(self._block_size)
        base = block.ctypes.data
        o_c, o_r, o_y, o_m = self._block_offsets
        jac = np.empty(self.P * self.ny * 3 * self.nq) if jacobians or not self.has_value else None
        status = self._evaluate(
            self._setup_address,
            *(self._input_addresses),
            base,
            base + 8 * o_c,
            base + 8 * o_r,
            base + 8 * o_y,
            None if jac is None else jac.ctypes.data,
            self._z_address,
            base + 8 * o_m,
        )
        if status != 0:
            raise RuntimeError(f"the point function returned {status}")
        X = block[:o_c].reshape(self.N + 1, 2 * self.nq)
        c, r = block[o_c:o_r], block[o_r:o_y]
        y = block[o_y:o_m].reshape(self.P, self.ny)
        measures = block[o_m:]
        return X, c, r, y, jac, measures

    def jacobian(
        self,
        y: np.ndarray,
        jac: np.ndarray,
        frame: np.ndarray,
        C: np.ndarray,
        Jr: np.ndarray,
        *,
        checked: bool = True,
    ) -> None:
        """Fill ``C[:n_rows]`` (row-major, at least ``n_rows`` rows) and ``Jr``
        ``(n_effort, n_cols)`` from the point function's outputs ``y`` ``(P, ny)`` and its
        Jacobians' column-major data ``jac``, for the release ``frame`` ``[e1; e2; d]``.

        Without ``checked`` the arrays are not converted or checked: for the buffers of this
        kernel's own :meth:`evaluate` and of ``jacobian_buffers``, whose layout is known."""
        if checked:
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
            if y.size != self.P * self.ny or jac.size != self.P * self.ny * 3 * self.nq:
                raise ValueError(
                    f"y ({y.size}) or jac ({jac.size}) do not fit P={self.P}, ny={self.ny}"
                )
        self._jacobian(
            self._setup_address,
            y.ctypes.data,
            jac.ctypes.data,
            frame.ctypes.data,
            C.ctypes.data,
            Jr.ctypes.data,
            self._scratch_address,
        )


class _SampleSetup(ctypes.Structure):
    _fields_ = [
        ("n", ctypes.c_int),
        ("nq", ctypes.c_int),
        ("N", ctypes.c_int),
        ("frame_of", ctypes.c_void_p),
        ("offset", ctypes.c_void_p),
        ("loaded", ctypes.c_void_p),
        ("rnea_loaded", ctypes.c_void_p),
        ("rnea_free", ctypes.c_void_p),
        ("iw", ctypes.c_void_p),
        ("w", ctypes.c_void_p),
    ]


class SampleKernel:
    """The states and RNEA torques at a plan's evaluated instants in compiled C
    (``throwopt_samples``): each instant's state on its frame's exact quadratic, its torque by
    the model with the ball or without it (one RNEA each, where the numpy path computes both).

    Args:
        dll: The loaded library (:func:`load_problem_kernel`).
        rnea_loaded, rnea_free: The compiled RNEA with and without the ball (library, symbol),
            ``z = [q; dq; ddq] -> tau``.
        nq: Joints.
    """

    def __init__(
        self, dll: ctypes.CDLL, rnea_loaded: tuple[Path, str], rnea_free: tuple[Path, str], nq: int
    ) -> None:
        if nq > 16:
            raise ValueError(f"the sample kernel handles up to 16 joints, not {nq}")
        loaded_dll, loaded, (l_iw, l_w) = _load_point(*rnea_loaded)
        free_dll, free, (f_iw, f_w) = _load_point(*rnea_free)
        self._dlls = (loaded_dll, free_dll)  # kept loaded: the kernel calls into them
        self._iw = np.zeros(max(l_iw, f_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(l_w, f_w, 1))
        self._points = (loaded, free)
        self._samples = dll.throwopt_samples
        self._within = dll.throwopt_within_limits
        self._limits: tuple[object, tuple[np.ndarray, ...], tuple[int, ...]] | None = None
        self.nq = nq
        self._setups: dict[object, tuple[_SampleSetup, tuple[np.ndarray, ...]]] = {}

    def bind(
        self, key: object, N: int, frame_of: np.ndarray, offset_s: np.ndarray, loaded: np.ndarray
    ) -> None:
        """Bind one layout of instants under ``key``: each instant's frame (``N``: at rest at the
        end), its offset in that frame [s] and whether the ball is carried there."""
        arrays = (
            np.ascontiguousarray(frame_of, dtype=np.intc),
            np.ascontiguousarray(np.reshape(offset_s, -1), dtype=float),
            np.ascontiguousarray(loaded, dtype=np.intc),
        )
        setup = _SampleSetup(
            arrays[0].size,
            self.nq,
            N,
            *(a.ctypes.data for a in arrays),
            *self._points,
            self._iw.ctypes.data,
            self._w.ctypes.data,
        )
        self._setups[key] = (setup, arrays)  # the arrays stay referenced: C holds their addresses

    def samples(
        self, key: object, X: np.ndarray, A: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(q, dq, ddq, tau)``, each ``(n, nq)``, at the instants bound under ``key``, of node
        states ``X`` ``(N + 1, 2 nq)`` and frame accelerations ``A`` ``(N, nq)``."""
        setup, _ = self._setups[key]
        if X.shape != (setup.N + 1, 2 * self.nq) or A.shape != (setup.N, self.nq):
            raise ValueError(f"X {X.shape}, A {A.shape} do not fit N={setup.N}, nq={self.nq}")
        X = np.ascontiguousarray(X, dtype=float)
        A = np.ascontiguousarray(A, dtype=float)
        out = np.empty((4, setup.n, self.nq))
        q, dq, ddq, tau = out
        base, step = out.ctypes.data, 8 * setup.n * self.nq
        status = self._samples(
            ctypes.addressof(setup),
            X.ctypes.data,
            A.ctypes.data,
            *(base + i * step for i in range(4)),
        )
        if status != 0:
            raise RuntimeError(f"the sample kernel returned {status}")
        return q, dq, ddq, tau

    def within_limits(
        self,
        q: np.ndarray,
        dq: np.ndarray,
        tau: np.ndarray,
        limits: tuple[np.ndarray, ...],
        tol: float,
    ) -> bool:
        """Whether every row of ``q``, ``dq``, ``tau`` (each ``(n, nq)``) is within ``limits``
        ``(min_q, max_q, max_dq, max_tau)`` (each ``(nq,)``) with ``tol`` of slack: the test of
        :meth:`~throwopt.planner.samples.PlanSampler.limit_problem`, comparison for comparison
        (a NaN fails it)."""
        arrays = [np.ascontiguousarray(v, dtype=float) for v in (q, dq, tau)]
        n = arrays[0].shape[0]
        if any(v.shape != (n, self.nq) for v in arrays):
            raise ValueError(f"samples of shapes {[v.shape for v in arrays]}, nq={self.nq}")
        if self._limits is None or self._limits[0] is not limits:
            bounds = tuple(np.ascontiguousarray(v, dtype=float) for v in limits)
            if len(bounds) != 4 or any(b.shape != (self.nq,) for b in bounds):
                raise ValueError(f"limits of shapes {[b.shape for b in bounds]}, nq={self.nq}")
            # kept for the same tuple (a planner's sampler passes its own every time)
            self._limits = (limits, bounds, tuple(b.ctypes.data for b in bounds))
        return bool(
            self._within(n, self.nq, *(v.ctypes.data for v in arrays), *self._limits[2], tol)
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
    dll, _, _ = load_library(
        "throwopt_problem",
        _SOURCE_PATH.read_bytes(),
        directory=directory,
        compiler=compiler,
        flags=_FLAGS,
        timeout_s=120.0,
        fallback="the fast path's Jacobians run in numpy (slower)",
        native=True,
    )
    if dll is None:
        return None
    dll.throwopt_jacobian.restype = ctypes.c_int
    dll.throwopt_jacobian.argtypes = [ctypes.c_void_p] * 7
    dll.throwopt_evaluate.restype = ctypes.c_int
    # addresses as plain integers (ProblemKernel.evaluate)
    dll.throwopt_evaluate.argtypes = [ctypes.c_void_p] * 12
    dll.throwopt_samples.restype = ctypes.c_int
    dll.throwopt_samples.argtypes = [ctypes.c_void_p] * 7
    dll.throwopt_within_limits.restype = ctypes.c_int
    dll.throwopt_within_limits.argtypes = [
        ctypes.c_int,
        ctypes.c_int,
        *([ctypes.c_void_p] * 7),
        ctypes.c_double,
    ]
    return dll
