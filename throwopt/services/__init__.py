"""The throwopt programs: the planner service, the headless teleop client and the mocap bridge.

Each program's module (``planner``, ``teleop``, ``bridge``) has a core (a class taking an open
Zenoh session and its other edges) and a ``run(args) -> int`` used by the matching ``throwopt``
sub-command, which opens the session, the bus and the clock, stops on SIGTERM/SIGINT
(``signals``) and closes everything it opened. Their parts: the planner's request lanes
(``lanes``); the teleop client's mocap sources (``mocap``, with OptiTrack's ``natnet``), the
arm it commands (``arm``) and its telemetry (``telemetry``).
"""

from __future__ import annotations

__all__: list[str] = []
