"""Building the throw's optimal-control problem (separate from solving it, so that tests can inspect it).

**Decision variables.** One stage per control frame (``period_s`` = 10 ms, the CAN period):
states ``x_k = (q_k, dq_k)`` at the frame boundaries ``t_k = k h`` and, per frame, a constant
joint acceleration ``a_k``. The arm is fully actuated, so the joint motion is the decision and the
torque follows from inverse dynamics: within frame ``k`` the motion is the exact quadratic
``q(t_k + s) = q_k + s dq_k + s^2/2 a_k`` and its torque ``tau(s) = RNEA(q(s), dq(s), a_k)``
(Pinocchio's RNEA re-derived in CasADi, :mod:`throwopt.robot.symbolic`). Dynamics are thus linear and
exact, the expensive part is only RNEA, and the problem has the stage-wise structure that
fatrop exploits.

**Phases.** Stages ``0..R-1`` carry the ball (the model with the ball's mass, see
``RobotModel.loaded_model``); the release is at node ``R = n_throw``, a frame boundary: there the
acceleration switches from pushing the ball to braking, so the pocket lets the ball go exactly
then (the head model of :mod:`throwopt.sim.head` releases the ball the moment the head brakes along
the pocket normal). Stages ``R..N-1`` brake the free arm to rest.

**Constraints.**

* ``x_0`` = the requested start state (a parameter, so warm starts across requests work);
* every node after the start: joint limits less a margin, ``|dq| <= dq_margin dq_max``;
* every frame, at its start, middle and end: ``|tau| <= tau_margin tau_max`` (the 1 ms samples
  are re-checked against the full limits afterwards);
* release node: the ball velocity equals the target vector (3 equations), the pocket normal lies
  along the target (2 equations, and ``n . d >= 0.5`` to pick the right side);
* while the ball is carried, at the start of every frame: the pocket pulls away from the ball
  by at most ``hold_max`` (``(a_ball - g) . n >= -hold_max``), so it does not leave early;
* the head's physics around the release: at the end of the last pushing frame the pocket still
  pushes, ``(a_ball - g) . d >= push_min``; at the start of the first braking frame it pulls away
  faster than the net can hold the ball, ``(a_ball - g) . d <= -separation_min``;
* last node: at rest.

**Cost** (weights in :class:`OcpWeights`, dimensionless): effort ``sum h |tau_mid / tau_max|^2``,
a small velocity term before the release (no needless swinging: smoothness), and a strong one
after it (stop quickly). The "agility" setting chooses ``n_throw`` (see :mod:`throwopt.planner.solver`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from throwopt.robot.config import GRAVITY_MPS2
from throwopt.robot.model import RobotModel
from throwopt.robot.symbolic import SymbolicModel

__all__ = [
    "OcpLayout",
    "OcpSettings",
    "OcpWeights",
    "ThrowOcp",
    "build_ocp",
    "direction_basis",
    "model_functions",
]


@dataclass(frozen=True, slots=True)
class OcpWeights:
    """Cost weights (torques over their limits, velocities over theirs).

    Attributes:
        effort: on ``sum_k h |tau(t_k + h/2) / tau_max|^2``.
        throw_velocity: on ``sum_k h |dq_k / dq_max|^2`` before the release (smoothness).
        brake_velocity: on ``sum_k h |dq_k / dq_max|^2`` after the release (stop quickly).
    """

    effort: float = 1.0
    throw_velocity: float = 0.05
    brake_velocity: float = 20.0


@dataclass(frozen=True, slots=True)
class OcpSettings:
    """Discretisation and margins.

    Attributes:
        period_s: Control period [s] (the CAN frame period).
        n_throw: Frames from the start to the release.
        n_brake: Frames from the release to rest.
        tau_margin: Fraction of the torque limit the plan may use at its check points.
        dq_margin: Fraction of the velocity limit the nodes may use.
        q_margin_rad: Distance kept from the joint limits [rad].
        push_min_mps2: Minimum push of the pocket on the ball just before the release [m/s^2].
        hold_max_mps2: Largest pull-away of the pocket from the ball while it carries it
            [m/s^2] (the net holds up to 2 g; the ball must not leave early).
        hold_every_point: Bound the pull-away at the start, middle and end of every carried
            frame (up to the middle of the last one; its end is the push before the release),
            not only at the frames' starts. With starts only, a plan from a mid-throw start
            pulled away at 3.2 g at a frame's end, and the ball left the head 90 ms early.
        separation_min_mps2: Minimum pull-away of the pocket just after the release [m/s^2]
            (above the net's hold, ``F_hold / m_ball`` = 2 g by default).
    """

    period_s: float = 0.01
    n_throw: int = 25
    n_brake: int = 25
    tau_margin: float = 0.97
    dq_margin: float = 0.97
    q_margin_rad: float = 0.02
    push_min_mps2: float = 5.0
    hold_max_mps2: float = 10.0
    separation_min_mps2: float = 40.0
    hold_every_point: bool = True
    weights: OcpWeights = field(default_factory=OcpWeights)

    @property
    def n_frames(self) -> int:
        return self.n_throw + self.n_brake


@dataclass(frozen=True, slots=True)
class OcpLayout:
    """Where each stage's variables sit in the flat decision vector ``[x0 u0 x1 u1 ... xN]``."""

    nx: int
    nu: int
    n_frames: int

    def x_slice(self, k: int) -> slice:
        start = k * (self.nx + self.nu)
        return slice(start, start + self.nx)

    def u_slice(self, k: int) -> slice:
        start = k * (self.nx + self.nu) + self.nx
        return slice(start, start + self.nu)

    @property
    def size(self) -> int:
        return self.n_frames * (self.nx + self.nu) + self.nx

    def pack(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        w = np.zeros(self.size)
        for k in range(self.n_frames + 1):
            w[self.x_slice(k)] = X[k]
            if k < self.n_frames:
                w[self.u_slice(k)] = U[k]
        return w

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = np.asarray(w, dtype=float).reshape(-1)
        X = np.array([w[self.x_slice(k)] for k in range(self.n_frames + 1)])
        U = np.array([w[self.u_slice(k)] for k in range(self.n_frames)])
        return X, U


def model_functions(model: RobotModel) -> dict[str, ca.Function]:
    """CasADi functions of the model: ``rnea_loaded``/``rnea_free(q, dq, ddq)`` and
    ``ball(q, dq, ddq) -> (p, v, a, n)`` (ball position, velocity,
    classical acceleration and pocket normal, base frame)."""
    nq = model.nq
    q, dq, ddq = ca.SX.sym("q", nq), ca.SX.sym("dq", nq), ca.SX.sym("ddq", nq)
    out: dict[str, ca.Function] = {}
    for name, pin_model in (("loaded", model.loaded_model()), ("free", model.pin_model)):
        sym = SymbolicModel(pin_model)
        out[f"rnea_{name}"] = ca.Function(f"rnea_{name}", [q, dq, ddq], [sym.rnea(q, dq, ddq)])
    sym = SymbolicModel(model.pin_model)
    R, p = sym.frame_placement(q, model.ball_frame_id)
    v, _ = sym.frame_velocity(q, dq, model.ball_frame_id)
    a = sym.frame_classical_acceleration(q, dq, ddq, model.ball_frame_id)
    n = R @ ca.DM(model.arm.pocket_normal_local)
    out["ball"] = ca.Function("ball", [q, dq, ddq], [p, v, a, n])
    return out


@dataclass(frozen=True)
class ThrowOcp:
    """A built problem: the NLP, its bounds and structure, and how to read a solution.

    Parameters ``p`` = ``[x_start (2n), target velocity (3), e1 (3), e2 (3)]`` where ``e1, e2``
    complete the target direction to an orthonormal basis (:func:`direction_basis`).
    """

    nlp: dict
    lbg: np.ndarray
    ubg: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    equality: list[bool]
    layout: OcpLayout
    settings: OcpSettings
    nx_per_stage: list[int]
    nu_per_stage: list[int]
    ng_per_stage: list[int]

    @property
    def n_params(self) -> int:
        return int(self.nlp["p"].shape[0])


def direction_basis(v_target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing ``v_target``'s direction to an orthonormal basis
    (``e1`` horizontal, ``e2 = d x e1``)."""
    d = np.asarray(v_target, dtype=float) / np.linalg.norm(v_target)
    horizontal = np.array([-d[1], d[0], 0.0])
    if np.linalg.norm(horizontal) < 1e-9:
        horizontal = np.array([0.0, 1.0, 0.0])
    e1 = horizontal / np.linalg.norm(horizontal)
    # d x e1, written out: np.cross costs ~15 us, and the SQP asks once per solve
    e2 = np.array(
        [d[1] * e1[2] - d[2] * e1[1], d[2] * e1[0] - d[0] * e1[2], d[0] * e1[1] - d[1] * e1[0]]
    )
    return e1, e2


def frame_motion(x, a, s: float, nq: int):  # type: ignore[no-untyped-def]
    """State ``s`` seconds into a frame that starts at ``x`` with constant acceleration ``a``."""
    q, dq = x[:nq], x[nq:]
    return q + s * dq + (s * s / 2) * a, dq + s * a


def build_ocp(
    model: RobotModel,
    settings: OcpSettings,
    functions: dict[str, ca.Function] | None = None,
    *,
    symbol: Any = ca.MX,
) -> ThrowOcp:
    """Build the throw NLP for one discretisation. Inspectable: see :class:`ThrowOcp`.

    With ``symbol=ca.MX`` (default) the stage functions stay calls (small generated code, fast to
    compile); with ``ca.SX`` everything is inlined (faster in CasADi's virtual machine).
    """
    fns = functions or model_functions(model)
    nq = model.nq
    nx, nu = 2 * nq, nq
    N, R = settings.n_frames, settings.n_throw
    if not (1 <= R < N):
        raise ValueError(f"n_throw={R} must be in [1, {N - 1}]")
    h = settings.period_s
    layout = OcpLayout(nx=nx, nu=nu, n_frames=N)
    tau_max = np.asarray(model.max_tau_nm) * settings.tau_margin
    dq_max = np.asarray(model.max_dq_rad_s) * settings.dq_margin
    q_lo = np.asarray(model.min_q_rad) + settings.q_margin_rad
    q_hi = np.asarray(model.max_q_rad) - settings.q_margin_rad
    gravity = ca.DM([0.0, 0.0, -GRAVITY_MPS2])
    w = settings.weights
    inv_tau = 1.0 / np.asarray(model.max_tau_nm)
    inv_dq = 1.0 / np.asarray(model.max_dq_rad_s)

    P = symbol.sym("p", nx + 9)
    x_start, v_target, e1, e2 = P[:nx], P[nx : nx + 3], P[nx + 3 : nx + 6], P[nx + 6 : nx + 9]
    d = v_target / ca.norm_2(v_target)
    X = [symbol.sym(f"x{k}", nx) for k in range(N + 1)]
    U = [symbol.sym(f"u{k}", nu) for k in range(N)]
    w_vars: list = []
    g: list = []
    lbg: list[float] = []
    ubg: list[float] = []
    ng_per_stage: list[int] = []
    cost = symbol(0)

    def add(expr: ca.MX | ca.SX, lo: object, hi: object) -> None:
        size = expr.shape[0]
        g.append(expr)
        lbg.extend(np.broadcast_to(np.asarray(lo, dtype=float), (size,)).tolist())
        ubg.extend(np.broadcast_to(np.asarray(hi, dtype=float), (size,)).tolist())

    ball = fns["ball"]
    for k in range(N + 1):
        xk = X[k]
        qk, dqk = xk[:nq], xk[nq:]
        w_vars.append(xk)
        before = len(lbg)
        if k < N:
            ak = U[k]
            w_vars.append(ak)
            q_end, dq_end = frame_motion(xk, ak, h, nq)
            add(X[k + 1] - ca.vertcat(q_end, dq_end), 0.0, 0.0)  # dynamics first, as fatrop wants
        if k == 0:
            add(xk - x_start, 0.0, 0.0)
        else:
            add(qk, q_lo, q_hi)
            add(dqk, -dq_max, dq_max)
        if k < N:
            rnea = fns["rnea_loaded"] if k < R else fns["rnea_free"]
            q_mid, dq_mid = frame_motion(xk, ak, h / 2, nq)
            tau_start = rnea(qk, dqk, ak)
            tau_mid = rnea(q_mid, dq_mid, ak)
            tau_end = rnea(q_end, dq_end, ak)
            add(ca.vertcat(tau_start, tau_mid, tau_end), np.tile(-tau_max, 3), np.tile(tau_max, 3))
            cost += w.effort * h * ca.sumsqr(tau_mid * inv_tau)
            weight = w.throw_velocity if k < R else w.brake_velocity
            cost += weight * h * ca.sumsqr(dqk * inv_dq)
        if k < R:
            # while the ball is carried the net keeps it: the pocket never pulls away from it
            # harder than ``hold_max_mps2`` (below the net's retention, 2 g)
            points = [(qk, dqk)] if k < R - 1 else []
            if settings.hold_every_point:
                points = [(qk, dqk), (q_mid, dq_mid)] + ([(q_end, dq_end)] if k < R - 1 else [])
            for q_p, dq_p in points:
                _, _, acc, n = ball(q_p, dq_p, ak)
                add(ca.dot(acc - gravity, n), -settings.hold_max_mps2, ca.inf)
        if k == R - 1:
            _, _, acc, _ = ball(q_end, dq_end, ak)
            add(ca.dot(acc - gravity, d), settings.push_min_mps2, ca.inf)
        if k == R:
            _, v, acc, n = ball(qk, dqk, ak)
            add(v - v_target, 0.0, 0.0)
            add(ca.vertcat(ca.dot(n, e1), ca.dot(n, e2)), 0.0, 0.0)
            add(ca.dot(n, d), 0.5, ca.inf)
            add(ca.dot(acc - gravity, d), -ca.inf, -settings.separation_min_mps2)
        if k == N:
            add(dqk, 0.0, 0.0)
            add(qk, q_lo, q_hi)
        # fatrop counts the dynamics gaps apart from the stage's other constraints
        ng_per_stage.append(len(lbg) - before - (nx if k < N else 0))

    lbg_arr, ubg_arr = np.array(lbg), np.array(ubg)
    nlp = {"x": ca.vertcat(*w_vars), "f": cost, "g": ca.vertcat(*g), "p": P}
    big = 1e4
    return ThrowOcp(
        nlp=nlp,
        lbg=lbg_arr,
        ubg=ubg_arr,
        lbx=-big * np.ones(layout.size),
        ubx=big * np.ones(layout.size),
        equality=(lbg_arr == ubg_arr).tolist(),
        layout=layout,
        settings=settings,
        nx_per_stage=[nx] * (N + 1),
        nu_per_stage=[nu] * N + [0],
        ng_per_stage=ng_per_stage,
    )
