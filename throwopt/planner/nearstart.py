"""Warm starts for mid-throw starts further into the swing: the nearest of a set of throws.

The rest and mid-throw tables (:mod:`throwopt.planner.warmstart`) hold throws from one start
state each. From a start further into the swing than the mid-throw table reaches (its warm
start breaks a row by more than ``PlannerConfig.moving_far_violation``) the throw the SQP
needs can be a different one: IPOPT finds it from a cold start in seconds, far from either
table's throw bent onto the start, and from IPOPT's answer the SQP converges in one iteration.
A :class:`NearStartSet` holds such converged throws (``n_throw`` frames, for the planner's far
horizon) from detection states of synthetic operators, each with its start state and release
velocity; a request's warm start is the nearest one (:meth:`NearStartSet.nearest`: its start
and release velocity together), bent onto the request's start by
:func:`~throwopt.planner.warmstart.adapt_to_start`. It is looked up only for the starts routed
to the far horizon, so the other requests do not pay for the lookup.

Built by :func:`build_near_starts` from a list of requests (remade from its own with
:meth:`NearStartSet.requests`; ``scripts/build_near_starts.py`` collects the requests from
recorded live sessions and lock-step operators and remakes the whole set); the shipped set
(``throwopt/data/warmstart_near.npz``) records the URDF's SHA-256 and the settings it was made
for, and is ignored when either differs (``docs/planner.md``, "The nearest known throw, for
those starts").
"""

from __future__ import annotations

import dataclasses
import json
import logging
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from throwopt.planner.request import PlanRequest
from throwopt.planner.warmstart import load_made_for

logger = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_NEAR_STARTS_PATH",
    "NearStartSet",
    "build_near_starts",
    "load_near_starts",
    "squared_distances",
]

DEFAULT_NEAR_STARTS_PATH = Path(__file__).resolve().parents[1] / "data" / "warmstart_near.npz"
#: Scales of the distance between a request and an entry: a unit is this much position [rad],
#: velocity [rad/s] per joint, or release velocity [m/s] (the distance is the Euclidean norm).
POSITION_SCALE_RAD = 0.1
VELOCITY_SCALE_RAD_S = 1.0
TARGET_SCALE_MPS = 1.0


def squared_distances(
    starts: np.ndarray, targets_mps: np.ndarray, start: np.ndarray, target_mps: np.ndarray
) -> np.ndarray:
    """The squared scaled distances ``(M,)`` of a request from ``start`` (``(q, dq)``) aiming
    at ``target_mps`` to entries ``starts`` ``(M, 2 nq)`` aiming at ``targets_mps`` ``(M, 3)``
    (a unit is :data:`POSITION_SCALE_RAD`, :data:`VELOCITY_SCALE_RAD_S` or
    :data:`TARGET_SCALE_MPS`)."""
    nq = starts.shape[1] // 2
    d_start = starts - np.asarray(start, dtype=float)
    d_target = (targets_mps - np.asarray(target_mps, dtype=float)) / TARGET_SCALE_MPS
    return (
        np.sum((d_start[:, :nq] / POSITION_SCALE_RAD) ** 2, axis=1)
        + np.sum((d_start[:, nq:] / VELOCITY_SCALE_RAD_S) ** 2, axis=1)
        + np.sum(d_target**2, axis=1)
    )


