"""Precomputed warm starts: optimal throws over the intent space, interpolated per request.

The fast path (:mod:`throwopt.planner.sqp`) converges in one or two iterations when it starts
near the answer. This table holds the frame accelerations of full-space optimal solutions
(fatrop/IPOPT on :mod:`throwopt.planner.ocp`) from the ready pose at rest, over a grid of
azimuth x elevation x *speed fraction* (the speed over the envelope's reachable speed for that
direction), for one discretisation (``n_throw``, ``n_brake``: the default agility). A request's
warm start is the trilinear interpolation of the eight surrounding solutions, clamped at the
grid's edges; a moving start is then bent onto it (:func:`adapt_to_start`).

The shipped table (``throwopt/data/warmstart.npz``) is regenerated with
``throwopt envelope --write-warmstart``; it records the URDF's SHA-256 and the settings it was
made for, and is ignored when either differs.
"""

from __future__ import annotations

import bisect
import functools
import hashlib
import json
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, TypeVar

import numpy as np

logger = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_MOVING_WARMSTART_PATH",
    "DEFAULT_WARMSTART_PATH",
    "MOVING_START",
    "WarmStartTable",
    "adapt_to_start",
    "build_table",
    "load_default_warmstart",
    "load_made_for",
    "merge_azimuths",
    "settings_digest",
]

DEFAULT_WARMSTART_PATH = Path(__file__).resolve().parents[1] / "data" / "warmstart.npz"
#: Throws from a typical *mid-throw* start (the median state at detection of synthetic operators,
#: see ``docs/planner.md``), for the shorter horizon of mid-throw starts.
DEFAULT_MOVING_WARMSTART_PATH = DEFAULT_WARMSTART_PATH.with_name("warmstart_moving.npz")
#: That start: (q, dq) [rad, rad/s].
MOVING_START = ((2.87, 0.26, 0.38, 1.80), (-3.0, -0.23, -2.39, -4.32))


def settings_digest(settings: object) -> str:
    """A short digest of the OCP settings a table was made for (``repr`` of the dataclass)."""
    return hashlib.sha256(repr(settings).encode()).hexdigest()[:16]


def _bracket(grid: list[float], value: float) -> tuple[int, int, float]:
    """Indices of the grid cell holding ``value`` (clamped to the increasing ``grid``) and the
    weight of the upper one."""
    if len(grid) == 1:
        return 0, 0, 0.0
    value = min(max(float(value), grid[0]), grid[-1])
    i = min(max(bisect.bisect_left(grid, value) - 1, 0), len(grid) - 2)
    return i, i + 1, (value - grid[i]) / (grid[i + 1] - grid[i])


