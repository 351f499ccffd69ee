"""The throw envelope: the fastest reachable release speed per direction, from the ready pose.

Computed by bisection on the speed with the planner's own feasibility (a plan that solves and
passes the sample check), so the table means exactly what the planner can do. The planner uses
it to refuse requests beyond reach with the number (status ``infeasible``). The shipped table
(``throwopt/data/envelope.json``) is regenerated with ``throwopt envelope --json ...
--write-default``; it records the URDF's SHA-256 and is ignored if the URDF changed.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path

from throwopt.planner.reach import ReachableSpeed, envelope_from_table
from throwopt.planner.request import PlanRequest
from throwopt.planner.solver import Planner

logger = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_ENVELOPE_PATH",
    "Envelope",
    "compute_envelope",
    "load_default_envelope",
    "reachable_speed",
]

DEFAULT_ENVELOPE_PATH = Path(__file__).resolve().parents[1] / "data" / "envelope.json"


@dataclass(frozen=True, slots=True)
class Envelope:
    """Reachable speed [m/s] indexed ``[azimuth][elevation]``."""

    azimuth_deg: tuple[float, ...]
    elevation_deg: tuple[float, ...]
    max_speed_mps: tuple[tuple[float, ...], ...]
    urdf_sha256: str = ""

    def as_table(
        self,
    ) -> tuple[tuple[float, ...], tuple[float, ...], tuple[tuple[float, ...], ...]]:
        return self.azimuth_deg, self.elevation_deg, self.max_speed_mps

    def to_json(self) -> dict:
        return {
            "azimuth_deg": list(self.azimuth_deg),
            "elevation_deg": list(self.elevation_deg),
            "max_speed_mps": [list(row) for row in self.max_speed_mps],
            "urdf_sha256": self.urdf_sha256,
        }


def urdf_digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def compute_envelope(
    planner: Planner,
    azimuth_deg: list[float],
    elevation_deg: list[float],
    *,
    high_mps: float = 14.0,
    tol_mps: float = 0.1,
    agility: float = 0.5,
) -> Envelope:
    """Bisect the reachable speed for each direction (the planner's envelope table is ignored)."""
    table = []
    for az in azimuth_deg:
        row = []
        for el in elevation_deg:
            lo, hi = 0.0, high_mps
            while hi - lo > tol_mps:
                speed = (lo + hi) / 2
                plan = planner.solve(PlanRequest(az, el, speed, agility=agility))
                if plan.status.is_usable:
                    lo = speed
                else:
                    hi = speed
            row.append(round(lo, 3))
            logger.info("envelope az=%.0f el=%.0f: %.2f m/s", az, el, lo)
        table.append(tuple(row))
    return Envelope(
        azimuth_deg=tuple(float(a) for a in azimuth_deg),
        elevation_deg=tuple(float(e) for e in elevation_deg),
        max_speed_mps=tuple(table),
        urdf_sha256=urdf_digest(planner.model.urdf_path),
    )


def load_default_envelope(urdf_path: Path, path: Path = DEFAULT_ENVELOPE_PATH) -> Envelope | None:
    """The shipped table, if it exists and was made for this URDF."""
    if not path.is_file():
        return None
    data = json.loads(path.read_text())
    if data.get("urdf_sha256") != urdf_digest(urdf_path):
        logger.warning("%s was computed for another URDF; ignoring it", path)
        return None
    return Envelope(
        azimuth_deg=tuple(data["azimuth_deg"]),
        elevation_deg=tuple(data["elevation_deg"]),
        max_speed_mps=tuple(tuple(row) for row in data["max_speed_mps"]),
        urdf_sha256=data["urdf_sha256"],
    )


def reachable_speed(urdf_path: Path, path: Path = DEFAULT_ENVELOPE_PATH) -> ReachableSpeed | None:
    """The shipped table as a function ``(azimuth_deg, elevation_deg) -> speed [m/s]`` (bilinear,
    clamped at the grid's edges), or ``None`` if there is no table for this URDF."""
    table = load_default_envelope(urdf_path, path)
    return None if table is None else envelope_from_table(*table.as_table())
