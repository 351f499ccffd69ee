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

A solution is accepted only when its 1 ms samples pass a check of every limit (positions,
velocities, and torques recomputed on every sample by the compiled RNEA); otherwise the next
solver is tried, and the status is ``failed`` when none succeeds. :func:`check_samples` is the
same check with Pinocchio's own RNEA, for tests and users.

The release time is free over the frame grid: ``n_throw`` is chosen by the agility setting
(faithful: a longer, gentler throw; aggressive: a short one), and when the preferred
discretisation fails the neighbouring ones are tried.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from throwopt.compiled import BufferedFunction, CompiledFunction, compile_function
from throwopt.errors import StateError
from throwopt.planner.ocp import OcpSettings, ThrowOcp, build_ocp, direction_basis, model_functions
from throwopt.planner.reach import envelope_from_table
from throwopt.planner.result import Frames, Plan, PlanRequest, PlanStatus, Release
from throwopt.planner.sqp import (
    CondensedThrow,
    SqpOptions,
    WorkClock,
    WorkCosts,
    point_function,
    rnea_pair_function,
)
from throwopt.planner.warmstart import WarmStartTable, adapt_to_start
from throwopt.robot.model import RobotModel, load_model

logger = logging.getLogger(__name__)

__all__ = ["READY_POSE_RAD", "Planner", "PlannerConfig", "check_samples", "validate_request"]

#: The documented ready-to-throw pose [rad]: upper arm raised forward and up (pitch 2.0),
#: elbow flexed (2.4) so that the hand is behind the elbow and above the shoulder, pocket facing
#: forward. The default start of a request.
READY_POSE_RAD = (2.0, 0.0, 0.0, 2.4)

MAX_ABS_AZIMUTH_DEG = 180.0
MAX_ABS_ELEVATION_DEG = 80.0
MAX_SPEED_MPS = 50.0
#: Slower than this is no throw [m/s]: refused as invalid (a speed of 1e-200 m/s underflowed in
#: the release direction's norm and reached the QP as NaN bounds, an internal error).
MIN_SPEED_MPS = 0.1
#: The longest ``PlanRequest.release_frames`` accepted (0.6 s at 100 Hz).
MAX_RELEASE_FRAMES = 60
#: The largest warm-start acceleration accepted [rad/s^2] (the arm's fastest throws peak near
#: 400 rad/s^2; this only rejects the absurd).
MAX_ABS_WARM_DDQ_RAD_S2 = 10_000.0

#: Building CasADi expressions and solvers is not thread-safe (concurrent construction in two
#: planner threads crashed the planner service): every planner builds under this lock. Solving
#: with solvers already built runs in parallel.
_BUILD_LOCK = threading.Lock()


#: The clocks a solve's deadline may count (``PlannerConfig.budget_clock``) [s]; ``"work"``
#: is a fresh :class:`~throwopt.planner.sqp.WorkClock` per solve.
BUDGET_CLOCKS: dict[str, Callable[[], float] | None] = {
    "wall": time.perf_counter,
    "thread": time.thread_time,
    "work": None,
}


