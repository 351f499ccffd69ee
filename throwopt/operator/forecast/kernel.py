"""The throw forecast's compiled kernel: the ``"chain"`` forecast, its fallbacks (the hand
path, :mod:`~throwopt.operator.forecast.line`, the swing-twist ``"arm"`` forecast,
:mod:`~throwopt.operator.forecast.arm`, and the speed bell, ``"grid"``,
:mod:`~throwopt.operator.forecast.grid`), the constant-acceleration baseline and the first
forecast's elbow check as plain C, one call each; and the forecast frame in one call
(``select_kernel.c``: the chain, the hand-over to its fallbacks of
:class:`~throwopt.operator.forecast.forecaster.Forecaster`, the error bounds of
:mod:`~throwopt.operator.forecast.bounds` and, on a first forecast's frame, the elbow check
and the baseline), and the hand's causal velocity of every frame
(``velocity_kernel.c``, :func:`throwopt.operator.velocity.fit_hand` bit for bit).

:class:`throwopt.operator.intent.ThrowDetector` runs the default forecast
(``forecast_method="chain"``, one clock) on the frame a throw is detected and on a few refit
frames. In numpy it costs 0.6-1.7 ms (one clock; with the two coupled clocks), far above the
50 us per-frame budget at 240 Hz; here one call costs about 27-30 us of thread time on a
loaded 2-core VM (the chain, its hand-over and the bounds together). ``kernel.c``, shipped beside this
module as package data, holds the same algorithm written as C loops over the detector's ring
buffers (read in place, no copy): the selection of the samples and of the anchor, the swing
plane, the chain's joint angles, the clock fits (coarse grid and zooms, closed-form
least-squares end points, priors), the prediction by forward kinematics, the fast-phase
direction and the peak already seen; the baseline; and the elbow check the first forecast
waits for. It is a transliteration of :func:`throwopt.operator.forecast.chain.chain_forecast`
and its :func:`~throwopt.operator.forecast.chain.fit_clock` and
:func:`~throwopt.operator.forecast.lagged.fit_lagged_clocks` (the two coupled clocks: their
coarse level from the one-clock grid's per-point sums, their zooms on the same vectorised grid
function, the pairs whose costs alone reach the best total skipped),
:func:`throwopt.operator.forecast.baseline.constant_acceleration_forecast` and
:meth:`throwopt.operator.forecast.forecaster.Forecaster.is_extension_started`, operation for
operation in the same order where the rounding matters (sums run sequentially instead of
numpy's pairwise order, the pitch's and roll's sine and cosine come from the direction itself,
``x**3`` is ``x * x * x``, the prediction's sines and cosines are fdlibm's polynomials four
steps at a time, within an ulp of libm's: all equal to rounding), so its results agree with
the numpy reference's to about 1e-13
(``tests/test_forecast_kernel.py`` compares them on seeded synthetic throws). The fallbacks
are transliterations of :func:`throwopt.operator.forecast.line.line_forecast` (``call_line``:
its grid fit four points a time, the bow's F test by the closed-form least squares) and of
:func:`throwopt.operator.forecast.arm.arm_forecast` (``call_arm``, in ``arm_kernel.c``: the
swing-twist coordinates, the grid four points a time multiplying by ``1 / T`` where numpy
divides, the prediction's directions computed once where the arm stays put) and of
:func:`throwopt.operator.forecast.grid.grid_forecast` (``call_grid``, in ``arm_kernel.c``),
equal to them to ~1e-13 (``tests/test_forecast_fallback_kernel.py``). The numpy code stays the reference
(``DetectorConfig.compiled_forecast=False``) and runs whenever the kernel is not available.

**Calls.** Each entry point takes one argument, a context of pointers resolved once per detector
(:class:`BoundKernel`): the rings, the settings, a small input/output array written and read
through a memoryview, and a preallocated scratch block (the kernel allocates nothing). A
``ctypes`` call with one ready argument costs about 0.6 us. :meth:`BoundKernel.warm` runs the
same code with one grid row per level on the newest 12 arm samples (a few us) on a frame
before a first forecast, so that the forecast finds its code and data in the caches.

**Speed.** The clock fit's grid points are evaluated four at a time, as the lanes of one
vector (GCC vector extensions), each lane performing the scalar operations in order: the
results are bitwise those of one point at a time. On x86-64 the grid's function also has an
AVX2 clone (``target_clones``, chosen at load time by the CPU; no FMA, so the same roundings).
The prediction evaluates four steps at a time the same way, with its own sine and cosine
(Cody-Waite reduction by pi / 2 in three parts, fdlibm's ``__kernel_sin`` and
``__kernel_cos`` polynomials: within an ulp of libm's, a sixth of their cost). The two clocks'
zooms fit only their own two angles, take ``exp`` once per grid row and their points' prior
and coupling terms four lanes at a time.

**Building.** The first use on a machine compiles the C files, joined as one unit, with
``gcc -O3`` (about 0.5 s)
into the cache directory of :func:`throwopt.compiled.cache_dir`, keyed by the SHA-256 of
source and flags; later processes load the shared library with :mod:`ctypes` in about a
millisecond. Processes racing to compile write to private names and rename atomically. Without a
compiler (or when it fails) :func:`load_kernel` logs a warning and returns None: the detector
then runs the numpy reference (correct, only slower).

**Layouts.** The rings are ``(width, capacity)`` C-contiguous float64 arrays (column ``k`` of
ring slot ``i`` at ``data[k, i]``), with the slot of the next write (``head``) and the number of
valid slots (``count``): the arm ring's 10 columns ``t, shoulder xyz, elbow xyz, hand xyz``
(recording frame), the history ring's 11 columns ``t, speed, v xyz, a xyz, p xyz``. The chain's
settings are one float64 vector in the order of :data:`PARAMETERS` followed by the coarse
grid's log-durations (``grid_size`` values) and phases (``grid_size`` values), the zoom
offsets (7 values), :data:`LAGGED_PARAMETERS`, :data:`LINE_PARAMETERS`, :data:`ARM_PARAMETERS`
and the swing-twist grid (its durations, their prior terms and its onsets),
:data:`GRID_PARAMETERS` and the speed bell's grid (durations, prior terms, phases),
:data:`SELECT_PARAMETERS` and the error-bound tables of the :data:`METHODS`:
:func:`kernel_parameters` (:mod:`throwopt.operator.forecast.settings`).
"""

