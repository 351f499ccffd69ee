"""The AK80 actuators: the MIT-mode command, the CAN codec and the driver on a python-can bus."""

from __future__ import annotations

__all__: list[str] = []
