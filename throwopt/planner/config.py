"""How the planner solves: :class:`PlannerConfig`, and the documented ready pose."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from throwopt.planner.clock import BUDGET_CLOCKS, WorkCosts
from throwopt.planner.nearstart import NearStartSet
from throwopt.planner.ocp import OcpSettings
from throwopt.planner.request import MAX_RELEASE_FRAMES, PlanRequest
from throwopt.planner.sqp import SqpOptions
from throwopt.planner.warmstart import WarmStartTable

__all__ = ["READY_POSE_RAD", "WARM_UP_REQUEST", "PlannerConfig"]

#: The documented ready-to-throw pose [rad]: upper arm raised forward and up (pitch 2.0),
#: elbow flexed (2.4) so that the hand is behind the elbow and above the shoulder, pocket facing
#: forward. The default start of a request.
READY_POSE_RAD = (2.0, 0.0, 0.0, 2.4)
#: A throw from rest, cheap to plan: what a planner service solves before it serves, and what a
#: client asks for once to find out whether a planner answers.
WARM_UP_REQUEST = PlanRequest(azimuth_deg=0.0, elevation_deg=20.0, speed_mps=3.0)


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
        n_throw_moving: Frames to the release from a mid-throw start (second, after
            ``n_throw_moving_far``, for a start further into the swing). The arm continues its
            throw instead of braking and cocking again: measured from the detection states of
            synthetic operators, a 240 ms horizon made the plan reverse the elbow and the pocket
            lost the ball 60-80 ms after the plan's start. 16 frames have no throw at all from the
            earliest starts (shoulder pitch still cocked back, turning slowly); with 20 frames and ``warmstart_moving`` made for them,
            86 of 86 logged detection-state requests had a plan within 10 ms against 59 of 86
            (``docs/planner.md``, "Mid-throw starts get 20 frames"). Its warm start is
            ``warmstart_moving``, else the tail of the table's throw.
        n_throw_moving_far: Frames to the release of a mid-throw start *further into the
            swing* than the mid-throw table reaches: one whose warm start from that table, bent
            onto it, breaks some row by more than ``moving_far_violation``. It is planned at this
            horizon first, warm-started from the rest table's throw of that length, and at
            ``n_throw_moving`` second (``ok_fallback``); any other mid-throw start the other way
            round. ``None``: ``n_throw_moving`` only. Of 52 first requests of 7 live runs (seeds
            12-18), the 20-frame fast path without a deadline solved 40, the 24-frame one from
            the rest table 43 (``docs/planner.md``, "Starts further into the swing").
        far_throw_knot_frames: The SQP's knot spacing in the throw
            (``SqpOptions.throw_knot_frames``) for a mid-throw start planned at
            ``n_throw_moving_far``; ``None``: the same as every other plan. A start that far
            into the swing needs a finer basis: of the 16 of 142 recorded live first requests
            (seeds 11-13) that got no plan within 18 ms of thread time at 3 frames, 3 planned
            with 2, in 4-5 iterations, and without a deadline 6 against 2 (``docs/planner.md``,
            "A finer basis that far into the swing").
        n_throw_moving_later: Later releases [frames] for a mid-throw start: tried, in order,
            after its other horizons; for a start routed to ``n_throw_moving_far``, right after
            its first try (``ok_fallback`` either way). Some starts are so far into the swing
            that no release at ``n_throw_moving`` or ``n_throw_moving_far`` keeps the torque
            limits: of the 142 recorded live first requests of seeds 11-13, 12 got no plan
            within 18 ms of thread time; given 40 ms the fast path planned 1 of them, at 32
            frames all 12, in 5.9-14.6 ms (``docs/planner.md``, "A later release for starts too
            far into the swing"). ``()``: none.
        first_attempt_share, first_attempt_min_ms: With later releases to try, a mid-throw
            start's first try gets this share of the deadline left, but at least this long
            [ms] (all of it when less is left); the rest is the other horizons'. Without the
            least time, a 12 ms deadline lost a start whose first try needed 8 ms.
        moving_far_violation: The largest scaled row violation (the pocket-hold rows in g) of
            the mid-throw table's warm start at which a mid-throw start is planned at
            ``n_throw_moving`` first. On those 52 requests every start the 20-frame fast path
            did not solve had a warm start breaking a row by 3.0-7.4, those it solved
            0.15-3.9.
        min_budget_ms: The longest a solver that cannot be stopped early may take [ms]: with
            less of the request's deadline left it is skipped, so the deadline holds (a 10 ms
            request is answered ``timeout``/``failed`` in about 10 ms instead of blocking its
            worker). fatrop runs to ``max_iterations`` (failing runs from hard mid-throw starts
            took 1.7-3.9 s here), IPOPT to its 5 s ``max_wall_time`` (budgets of 150 / 300 ms let
            a 300 ms request run fatrop for 3.9 s).
        budget_clock: What the deadline counts (:data:`~throwopt.planner.clock.BUDGET_CLOCKS`):
            ``"wall"`` (the default, and the only right one beside a robot: a plan is late by
            the wall clock), ``"thread"`` (the solving thread's CPU time) or ``"work"`` (the
            work the fast path did, priced by ``work_costs``: the same on every machine and
            run). The last two are
            for offline runs that model a planner with its budget to itself (``throwopt
            evaluate``): there a shared machine's stalls and its speed of the day must not
            decide which throws get a plan. ``Plan.solve_time_ms`` is wall time either way.
        work_costs: The prices of the ``"work"`` clock (fatrop and IPOPT, which are not
            metered step by step, are charged at their wall time).
        replan_release_frames: The ``release_frames`` (lowest, highest) that re-plans
            (:meth:`~throwopt.planner.result.Plan.continuation`) are expected to ask for:
            :meth:`~throwopt.planner.solver.Planner.warm_up` builds those discretisations and
            runs one re-plan through each, so that a client's first re-plan does not pay for
            them (the first solve of a discretisation costs 25-55 ms). Others are built on
            first use.
        max_nlp_discretisations: fatrop and IPOPT (measured: ~230 MB and ~250 MB once built,
            2.5 s and 4 s to build) are kept for at most this many discretisations
            (``n_throw``), the least recently used released beyond it: a service asked for many
            different ``release_frames`` without a short deadline grew by 250-320 MB per new
            value and never shrank.
        blas_threads: The threads of the process's BLAS, set when the planner is built
            (:func:`~throwopt.threads.limit_blas_threads`; ``None`` leaves it alone). One:
            the planner's matrices are small, and a threaded BLAS made each solve wait for a
            core the other processes held (``docs/planner.md``, "BLAS threads").
        warmstart_near: Optional converged throws from many detection-like start states
            (:mod:`throwopt.planner.nearstart`) at ``n_throw_moving_far`` frames: a start routed
            to that horizon is planned first from the nearest of them, bent onto it.
        near_max_distance: ... if that one is within this scaled distance (0.1 rad, 1 rad/s,
            1 m/s of release velocity per unit; :meth:`~throwopt.planner.nearstart.NearStartSet.nearest`).
        release_rim_depth_m: A plan is accepted only if its ball, flying free from the release,
            gets this far off the pocket along its normal [m] before the pocket catches it
            again: the client's plan check (``PlanCheckConfig.rim_depth_m``) and the simulated
            head (``PocketContact.rim_depth_m``) use the same 30 mm. A plan the client would
            refuse for it is, here, a failed attempt, and the next one is tried. ``None``: not
            checked.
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
    n_throw_moving_far: int | None = 24
    far_throw_knot_frames: int | None = 2
    n_throw_moving_later: tuple[int, ...] = (32,)
    first_attempt_share: float = 0.4
    first_attempt_min_ms: float = 8.0
    moving_far_violation: float = 3.0
    min_budget_ms: dict[str, float] = field(
        default_factory=lambda: {"fatrop": 4000.0, "ipopt": 5500.0}
    )
    budget_clock: str = "wall"
    work_costs: WorkCosts = field(default_factory=WorkCosts)
    replan_release_frames: tuple[int, int] = (4, 19)
    max_nlp_discretisations: int = 3
    blas_threads: int | None = 1
    warmstart_near: NearStartSet | None = None
    near_max_distance: float = 4.0
    release_rim_depth_m: float | None = 0.030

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
        far = self.n_throw_moving_far
        if far is not None and not 1 <= far <= MAX_RELEASE_FRAMES:
            raise ValueError(
                f"PlannerConfig.n_throw_moving_far={far} must be in [1, {MAX_RELEASE_FRAMES}] "
                "frames (or None)"
            )
        later = self.n_throw_moving_later
        if any(not 1 <= n <= MAX_RELEASE_FRAMES for n in later):
            raise ValueError(
                f"PlannerConfig.n_throw_moving_later={later} must be frames in "
                f"[1, {MAX_RELEASE_FRAMES}]"
            )
        if not (math.isfinite(self.first_attempt_min_ms) and self.first_attempt_min_ms >= 0.0):
            raise ValueError(
                f"PlannerConfig.first_attempt_min_ms={self.first_attempt_min_ms} must be >= 0 ms"
            )
        if not 0.0 < self.first_attempt_share <= 1.0:
            raise ValueError(
                f"PlannerConfig.first_attempt_share={self.first_attempt_share} must be in (0, 1]"
            )
        if not self.moving_far_violation >= 0.0:
            raise ValueError(
                f"PlannerConfig.moving_far_violation={self.moving_far_violation} must be >= 0"
            )
        rim = self.release_rim_depth_m
        if rim is not None and not 0.0 < rim < 1.0:
            raise ValueError(f"PlannerConfig.release_rim_depth_m={rim} must be in (0, 1) m or None")
        if self.blas_threads is not None and self.blas_threads < 1:
            raise ValueError(f"PlannerConfig.blas_threads={self.blas_threads} must be >= 1 or None")
        if not 0.0 <= self.near_max_distance < float("inf"):
            raise ValueError(
                f"PlannerConfig.near_max_distance={self.near_max_distance} must be finite and >= 0"
            )
        low, high = self.replan_release_frames
        if not 1 <= low <= high <= MAX_RELEASE_FRAMES:
            raise ValueError(
                f"PlannerConfig.replan_release_frames={self.replan_release_frames} must be "
                f"(low, high) with 1 <= low <= high <= {MAX_RELEASE_FRAMES}"
            )
