"""A throw's first forecast and the warm frames before it, on :class:`Forecaster`'s rings
and kernel (:class:`FirstForecasts`, its base): the gate reads the kernel's results through one
:class:`~throwopt.operator.forecast.result.Candidate` per detector and the ``Forecast``s are
built only when it is issued; the warm frames run that code in stages and drop its results
(:meth:`FirstForecasts.warm`)."""

from __future__ import annotations

import math

from throwopt.operator.forecast.kernel import BoundKernel
from throwopt.operator.forecast.result import Candidate, Forecast, forecast_of
from throwopt.operator.forecast.settings import METHODS
from throwopt.operator.recording import ArmFrame
from throwopt.operator.ring import SampleRing

__all__ = ["FirstForecasts"]


class FirstForecasts:
    """The first forecast's methods of :class:`~throwopt.operator.forecast.forecaster.Forecaster`
    (which sets the attributes declared here)."""

    __slots__ = (
        "_arm",
        "_bound",
        "_candidate",
        "_history",
        "_prefetched",
        "_results",
        "chain_rms_rad",
        "chain_spread",
        "is_chain_compiled",
    )

    _bound: BoundKernel | None
    _arm: SampleRing
    _history: SampleRing
    _prefetched: tuple[float, int, int] | None
    _results: list[float] | None
    _candidate: Candidate
    chain_rms_rad: float
    chain_spread: tuple[float, float]
    is_chain_compiled: bool

    def is_extension_started(
        self, t_now: float, since_s: float, frame: ArmFrame | None, warm: int = 0
    ) -> bool:
        """See :meth:`~throwopt.operator.forecast.forecaster.Forecaster.is_extension_started`."""
        raise NotImplementedError

    def first_candidate(
        self,
        t_now: float,
        is_path_only: bool = False,
        due_leads: tuple[float, float] | None = None,
    ) -> Candidate | None:
        """With the compiled chain, the first forecast at ``t_now`` [s] as :meth:`first` makes
        it, as the forecaster's :class:`Candidate` (filled in; no :class:`Forecast` built:
        :meth:`issue_candidate` builds it and the baseline if it is issued). None without the
        compiled chain, or where :meth:`first` hands over to its fallbacks in Python (then call
        :meth:`first` on this frame: it reuses this call's results). ``is_path_only``,
        ``due_leads``: what the gate can pass (:meth:`BoundKernel.issue_first`'s)."""
        bound = self._bound
        if bound is None or not self.is_chain_compiled:
            return None
        prefetched = self._prefetched
        values = self._results
        if prefetched is None or prefetched[0] != t_now or values is None:
            arm, history = self._arm, self._history
            values = bound.issue_first(
                t_now,
                arm.head,
                arm.count,
                history.head,
                history.count,
                is_path_only=is_path_only,
                due_leads=due_leads,
            )
        self._prefetched = (t_now, int(values[17]), int(values[18]))
        self._results = values
        if values[17]:  # the chain ran: its residual and spread
            self.chain_rms_rad = values[0]
            self.chain_spread = (values[8], values[9])
        code = values[38]
        if code < 0.0 or not values[18]:  # no issued forecast, or no baseline: first()
            return None
        candidate = self._candidate
        candidate.t_s = t_now
        candidate.peak_speed_mps = values[39]
        candidate.t_peak_s = values[40]
        candidate.method = METHODS[int(code)]
        candidate.speed_error_bound = values[45]
        candidate.azimuth_error_bound_deg = values[46]
        return candidate

    def issue_candidate(self, t_now: float) -> tuple[Forecast, Forecast]:
        """The first forecast and its baseline of :meth:`first_candidate`'s results at
        ``t_now`` [s] (the same as :meth:`first` returns)."""
        values = self._results
        self._prefetched = None
        self._results = None
        pair = self._issued_pair(t_now, values, is_kept=False) if values is not None else None
        if pair is None:
            raise RuntimeError("issue_candidate without a candidate at this frame")
        return pair

    def drop_candidate(self) -> None:
        """Forget :meth:`first_candidate`'s results (a candidate not issued)."""
        self._prefetched = None
        self._results = None

    def _issued_pair(
        self, t_now: float, values: list[float], is_kept: bool
    ) -> tuple[Forecast, Forecast] | None:
        """The issued forecast and the baseline of the kernel's results ``values``
        (:meth:`BoundKernel.results`), None when either is missing; ``is_kept``: the chain's
        residual and spread are kept as the latest fit's (not for a warm frame's results)."""
        if is_kept and values[17]:  # the chain ran: its residual and spread
            self.chain_rms_rad = values[0]
            self.chain_spread = (values[8], values[9])
        issued = issued_of(t_now, values)
        if issued is not None and values[18]:  # and the baseline
            nan = math.nan
            baseline = forecast_of(
                t_now,
                values[10],
                values[11],
                values[12],
                values[13],
                "constant_acceleration",
                nan,
                0,
                nan,
                nan,
                nan,
            )
            return issued, baseline
        return None

    def warm(
        self, t_now: float, since_s: float | None = None, stage: int = 1
    ) -> tuple[Candidate | Forecast, Forecast | None] | None:
        """Run the first forecast's code at ``t_now`` [s] on the samples and drop its results
        (they bring the code and data of a first forecast's frames into the caches), in
        stages. 0: the kernel's warm call (the elbow check's flexions since ``since_s`` [s],
        default 50 ms ago, the chain with one grid row per level on the newest samples, the
        baseline and the selection). With the compiled chain, 1: the Python of the frame the
        start rules hold on, :meth:`is_extension_started` and :meth:`first_candidate`, on the
        last call's results (the kernel runs nothing), returning ``(candidate, None)``; 2: the
        Python of the frame that issues it, :meth:`issue_candidate`, returning the first
        forecast and its baseline. Without the compiled chain every stage makes the kernel's
        warm call and returns its chain forecast and baseline. None without the kernel or when
        the results hold no forecast. Changes no state."""
        bound = self._bound
        if bound is None:
            return None
        if since_s is None:
            since_s = t_now - 0.05
        arm, history = self._arm, self._history
        if self.is_chain_compiled:
            if stage == 0:
                bound.warm(t_now, arm.head, arm.count, history.head, history.count)
                return None
            prefetched, rms, spread = self._prefetched, self.chain_rms_rad, self.chain_spread
            if stage == 1:
                self.is_extension_started(t_now, since_s, None, warm=2)
                values = self._results
            else:
                values = bound.results()
                self._results = values
            warmed: tuple[Candidate | Forecast, Forecast | None] | None = None
            if values is not None:
                self._prefetched = (t_now, int(values[17]), int(values[18]))
                candidate = self.first_candidate(t_now)
                if candidate is not None:
                    warmed = (candidate, None) if stage == 1 else self.issue_candidate(t_now)
            self._prefetched, self._results = prefetched, None
            self.chain_rms_rad, self.chain_spread = rms, spread
            return warmed
        chain_status, baseline_status = bound.warm(
            t_now, arm.head, arm.count, history.head, history.count
        )
        chain = bound.last_chain(chain_status)
        baseline = bound.last_baseline(baseline_status)
        if chain is None or baseline is None:
            return None
        return chain_of(t_now, chain), baseline_of(t_now, baseline)


