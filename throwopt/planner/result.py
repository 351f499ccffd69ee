"""The planner's result and its status.

The planner is three nouns and a status: a request
(:class:`~throwopt.planner.request.PlanRequest`), ``Planner.solve(request)``, and a :class:`Plan`
carrying a :class:`PlanStatus`, the trajectory and the timing.

The executable part of a plan is :class:`Frames`: one MIT command per motor every control period
(10 ms), held by the firmware until the next, the firmware law
``tau = kp (p* - q) + kd (v* - dq) + tau_ff`` applied in between. The 1 ms samples (``t_s``,
``q_rad``...) are those frames executed on the nominal model (Pinocchio forward dynamics), so they
are what the motors will do, not an idealised continuous trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from throwopt.arrays import readonly
from throwopt.planner.request import PlanRequest

__all__ = ["Frames", "Plan", "PlanStatus", "Release"]


def _frozen(values: object, ndim: int | None = None) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if ndim is not None and array.ndim != ndim:
        array = array.reshape((-1,) if ndim == 1 else (array.shape[0], -1))
    return readonly(array)


class PlanStatus(str, Enum):
    """How a plan request ended. The service maps each one-to-one to a reply."""

    #: Solved by the fast path; every limit holds on the 1 ms samples.
    OK = "ok"
    #: The fast path failed; the robust fallback solved it, or the fast path at a mid-throw
    #: start's second horizon (``PlannerConfig.n_throw_moving_far``). Usable like ``OK``.
    OK_FALLBACK = "ok_fallback"
    #: The target speed is beyond reach for that direction; ``Plan.max_speed_mps`` says what is.
    INFEASIBLE = "infeasible"
    #: The request itself is wrong (NaN, negative speed, absurd angle, start outside limits).
    INVALID = "invalid"
    #: The solvers did not converge, or the solution failed the final check.
    FAILED = "failed"
    #: No solution within the request's deadline.
    TIMEOUT = "timeout"

    @property
    def is_usable(self) -> bool:
        """Whether a robot may execute a plan with this status."""
        return self in (PlanStatus.OK, PlanStatus.OK_FALLBACK)


@dataclass(frozen=True, slots=True)
class Release:
    """The planned release: when, in which joint state, and the ball's state (base frame)."""

    t_s: float
    q_rad: np.ndarray
    dq_rad_s: np.ndarray
    ball_position_m: np.ndarray
    ball_velocity_mps: np.ndarray

    def __post_init__(self) -> None:
        for name in ("q_rad", "dq_rad_s", "ball_position_m", "ball_velocity_mps"):
            object.__setattr__(self, name, _frozen(getattr(self, name), 1))


@dataclass(frozen=True, slots=True)
class Frames:
    """The plan as MIT commands, one row per control period.

    Row ``k`` is sent at ``t_s[k]`` (seconds after the plan's start) and held until ``t_s[k+1]``;
    the last row is held until the client hands control back. Arrays are (K, n) in URDF order.

    Attributes:
        period_s: Control period [s] (0.01 at 100 Hz).
        t_s: Send times [s], ``k * period_s``.
        q_rad: Position setpoints p* [rad].
        dq_rad_s: Velocity setpoints v* [rad/s].
        tau_ff_nm: Feed-forward torques [N m].
        kp_nm_rad: Position gain per joint [N m/rad].
        kd_nm_s_rad: Velocity gain per joint [N m s/rad].
        release_index: The first row after the release (the release is at ``t_s[release_index]``).
    """

    period_s: float
    t_s: np.ndarray
    q_rad: np.ndarray
    dq_rad_s: np.ndarray
    tau_ff_nm: np.ndarray
    kp_nm_rad: np.ndarray
    kd_nm_s_rad: np.ndarray
    release_index: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "t_s", _frozen(self.t_s, 1))
        for name in ("q_rad", "dq_rad_s", "tau_ff_nm"):
            object.__setattr__(self, name, _frozen(getattr(self, name), 2))
        for name in ("kp_nm_rad", "kd_nm_s_rad"):
            object.__setattr__(self, name, _frozen(getattr(self, name), 1))

    @property
    def count(self) -> int:
        return int(self.t_s.size)


