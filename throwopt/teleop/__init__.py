"""The headless teleop client core: the client and its parts (mocap intake, manual command,
plan lifecycle, blending, step bound, safe state), the speed map, the plan check, the clock."""

from __future__ import annotations

__all__: list[str] = []
