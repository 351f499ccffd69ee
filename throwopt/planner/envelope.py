"""The throw envelope: the fastest reachable release speed per direction, from the ready pose.

Found by bisection on the speed with the planner's own feasibility (a plan that solves and
passes the sample check), so the table means exactly what the planner can do
(:mod:`throwopt.planner.envelope_search` searches a whole grid quickly). The planner uses it to
refuse requests beyond reach with the number (status ``infeasible``).

A table holds for one arm *and one set of limits*: it records :func:`model_digest`, the URDF's
SHA-256 for the URDF's own limits and actuators, else a digest of the URDF and the limits in
force (:meth:`~throwopt.robot.model.RobotModel.with_limits`), and is ignored for any other.
The shipped table (``throwopt/data/envelope.json``, the URDF's limits) is regenerated with
``throwopt envelope --jobs 2 --write-default``.
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from throwopt.planner.reach import ReachableSpeed, envelope_from_table
from throwopt.planner.request import PlanRequest
from throwopt.planner.solver import Planner
from throwopt.robot.model import RobotModel

logger = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_ENVELOPE_PATH",
    "Envelope",
    "compute_envelope",
    "load_default_envelope",
    "load_envelope",
    "model_digest",
    "reachable_speed",
    "urdf_digest",
]

DEFAULT_ENVELOPE_PATH = Path(__file__).resolve().parents[1] / "data" / "envelope.json"


@dataclass(frozen=True, slots=True)
class Envelope:
    """Reachable speed [m/s] indexed ``[azimuth][elevation]``.

    Attributes:
        azimuth_deg, elevation_deg: The grid [deg].
        max_speed_mps: The fastest speed with a usable plan per direction [m/s].
        urdf_sha256: :func:`model_digest` of the model it was computed for.
        max_tau_nm, max_dq_rad_s, actuators: The limits it was computed with (for the reader;
            the digest is the key).
    """

    azimuth_deg: tuple[float, ...]
    elevation_deg: tuple[float, ...]
    max_speed_mps: tuple[tuple[float, ...], ...]
    urdf_sha256: str = ""
    max_tau_nm: tuple[float, ...] = ()
    max_dq_rad_s: tuple[float, ...] = ()
    actuators: tuple[str | None, ...] = ()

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
            "max_tau_nm": list(self.max_tau_nm),
            "max_dq_rad_s": list(self.max_dq_rad_s),
            "actuators": list(self.actuators),
        }

    @classmethod
    def from_json(cls, data: dict) -> Envelope:
        return cls(
            azimuth_deg=tuple(float(a) for a in data["azimuth_deg"]),
            elevation_deg=tuple(float(e) for e in data["elevation_deg"]),
            max_speed_mps=tuple(tuple(float(v) for v in row) for row in data["max_speed_mps"]),
            urdf_sha256=str(data.get("urdf_sha256", "")),
            max_tau_nm=tuple(float(v) for v in data.get("max_tau_nm", ())),
            max_dq_rad_s=tuple(float(v) for v in data.get("max_dq_rad_s", ())),
            actuators=tuple(data.get("actuators", ())),
        )

    def format(self) -> str:
        """The table as text: a header, then one line per azimuth."""
        lines = [
            "max release speed [m/s], rows azimuth, columns elevation "
            + str(list(self.elevation_deg))
        ]
        for az, row in zip(self.azimuth_deg, self.max_speed_mps, strict=True):
            lines.append(f"  az {az:+6.1f}: " + "  ".join(f"{v:5.2f}" for v in row))
        if self.max_tau_nm:
            lines.append(f"  limits: max_tau_nm {list(self.max_tau_nm)}")
        return "\n".join(lines)


def urdf_digest(path: Path) -> str:
    """The SHA-256 of a URDF file."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def model_digest(model: RobotModel) -> str:
    """The key of the tables made for ``model``: the URDF's SHA-256 when its limits and actuators
    are the URDF's own, else a SHA-256 of the URDF's, the torque and velocity limits and the
    armature (so a table for one set of limits is never used for another)."""
    urdf = urdf_digest(model.urdf_path)
    if model.has_urdf_limits:
        return urdf
    limits = {
        "urdf_sha256": urdf,
        "max_tau_nm": [float(v) for v in model.max_tau_nm],
        "max_dq_rad_s": [float(v) for v in model.max_dq_rad_s],
        "armature_kgm2": [float(v) for v in model.armature_kgm2],
    }
    return hashlib.sha256(json.dumps(limits, sort_keys=True).encode()).hexdigest()