@dataclass(frozen=True)
class WarmStartTable:
    """Frame accelerations of optimal throws over a grid of intents.

    Attributes:
        azimuth_deg, elevation_deg, speed_fraction: The grid axes (increasing).
        reach_mps: ``(n_az, n_el)`` reachable speed the fractions refer to [m/s].
        accelerations: ``(n_az, n_el, n_frac, N, nq)`` [rad/s^2]; NaN where no solution was found.
        start_q_rad: The start pose the table was solved from.
        n_throw, n_brake: The discretisation.
        urdf_sha256, settings: What the table was made for.
        start_dq_rad_s: The start velocity (zero: from rest).
    """

    azimuth_deg: np.ndarray
    elevation_deg: np.ndarray
    speed_fraction: np.ndarray
    reach_mps: np.ndarray
    accelerations: np.ndarray
    start_q_rad: np.ndarray
    n_throw: int
    n_brake: int
    urdf_sha256: str
    settings: str
    start_dq_rad_s: np.ndarray | None = None

    @property
    def start_state(self) -> np.ndarray:
        """``(q, dq)`` the table's throws start from."""
        dq = np.zeros_like(self.start_q_rad) if self.start_dq_rad_s is None else self.start_dq_rad_s
        return np.concatenate([self.start_q_rad, dq])

    def __post_init__(self) -> None:
        n_az, n_el, n_frac = (
            len(self.azimuth_deg),
            len(self.elevation_deg),
            len(self.speed_fraction),
        )
        if self.accelerations.shape[:3] != (n_az, n_el, n_frac):
            raise ValueError(
                f"accelerations have shape {self.accelerations.shape}, grid is "
                f"{(n_az, n_el, n_frac)}"
            )
        if self.reach_mps.shape != (n_az, n_el):
            raise ValueError(f"reach_mps has shape {self.reach_mps.shape}, grid is {(n_az, n_el)}")

    def reach(self, azimuth_deg: float, elevation_deg: float) -> float:
        """Bilinear reachable speed from the table's own reach grid [m/s]."""
        return self._reach_in(
            _bracket(self.azimuth_deg.tolist(), azimuth_deg),
            _bracket(self.elevation_deg.tolist(), elevation_deg),
        )

    def _reach_in(
        self, azimuth: tuple[int, int, float], elevation: tuple[int, int, float]
    ) -> float:
        """:meth:`reach` in the cell of the azimuth's and the elevation's brackets."""
        i0, i1, wa = azimuth
        j0, j1, we = elevation
        r = self.reach_mps
        return float(
            (1 - wa) * ((1 - we) * r[i0, j0] + we * r[i0, j1])
            + wa * ((1 - we) * r[i1, j0] + we * r[i1, j1])
        )

    def lookup(
        self, azimuth_deg: float, elevation_deg: float, speed_mps: float
    ) -> np.ndarray | None:
        """Trilinear interpolation of the accelerations ``(N, nq)`` (clamped at the edges).

        Corners without a solution (NaN: the build found none there) are left out and the
        others' weights renormalised; ``None`` if no surrounding corner has one.
        """
        azimuth = i0, i1, wa = _bracket(self.azimuth_deg.tolist(), azimuth_deg)
        elevation = j0, j1, we = _bracket(self.elevation_deg.tolist(), elevation_deg)
        reach = self._reach_in(azimuth, elevation)
        k0, k1, ws = _bracket(self.speed_fraction.tolist(), speed_mps / reach if reach > 0 else 0.0)
        n_el, n_frac = self.accelerations.shape[1:3]
        corners: list[int] = []  # each corner's index in the flattened grid
        weights: list[float] = []
        for i, wi in ((i0, 1 - wa), (i1, wa)):
            for j, wj in ((j0, 1 - we), (j1, we)):
                for k, wk in ((k0, 1 - ws), (k1, ws)):
                    weight = wi * wj * wk
                    if weight != 0.0:
                        corners.append((i * n_el + j) * n_frac + k)
                        weights.append(weight)
        if not corners:
            return None
        shape = self.accelerations.shape[3:]
        stack = self.accelerations.reshape(len(self.accelerations) * n_el * n_frac, -1).take(
            corners, axis=0
        )
        finite = np.isfinite(stack).all(axis=1)
        if not finite.all():
            stack = stack[finite]
            weights = [w for w, ok in zip(weights, finite.tolist(), strict=True) if ok]
        total_weight = sum(weights)
        if total_weight <= 1e-9:
            return None
        # the weighted corners summed in order (a reduction over the first axis adds its rows
        # one after the other)
        weighted = stack * np.array(weights)[:, None]
        return (weighted.sum(axis=0) / total_weight).reshape(shape)

    # ------------------------------------------------------------------ files
    def save(self, path: Path) -> None:
        meta = {
            "n_throw": self.n_throw,
            "n_brake": self.n_brake,
            "urdf_sha256": self.urdf_sha256,
            "settings": self.settings,
        }
        np.savez_compressed(
            path,
            azimuth_deg=self.azimuth_deg,
            elevation_deg=self.elevation_deg,
            speed_fraction=self.speed_fraction,
            reach_mps=self.reach_mps,
            accelerations=self.accelerations.astype(np.float32),
            start_q_rad=self.start_q_rad,
            start_dq_rad_s=self.start_state[len(self.start_q_rad) :],
            meta=np.array(json.dumps(meta)),
        )

    @classmethod
    def load(cls, path: Path) -> WarmStartTable:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            return cls(
                azimuth_deg=np.asarray(data["azimuth_deg"], dtype=float),
                elevation_deg=np.asarray(data["elevation_deg"], dtype=float),
                speed_fraction=np.asarray(data["speed_fraction"], dtype=float),
                reach_mps=np.asarray(data["reach_mps"], dtype=float),
                accelerations=np.asarray(data["accelerations"], dtype=float),
                start_q_rad=np.asarray(data["start_q_rad"], dtype=float),
                n_throw=int(meta["n_throw"]),
                n_brake=int(meta["n_brake"]),
                urdf_sha256=str(meta["urdf_sha256"]),
                settings=str(meta["settings"]),
                start_dq_rad_s=np.asarray(data["start_dq_rad_s"], dtype=float)
                if "start_dq_rad_s" in data.files
                else None,
            )


