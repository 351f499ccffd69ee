"""The network: the Zenoh wire schema, sessions and the plan client."""

from __future__ import annotations

__all__: list[str] = []
