"""Start rule 5 of the throw detector (:mod:`throwopt.operator.intent`): below
``DetectorConfig.max_forearm_only_speed_mps`` of hand speed, the whole arm moves (a throw
swings the whole arm; a wave, a head scratch or an arm let down moves the forearm about a still
elbow, or lets the hand fall)."""

from __future__ import annotations

import math

from throwopt.operator.config import DetectorConfig
from throwopt.operator.ring import SampleRing

__all__ = ["is_arm_swinging"]


def is_arm_swinging(
    cfg: DetectorConfig, arm: SampleRing, t: float, hand_speed: float, hand_vz: float
) -> bool:
    """Start rule 5 of ``cfg`` on the arm ring ``arm`` at ``t`` [s], for a hand slower than
    ``max_forearm_only_speed_mps``: the elbow moves at least ``min_elbow_speed_fraction`` of the
    hand's speed (its displacement over the last ``elbow_speed_window_s`` of arm samples; a
    throw swings the whole arm, a wave or a scratch moves the forearm about a still elbow), and
    the hand does not fall faster than ``max_descent_fraction`` of its speed (a raised arm let
    down)."""
    if hand_speed >= cfg.max_forearm_only_speed_mps:
        return True
    if hand_vz < -cfg.max_descent_fraction * hand_speed:
        return False
    if cfg.min_elbow_speed_fraction <= 0.0:
        return True
    count = arm.count
    if count < 2:
        return False
    cols = arm.columns
    times = cols[0]
    capacity = arm.capacity
    i0 = (arm.head - 1) % capacity  # arm.index(0), inline as the loop's
    t0 = times[i0]
    if t - t0 > cfg.max_marker_hold_s:
        return False
    window = cfg.elbow_speed_window_s
    for age in range(1, count):
        i = (i0 - age) % capacity
        dt = t0 - times[i]
        if dt >= window:
            if dt > 3.0 * window:
                return False
            dx = cols[4][i0] - cols[4][i]
            dy = cols[5][i0] - cols[5][i]
            dz = cols[6][i0] - cols[6][i]
            elbow_speed = math.sqrt(dx * dx + dy * dy + dz * dz) / dt
            return elbow_speed >= cfg.min_elbow_speed_fraction * hand_speed
    return False
