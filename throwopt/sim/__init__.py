"""The simulated robot: the arm's physics, the ball, the AK80 motors and the robot process."""

from __future__ import annotations

__all__: list[str] = []
