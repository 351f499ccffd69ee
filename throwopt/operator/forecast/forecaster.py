"""The forecasts of one detector: the method ``DetectorConfig.forecast_method`` names, with its
fallbacks, the constant-acceleration baseline and the first forecast's wait for the elbow, on
the detector's arm and history rings, in the compiled kernel where it can.

The fallbacks: the ``"chain"`` forecast hands over when its fit's RMS residual exceeds
``chain_max_rms_deg`` (the arm is not moving as one chain on one clock): to the hand-line
forecast when the hand has moved on a straight line (residual at most ``line_max_rms_m``),
else to the ``"arm"`` forecast; and
either hands over to the ``"grid"`` forecast when the arm samples cannot support it (too few,
e.g. only the hand is seen); ``Forecast.method`` says which forecast was made.

With the compiled kernel (``compiled_forecast``, and a C compiler on the machine) a forecast
frame is one C call: with ``forecast_method="chain"`` the chain forecast, the hand-over to its
fallbacks and the error bounds (``select_kernel.c``: the same choice and the same bounds as
:meth:`Forecaster._bounded`, bit for bit, ``tests/test_forecast_issue.py``), and on the frame
a first forecast may be due the elbow check and the baseline with them
(:meth:`Forecaster.is_extension_started` keeps its results for :meth:`Forecaster.first` on the
same frame); Python only builds the :class:`Forecast`, on a first forecast's frames only
when it is issued (:mod:`throwopt.operator.forecast.first`: the gate's candidate and the warm
frames). The hand's causal velocity
(:meth:`Forecaster.fit_hand`) runs there too. Otherwise the numpy reference runs (the same
figures to ~1e-13).

Every forecast carries its error bounds (:mod:`throwopt.operator.forecast.bounds`); a chain
forecast's are widened to the spread between its one-clock and two-clock forecasts where that
is wider (:attr:`Forecaster.chain_spread`).
"""

from __future__ import annotations

import dataclasses
import math

from throwopt.operator.config import DetectorConfig
from throwopt.operator.forecast.arm import ArmGrid, arm_forecast
from throwopt.operator.forecast.baseline import baseline_forecast
from throwopt.operator.forecast.bounds import with_bounds
from throwopt.operator.forecast.chain import ChainGrid, chain_forecast
from throwopt.operator.forecast.first import (
    FirstForecasts,
    baseline_of,
    chain_of,
    issued_of,
)
from throwopt.operator.forecast.flexion import flexion_deg, recent_max_flexion_deg
from throwopt.operator.forecast.grid import grid_forecast
from throwopt.operator.forecast.kernel import BoundKernel, ForecastKernel, load_kernel
from throwopt.operator.forecast.line import line_forecast
from throwopt.operator.forecast.result import Candidate, Forecast
from throwopt.operator.forecast.settings import kernel_parameters
from throwopt.operator.recording import ArmFrame
from throwopt.operator.ring import SampleRing
from throwopt.operator.velocity import fit_hand

__all__ = ["Candidate", "Forecaster", "corrected"]