@dataclass(frozen=True, slots=True)
class PlannerConfig:
    """How the planner solves.

    Attributes:
        ready_pose_rad: Default start pose [rad].
        n_throw_by_agility: Frames to the release for agility 0 (faithful) .. 1 (aggressive),
            interpolated and rounded.
        n_brake: Frames from release to rest.
        kp_nm_rad, kd_nm_s_rad: Firmware PD gains the frames carry (tracking of the plan).
        timeout_ms: Default solve deadline [ms], for a request without one: long enough for
            every solver (``min_budget_ms``).
        max_iterations: Iteration cap of the fast path.
        use_fallback: Try IPOPT from a cold start when the fast path fails.
        envelope: Optional reachable-speed table ``(azimuth_deg, elevation_deg, max_speed_mps)``
            used to refuse requests beyond reach before solving.
        use_sqp: Try the warm-started SQP first (:mod:`throwopt.planner.sqp`).
        use_fatrop: Try fatrop before IPOPT.
        warmstart: Optional table of optimal throws to start the SQP from.
        warmstart_moving: Optional table of optimal throws from a typical mid-throw start, for
            mid-throw starts (else they start from the tail of ``warmstart``'s throws).
        adapt_frames: Frames over which a warm start is bent onto a different start state.
        sqp: Iteration control of the SQP.
        moving_start_rad_s: A start whose fastest joint moves faster than this [rad/s] is
            *mid-throw* (the arm follows the operator's throw when the plan starts): it gets the
            shorter horizon ``n_throw_moving``.
        n_throw_moving: Frames to the release from a mid-throw start. The arm continues its
            throw instead of braking and cocking again: measured from the detection states of
            synthetic operators, a 240 ms horizon made the plan reverse the elbow and the pocket
            lost the ball 60-80 ms after the plan's start. 16 frames (the default until the
            fifth session) have no throw at all from the earliest starts (shoulder pitch still
            cocked back, turning slowly); with 20 frames and ``warmstart_moving`` made for them,
            86 of 86 logged detection-state requests had a plan within 10 ms against 59 of 86
            (``docs/planner.md``, "Mid-throw starts get 20 frames"). Its warm start is
            ``warmstart_moving``, else the tail of the table's throw.
        min_budget_ms: The longest a solver that cannot be stopped early may take [ms]: with
            less of the request's deadline left it is skipped, so the deadline holds (a 10 ms
            request is answered ``timeout``/``failed`` in about 10 ms instead of blocking its
            worker). fatrop runs to ``max_iterations`` (failing runs from hard mid-throw starts
            took 1.7-3.9 s here), IPOPT to its 5 s ``max_wall_time``. With 150 / 300 ms (until
            the sixth session) a 300 ms request ran fatrop for 3.9 s.
        budget_clock: What the deadline counts (:data:`BUDGET_CLOCKS`): ``"wall"`` (the
            default, and the only right one beside a robot: a plan is late by the wall clock),
            ``"thread"`` (the solving thread's CPU time) or ``"work"`` (the work the fast path
            did, priced by ``work_costs``: the same on every machine and run). The last two are
            for offline runs that model a planner with its budget to itself (``throwopt
            evaluate``): there a shared machine's stalls and its speed of the day must not
            decide which throws get a plan. ``Plan.solve_time_ms`` is wall time either way.
        work_costs: The prices of the ``"work"`` clock (fatrop and IPOPT, which are not
            metered step by step, are charged at their wall time).
        replan_release_frames: The ``release_frames`` (lowest, highest) that re-plans
            (:meth:`~throwopt.planner.result.Plan.continuation`) are expected to ask for:
            :meth:`Planner.warm_up` builds those discretisations and runs one re-plan through
            each, so that a client's first re-plan does not pay for them (the first solve of a
            discretisation costs 25-55 ms). Others are built on first use.
        max_nlp_discretisations: fatrop and IPOPT (measured: ~230 MB and ~250 MB once built,
            2.5 s and 4 s to build) are kept for at most this many discretisations
            (``n_throw``), the least recently used released beyond it: a service asked for many
            different ``release_frames`` without a short deadline grew by 250-320 MB per new
            value and never shrank.
    """

    ready_pose_rad: tuple[float, ...] = READY_POSE_RAD
    n_throw_by_agility: tuple[int, int] = (28, 20)
    n_brake: int = 25
    kp_nm_rad: tuple[float, ...] = (20.0, 20.0, 20.0, 12.0)
    kd_nm_s_rad: tuple[float, ...] = (0.3, 0.3, 0.3, 0.18)
    timeout_ms: float = 10_000.0
    max_iterations: int = 200
    use_fallback: bool = True
    envelope: tuple[tuple[float, ...], tuple[float, ...], tuple[tuple[float, ...], ...]] | None = (
        None
    )
    settings: OcpSettings = field(default_factory=OcpSettings)
    use_sqp: bool = True
    use_fatrop: bool = True
    warmstart: WarmStartTable | None = None
    warmstart_moving: WarmStartTable | None = None
    adapt_frames: int = 22
    sqp: SqpOptions = field(default_factory=SqpOptions)
    moving_start_rad_s: float = 2.0
    n_throw_moving: int = 20
    min_budget_ms: dict[str, float] = field(
        default_factory=lambda: {"fatrop": 4000.0, "ipopt": 5500.0}
    )
    budget_clock: str = "wall"
    work_costs: WorkCosts = field(default_factory=WorkCosts)
    replan_release_frames: tuple[int, int] = (4, 19)
    max_nlp_discretisations: int = 3

    def __post_init__(self) -> None:
        if self.max_nlp_discretisations < 1:
            raise ValueError(
                f"PlannerConfig.max_nlp_discretisations={self.max_nlp_discretisations} must be >= 1"
            )
        if self.budget_clock not in BUDGET_CLOCKS:
            raise ValueError(
                f"PlannerConfig.budget_clock={self.budget_clock!r} must be one of "
                f"{sorted(BUDGET_CLOCKS)}"
            )
        low, high = self.replan_release_frames
        if not 1 <= low <= high <= MAX_RELEASE_FRAMES:
            raise ValueError(
                f"PlannerConfig.replan_release_frames={self.replan_release_frames} must be "
                f"(low, high) with 1 <= low <= high <= {MAX_RELEASE_FRAMES}"
            )