@dataclass(frozen=True, slots=True)
class NearStartSet:
    """Converged throws from many start states, for one discretisation.

    Attributes:
        starts: Start states ``(M, 2 nq)`` ``(q [rad], dq [rad/s])``.
        targets_mps: Release velocities ``(M, 3)`` [m/s].
        accelerations: Frame accelerations ``(M, N, nq)`` [rad/s^2].
        n_throw, n_brake: The discretisation.
        urdf_sha256, settings: What it was made for (validity keys).
    """

    starts: np.ndarray
    targets_mps: np.ndarray
    accelerations: np.ndarray
    n_throw: int
    n_brake: int
    urdf_sha256: str = ""
    settings: str = ""

    def __post_init__(self) -> None:
        m = self.starts.shape[0]
        if self.targets_mps.shape != (m, 3) or self.accelerations.shape[0] != m:
            raise ValueError(
                f"NearStartSet: {m} starts, targets {self.targets_mps.shape}, accelerations "
                f"{self.accelerations.shape}: one of each per entry"
            )
        nq2 = self.starts.shape[1] if self.starts.ndim == 2 else -1
        if nq2 % 2 or self.accelerations.ndim != 3 or self.accelerations.shape[2] * 2 != nq2:
            raise ValueError(
                f"NearStartSet: starts {self.starts.shape} and accelerations "
                f"{self.accelerations.shape} are not (M, 2 nq) and (M, N, nq)"
            )
        for name in ("starts", "targets_mps", "accelerations"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"NearStartSet: {name} has a non-finite entry")

    def __len__(self) -> int:
        return int(self.starts.shape[0])

    def nearest(self, start: np.ndarray, target_mps: np.ndarray) -> tuple[int, float]:
        """The entry nearest to a request from ``start`` aiming at ``target_mps``, and its
        scaled distance (0.1 rad, 1 rad/s, 1 m/s per unit)."""
        d2 = squared_distances(self.starts, self.targets_mps, start, target_mps)
        i = int(np.argmin(d2))
        return i, float(np.sqrt(d2[i]))

    def requests(self) -> list[PlanRequest]:
        """The requests its entries answer (start state and release velocity, no deadline):
        what :func:`build_near_starts` remakes the set from, e.g. for changed dynamics."""
        nq = self.starts.shape[1] // 2
        out = []
        for start, target in zip(self.starts, self.targets_mps, strict=True):
            speed = float(np.linalg.norm(target))
            out.append(
                PlanRequest(
                    azimuth_deg=float(np.degrees(np.arctan2(target[1], target[0]))),
                    elevation_deg=float(np.degrees(np.arcsin(target[2] / speed))),
                    speed_mps=speed,
                    start_q_rad=tuple(float(x) for x in start[:nq]),
                    start_dq_rad_s=tuple(float(x) for x in start[nq:]),
                )
            )
        return out

    def save(self, path: Path) -> None:
        meta = {
            "n_throw": self.n_throw,
            "n_brake": self.n_brake,
            "urdf_sha256": self.urdf_sha256,
            "settings": self.settings,
        }
        np.savez_compressed(
            path,
            starts=self.starts,
            targets_mps=self.targets_mps,
            accelerations=self.accelerations.astype(np.float32),
            meta=np.array(json.dumps(meta)),
        )

    @classmethod
    def load(cls, path: Path) -> NearStartSet:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            return cls(
                starts=np.asarray(data["starts"], dtype=float),
                targets_mps=np.asarray(data["targets_mps"], dtype=float),
                accelerations=np.asarray(data["accelerations"], dtype=float),
                n_throw=int(meta["n_throw"]),
                n_brake=int(meta["n_brake"]),
                urdf_sha256=str(meta["urdf_sha256"]),
                settings=str(meta["settings"]),
            )


def load_near_starts(
    urdf_sha256: str, settings: str, path: Path = DEFAULT_NEAR_STARTS_PATH
) -> NearStartSet | None:
    """The shipped set, if it exists and was made for this URDF and these settings."""
    return load_made_for(NearStartSet.load, urdf_sha256, settings, path, "near-start warm starts")


def build_near_starts(
    planner: object,
    requests: Iterable[PlanRequest],
    *,
    n_throw: int,
    n_brake: int,
    samples_per_frame: int = 10,
    urdf_sha256: str = "",
    settings: str = "",
    timeout_ms: float = 20_000.0,
) -> NearStartSet:
    """The throws ``planner`` (a :class:`~throwopt.planner.solver.Planner`, typically without
    the fast path: IPOPT from a cold start) plans for ``requests`` at ``n_throw`` frames without
    a short deadline; the requests without a plan are left out. Each entry is the plan's own
    frame accelerations (``n_throw + n_brake`` frames of ``samples_per_frame`` 1 ms samples;
    the planner's sample check passed), with its request's start and release velocity."""
    starts, targets, accelerations = [], [], []
    for request in requests:
        if request.start_q_rad is None or request.start_dq_rad_s is None:
            continue
        plan = planner.solve(  # type: ignore[attr-defined]
            dataclasses.replace(request, release_frames=n_throw, timeout_ms=timeout_ms)
        )
        if not plan.status.is_usable:
            logger.info("no throw for %s: %s", request, plan.message)
            continue
        # the samples of a frame share its constant acceleration: one from the middle of each
        frames = np.asarray(plan.ddq_rad_s2, dtype=float)[
            samples_per_frame // 2 :: samples_per_frame
        ]
        starts.append(np.concatenate([request.start_q_rad, request.start_dq_rad_s]))
        targets.append(request.target_velocity_mps())
        accelerations.append(frames[: n_throw + n_brake])
    if not starts:
        raise ValueError("build_near_starts: no request had a throw")
    return NearStartSet(
        np.array(starts),
        np.array(targets),
        np.array(accelerations),
        n_throw,
        n_brake,
        urdf_sha256,
        settings,
    )
