"""The throwopt programs: the planner service, the headless teleop client and the mocap bridge.

Each module has a pure-ish core (a class taking an open Zenoh session and its other edges) and a
``run(args) -> int`` used by the matching ``throwopt`` sub-command, which opens the session, the
bus and the clock, handles SIGTERM/SIGINT and closes everything it opened.
"""

from __future__ import annotations

__all__: list[str] = []
