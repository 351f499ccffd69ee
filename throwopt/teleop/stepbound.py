"""The final step bound: no command sent steps further than the velocity limit allows.

The command the client sends is the blender's, bounded once more against the position sent
last: no joint moves further than ``BlendConfig.velocity_margin`` of its velocity limit times
``period_s`` in one tick. The blend keeps to that by itself; should its inputs ever leave it no
way to, the step is held back there (counted in ``ClientCounters.commands_bounded`` and
logged). A blend output that is not finite is never sent: the last command sent is held
instead (zero velocity, gravity feed-forward, manual gains; ``ClientCounters.commands_not_finite``).
Both are logged the first time, then as a count now and then
(``ClientConfig.fault_log_interval_s``).
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np

from throwopt.errors import StateError
from throwopt.robot.model import RobotModel
from throwopt.teleop.blend import BlendOutput
from throwopt.teleop.config import ClientConfig
from throwopt.teleop.counters import ClientCounters
from throwopt.teleop.manual import ManualCommand
from throwopt.teleop.repeatlog import RepeatLog

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["StepBound"]

#: The fields of a :class:`BlendOutput` that go to the motors.
_SENT_FIELDS = ("q_cmd_rad", "dq_cmd_rad_s", "tau_ff_nm", "kp_nm_rad", "kd_nm_s_rad")


def _not_finite_fields(output: BlendOutput) -> list[str]:
    """The fields of ``output`` that would send the motors a value that is not finite."""
    return [name for name in _SENT_FIELDS if not np.all(np.isfinite(getattr(output, name)))]


class StepBound:
    """The bound of each tick's command against the one sent before (module docstring).

    Args:
        model: The robot model (velocity limits, joint names).
        config: The client's settings (``blend.velocity_margin``, ``period_s``).
        counters: Where bounded and non-finite commands are counted.
        manual: The manual command (its position, gains and gravity feed-forward make the hold
            of a command that is not finite).
    """

    def __init__(
        self,
        model: RobotModel,
        config: ClientConfig,
        counters: ClientCounters,
        manual: ManualCommand,
    ) -> None:
        self.model = model
        self.counters = counters
        self.manual = manual
        #: the position last sent [rad], and the most one tick may move it
        self.last_sent_q_rad: np.ndarray | None = None
        self._max_step_rad = config.blend.velocity_margin * model.max_dq_rad_s * config.period_s
        interval = config.fault_log_interval_s
        self._bound_log = RepeatLog(
            "command held back to the velocity limit", interval, logging.WARNING, logger
        )
        self._not_finite_log = RepeatLog(
            "blend output not finite: the last command sent is held",
            interval,
            logging.ERROR,
            logger,
        )

    def apply(
        self, now_s: float, output: BlendOutput, measured_q_rad: np.ndarray | None
    ) -> BlendOutput:
        """The command to send at the tick at ``now_s`` [s]: ``output`` with its position held
        to one step of the velocity limit from the one sent last; an output that is not finite
        replaced by the hold of the last command sent (else of ``measured_q_rad`` [rad], else
        of the manual command). Its position becomes the one sent last."""
        bounded = self._bounded(now_s, output, measured_q_rad)
        self.last_sent_q_rad = np.array(bounded.q_cmd_rad)
        return bounded

    def note_sent(self, q_rad: np.ndarray | None) -> None:
        """The position sent last is ``q_rad`` [rad] (a hold, or where the arm is when the
        safe state is cleared); ``None``: nothing is commanded any more."""
        self.last_sent_q_rad = q_rad

    def flush_logs(self) -> None:
        """Log the counts of the bounded and of the non-finite commands in all."""
        for log in (self._bound_log, self._not_finite_log):
            log.flush()

    def _bounded(
        self, now_s: float, output: BlendOutput, measured_q_rad: np.ndarray | None
    ) -> BlendOutput:
        bad = _not_finite_fields(output)
        if bad:
            return self._held_output(now_s, output, bad, measured_q_rad)
        last = self.last_sent_q_rad
        if last is None:
            return output
        step = np.asarray(output.q_cmd_rad) - last
        limit = self._max_step_rad
        if np.all(np.abs(step) <= limit * (1.0 + 1e-9)):
            return output
        j = int(np.argmax(np.abs(step) / limit))
        self.counters.commands_bounded += 1
        self._bound_log.hit(
            now_s,
            f"{output.phase.value} at {now_s:.3f} s: {self.model.joint_names[j]} would step "
            f"{step[j]:+.4f} rad, more than {limit[j]:.4f} rad in one tick",
        )
        q = last + np.clip(step, -limit, limit)
        q.setflags(write=False)
        return dataclasses.replace(output, q_cmd_rad=q)

    def _held_output(
        self,
        now_s: float,
        output: BlendOutput,
        bad: list[str],
        measured_q_rad: np.ndarray | None,
    ) -> BlendOutput:
        """``output`` (its fields ``bad`` not finite) replaced by a hold: the last position sent
        (else the measured one, else the manual command's), zero velocity, gravity
        feed-forward, manual gains."""
        candidates = [self.last_sent_q_rad, measured_q_rad, self.manual.q_rad]
        q = next((c.copy() for c in candidates if c is not None and np.all(np.isfinite(c))), None)
        if q is None:
            raise StateError(
                f"tick at {now_s:.3f} s: the blend output is not finite ({', '.join(bad)}) and "
                "no finite position is known to hold"
            )
        self.counters.commands_not_finite += 1
        self._not_finite_log.hit(
            now_s, f"{output.phase.value} at {now_s:.3f} s: {', '.join(bad)} not finite"
        )
        manual = self.manual
        dq, tau = np.zeros_like(q), manual.gravity_nm(q)
        kp, kd = manual.kp_nm_rad.copy(), manual.kd_nm_s_rad.copy()
        for array in (q, dq, tau, kp, kd):
            array.setflags(write=False)
        return dataclasses.replace(
            output, q_cmd_rad=q, dq_cmd_rad_s=dq, tau_ff_nm=tau, kp_nm_rad=kp, kd_nm_s_rad=kd
        )
