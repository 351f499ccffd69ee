"""The operator: mocap recordings, retargeting, filters, throw detection and forecasts."""

from __future__ import annotations

__all__: list[str] = []