from __future__ import annotations

import ctypes
import logging
import math
import threading
from collections.abc import MutableSequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, cast

import numpy as np

from throwopt.compiled import cache_dir, load_library
from throwopt.operator.forecast.settings import (
    ARM_PARAMETERS,
    BOUND_KNOTS,
    GRID_DURATIONS,
    GRID_PARAMETERS,
    GRID_PHASES,
    LAGGED_PARAMETERS,
    LINE_PARAMETERS,
    METHODS,
    PARAMETERS,
    SELECT_PARAMETERS,
    kernel_parameters,
)

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = [
    "ARM_PARAMETERS",
    "GRID_PARAMETERS",
    "LAGGED_PARAMETERS",
    "LINE_PARAMETERS",
    "METHODS",
    "PARAMETERS",
    "SELECT_PARAMETERS",
    "BoundKernel",
    "ForecastKernel",
    "kernel_parameters",
    "load_kernel",
]

#: The kernel's C source, shipped beside this module: ``kernel.c`` (the chain, the hand path,
#: the baseline, the elbow check), ``arm_kernel.c`` (the swing-twist forecast, the speed bell)
#: ``select_kernel.c`` (the issued forecast: the fallbacks, the error bounds) and
#: ``velocity_kernel.c`` (the hand's causal velocity), one unit.
_SOURCE = "".join(
    resources.files("throwopt.operator.forecast").joinpath(name).read_text(encoding="ascii")
    for name in ("kernel.c", "arm_kernel.c", "select_kernel.c", "velocity_kernel.c")
)

