"""One MIT-mode command to one motor: the value every robot-side part passes around."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["MotorCommand"]


@dataclass(frozen=True, slots=True)
class MotorCommand:
    """A firmware command, held until the next one arrives.

    The motor applies ``tau = kp (p_rad - q) + kd (v_rad_s - dq) + tau_ff_nm``, saturated at its
    peak torque, at the output shaft.

    Attributes:
        p_rad: Position setpoint [rad].
        v_rad_s: Velocity setpoint [rad/s].
        kp: Position gain [N m / rad], 0..500.
        kd: Velocity gain [N m s / rad], 0..5.
        tau_ff_nm: Feed-forward torque [N m].
    """

    p_rad: float = 0.0
    v_rad_s: float = 0.0
    kp: float = 0.0
    kd: float = 0.0
    tau_ff_nm: float = 0.0
