"""``Planner``: validate a request, solve the throw OCP, and turn the solution into a plan.

Solvers, in the order they are tried (each on the same problem, :mod:`throwopt.planner.ocp`):

1. **The fast path**: the condensed Gauss-Newton SQP of :mod:`throwopt.planner.sqp`, warm-started
   from the precomputed table of optimal throws (:mod:`throwopt.planner.warmstart`) bent onto the
   requested start, or from the last plan of the same discretisation. Status ``ok``.
2. fatrop (a structure-exploiting interior-point solver shipped in the CasADi wheel) on the
   stage-wise problem, warm-started from the last solution. Status ``ok``: it is the same
   optimum, only slower (the first path for a robot without a table).
3. **The robust fallback**: IPOPT from a cold start, at the preferred discretisation and then at
   ``n_throw`` +- 4. Status ``ok_fallback``.

A request is first checked against the request schema (:mod:`throwopt.planner.request`) and
then by the planner itself (:func:`validate_request`: a speed too slow for a throw, a start
outside the model's limits); a bad one is ``invalid``, one beyond the envelope's reach
``infeasible``.

A solution is accepted only when its 1 ms samples pass a check of every limit (positions,
velocities, and torques recomputed on every sample by the compiled RNEA) and its ball leaves
the head after the release (the client's rule, ``PlannerConfig.release_rim_depth_m``);
otherwise the next solver is tried, and the status is ``failed`` when none succeeds
(:mod:`throwopt.planner.samples`; its :func:`~throwopt.planner.samples.check_samples` is the same
check with Pinocchio's own RNEA, for tests and users).

The release time is free over the frame grid: ``n_throw`` is chosen by the agility setting
(faithful: a longer, gentler throw; aggressive: a short one), and when the preferred
discretisation fails the neighbouring ones are tried.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np

from throwopt.compiled import CompiledFunction, compile_function
from throwopt.errors import RequestError, StateError
from throwopt.planner.clock import BUDGET_CLOCKS, WorkClock, elapsed_ms
from throwopt.planner.condensed import (
    ball_lift_function,
    point_function,
    point_value_function,
    rnea_pair_function,
    rnea_split_functions,
)
from throwopt.planner.config import PlannerConfig
from throwopt.planner.discretisation import BUILD_LOCK, Discretisation
from throwopt.planner.kernel import SampleKernel, load_problem_kernel
from throwopt.planner.nearstart import NearStartSet
from throwopt.planner.ocp import model_functions
from throwopt.planner.pointparts import compiled_point_parts
from throwopt.planner.reach import envelope_from_table
from throwopt.planner.request import PlanRequest, check_request
from throwopt.planner.result import Plan, PlanStatus
from throwopt.planner.samples import PlanSampler
from throwopt.planner.tablestart import table_warm_start
from throwopt.planner.warmstart import adapt_to_start
from throwopt.robot.model import RobotModel, load_model
from throwopt.threads import limit_blas_threads

logger = logging.getLogger(__name__)

__all__ = [
    "MAX_PLANNED_ABS_ELEVATION_DEG",
    "MAX_PLANNED_SPEED_MPS",
    "MIN_SPEED_MPS",
    "Planner",
    "validate_request",
]

#: Slower than this is no throw [m/s]: refused as invalid (a speed of 1e-200 m/s underflowed in
#: the release direction's norm and reached the QP as NaN bounds, an internal error).
MIN_SPEED_MPS = 0.1
#: Faster than this is no throw of this arm's class [m/s]: refused as invalid, before the
#: envelope would call it infeasible (the wire's schema carries up to 100 m/s).
MAX_PLANNED_SPEED_MPS = 50.0
#: Steeper than this [deg] the planner does not aim: refused as invalid. The shipped envelope
#: covers -10..35 deg and is clamped at its edges, so it cannot refuse a near-vertical throw itself.
MAX_PLANNED_ABS_ELEVATION_DEG = 80.0


def validate_request(
    model: RobotModel, request: PlanRequest, ready_pose: tuple[float, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """Check a request; return its start state ``(q [rad], dq [rad/s])``.

    First the request schema's bounds (:func:`~throwopt.planner.request.check_request`, for
    ``model``'s joints), then what this planner judges: a speed too slow or too fast for a throw,
    a direction too steep, a start outside the model's joint or velocity limits.

    Raises:
        RequestError: a field outside the schema.
        StateError: a speed below :data:`MIN_SPEED_MPS` or above :data:`MAX_PLANNED_SPEED_MPS`, an
            elevation beyond :data:`MAX_PLANNED_ABS_ELEVATION_DEG`, a start state outside the model's
            limits.
    """
    check_request(request, joint_count=model.nq)
    if request.speed_mps < MIN_SPEED_MPS:
        raise StateError(
            f"speed_mps={request.speed_mps} is below {MIN_SPEED_MPS} m/s: too slow for a throw"
        )
    if request.speed_mps > MAX_PLANNED_SPEED_MPS:
        raise StateError(
            f"speed_mps={request.speed_mps} is absurd (above {MAX_PLANNED_SPEED_MPS} m/s)"
        )
    if abs(request.elevation_deg) > MAX_PLANNED_ABS_ELEVATION_DEG:
        raise StateError(
            f"elevation_deg={request.elevation_deg} is outside "
            f"[-{MAX_PLANNED_ABS_ELEVATION_DEG}, {MAX_PLANNED_ABS_ELEVATION_DEG}] deg"
        )
    q = ready_pose if request.start_q_rad is None else request.start_q_rad
    return model.check_state(q, request.start_dq_rad_s, what="start state")


class Planner:
    """Plans torque-limited throws for one robot model. Not thread-safe: one per worker.

    Args:
        model: The arm (default: the agile arm's URDF).
        config: Solver settings.
    """

    def __init__(self, model: RobotModel | None = None, config: PlannerConfig | None = None):
        self.model = model or load_model()
        self.config = config or PlannerConfig()
        if self.config.blas_threads is not None:
            limit_blas_threads(self.config.blas_threads)
        with BUILD_LOCK:
            self._functions = model_functions(self.model)
            point = point_function(self.model)
            self._point = compile_function(point)
            self._point_value = compile_function(point_value_function(point))
            pair = rnea_pair_function(self.model)
            self._rnea2 = compile_function(pair)
            loaded, free = rnea_split_functions(pair)
            self._rnea_split = (compile_function(loaded), compile_function(free))
            lift = (
                None
                if self.config.release_rim_depth_m is None
                else compile_function(ball_lift_function(self.model))
            )
            if self.config.sqp.compiled_kernel and self._point.compiled:
                compiled_point_parts(self.model)  # the SQP kernel's, compiled here, not in a solve
        self._discretisations: dict[tuple[int, bool], Discretisation] = {}
        #: the discretisations whose NLP solvers are built, least recently used first
        self._nlp_used: OrderedDict[int, Discretisation] = OrderedDict()
        self._loaded = self.model.loaded_model()
        self._envelope = (
            None if self.config.envelope is None else envelope_from_table(*self.config.envelope)
        )
        #: the entry of ``warmstart_near`` the request being solved starts from, if any
        self._near: int | None = None
        self._sampler = PlanSampler(
            self.model,
            self._rnea2,
            self.config.kp_nm_rad,
            self.config.kd_nm_s_rad,
            _sample_kernel(self._rnea_split, self.model.nq, self.config.sqp.compiled_kernel),
            ball_lift=lift,
            rim_depth_m=self.config.release_rim_depth_m,
        )

    # ------------------------------------------------------------------ public
    def warm_up(self, agility: float = 0.5) -> None:
        """Build the preferred discretisation now and run one plan through every code path of
        the fast path (so the first real request finds everything loaded)."""
        disc = self._discretisation(self._n_throw(agility))
        disc.sqp.prepare()
        moving = self._discretisation(self.config.n_throw_moving)
        moving.sqp.prepare()
        # one plan through each discretisation: the first call of every mapped function and QP
        # size is paid here (measured in the planner service: the first mid-throw plan of a
        # worker took 25-55 ms instead of 5 ms without the second one)
        for table, target, start in (
            (self.config.warmstart, disc, None),
            (self.config.warmstart_moving, moving, self.config.warmstart_moving),
        ):
            if table is None or table.n_throw != target.settings.n_throw:
                continue
            finite = np.isfinite(table.reach_mps)
            if not finite.any():
                continue
            i, j = np.unravel_index(
                int(np.argmax(np.where(finite, table.reach_mps, -1.0))), finite.shape
            )
            az, el = float(table.azimuth_deg[i]), float(table.elevation_deg[j])
            speed = 0.6 * float(table.reach_mps[i, j])
            q_start = None if start is None else tuple(float(x) for x in start.start_q_rad)
            dq_start = (
                None
                if start is None or start.start_dq_rad_s is None
                else tuple(float(x) for x in start.start_dq_rad_s)
            )
            saved = target.last
            plan = self.solve(
                PlanRequest(
                    az, el, speed, start_q_rad=q_start, start_dq_rad_s=dq_start, agility=agility
                )
            )
            target.last = saved
            if start is not None and plan.status.is_usable and plan.frames is not None:
                self._warm_replans(plan, plan.frames.release_index)
            if start is not None and dq_start is not None:
                self._warm_far(
                    PlanRequest(az, el, speed, start_q_rad=q_start, start_dq_rad_s=dq_start)
                )

    def _warm_far(self, request: PlanRequest) -> None:
        """One plan of the mid-throw ``request`` through the far horizon's problem (its own QP
        sizes when ``far_throw_knot_frames`` differs) and through each of
        ``n_throw_moving_later``'s."""
        far = self.config.n_throw_moving_far
        if far is None or not self._is_far(far, np.asarray(request.start_dq_rad_s, dtype=float)):
            return
        for n in (far, *self.config.n_throw_moving_later):
            disc = self._discretisation(n, far=n == far)
            disc.sqp.prepare()
            saved = disc.last
            self.solve(dataclasses.replace(request, release_frames=n))
            disc.last = saved

    def _warm_replans(self, plan: Plan, release_index: int) -> None:
        """One re-plan (:meth:`Plan.continuation`) through each discretisation of
        ``PlannerConfig.replan_release_frames``, from ``plan``'s own states."""
        low, high = self.config.replan_release_frames
        for n in range(low, high + 1):
            frame = release_index - n
            if frame < 0:
                continue
            disc = self._discretisation(n)
            disc.sqp.prepare()
            saved = disc.last
            self.solve(plan.continuation(frame))
            disc.last = saved

    @property
    def compile_s(self) -> float:
        """Seconds this process spent compiling generated C (0 when the cache had it)."""
        compiled = (self._point, self._point_value, self._rnea2, *self._rnea_split)
        return sum(f.compile_s for f in compiled)

    @property
    def compiled(self) -> bool:
        """Whether the fast path runs as compiled C (see :mod:`throwopt.compiled`)."""
        return self._point.compiled

    def solve(self, request: PlanRequest) -> Plan:
        """Plan one throw. Never raises for a bad request: the status says what happened."""
        started = time.perf_counter()
        base: dict[str, Any] = {
            "request": request,
            "joint_names": self.model.joint_names,
            "urdf": str(self.model.urdf_path),
            "ball_frame": self.model.arm.ball_frame,
        }
        try:
            q0, dq0 = validate_request(self.model, request, self.config.ready_pose_rad)
        except (RequestError, StateError) as exc:
            return Plan(
                status=PlanStatus.INVALID,
                message=str(exc),
                solve_time_ms=elapsed_ms(started),
                **base,
            )
        reachable = self.max_speed_mps(request.azimuth_deg, request.elevation_deg)
        if reachable is not None and request.speed_mps > reachable:
            return Plan(
                status=PlanStatus.INFEASIBLE,
                message=(
                    f"speed_mps={request.speed_mps:.2f} exceeds the reachable {reachable:.2f} m/s for "
                    f"azimuth {request.azimuth_deg:.1f} deg, elevation {request.elevation_deg:.1f} deg"
                ),
                solve_time_ms=elapsed_ms(started),
                max_speed_mps=reachable,
                **base,
            )
        timeout_ms = self.config.timeout_ms if request.timeout_ms is None else request.timeout_ms
        clock = BUDGET_CLOCKS[self.config.budget_clock] or WorkClock(self.config.work_costs)
        budget_started = clock()
        work = clock if isinstance(clock, WorkClock) else None
        if work is not None:
            work.charge(work.costs.solve_s)

        def spent_ms() -> float:
            return (clock() - budget_started) * 1e3

        n_pref = (
            self._horizon(request.agility, dq0)
            if request.release_frames is None
            else request.release_frames
        )
        x0 = np.concatenate([q0, dq0])
        v_target = request.target_velocity_mps()
        attempts: list[str] = []
        keep_release = request.release_frames is not None
        far = None if keep_release else self._far_horizon(request, x0, v_target, n_pref)
        self._near = None if far is None else self._near_start(x0, v_target, far)
        is_moving = self._is_moving(dq0)
        plan_attempts = attempts_of(
            self.config,
            n_pref,
            keep_release=keep_release,
            is_moving=is_moving,
            far=far,
            near=self._near is not None,
        )
        # a mid-throw start's first try leaves the other horizons their share of the deadline
        share_first = not keep_release and is_moving and bool(self.config.n_throw_moving_later)
        for method, n_throw in plan_attempts:
            if spent_ms() > timeout_ms:
                return Plan(
                    status=PlanStatus.TIMEOUT,
                    message=f"no plan within {timeout_ms:.0f} ms ({'; '.join(attempts)})",
                    solve_time_ms=elapsed_ms(started),
                    max_speed_mps=reachable,
                    **base,
                )
            budget = self.config.min_budget_ms.get(method.split("-")[0], 0.0)
            if timeout_ms - spent_ms() < budget:
                # these solvers cannot be stopped early: do not start one that cannot finish
                attempts.append(f"{method} n_throw={n_throw}: skipped (needs ~{budget:.0f} ms)")
                continue
            disc = self._discretisation(n_throw, far=self._is_far(n_throw, dq0))
            until_ms = timeout_ms
            if share_first and (method, n_throw) == plan_attempts[0]:
                left_ms = timeout_ms - spent_ms()
                first_ms = max(
                    self.config.first_attempt_share * left_ms, self.config.first_attempt_min_ms
                )
                until_ms = spent_ms() + min(first_ms, left_ms)
            deadline = (budget_started + until_ms / 1e3, clock)
            run_started = time.perf_counter()
            outcome = self._run(method, disc, request, x0, v_target, deadline)
            if work is not None and not method.startswith("sqp"):
                # fatrop and IPOPT are not metered step by step: charged at their wall time
                work.charge(time.perf_counter() - run_started)
            if outcome is None:
                continue  # nothing to start from
            X, A, iterations, ok, detail = outcome
            attempts.append(f"{method} n_throw={n_throw}: {'ok' if ok else 'failed'}{detail}")
            if not ok:
                continue
            status = (
                PlanStatus.OK
                if method in ("sqp", "sqp-last", "sqp-near", "fatrop")
                and n_throw == plan_attempts[0][1]
                else PlanStatus.OK_FALLBACK
            )
            plan, problem = self._sampler.plan(
                disc.settings, X, A, started, base, iterations, method, status, reachable
            )
            if work is not None:
                work.charge(work.costs.check_s)
            if problem is None:
                disc.last = (X, A)
                return plan
            attempts.append(f"rejected by the sample check: {problem}")
        return Plan(
            status=PlanStatus.FAILED,
            message="no solver converged: " + "; ".join(attempts),
            solve_time_ms=elapsed_ms(started),
            max_speed_mps=reachable,
            **base,
        )

    def max_speed_mps(self, azimuth_deg: float, elevation_deg: float) -> float | None:
        """Reachable release speed for a direction from the ready pose [m/s], from the envelope
        table (bilinear, clamped at the grid's edges); ``None`` without a table."""
        if self._envelope is None:
            return None
        return self._envelope(azimuth_deg, elevation_deg)

    # ------------------------------------------------------------------ internals
    def _n_throw(self, agility: float) -> int:
        slow, fast = self.config.n_throw_by_agility
        return int(round(slow + (fast - slow) * min(max(agility, 0.0), 1.0)))

    def _is_moving(self, dq0: np.ndarray) -> bool:
        """Whether a start with velocities ``dq0`` [rad/s] is mid-throw."""
        return float(np.max(np.abs(dq0), initial=0.0)) > self.config.moving_start_rad_s

    def _horizon(self, agility: float, dq0: np.ndarray) -> int:
        """Frames to the release: the agility's from a start at rest or slow, the shorter
        ``n_throw_moving`` from a mid-throw start."""
        n = self._n_throw(agility)
        if self._is_moving(dq0):
            return min(n, self.config.n_throw_moving)
        return n

    def _far_horizon(
        self, request: PlanRequest, x0: np.ndarray, v_target: np.ndarray, n_pref: int
    ) -> int | None:
        """``n_throw_moving_far`` when the start ``x0`` is further into the swing than the
        mid-throw table reaches (its warm start at ``n_pref`` frames breaks a row by more than
        ``moving_far_violation``): that horizon is tried first. Else ``None``."""
        far = self.config.n_throw_moving_far
        nq = self.model.nq
        if far is None or far == n_pref or not self.config.use_sqp:
            return None
        if not self._is_moving(x0[nq:]):
            return None
        disc = self._discretisation(n_pref)
        a = self._warm_start("sqp", disc, request, x0)
        if a is None:
            return None
        violation = disc.sqp.violation(disc.sqp.evaluate(a, x0, v_target, jacobians=False))
        return far if violation > self.config.moving_far_violation else None

    def _discretisation(self, n_throw: int, *, far: bool = False) -> Discretisation:
        """The problem with ``n_throw`` frames to the release; ``far``: a mid-throw start's at
        ``n_throw_moving_far``, whose SQP has ``far_throw_knot_frames`` (:meth:`_is_far`)."""
        far = far and self.config.far_throw_knot_frames is not None
        key = (n_throw, far)
        if key not in self._discretisations:
            settings = dataclasses.replace(
                self.config.settings, n_throw=n_throw, n_brake=self.config.n_brake
            )
            config = self.config
            if far and config.far_throw_knot_frames is not None:
                sqp = dataclasses.replace(
                    config.sqp, throw_knot_frames=config.far_throw_knot_frames
                )
                config = dataclasses.replace(config, sqp=sqp)
            self._discretisations[key] = Discretisation(
                self.model, settings, self._functions, self._point, config, self._point_value
            )
        return self._discretisations[key]

    def _is_far(self, n_throw: int, dq0: np.ndarray) -> bool:
        """Whether a start with velocities ``dq0`` planned at ``n_throw`` frames gets the far
        horizon's SQP: mid-throw, at ``n_throw_moving_far``, with ``far_throw_knot_frames``."""
        return (
            self.config.far_throw_knot_frames is not None
            and n_throw == self.config.n_throw_moving_far
            and self._is_moving(dq0)
        )

    def _warm_start(
        self, method: str, disc: Discretisation, request: PlanRequest, x0: np.ndarray
    ) -> np.ndarray | None:
        if method == "near":
            near, index = self.config.warmstart_near, self._near
            if near is None or index is None or not _fits(near, disc, self.model.nq):
                return None
            frames = min(self.config.adapt_frames, disc.settings.n_throw - 2)
            h = disc.settings.period_s
            return adapt_to_start(near.accelerations[index], near.starts[index], x0, h, frames)
        return table_warm_start(self.config, self.model.nq, method, disc, request, x0)

    def _near_start(self, x0: np.ndarray, v_target: np.ndarray, n_throw: int) -> int | None:
        """The entry of ``warmstart_near`` a start ``x0`` routed to the far horizon ``n_throw``
        starts from: the nearest, if within ``near_max_distance``."""
        near = self.config.warmstart_near
        if (
            near is None
            or len(near) == 0
            or not _fits(near, self._discretisation(n_throw, far=True), self.model.nq)
        ):
            return None
        index, distance = near.nearest(x0, v_target)
        return index if distance <= self.config.near_max_distance else None

    def _run(
        self,
        method: str,
        disc: Discretisation,
        request: PlanRequest,
        x0: np.ndarray,
        v_target: np.ndarray,
        deadline: tuple[float, Callable[[], float]],
    ) -> tuple[np.ndarray, np.ndarray, int, bool, str] | None:
        """One attempt: ``(X, A, iterations, converged, detail)``, or ``None`` when the method
        has nothing to start from. ``deadline`` is ``(instant, clock)``: the SQP stops once
        ``clock()`` passes the instant."""
        if method in _SQP_WARM_STARTS:
            a_init = self._warm_start(_SQP_WARM_STARTS[method], disc, request, x0)
            if a_init is None:
                return None
            deadline_s, clock = deadline
            result = disc.sqp.solve(a_init, x0, v_target, deadline_s=deadline_s, clock=clock)
            detail = (
                "" if result.success else f" ({result.message}, violation {result.violation:.1e})"
            )
            return result.states, result.accelerations, result.iterations, result.success, detail
        self._use_nlp(disc)
        return disc.solve_nlp(method, x0, v_target, adapt_frames=self.config.adapt_frames)

    def _use_nlp(self, disc: Discretisation) -> None:
        """Mark ``disc``'s NLP solvers as the most recently used; release those of the least
        recently used beyond ``max_nlp_discretisations``."""
        n = disc.settings.n_throw
        self._nlp_used[n] = disc
        self._nlp_used.move_to_end(n)
        while len(self._nlp_used) > self.config.max_nlp_discretisations:
            released, old = self._nlp_used.popitem(last=False)
            if old.has_nlp:
                logger.info("NLP solvers of n_throw=%d released (least recently used)", released)
            old.release_nlp()


