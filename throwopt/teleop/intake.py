"""The mocap intake: which frames the teleop client uses, and whether the stream is lost.

A pure state machine fed with each frame's time and arrival and, once per tick, the tick's
time (the client acts on what it says, :mod:`throwopt.teleop.client`):

* **One source.** A frame that says where it comes from (a network source's
  :class:`~throwopt.net.wire.mocap.MocapOrigin`) goes through the client's
  :class:`~throwopt.teleop.sourcelock.SourceLock` first: frames of a second publisher
  (``ClientCounters.frames_foreign``), repeated sequence numbers (``frames_dropped``) and frames
  that jump ahead in time (``frames_ahead``) are dropped; the locked source's announced restart
  (a new session) is a stream restart. Frames without an origin come from a local source (a
  recording, NatNet in the process): only the rules below apply.
* **Time order.** Frames must come in time order: one whose ``t_s`` is not after the last frame
  used (a duplicate, a stale or reordered network sample, a non-finite time) is dropped and
  counted (``ClientCounters.frames_dropped``).
* **Stream restarts.** From a source with origins, only the announced restart above. From a
  local source, after ``ClientConfig.stream_restart_frames`` frames in a row out of order, the
  source is taken to have restarted its clock: the frame that made the count is the new
  stream's first. Both are counted in ``ClientCounters.stream_restarts``.
* **Mocap loss.** When no frame has been used for longer than ``ClientConfig.mocap_timeout_s``
  (counted from the first tick until the first frame), the stream counts as lost
  (:class:`MocapLost`, once); once frames are used again, :class:`MocapRestored`. The first
  frame used after a loss is compared with the last one used before it, by frame time: no
  more than ``mocap_timeout_s`` apart, the frames were only late; further apart (or no frame
  before, or a restarted stream), frames are missing (:attr:`FrameAdmission.has_gap`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from throwopt.teleop.config import ClientConfig
from throwopt.teleop.counters import ClientCounters
from throwopt.teleop.source import ReceivedFrame
from throwopt.teleop.sourcelock import SourceLock, Verdict

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["FrameAdmission", "MocapIntake", "MocapLost", "MocapRestored"]


@dataclass(frozen=True, slots=True)
class MocapLost:
    """No mocap frame used for longer than ``ClientConfig.mocap_timeout_s`` (see
    :mod:`throwopt.teleop.client`, "Mocap loss": the manual command holds, no new plan starts,
    the throw under way is kept until frames come back and show whether any are missing).

    Attributes:
        t_s: The tick that noticed (client clock) [s].
        last_arrival_s: When the newest frame used arrived (client clock) [s]; ``None``: no
            frame since the client's first tick.
        is_stream_over: The source says it has no more frames (a replayed recording ended).
    """

    t_s: float
    last_arrival_s: float | None
    is_stream_over: bool = False


@dataclass(frozen=True, slots=True)
class MocapRestored:
    """Mocap frames used again after a :class:`MocapLost`.

    Attributes:
        t_s: The tick that used them (client clock) [s].
        lost_for_s: From the tick that noticed the loss to this one [s].
        frame_gap_s: Frame time (mocap clock) from the last frame used before the loss to the
            first one used after it [s]; ``inf`` when no frame was used before, negative when
            the stream restarted its clock.
        is_throw_kept: Whether the throw under way was kept: the frames were only late
            (``0 < frame_gap_s <= mocap_timeout_s``). Otherwise it was forgotten
            (:mod:`throwopt.teleop.client`, "Mocap loss").
    """

    t_s: float
    lost_for_s: float
    frame_gap_s: float = math.inf
    is_throw_kept: bool = False


@dataclass(frozen=True, slots=True)
class FrameAdmission:
    """What the intake made of one frame.

    Attributes:
        is_used: The frame is used (else it was dropped, and the others are false).
        is_restart: It is the first frame of a restarted stream: the throw under way and the
            manual filter start afresh, and a plan in flight is no longer wanted.
        has_gap: It is the first frame used after a loss, and frames are missing before it
            (or the stream restarted): the throw under way cannot be followed across the gap.
    """

    is_used: bool
    is_restart: bool = False
    has_gap: bool = False


_DROPPED = FrameAdmission(is_used=False)


def _is_only_late(frame_gap_s: float, timeout_s: float) -> bool:
    """Whether frames back after a loss were only late: the first one used after it follows
    the last one used before it by ``frame_gap_s`` [s] of frame time, more than 0 and at
    most ``timeout_s`` [s] (``ClientConfig.mocap_timeout_s``)."""
    return 0.0 < frame_gap_s <= timeout_s + 1e-9


class MocapIntake:
    """Time order, duplicates, stream restarts and mocap loss (see the module docstring).

    Args:
        config: The client's settings (``stream_restart_frames``, ``mocap_timeout_s``).
        counters: Where frames, dropped frames, restarts and losses are counted.
    """

    def __init__(self, config: ClientConfig, counters: ClientCounters) -> None:
        self.config = config
        self.counters = counters
        self.lock = SourceLock(
            max_time_lead_s=config.mocap_max_time_lead_s,
            source=config.mocap_source,
            takeover_s=config.mocap_source_takeover_s,
        )
        self._last_frame_t_s = -math.inf
        self._out_of_order = 0  # frames in a row not after the last one used
        self._latest_arrival_s: float | None = None
        self._has_new_frames = False  # a frame used since the last watch
        self._first_tick_s: float | None = None
        self._is_lost = False
        self._lost_s = math.nan
        #: frames back after a loss: the frame-time gap, judged at the first frame used
        self._return_gap_s: float | None = None

    @property
    def is_lost(self) -> bool:
        """Whether the mocap stream counts as lost (``ClientConfig.mocap_timeout_s``)."""
        return self._is_lost

    @property
    def latest_arrival_s(self) -> float | None:
        """Arrival time of the newest frame used (client clock) [s]; ``None``: none yet."""
        return self._latest_arrival_s

    def admit(self, received: ReceivedFrame) -> FrameAdmission:
        """Whether ``received`` is used, and what it says of the stream (:class:`FrameAdmission`).
        Called for every frame, in the order they arrived, before the detector sees it."""
        last_t_s = self._last_frame_t_s
        t_s = received.frame.t_s
        origin = received.origin
        if origin is None:
            is_used, is_restart = self._in_time_order(t_s, may_restart=True)
            if not is_used:
                return _DROPPED
        else:
            verdict = self.lock.admit(origin, t_s, received.arrival_s)
            if not verdict.is_used:
                if verdict is Verdict.FOREIGN:
                    self.counters.frames_foreign += 1
                elif verdict is Verdict.AHEAD:
                    self.counters.frames_ahead += 1
                else:
                    self.counters.frames_dropped += 1
                return _DROPPED
            is_restart = verdict is Verdict.RESTART
            if is_restart:
                self.counters.stream_restarts += 1
                self._last_frame_t_s = -math.inf  # the new session's clock
                self._out_of_order = 0
            is_used, _ = self._in_time_order(t_s, may_restart=False)
            if not is_used:
                return _DROPPED
        has_gap = False
        if self._is_lost and self._return_gap_s is None:
            # the first frame back after a loss: were frames missing, or only late?
            if is_restart and origin is not None:
                self._return_gap_s = min(t_s - last_t_s, 0.0)  # a restart: the throw is gone
                has_gap = True
            else:
                has_gap = not self._judge_return(last_t_s, t_s)
        self.counters.frames += 1
        self._latest_arrival_s = received.arrival_s
        self._has_new_frames = True
        return FrameAdmission(is_used=True, is_restart=is_restart, has_gap=has_gap)

    def watch(
        self, now_s: float, *, is_stream_over: bool = False, is_safe_state: bool = False
    ) -> MocapLost | MocapRestored | None:
        """Whether the mocap stream was lost or came back at the tick at ``now_s`` [s], after
        the tick's frames were admitted. ``is_stream_over``: the source has no more frames;
        ``is_safe_state``: the client is in its safe state (both only for the log)."""
        has_new_frames, self._has_new_frames = self._has_new_frames, False
        timeout_s = self.config.mocap_timeout_s
        if self._first_tick_s is None:
            self._first_tick_s = float(now_s)
        if timeout_s is None:
            return None
        if self._is_lost:
            if not has_new_frames:
                return None
            return self._restored(now_s, timeout_s, is_safe_state)
        last_s = self._latest_arrival_s
        since_s = self._first_tick_s if last_s is None else last_s
        if now_s - since_s <= timeout_s + 1e-9:
            return None
        self._is_lost = True
        self._lost_s = float(now_s)
        self.counters.mocap_losses += 1
        logger.log(
            logging.INFO if is_stream_over else logging.WARNING,
            "mocap lost at %.3f s: %s for %.0f ms (mocap_timeout_s %.0f ms)%s; %s, no new "
            "plan starts, the throw under way is kept until frames show whether any are missing",
            now_s,
            "no frame since the start" if last_s is None else "no new frame",
            1e3 * (now_s - since_s),
            1e3 * timeout_s,
            ": the recording is over" if is_stream_over else "",
            "the safe state holds"
            if is_safe_state
            else "the manual command holds its position, a running plan goes on",
        )
        # the throw under way is kept: whether its frames are gone or only late is known when
        # they come back (admit), by frame time
        self._return_gap_s = None
        return MocapLost(float(now_s), last_s, is_stream_over)

    def _restored(self, now_s: float, timeout_s: float, is_safe_state: bool) -> MocapRestored:
        """Frames used again after a loss: what the first of them said (module docstring)."""
        self._is_lost = False
        lost_for_s = float(now_s) - self._lost_s
        gap_s = math.inf if self._return_gap_s is None else self._return_gap_s
        self._return_gap_s = None
        is_kept = _is_only_late(gap_s, timeout_s)
        if is_kept:
            how = (
                f"the frames were only late ({1e3 * gap_s:.1f} ms of frame time from the "
                f"last one before, at most mocap_timeout_s {1e3 * timeout_s:.0f} ms): the "
                "throw under way is kept"
            )
        elif math.isinf(gap_s):
            how = "the first frames since the start"
        elif gap_s <= 0.0:
            how = "the stream restarted: the throw under way is forgotten"
        else:
            how = (
                f"{1e3 * gap_s:.0f} ms of frame time missing (more than mocap_timeout_s "
                f"{1e3 * timeout_s:.0f} ms): the throw under way is forgotten"
            )
        then = (
            "the client stays in its safe state until clear_fault"
            if is_safe_state
            else "manual control follows the operator again"
        )
        logger.warning(
            "mocap restored at %.3f s after %.3f s lost; %s; %s",
            now_s,
            lost_for_s,
            how,
            then,
        )
        return MocapRestored(float(now_s), lost_for_s, float(gap_s), is_kept)

    def _judge_return(self, last_t_s: float, first_t_s: float) -> bool:
        """The first frame used after a loss, at ``first_t_s`` (mocap clock) [s], against the
        last one used before it, at ``last_t_s`` [s]: whether the frames were only late (the
        throw under way goes on), rather than missing or from a restarted stream."""
        gap_s = first_t_s - last_t_s  # inf: no frame before
        self._return_gap_s = gap_s
        timeout_s = self.config.mocap_timeout_s
        return timeout_s is not None and _is_only_late(gap_s, timeout_s)

    def _in_time_order(self, t_s: float, *, may_restart: bool) -> tuple[bool, bool]:
        """Whether a frame at ``t_s`` may be used (after the last one used, or, if
        ``may_restart``, the first of a restarted stream: ``ClientConfig.stream_restart_frames``),
        and whether it restarts the stream. The others are counted."""
        if t_s > self._last_frame_t_s and math.isfinite(t_s):
            self._last_frame_t_s = t_s
            self._out_of_order = 0
            return True, False
        self._out_of_order += 1
        if (
            may_restart
            and math.isfinite(t_s)
            and self._out_of_order >= self.config.stream_restart_frames
        ):
            logger.warning(
                "mocap stream restarted: %d frames in a row before the last one used (%.4f s), "
                "now at %.4f s; the detector and the manual filter start afresh",
                self._out_of_order,
                self._last_frame_t_s,
                t_s,
            )
            self.counters.stream_restarts += 1
            self._last_frame_t_s = t_s
            self._out_of_order = 0
            return True, True
        self.counters.frames_dropped += 1
        if self._out_of_order == 1:
            logger.warning(
                "mocap frame at t=%r s is not after the last one used (%.4f s): dropped "
                "(ClientCounters.frames_dropped; %s)",
                t_s,
                self._last_frame_t_s,
                f"{self.config.stream_restart_frames} in a row restart the stream"
                if may_restart
                else "only the source's new session restarts the stream",
            )
        return False, False
