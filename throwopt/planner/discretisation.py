"""One discretisation of the throw (one ``n_throw``): its SQP problem, its NLP solvers (fatrop
and IPOPT, built on first use and released when not used) and its last accepted solution."""

from __future__ import annotations

import logging
import threading
from typing import Any

import casadi as ca
import numpy as np

from throwopt.compiled import CompiledFunction
from throwopt.planner.config import PlannerConfig
from throwopt.planner.ocp import OcpSettings, ThrowOcp, build_ocp, direction_basis
from throwopt.planner.sqp import CondensedThrow
from throwopt.planner.warmstart import adapt_to_start
from throwopt.robot.model import RobotModel

logger = logging.getLogger(__name__)

__all__ = ["BUILD_LOCK", "Discretisation"]

#: Building CasADi expressions and solvers is not thread-safe (concurrent construction in two
#: planner threads crashed the planner service): every planner builds under this lock. Solving
#: with solvers already built runs in parallel.
BUILD_LOCK = threading.Lock()


class Discretisation:
    """One discretisation (one ``n_throw``): its SQP problem, its NLP solvers (built on first
    use) and its last accepted solution (a warm start)."""

    def __init__(
        self,
        model: RobotModel,
        settings: OcpSettings,
        functions: dict,
        point: CompiledFunction,
        config: PlannerConfig,
        point_value: CompiledFunction | None = None,
    ):
        self.model = model
        self.settings = settings
        self._functions = functions
        self._max_iterations = config.max_iterations
        with BUILD_LOCK:
            self.sqp = CondensedThrow(model, settings, point, config.sqp, point_value)
        self._ocp: ThrowOcp | None = None
        self._fast: ca.Function | None = None
        self._fallback: ca.Function | None = None
        #: last accepted solution: node states (N + 1, 2 nq), accelerations (N, nq)
        self.last: tuple[np.ndarray, np.ndarray] | None = None
        self.last_lam_g: np.ndarray | None = None

    @property
    def ocp(self) -> ThrowOcp:
        if self._ocp is None:
            with BUILD_LOCK:
                self._ocp = build_ocp(self.model, self.settings, self._functions)
        return self._ocp

    def fast(self) -> ca.Function:
        if self._fast is None:
            ocp = self.ocp
            with BUILD_LOCK:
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
            with BUILD_LOCK:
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

    def initial_guess(self, x0: np.ndarray) -> np.ndarray:
        """The NLP's cold start from ``x0``: the start velocity braked exponentially (time
        constant 0.1 s), then standing still, packed as the NLP's unknowns."""
        N = self.settings.n_frames
        nq = self.model.nq
        h = self.settings.period_s
        brake_s = 0.1
        U = np.zeros((N, nq))
        dq = np.array(x0[nq:], dtype=float)
        for k in range(N):
            U[k] = -dq / brake_s
            dq = dq + h * U[k]
        X = self.sqp.rollout(U, x0)
        return self.ocp.layout.pack(X, U)

    def solve_nlp(
        self, method: str, x0: np.ndarray, v_target: np.ndarray, *, adapt_frames: int
    ) -> tuple[np.ndarray, np.ndarray, int, bool, str]:
        """Solve the NLP from the start state ``x0`` for the release velocity ``v_target``
        [m/s] with ``method``: ``"ipopt"`` from a cold start (:meth:`initial_guess`), else
        fatrop from the last solution bent onto ``x0`` over ``adapt_frames`` frames.
        ``(X, A, iterations, converged, detail)``; the states are the exact roll-out of the
        accelerations, the last frame ending exactly at rest."""
        ocp = self.ocp
        nq = self.model.nq
        e1, e2 = direction_basis(v_target)
        params = np.concatenate([x0[:nq], x0[nq:], v_target, e1, e2])
        if method == "ipopt":
            solver = self.fallback()
            args: dict = {"x0": self.initial_guess(x0)}
        else:
            solver = self.fast()
            if self.last is not None:
                X, A = self.last
                frames = min(adapt_frames, self.settings.n_throw - 2)
                A = adapt_to_start(A, X[0], x0, self.settings.period_s, frames)
                args = {"x0": ocp.layout.pack(self.sqp.rollout(A, x0), A)}
            else:
                args = {"x0": self.initial_guess(x0)}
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
        A[-1] -= self.sqp.rollout(A, x0)[-1, nq:] / self.settings.period_s
        return self.sqp.rollout(A, x0), A, iterations, ok, ""