def attempts_of(
    config: PlannerConfig,
    n_pref: int,
    *,
    keep_release: bool = False,
    is_moving: bool = False,
    far: int | None = None,
    near: bool = False,
) -> list[tuple[str, int]]:
    """The solvers a request tries, in order, with their ``n_throw``: the requested release
    frame only when the request set it (``keep_release``), else also its neighbours
    (``n_pref`` +- 4). A mid-throw start (``is_moving``) also gets the fast path at
    ``n_throw_moving_far``: first when it is further into the swing than the mid-throw table
    reaches (``far``, see :meth:`Planner._far_horizon`; from the nearest known throw first
    when there is one, ``near``), then at each of ``n_throw_moving_later``; else after
    ``n_pref``, then at those later releases."""
    out: list[tuple[str, int]] = []
    if config.use_sqp:
        other = config.n_throw_moving_far
        later = [("sqp", n) for n in config.n_throw_moving_later]
        if far is not None:
            first = ("sqp-near", far) if near else ("sqp", far)
            out += [first, *later, *([("sqp", far)] if near else []), ("sqp", n_pref)]
        elif is_moving and not keep_release and other is not None and other != n_pref:
            out += [("sqp", n_pref), ("sqp", other), *later]
        else:
            out.append(("sqp", n_pref))
        out.append(("sqp-last", n_pref))
    if config.use_fatrop:
        out.append(("fatrop", n_pref))
    if config.use_fallback:
        out.append(("ipopt", n_pref))
        if not keep_release:
            out += [("ipopt", n) for n in (n_pref + 4, n_pref - 4) if n >= 1]
    return out


#: The fast path's methods and the warm start each starts from (:meth:`Planner._warm_start`).
_SQP_WARM_STARTS = {"sqp": "sqp", "sqp-last": "last", "sqp-near": "near"}


def _sample_kernel(
    rnea_split: tuple[CompiledFunction, CompiledFunction], nq: int, compiled: bool
) -> SampleKernel | None:
    """The samples' states and torques in compiled C from the RNEA with and without the ball
    (``None`` without a compiler, or with ``SqpOptions.compiled_kernel`` off: the numpy code
    then runs)."""
    dll = load_problem_kernel() if compiled else None
    loaded, free = rnea_split
    if dll is None or loaded.library is None or free.library is None:
        return None
    if not (loaded.compiled and free.compiled):
        return None
    return SampleKernel(
        dll, (loaded.library, loaded.function.name()), (free.library, free.function.name()), nq
    )


def _fits(near: NearStartSet, disc: Discretisation, nq: int) -> bool:
    """Whether ``near``'s throws are of ``disc``'s discretisation and a ``nq``-joint arm."""
    return (
        near.n_throw == disc.settings.n_throw
        and near.n_brake == disc.settings.n_brake
        and near.accelerations.shape[1:] == (disc.sqp.N, nq)
    )