#: ``-fno-math-errno``: ``sqrt`` as the instruction (in vector loops too), the same IEEE
#: result; no FMA contraction, no fast math: the reference's roundings.
_FLAGS = ("-O3", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math", "-fno-math-errno")


@dataclass(frozen=True, slots=True)
class ForecastKernel:
    """The loaded kernel.

    Attributes:
        library: Path of the shared library.
        compile_s: Seconds spent compiling in this process (0 when loaded from the cache).
    """

    library: Path
    compile_s: float
    _dll: ctypes.CDLL

    def bind(
        self,
        arm: np.ndarray,
        history: np.ndarray,
        parameters: np.ndarray,
        hand: np.ndarray | None = None,
    ) -> BoundKernel:
        """Calls on these buffers (the detector's rings and its settings, see the module
        docstring; ``hand``: the hand ring, for :meth:`BoundKernel.velocity`), kept alive by
        the returned object."""
        return BoundKernel(self, arm, history, parameters, hand)


class BoundKernel:
    """The kernel's calls on one detector's ring buffers. Each call is one ctypes call with one
    argument (a context of pointers resolved once): the inputs go through a small shared
    array, written through a memoryview (tens of ns per value)."""

    __slots__ = (
        "_arm",
        "_arm_call",
        "_baseline",
        "_chain",
        "_ctx",
        "_ctx_arg",
        "_first",
        "_grid_call",
        "_hand",
        "_history",
        "_io",
        "_io_mv",
        "_io_view",
        "_issue",
        "_line",
        "_par",
        "_scratch",
        "_velocity",
        "_warm",
    )

    def __init__(
        self,
        kernel: ForecastKernel,
        arm: np.ndarray,
        history: np.ndarray,
        parameters: np.ndarray,
        hand: np.ndarray | None = None,
    ) -> None:
        rings = [("arm", arm, 10), ("history", history, 11)]
        if hand is not None:
            rings.append(("hand", hand, 4))
        for name, array, width in rings:
            if array.dtype != np.float64 or array.ndim != 2 or array.shape[0] != width:
                raise ValueError(
                    f"{name} ring: expected float64 ({width}, capacity), got "
                    f"{array.dtype} {array.shape}"
                )
            if not array.flags.c_contiguous:
                raise ValueError(f"{name} ring: expected a C-contiguous array")
        self._arm = arm
        self._history = history
        self._hand = hand
        self._par = np.ascontiguousarray(parameters, dtype=np.float64)
        grid_size = int(self._par[14]) if self._par.size > 14 else 0
        head = len(PARAMETERS) + 2 * grid_size + 7 + len(LAGGED_PARAMETERS) + len(LINE_PARAMETERS)
        arm_size = int(self._par[head]) if self._par.size > head else 0
        expected = (
            head
            + len(ARM_PARAMETERS)
            + 2 * arm_size
            + arm_size * arm_size
            + len(GRID_PARAMETERS)
            + 2 * GRID_DURATIONS
            + GRID_PHASES
            + len(SELECT_PARAMETERS)
            + len(METHODS) * (1 + 3 * BOUND_KNOTS)
        )
        if self._par.size != expected:
            raise ValueError(
                f"parameters: expected {expected} values (PARAMETERS, 2 x grid_size={grid_size}"
                f" grid values, 7 zoom offsets, LAGGED_PARAMETERS, LINE_PARAMETERS,"
                f" ARM_PARAMETERS and the arm grid of {arm_size}, GRID_PARAMETERS and its"
                f" grid, SELECT_PARAMETERS and the bound tables), got {self._par.size}"
            )
        # scratch for the kernel (see the C source): the chain's 26 values per arm sample, about
        # 30 per grid point (the one-clock fit and the coupled clocks) and 8 per step of each of
        # its two predictions, or the baseline's 5 per observed and predicted sample; a margin
        # of 4 more per point (a kernel that runs out returns -1, never writes past the end)
        horizon_steps = int(self._par[12])
        search_steps = math.ceil(self._par[0] / 0.0025)
        max_points = max(grid_size * grid_size, 49) + 8
        size = max(
            26 * arm.shape[1] + 8 + 32 * max_points + 16 * (horizon_steps + search_steps + 8),
            5 * (history.shape[1] + horizon_steps + 1),
            # the hand path: 12 per history row, 8 per step of its prediction
            12 * history.shape[1] + 8 * (horizon_steps + history.shape[1] + 8) + 16,
        )
        self._scratch = np.full(size, 0.0)  # written now: no page faults on the first call
        self._io = np.zeros(80)
        self._io_view = cast(MutableSequence[float], self._io.data)  # float items
        self._io_mv = self._io.data  # the same, for tolist() reads
        self._ctx = np.array(
            [
                arm.ctypes.data,
                arm.shape[1],
                history.ctypes.data,
                history.shape[1],
                self._par.ctypes.data,
                self._io.ctypes.data,
                self._scratch.ctypes.data,
                self._scratch.size,
                hand.ctypes.data if hand is not None else 0,
                hand.shape[1] if hand is not None else 0,
            ],
            dtype=np.uint64,
        )
        self._ctx_arg = ctypes.c_void_p(self._ctx.ctypes.data)
        self._chain = kernel._dll.call_chain
        self._baseline = kernel._dll.call_baseline
        self._first = kernel._dll.call_first
        self._warm = kernel._dll.call_warm
        self._line = kernel._dll.call_line
        self._arm_call = kernel._dll.call_arm
        self._grid_call = kernel._dll.call_grid
        self._issue = kernel._dll.call_forecast
        self._velocity = kernel._dll.call_velocity

    def _run(self, function: Any) -> int:
        """Call one of the kernel's entry points on this context; its status (>= 0)."""
        status = int(function(self._ctx_arg))
        if status < 0:
            raise RuntimeError("the forecast kernel's scratch is too small (a bug)")
        return status

    def _rings(
        self, t_now: float, arm_head: int, arm_count: int, hist_head: int, hist_count: int
    ) -> MutableSequence[float]:
        """The call's time and the rings' heads and counts in the io block; the block."""
        io = self._io_view
        io[0] = t_now
        io[1] = arm_head
        io[2] = arm_count
        io[3] = hist_head
        io[4] = hist_count
        return io

    def chain(
        self, t_now: float, arm_head: int, arm_count: int, hist_head: int, hist_count: int
    ) -> tuple[float, ...] | None:
        """The chain forecast at ``t_now`` [s]: ``(rms_rad, duration_s, peak_speed_mps,
        t_peak_s, azimuth_deg, elevation_deg, n_samples)``, or None when the samples cannot
        support it (too few, a segment without length)."""
        self._rings(t_now, arm_head, arm_count, hist_head, hist_count)
        status = self._run(self._chain)
        return self.last_chain(status)

    def last_chain(self, status: int = 1) -> tuple[float, ...] | None:
        """The result of the last chain forecast (of :meth:`chain` or :meth:`first`)."""
        return tuple(self._io_view[10:20]) if status else None

    def velocity(
        self, t_now: float, head: int, count: int, window_s: float, min_samples: int
    ) -> list[float] | None:
        """:func:`throwopt.operator.velocity.fit_hand` on the hand ring (bound with ``hand``;
        its ``head`` and ``count``) at ``t_now`` [s], equal to it bit for bit: ``[vx, vy, vz,
        ax, ay, az, px, py, pz]``, or None (no estimate, or no hand ring)."""
        io = self._io_view
        io[64] = t_now
        io[65] = head
        io[66] = count
        io[67] = window_s
        io[68] = min_samples
        if not self._velocity(self._ctx_arg):
            return None
        return cast(list[float], self._io_mv[70:79].tolist())

    def issue(
        self, t_now: float, arm_head: int, arm_count: int, hist_head: int, hist_count: int
    ) -> list[float]:
        """The forecast the detector issues at ``t_now`` [s] with ``forecast_method="chain"``
        in one call (``select_kernel.c``: the chain, its fallbacks, the error bounds):
        :meth:`results`."""
        io = self._io_view
        io[0] = t_now
        io[1] = arm_head
        io[2] = arm_count
        io[3] = hist_head
        io[4] = hist_count
        if self._issue(self._ctx_arg) < 0:
            raise RuntimeError("the forecast kernel's scratch is too small (a bug)")
        return cast(list[float], self._io_mv[10:58].tolist())

    def issue_first(
        self,
        t_now: float,
        arm_head: int,
        arm_count: int,
        hist_head: int,
        hist_count: int,
        since_s: float = 0.0,
        min_extension_deg: float = math.nan,
        warm: int = 0,
        is_path_only: bool = False,
        due_leads: tuple[float, float] | None = None,
    ) -> list[float]:
        """:meth:`first` with the chain, the baseline and the forecast issued on that chain
        (``select_kernel.c``) in one call: :meth:`results` (the decision at 16). With
        ``warm`` 1, :meth:`warm` instead (the elbow's flexions since ``since_s``; never due),
        read through this same code; 2: no work (the last call's results, never due).
        ``is_path_only``: for a first forecast that may only be issued if it is the hand
        path's (the detector's wait for the elbow): the chain's one clock only
        (``chain_clocks=0``; the coupled clocks do not change whether the chain is chosen),
        so that a chain chosen is not issued and costs a third less; results not to be
        issued on. ``due_leads`` ``(lo, hi)`` [s]: the same where the chain's one clock puts
        its peak not ``lo < t_peak - t_now <= hi`` ahead (a first forecast the detector's
        gate would not pass), only with ``chain_two_clock_speed_weight=0`` (else the coupled
        clocks may move the peak's time into the window): :attr:`is_partial` says whether
        the coupled clocks were left out."""
        io = self._io_view
        io[0] = t_now
        io[1] = arm_head
        io[2] = arm_count
        io[3] = hist_head
        io[4] = hist_count
        io[5] = since_s
        if warm:
            io[6] = 16 if warm == 1 else 32
            io[7] = 0.0
        else:
            mode = 78 if is_path_only else 14
            if due_leads is not None:
                mode += 128
                io[8], io[9] = due_leads
            is_checked = min_extension_deg == min_extension_deg
            io[6] = mode + 1 if is_checked else mode
            io[7] = min_extension_deg if is_checked else 0.0
        if self._first(self._ctx_arg) < 0:
            raise RuntimeError("the forecast kernel's scratch is too small (a bug)")
        return cast(list[float], self._io_mv[10:58].tolist())

    @property
    def is_partial(self) -> bool:
        """Whether the last :meth:`issue_first` left the chain's coupled clocks out
        (``is_path_only``, ``due_leads``): its forecast is then not to be issued."""
        return self._io_view[58] != 0.0

    def results(self) -> list[float]:
        """The io block's outputs ``io[10..57]`` of the last call, in one read: the chain
        (0-9), the baseline (10-13), :meth:`first`'s decision (16), the statuses of the chain
        and the baseline (17, 18) and the issued forecast (38-47: the method code of
        :data:`METHODS`, -1 when the kernel has none (the speed bell without history), then
        peak_speed_mps, t_peak_s, azimuth_deg, elevation_deg, duration_s, n_samples,
        speed_error_bound, azimuth_error_bound_deg, fit_rms_deg)."""
        return cast(list[float], self._io_mv[10:58].tolist())

    def line(
        self, t_now: float, arm_head: int, arm_count: int, hist_head: int, hist_count: int
    ) -> tuple[float, ...] | None:
        """The hand-path forecast at ``t_now`` [s]
        (:func:`throwopt.operator.forecast.line.line_forecast`): ``(peak_speed_mps, t_peak_s,
        azimuth_deg, elevation_deg, duration_s, n_samples, rms_m)``, or None when the samples
        cannot support it (fewer than 6 of the movement, no path)."""
        self._rings(t_now, arm_head, arm_count, hist_head, hist_count)
        status = self._run(self._line)
        return tuple(self._io_view[32:39]) if status else None

    def arm(
        self, t_now: float, arm_head: int, arm_count: int, hist_head: int, hist_count: int
    ) -> tuple[float, ...] | None:
        """The swing-twist forecast at ``t_now`` [s]
        (:func:`throwopt.operator.forecast.arm.arm_forecast`): ``(peak_speed_mps, t_peak_s,
        azimuth_deg, elevation_deg, duration_s, n_samples)``, or None when the samples cannot
        support it (too few, a segment without length, a straight elbow at the anchor)."""
        self._rings(t_now, arm_head, arm_count, hist_head, hist_count)
        status = self._run(self._arm_call)
        return tuple(self._io_view[40:46]) if status else None

    def grid(self, t_now: float, hist_head: int, hist_count: int) -> tuple[float, ...] | None:
        """The speed-bell forecast at ``t_now`` [s]
        (:func:`throwopt.operator.forecast.grid.grid_forecast`): ``(peak_speed_mps, t_peak_s,
        azimuth_deg, elevation_deg, duration_s, n_samples)``, or None with no history within
        ``horizon_s``."""
        io = self._io_view
        io[0] = t_now
        io[3] = hist_head
        io[4] = hist_count
        status = self._run(self._grid_call)
        return tuple(self._io_view[40:46]) if status else None

    def baseline(
        self, t_now: float, hist_head: int, hist_count: int
    ) -> tuple[float, float, float, float] | None:
        """The constant-acceleration baseline at ``t_now`` [s] (horizon and fast fraction from
        the parameters): ``(peak_speed_mps, t_peak_s, azimuth_deg, elevation_deg)``, or None
        with an empty history."""
        io = self._io_view
        io[0] = t_now
        io[3] = hist_head
        io[4] = hist_count
        status = self._run(self._baseline)
        return self.last_baseline(status)

    def last_baseline(self, status: int = 1) -> tuple[float, float, float, float] | None:
        """The result of the last baseline (of :meth:`baseline` or :meth:`first`)."""
        io = self._io_view
        return (io[20], io[21], io[22], io[23]) if status else None

    def first(
        self,
        t_now: float,
        arm_head: int,
        arm_count: int,
        hist_head: int,
        hist_count: int,
        *,
        since_s: float = 0.0,
        min_extension_deg: float = math.nan,
        chain: bool = True,
    ) -> tuple[bool, int, int]:
        """The frame a first forecast may be issued on, in one call: when ``min_extension_deg``
        is given, first the wait for the elbow (the newest arm row is this frame's and its
        flexion is at least that far [deg] below the largest since ``since_s`` [s]); if the
        forecast is due, the chain forecast (unless ``chain`` is False) and the baseline
        (:meth:`issue_first`: with the issued forecast too). Returns ``(due, chain status,
        baseline status)``; read the results with :meth:`last_chain` and
        :meth:`last_baseline`."""
        io = self._rings(t_now, arm_head, arm_count, hist_head, hist_count)
        io[5] = since_s
        check = min_extension_deg == min_extension_deg
        io[6] = (1 if check else 0) + (2 if chain else 0) + 4
        io[7] = min_extension_deg if check else 0.0
        status = self._run(self._first)
        return bool(status), int(io[27]), int(io[28])

    def warm(
        self, t_now: float, arm_head: int, arm_count: int, hist_head: int, hist_count: int
    ) -> tuple[int, int]:
        """Bring the forecast's code and data into the caches (a few us): the elbow check,
        the chain forecast (one row per grid level, on the newest arm samples), the baseline and
        the issued forecast's selection (no fallback runs) on the rings' samples.
        Returns ``(chain status, baseline status)`` like :meth:`first`; the results
        (of no use: read them with :meth:`last_chain` and :meth:`last_baseline` to warm the
        caller's code too) replace those of the previous call. A forecast made on a later
        frame then runs at its warm cost instead of paying for cache misses."""
        io = self._rings(t_now, arm_head, arm_count, hist_head, hist_count)
        io[5] = t_now - 0.05
        self._run(self._warm)
        return int(io[27]), int(io[28])


_LOCK = threading.Lock()
_LOADED: dict[tuple[str, str], ForecastKernel | None] = {}


def load_kernel(*, directory: Path | None = None, compiler: str = "gcc") -> ForecastKernel | None:
    """The compiled kernel (built on first use on a machine, then loaded from the cache; once
    per process), or None with a warning when it cannot be built (no compiler, or it fails)."""
    directory = directory or cache_dir()
    key = (str(directory), compiler)
    with _LOCK:
        if key not in _LOADED:
            _LOADED[key] = _build(directory, compiler)
        return _LOADED[key]


def _build(directory: Path, compiler: str) -> ForecastKernel | None:
    dll, library, compile_s = load_library(
        "throwopt_forecast",
        _SOURCE.encode(),
        directory=directory,
        compiler=compiler,
        flags=_FLAGS,
        libraries=("-lm",),
        timeout_s=120.0,
        fallback="the forecast runs in numpy (slower)",
    )
    if dll is None or library is None:
        return None
    for name in (
        "call_chain",
        "call_baseline",
        "call_first",
        "call_warm",
        "call_line",
        "call_arm",
        "call_grid",
        "call_forecast",
        "call_velocity",
    ):
        # no argtypes: the one argument is a ready c_void_p (the cheapest ctypes call)
        getattr(dll, name).restype = ctypes.c_int
    return ForecastKernel(library, compile_s, dll)
