"""The simulated robot: the arm's physics (its joints and lacrosse head), the ball's flight, the
AK80 motors, the loopback CAN bus, the robot process and the lock-step simulator."""

from __future__ import annotations

__all__: list[str] = []
