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

    ``frames_foreign``: mocap frames of a second publisher, dropped; ``frames_ahead``: mocap
    frames of the followed one that jumped ahead in time, dropped
    (:mod:`throwopt.teleop.sourcelock`).

    ``rejected_<kind>``: plans and re-plans the client's check rejected, by the kind of failure
    (:data:`~throwopt.teleop.recompute.REJECTION_KINDS`): ``malformed``, ``limits``, ``samples``
    (its 1 ms samples do not integrate their own velocities and accelerations), ``gains``
    (stiffer than the client's band), ``request`` (answers another request), ``target`` (its
    ball misses the request's speed or direction), ``frames`` (its frames do not reproduce its
    own samples), ``motor_range`` (a position setpoint inside the joint's range that its motor's
    mounting, direction and zero offset, puts outside the codec's position range).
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
    frames_foreign: int = 0
    frames_ahead: int = 0
    stream_restarts: int = 0
    mocap_losses: int = 0
    holds_unacknowledged: int = 0
    commands_bounded: int = 0
    commands_not_finite: int = 0
    rejected_malformed: int = 0
    rejected_limits: int = 0
    rejected_samples: int = 0
    rejected_gains: int = 0
    rejected_request: int = 0
    rejected_target: int = 0
    rejected_release: int = 0
    rejected_frames: int = 0
    rejected_motor_range: int = 0

    def copy(self) -> ClientCounters:
        return dataclasses.replace(self)