class Forecaster(FirstForecasts):
    """The forecasts on one detector's rings (see the module docstring).

    Args:
        config: The detector's settings.
        arm: The arm ring, ``(t, shoulder xyz, elbow xyz, hand xyz)`` rows in the recording
            frame (``backed``: the kernel reads it in place).
        history: The history ring, ``(t, speed, v xyz, a xyz, p xyz)`` rows of the causal
            estimates, recording frame (``backed``).
        hand: The hand ring, ``(t, x, y, z)`` rows in the detector's forward frame, whose
            causal velocity :meth:`fit_hand` fits (``backed``: in the kernel; optional).
    """

    __slots__ = (
        "_arm_grid",
        "_chain_grid",
        "_hand",
        "_is_corrected",
        "_max_chain_rms_rad",
        "config",
        "is_velocity_compiled",
        "kernel",
    )

    def __init__(
        self,
        config: DetectorConfig,
        arm: SampleRing,
        history: SampleRing,
        hand: SampleRing | None = None,
    ) -> None:
        self.config = config
        self._arm = arm
        self._history = history
        self._hand = hand
        self._arm_grid = ArmGrid.from_config(config)
        self._chain_grid = ChainGrid.from_config(config)
        #: The loaded kernel (one per process), or None: the numpy reference.
        self.kernel: ForecastKernel | None = load_kernel() if config.compiled_forecast else None
        self._bound: BoundKernel | None = None
        if self.kernel is not None and arm.data is not None and history.data is not None:
            parameters = kernel_parameters(config, self._chain_grid, self._arm_grid)
            hand_data = hand.data if hand is not None else None
            self._bound = self.kernel.bind(arm.data, history.data, parameters, hand_data)
        #: Whether :meth:`fit_hand` runs in the kernel.
        self.is_velocity_compiled = (
            self._bound is not None and hand is not None and hand.data is not None
        )
        #: Whether the chain forecast runs in the kernel (any ``chain_clocks``).
        self.is_chain_compiled = self._bound is not None and config.forecast_method == "chain"

        # the first forecast frame's kernel results (time, chain status, baseline status),
        # computed in one call and consumed by first() on the same frame
        self._prefetched: tuple[float, int, int] | None = None
        #: the results of the elbow check's call that :attr:`_prefetched` names (or of a warm
        #: frame's), read once
        self._results: list[float] | None = None
        self._candidate = Candidate()
        self._max_chain_rms_rad = math.radians(config.chain_max_rms_deg)
        # whether the operator's correction changes a forecast (corrected)
        self._is_corrected = not (
            config.forecast_speed_scale == 1.0
            and config.forecast_azimuth_offset_deg == 0.0
            and config.forecast_elevation_offset_deg == 0.0
        )
        #: RMS residual of the last chain fit [rad] (NaN before the first).
        self.chain_rms_rad = math.nan
        #: How far the last chain fit's one-clock and two-clock forecasts lay apart: relative
        #: peak speed and azimuth [deg] (NaN with ``chain_clocks=1``); they widen its bounds.
        self.chain_spread = (math.nan, math.nan)

    def fit_hand(self, t_now: float) -> list[float] | tuple[float, ...] | None:
        """The hand's causal velocity, acceleration and position at ``t_now`` [s] from the
        hand ring (:func:`throwopt.operator.velocity.fit_hand` with the detector's
        ``velocity_window_s`` and ``min_fit_samples``; in the kernel when it is loaded, equal
        to it bit for bit): ``(vx, vy, vz, ax, ay, az, px, py, pz)`` or None."""
        hand, cfg = self._hand, self.config
        if hand is None:
            return None
        bound = self._bound
        if bound is not None and self.is_velocity_compiled:
            return bound.velocity(
                t_now, hand.head, hand.count, cfg.velocity_window_s, cfg.min_fit_samples
            )
        return fit_hand(hand, t_now, cfg.velocity_window_s, cfg.min_fit_samples)

    @property
    def bound_kernel(self) -> BoundKernel | None:
        """The kernel's calls on these rings (None: the numpy reference runs)."""
        return self._bound

    def forecast(self, t_now: float) -> Forecast:
        """The forecast of ``config.forecast_method`` (or its fallback) at ``t_now`` [s], with
        its error bounds (:mod:`throwopt.operator.forecast.bounds`) and the operator's
        correction (``DetectorConfig.forecast_speed_scale`` and the offsets). With the chain in
        the kernel, one call makes it (the chain, its fallbacks and the bounds,
        ``select_kernel.c``)."""
        bound = self._bound
        if bound is not None and self.is_chain_compiled:
            prefetched = self._prefetched
            if prefetched is not None and prefetched[0] == t_now:
                values = bound.results()
            else:
                arm, history = self._arm, self._history
                values = bound.issue(t_now, arm.head, arm.count, history.head, history.count)
            if values[17]:  # the chain ran: its residual and spread
                self.chain_rms_rad = values[0]
                self.chain_spread = (values[8], values[9])
            issued = issued_of(t_now, values)
            if issued is not None:
                return corrected(issued, self.config) if self._is_corrected else issued
        return corrected(self._bounded(t_now), self.config)

    def _bounded(self, t_now: float) -> Forecast:
        history = self._history
        current = history.columns[1][history.index(0)] if history.count else 0.0
        forecast = self._forecast(t_now)
        if not forecast.method.startswith("chain"):
            return with_bounds(forecast, current, math.nan)
        bounded = with_bounds(forecast, current, math.degrees(self.chain_rms_rad))
        speed_spread, azimuth_spread = self.chain_spread
        if not (
            speed_spread > bounded.speed_error_bound
            or azimuth_spread > bounded.azimuth_error_bound_deg
        ):
            return bounded
        # the one-clock and the two-clock forecasts lie further apart than the bounds: neither
        # model is sure, and the bounds take in both
        return dataclasses.replace(
            bounded,
            speed_error_bound=max(bounded.speed_error_bound, speed_spread),
            azimuth_error_bound_deg=min(
                max(bounded.azimuth_error_bound_deg, azimuth_spread), 180.0
            ),
        )

    def _forecast(self, t_now: float) -> Forecast:
        cfg = self.config
        if cfg.forecast_method == "chain":
            if self._bound is not None and self.is_chain_compiled:
                chain = self._chain_compiled(self._bound, t_now)
            else:
                fit = chain_forecast(cfg, self._chain_grid, self._arm, self._history, t_now)
                chain = None
                if fit is not None:
                    chain, self.chain_rms_rad, self.chain_spread = fit
            if (
                chain is not None
                and self.chain_rms_rad <= self._max_chain_rms_rad
                and not self._is_behind(chain, t_now)
            ):
                return chain
            # the arm does not move as one chain on one clock: the hand on a straight line,
            # else the swing-twist arm forecast
            if cfg.line_max_rms_m > 0.0 and (chain is not None or self._arm.count > 0):
                line = self._line(t_now)
                if line is not None and line[1] <= cfg.line_max_rms_m:
                    return line[0]
            arm = self._arm_forecast(t_now)
            if arm is not None:
                return arm
            return chain if chain is not None else self._grid(t_now)
        if cfg.forecast_method == "arm":
            arm = self._arm_forecast(t_now)
            return arm if arm is not None else self._grid(t_now)
        return self._grid(t_now)

    def _line(self, t_now: float) -> tuple[Forecast, float] | None:
        """The hand-path forecast at ``t_now`` [s] and its fit's RMS residual [m]
        (:func:`throwopt.operator.forecast.line.line_forecast`; in the compiled kernel when
        it is loaded, equal to the numpy reference to rounding)."""
        bound = self._bound
        if bound is None:
            return line_forecast(self.config, self._chain_grid, self._history, t_now, self._arm)
        arm, history = self._arm, self._history
        result = bound.line(t_now, arm.head, arm.count, history.head, history.count)
        if result is None:
            return None
        peak, t_peak, azimuth, elevation, duration, n_samples, rms_m = result
        forecast = Forecast(
            t_now, peak, t_peak, azimuth, elevation, "line_min_jerk", duration, int(n_samples)
        )
        return forecast, rms_m

    def _arm_forecast(self, t_now: float) -> Forecast | None:
        """The swing-twist forecast at ``t_now`` [s]
        (:func:`throwopt.operator.forecast.arm.arm_forecast`; in the compiled kernel when it
        is loaded, equal to the numpy reference to rounding)."""
        bound = self._bound
        if bound is None:
            return arm_forecast(self.config, self._arm_grid, self._arm, self._history, t_now)
        arm, history = self._arm, self._history
        result = bound.arm(t_now, arm.head, arm.count, history.head, history.count)
        if result is None:
            return None
        peak, t_peak, azimuth, elevation, duration, n_samples = result
        return Forecast(
            t_now, peak, t_peak, azimuth, elevation, "arm_min_jerk", duration, int(n_samples)
        )

    def _grid(self, t_now: float) -> Forecast:
        """The speed-bell forecast at ``t_now`` [s]
        (:func:`throwopt.operator.forecast.grid.grid_forecast`; in the compiled kernel when it
        is loaded and the history has samples, equal to the numpy reference to rounding)."""
        bound = self._bound
        history = self._history
        result = bound.grid(t_now, history.head, history.count) if bound is not None else None
        if result is None:
            return grid_forecast(self.config, history, t_now)
        peak, t_peak, azimuth, elevation, duration, n_samples = result
        return Forecast(
            t_now, peak, t_peak, azimuth, elevation, "min_jerk_grid", duration, int(n_samples)
        )

    def _is_behind(self, chain: Forecast, t_now: float) -> bool:
        """Whether a chain fit says the peak has passed while the hand is at its fastest yet
        and still gains speed (the motion contradicts it: a hand on a straight path, whose
        chain fit ends too soon; the hand path is tried next)."""
        if chain.t_peak_s > t_now:
            return False
        history = self._history
        if not history.count:
            return False
        cols, i = history.columns, history.index(0)
        if cols[1][i] < chain.peak_speed_mps:  # slower than the fastest seen (or forecast)
            return False
        return cols[2][i] * cols[5][i] + cols[3][i] * cols[6][i] + cols[4][i] * cols[7][i] > 0.0

    def baseline(self, t_now: float) -> Forecast:
        """The constant-acceleration baseline from the latest causal state at ``t_now`` [s]
        (in the compiled kernel when it is loaded)."""
        bound = self._bound
        if bound is not None:
            history = self._history
            prefetched = self._prefetched
            if prefetched is not None and prefetched[0] == t_now:
                result = bound.last_baseline(prefetched[2])
            else:
                result = bound.baseline(t_now, history.head, history.count)
            if result is not None:
                return baseline_of(t_now, result)
        return baseline_forecast(self.config, self._history, t_now)

    def first(self, t_now: float) -> tuple[Forecast, Forecast]:
        """The first forecast of a throw and its baseline at ``t_now`` [s] (with the kernel:
        both from one call, or from the elbow check's call on this frame). The first forecast
        is without the operator's correction: the detector's gate judges it as the forecast
        made it, and the detector corrects the one it issues (:func:`corrected`)."""
        bound = self._bound
        prefetched = self._prefetched
        self._prefetched = None
        if bound is not None and self.is_chain_compiled:
            # the chain forecast, its fallbacks, the bounds and the baseline in one call (or
            # the elbow check's call on this frame)
            values = self._results
            self._results = None
            if prefetched is None or prefetched[0] != t_now or values is None:
                arm, history = self._arm, self._history
                values = bound.issue_first(t_now, arm.head, arm.count, history.head, history.count)
            pair = self._issued_pair(t_now, values, is_kept=True)
            if pair is not None:
                return pair
            prefetched = (t_now, int(values[17]), int(values[18]))
        elif bound is not None and (prefetched is None or prefetched[0] != t_now):
            # the baseline in one call (and the chain's elbow check's results)
            arm, history = self._arm, self._history
            _, chain_status, baseline_status = bound.first(
                t_now, arm.head, arm.count, history.head, history.count, chain=False
            )
            prefetched = (t_now, chain_status, baseline_status)
        self._prefetched = prefetched
        first = self._bounded(t_now)
        baseline = self.baseline(t_now)
        self._prefetched = None
        return first, baseline

    def is_extension_started(
        self, t_now: float, since_s: float, frame: ArmFrame | None, warm: int = 0
    ) -> bool:
        """Whether the elbow has extended by at least ``first_forecast_min_extension_deg``
        from its largest flexion among the arm samples since ``since_s`` [s], at the frame of
        ``t_now`` [s] (False when a marker of ``frame`` is occluded). With the kernel, the
        same check in one call with the first forecast's chain fit and baseline, kept for
        :meth:`first` on this frame when it passes. ``warm`` (with the compiled chain): 1, the
        kernel's warm call through the same code instead, 2, that code without the kernel's
        work (:meth:`BoundKernel.issue_first`); never True then (:meth:`warm`)."""
        bound = self._bound
        min_extension_deg = self.config.first_forecast_min_extension_deg
        if bound is not None:
            # the frame's flexion is the newest arm row's when the frame has all three markers
            arm, history = self._arm, self._history
            if self.is_chain_compiled:
                values = bound.issue_first(
                    t_now,
                    arm.head,
                    arm.count,
                    history.head,
                    history.count,
                    since_s,
                    min_extension_deg,
                    warm,
                )
                is_due, chain_status, baseline_status = values[16], values[17], values[18]
                self._results = values
            else:
                is_due, chain_status, baseline_status = bound.first(
                    t_now,
                    arm.head,
                    arm.count,
                    history.head,
                    history.count,
                    since_s=since_s,
                    min_extension_deg=min_extension_deg,
                    chain=False,
                )
            if is_due:
                self._prefetched = (t_now, int(chain_status), int(baseline_status))
            return bool(is_due)
        if frame is None:
            return False
        flexion = flexion_deg(frame.shoulder_m, frame.elbow_m, frame.hand_m)
        if flexion != flexion:  # a marker is occluded
            return False
        return recent_max_flexion_deg(self._arm, since_s) - flexion >= min_extension_deg

    def _chain_compiled(self, bound: BoundKernel, t_now: float) -> Forecast | None:
        """:func:`throwopt.operator.forecast.chain.chain_forecast` in the compiled
        kernel (equal to the numpy reference to rounding, ``tests/test_forecast_kernel.py``)."""
        prefetched = self._prefetched
        if prefetched is not None and prefetched[0] == t_now:
            result = bound.last_chain(prefetched[1])
        else:
            arm, history = self._arm, self._history
            result = bound.chain(t_now, arm.head, arm.count, history.head, history.count)
        if result is None:
            return None
        self.chain_rms_rad = result[0]
        self.chain_spread = (result[8], result[9])
        return chain_of(t_now, result)


