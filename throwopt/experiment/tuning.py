"""Offline tuning of the torque limits and the actuator choice (``notebooks/torque_limits.ipynb``).

The question: how fast can the arm release the ball, and at what effort, for given AK80 torque
limits and a given choice of AK80-6 (12 N m peak, 38.2 rad/s) or AK80-9 (18 N m, 25.64 rad/s) per
joint? The comparison used here is **TOPP-RA** (toppra): a time-optimal retiming of a fixed
geometric throw path (cocked pose -> release pose, a spline in joint space) under the same joint
torque limits (inverse dynamics with the ball in the head, Pinocchio RNEA) and velocity limits.
Along the path the reachable release speed is the largest path speed TOPP-RA can reach at the
path's end from rest; the ball speed follows from the ball frame's velocity there.

Everything is numeric and deterministic; the notebook only calls these functions and plots.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from types import ModuleType

import numpy as np
import pinocchio as pin

from throwopt.errors import ConfigError
from throwopt.robot.model import RobotModel

__all__ = [
    "ACTUATORS",
    "COCKED_Q_RAD",
    "RELEASE_Q_RAD",
    "ActuatorSpec",
    "Retiming",
    "actuator_choices",
    "limits_for",
    "retime_throw",
    "sweep_actuators",
    "sweep_torque_scale",
    "throw_path",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())


@dataclass(frozen=True, slots=True)
class ActuatorSpec:
    """One AK80 model at the output shaft: peak torque [N m] and top speed [rad/s]."""

    name: str
    max_tau_nm: float
    max_dq_rad_s: float


#: The two choices (the speeds are the URDF's limits for each model).
ACTUATORS: dict[str, ActuatorSpec] = {
    "AK80-6": ActuatorSpec("AK80-6", 12.0, 38.2),
    "AK80-9": ActuatorSpec("AK80-9", 18.0, 25.64),
}
#: The geometric throw path: cocked (arm up and back, elbow flexed) to release [rad].
COCKED_Q_RAD = (2.6, 0.3, 1.0, 1.9)
RELEASE_Q_RAD = (2.4, 0.2, 0.0, 0.6)


@dataclass(frozen=True, slots=True)
class Retiming:
    """A TOPP-RA retiming of the throw path.

    Attributes:
        max_tau_nm, max_dq_rad_s: The limits used, per joint [N m], [rad/s].
        duration_s: Time from rest at the cocked pose to the release at top speed [s].
        release_speed_mps: Ball speed at the release [m/s].
        release_velocity_mps: Ball velocity at the release (base frame) [m/s].
        effort: ``integral (tau / tau_max)^2 dt`` summed over joints [s].
        peak_torque_ratio: Largest |tau| / tau_max on the samples (<= 1 up to the grid).
        t_s, tau_nm: Samples of the retimed motion [s], [N m] (N, n).
    """

    max_tau_nm: np.ndarray
    max_dq_rad_s: np.ndarray
    duration_s: float
    release_speed_mps: float
    release_velocity_mps: np.ndarray
    effort: float
    peak_torque_ratio: float
    t_s: np.ndarray
    tau_nm: np.ndarray


def require_toppra() -> ModuleType:
    """The ``toppra`` module, or a :class:`ConfigError` saying how to install it: TOPP-RA is an
    optional extra (``pip install 'throwopt[tuning]'``), used only by offline tuning, the
    notebooks and the planner benchmark's baseline."""
    try:
        import toppra
    except ModuleNotFoundError as exc:
        raise ConfigError(
            "TOPP-RA is not installed: install the tuning extra (pip install 'throwopt[tuning]')"
        ) from exc
    return toppra


def throw_path(
    cocked_q_rad: Sequence[float] = COCKED_Q_RAD,
    release_q_rad: Sequence[float] = RELEASE_Q_RAD,
) -> object:
    """The geometric path: a cubic spline from the cocked pose to the release pose, s in [0, 1]."""
    ta = require_toppra()

    a = np.asarray(cocked_q_rad, dtype=float)
    b = np.asarray(release_q_rad, dtype=float)
    # a gently curved path: the elbow opens late (as in an overhand throw)
    s = np.linspace(0.0, 1.0, 5)
    shape = np.outer(s, np.ones(a.size))
    shape[:, 3] = s**2
    waypoints = a + shape * (b - a)
    return ta.SplineInterpolator(s, waypoints)


