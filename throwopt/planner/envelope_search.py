"""A fast search of the envelope over a grid of directions, on one or more cores.

The plain bisection (:func:`~throwopt.planner.envelope.compute_envelope`) asks every solver at
every probe from ``[0, 14]`` m/s; a probe beyond reach runs fatrop to its iteration cap, seconds
each. :func:`search_envelope` finds the same figures with far fewer slow probes:

1. **The full space.** Every probe's SQP has a knot on every frame (:data:`FULL_SPACE_SQP`): its
   unknowns are each frame's acceleration, as fatrop's are. The live fast path's knots every
   few frames reach 0.1-0.35 m/s less at the edge, and its edge plans are poor starts for
   fatrop, so a table of that reach was up to 0.3 m/s below the full planner's.
2. **Neighbours.** The directions are visited in a snake over the grid; each starts its search
   from its neighbour's speed (the first from a guess table: by default the URDF's shipped one).
3. **Bracket, then bisect on the fast path.** From the guess it steps up (or down) until one
   probe has a plan and one has none, doubling the step, then bisects to ``tol_mps``. These
   probes run with a short deadline (:data:`QUICK_TIMEOUT_MS`, counted by the ``work`` clock so a
   stalled machine does not change the answer) that leaves fatrop out: only the SQP solves.
   With a warm-start table each probe starts from the table alone, never from another probe's
   plan: a probe's answer is then a function of its direction and speed, so the bracket finds
   the threshold the plain bisection finds (a plan from the edge of reach is a poor start for
   the next probe). Without one, the probes continue from the last plan (``sqp-last``).
4. **Confirm with every solver** (``SearchSettings.confirm``, ``--confirm``; off by default).
   The fast path's first speed without a plan is asked again with every solver (fatrop
   included). Only if that finds a plan does the search go on above it, each probe then with
   every solver.
5. **Cores.** With ``jobs > 1`` the snake is cut into contiguous parts, one process each.

The planner is :func:`~throwopt.planner.factory.default_planner` for the model without an
envelope and without the IPOPT fallback. Its warm-start table is the one made for the model's
limits (:func:`~throwopt.planner.envelope.model_digest`), else the URDF's own: the same arm's
throws, only a start for the SQP (every plan is checked against the model's own limits), so
that other limits are searched as quickly. The envelope found is keyed by the model's digest.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from throwopt.planner.config import PlannerConfig
from throwopt.planner.envelope import (
    Envelope,
    envelope_of,
    model_digest,
    reachable_speed,
    urdf_digest,
)
from throwopt.planner.factory import default_planner, default_warmstart_settings
from throwopt.planner.request import PlanRequest
from throwopt.planner.solver import Planner
from throwopt.planner.sqp import SqpOptions
from throwopt.planner.warmstart import load_default_warmstart
from throwopt.robot.model import RobotModel

logger = logging.getLogger(__name__)

__all__ = [
    "FULL_SPACE_SQP",
    "QUICK_TIMEOUT_MS",
    "SearchSettings",
    "search_envelope",
    "search_planner",
]

#: The deadline of a fast-path probe [ms, work clock]: well above what the SQP's iteration cap
#: costs, below fatrop's budget (``PlannerConfig.min_budget_ms``), so fatrop is skipped.
QUICK_TIMEOUT_MS = 1000.0

#: The speed of the first throw of a planner without warm-start tables [m/s].
SEED_SPEED_MPS = 4.0

#: ``progress(done, total, azimuth_deg, elevation_deg, speed_mps)`` after each direction.
Progress = Callable[[int, int, float, float, float], None]


@dataclass(frozen=True, slots=True)
class SearchSettings:
    """How :func:`search_envelope` searches.

    Attributes:
        tol_mps: Width of the final bracket [m/s]: the answer had a plan, a probe at most this
            much faster had none.
        high_mps: The fastest speed considered [m/s].
        step_mps: The first step from the guess [m/s] (doubled while the bracket is open).
        agility: The requests' agility.
        confirm: Ask every solver (fatrop too) at the first speed without a plan and search
            on above it where they find one (off: the full-space SQP's answer).
    """

    tol_mps: float = 0.05
    high_mps: float = 14.0
    step_mps: float = 0.1
    agility: float = 0.5
    confirm: bool = False

    def __post_init__(self) -> None:
        for name in ("tol_mps", "high_mps", "step_mps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"SearchSettings.{name}={value} must be finite and > 0 m/s")


#: The SQP of the search: a knot on every frame, so its unknowns are every frame's acceleration
#: (the full space fatrop solves in), not the live fast path's knots every few frames.
FULL_SPACE_SQP = SqpOptions(throw_knot_frames=1, brake_knot_frames=1)


def search_planner(model: RobotModel) -> Planner:
    """The planner the envelope is searched with (see the module's documentation)."""
    options: dict[str, Any] = {
        "envelope": None,
        "use_fallback": False,
        "budget_clock": "work",
        "sqp": FULL_SPACE_SQP,
    }
    if not model.has_urdf_limits:
        settings = default_warmstart_settings(PlannerConfig(**options))
        table = load_default_warmstart(model_digest(model), settings)
        if table is None:
            table = load_default_warmstart(urdf_digest(model.urdf_path), settings)
        options["warmstart"] = table
    return default_planner(model, **options)


class _Probe:
    """Whether a speed has a usable plan in one direction, on the fast path or with every
    solver. Until ``planner`` has made a plan at all (a model without warm-start tables), the
    fast path has nothing to start from: its probes then ask every solver too."""

    def __init__(
        self,
        planner: Planner,
        azimuth_deg: float,
        elevation_deg: float,
        agility: float,
        has_plan: list[bool],
    ):
        self.planner = planner
        self.direction = (azimuth_deg, elevation_deg)
        self.agility = agility
        self.has_plan = has_plan
        self.solves = 0

    def usable(self, speed_mps: float, *, quick: bool) -> bool:
        self.solves += 1
        request = PlanRequest(
            *self.direction,
            speed_mps,
            agility=self.agility,
            timeout_ms=QUICK_TIMEOUT_MS if quick and self.has_plan[0] else None,
        )
        usable = self.planner.solve(request).status.is_usable
        self.has_plan[0] = self.has_plan[0] or usable
        return usable

    def quick(self, speed_mps: float) -> bool:
        return self.usable(speed_mps, quick=True)

    def careful(self, speed_mps: float) -> bool:
        """The fast path, then (if it has no plan) every solver."""
        return self.quick(speed_mps) or self.usable(speed_mps, quick=False)


def _forget_plans(planner: Planner) -> None:
    """Drop ``planner``'s last plans: its next fast-path solve starts from the table alone."""
    for discretisation in planner._discretisations.values():
        discretisation.last = None


def _bracket(
    usable: Callable[[float], bool], guess: float | None, settings: SearchSettings
) -> tuple[float, float]:
    """``(lo, hi)``: ``lo`` with a plan (or 0), ``hi`` without (or ``high_mps``), stepping from
    ``guess`` with a doubling step."""
    high = settings.high_mps
    if guess is None or not 0.0 < guess < high:
        return 0.0, high
    step = settings.step_mps
    if usable(guess):
        lo = guess
        while lo + step < high and usable(lo + step):
            lo += step
            step *= 2
        return lo, min(lo + step, high)
    hi = guess
    while hi - step > 0.0 and not usable(hi - step):
        hi -= step
        step *= 2
    return max(hi - step, 0.0), hi


def _bisect(
    usable: Callable[[float], bool], lo: float, hi: float, tol_mps: float
) -> tuple[float, float]:
    while hi - lo > tol_mps:
        mid = (lo + hi) / 2
        if usable(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi


def search_direction(
    planner: Planner,
    azimuth_deg: float,
    elevation_deg: float,
    guess_mps: float | None,
    settings: SearchSettings,
    has_plan: list[bool] | None = None,
) -> tuple[float, int]:
    """The fastest speed [m/s] with a usable plan for one direction, and the solves it took.

    ``has_plan`` (one flag, shared by the directions of one planner) says whether the planner
    has made a plan yet (default: whether it has a warm-start table)."""
    if has_plan is None:
        has_plan = [planner.config.warmstart is not None]
    if planner.config.warmstart is not None:
        _forget_plans(planner)  # a new direction starts from the table, not the last one's plan
    probe = _Probe(planner, azimuth_deg, elevation_deg, settings.agility, has_plan)
    lo, hi = _bisect(probe.quick, *_bracket(probe.quick, guess_mps, settings), settings.tol_mps)
    if lo == 0.0 and probe.usable(SEED_SPEED_MPS, quick=False):
        # the fast path had nothing to start from here (the last plan aimed too far away): a
        # slow throw by every solver gives it a start in this direction
        lo, hi = _bracket(probe.quick, max(guess_mps or 0.0, SEED_SPEED_MPS), settings)
        lo, hi = _bisect(
            probe.quick, max(lo, SEED_SPEED_MPS), max(hi, SEED_SPEED_MPS), settings.tol_mps
        )
    if settings.confirm and hi < settings.high_mps and probe.usable(hi, quick=False):
        # every solver has a plan where the fast path had none: search on above it, carefully
        # (never below a speed that had a plan: at the edge, a probe's answer depends on where
        # its solvers start)
        lo, step = hi, settings.step_mps
        while lo + step < settings.high_mps and probe.careful(lo + step):
            lo += step
            step *= 2
        lo, _ = _bisect(probe.careful, lo, min(lo + step, settings.high_mps), settings.tol_mps)
    return lo, probe.solves


def snake(n_azimuth: int, n_elevation: int) -> list[tuple[int, int]]:
    """Grid indices ``(i, j)`` in an order where each is the previous one's neighbour."""
    order = []
    for i in range(n_azimuth):
        columns = range(n_elevation) if i % 2 == 0 else range(n_elevation - 1, -1, -1)
        order += [(i, j) for j in columns]
    return order


def _search_part(
    model: RobotModel,
    directions: list[tuple[float, float]],
    guess_mps: float | None,
    settings: SearchSettings,
    report: Callable[[float, float, float], None],
) -> list[float]:
    planner = search_planner(model)
    has_plan = [planner.config.warmstart is not None]
    if not has_plan[0] and directions:
        # no table: one slow throw, well inside reach, gives the fast path its first warm start
        # (else a cold fatrop failure near the edge would bound the first direction's search)
        seed = PlanRequest(*directions[0], SEED_SPEED_MPS, agility=settings.agility)
        has_plan[0] = planner.solve(seed).status.is_usable
    speeds = []
    guess = guess_mps
    for az, el in directions:
        started = time.perf_counter()
        speed, solves = search_direction(planner, az, el, guess, settings, has_plan)
        logger.info(
            "envelope az=%.1f el=%.1f: %.2f m/s (%d solves, %.1f s)",
            az,
            el,
            speed,
            solves,
            time.perf_counter() - started,
        )
        speeds.append(speed)
        report(az, el, speed)
        guess = speed if speed > 0.0 else None
    return speeds


_QUEUE: Any = None


def _init_worker(queue: Any) -> None:
    global _QUEUE
    _QUEUE = queue


def _worker_part(
    model: RobotModel,
    directions: list[tuple[float, float]],
    guess_mps: float | None,
    settings: SearchSettings,
) -> list[float]:
    return _search_part(
        model, directions, guess_mps, settings, lambda az, el, v: _QUEUE.put((az, el, v))
    )


def search_envelope(
    model: RobotModel,
    azimuth_deg: list[float],
    elevation_deg: list[float],
    *,
    settings: SearchSettings | None = None,
    jobs: int = 1,
    guess: Callable[[float, float], float] | None = None,
    progress: Progress | None = None,
) -> Envelope:
    """The envelope of ``model`` over the grid (see the module's documentation).

    Args:
        model: The arm, with the limits to plan with.
        azimuth_deg, elevation_deg: The grid [deg].
        settings: How to search.
        jobs: Processes (each builds its own planner, a few seconds and ~0.3 GB).
        guess: Where each part's first direction starts looking
            (``(azimuth_deg, elevation_deg) -> speed [m/s]``, e.g. a table for these limits;
            default: the shipped table of the URDF's own limits, if any).
        progress: Called in this process after each direction.
    """
    settings = settings or SearchSettings()
    order = snake(len(azimuth_deg), len(elevation_deg))
    directions = [(float(azimuth_deg[i]), float(elevation_deg[j])) for i, j in order]
    jobs = max(1, min(int(jobs), len(directions)))
    bounds = [round(k * len(directions) / jobs) for k in range(jobs + 1)]
    parts = [directions[bounds[k] : bounds[k + 1]] for k in range(jobs)]
    if guess is None:
        guess = reachable_speed(model.urdf_path)  # the URDF's table: a start, for any limits
    guesses = [None if guess is None else float(guess(*part[0])) for part in parts]
    done = 0

    def report(az: float, el: float, speed: float) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, len(directions), az, el, speed)

    if jobs == 1:
        speeds = _search_part(model, parts[0], guesses[0], settings, report)
    else:
        speeds = _search_parallel(model, parts, guesses, settings, report)
    table = [[0.0] * len(elevation_deg) for _ in azimuth_deg]
    for (i, j), speed in zip(order, speeds, strict=True):
        table[i][j] = round(speed, 3)
    return envelope_of(model, azimuth_deg, elevation_deg, [tuple(row) for row in table])


def _search_parallel(
    model: RobotModel,
    parts: list[list[tuple[float, float]]],
    guesses: list[float | None],
    settings: SearchSettings,
    report: Callable[[float, float, float], None],
) -> list[float]:
    import multiprocessing
    import queue as queue_module
    from concurrent.futures import ProcessPoolExecutor

    context = multiprocessing.get_context("spawn")
    messages = context.Queue()
    with ProcessPoolExecutor(
        len(parts), mp_context=context, initializer=_init_worker, initargs=(messages,)
    ) as pool:
        futures = [
            pool.submit(_worker_part, model, part, guess, settings)
            for part, guess in zip(parts, guesses, strict=True)
        ]
        reported = 0
        total = sum(len(part) for part in parts)
        while reported < total:
            if any(f.done() and f.exception() is not None for f in futures):
                break
            try:
                az, el, speed = messages.get(timeout=0.2)
            except queue_module.Empty:
                continue
            reported += 1
            report(az, el, speed)
        results = [f.result() for f in futures]
    return [speed for part in results for speed in part]