@dataclass(frozen=True, slots=True)
class Plan:
    """The result of ``Planner.solve``.

    Only a plan whose ``status.is_usable`` carries a trajectory; otherwise the arrays are empty
    and ``message`` says why. The trajectory arrays are sampled every millisecond from the plan's
    start (``t_s[0] == 0``), shape (N,) for ``t_s`` and (N, n) for the rest, URDF joint order.
    """

    status: PlanStatus
    message: str
    solve_time_ms: float
    request: PlanRequest | None
    joint_names: tuple[str, ...]
    urdf: str
    ball_frame: str
    t_s: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(0)))
    q_rad: np.ndarray = field(default_factory=lambda: _frozen(np.zeros((0, 0))))
    dq_rad_s: np.ndarray = field(default_factory=lambda: _frozen(np.zeros((0, 0))))
    ddq_rad_s2: np.ndarray = field(default_factory=lambda: _frozen(np.zeros((0, 0))))
    tau_nm: np.ndarray = field(default_factory=lambda: _frozen(np.zeros((0, 0))))
    release: Release | None = None
    frames: Frames | None = None
    max_speed_mps: float | None = None
    solver: str = ""
    iterations: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "t_s", _frozen(self.t_s, 1))
        for name in ("q_rad", "dq_rad_s", "ddq_rad_s2", "tau_nm"):
            value = np.array(getattr(self, name), dtype=float)
            if value.ndim == 1:
                value = value.reshape(0, 0) if value.size == 0 else value.reshape(-1, 1)
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1]) if self.t_s.size else 0.0

    def continuation(
        self, frame: int, *, speed_mps: float | None = None, timeout_ms: float | None = None
    ) -> PlanRequest:
        """The request that re-plans this plan from its own state at frame ``frame``.

        The new plan starts where this one is at ``frames.t_s[frame]`` (its 1 ms sample there:
        the planned state at the frame's start), releases at the same instant (``release_frames``
        is the frames left to this plan's release), aims the same direction, at ``speed_mps``
        (default: this plan's), and the solver starts from this plan's own accelerations from
        that frame on (``warm_start_ddq_rad_s2``).

        Raises:
            ValueError: the plan is not usable, has no request or samples, or ``frame`` is not
                before its release.
        """
        frames = self.frames
        if not self.status.is_usable or frames is None or self.request is None:
            raise ValueError(f"a {self.status.value} plan cannot be continued")
        if not 0 <= frame < frames.release_index:
            raise ValueError(
                f"frame={frame} must be in [0, {frames.release_index}) (before the release)"
            )
        if self.t_s.size < 2:
            raise ValueError("the plan carries no samples to continue from")
        step = float(self.t_s[1] - self.t_s[0])
        starts = np.rint(frames.t_s[:-1] / step).astype(int)  # the sample at each frame's start
        if starts[-1] >= self.t_s.size or np.any(
            np.abs(self.t_s[starts] - frames.t_s[:-1]) > 0.25 * step
        ):
            raise ValueError("the plan's samples do not start every frame")
        i = starts[frame]
        request = self.request
        return PlanRequest(
            azimuth_deg=request.azimuth_deg,
            elevation_deg=request.elevation_deg,
            speed_mps=request.speed_mps if speed_mps is None else float(speed_mps),
            start_q_rad=tuple(float(x) for x in self.q_rad[i]),
            start_dq_rad_s=tuple(float(x) for x in self.dq_rad_s[i]),
            agility=request.agility,
            timeout_ms=timeout_ms,
            release_frames=frames.release_index - frame,
            warm_start_ddq_rad_s2=tuple(
                tuple(float(x) for x in self.ddq_rad_s2[k]) for k in starts[frame:]
            ),
        )

    def ball_carried(self) -> np.ndarray:
        """For each 1 ms sample, whether the arm still carries the ball (before the release).

        Compared with half a sample spacing of slack, so that times rounded on the way (the wire
        sends the samples as float32 by default) stay on their side of the release.
        """
        if self.release is None or self.t_s.size == 0:
            return np.zeros(self.t_s.size, dtype=bool)
        slack = 0.5 * float(np.median(np.diff(self.t_s))) if self.t_s.size > 1 else 0.0
        return np.asarray(self.t_s < self.release.t_s - slack)
