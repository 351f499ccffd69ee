"""A test double for the planner: valid plans built without an optimiser.

``make_double_plan`` builds a :class:`~throwopt.planner.result.Plan` the way the real planner's
contract describes it: MIT frames every 10 ms (setpoints half a period ahead on a quintic swing,
feed-forward torque from inverse dynamics), and 1 ms samples that are those frames executed on the
nominal model with Pinocchio's forward dynamics (the ball carried until the release). Plans built
here pass :mod:`throwopt.teleop.plancheck` but for their release's target (they do not aim:
:data:`NOT_AIMED_CHECK`); tests corrupt copies of them to exercise the rejections.

``DoublePlannerPort`` answers plan requests with such plans (or with a chosen status / latency),
standing in for ``throwopt.planner.Planner`` behind the client's planner port.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from throwopt.experiment.result import Experiment
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Frames, Plan, PlanStatus, Release
from throwopt.robot.model import RobotModel
from throwopt.teleop.plancheck import PlanCheckConfig

#: A throw-like swing: shoulder pitch up, external-to-internal yaw, elbow extension [rad].
DEFAULT_SWING_RAD = (1.2, 0.0, -1.2, -0.9)
#: Where the double's throws start when the request does not say [rad].
READY_Q_RAD = (1.6, 0.3, 1.2, 1.4)
#: The client's plan check for the double's plans: they do not aim at the request's target, so
#: the release's speed and direction are left out (``ClientConfig(plan_check=NOT_AIMED_CHECK)``).
NOT_AIMED_CHECK = PlanCheckConfig(
    release_speed_tolerance=None, release_direction_tolerance_deg=None, rim_depth_m=None
)


@dataclasses.dataclass(frozen=True)
class DoubleExperiment:
    """:func:`double_experiment`'s run: the experiment and every plan the double served."""

    model: RobotModel
    experiment: Experiment
    served: tuple[Plan, ...]


