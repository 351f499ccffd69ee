"""The elbow's flexion from the arm's markers, for the first forecast's wait for the elbow to
extend (:meth:`throwopt.operator.forecast.forecaster.Forecaster.is_extension_started`, the
numpy path; the kernel's ``flexions`` computes the same)."""

from __future__ import annotations

import math

from throwopt.operator.ring import SampleRing

__all__ = ["flexion_deg", "recent_max_flexion_deg"]


def flexion_deg(
    shoulder: tuple[float, float, float],
    elbow: tuple[float, float, float],
    hand: tuple[float, float, float],
) -> float:
    """Elbow flexion [deg]: the angle between the upper arm and the forearm (NaN if unknown)."""
    ux, uy, uz = elbow[0] - shoulder[0], elbow[1] - shoulder[1], elbow[2] - shoulder[2]
    fx, fy, fz = hand[0] - elbow[0], hand[1] - elbow[1], hand[2] - elbow[2]
    nu = math.sqrt(ux * ux + uy * uy + uz * uz)
    nf = math.sqrt(fx * fx + fy * fy + fz * fz)
    if not (nu > 1e-9 and nf > 1e-9):  # also False for NaN
        return math.nan
    c = (ux * fx + uy * fy + uz * fz) / (nu * nf)
    return math.degrees(math.acos(min(max(c, -1.0), 1.0)))


def recent_max_flexion_deg(arm: SampleRing, since_s: float) -> float:
    """The largest elbow flexion [deg] among the arm samples since ``since_s``."""
    cols = arm.columns
    best = -math.inf
    for age in range(arm.count):
        i = arm.index(age)
        if cols[0][i] < since_s:
            break
        flexion = flexion_deg(
            (cols[1][i], cols[2][i], cols[3][i]),
            (cols[4][i], cols[5][i], cols[6][i]),
            (cols[7][i], cols[8][i], cols[9][i]),
        )
        if flexion > best:
            best = flexion
    return best
