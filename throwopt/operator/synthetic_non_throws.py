"""Synthetic motions that must not trigger the detector (:func:`synthesize_non_throw`).

Each starts, as a throw does, with ``still_s`` of the arm hanging still, then:

* ``slow_reach``: a reach forward to shoulder height over 1 s and back;
* ``underhand_swing``: a swing back and an underhand swing forward (0.3 s);
* ``raise_arm``: the arm raised overhead in 0.6 s and lowered;
* ``wave``: the hand raised, waving at 1.5-3 Hz;
* ``fast_wave``: the hand raised higher (in 1 s), waving hard at 3-4.5 Hz for 2 s (the forearm
  swings +-0.8 rad about the upper arm and the elbow +-0.4 rad: the hand reaches about 4-6 m/s,
  faster than a gentle toss), and lowered;
* ``shelf_reach``: a reach up and forward to a high shelf in 1.0-1.4 s (the hand ends 0.4 m
  above and 0.4 m in front of the shoulder, peaking at about 2-2.5 m/s), held, and lowered;
* ``head_scratch``: the hand brought behind the head (above the shoulder, behind the elbow) in
  1.6 s, scratching with small 4-6 Hz movements of the elbow and forearm for 1.5 s, and lowered
  in 1.8 s (the hand peaks at about 2 m/s);
* ``rehearsal``: the whole throwing motion (:func:`~throwopt.operator.synthetic_throw.
  synthesize_throw`) done slowly, the hand peaking at 0.6-1.4 m/s, below
  :data:`~throwopt.operator.synthetic_specs.REHEARSAL_MAX_SPEED_MPS`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from throwopt.operator.synthetic_motion import JointPath, joint_path, sample
from throwopt.operator.synthetic_specs import (
    ALL_NON_THROW_KINDS,
    REHEARSAL_MAX_SPEED_MPS,
    OperatorSpec,
    SyntheticRecording,
    ThrowSpec,
)
from throwopt.operator.synthetic_throw import synthesize_throw

__all__ = ["synthesize_non_throw"]


def _waving(
    base: JointPath,
    t1: float,
    window_s: tuple[float, float],
    frequency_hz: float,
    yaw: float,
    elbow: float,
) -> JointPath:
    """``base`` with the yaw and elbow oscillating (amplitudes [rad]) at ``frequency_hz``
    between ``t1 + window_s[0]`` and ``t1 + window_s[1]`` [s]."""
    begin, end = window_s

    def q_of_t(t: np.ndarray) -> np.ndarray:
        q = base(t)
        # a smooth envelope (sin^2 ramps of 0.25 s): an abrupt stop would jump the joints
        # (an unphysical hand spike)
        ramp = np.clip(np.minimum(t - t1 - begin, t1 + end - t) / 0.25, 0.0, 1.0)
        on = np.sin(0.5 * math.pi * ramp) ** 2
        phase = 2.0 * math.pi * frequency_hz * (t - t1 - begin)
        q[:, 2] += on * yaw * np.sin(phase)
        q[:, 3] += on * elbow * np.sin(phase)
        return q

    return q_of_t


def synthesize_non_throw(
    kind: str,
    operator: OperatorSpec,
    rng: np.random.Generator,
    *,
    azimuth_deg: float = 0.0,
    style: ThrowSpec | None = None,
) -> SyntheticRecording:
    """One motion of ``kind`` (:data:`~throwopt.operator.synthetic_specs.ALL_NON_THROW_KINDS`)
    that must not trigger the detector, turned by ``azimuth_deg`` [deg] about the vertical.

    ``style``: for ``"rehearsal"``, the throw rehearsed (its speed is replaced by a rehearsal's;
    default: :class:`ThrowSpec` turned by ``azimuth_deg``).

    Raises:
        ValueError: an unknown ``kind``.
    """
    hanging = np.zeros(4)
    t1 = operator.still_s + 0.2
    q_of_t: JointPath
    if kind == "rehearsal":
        speed = float(rng.uniform(0.6, 1.4))
        spec = dataclasses.replace(
            style or ThrowSpec(azimuth_deg=azimuth_deg), peak_speed_mps=speed
        )
        made = synthesize_throw(spec, operator, rng)
        if made.truth is not None and made.truth.peak_speed_mps >= REHEARSAL_MAX_SPEED_MPS:
            raise ValueError(
                f"rehearsal peaked at {made.truth.peak_speed_mps:.2f} m/s, not below "
                f"{REHEARSAL_MAX_SPEED_MPS} m/s"
            )
        return SyntheticRecording(made.recording, kind, operator, spec)
    if kind == "slow_reach":
        reach = np.array([1.4, 0.1, 0.0, 0.4])
        q_of_t = joint_path([(t1, 1.0, hanging, reach), (t1 + 1.5, 1.0, reach, hanging)])
        end_s = t1 + 2.8
    elif kind == "underhand_swing":
        back = np.array([-0.9, 0.1, 0.0, 0.3])
        front = np.array([1.3, 0.1, 0.0, 0.4])
        q_of_t = joint_path(
            [
                (t1, 0.6, hanging, back),
                (t1 + 0.7, 0.3, back, front),
                (t1 + 1.1, 0.8, front, hanging),
            ]
        )
        end_s = t1 + 2.2
    elif kind == "raise_arm":
        up = np.array([2.9, 0.2, 0.0, 0.2])
        q_of_t = joint_path([(t1, 0.6, hanging, up), (t1 + 1.0, 0.8, up, hanging)])
        end_s = t1 + 2.2
    elif kind == "wave":
        raised = np.array([2.4, 0.4, 0.0, 1.2])
        base = joint_path([(t1, 0.6, hanging, raised), (t1 + 2.8, 1.0, raised, hanging)])
        frequency_hz = rng.uniform(1.5, 3.0)
        q_of_t = _waving(base, t1, (0.7, 2.7), frequency_hz, 0.6, 0.3)
        end_s = t1 + 4.2
    elif kind == "fast_wave":
        raised = np.array([2.6, 0.3, 0.0, 1.1])
        base = joint_path([(t1, 1.0, hanging, raised), (t1 + 3.2, 1.3, raised, hanging)])
        frequency_hz = rng.uniform(3.0, 4.5)
        q_of_t = _waving(base, t1, (1.1, 3.1), frequency_hz, 0.8, 0.4)
        end_s = t1 + 4.8
    elif kind == "shelf_reach":
        shelf = np.array([2.2, 0.15, 0.0, 0.35])
        reach_s = float(rng.uniform(1.0, 1.4))
        q_of_t = joint_path(
            [(t1, reach_s, hanging, shelf), (t1 + reach_s + 0.6, 1.3, shelf, hanging)]
        )
        end_s = t1 + reach_s + 2.2
    elif kind == "head_scratch":
        behind_head = np.array([2.6, 0.2, -0.5, 2.1])
        base = joint_path([(t1, 1.6, hanging, behind_head), (t1 + 3.3, 1.8, behind_head, hanging)])
        frequency_hz = rng.uniform(4.0, 6.0)
        q_of_t = _waving(base, t1, (1.7, 3.2), frequency_hz, 0.2, 0.15)
        end_s = t1 + 5.4
    else:
        raise ValueError(f"unknown non-throw kind {kind!r}; expected one of {ALL_NON_THROW_KINDS}")
    recording = sample(q_of_t, end_s, operator, math.radians(azimuth_deg), rng, kind)
    return SyntheticRecording(recording, kind, operator)