def validate_request(
    model: RobotModel, request: PlanRequest, ready_pose: tuple[float, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """Check a request; return its start state. Raises :class:`StateError` with the reason."""
    for name, value, bound in (
        ("azimuth_deg", request.azimuth_deg, MAX_ABS_AZIMUTH_DEG),
        ("elevation_deg", request.elevation_deg, MAX_ABS_ELEVATION_DEG),
    ):
        if not math.isfinite(value):
            raise StateError(f"{name}={value} is not a finite number")
        if abs(value) > bound:
            raise StateError(f"{name}={value} is outside [-{bound}, {bound}] deg")
    speed = request.speed_mps
    if not math.isfinite(speed) or speed <= 0.0:
        raise StateError(f"speed_mps={speed} must be a positive finite number")
    if speed > MAX_SPEED_MPS:
        raise StateError(f"speed_mps={speed} is absurd (above {MAX_SPEED_MPS} m/s)")
    if speed < MIN_SPEED_MPS:
        raise StateError(f"speed_mps={speed} is below {MIN_SPEED_MPS} m/s: too slow for a throw")
    if not (math.isfinite(request.agility) and 0.0 <= request.agility <= 1.0):
        raise StateError(f"agility={request.agility} must be in [0, 1]")
    timeout = request.timeout_ms
    if timeout is not None and not (math.isfinite(timeout) and timeout > 0.0):
        # 0 read as "no deadline" (the default 10 s) and NaN as none at all
        raise StateError(f"timeout_ms={timeout} must be a finite number > 0 ms (or None)")
    frames = request.release_frames
    if frames is not None and not (
        isinstance(frames, int)
        and not isinstance(frames, bool)
        and 1 <= frames <= MAX_RELEASE_FRAMES
    ):
        raise StateError(
            f"release_frames={frames!r} must be an integer in [1, {MAX_RELEASE_FRAMES}] (or None)"
        )
    if request.warm_start_ddq_rad_s2 is not None:
        try:
            warm = np.array(request.warm_start_ddq_rad_s2, dtype=float)
        except (TypeError, ValueError) as exc:
            raise StateError(f"warm_start_ddq_rad_s2 is not a table of numbers: {exc}") from None
        if warm.ndim != 2 or warm.shape[0] < 1 or warm.shape[1] != model.nq:
            raise StateError(
                f"warm_start_ddq_rad_s2 has shape {warm.shape}; expected (frames, {model.nq})"
            )
        if not np.all(np.isfinite(warm)) or np.max(np.abs(warm)) > MAX_ABS_WARM_DDQ_RAD_S2:
            raise StateError(
                "warm_start_ddq_rad_s2 must be finite and within "
                f"+-{MAX_ABS_WARM_DDQ_RAD_S2:g} rad/s^2"
            )
    q = ready_pose if request.start_q_rad is None else request.start_q_rad
    return model.check_state(q, request.start_dq_rad_s, what="start state")


def check_samples(model: RobotModel, plan: Plan, *, tol: float = 1e-6) -> str | None:
    """An independent check of a plan's 1 ms samples; ``None`` if every limit holds, else why.

    Torques are recomputed with Pinocchio's RNEA (with the ball before the release).
    """
    loaded = model.loaded_model()
    data_loaded, data_free = loaded.createData(), model.create_data()
    carried = plan.ball_carried()
    for i, t in enumerate(plan.t_s):
        q, dq, ddq = plan.q_rad[i], plan.dq_rad_s[i], plan.ddq_rad_s2[i]
        if np.any(q < model.min_q_rad - tol) or np.any(q > model.max_q_rad + tol):
            return f"q out of limits at t={t:.3f} s: {np.round(q, 4).tolist()}"
        if np.any(np.abs(dq) > model.max_dq_rad_s + tol):
            return f"|dq| above the limit at t={t:.3f} s: {np.round(dq, 3).tolist()}"
        pm, data = (loaded, data_loaded) if carried[i] else (model.pin_model, data_free)
        tau = pin.rnea(pm, data, q, dq, ddq)
        if np.any(np.abs(tau) > model.max_tau_nm + tol):
            return f"|tau| above the limit at t={t:.3f} s: {np.round(tau, 3).tolist()}"
    return None


class _Discretisation:
    """One discretisation (one ``n_throw``): its SQP problem, its NLP solvers (built on first
    use) and its last accepted solution (a warm start)."""

    def __init__(
        self,
        model: RobotModel,
        settings: OcpSettings,
        functions: dict,
        point: CompiledFunction,
        config: PlannerConfig,
    ):
        self.model = model
        self.settings = settings
        self._functions = functions
        self._max_iterations = config.max_iterations
        with _BUILD_LOCK:
            self.sqp = CondensedThrow(model, settings, point, config.sqp)
        self._ocp: ThrowOcp | None = None
        self._fast: ca.Function | None = None
        self._fallback: ca.Function | None = None
        #: last accepted solution: node states (N + 1, 2 nq), accelerations (N, nq)
        self.last: tuple[np.ndarray, np.ndarray] | None = None
        self.last_lam_g: np.ndarray | None = None

    @property
    def ocp(self) -> ThrowOcp:
        if self._ocp is None:
            with _BUILD_LOCK:
                self._ocp = build_ocp(self.model, self.settings, self._functions)
        return self._ocp

    def fast(self) -> ca.Function:
        if self._fast is None:
            ocp = self.ocp
            with _BUILD_LOCK:
                opts: dict[str, Any] = {
                    "structure_detection": "auto",
                    "equality": ocp.equality,
                    "expand": True,
                    "print_time": False,
                    "fatrop": {"print_level": 0, "max_iter": self._max_iterations, "tol": 1e-7},
                }
                self._fast = ca.nlpsol("throw_fatrop", "fatrop", ocp.nlp, opts)
        return self._fast

    def fallback(self) -> ca.Function:
        if self._fallback is None:
            ocp = self.ocp
            with _BUILD_LOCK:
                self._fallback = ca.nlpsol(
                    "throw_ipopt",
                    "ipopt",
                    ocp.nlp,
                    {
                        "expand": True,
                        "print_time": False,
                        "ipopt": {
                            "print_level": 0,
                            "max_iter": 1000,
                            "sb": "yes",
                            "max_wall_time": 5.0,
                        },
                    },
                )
        return self._fallback

    @property
    def has_nlp(self) -> bool:
        """Whether fatrop, IPOPT or the NLP they solve is built."""
        return not (self._ocp is None and self._fast is None and self._fallback is None)

    def release_nlp(self) -> None:
        """Drop fatrop, IPOPT and their NLP (rebuilt on the next use); the SQP stays."""
        self._ocp = self._fast = self._fallback = None


class Planner:
    """Plans torque-limited throws for one robot model. Not thread-safe: one per worker.

    Args:
        model: The arm (default: the agile arm's URDF).
        config: Solver settings.
    """

    def __init__(self, model: RobotModel | None = None, config: PlannerConfig | None = None):
        self.model = model or load_model()
        self.config = config or PlannerConfig()
        with _BUILD_LOCK:
            self._functions = model_functions(self.model)
            self._point = compile_function(point_function(self.model))
            self._rnea2 = compile_function(rnea_pair_function(self.model))
        self._discretisations: dict[int, _Discretisation] = {}
        #: the discretisations whose NLP solvers are built, least recently used first
        self._nlp_used: OrderedDict[int, _Discretisation] = OrderedDict()
        self._loaded = self.model.loaded_model()
        self._envelope = (
            None if self.config.envelope is None else envelope_from_table(*self.config.envelope)
        )
        self._sample_functions: dict[int, Any] = {}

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
        return self._point.compile_s + self._rnea2.compile_s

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
        except StateError as exc:
            return Plan(
                status=PlanStatus.INVALID, message=str(exc), solve_time_ms=_ms(started), **base
            )
        reachable = self.max_speed_mps(request.azimuth_deg, request.elevation_deg)
        if reachable is not None and request.speed_mps > reachable:
            return Plan(
                status=PlanStatus.INFEASIBLE,
                message=(
                    f"speed_mps={request.speed_mps:.2f} exceeds the reachable {reachable:.2f} m/s for "
                    f"azimuth {request.azimuth_deg:.1f} deg, elevation {request.elevation_deg:.1f} deg"
                ),
                solve_time_ms=_ms(started),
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
        for method, n_throw in self._attempts(
            n_pref, keep_release=request.release_frames is not None
        ):
            if spent_ms() > timeout_ms:
                return Plan(
                    status=PlanStatus.TIMEOUT,
                    message=f"no plan within {timeout_ms:.0f} ms ({'; '.join(attempts)})",
                    solve_time_ms=_ms(started),
                    max_speed_mps=reachable,
                    **base,
                )
            budget = self.config.min_budget_ms.get(method.split("-")[0], 0.0)
            if timeout_ms - spent_ms() < budget:
                # these solvers cannot be stopped early: do not start one that cannot finish
                attempts.append(f"{method} n_throw={n_throw}: skipped (needs ~{budget:.0f} ms)")
                continue
            disc = self._discretisation(n_throw)
            deadline = (budget_started + timeout_ms / 1e3, clock)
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
                if method in ("sqp", "sqp-last", "fatrop") and n_throw == n_pref
                else PlanStatus.OK_FALLBACK
            )
            plan, problem = self._plan_from_trajectory(
                disc, X, A, request, started, base, iterations, method, status, reachable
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
            solve_time_ms=_ms(started),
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

    def _horizon(self, agility: float, dq0: np.ndarray) -> int:
        """Frames to the release: the agility's from a start at rest or slow, the shorter
        ``n_throw_moving`` from a mid-throw start."""
        n = self._n_throw(agility)
        if float(np.max(np.abs(dq0), initial=0.0)) > self.config.moving_start_rad_s:
            return min(n, self.config.n_throw_moving)
        return n

    def _attempts(self, n_pref: int, *, keep_release: bool = False) -> list[tuple[str, int]]:
        """The solvers to try, with their ``n_throw``: the requested release frame only when
        the request set it (``keep_release``), else also its neighbours (``n_pref`` +- 4)."""
        out: list[tuple[str, int]] = []
        if self.config.use_sqp:
            out += [("sqp", n_pref), ("sqp-last", n_pref)]
        if self.config.use_fatrop:
            out.append(("fatrop", n_pref))
        if self.config.use_fallback:
            out.append(("ipopt", n_pref))
            if not keep_release:
                out += [("ipopt", n) for n in (n_pref + 4, n_pref - 4) if n >= 1]
        return out

    def _discretisation(self, n_throw: int) -> _Discretisation:
        if n_throw not in self._discretisations:
            settings = dataclasses.replace(
                self.config.settings, n_throw=n_throw, n_brake=self.config.n_brake
            )
            self._discretisations[n_throw] = _Discretisation(
                self.model, settings, self._functions, self._point, self.config
            )
        return self._discretisations[n_throw]

    def _warm_start(
        self, method: str, disc: _Discretisation, request: PlanRequest, x0: np.ndarray
    ) -> np.ndarray | None:
        h = disc.settings.period_s
        frames = min(self.config.adapt_frames, disc.settings.n_throw - 2)
        if method == "sqp" and request.warm_start_ddq_rad_s2 is not None:
            given = np.array(request.warm_start_ddq_rad_s2, dtype=float)
            if given.shape == (disc.sqp.N, self.model.nq):
                return given  # made from the request's own start state: nothing to bend
            logger.info(
                "warm start of %d frames does not fit the %d of n_throw=%d; using the tables",
                given.shape[0],
                disc.sqp.N,
                disc.settings.n_throw,
            )
        if method == "sqp":
            moving = self.config.warmstart_moving
            if (
                moving is not None
                and moving.n_throw == disc.settings.n_throw
                and moving.n_brake == disc.settings.n_brake
                and float(np.max(np.abs(x0[self.model.nq :]), initial=0.0))
                > self.config.moving_start_rad_s
            ):
                a = moving.lookup(request.azimuth_deg, request.elevation_deg, request.speed_mps)
                if a is not None and a.shape == (disc.sqp.N, self.model.nq):
                    return adapt_to_start(a, moving.start_state, x0, h, frames)
            table = self.config.warmstart
            if table is None or table.n_brake != disc.settings.n_brake:
                return None
            skip = table.n_throw - disc.settings.n_throw
            a = table.lookup(request.azimuth_deg, request.elevation_deg, request.speed_mps)
            if a is None:
                return None
            table_start = table.start_state
            if skip > 0:
                # a shorter horizon starts from the table throw's tail: the state `skip`
                # frames in
                table_start = disc.sqp.rollout(a[:skip], table_start)[-1]
                a = a[skip:]
            elif skip < 0 and not np.any(table_start[self.model.nq :]):
                # a longer one (agility below the table's) waits at the table's resting start
                # first: the same throw, released -skip frames later
                a = np.vstack([np.zeros((-skip, self.model.nq)), a])
            if a.shape != (disc.sqp.N, self.model.nq):
                return None
            return adapt_to_start(a, table_start, x0, h, frames)
        if disc.last is None:
            return None
        X, A = disc.last
        return adapt_to_start(A, X[0], x0, h, frames)

    def _run(
        self,
        method: str,
        disc: _Discretisation,
        request: PlanRequest,
        x0: np.ndarray,
        v_target: np.ndarray,
        deadline: tuple[float, Callable[[], float]],
    ) -> tuple[np.ndarray, np.ndarray, int, bool, str] | None:
        """One attempt: ``(X, A, iterations, converged, detail)``, or ``None`` when the method
        has nothing to start from. ``deadline`` is ``(instant, clock)``: the SQP stops once
        ``clock()`` passes the instant."""
        if method in ("sqp", "sqp-last"):
            a_init = self._warm_start("sqp" if method == "sqp" else "last", disc, request, x0)
            if a_init is None:
                return None
            deadline_s, clock = deadline
            result = disc.sqp.solve(a_init, x0, v_target, deadline_s=deadline_s, clock=clock)
            detail = (
                "" if result.success else f" ({result.message}, violation {result.violation:.1e})"
            )
            return result.states, result.accelerations, result.iterations, result.success, detail
        self._use_nlp(disc)
        ocp = disc.ocp
        params = self._params(x0[: self.model.nq], x0[self.model.nq :], v_target)
        if method == "ipopt":
            solver = disc.fallback()
            args: dict = {"x0": self._initial_guess(disc, x0)}
        else:
            solver = disc.fast()
            if disc.last is not None:
                X, A = disc.last
                A = adapt_to_start(
                    A,
                    X[0],
                    x0,
                    disc.settings.period_s,
                    min(self.config.adapt_frames, disc.settings.n_throw - 2),
                )
                X = disc.sqp.rollout(A, x0)
                args = {"x0": ocp.layout.pack(X, A)}
            else:
                args = {"x0": self._initial_guess(disc, x0)}
        try:
            solution = solver(p=params, lbg=ocp.lbg, ubg=ocp.ubg, **args)
        except RuntimeError as exc:
            logger.warning("%s raised: %s", method, exc)
            return np.zeros((0,)), np.zeros((0,)), 0, False, f" (raised {exc})"
        stats = solver.stats()
        ok = bool(stats.get("success", False))
        iterations = int(stats.get("iter_count", 0) or 0)
        X, A = ocp.layout.unpack(np.array(solution["x"]).reshape(-1))
        # the solution's states differ from the exact roll-out of its accelerations by the
        # solver's tolerance: use the roll-out, with the last frame ending exactly at rest
        A[-1] -= disc.sqp.rollout(A, x0)[-1, self.model.nq :] / disc.settings.period_s
        X = disc.sqp.rollout(A, x0)
        return X, A, iterations, ok, ""

    def _use_nlp(self, disc: _Discretisation) -> None:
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

    def _params(self, q0: np.ndarray, dq0: np.ndarray, v_target: np.ndarray) -> np.ndarray:
        e1, e2 = direction_basis(v_target)
        return np.concatenate([q0, dq0, v_target, e1, e2])

    def _initial_guess(self, disc: _Discretisation, x0: np.ndarray) -> np.ndarray:
        N = disc.settings.n_frames
        nq = self.model.nq
        h = disc.settings.period_s
        # brake the start velocity exponentially (time constant brake_s), then stand still
        brake_s = 0.1
        U = np.zeros((N, nq))
        dq = x0[nq:].copy()
        for k in range(N):
            U[k] = -dq / brake_s
            dq = dq + h * U[k]
        X = disc.sqp.rollout(U, x0)
        return disc.ocp.layout.pack(X, U)

    def _sample_function(self, count: int) -> Any:
        if count not in self._sample_functions:
            self._sample_functions[count] = BufferedFunction(self._rnea2.function.map(count))
        return self._sample_functions[count]

    def _torques(
        self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, loaded: np.ndarray
    ) -> np.ndarray:
        """RNEA torques ``(M, nq)`` at ``M`` states, with the ball where ``loaded``."""
        nq = self.model.nq
        (out,) = self._sample_function(len(q))(np.hstack([q, dq, ddq]))
        out = out.T  # (M, 2 nq)
        return np.where(loaded[:, None], out[:, :nq], out[:, nq:])

    def _plan_from_trajectory(
        self,
        disc: _Discretisation,
        X: np.ndarray,
        A: np.ndarray,
        request: PlanRequest,
        started: float,
        base: dict,
        iterations: int,
        solver_name: str,
        status: PlanStatus,
        reachable: float | None,
    ) -> tuple[Plan, str | None]:
        """The plan of a trajectory, and ``None`` or why its samples break a limit
        (``reachable``: the envelope's speed for the request's direction)."""
        settings = disc.settings
        nq = self.model.nq
        h = settings.period_s
        R, N = settings.n_throw, settings.n_frames
        steps = int(round(h / 1e-3))
        # 1 ms samples of the planned motion (exact quadratics per frame), then the end at rest
        frame = np.repeat(np.arange(N), steps)
        s = np.tile(np.arange(steps) * 1e-3, N)[:, None]
        q0, dq0, a = X[frame, :nq], X[frame, nq:], A[frame]
        q_s = np.vstack([q0 + s * dq0 + 0.5 * s * s * a, X[N, :nq]])
        dq_s = np.vstack([dq0 + s * a, np.zeros(nq)])
        ddq_s = np.vstack([a, np.zeros(nq)])
        t_s = np.concatenate([frame * h + s[:, 0], [N * h]])
        loaded = np.concatenate([frame < R, [False]])
        tau_s = self._torques(q_s, dq_s, ddq_s, loaded)
        problem = self._limit_problem(t_s, q_s, dq_s, tau_s)
        # frames: setpoints at mid-frame, feed-forward = the frame's mean torque (Simpson)
        kp = np.resize(np.asarray(self.config.kp_nm_rad, dtype=float), nq)
        kd = np.resize(np.asarray(self.config.kd_nm_s_rad, dtype=float), nq)
        pf = np.repeat(np.arange(N), 3)
        ps = np.tile(np.array([0.0, h / 2, h]), N)[:, None]
        xq, xv, xa = X[pf, :nq], X[pf, nq:], A[pf]
        tau_p = self._torques(xq + ps * xv + 0.5 * ps * ps * xa, xv + ps * xa, xa, pf < R).reshape(
            N, 3, nq
        )
        f_tau = (tau_p[:, 0] + 4 * tau_p[:, 1] + tau_p[:, 2]) / 6
        f_q = X[:N, :nq] + h / 2 * X[:N, nq:] + h * h / 8 * A
        f_dq = X[:N, nq:] + h / 2 * A
        q_end = X[N, :nq]
        rest_tau = self._torques(
            q_end[None], np.zeros((1, nq)), np.zeros((1, nq)), np.zeros(1, dtype=bool)
        )[0]
        frames = Frames(
            period_s=h,
            t_s=np.arange(N + 1) * h,
            q_rad=np.vstack([f_q, q_end]),
            dq_rad_s=np.vstack([f_dq, np.zeros(nq)]),
            tau_ff_nm=np.vstack([f_tau, rest_tau]),
            kp_nm_rad=kp,
            kd_nm_s_rad=kd,
            release_index=R,
        )
        q_r, dq_r = X[R, :nq], X[R, nq:]
        p_ball, v_ball, _ = self.model.ball_state(q_r, dq_r)
        release = Release(
            t_s=R * h, q_rad=q_r, dq_rad_s=dq_r, ball_position_m=p_ball, ball_velocity_mps=v_ball
        )
        plan = Plan(
            status=status,
            message=f"{solver_name}: {iterations} iterations, release at {R * h:.2f} s",
            solve_time_ms=_ms(started),
            t_s=t_s,
            q_rad=q_s,
            dq_rad_s=dq_s,
            ddq_rad_s2=ddq_s,
            tau_nm=tau_s,
            release=release,
            frames=frames,
            max_speed_mps=reachable,
            solver=solver_name,
            iterations=iterations,
            **base,
        )
        return plan, problem

    def _limit_problem(
        self, t_s: np.ndarray, q: np.ndarray, dq: np.ndarray, tau: np.ndarray, tol: float = 1e-6
    ) -> str | None:
        m = self.model
        checks = (
            ("q out of limits", (q < m.min_q_rad - tol) | (q > m.max_q_rad + tol), q),
            ("|dq| above the limit", np.abs(dq) > m.max_dq_rad_s + tol, dq),
            ("|tau| above the limit", np.abs(tau) > m.max_tau_nm + tol, tau),
        )
        for what, bad, values in checks:
            rows = np.nonzero(bad.any(axis=1))[0]
            if rows.size:
                i = rows[0]
                return f"{what} at t={t_s[i]:.3f} s: {np.round(values[i], 3).tolist()}"
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) and np.all(np.isfinite(tau))):
            return "non-finite samples"
        return None


def _ms(started: float) -> float:
    return (time.perf_counter() - started) * 1e3