class _MadeFor(Protocol):
    """What a shipped table records it was made for."""

    @property
    def urdf_sha256(self) -> str: ...

    @property
    def settings(self) -> str: ...


_Keyed = TypeVar("_Keyed", bound=_MadeFor)


def load_made_for(
    load: Callable[[Path], _Keyed], urdf_sha256: str, settings: str, path: Path, what: str
) -> _Keyed | None:
    """``load(path)``, if the file exists, reads, and was made for this URDF and these settings
    (its ``urdf_sha256`` and ``settings``); else ``None`` (with a warning naming ``what`` when
    the file is there but unusable)."""
    if not path.is_file():
        return None
    try:
        loaded = load(path)
    except (OSError, ValueError, KeyError) as exc:
        logger.warning("ignoring the %s %s: %s", what, path, exc)
        return None
    if loaded.urdf_sha256 != urdf_sha256 or loaded.settings != settings:
        logger.warning("%s was made for another URDF or other settings; ignoring it", path)
        return None
    return loaded


def load_default_warmstart(
    urdf_sha256: str, settings: str, path: Path = DEFAULT_WARMSTART_PATH
) -> WarmStartTable | None:
    """The shipped table, if it exists and was made for this URDF and these settings."""
    return load_made_for(WarmStartTable.load, urdf_sha256, settings, path, "warm-start table")


def adapt_to_start(
    accelerations: np.ndarray,
    table_start: np.ndarray,
    start: np.ndarray,
    period_s: float,
    frames: int,
) -> np.ndarray:
    """Bend a trajectory planned from ``table_start`` (state ``(q, dq)``) so that it starts
    from ``start`` and rejoins the original after ``frames`` frames.

    Adds to the first ``frames`` accelerations the least-squares-smallest correction that
    cancels the start's position and velocity difference by then; from there on (and so at the
    release, if ``frames`` is before it) the motion is the original one.
    """
    a = np.array(accelerations, dtype=float)
    nq = a.shape[1]
    frames = int(min(max(frames, 1), a.shape[0]))
    dq0 = np.asarray(start[:nq]) - np.asarray(table_start[:nq])
    dv0 = np.asarray(start[nq:]) - np.asarray(table_start[nq:])
    h = float(period_s)
    target = np.empty((2, nq))
    np.negative(dv0, out=target[0])
    np.negative(dq0 + frames * h * dv0, out=target[1])
    a[:frames] += _rejoin_map(frames, h) @ target  # (frames, nq) least-norm per joint
    return a


@functools.lru_cache(maxsize=64)
def _rejoin_map(frames: int, h: float) -> np.ndarray:
    """``M^T (M M^T)^-1`` of :func:`adapt_to_start` (read-only, ``(frames, 2)``), where ``M``
    ``(2, frames)`` is the change of the velocity and the position after ``frames`` frames of
    ``h`` [s] per unit change of each frame's acceleration: the least-norm change of the
    accelerations that moves the state there by a given amount."""
    j = np.arange(frames)
    # after `frames` frames: dq_M = dv0 + h sum c_j, q_M = dq0 + M h dv0 + h^2 sum (M-j-1/2) c_j
    M = np.vstack([np.full(frames, h), h * h * (frames - j - 0.5)])
    rejoin = np.linalg.solve(M @ M.T, M).T
    rejoin.flags.writeable = False
    return rejoin


