"""The throw forecast's compiled kernel: the ``"chain"`` forecast, its fallbacks (the hand
path, :mod:`~throwopt.operator.forecast.line`, the swing-twist ``"arm"`` forecast,
:mod:`~throwopt.operator.forecast.arm`, and the speed bell, ``"grid"``,
:mod:`~throwopt.operator.forecast.grid`), the constant-acceleration baseline and the first
forecast's elbow check as plain C, one call each (or one call for the chain, the baseline and
the elbow check on the first forecast's frame).

:class:`throwopt.operator.intent.ThrowDetector` runs the default forecast
(``forecast_method="chain"``, one clock) on the frame a throw is detected and on a few refit
frames. In numpy it costs 0.6-1.7 ms (one clock; with the two coupled clocks), far above the
50 us per-frame budget at 240 Hz; here it costs 10-20 us. ``kernel.c``, shipped beside this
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
``x**3`` is ``x * x * x``: all equal to rounding), so its results agree with the numpy
reference's to about 1e-13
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
same code with one grid row per level (a few us) on a frame before a first forecast, so that
the forecast finds its code and data in the caches.

**Speed.** The clock fit's grid points are evaluated four at a time, as the lanes of one
vector (GCC vector extensions), each lane performing the scalar operations in order: the
results are bitwise those of one point at a time. On x86-64 the grid's function also has an
AVX2 clone (``target_clones``, chosen at load time by the CPU; no FMA, so the same roundings).
The prediction computes the chain's directions once for the steps before the onset and after
the end (where the angles do not move).

**Building.** The first use on a machine compiles ``kernel.c`` and ``arm_kernel.c``, joined
as one unit, with ``gcc -O3`` (about 0.5 s)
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
:data:`GRID_PARAMETERS` and the speed bell's grid (durations, prior terms, phases):
:func:`kernel_parameters`.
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

from throwopt.compiled import cache_dir, compile_library
from throwopt.operator.config import DetectorConfig
from throwopt.operator.forecast.arm import ArmGrid
from throwopt.operator.forecast.chain import ChainGrid
from throwopt.operator.forecast.lagged import (
    LAG_PRIOR_S,
    LAG_SIGMA_S,
    LOG_RATIO_SIGMA,
    RATIO_PRIOR,
)

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = [
    "ARM_PARAMETERS",
    "GRID_PARAMETERS",
    "LAGGED_PARAMETERS",
    "LINE_PARAMETERS",
    "PARAMETERS",
    "BoundKernel",
    "ForecastKernel",
    "kernel_parameters",
    "load_kernel",
]

#: The chain settings' order in the parameter vector (then the coarse grid and the zoom offsets).
PARAMETERS = (
    "arm_search_s",  # the anchor is sought this far back [s]
    "arm_pre_s",  # the fit starts this long before the anchor [s]
    "sin_min_swing",  # sin(chain_min_swing_deg)
    "forward_azimuth_rad",  # the swing plane's azimuth below that swing [rad]
    "sigma_rad",  # arm_angle_sigma_rad
    "elbow_end",  # the elbow-end prior's mean over sigma_rad
    "elbow_end_sigma",  # its standard deviation over sigma_rad
    "log_prior_duration",  # ln arm_prior_duration_s
    "log_duration_sigma",  # arm_log_duration_sigma
    "log_step",  # the coarse grid's ln-duration spacing
    "phase_step",  # the coarse grid's phase spacing
    "zoom_steps",  # chain_zoom_steps (an integer)
    "horizon_steps",  # round(horizon_s / 2.5 ms) (an integer)
    "fast_fraction",  # the fast phase: speed >= this fraction of the peak
    "grid_size",  # chain_grid_size (an integer)
    "horizon_s",  # the baseline's horizon [s]
)
#: The coupled two-clock settings' order after the zoom offsets
#: (:mod:`throwopt.operator.forecast.lagged`).
LAGGED_PARAMETERS = (
    "chain_clocks",  # 1: one clock; 0: the coupled clocks' direction when preferred; 2: always
    "lag_prior_s",  # LAG_PRIOR_S
    "lag_sigma_s",  # LAG_SIGMA_S
    "log_ratio_prior",  # ln RATIO_PRIOR
    "log_ratio_sigma",  # LOG_RATIO_SIGMA
    "chain_two_clock_ratio",  # the one-clock RMS over the coupled one the direction needs
    "chain_max_rms_rad",  # radians(chain_max_rms_deg): above it (one clock) no coupled fit
)

#: The hand-path settings' order after :data:`LAGGED_PARAMETERS`
#: (:mod:`throwopt.operator.forecast.line`).
LINE_PARAMETERS = (
    "line_start_fraction",  # the movement starts where the hand was last slower than this
    "line_position_sigma_m",  # the positions' residual scale [m]
    "line_bow_ridge",  # (line_position_sigma_m / line_bow_sigma_m)^2 (0 without a bow)
    "line_bow_min_f",  # the F statistic the bow needs
    "cos_elbow_end",  # cos(arm_elbow_end_deg): the path-end prior's reach
    "cos_elbow_end_spread",  # cos(arm_elbow_end_deg + arm_elbow_end_sigma_deg): its spread
    "has_bow",  # 1 when line_bow_sigma_m > 0
    "line_min_samples",  # an integer
    "line_min_span_s",  # or at least 4 samples over this span [s]
)

#: The swing-twist settings' order after :data:`LINE_PARAMETERS`
#: (:mod:`throwopt.operator.forecast.arm`), then the grid's durations, their log-duration prior
#: terms and its onsets (``arm_grid_size``, ``arm_grid_size``, ``arm_grid_size`` squared values).
ARM_PARAMETERS = (
    "arm_grid_size",  # an integer
    "arm_elbow_end_deg",  # the elbow-end prior [deg]
    "arm_elbow_end_sigma_deg",  # its standard deviation [deg]
)

#: The speed-bell settings' order after the swing-twist grid
#: (:mod:`throwopt.operator.forecast.grid`), then its 20 durations, their 20 log-duration prior
#: terms and its 18 phases.
GRID_PARAMETERS = (
    "fit_window_s",  # the speed estimates of this last stretch are fitted [s]
    "grid_steps",  # round(horizon_s * 400): the prediction's 2.5 ms steps (an integer)
    "max_turn_rad",  # radians(max_turn_deg)
)
#: The speed-bell grid's durations and phases (:func:`throwopt.operator.forecast.grid.grid_forecast`).
_GRID_DURATIONS, _GRID_PHASES = 20, 18

#: The kernel's C source, shipped beside this module: ``kernel.c`` (the chain, the hand path,
#: the baseline, the elbow check) and ``arm_kernel.c`` (the swing-twist forecast), one unit.
_SOURCE = "".join(
    resources.files("throwopt.operator.forecast").joinpath(name).read_text(encoding="ascii")
    for name in ("kernel.c", "arm_kernel.c")
)


def kernel_parameters(
    config: DetectorConfig, grid: ChainGrid, arm_grid: ArmGrid | None = None
) -> np.ndarray:
    """The compiled forecasts' settings (:data:`PARAMETERS` order, then the coarse grid's
    log-durations and phases and the zoom offsets), derived from ``config`` and its chain grid
    exactly as the numpy reference derives them."""
    log_t, phases = grid.log_durations, grid.phases
    sigma = config.arm_angle_sigma_rad
    head = [
        config.arm_search_s,
        config.arm_pre_s,
        math.sin(math.radians(config.chain_min_swing_deg)),
        math.radians(config.forward_azimuth_deg),
        sigma,
        math.radians(config.arm_elbow_end_deg) / sigma,
        math.radians(config.arm_elbow_end_sigma_deg) / sigma,
        math.log(config.arm_prior_duration_s),
        config.arm_log_duration_sigma,
        float(log_t[1] - log_t[0]),
        float(phases[1] - phases[0]),
        float(config.chain_zoom_steps),
        float(round(config.horizon_s / 0.0025)),
        config.fast_fraction,
        float(config.chain_grid_size),
        config.horizon_s,
    ]
    has_bow = config.line_bow_sigma_m > 0.0
    line = [
        config.line_start_fraction,
        config.line_position_sigma_m,
        (config.line_position_sigma_m / config.line_bow_sigma_m) ** 2 if has_bow else 0.0,
        config.line_bow_min_f,
        math.cos(math.radians(config.arm_elbow_end_deg)),
        math.cos(math.radians(config.arm_elbow_end_deg + config.arm_elbow_end_sigma_deg)),
        1.0 if has_bow else 0.0,
        float(config.line_min_samples),
        config.line_min_span_s,
    ]
    lagged = [
        float(config.chain_clocks),
        LAG_PRIOR_S,
        LAG_SIGMA_S,
        math.log(RATIO_PRIOR),
        LOG_RATIO_SIGMA,
        config.chain_two_clock_ratio,
        math.radians(config.chain_max_rms_deg),
    ]
    arm_grid = arm_grid or ArmGrid.from_config(config)
    durations = arm_grid.durations[:, 0]
    duration_prior = (
        np.log(arm_grid.durations / config.arm_prior_duration_s) / config.arm_log_duration_sigma
    ) ** 2
    arm = [float(durations.size), config.arm_elbow_end_deg, config.arm_elbow_end_sigma_deg]
    grid_durations = np.geomspace(config.min_duration_s, config.max_duration_s, _GRID_DURATIONS)
    bell = [
        config.fit_window_s,
        float(round(config.horizon_s / (1.0 / 400.0))),
        math.radians(config.max_turn_deg),
    ]
    return np.concatenate(
        (
            np.asarray(head),
            log_t,
            phases,
            np.linspace(-1.0, 1.0, 7),
            np.asarray(lagged),
            np.asarray(line),
            np.asarray(arm),
            durations,
            duration_prior[:, 0],
            arm_grid.onsets.ravel(),
            np.asarray(bell),
            grid_durations,
            config.grid_prior_weight * np.log(grid_durations / config.prior_duration_s) ** 2,
            np.linspace(0.05, 0.75, _GRID_PHASES),
        )
    )


_FLAGS = ("-O3", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math")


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

    def bind(self, arm: np.ndarray, history: np.ndarray, parameters: np.ndarray) -> BoundKernel:
        """Calls on these buffers (the detector's rings and its settings, see the module
        docstring), kept alive by the returned object."""
        return BoundKernel(self, arm, history, parameters)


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
        "_history",
        "_io",
        "_io_view",
        "_line",
        "_par",
        "_scratch",
        "_warm",
    )

    def __init__(
        self,
        kernel: ForecastKernel,
        arm: np.ndarray,
        history: np.ndarray,
        parameters: np.ndarray,
    ) -> None:
        for name, array, width in (("arm", arm, 10), ("history", history, 11)):
            if array.dtype != np.float64 or array.ndim != 2 or array.shape[0] != width:
                raise ValueError(
                    f"{name} ring: expected float64 ({width}, capacity), got "
                    f"{array.dtype} {array.shape}"
                )
            if not array.flags.c_contiguous:
                raise ValueError(f"{name} ring: expected a C-contiguous array")
        self._arm = arm
        self._history = history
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
            + 2 * _GRID_DURATIONS
            + _GRID_PHASES
        )
        if self._par.size != expected:
            raise ValueError(
                f"parameters: expected {expected} values (PARAMETERS, 2 x grid_size={grid_size}"
                f" grid values, 7 zoom offsets, LAGGED_PARAMETERS, LINE_PARAMETERS,"
                f" ARM_PARAMETERS and the arm grid of {arm_size}, GRID_PARAMETERS and its"
                f" grid), got {self._par.size}"
            )
        # scratch for the kernel (see the C source): the chain's 26 values per arm sample, about
        # 29 per grid point (the one-clock fit and the coupled clocks) and 8 per step of each of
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
        self._io = np.zeros(48)
        self._io_view = cast(MutableSequence[float], self._io.data)  # float items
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
        forecast is due, the chain forecast (unless ``chain`` is False) and the baseline.
        Returns ``(due, chain status, baseline status)``; read the results with
        :meth:`last_chain` and :meth:`last_baseline`."""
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
        the chain forecast (one row per grid level) and the baseline on the rings' samples.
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
    library, compile_s = compile_library(
        "throwopt_forecast",
        _SOURCE.encode(),
        directory=directory,
        compiler=compiler,
        flags=_FLAGS,
        libraries=("-lm",),
        timeout_s=120.0,
        fallback="the forecast runs in numpy (slower)",
    )
    if library is None:
        return None
    try:
        dll = ctypes.CDLL(str(library))
    except OSError as exc:
        logger.warning("loading %s failed (%s): the forecast runs in numpy", library, exc)
        return None
    for name in (
        "call_chain",
        "call_baseline",
        "call_first",
        "call_warm",
        "call_line",
        "call_arm",
        "call_grid",
    ):
        # no argtypes: the one argument is a ready c_void_p (the cheapest ctypes call)
        getattr(dll, name).restype = ctypes.c_int
    return ForecastKernel(library, compile_s, dll)
