"""The one mocap source the teleop client follows (:class:`SourceLock`).

Frames from the network carry their origin (:class:`~throwopt.net.wire.mocap.MocapOrigin`: the
publisher's ``source`` id, the ``session`` of this run of it, the frame's ``seq``). The lock is a
pure state machine fed with each frame's origin, time and arrival:

* **Lock.** The first frame locks the client onto its source and session (or, with
  ``ClientConfig.mocap_source``, the first frame of that source: the others are never taken).
* **A second publisher.** A frame of another source, or of another session of the locked
  source that does not announce a restart, is dropped (:attr:`Verdict.FOREIGN`, counted in
  ``ClientCounters.frames_foreign``), with one warning per stranger.
* **Order.** Within the session, a frame whose ``seq`` is not after the last one used (a
  duplicate, a replay) is dropped (:attr:`Verdict.STALE`).
* **Time jumps.** A frame whose time runs ahead of the last one used by more than its arrival
  does, plus ``ClientConfig.mocap_max_time_lead_s``, is dropped (:attr:`Verdict.AHEAD`,
  ``ClientCounters.frames_ahead``): a frame stamped 1000 s in the future moves nothing, and the
  frames after it are still measured against the last good one.
* **Restart.** A stream restart is the locked source announcing a new session: the first frame
  that arrives with a session id not seen before (``throwopt bridge`` starts a new session at
  every start; its frame 0 may be lost) is :attr:`Verdict.RESTART`, logged. With ``ClientConfig.mocap_source_takeover_s``
  set, another source may also take over once the locked one has been silent that long
  (logged); by default it never does.

The lock tells publishers apart; it cannot tell a peer that copies the bridge's ids from the
bridge. That is the network's access control (Zenoh TLS and ``access_control``).
"""

from __future__ import annotations

import logging
import math
from enum import Enum

from throwopt.net.wire.mocap import MocapOrigin

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["SourceLock", "Verdict"]


class Verdict(Enum):
    """What the lock made of one frame."""

    #: The locked stream's next frame.
    USED = "used"
    #: The first frame of the stream the lock now follows: the first ever, an announced
    #: restart or a take-over.
    LOCKED = "locked"
    RESTART = "restart"
    #: From another publisher or session: dropped.
    FOREIGN = "foreign"
    #: Not after the last frame used, by sequence number: dropped.
    STALE = "stale"
    #: Ahead in time of the last frame used by more than its arrival says: dropped.
    AHEAD = "ahead"

    @property
    def is_used(self) -> bool:
        return self in (Verdict.USED, Verdict.LOCKED, Verdict.RESTART)


class SourceLock:
    """Follows one mocap source and session (see the module docstring).

    Args:
        max_time_lead_s: How much further a frame's time may advance than its arrival since
            the last frame used [s] (network jitter).
        source: The only source id to lock onto (``None``: the first one heard).
        takeover_s: Silence of the locked source after which another may take over [s]
            (``None``: never).
    """

    def __init__(
        self,
        *,
        max_time_lead_s: float,
        source: str | None = None,
        takeover_s: float | None = None,
    ) -> None:
        self.max_time_lead_s = float(max_time_lead_s)
        self.source = source
        self.takeover_s = takeover_s
        self.locked: MocapOrigin | None = None
        self._last_t_s = math.nan
        self._last_arrival_s = math.nan
        self._sessions: set[tuple[str, str]] = set()
        self._strangers: set[tuple[str, str]] = set()
        self._is_ahead = False

    def admit(self, origin: MocapOrigin, t_s: float, arrival_s: float) -> Verdict:
        """The verdict on a frame from ``origin`` at ``t_s`` (mocap clock) [s] that arrived at
        ``arrival_s`` (client clock) [s]; the lock follows the frames it uses."""
        locked = self.locked
        if locked is None:
            if self.source is not None and origin.source != self.source:
                return self._foreign(origin, f"not the configured source {self.source!r}")
            logger.info(
                "mocap locked onto source %r session %r (seq %d)",
                origin.source,
                origin.session,
                origin.seq,
            )
            return self._follow(origin, t_s, arrival_s, Verdict.LOCKED)
        if origin.source == locked.source and origin.session == locked.session:
            if origin.seq <= locked.seq:
                return Verdict.STALE
            lead_s = (t_s - self._last_t_s) - (arrival_s - self._last_arrival_s)
            if not math.isfinite(t_s) or lead_s > self.max_time_lead_s:
                if not self._is_ahead:
                    logger.warning(
                        "mocap frame seq %d at t=%r s is %.3f s ahead of its arrival since the "
                        "last one used (at most %.3f s): dropped (ClientCounters.frames_ahead)",
                        origin.seq,
                        t_s,
                        lead_s,
                        self.max_time_lead_s,
                    )
                self._is_ahead = True
                return Verdict.AHEAD
            self._is_ahead = False
            return self._follow(origin, t_s, arrival_s, Verdict.USED)
        if origin.source == locked.source and (origin.source, origin.session) not in self._sessions:
            # the locked source's new session (its restart), from whichever frame of it comes
            # first: a lost first frame must not leave the client without mocap
            logger.warning(
                "mocap source %r restarted: session %r -> %r; the stream starts afresh",
                origin.source,
                locked.session,
                origin.session,
            )
            return self._follow(origin, t_s, arrival_s, Verdict.RESTART)
        silent_s = arrival_s - self._last_arrival_s
        if (
            self.takeover_s is not None
            and silent_s > self.takeover_s
            and (self.source is None or origin.source == self.source)
        ):
            logger.warning(
                "mocap source %r session %r takes over from %r session %r, silent for %.3f s "
                "(mocap_source_takeover_s %.3f s)",
                origin.source,
                origin.session,
                locked.source,
                locked.session,
                silent_s,
                self.takeover_s,
            )
            return self._follow(origin, t_s, arrival_s, Verdict.RESTART)
        return self._foreign(origin, f"the client follows {locked.source!r} {locked.session!r}")

    def _follow(
        self, origin: MocapOrigin, t_s: float, arrival_s: float, verdict: Verdict
    ) -> Verdict:
        self.locked = origin
        self._sessions.add((origin.source, origin.session))
        self._last_t_s = float(t_s)
        self._last_arrival_s = float(arrival_s)
        return verdict

    def _foreign(self, origin: MocapOrigin, why: str) -> Verdict:
        key = (origin.source, origin.session)
        if key not in self._strangers:
            self._strangers.add(key)
            logger.warning(
                "a second mocap publisher: source %r session %r; %s, its frames are dropped "
                "(ClientCounters.frames_foreign)",
                origin.source,
                origin.session,
                why,
            )
        return Verdict.FOREIGN