def build_table(
    planner: object,
    azimuth_deg: list[float],
    elevation_deg: list[float],
    speed_fraction: list[float],
    reach: object,
    *,
    agility: float = 0.5,
    urdf_sha256: str = "",
    start_q_rad: tuple[float, ...] | None = None,
    start_dq_rad_s: tuple[float, ...] | None = None,
) -> WarmStartTable:
    """Solve the grid with ``planner`` (a :class:`~throwopt.planner.solver.Planner` configured
    without the SQP, so every entry is a full-space optimum) from ``start_q_rad``,
    ``start_dq_rad_s`` (default: its ready pose at rest).

    ``reach(az, el)`` gives the speed the fractions refer to. Entries that fail are NaN (and a
    request near them falls back to the other solvers).
    """
    from throwopt.planner.request import PlanRequest

    solve = planner.solve  # type: ignore[attr-defined]
    config = planner.config  # type: ignore[attr-defined]
    nq = planner.model.nq  # type: ignore[attr-defined]
    q_start = tuple(config.ready_pose_rad if start_q_rad is None else start_q_rad)
    dq_start = tuple(0.0 for _ in range(nq)) if start_dq_rad_s is None else tuple(start_dq_rad_s)
    n_throw = planner._horizon(agility, np.asarray(dq_start))  # type: ignore[attr-defined]
    n_frames = n_throw + config.n_brake
    h = config.settings.period_s
    steps = int(round(h / 1e-3))
    shape = (len(azimuth_deg), len(elevation_deg), len(speed_fraction), n_frames, nq)
    acc = np.full(shape, np.nan)
    reach_grid = np.zeros(shape[:2])
    for i, az in enumerate(azimuth_deg):
        for j, el in enumerate(elevation_deg):
            top = float(reach(az, el))  # type: ignore[operator]
            reach_grid[i, j] = top
            for k, frac in enumerate(speed_fraction):
                request = PlanRequest(
                    az, el, frac * top, q_start, dq_start, agility=agility, timeout_ms=60e3
                )
                plan = solve(request)
                if not plan.status.is_usable or plan.frames is None:
                    logger.warning("warm start az=%g el=%g frac=%g: %s", az, el, frac, plan.message)
                    continue
                if plan.frames.release_index != n_throw:
                    logger.warning("warm start az=%g el=%g frac=%g: other n_throw", az, el, frac)
                    continue
                acc[i, j, k] = plan.ddq_rad_s2[: n_frames * steps : steps]
                logger.info(
                    "warm start az=%g el=%g frac=%g: %s in %.0f ms",
                    az,
                    el,
                    frac,
                    plan.status.value,
                    plan.solve_time_ms,
                )
    return WarmStartTable(
        azimuth_deg=np.asarray(azimuth_deg, dtype=float),
        elevation_deg=np.asarray(elevation_deg, dtype=float),
        speed_fraction=np.asarray(speed_fraction, dtype=float),
        reach_mps=reach_grid,
        accelerations=acc,
        start_q_rad=np.asarray(q_start, dtype=float),
        start_dq_rad_s=np.asarray(dq_start, dtype=float),
        n_throw=n_throw,
        n_brake=config.n_brake,
        urdf_sha256=urdf_sha256,
        settings=settings_digest(_settings_for(config, n_throw)),
    )


def _settings_for(config: object, n_throw: int) -> object:
    import dataclasses

    return dataclasses.replace(
        config.settings,  # type: ignore[attr-defined]
        n_throw=n_throw,
        n_brake=config.n_brake,  # type: ignore[attr-defined]
    )


def merge_azimuths(parts: list[WarmStartTable]) -> WarmStartTable:
    """One table from tables solved over consecutive azimuth ranges (same everything else)."""
    first = parts[0]
    for part in parts[1:]:
        same = (
            np.array_equal(part.elevation_deg, first.elevation_deg)
            and np.array_equal(part.speed_fraction, first.speed_fraction)
            and (part.n_throw, part.n_brake, part.urdf_sha256, part.settings)
            == (first.n_throw, first.n_brake, first.urdf_sha256, first.settings)
        )
        if not same:
            raise ValueError("warm-start parts differ in more than their azimuths")
    return WarmStartTable(
        azimuth_deg=np.concatenate([p.azimuth_deg for p in parts]),
        elevation_deg=first.elevation_deg,
        speed_fraction=first.speed_fraction,
        reach_mps=np.concatenate([p.reach_mps for p in parts]),
        accelerations=np.concatenate([p.accelerations for p in parts]),
        start_q_rad=first.start_q_rad,
        start_dq_rad_s=first.start_dq_rad_s,
        n_throw=first.n_throw,
        n_brake=first.n_brake,
        urdf_sha256=first.urdf_sha256,
        settings=first.settings,
    )