def limits_for(choice: Sequence[str], torque_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Torque [N m] and speed [rad/s] limits per joint for an actuator choice (names per joint)."""
    if not (math.isfinite(torque_scale) and torque_scale > 0):
        raise ConfigError(f"torque_scale={torque_scale} must be > 0")
    specs = []
    for index, name in enumerate(choice):
        if name not in ACTUATORS:
            raise ConfigError(
                f"joint {index}: actuator {name!r}; expected one of {list(ACTUATORS)}"
            )
        specs.append(ACTUATORS[name])
    tau = np.array([s.max_tau_nm for s in specs]) * torque_scale
    dq = np.array([s.max_dq_rad_s for s in specs])
    return tau, dq


def retime_throw(
    model: RobotModel,
    max_tau_nm: Sequence[float] | np.ndarray,
    max_dq_rad_s: Sequence[float] | np.ndarray,
    *,
    path: object | None = None,
    gridpoints: int = 200,
) -> Retiming:
    """Time-optimal retiming (TOPP-RA) of the throw path to the highest release speed.

    Args:
        model: The robot (its loaded model, with the ball, gives the inverse dynamics).
        max_tau_nm: Torque limit per joint [N m].
        max_dq_rad_s: Velocity limit per joint [rad/s].
        path: A toppra path (default :func:`throw_path`).
        gridpoints: TOPP-RA grid size.

    Raises:
        ConfigError: a limit that is not positive, or a path TOPP-RA cannot follow from rest.
    """
    require_toppra()
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    tau_max = np.asarray(max_tau_nm, dtype=float)
    dq_max = np.asarray(max_dq_rad_s, dtype=float)
    n = model.nv
    if tau_max.shape != (n,) or dq_max.shape != (n,) or np.any(tau_max <= 0) or np.any(dq_max <= 0):
        raise ConfigError(f"limits must be {n} positive values, got {tau_max} and {dq_max}")
    path = path if path is not None else throw_path()
    loaded = model.loaded_model()
    data = loaded.createData()

    def inverse_dynamics(q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        return np.array(pin.rnea(loaded, data, q, v, a))

    torque = constraint.JointTorqueConstraint(
        inverse_dynamics, np.column_stack([-tau_max, tau_max]), np.zeros(n)
    )
    velocity = constraint.JointVelocityConstraint(np.column_stack([-dq_max, dq_max]))
    grid = np.linspace(0.0, 1.0, gridpoints)
    instance = algo.TOPPRA(
        [velocity, torque], path, gridpoints=grid, parametrizer="ParametrizeConstAccel"
    )
    # the largest end speed reachable from rest: the reachable set's upper bound at the end
    reachable = instance.compute_reachable_sets(0.0, 0.0)
    if reachable is None or not np.all(np.isfinite(reachable[-1])):
        raise ConfigError("TOPP-RA: the throw path cannot be followed from rest under these limits")
    sd_end = math.sqrt(max(float(reachable[-1][1]), 0.0)) * (1.0 - 1e-6)
    trajectory = None
    for _ in range(5):  # the reachable bound is exact only up to the solver's tolerance
        trajectory = instance.compute_trajectory(0.0, sd_end)
        if trajectory is not None:
            break
        sd_end *= 0.995
    if trajectory is None:
        raise ConfigError("TOPP-RA found no parameterization for this end speed")
    duration = float(trajectory.duration)
    t = np.linspace(0.0, duration, 400)
    q = trajectory(t)
    dq = trajectory(t, 1)
    ddq = trajectory(t, 2)
    tau = np.array([inverse_dynamics(q[k], dq[k], ddq[k]) for k in range(t.size)])
    ratio = np.abs(tau) / tau_max
    effort = float(np.trapezoid(np.sum(ratio**2, axis=1), t))
    _, ball_velocity, _ = model.ball_state(q[-1], dq[-1])
    return Retiming(
        max_tau_nm=tau_max,
        max_dq_rad_s=dq_max,
        duration_s=duration,
        release_speed_mps=float(np.linalg.norm(ball_velocity)),
        release_velocity_mps=np.asarray(ball_velocity, dtype=float),
        effort=effort,
        peak_torque_ratio=float(ratio.max()),
        t_s=t,
        tau_nm=tau,
    )


def sweep_torque_scale(
    model: RobotModel, scales: Sequence[float], choice: Sequence[str] | None = None
) -> list[Retiming]:
    """:func:`retime_throw` with the torque limits scaled by each of ``scales``."""
    choice = tuple(choice) if choice is not None else tuple(a or "AK80-9" for a in model.actuators)
    out = []
    for scale in scales:
        tau, dq = limits_for(choice, scale)
        out.append(retime_throw(model, tau, dq))
    return out


def actuator_choices(n: int = 4) -> list[tuple[str, ...]]:
    """Every AK80-6/AK80-9 assignment to ``n`` joints (2^n of them)."""
    return [tuple(c) for c in itertools.product(("AK80-6", "AK80-9"), repeat=n)]


def sweep_actuators(
    model: RobotModel, choices: Sequence[Sequence[str]] | None = None
) -> dict[tuple[str, ...], Retiming]:
    """:func:`retime_throw` for each actuator assignment (default: all 16)."""
    choices = choices if choices is not None else actuator_choices(model.nv)
    out = {}
    for choice in choices:
        tau, dq = limits_for(choice)
        out[tuple(choice)] = retime_throw(model, tau, dq)
    return out
