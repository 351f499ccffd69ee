"""Symbolic kinematics and dynamics in CasADi, built from any Pinocchio model.

PyPI's ``pin`` wheel has no ``pinocchio.casadi``, so this module re-derives what the planner needs
from the numbers inside a ``pinocchio.Model`` (joint placements, joint axes, inertias, frames):

* frame placement and frame velocity (``LOCAL``, ``WORLD``, ``LOCAL_WORLD_ALIGNED``),
* the classical acceleration of a frame's origin,
* inverse dynamics (RNEA, Featherstone's recursive Newton-Euler, in Pinocchio's conventions:
  spatial motion ``[linear; angular]``, quantities expressed in each joint's local frame),
* the joint-space inertia matrix and forward dynamics.

The model's ``armature`` (the motors' reflected rotor inertia, one entry per joint) is part of
the dynamics as in Pinocchio: RNEA adds ``armature * ddq``, so the mass matrix is
``M(q) + diag(armature)`` and forward dynamics solves with it.

Supported joints: revolute (``RX``, ``RY``, ``RZ``, unaligned) and prismatic (``PX``, ``PY``,
``PZ``, unaligned), i.e. every joint with ``nq == nv == 1``. Other joints raise
:class:`~throwopt.errors.ModelError`. Nothing here assumes a number of joints.

The expressions are CasADi ``SX`` (or ``MX``) built from plain Python recursion; wrap them in a
``casadi.Function`` (see :meth:`SymbolicModel.functions`) for evaluation or code generation.
Tested against Pinocchio on random states (``tests/test_symbolic.py``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from throwopt.errors import ModelError

__all__ = ["Reference", "SymbolicModel"]

Expr = Any  # a CasADi SX/MX expression


class Reference(str, Enum):
    """In which frame a frame velocity is expressed (as ``pinocchio.ReferenceFrame``)."""

    LOCAL = "local"
    WORLD = "world"
    LOCAL_WORLD_ALIGNED = "local_world_aligned"


@dataclass(frozen=True, slots=True)
class _Joint:
    parent: int
    rotation: np.ndarray  # placement of the joint in its parent (rotation)
    translation: np.ndarray  # ... and translation
    axis: np.ndarray  # unit axis in the joint frame
    is_revolute: bool
    mass: float
    com: np.ndarray  # centre of mass in the joint frame
    inertia_com: np.ndarray  # rotational inertia about the centre of mass, joint axes


@dataclass(frozen=True, slots=True)
class _Transform:
    """An SE(3) element ``x_parent = R x_child + p`` with CasADi entries."""

    R: Expr
    p: Expr

    def compose(self, other: _Transform) -> _Transform:
        return _Transform(self.R @ other.R, self.p + self.R @ other.p)

    def act_motion(self, v: Expr, w: Expr) -> tuple[Expr, Expr]:
        Rw = self.R @ w
        return self.R @ v + ca.cross(self.p, Rw), Rw

    def act_inv_motion(self, v: Expr, w: Expr) -> tuple[Expr, Expr]:
        Rt = self.R.T
        return Rt @ (v - ca.cross(self.p, w)), Rt @ w

    def act_force(self, f: Expr, n: Expr) -> tuple[Expr, Expr]:
        Rf = self.R @ f
        return Rf, ca.cross(self.p, Rf) + self.R @ n


def _axis_of(joint: Any) -> tuple[np.ndarray, bool]:
    name = joint.shortname()
    table = {
        "JointModelRX": ((1.0, 0.0, 0.0), True),
        "JointModelRY": ((0.0, 1.0, 0.0), True),
        "JointModelRZ": ((0.0, 0.0, 1.0), True),
        "JointModelPX": ((1.0, 0.0, 0.0), False),
        "JointModelPY": ((0.0, 1.0, 0.0), False),
        "JointModelPZ": ((0.0, 0.0, 1.0), False),
    }
    if name in table:
        axis, revolute = table[name]
        return np.array(axis), revolute
    if name in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
        raw = np.array(joint.extract().axis, dtype=float).reshape(3)
        unit: np.ndarray = raw / float(np.linalg.norm(raw))
        return unit, name == "JointModelRevoluteUnaligned"
    raise ModelError(
        f"joint type {name} is not supported by throwopt.robot.symbolic "
        "(only 1-DoF revolute and prismatic joints)"
    )


def _skew(a: Expr) -> Expr:
    return ca.vertcat(
        ca.horzcat(0, -a[2], a[1]),
        ca.horzcat(a[2], 0, -a[0]),
        ca.horzcat(-a[1], a[0], 0),
    )


class SymbolicModel:
    """CasADi expressions for one Pinocchio model.

    Args:
        pin_model: Any Pinocchio model whose joints are 1-DoF revolute or prismatic.
        gravity_mps2: Gravity vector in the base frame [m/s^2]; default: the model's.

    Raises:
        ModelError: a joint type is not supported.
    """

    def __init__(self, pin_model: pin.Model, gravity_mps2: Sequence[float] | None = None):
        self.nq = int(pin_model.nq)
        self.nv = int(pin_model.nv)
        if self.nq != self.nv:
            raise ModelError(f"nq={self.nq} != nv={self.nv}: only 1-DoF joints are supported")
        joints = []
        for i in range(1, pin_model.njoints):
            joint = pin_model.joints[i]
            if joint.nq != 1 or joint.nv != 1:
                raise ModelError(f"joint {pin_model.names[i]} has nq={joint.nq}: not supported")
            axis, revolute = _axis_of(joint)
            placement = pin_model.jointPlacements[i]
            inertia = pin_model.inertias[i]
            joints.append(
                _Joint(
                    parent=int(pin_model.parents[i]),
                    rotation=np.array(placement.rotation),
                    translation=np.array(placement.translation),
                    axis=axis,
                    is_revolute=revolute,
                    mass=float(inertia.mass),
                    com=np.array(inertia.lever),
                    inertia_com=np.array(inertia.inertia),
                )
            )
        self._joints = tuple(joints)
        armature = np.array(pin_model.armature, dtype=float).reshape(-1)
        if armature.size != self.nv or not np.all(np.isfinite(armature) & (armature >= 0)):
            raise ModelError(f"armature {armature.tolist()} must be {self.nv} finite numbers >= 0")
        self.armature_kgm2 = armature
        self._idx_q = [int(pin_model.joints[i].idx_q) for i in range(1, pin_model.njoints)]
        self._frames = {
            frame.name: (
                int(frame.parentJoint),
                np.array(frame.placement.rotation),
                np.array(frame.placement.translation),
            )
            for frame in pin_model.frames
        }
        self._frame_names = [frame.name for frame in pin_model.frames]
        g = np.array(
            pin_model.gravity.linear if gravity_mps2 is None else gravity_mps2, dtype=float
        )
        self.gravity_mps2 = g.reshape(3)

    # ------------------------------------------------------------------ kinematics
    def _frame_index(self, frame: str | int) -> tuple[int, np.ndarray, np.ndarray]:
        if isinstance(frame, (int, np.integer)):
            if not 0 <= int(frame) < len(self._frame_names):
                raise ModelError(f"frame id {frame} out of range [0, {len(self._frame_names)})")
            frame = self._frame_names[int(frame)]
        if frame not in self._frames:
            raise ModelError(f"frame {frame!r} is not in the model")
        return self._frames[frame]

    def _joint_transform(self, joint: _Joint, qi: Expr) -> _Transform:
        a = ca.DM(joint.axis)
        if joint.is_revolute:
            K = _skew(a)
            R_joint = ca.DM.eye(3) + ca.sin(qi) * K + (1 - ca.cos(qi)) * (K @ K)
            p_joint = ca.DM.zeros(3)
        else:
            R_joint = ca.DM.eye(3)
            p_joint = a * qi
        placement = _Transform(ca.DM(joint.rotation), ca.DM(joint.translation))
        return placement.compose(_Transform(R_joint, p_joint))

    def _motion_subspace(self, joint: _Joint) -> tuple[Expr, Expr]:
        a = ca.DM(joint.axis)
        zero = ca.DM.zeros(3)
        return (zero, a) if joint.is_revolute else (a, zero)

    def forward_kinematics(self, q: Expr) -> list[_Transform]:
        """Placements ``oMi`` of every joint frame (index 0 is the base)."""
        q = self._check(q, "q")
        placements = [_Transform(ca.DM.eye(3), ca.DM.zeros(3))]
        for i, joint in enumerate(self._joints):
            lMi = self._joint_transform(joint, q[self._idx_q[i]])
            placements.append(placements[joint.parent].compose(lMi))
        return placements

    def frame_placement(self, q: Expr, frame: str | int) -> tuple[Expr, Expr]:
        """``(R, p)`` of a frame in the base frame: ``x_base = R x_frame + p``."""
        parent, R_f, p_f = self._frame_index(frame)
        oMi = self.forward_kinematics(q)[parent]
        oMf = oMi.compose(_Transform(ca.DM(R_f), ca.DM(p_f)))
        return oMf.R, oMf.p

    def _velocities(
        self, q: Expr, dq: Expr
    ) -> tuple[list[_Transform], list[_Transform], list[tuple[Expr, Expr]]]:
        q = self._check(q, "q")
        dq = self._check(dq, "dq")
        local = []
        world = [_Transform(ca.DM.eye(3), ca.DM.zeros(3))]
        velocities: list[tuple[Expr, Expr]] = [(ca.DM.zeros(3), ca.DM.zeros(3))]
        for i, joint in enumerate(self._joints):
            lMi = self._joint_transform(joint, q[self._idx_q[i]])
            local.append(lMi)
            world.append(world[joint.parent].compose(lMi))
            vp, wp = velocities[joint.parent]
            v, w = lMi.act_inv_motion(vp, wp)
            Sv, Sw = self._motion_subspace(joint)
            velocities.append((v + Sv * dq[i], w + Sw * dq[i]))
        return local, world, velocities

    def frame_velocity(
        self,
        q: Expr,
        dq: Expr,
        frame: str | int,
        reference: Reference = Reference.LOCAL_WORLD_ALIGNED,
    ) -> tuple[Expr, Expr]:
        """Spatial velocity ``(linear, angular)`` of a frame, as ``pinocchio.getFrameVelocity``."""
        parent, R_f, p_f = self._frame_index(frame)
        _, world, velocities = self._velocities(q, dq)
        iMf = _Transform(ca.DM(R_f), ca.DM(p_f))
        v_i, w_i = velocities[parent]
        if reference == Reference.WORLD:
            return world[parent].act_motion(v_i, w_i)
        v_f, w_f = iMf.act_inv_motion(v_i, w_i)
        if reference == Reference.LOCAL:
            return v_f, w_f
        R_of = (world[parent].compose(iMf)).R
        return R_of @ v_f, R_of @ w_f

    def frame_classical_acceleration(self, q: Expr, dq: Expr, ddq: Expr, frame: str | int) -> Expr:
        """Classical (not spatial) linear acceleration of a frame's origin, base axes [m/s^2]."""
        parent, R_f, p_f = self._frame_index(frame)
        _, world, velocities, accelerations = self._accelerations(q, dq, ddq, gravity=False)
        iMf = _Transform(ca.DM(R_f), ca.DM(p_f))
        v_f, w_f = iMf.act_inv_motion(*velocities[parent])
        a_f, _ = iMf.act_inv_motion(*accelerations[parent])
        R_of = (world[parent].compose(iMf)).R
        return R_of @ (a_f + ca.cross(w_f, v_f))

    # ------------------------------------------------------------------ dynamics
    def _accelerations(
        self, q: Expr, dq: Expr, ddq: Expr, *, gravity: bool
    ) -> tuple[
        list[_Transform], list[_Transform], list[tuple[Expr, Expr]], list[tuple[Expr, Expr]]
    ]:
        local, world, velocities = self._velocities(q, dq)
        ddq = self._check(ddq, "ddq")
        a0 = ca.DM(-self.gravity_mps2) if gravity else ca.DM.zeros(3)
        accelerations: list[tuple[Expr, Expr]] = [(a0, ca.DM.zeros(3))]
        for i, joint in enumerate(self._joints):
            ap, alp = accelerations[joint.parent]
            a, al = local[i].act_inv_motion(ap, alp)
            Sv, Sw = self._motion_subspace(joint)
            v, w = velocities[i + 1]
            # a_i = X a_parent + S ddq + v_i x (S dq)
            jv, jw = Sv * dq[i], Sw * dq[i]
            cross_v = ca.cross(w, jv) + ca.cross(v, jw)
            cross_w = ca.cross(w, jw)
            accelerations.append((a + Sv * ddq[i] + cross_v, al + Sw * ddq[i] + cross_w))
        return local, world, velocities, accelerations

    def rnea(self, q: Expr, dq: Expr, ddq: Expr, *, gravity: bool = True) -> Expr:
        """Joint torques/forces ``tau = (M(q) + diag(armature)) ddq + C(q, dq) dq + g(q)`` (as
        ``pinocchio.rnea``)."""
        local, _, velocities, accelerations = self._accelerations(q, dq, ddq, gravity=gravity)
        n = len(self._joints)
        forces: list[list[Expr]] = []
        for i, joint in enumerate(self._joints):
            v, w = velocities[i + 1]
            a, al = accelerations[i + 1]
            m, c, Ic = joint.mass, ca.DM(joint.com), ca.DM(joint.inertia_com)
            # f = I a + v x* (I v)
            f_lin = m * (a - ca.cross(c, al))
            f_ang = Ic @ al + ca.cross(c, f_lin)
            h_lin = m * (v - ca.cross(c, w))
            h_ang = Ic @ w + ca.cross(c, h_lin)
            f_lin = f_lin + ca.cross(w, h_lin)
            f_ang = f_ang + ca.cross(w, h_ang) + ca.cross(v, h_lin)
            forces.append([f_lin, f_ang])
        tau: list[Expr] = [None] * n
        for i in range(n - 1, -1, -1):
            joint = self._joints[i]
            f_lin, f_ang = forces[i]
            Sv, Sw = self._motion_subspace(joint)
            tau[i] = ca.dot(Sv, f_lin) + ca.dot(Sw, f_ang)
            if self.armature_kgm2[i] != 0.0:
                tau[i] = tau[i] + float(self.armature_kgm2[i]) * ddq[i]
            if joint.parent > 0:
                pf, pn = local[i].act_force(f_lin, f_ang)
                forces[joint.parent - 1][0] = forces[joint.parent - 1][0] + pf
                forces[joint.parent - 1][1] = forces[joint.parent - 1][1] + pn
        return ca.vertcat(*tau)

    def mass_matrix(self, q: Expr) -> Expr:
        """Joint-space inertia ``M(q) + diag(armature)``, column by column from RNEA (no gravity,
        no velocity)."""
        zero = ca.DM.zeros(self.nv)
        columns = []
        for j in range(self.nv):
            e = ca.DM.zeros(self.nv)
            e[j] = 1.0
            columns.append(self.rnea(q, zero, e, gravity=False))
        return ca.horzcat(*columns)

    def forward_dynamics(self, q: Expr, dq: Expr, tau: Expr) -> Expr:
        """Joint accelerations ``ddq = M(q)^-1 (tau - h(q, dq))`` (as ``pinocchio.aba``)."""
        h = self.rnea(q, dq, ca.DM.zeros(self.nv))
        return ca.solve(self.mass_matrix(q), self._check(tau, "tau") - h)

    # ------------------------------------------------------------------ helpers
    def functions(self, frame: str | int | None = None) -> dict[str, ca.Function]:
        """CasADi functions ``rnea(q,dq,ddq)``, ``aba(q,dq,tau)``, ``mass(q)`` and, with a frame,
        ``placement(q) -> (R, p)`` and ``velocity(q,dq) -> (v, w)`` (local-world-aligned)."""
        q = ca.SX.sym("q", self.nq)
        dq = ca.SX.sym("dq", self.nv)
        ddq = ca.SX.sym("ddq", self.nv)
        tau = ca.SX.sym("tau", self.nv)
        out = {
            "rnea": ca.Function("rnea", [q, dq, ddq], [self.rnea(q, dq, ddq)]),
            "aba": ca.Function("aba", [q, dq, tau], [self.forward_dynamics(q, dq, tau)]),
            "mass": ca.Function("mass", [q], [self.mass_matrix(q)]),
        }
        if frame is not None:
            R, p = self.frame_placement(q, frame)
            v, w = self.frame_velocity(q, dq, frame)
            out["placement"] = ca.Function("placement", [q], [R, p])
            out["velocity"] = ca.Function("velocity", [q, dq], [v, w])
        return out

    def _check(self, x: Expr, what: str) -> Expr:
        shape = x.shape if hasattr(x, "shape") else (len(x), 1)
        size = shape[0] * shape[1] if len(shape) == 2 else shape[0]
        if size != self.nv:
            raise ModelError(f"{what} must have {self.nv} entries, got shape {shape}")
        return x
