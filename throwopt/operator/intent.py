"""The throw detector: a small state machine fed one ``ArmFrame`` at a time.

Rules (the original system, §III.A), evaluated on every frame in the detector's *forward frame*
(the recording frame turned about z by ``DetectorConfig.forward_azimuth_deg``; 0 = the operator
faces +x as the recording format says):

Start, when all four hold at once (``idle`` -> ``throwing``):
  1. the hand moves forward: ``vx > min_forward_speed_mps`` (default 0);
  2. the hand is fast: ``|v| > min_start_speed_mps``;
  3. the hand is behind the elbow: ``hand_x - elbow_x < max_hand_ahead_of_elbow_m`` (default 0),
     at this hand sample or at the previous one (at most ``max_crossing_gap_s`` old: the hand
     may pass the elbow while it is occluded, or between two samples at 120 Hz);
  4. the hand is raised: ``hand_z - shoulder_z > min_hand_height_m``;
  5. below ``max_forearm_only_speed_mps`` of hand speed (a "slow start"), the whole arm moves:
     the elbow at least ``min_elbow_speed_fraction`` of the hand's speed, and the hand not
     falling faster than ``max_descent_fraction`` of its speed (a wave, a head scratch or an
     arm let down is not a throw).
  A slow start's first forecast waits for the elbow to extend as long as the hand stays below
  that speed (unless a hand-path forecast is due first, below); if the throw ends first it is
  dropped without an event (no ThrowStarted, no ThrowEnded), and so is a slow start that
  ends before any of its forecasts put the peak ``refit_interval_s`` ahead (the hand was at
  its fastest when the rules held: an arm let down from behind the head).
End, when all three hold (``throwing`` -> ``idle``):
  1. a throw is in progress;
  2. the arm is extended: the hand-elbow distance in the xy-plane ``> min_extension_xy_m``;
  3. the hand is slow: ``|v| < max_end_speed_mps`` and ``< end_speed_fraction`` of its fastest.
Two safety additions, both reported: a throw also ends after ``max_throw_duration_s`` (reason
``"timeout"``), and a new throw cannot start within ``min_rest_s`` of the last end.

Marker samples pass a gate first (:mod:`throwopt.operator.gating`: a glitched sample is taken as
occluded), and the hand's velocity and acceleration come from a causal local quadratic fit of
its positions over the last ``velocity_window_s`` (:mod:`throwopt.operator.velocity`; a frame
with no estimate satisfies no rule that needs one).

The forecasts (:mod:`throwopt.operator.forecast`). The first one is made when the start rules
hold, or -- with the ``"chain"`` (default) and ``"arm"`` forecasts -- as soon after as the elbow
has begun to extend (``first_forecast_min_extension_deg`` below its largest flexion of the last
``first_forecast_extension_window_s``; at most ``first_forecast_max_delay_s`` later): before
that the fast phase's clock cannot be fitted (on the synthetic operator the elbow is already
extending when the rules hold, so there is no wait). A hand moving on a straight or bowed line
needs no elbow for its clock (an operator who aims the hand flexes the elbow further before it
extends, near the peak): while the wait lasts, a first forecast that is the hand-path one
(``"line_min_jerk"``) is issued as soon as the hand gains speed, its peak is ahead (at most
``first_forecast_max_early_lead_s``) and the hand is at ``first_forecast_min_speed_fraction``
of it (or its bounds are within the tolerance).
Then it waits until the motion determines it (``is_first_forecast_gated``: the hand gains
speed, the forecast models the arm or the hand's path with its peak ahead, and the peak is
near, or not far and the hand well up its speed bell or the forecast's error bounds within
the tolerance; at the latest when a fast hand stops gaining speed, or at the throw's end): the
rules may hold in the wind-up, where a forecast is poor, and the client plans on this one. A
waiting frame whose hand does not gain speed runs no forecast (none could be due).
:class:`~throwopt.operator.events.ThrowStarted` carries it and the constant-acceleration
baseline, with the time the rules held (``t_rules_s``). Then it is refined every
``refit_interval_s`` (at most ``max_refits`` times, and not after the predicted peak) as
:class:`~throwopt.operator.events.ForecastUpdated`; each refit fits more of the movement, so the errors fall
(``throwopt bench detect`` lists them per refit).

Per-frame cost: the rule path uses plain floats and preallocated rings
(:mod:`throwopt.operator.ring`; the hand, arm and history rings are numpy arrays seen through
memoryviews, which the compiled kernel reads in place: the hand's velocity fit is one kernel
call a frame, and while the first forecast waits the elbow check is one more), about 5-10 us
a frame; a forecast frame adds one kernel call (the chain, its fallbacks where it hands over,
the error bounds and, on a first forecast's frame, the elbow check and the baseline: about
20 us, 40-60 us where the hand path and the swing-twist arm run too; the numpy reference,
0.4-2 ms each) and the building of its events. A first forecast comes once per throw, after
a thousand frames that did not run its code: on a frame or two before it, when the hand moves
forward faster than 0.3 ``min_start_speed_mps`` and would pass ``min_start_speed_mps`` within
30 ms at its current acceleration, the detector runs the first forecast's code and discards
the results ("warm" frames, changing no event), in three stages on three frames in a row
(the kernel with one grid row per level; the Python of the frame the start rules hold on;
that of the frame that issues the first forecast), so that the first forecast does not pay
for cold caches and no warm frame pays for all of it (see ``docs/forecast.md``). While the
start is pending, the gate reads the kernel's results in place
(:class:`~throwopt.operator.forecast.result.Candidate`); the ``Forecast`` is built only
when it is issued; a candidate the gate cannot pass (the wait for the elbow, a peak not ahead
or beyond ``first_forecast_max_early_lead_s``) fits the chain's one clock only, a third of the
call less (made in full if the gate passes it all the same). ``throwopt bench detect``
measures both paths.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np

from throwopt.operator.armswing import is_arm_swinging
from throwopt.operator.config import DetectorConfig
from throwopt.operator.events import ForecastUpdated, ThrowEnded, ThrowEvent, ThrowStarted
from throwopt.operator.firstgate import FirstForecast, is_first_due, is_path_due
from throwopt.operator.forecast import Forecast, Forecaster
from throwopt.operator.forecast.forecaster import corrected
from throwopt.operator.gating import MarkerGate
from throwopt.operator.recording import ArmFrame
from throwopt.operator.ring import SampleRing

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["ThrowDetector", "is_arm_swinging"]


#: The detector warms the compiled forecast (:meth:`ThrowDetector._warm`) on the frames where
#: the hand moves forward faster than ``_WARM_SPEED_FRACTION`` of ``min_start_speed_mps`` and,
#: at its current acceleration, would pass ``min_start_speed_mps`` within ``_WARM_AHEAD_S``
#: [s] (and on those where the speed rules hold but the hand's position rules do not), at
#: most once per ``_WARM_INTERVAL_S`` [s].
_WARM_SPEED_FRACTION = 0.3
_WARM_AHEAD_S = 0.03
_WARM_INTERVAL_S = 0.008
#: ... and on those where the speed rules hold but the position rules do not (a wind-up or a
#: follow-through faster than the start speed: many frames), at most once per this [s].
_WARM_POSITION_INTERVAL_S = 0.05
#: A warm frame runs the kernel's call alone, and the next two frames (each within this [s]
#: of the last, whatever the intervals above) the Python alone, on that call's results, in
#: two stages (:meth:`ThrowDetector._warm`).
_WARM_PAIR_S = 0.02


def _rotate_z(x: float, y: float, cos_a: float, sin_a: float) -> tuple[float, float]:
    """Express a recording-frame xy vector in a frame turned by the angle (cos_a, sin_a)."""
    return cos_a * x + sin_a * y, -sin_a * x + cos_a * y


class ThrowDetector:
    """Throw detection and its forecasts, one frame at a time (see the module docstring).

    Usage::

        detector = ThrowDetector(DetectorConfig())
        for frame in recording.frames():
            for event in detector.update(frame):
                ...  # ThrowStarted / ForecastUpdated / ThrowEnded

    ``update`` uses the frame's own time ``frame.t_s`` (it must increase); the detector keeps no
    clock of its own. A frame with the hand occluded only advances time.
    """

    def __init__(self, config: DetectorConfig | None = None) -> None:
        self.config = config or DetectorConfig()
        cfg = self.config
        angle = math.radians(cfg.forward_azimuth_deg)
        self._cos = math.cos(angle)
        self._sin = math.sin(angle)
        # hand samples (t, x, y, z) in the forward frame, relative times kept as absolute floats
        self._hand = SampleRing(256, 4, backed=self.config.compiled_forecast)
        # per-frame estimates (t, speed, vx, vy, vz, ax, ay, az, px, py, pz) for the forecast
        self._history = SampleRing(512, 11, backed=True)
        # (t, shoulder xyz, elbow xyz, hand xyz) in the recording frame, for the forecasts
        self._arm = SampleRing(256, 10, backed=True)
        self._forecaster = Forecaster(cfg, self._arm, self._history, self._hand)
        self._is_warming = self._forecaster.is_chain_compiled  # warm frames before a throw
        self._gate = MarkerGate(
            cfg.max_marker_speed_mps, cfg.marker_noise_m, cfg.marker_jump_frames
        )
        self._elbow: tuple[float, float, float, float] | None = None  # (t, x, y, z)
        self._shoulder: tuple[float, float, float, float] | None = None
        #: (t, whether start rules 3 and 4 held) at the last hand sample with an elbow
        self._position_before: tuple[float, bool] | None = None
        self._last_t = -math.inf
        self._in_throw = False
        self._t_start, self._fastest = math.nan, 0.0  # start [s]; fastest hand speed since [m/s]
        self._t_last_end = -math.inf
        self._t_last_fit = -math.inf
        self._t_last_warm = -math.inf  # the last frame _warm ran on
        self._warm_stage = 2  # what it ran: 0 the kernel's call, 1 and 2 the Python (_warm)
        self._pending = False  # rules held, first forecast not yet issued
        self._t_retry = -math.inf  # a refused start is retried from here
        self._is_slow_start = False  # the pending start's hand was below max_forearm_only_speed
        self._is_extended = False  # the pending start's elbow has begun to extend
        self._has_peak_ahead = False  # a forecast of the pending start put its peak ahead
        self._tangential_acc = 0.0  # the hand's latest acceleration along its velocity [m/s^2]
        self._speed = 0.0  # the latest hand speed [m/s]
        #: The latest causal hand velocity [m/s] and acceleration [m/s^2] in the recording frame
        #: (NaN when unknown).
        self.velocity_mps: tuple[float, float, float] = (math.nan, math.nan, math.nan)
        self.acceleration_mps2: tuple[float, float, float] = (math.nan, math.nan, math.nan)
        #: The forecasts of the current (or last) throw, first one first.
        self.forecasts: list[Forecast] = []
        kernel = self._forecaster.kernel
        if self._is_warming and kernel is not None and id(kernel) not in _WARMED_UP:
            _WARMED_UP.add(id(kernel))
            _warm_up(cfg)

    @property
    def is_throwing(self) -> bool:
        """True between a ThrowStarted and its ThrowEnded."""
        return self._in_throw

    @property
    def is_forecast_compiled(self) -> bool:
        """True when the forecasts run in the compiled kernel (``compiled_forecast`` and a C
        compiler on the machine; :mod:`throwopt.operator.forecast.kernel`)."""
        return self._forecaster.bound_kernel is not None

    @property
    def last_warm_s(self) -> float:
        """Time [s] of the last frame that warmed the compiled forecast before a possible
        throw (-inf: none; see ``_WARM_SPEED_FRACTION``). For cost measurements."""
        return self._t_last_warm

    @property
    def chain_fit_rms_deg(self) -> float:
        """RMS residual [deg] of the latest ``"chain"`` fit (the reliability criterion compares
        it with ``chain_max_rms_deg``); NaN before the first."""
        return math.degrees(self._forecaster.chain_rms_rad)

    @property
    def glitches(self) -> int:
        """Marker samples left out as glitches (non-finite, or faster than
        ``max_marker_speed_mps``), counted over resets."""
        return self._gate.glitches

    def reset(self) -> None:
        """Forget all samples and any throw in progress (``glitches`` keeps counting)."""
        glitches = self._gate.glitches
        self.__init__(self.config)  # type: ignore[misc]
        self._gate.glitches = glitches

    def forecast(self, t_now: float) -> Forecast:
        """The forecast of ``config.forecast_method`` (or its fallback) from the samples up to
        ``t_now`` [s]. Normally called by :meth:`update` on detection and refit frames; public
        for tests and tuning."""
        return self._forecaster.forecast(t_now)

    def baseline(self, t_now: float) -> Forecast:
        """The constant-acceleration baseline from the latest causal state (see
        :func:`throwopt.operator.forecast.baseline.constant_acceleration_forecast`; in the
        compiled kernel when it is loaded)."""
        return self._forecaster.baseline(t_now)

    def update(self, frame: ArmFrame) -> list[ThrowEvent]:
        """Feed one frame; returns the events it caused (usually none).

        Raises:
            ValueError: ``frame.t_s`` does not increase.
        """
        cfg = self.config
        t = frame.t_s
        if not t > self._last_t:
            raise ValueError(
                f"frame t_s={t!r} s does not come after the previous frame's {self._last_t!r} s"
            )
        self._last_t = t
        cos_a = self._cos
        sin_a = self._sin
        gate = self._gate
        glitches = gate.glitches
        hx, hy, hz = gate.check(0, t, frame.hand_m)
        ex, ey, ez = gate.check(1, t, frame.elbow_m)
        sx, sy, sz = gate.check(2, t, frame.shoulder_m)
        if gate.glitches != glitches:  # the rest of the frame's use sees them occluded
            frame = dataclasses.replace(
                frame, hand_m=(hx, hy, hz), elbow_m=(ex, ey, ez), shoulder_m=(sx, sy, sz)
            )
        fx = fy = math.nan  # the hand in the forward frame (its ring's newest entry)
        if hx == hx:  # not NaN
            fx, fy = _rotate_z(hx, hy, cos_a, sin_a)
            hand = self._hand  # hand.push(t, fx, fy, hz), unrolled as the history's below
            head = hand.head
            c = hand.columns
            c[0][head], c[1][head], c[2][head], c[3][head] = t, fx, fy, hz
            hand.head = (head + 1) % hand.capacity
            if hand.count < hand.capacity:
                hand.count += 1
        if ex == ex:
            fex, fey = _rotate_z(ex, ey, cos_a, sin_a)
            self._elbow = (t, fex, fey, ez)
        if sx == sx:
            self._shoulder = (t, sx, sy, sz)
        if hx == hx and ex == ex and sx == sx:
            arm = self._arm  # arm.push(...), unrolled as the history's below
            head = arm.head
            c = arm.columns
            c[0][head], c[1][head], c[2][head], c[3][head], c[4][head] = t, sx, sy, sz, ex
            c[5][head], c[6][head], c[7][head], c[8][head], c[9][head] = ey, ez, hx, hy, hz
            arm.head = (head + 1) % arm.capacity
            if arm.count < arm.capacity:
                arm.count += 1

        fit = self._forecaster.fit_hand(t) if hx == hx else None
        if fit is None:
            self.velocity_mps = (math.nan, math.nan, math.nan)
            self.acceleration_mps2 = (math.nan, math.nan, math.nan)
            return self._check_timeout(t)
        vx, vy, vz, ax, ay, az = fit[:6]
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        self._speed = speed
        self._tangential_acc = (vx * ax + vy * ay + vz * az) / speed if speed > 0.0 else 0.0
        rvx, rvy = _rotate_z(vx, vy, cos_a, -sin_a)
        rax, ray = _rotate_z(ax, ay, cos_a, -sin_a)
        self.velocity_mps = (rvx, rvy, vz)
        self.acceleration_mps2 = (rax, ray, az)
        # self._history.push(t, speed, ...), unrolled: the ring's generic push is twice as slow
        history = self._history
        head = history.head
        c = history.columns
        c[0][head], c[1][head], c[2][head], c[3][head] = t, speed, rvx, rvy
        c[4][head], c[5][head], c[6][head], c[7][head] = vz, rax, ray, az
        c[8][head], c[9][head], c[10][head] = hx, hy, hz
        history.head = (head + 1) % history.capacity
        if history.count < history.capacity:
            history.count += 1

        elbow = self._elbow
        has_elbow = elbow is not None and t - elbow[0] <= cfg.max_marker_hold_s
        events: list[ThrowEvent] = []
        if not self._in_throw:
            # start rules 3 and 4 (the hand behind the elbow, raised) on every hand sample,
            # so that a crossing between two samples is seen (max_crossing_gap_s)
            behind = raised = False
            before = self._position_before
            if has_elbow and elbow is not None:
                shoulder = self._shoulder
                shoulder_z = 0.0
                if shoulder is not None and t - shoulder[0] <= cfg.max_marker_hold_s:
                    shoulder_z = shoulder[3]
                behind = fx - elbow[1] < cfg.max_hand_ahead_of_elbow_m
                raised = hz - shoulder_z > cfg.min_hand_height_m
                self._position_before = (t, behind and raised)
            if t - self._t_last_end < cfg.min_rest_s or t < self._t_retry:
                return events
            if not (vx > cfg.min_forward_speed_mps and speed > cfg.min_start_speed_mps):
                if (
                    self._is_warming
                    and vx > cfg.min_forward_speed_mps
                    and speed > _WARM_SPEED_FRACTION * cfg.min_start_speed_mps
                    and (t - self._t_last_warm >= _WARM_INTERVAL_S or self._is_warm_pending(t))
                ):
                    # the speed _WARM_AHEAD_S from now at the current acceleration
                    wx = vx + _WARM_AHEAD_S * ax
                    wy = vy + _WARM_AHEAD_S * ay
                    wz = vz + _WARM_AHEAD_S * az
                    if wx * wx + wy * wy + wz * wz > cfg.min_start_speed_mps**2:
                        self._warm(t)
                return events
            if not has_elbow or elbow is None:
                return events
            crossed = False
            if not behind and before is not None and before[1]:
                crossed = t - before[0] <= cfg.max_crossing_gap_s
                if crossed:
                    logger.debug(
                        "the hand passed the elbow between %.4f s and %.4f s: start rule 3 "
                        "held at its previous sample",
                        before[0],
                        t,
                    )
            if (behind or crossed) and raised and is_arm_swinging(cfg, self._arm, t, speed, vz):
                self._in_throw = True
                self._t_start, self._fastest = t, speed
                self.forecasts = []
                self._pending = True  # until the first forecast is issued (or the gate opens)
                self._is_slow_start = False
                self._is_extended = True
                self._has_peak_ahead = False
                if (
                    cfg.forecast_method in ("arm", "chain")
                    and cfg.first_forecast_min_extension_deg > 0.0
                ):
                    # wait (briefly) for the elbow to start extending: before that the
                    # fast phase's clock cannot be fitted
                    self._is_slow_start = speed < cfg.max_forearm_only_speed_mps
                    self._is_extended = self._extension_started(frame, t)
                    if not self._is_extended:
                        # a hand on a straight or bowed path needs no elbow to fit its clock
                        return events + self._issue_first(t, is_path_only=True)
                events += self._issue_first(t)
            elif self._is_warming and (
                t - self._t_last_warm >= _WARM_POSITION_INTERVAL_S or self._is_warm_pending(t)
            ):
                self._warm(t)
            return events
        # in a throw
        if self._pending:
            if self._is_extended or self._extension_started(frame, t):
                self._is_extended = True
                events += self._issue_first(t)
            else:
                events += self._issue_first(t, is_path_only=True)
        if not self._in_throw:  # the start was refused
            return events
        if t - self._t_start > cfg.max_throw_duration_s:
            return events + self._end(t, "timeout")
        self._fastest = max(self._fastest, speed)
        if has_elbow and elbow is not None:
            slow = min(cfg.max_end_speed_mps, cfg.end_speed_fraction * self._fastest)
            if math.hypot(fx - elbow[1], fy - elbow[2]) > cfg.min_extension_xy_m and speed < slow:
                return events + self._end(t, "rules")
        if self._pending:
            return events
        if (
            len(self.forecasts) <= cfg.max_refits
            and t - self._t_last_fit >= cfg.refit_interval_s - 1e-9
            and t <= self.forecasts[-1].t_peak_s  # a refit after the predicted peak is no use
        ):
            self._t_last_fit = t
            refined = self._forecaster.forecast(t)
            self.forecasts.append(refined)
            events.append(ForecastUpdated(t, refined))
        return events

    def _warm(self, t: float) -> None:
        """On a frame where a throw may be about to start (``_WARM_SPEED_FRACTION``): run a
        stage of the first forecast's code and drop its results (the kernel's call, then on
        the next two frames the Python on them: each within the budget with the caches cold;
        docs/forecast.md). Changes no state but the last warm frame's time and stage."""
        if not self.is_forecast_compiled:
            return
        stage = self._warm_stage + 1 if self._is_warm_pending(t) else 0
        self._warm_stage, self._t_last_warm = stage, t
        cfg = self.config
        if not stage:  # rule 5's code too (the frame the start rules hold on runs it)
            is_arm_swinging(cfg, self._arm, t, self._speed, self.velocity_mps[2])
        warmed = self._forecaster.warm(t, t - cfg.first_forecast_extension_window_s, stage)
        if warmed is None:
            return
        first, baseline = warmed
        if stage == 1:  # the gate's code as a first forecast's frame runs it
            acc, speed = self._tangential_acc, self._speed
            is_path_due(cfg, first, acc, speed)
            is_first_due(cfg, first, acc, speed)
        elif stage == 2 and isinstance(first, Forecast) and baseline is not None:
            ThrowStarted(t, corrected(first, cfg), baseline, t_rules_s=t)  # the event's code

    def _is_warm_pending(self, t: float) -> bool:
        """Whether the next stage of the warm frames is due at ``t`` (``_WARM_PAIR_S``)."""
        return self._warm_stage < 2 and t - self._t_last_warm <= _WARM_PAIR_S

    def _check_timeout(self, t: float) -> list[ThrowEvent]:
        if self._in_throw and t - self._t_start > self.config.max_throw_duration_s:
            return self._end(t, "timeout")
        return []

    def _issue_first(
        self, t: float, is_forced: bool = False, is_path_only: bool = False
    ) -> list[ThrowEvent]:
        """The first forecast (and the ThrowStarted carrying it) at ``t``, if it is due
        (:func:`~throwopt.operator.firstgate.is_first_due`; always when ``is_forced``, at the
        throw's end); else nothing, and the start stays pending. ``is_path_only``: before the
        elbow has extended, only a hand-path forecast that is due
        (:func:`~throwopt.operator.firstgate.is_path_due`)."""
        cfg = self.config
        if not is_forced and cfg.is_first_forecast_gated and self._tangential_acc <= 0.0:
            if is_path_only or self._speed < cfg.max_forearm_only_speed_mps:
                return []  # not due whatever the forecast says (is_first_due): none is run
        # the kernel's results as the gate reads them; the Forecasts are built only if issued
        forecaster, bound = self._forecaster, self._forecaster.bound_kernel
        acc, speed = self._tangential_acc, self._speed
        # the gate passes no peak not ahead or beyond the early lead (firstgate): for those the
        # kernel fits the chain's one clock only (in full if the gate passes one after all)
        may_skip = not is_forced and cfg.is_first_forecast_gated
        may_skip &= acc > 0.0 or speed < cfg.max_forearm_only_speed_mps
        leads = (0.0, cfg.first_forecast_max_early_lead_s) if may_skip else None
        candidate: FirstForecast
        for hint in (True, False) if is_path_only or may_skip else (False,):
            issued: tuple[Forecast, Forecast] | None = None
            found: FirstForecast | None = forecaster.first_candidate(
                t, is_path_only and hint, leads if hint else None
            )
            candidate = found if found is not None else (issued := forecaster.first(t))[0]
            is_partial = bound is not None and bound.is_partial
            is_due = not (is_path_only and not is_path_due(cfg, candidate, acc, speed)) and (
                is_forced or is_first_due(cfg, candidate, acc, speed)
            )
            if not (is_due and is_partial and candidate.method.startswith("chain")):
                break
            forecaster.drop_candidate()
        if candidate.t_peak_s - t >= cfg.refit_interval_s:
            self._has_peak_ahead = True
        if not is_due:
            if is_partial:  # not a forecast to issue (nor to end the throw on)
                forecaster.drop_candidate()
            return []  # else its results stay this frame's: the throw's end on it reuses them
        self._pending = False
        self._t_last_fit = t
        if not candidate.peak_speed_mps >= cfg.min_peak_speed_mps:
            # too slow a movement for a throw (a wave, a slow rehearsal): not a start
            logger.debug(
                "start at %.4f s refused: forecast peak %.2f m/s", t, candidate.peak_speed_mps
            )
            forecaster.drop_candidate()
            self._in_throw = False
            self._t_retry = t + cfg.refit_interval_s
            return []
        first, baseline = issued if issued is not None else forecaster.issue_candidate(t)
        first = corrected(first, cfg)  # the operator's correction, after the gate
        self.forecasts = [first]
        logger.debug("throw started at %.4f s (rules at %.4f s): %s", t, self._t_start, first)
        return [ThrowStarted(t, first, baseline, t_rules_s=self._t_start)]

    def _extension_started(self, frame: ArmFrame, t: float) -> bool:
        """While the first forecast waits: has the elbow extended by at least
        ``first_forecast_min_extension_deg`` from its largest flexion of the last
        ``first_forecast_extension_window_s`` (a fast extension, not a slow drift of the
        wind-up), or has the wait run out?"""
        cfg = self.config
        if t - self._t_start >= cfg.first_forecast_max_delay_s - 1e-9:
            # a slow start waits on for its elbow while the hand stays slow: one whose elbow
            # never whips (an arm let down) ends without a ThrowStarted (see _end)
            return not (self._is_slow_start and self._speed < cfg.max_forearm_only_speed_mps)
        since = t - cfg.first_forecast_extension_window_s
        return self._forecaster.is_extension_started(t, since, frame)

    def _end(self, t: float, reason: str) -> list[ThrowEvent]:
        if (
            self._pending
            and self._is_slow_start
            and not (self._is_extended and self._has_peak_ahead)
        ):
            # a slow start that ended before its elbow extended, or none of whose forecasts
            # put the peak ahead (the hand was at its fastest when the rules held: an arm let
            # down from behind the head): not a throw
            logger.debug("start at %.4f s dropped: no fast phase ahead", self._t_start)
            self._pending = False
            self._in_throw = False
            return []
        events: list[ThrowEvent] = self._issue_first(t, is_forced=True) if self._pending else []
        if not self._in_throw:  # the forecast refused the start: nothing to end
            return events
        self._in_throw = False
        self._t_last_end = t
        logger.debug("throw ended at %.4f s (%s)", t, reason)
        return [*events, ThrowEnded(t, self._t_start, reason)]


