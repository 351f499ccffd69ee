"""The hand's causal velocity and acceleration: a local quadratic fit of its positions over the
last ``DetectorConfig.velocity_window_s`` seconds, on every frame (plain floats, one pass over
the ring).

A time window, not a sample count: any frame rate and uneven timestamps work, and occluded
frames are simply absent from the fit. The window stretches up to 2.5x while it holds fewer than
``min_samples``; with fewer still there is no estimate.

This is the reference; with the compiled forecast kernel the detector runs the same fit in C
(``velocity_kernel.c`` through
:meth:`throwopt.operator.forecast.forecaster.Forecaster.fit_hand`: the same operations in the
same order, equal bit for bit, ``tests/test_forecast_issue.py``), about 1.5 us a frame instead
of 5-7.
"""

from __future__ import annotations

from throwopt.operator.ring import SampleRing

__all__ = ["fit_hand"]


def fit_hand(
    ring: SampleRing, t_now: float, window_s: float, min_samples: int
) -> tuple[float, ...] | None:
    """Quadratic least-squares fit of the hand samples ``(t, x, y, z)`` of ``ring`` over the
    ``window_s`` [s] ending at ``t_now`` [s] (at least ``min_samples`` samples).

    Returns ``(vx, vy, vz, ax, ay, az, px, py, pz)`` at ``t_now`` (the ring's frame; [m/s],
    [m/s^2], [m]) or None.
    """
    cols = ring.columns
    ts, xs, ys, zs = cols
    scale = 1.0 / window_s
    s0 = s1 = s2 = s3 = s4 = 0.0
    bx0 = bx1 = bx2 = by0 = by1 = by2 = bz0 = bz1 = bz2 = 0.0
    n = 0
    cap = ring.capacity
    i = ring.head - 1
    for _ in range(ring.count):
        if i < 0:
            i += cap
        d = (ts[i] - t_now) * scale
        # the window stretches (to at most 2.5 windows) until it holds enough samples
        if d < -1.0 - 1e-9 and (n >= min_samples or d < -2.5):
            break
        d2 = d * d
        s1 += d
        s2 += d2
        s3 += d2 * d
        s4 += d2 * d2
        x = xs[i]
        y = ys[i]
        z = zs[i]
        bx0 += x
        bx1 += x * d
        bx2 += x * d2
        by0 += y
        by1 += y * d
        by2 += y * d2
        bz0 += z
        bz1 += z * d
        bz2 += z * d2
        n += 1
        i -= 1
    if n < min_samples:
        return None
    s0 = float(n)
    # normal equations [[s0 s1 s2][s1 s2 s3][s2 s3 s4]] c = b, by Cramer's rule
    c00 = s2 * s4 - s3 * s3
    c01 = s1 * s4 - s2 * s3
    c02 = s1 * s3 - s2 * s2
    det = s0 * c00 - s1 * c01 + s2 * c02
    if abs(det) < 1e-12:
        return None
    inv = 1.0 / det
    # cofactors for the rows of the inverse (symmetric matrix)
    m00 = c00
    m01 = -(s1 * s4 - s3 * s2)
    m02 = s1 * s3 - s2 * s2
    m11 = s0 * s4 - s2 * s2
    m12 = -(s0 * s3 - s2 * s1)
    m22 = s0 * s2 - s1 * s1
    out = []
    for b0, b1, b2 in ((bx0, bx1, bx2), (by0, by1, by2), (bz0, bz1, bz2)):
        p = (m00 * b0 + m01 * b1 + m02 * b2) * inv
        v = (m01 * b0 + m11 * b1 + m12 * b2) * inv * scale
        a = 2.0 * (m02 * b0 + m12 * b1 + m22 * b2) * inv * scale * scale
        out.append((p, v, a))
    return (
        out[0][1],
        out[1][1],
        out[2][1],
        out[0][2],
        out[1][2],
        out[2][2],
        out[0][0],
        out[1][0],
        out[2][0],
    )
