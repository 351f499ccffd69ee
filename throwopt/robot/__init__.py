"""The robot: the URDF model, the figures it does not carry, and its symbolic dynamics."""

from __future__ import annotations

__all__: list[str] = []
