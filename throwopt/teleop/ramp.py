"""The alpha ramp: the blend ratio along an online 1-DoF Ruckig trajectory.

:class:`~throwopt.teleop.blend.Blender` raises alpha along one ramp when a plan engages and
lowers it along another at the hand-back. The ramp only proposes the next tick's value; the
blender may hold it back (to keep the command within the velocity limit) and commits what it
used, after which the ramp restarts from there.
"""

from __future__ import annotations

import ruckig

from throwopt.errors import StateError

__all__ = ["AlphaRamp"]


class AlphaRamp:
    """alpha along an online 1-DoF Ruckig trajectory (state kept between ticks).

    Args:
        period_s: The control period [s]: one :meth:`propose` per tick.
    """

    def __init__(self, period_s: float) -> None:
        self._otg = ruckig.Ruckig(1, period_s)
        self._inp = ruckig.InputParameter(1)
        self._out = ruckig.OutputParameter(1)
        self.period_s = period_s
        self.value = 0.0
        self.rate = 0.0
        self.is_finished = True

    def start(
        self,
        value: float,
        rate: float,
        target: float,
        max_rate: float,
        max_accel: float,
        max_jerk: float,
    ) -> None:
        """A new ramp from ``value`` at ``rate`` [1/s] to rest at ``target``, within
        ``max_rate`` [1/s], ``max_accel`` [1/s^2] and ``max_jerk`` [1/s^3]."""
        self._otg.reset()
        self._inp.current_position = [value]
        self._inp.current_velocity = [rate]
        self._inp.current_acceleration = [0.0]
        self._inp.target_position = [target]
        self._inp.target_velocity = [0.0]
        self._inp.target_acceleration = [0.0]
        self._inp.max_velocity = [max_rate]
        self._inp.max_acceleration = [max_accel]
        self._inp.max_jerk = [max_jerk]
        self.value = value
        self.rate = rate
        self.is_finished = False

    def propose(self) -> tuple[float, float, bool]:
        """The next tick's (value, rate, finished) without committing it."""
        result = self._otg.update(self._inp, self._out)
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise StateError(f"Ruckig failed on alpha ({result}) from {self.value} to target")
        return (
            float(self._out.new_position[0]),
            float(self._out.new_velocity[0]),
            result == ruckig.Result.Finished,
        )

    def commit(self, value: float, rate: float, finished: bool, *, is_exact: bool) -> None:
        """Take ``value`` at ``rate`` [1/s] as this tick's: the proposal itself (``is_exact``)
        or a value the blender held back, from which the ramp restarts."""
        if is_exact:
            self._out.pass_to_input(self._inp)
        else:
            # Held back by the velocity limit: restart Ruckig from where alpha really is.
            self._otg.reset()
            self._inp.current_position = [value]
            self._inp.current_velocity = [rate]
            self._inp.current_acceleration = [0.0]
        self.value = value
        self.rate = rate
        self.is_finished = finished and is_exact