def _quintic(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = np.clip(s, 0.0, 1.0)
    return (
        10 * s**3 - 15 * s**4 + 6 * s**5,
        30 * s**2 - 60 * s**3 + 30 * s**4,
        60 * s - 180 * s**2 + 120 * s**3,
    )


def make_double_plan(
    model: RobotModel,
    request: PlanRequest | None = None,
    *,
    swing_rad: tuple[float, ...] = DEFAULT_SWING_RAD,
    swing_s: float = 0.30,
    settle_s: float = 0.20,
    release_fraction: float = 0.6,
    period_s: float = 0.01,
    kp_nm_rad: float = 40.0,
    kd_nm_s_rad: float = 1.5,
) -> Plan:
    """A plan swinging from the request's start by ``swing_rad`` in ``swing_s``, then at rest."""
    if request is None:
        request = PlanRequest(azimuth_deg=0.0, elevation_deg=10.0, speed_mps=5.0)
    if request.release_frames is not None:
        # a swing of its own cannot continue another plan: a re-plan fails, as a planner's may
        return Plan(
            status=PlanStatus.FAILED,
            message="the plan double does not re-plan",
            solve_time_ms=0.1,
            request=request,
            joint_names=model.joint_names,
            urdf=str(model.urdf_path),
            ball_frame=model.arm.ball_frame,
        )
    n = model.nv
    q0 = np.array(request.start_q_rad if request.start_q_rad is not None else READY_Q_RAD, float)
    dq0 = np.array(
        request.start_dq_rad_s if request.start_dq_rad_s is not None else np.zeros(n), float
    )
    swing = np.asarray(swing_rad, dtype=float)
    target = np.clip(q0 + swing, model.min_q_rad + 0.05, model.max_q_rad - 0.05)
    delta = target - q0
    duration_s = swing_s + settle_s
    count = round(duration_s / period_s) + 1
    frames_t = np.arange(count) * period_s
    # the initial velocity decays over the first 50 ms so the start state is honoured
    decay_s = 0.05

    def reference(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s, ds, dds = _quintic(t / swing_s)
        e = np.exp(-np.minimum(t, 10 * decay_s) / decay_s)
        q = q0 + np.outer(s, delta) + np.outer(decay_s * (1 - e), dq0)
        dq = np.outer(ds / swing_s, delta) + np.outer(e, dq0)
        ddq = np.outer(dds / swing_s**2, delta) - np.outer(e / decay_s, dq0)
        return q, dq, ddq

    loaded = model.loaded_model()
    loaded_data = loaded.createData()
    unloaded = model.pin_model
    unloaded_data = unloaded.createData()
    release_t_s = release_fraction * swing_s
    ahead_q, ahead_dq, _ = reference(frames_t + period_s / 2)
    mid_q, mid_dq, mid_ddq = reference(frames_t + period_s / 2)
    tau_ff = np.array(
        [
            pin.rnea(
                loaded if t < release_t_s else unloaded,
                loaded_data if t < release_t_s else unloaded_data,
                mid_q[k],
                mid_dq[k],
                mid_ddq[k],
            )
            for k, t in enumerate(frames_t)
        ]
    )
    tau_ff = np.clip(tau_ff, -0.8 * model.max_tau_nm, 0.8 * model.max_tau_nm)
    kp = np.full(n, kp_nm_rad)
    kd = np.full(n, kd_nm_s_rad)
    # execute the frames on the nominal model at 1 ms
    step_s = 0.001
    samples = round(duration_s / step_s) + 1
    q = q0.copy()
    dq = dq0.copy()
    t_out, q_out, dq_out, ddq_out, tau_out = [], [], [], [], []
    release_index = -1
    for i in range(samples):
        t = i * step_s
        k = min(int(np.floor(t / period_s + 1e-9)), count - 1)
        tau = kp * (ahead_q[k] - q) + kd * (ahead_dq[k] - dq) + tau_ff[k]
        tau = np.clip(tau, -model.max_tau_nm, model.max_tau_nm)
        is_loaded = t < release_t_s - 1e-12
        if not is_loaded and release_index < 0:
            release_index = i
        pm, pd = (loaded, loaded_data) if is_loaded else (unloaded, unloaded_data)
        ddq = np.array(pin.aba(pm, pd, q, dq, tau))
        t_out.append(t)
        q_out.append(q.copy())
        dq_out.append(dq.copy())
        ddq_out.append(ddq)
        tau_out.append(tau)
        dq = dq + ddq * step_s
        q = q + dq * step_s
    q_arr = np.array(q_out)
    dq_arr = np.array(dq_out)
    ball_p, ball_v, _ = model.ball_state(q_arr[release_index], dq_arr[release_index])
    release = Release(
        t_s=t_out[release_index],
        q_rad=q_arr[release_index],
        dq_rad_s=dq_arr[release_index],
        ball_position_m=ball_p,
        ball_velocity_mps=ball_v,
    )
    frames = Frames(
        period_s=period_s,
        t_s=frames_t,
        q_rad=ahead_q,
        dq_rad_s=ahead_dq,
        tau_ff_nm=tau_ff,
        kp_nm_rad=kp,
        kd_nm_s_rad=kd,
        release_index=int(np.ceil(release_t_s / period_s)),
    )
    return Plan(
        status=PlanStatus.OK,
        message="test double",
        solve_time_ms=0.1,
        request=dataclasses.replace(
            request, start_q_rad=tuple(q0.tolist()), start_dq_rad_s=tuple(dq0.tolist())
        ),
        joint_names=model.joint_names,
        urdf=str(model.urdf_path),
        ball_frame=model.arm.ball_frame,
        t_s=np.array(t_out),
        q_rad=q_arr,
        dq_rad_s=dq_arr,
        ddq_rad_s2=np.array(ddq_out),
        tau_nm=np.array(tau_out),
        release=release,
        frames=frames,
        solver="test-double",
    )


class DoublePlannerPort:
    """A planner port (``throwopt.teleop.plannerport.PlannerPort``) answering with :func:`make_double_plan`.

    Args:
        model: The model plans are built on.
        latency_s: How long after the request the answer arrives [s] (client clock).
        status: Status to answer with (a non-usable one carries no trajectory).
        corrupt: Optional function applied to each plan before it is returned.
    """

    def __init__(
        self,
        model: RobotModel,
        *,
        latency_s: float = 0.002,
        status: PlanStatus = PlanStatus.OK,
        corrupt=None,
        **plan_options,
    ) -> None:
        self.model = model
        self.latency_s = latency_s
        self.status = status
        self.corrupt = corrupt
        self.plan_options = plan_options
        self.requests: list[PlanRequest] = []
        self.submissions: list[tuple[float, float]] = []  # (now_s, deadline_s) of each request

    def submit(self, request: PlanRequest, *, now_s: float, deadline_s: float):
        from throwopt.teleop.plannerport import PlanReply

        self.requests.append(request)
        self.submissions.append((now_s, deadline_s))
        if self.status.is_usable:
            plan = make_double_plan(self.model, request, **self.plan_options)
            if self.corrupt is not None:
                plan = self.corrupt(plan)
        else:
            plan = Plan(
                status=self.status,
                message=f"test double answers {self.status.value}",
                solve_time_ms=0.1,
                request=request,
                joint_names=self.model.joint_names,
                urdf=str(self.model.urdf_path),
                ball_frame=self.model.arm.ball_frame,
            )
        return PlanReply.ready(plan, arrived_s=now_s + self.latency_s)
