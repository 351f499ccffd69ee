"""The manual-versus-assist experiment, its report, the demo and offline tuning."""

from __future__ import annotations

__all__: list[str] = []