def bisect_speed(
    planner: Planner,
    azimuth_deg: float,
    elevation_deg: float,
    *,
    low_mps: float = 0.0,
    high_mps: float = 14.0,
    tol_mps: float = 0.05,
    agility: float = 0.5,
) -> float:
    """The fastest speed [m/s] in ``[low_mps, high_mps]`` with a usable plan, by plain bisection
    with every solver of ``planner`` (the careful reference: no bracket, no shortcut). The
    planner's own envelope, if any, should be off."""
    lo, hi = low_mps, high_mps
    while hi - lo > tol_mps:
        speed = (lo + hi) / 2
        plan = planner.solve(PlanRequest(azimuth_deg, elevation_deg, speed, agility=agility))
        if plan.status.is_usable:
            lo = speed
        else:
            hi = speed
    return lo


def compute_envelope(
    planner: Planner,
    azimuth_deg: list[float],
    elevation_deg: list[float],
    *,
    high_mps: float = 14.0,
    tol_mps: float = 0.05,
    agility: float = 0.5,
    progress: Callable[[int, int, float, float, float], None] | None = None,
) -> Envelope:
    """Bisect the reachable speed for each direction from ``[0, high_mps]`` with every solver
    (:func:`bisect_speed`): slow and careful, the reference that
    :func:`~throwopt.planner.envelope_search.search_envelope` is checked against.
    ``progress(done, total, azimuth_deg, elevation_deg, speed_mps)`` after each direction."""
    table: list[tuple[float, ...]] = []
    total = len(azimuth_deg) * len(elevation_deg)
    for az in azimuth_deg:
        row: list[float] = []
        for el in elevation_deg:
            speed = bisect_speed(
                planner, az, el, high_mps=high_mps, tol_mps=tol_mps, agility=agility
            )
            row.append(round(speed, 3))
            logger.info("envelope az=%.0f el=%.0f: %.2f m/s", az, el, speed)
            if progress is not None:
                progress(len(table) * len(elevation_deg) + len(row), total, az, el, speed)
        table.append(tuple(row))
    return envelope_of(planner.model, azimuth_deg, elevation_deg, table)


def envelope_of(
    model: RobotModel,
    azimuth_deg: list[float],
    elevation_deg: list[float],
    table: list[tuple[float, ...]],
) -> Envelope:
    """An :class:`Envelope` of ``table`` for ``model`` (its digest and limits recorded)."""
    return Envelope(
        azimuth_deg=tuple(float(a) for a in azimuth_deg),
        elevation_deg=tuple(float(e) for e in elevation_deg),
        max_speed_mps=tuple(tuple(float(v) for v in row) for row in table),
        urdf_sha256=model_digest(model),
        max_tau_nm=tuple(float(v) for v in model.max_tau_nm),
        max_dq_rad_s=tuple(float(v) for v in model.max_dq_rad_s),
        actuators=tuple(model.actuators),
    )


def load_envelope(path: Path) -> Envelope | None:
    """An envelope file, or ``None`` if there is none."""
    if not Path(path).is_file():
        return None
    return Envelope.from_json(json.loads(Path(path).read_text()))


def load_default_envelope(
    urdf_path: Path, path: Path = DEFAULT_ENVELOPE_PATH, *, model: RobotModel | None = None
) -> Envelope | None:
    """The shipped table, if it exists and was made for this URDF (with ``model``: for this
    model's limits too, :func:`model_digest`)."""
    envelope = load_envelope(path)
    if envelope is None:
        return None
    expected = urdf_digest(urdf_path) if model is None else model_digest(model)
    if envelope.urdf_sha256 != expected:
        logger.warning("%s was computed for another URDF or other limits; ignoring it", path)
        return None
    return envelope


def reachable_speed(urdf_path: Path, path: Path = DEFAULT_ENVELOPE_PATH) -> ReachableSpeed | None:
    """The shipped table as a function ``(azimuth_deg, elevation_deg) -> speed [m/s]`` (bilinear,
    clamped at the grid's edges), or ``None`` if there is no table for this URDF."""
    table = load_default_envelope(urdf_path, path)
    return None if table is None else envelope_from_table(*table.as_table())
