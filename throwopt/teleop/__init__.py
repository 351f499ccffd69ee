"""The headless teleop client core: blending, the speed map, the plan check, the clock."""

from __future__ import annotations

__all__: list[str] = []
