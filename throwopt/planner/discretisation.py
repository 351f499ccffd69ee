"""One discretisation of the throw (one ``n_throw``): its SQP problem, its NLP solvers (fatrop
and IPOPT, built on first use and released when not used) and its last accepted solution."""

from __future__ import annotations

import threading
from typing import Any

import casadi as ca
import numpy as np

from throwopt.compiled import CompiledFunction
from throwopt.planner.config import PlannerConfig
from throwopt.planner.ocp import OcpSettings, ThrowOcp, build_ocp
from throwopt.planner.sqp import CondensedThrow
from throwopt.robot.model import RobotModel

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