def corrected(forecast: Forecast, config: DetectorConfig) -> Forecast:
    """``forecast`` with ``config``'s operator correction: its peak speed times
    ``forecast_speed_scale``, ``forecast_azimuth_offset_deg`` and
    ``forecast_elevation_offset_deg`` added (azimuth wrapped to -180..180 deg, elevation kept in
    -90..90 deg), in full at a lead of ``forecast_correction_lead_s`` or more, in proportion to
    the lead below it; the relative error bounds are kept. The defaults return ``forecast``."""
    scale = config.forecast_speed_scale
    azimuth = config.forecast_azimuth_offset_deg
    elevation = config.forecast_elevation_offset_deg
    if scale == 1.0 and azimuth == 0.0 and elevation == 0.0:
        return forecast
    full_s = config.forecast_correction_lead_s
    lead = forecast.lead_time_s
    share = max(lead, 0.0) / full_s if 0.0 < full_s and lead < full_s else 1.0
    return dataclasses.replace(
        forecast,
        peak_speed_mps=forecast.peak_speed_mps * (1.0 + share * (scale - 1.0)),
        azimuth_deg=(forecast.azimuth_deg + share * azimuth + 180.0) % 360.0 - 180.0,
        elevation_deg=min(max(forecast.elevation_deg + share * elevation, -90.0), 90.0),
    )
