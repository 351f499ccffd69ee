"""The fast path's point function in parts: each point of a throw needs only some of its outputs.

The point function (:func:`~throwopt.planner.condensed.point_function`) gives, at a state
``z = (q, dq, ddq)``, ``y = [tau_loaded; tau_free; v_ball; n_pocket; a_ball]`` and its Jacobian.
Of the ``3 N`` points of a throw (each frame's start, middle and end):

- a point while the arm *carries* the ball (before the release point) needs the torques with the
  ball (its torque rows and effort), the pocket normal and the ball's acceleration (the pocket-hold
  and push rows);
- a point of the *braking* (after the release point) needs the torques without the ball;
- only the release point itself needs every output (the ball's velocity, the normal, the
  separation, and the braking torques).

So the carried points and the braking points each get a function of their own outputs, in the
point function's layout (``ny`` outputs, the ``(ny, 3 nq)`` Jacobian), NaN where it computes
nothing; the compiled evaluation (:mod:`throwopt.planner.kernel`) calls them, and the whole
point function at the release point only. On the agile arm (4 joints) the parts cost 3854 and
1741 of the whole's 5563 instructions with their Jacobians, 680 and 292 of 945 without: an
evaluation of a 49-frame problem with its Jacobians 0.153 -> 0.078 ms, without them 0.040 ->
0.034 ms. The rows are the same, to rounding (``tests/test_planner_kernel.py`` holds them to
the numpy code, which evaluates the whole function at every point).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import casadi as ca

from throwopt.compiled import CompiledFunction, compile_function
from throwopt.robot.model import RobotModel
from throwopt.robot.symbolic import SymbolicModel

__all__ = [
    "BRAKING",
    "CARRIED",
    "PointParts",
    "compiled_point_parts",
    "part_functions",
    "point_outputs",
]

#: The outputs a carried point needs, as indices into ``point_outputs``'s five.
CARRIED = (0, 3, 4)
#: The outputs a braking point needs.
BRAKING = (1,)


def point_outputs(model: RobotModel) -> tuple[ca.SX, tuple[ca.SX, ...]]:
    """``z = [q; dq; ddq]`` and the point function's outputs as functions of it:
    ``(tau_loaded, tau_free, v_ball, n_pocket, a_ball)`` (base frame; the classical acceleration
    of the ball's centre; ``tau_loaded`` with the ball's mass)."""
    nq = model.nq
    z = ca.SX.sym("z", 3 * nq)
    q, dq, ddq = z[:nq], z[nq : 2 * nq], z[2 * nq :]
    loaded = SymbolicModel(model.loaded_model())
    free = SymbolicModel(model.pin_model)
    R, _ = free.frame_placement(q, model.ball_frame_id)
    v, _ = free.frame_velocity(q, dq, model.ball_frame_id)
    acc = free.frame_classical_acceleration(q, dq, ddq, model.ball_frame_id)
    n = R @ ca.DM(model.arm.pocket_normal_local)
    return z, (loaded.rnea(q, dq, ddq), free.rnea(q, dq, ddq), v, n, acc)


def part_functions(
    model: RobotModel, parts: tuple[int, ...], name: str
) -> tuple[ca.Function, ca.Function]:
    """``(z -> (y, dy/dz), z -> y)``: the point function's outputs ``parts`` (indices into
    :func:`point_outputs`'s) and their Jacobian, then those outputs alone, each in the point
    function's layout with NaN in the rows of the other outputs."""
    z, outputs = point_outputs(model)
    values, jacobians = [], []
    for i, output in enumerate(outputs):
        if i in parts:
            values.append(output)
            jacobians.append(ca.jacobian(output, z))
        else:
            values.append(ca.SX.nan(output.shape[0], 1))
            jacobians.append(ca.SX.nan(output.shape[0], z.shape[0]))
    y = ca.densify(ca.vertcat(*values))
    return (
        ca.Function(name, [z], [y, ca.densify(ca.vertcat(*jacobians))], ["z"], ["y", "dy_dz"]),
        ca.Function(f"{name}_value", [z], [y], ["z"], ["y"]),
    )


@dataclass(frozen=True, slots=True)
class PointParts:
    """The compiled parts of one model's point function (:func:`compiled_point_parts`).

    Attributes:
        carried, carried_value: The carried points' outputs with their Jacobian, and alone.
        braking, braking_value: The braking points' likewise.
    """

    carried: CompiledFunction
    carried_value: CompiledFunction
    braking: CompiledFunction
    braking_value: CompiledFunction


_LOCK = threading.Lock()
#: per model (by identity, the model kept referenced): its compiled parts, or None
_PARTS: dict[int, tuple[RobotModel, PointParts | None]] = {}


def compiled_point_parts(model: RobotModel) -> PointParts | None:
    """The point function's parts for ``model``, compiled (built once per model and process;
    the libraries are cached per machine by :func:`~throwopt.compiled.compile_function`), or
    ``None`` when they cannot be compiled (they would run no faster than the whole function in
    CasADi's virtual machine)."""
    with _LOCK:
        kept = _PARTS.get(id(model))
        if kept is not None and kept[0] is model:
            return kept[1]
        compiled = [
            compile_function(f)
            for parts, name in (
                (CARRIED, "throwopt_point_carried"),
                (BRAKING, "throwopt_point_braking"),
            )
            for f in part_functions(model, parts, name)
        ]
        built = (
            PointParts(*compiled)
            if all(f.compiled and f.library is not None for f in compiled)
            else None
        )
        _PARTS[id(model)] = (model, built)
        return built