_WARMED_UP: set[int] = set()  # id() of the kernels whose path has run once in this process


def _warm_up(config: DetectorConfig) -> None:
    """Run the first forecast's path once in this process (about 0.2 ms, when the first
    detector is made): a throwaway detector on a synthetic swing of the arm issues a first
    forecast, a refit and a warm frame, so that the first throw after start-up does not pay for
    the first execution of that code (the library's pages, the libm functions, the Python
    methods)."""
    detector = ThrowDetector(config)
    n = 96
    t = np.arange(n) / 240.0
    angle = np.linspace(0.0, 2.0, n)  # the upper arm swings forward, the elbow extends
    arm, history = detector._arm, detector._history
    if arm.data is None or history.data is None:
        return
    arm.data[0, :n] = t
    arm.data[4, :n], arm.data[6, :n] = 0.3 * np.sin(angle), -0.3 * np.cos(angle)
    arm.data[7, :n] = arm.data[4, :n] + 0.28 * np.sin(2.0 * angle)
    arm.data[9, :n] = arm.data[6, :n] - 0.28 * np.cos(2.0 * angle)
    history.data[0, :n] = t
    history.data[8, :n], history.data[10, :n] = arm.data[7, :n], arm.data[9, :n]
    history.data[2:5, :n] = np.gradient(history.data[8:11, :n], t, axis=1)
    history.data[1, :n] = np.sqrt(np.sum(history.data[2:5, :n] ** 2, axis=0))
    arm.head = arm.count = history.head = history.count = n
    t_now = float(t[-1])
    last = arm.index(0)
    frame = ArmFrame(
        t_now,
        shoulder_m=(0.0, 0.0, 0.0),
        elbow_m=(float(arm.data[4, last]), 0.0, float(arm.data[6, last])),
        hand_m=(float(arm.data[7, last]), 0.0, float(arm.data[9, last])),
    )
    is_disabled = logger.disabled
    logger.disabled = True  # its "throw started" is not a throw
    try:
        for _ in range(3):  # its three stages
            detector._warm(t_now)
        detector._t_start = t_now - 0.5 * config.first_forecast_max_delay_s
        if detector._extension_started(frame, t_now):  # the elbow check, as on a real frame
            detector._issue_first(t_now, is_forced=True)
        detector._issue_first(t_now, is_forced=True)
        detector.forecast(t_now)
    finally:
        logger.disabled = is_disabled
    logger.isEnabledFor(logging.DEBUG)  # the logger's level cache, as the first forecast asks
