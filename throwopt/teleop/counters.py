"""What the teleop client counted so far (:class:`ClientCounters`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

__all__ = ["ClientCounters"]


@dataclass(slots=True)
class ClientCounters:
    """What happened so far (mutable counters, read them as a snapshot with ``copy``).

    Among them: ``mocap_losses``, the times the mocap stream was lost
    (``ClientConfig.mocap_timeout_s``); ``holds_unacknowledged``, HOLD commands of the safe
    state the motors did not acknowledge; ``commands_bounded``, ticks whose command the final
    step bound held back (the blend stepped further than the velocity limit allows: see
    :meth:`~throwopt.teleop.client.TeleopClient.tick`); ``commands_not_finite``, ticks whose
    blend output was not finite, for which the last command sent was held instead.
    """

    ticks: int = 0
    frames: int = 0
    throws_detected: int = 0
    plans_requested: int = 0
    plans_retried: int = 0
    plans_accepted: int = 0
    plans_late: int = 0
    plans_failed: int = 0
    plans_rejected: int = 0
    replans_requested: int = 0
    replans_accepted: int = 0
    replans_late: int = 0
    replans_failed: int = 0
    replans_rejected: int = 0
    motor_faults: int = 0
    missed_replies: int = 0
    frames_dropped: int = 0
    stream_restarts: int = 0
    mocap_losses: int = 0
    holds_unacknowledged: int = 0
    commands_bounded: int = 0
    commands_not_finite: int = 0

    def copy(self) -> ClientCounters:
        return dataclasses.replace(self)