def chain_of(t_now: float, result: tuple[float, ...]) -> Forecast:
    """The chain forecast of a kernel result ``(rms_rad, duration_s, peak_speed_mps, t_peak_s,
    azimuth_deg, elevation_deg, n_samples, is_two_clock, speed_spread, azimuth_spread)``."""
    _, duration, peak, t_peak, azimuth, elevation, n_samples, is_two_clock = result[:8]
    method = "chain_two_clock_min_jerk" if is_two_clock else "chain_min_jerk"
    return Forecast(t_now, peak, t_peak, azimuth, elevation, method, duration, int(n_samples))


def issued_of(t_now: float, values: list[float]) -> Forecast | None:
    """The issued forecast of the kernel's results ``values`` (:meth:`BoundKernel.results`);
    None when the kernel has none."""
    code = values[38]
    if code < 0.0:
        return None
    return forecast_of(
        t_now,
        values[39],
        values[40],
        values[41],
        values[42],
        METHODS[int(code)],
        values[43],
        int(values[44]),
        values[45],
        values[46],
        values[47],
    )


def baseline_of(t_now: float, result: tuple[float, float, float, float]) -> Forecast:
    """The baseline of a kernel result ``(peak_speed_mps, t_peak_s, azimuth_deg,
    elevation_deg)``."""
    peak, t_peak, azimuth, elevation = result
    return Forecast(t_now, peak, t_peak, azimuth, elevation, method="constant_acceleration")
