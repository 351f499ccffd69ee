"""The throw forecast's compiled kernel: the ``"chain"`` forecast, the constant-acceleration
baseline and the first forecast's elbow check as plain C, one call each (or one call for all
three on the first forecast's frame).

:class:`throwopt.operator.intent.ThrowDetector` runs the default forecast (``forecast_method="chain"``,
one clock) on the frame a throw is detected and on a few refit frames. In numpy it costs about
0.4-0.6 ms (about 130 numpy calls of 3-5 us each), far above the 50 us per-frame budget at
240 Hz; here it costs about 10 us. This module holds the same algorithm written as C loops over
the detector's ring buffers (read in place, no copy): the selection of the samples and of the
anchor, the swing plane, the chain's joint angles, the clock fit (coarse grid and zooms,
closed-form least-squares end points, priors), the prediction by forward kinematics, the
fast-phase direction and the peak already seen; the baseline; and the elbow check the first
forecast waits for. It is a transliteration of ``ThrowDetector._forecast_chain`` /
``_fit_clock``, :func:`throwopt.operator.intent.constant_acceleration_forecast` and
``ThrowDetector._extension_started``, operation for operation in the same order where the
rounding matters (sums run sequentially instead of numpy's pairwise order, the pitch's and
roll's sine and cosine come from the direction itself, ``x**3`` is ``x * x * x``: all equal to
rounding), so its results agree with the numpy reference's to about 1e-13
(``tests/test_forecast_kernel.py`` compares them on seeded synthetic throws). The numpy code
stays the reference (``DetectorConfig.compiled_forecast=False``) and runs whenever the kernel
is not available.

**Calls.** Each entry point takes one argument, a context of pointers resolved once per detector
(:class:`BoundKernel`): the rings, the settings, a small input/output array written and read
through a memoryview, and a preallocated scratch block (the kernel allocates nothing). A
``ctypes`` call with one ready argument costs about 0.6 us. :meth:`BoundKernel.warm` runs the
same code with one grid row per level (a few us) on a frame before a first forecast, so that
the forecast finds its code and data in the caches.

**Speed.** The clock fit's grid points are evaluated four at a time, as the lanes of one
vector (GCC vector extensions), each lane performing the scalar operations in order: the
results are bitwise those of one point at a time. On x86-64 the grid's function also has an
AVX2 clone (``target_clones``, chosen at load time by the CPU; no FMA, so the same roundings).
The prediction computes the chain's directions once for the steps before the onset and after
the end (where the angles do not move).

**Building.** The first use on a machine compiles the source with ``gcc -O3`` (about 0.4 s)
into the cache directory of :func:`throwopt.compiled.cache_dir`, keyed by the SHA-256 of
source and flags; later processes load the shared library with :mod:`ctypes` in about a
millisecond. Processes racing to compile write to private names and rename atomically. Without a
compiler (or when it fails) :func:`load_kernel` logs a warning and returns None: the detector
then runs the numpy reference (correct, only slower).

**Layouts.** The rings are ``(width, capacity)`` C-contiguous float64 arrays (column ``k`` of
ring slot ``i`` at ``data[k, i]``), with the slot of the next write (``head``) and the number of
valid slots (``count``): the arm ring's 10 columns ``t, shoulder xyz, elbow xyz, hand xyz``
(recording frame), the history ring's 11 columns ``t, speed, v xyz, a xyz, p xyz``. The chain's
settings are one float64 vector in the order of :data:`PARAMETERS` followed by the coarse
grid's log-durations (``grid_size`` values) and phases (``grid_size`` values) and the zoom
offsets (7 values).
"""

from __future__ import annotations

import ctypes
import logging
import math
import threading
from collections.abc import MutableSequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from throwopt.compiled import cache_dir, compile_library

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["PARAMETERS", "BoundKernel", "ForecastKernel", "load_kernel"]

#: The chain settings' order in the parameter vector (then the coarse grid and the zoom offsets).
PARAMETERS = (
    "arm_search_s",  # the anchor is sought this far back [s]
    "arm_pre_s",  # the fit starts this long before the anchor [s]
    "sin_min_swing",  # sin(chain_min_swing_deg)
    "forward_azimuth_rad",  # the swing plane's azimuth below that swing [rad]
    "sigma_rad",  # arm_angle_sigma_rad
    "elbow_end",  # the elbow-end prior's mean over sigma_rad
    "elbow_end_sigma",  # its standard deviation over sigma_rad
    "log_prior_duration",  # ln arm_prior_duration_s
    "log_duration_sigma",  # arm_log_duration_sigma
    "log_step",  # the coarse grid's ln-duration spacing
    "phase_step",  # the coarse grid's phase spacing
    "zoom_steps",  # chain_zoom_steps (an integer)
    "horizon_steps",  # round(horizon_s / 2.5 ms) (an integer)
    "fast_fraction",  # the fast phase: speed >= this fraction of the peak
    "grid_size",  # chain_grid_size (an integer)
    "horizon_s",  # the baseline's horizon [s]
)

#: Output slots of the chain call.
_CHAIN_OUT = ("rms_rad", "duration_s", "peak_speed_mps", "t_peak_s", "azimuth_deg", "elevation_deg")

_SOURCE = r"""
#include <math.h>
#include <stdint.h>
#include <stddef.h>

#define DT 0.0025
#define RAD_TO_DEG (180.0 / 3.141592653589793)
#define PI 3.141592653589793

/* scratch memory: one preallocated block per detector, handed out in order and reset by each
   call (no malloc: the same few kB, warm in the cache, on every call) */
typedef struct {
    double *base;
    size_t size, used;
} arena_t;

static double *take(arena_t *arena, size_t n) {
    if (arena->used + n > arena->size) return NULL;
    double *p = arena->base + arena->used;
    arena->used += n;
    return p;
}

static double clip(double x, double lo, double hi) {
    /* numpy's clip: maximum then minimum */
    double y = x < lo ? lo : x;
    return y > hi ? hi : y;
}

static double npy_mod(double a, double b) {
    /* numpy's floating remainder (sign of the divisor) */
    double mod = fmod(a, b);
    if (mod != 0.0) {
        if ((b < 0.0) != (mod < 0.0)) mod += b;
    } else {
        mod = copysign(0.0, b);
    }
    return mod;
}

/* peak speed, its time, azimuth and elevation [deg] of the displacement over the contiguous
   interval around the peak where speed >= fraction * peak (intent._fast_phase_direction) */
static void fast_phase(int n, const double *t, const double *px, const double *py,
                       const double *pz, const double *speed, double fraction, double *out) {
    int k = 0;
    for (int i = 1; i < n; i++) if (speed[i] > speed[k]) k = i;
    double peak = speed[k];
    double threshold = fraction * peak;
    int lo = 0, hi = n - 1;
    for (int i = k - 1; i >= 0; i--) if (speed[i] < threshold) { lo = i + 1; break; }
    for (int i = k + 1; i < n; i++) if (speed[i] < threshold) { hi = i - 1; break; }
    if (hi == lo) {
        lo = lo - 1 > 0 ? lo - 1 : 0;
        hi = hi + 1 < n - 1 ? hi + 1 : n - 1;
    }
    double dx = px[hi] - px[lo], dy = py[hi] - py[lo], dz = pz[hi] - pz[lo];
    out[0] = peak;
    out[1] = t[k];
    out[2] = atan2(dy, dx) * RAD_TO_DEG;
    out[3] = atan2(dz, hypot(dx, dy)) * RAD_TO_DEG;
}

/* the constant-acceleration baseline (intent.constant_acceleration_forecast) from the history
   ring; out: peak, t_peak, azimuth, elevation */
static int baseline_forecast(const double *hist, int cap, int head, int count, double t_now,
                             double horizon_s, int horizon_steps, double fraction, double *out,
                             arena_t *arena) {
    if (count < 1) return 0;
    const double *ht = hist, *hs = hist + cap;
    int n_obs = 0;
    for (int age = 0; age < count; age++) {
        int i = ((head - 1 - age) % cap + cap) % cap;
        if (ht[i] < t_now - horizon_s) break;
        n_obs++;
    }
    int n = n_obs + horizon_steps;
    double *buf = take(arena, 5 * (size_t)(n > 0 ? n : 1));
    if (!buf) return -1;
    double *t = buf, *s = buf + n, *px = buf + 2 * n, *py = buf + 3 * n, *pz = buf + 4 * n;
    for (int j = 0; j < n_obs; j++) {
        int age = n_obs - 1 - j;
        int i = ((head - 1 - age) % cap + cap) % cap;
        t[j] = ht[i];
        s[j] = hs[i];
        px[j] = hist[8 * cap + i];
        py[j] = hist[9 * cap + i];
        pz[j] = hist[10 * cap + i];
    }
    int last = ((head - 1) % cap + cap) % cap;
    double v[3], a[3], p[3];
    for (int c = 0; c < 3; c++) {
        v[c] = hist[(2 + c) * cap + last];
        a[c] = hist[(5 + c) * cap + last];
        p[c] = hist[(8 + c) * cap + last];
    }
    for (int k = 1; k <= horizon_steps; k++) {
        double h = (double)k * DT;
        int j = n_obs + k - 1;
        double vx = v[0] + h * a[0], vy = v[1] + h * a[1], vz = v[2] + h * a[2];
        t[j] = t_now + h;
        s[j] = sqrt(vx * vx + vy * vy + vz * vz);
        double hh = 0.5 * h * h;
        px[j] = p[0] + h * v[0] + hh * a[0];
        py[j] = p[1] + h * v[1] + hh * a[1];
        pz[j] = p[2] + h * v[2] + hh * a[2];
    }
    fast_phase(n, t, px, py, pz, s, fraction, out);
    return 1;
}

static double flexion_deg(const double *arm, int cap, int i) {
    /* intent._flexion_deg of ring slot i (NaN when a segment has no length) */
    double ux = arm[4 * cap + i] - arm[1 * cap + i], uy = arm[5 * cap + i] - arm[2 * cap + i];
    double uz = arm[6 * cap + i] - arm[3 * cap + i];
    double fx = arm[7 * cap + i] - arm[4 * cap + i], fy = arm[8 * cap + i] - arm[5 * cap + i];
    double fz = arm[9 * cap + i] - arm[6 * cap + i];
    double nu = sqrt(ux * ux + uy * uy + uz * uz), nf = sqrt(fx * fx + fy * fy + fz * fz);
    if (!(nu > 1e-9 && nf > 1e-9)) return NAN;
    double c = (ux * fx + uy * fy + uz * fz) / (nu * nf);
    return acos(clip(c, -1.0, 1.0)) * RAD_TO_DEG;
}

/* elbow flexions [deg]: out[0] of the newest arm row (NaN when none or a segment has no
   length), out[1] the largest among the rows with t >= since
   (ThrowDetector._recent_max_flexion_deg; -inf when there is none) */
static void flexions(const double *arm, int cap, int head, int count, double since, double *out) {
    double best = -INFINITY;
    out[0] = NAN;
    for (int age = 0; age < count; age++) {
        int i = ((head - 1 - age) % cap + cap) % cap;
        if (age == 0) out[0] = flexion_deg(arm, cap, i);
        if (arm[i] < since) break;
        double flexion = age == 0 ? out[0] : flexion_deg(arm, cap, i);
        if (flexion > best) best = flexion;
    }
    out[1] = best;
}

/* LANES grid points (log-duration lt, rate = exp(-lt), dl2 the squared prior term on lt,
   phase ph; per lane): per point the minimum-jerk progress g of the fitted samples and its
   mean, var = sum (g - mean)^2 and cov_k = sum (g - mean) y_k over the samples in their
   order, the closed-form amplitudes amp_k = cov_k / var, the residual
   ssr = sst - sum_k cov_k amp_k and the cost (ssr plus the priors: dl2, the elbow's end;
   infinite when var <= 1e-9 or the phase is outside [0, 1]). Each lane performs the scalar
   operations in the reference's order (the same values as one point at a time; the lanes
   only run side by side). On x86-64 a clone for AVX2 is chosen at load time when the CPU has
   it (no FMA: the same roundings as the default clone). */
#define LANES 4
typedef double vd __attribute__((vector_size(8 * LANES)));
typedef long long vl __attribute__((vector_size(8 * LANES)));
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
__attribute__((target_clones("avx2", "default")))
#endif
static void grid_block(int nf, const double *tt, const double *rate_p, const double *ph_p,
                       const double *dl2_p, double *const *yq, double inv_n, vd *g, double sst,
                       double y_mean3, double elbow_end, double elbow_sigma, double *g_mean,
                       double *cost, double *ssr, double (*amp)[LANES]) {
    vd rate, ph, dl2;
    for (int b = 0; b < LANES; b++) { rate[b] = rate_p[b]; ph[b] = ph_p[b]; dl2[b] = dl2_p[b]; }
    const vd zero = rate * 0.0, one = zero + 1.0;
    vd g_sum = zero;
    for (int j = 0; j < nf; j++) {
        vd x = rate * tt[j] + ph;
        vl above = x > zero, below = x < one;  /* x clipped to [0, 1] */
        x = (vd)((vl)x & above);
        x = (vd)(((vl)x & below) | ((vl)one & ~below));
        vd gj = x * x * x * (10.0 + x * (6.0 * x - 15.0));
        g[j] = gj;
        g_sum += gj;
    }
    const vd mean = g_sum * inv_n;
    vd v = zero, c0 = zero, c1 = zero, c2 = zero, c3 = zero;
    const double *y0 = yq[0], *y1 = yq[1], *y2 = yq[2], *y3 = yq[3];
    for (int j = 0; j < nf; j++) {
        const vd gc = g[j] - mean;
        v += gc * gc;
        c0 += gc * y0[j];
        c1 += gc * y1[j];
        c2 += gc * y2[j];
        c3 += gc * y3[j];
    }
    const vl ok = v > 1e-9;
    const vd safe = (vd)(((vl)v & ok) | ((vl)one & ~ok));
    const vd a0 = c0 / safe, a1 = c1 / safe, a2 = c2 / safe, a3 = c3 / safe;
    vd explained = zero + c0 * a0;
    explained += c1 * a1;
    explained += c2 * a2;
    explained += c3 * a3;
    const vd r = sst - explained;
    vd c = r + dl2;
    const vd end = y_mean3 + a3 * (one - mean);
    const vd de = (end - elbow_end) / elbow_sigma;
    c += de * de;
    const vl valid = ok & (ph >= zero) & (ph <= one);
    const vd inf = zero + INFINITY;
    c = (vd)(((vl)c & valid) | ((vl)inf & ~valid));
    for (int b = 0; b < LANES; b++) {
        g_mean[b] = mean[b];
        cost[b] = c[b];
        ssr[b] = r[b];
        amp[0][b] = a0[b];
        amp[1][b] = a1[b];
        amp[2][b] = a2[b];
        amp[3][b] = a3[b];
    }
}

/* the chain forecast (intent.ThrowDetector._forecast_chain with one clock).
   Returns 0 when the samples cannot support it (out untouched), 1 with
   out = rms_rad, duration_s, peak_mps, t_peak_s, azimuth_deg, elevation_deg, n_samples;
   -1 when the scratch is too small. With warm, one row per grid level (the same code, a
   fraction of the work: call_warm). */
static int chain_forecast(const double *arm, int arm_cap, int arm_head, int arm_count,
                   const double *hist, int hist_cap, int hist_head, int hist_count,
                   double t_now, const double *par, double *out, arena_t *arena, int warm) {
    const double arm_search_s = par[0], arm_pre_s = par[1], sin_min_swing = par[2];
    const double forward_az = par[3], sigma = par[4], elbow_end = par[5];
    const double elbow_sigma = par[6], log_prior = par[7], log_sigma = par[8];
    double log_step = par[9], phase_step = par[10];
    const int zoom_steps = (int)par[11], horizon_steps = (int)par[12];
    const double fraction = par[13];
    const int m = (int)par[14];
    const double *coarse_lt = par + 16, *coarse_ph = par + 16 + m, *spread = par + 16 + 2 * m;

    /* the arm samples since t_now - arm_search_s, oldest first */
    const double since = t_now - arm_search_s;
    int n = 0;
    for (int age = 0; age < arm_count; age++) {
        int i = ((arm_head - 1 - age) % arm_cap + arm_cap) % arm_cap;
        if (arm[i] < since) break;
        n++;
    }
    if (n < 6) return 0;
    /* scratch: slots, t, shoulder xyz, u xyz, f xyz, lengths 2, q 4 (y_c), tt, g (LANES n,
       aligned), the grid points' lt, rate, dl2 and phase */
    const int max_points = (m > 7 ? m * m : 49) + LANES;
    double *buf = take(arena, (17 + LANES) * (size_t)n + LANES);
    int *slot = (int *)take(arena, (size_t)n);  /* n doubles hold n ints */
    double *pt_lt = take(arena, 4 * (size_t)max_points);
    if (!buf || !slot || !pt_lt) return -1;
    double *pt_rate = pt_lt + max_points, *pt_dl2 = pt_lt + 2 * max_points;
    double *pt_ph = pt_lt + 3 * max_points;
    double *t = buf, *sx = buf + n, *sy = buf + 2 * n, *sz = buf + 3 * n;
    double *ux = buf + 4 * n, *uy = buf + 5 * n, *uz = buf + 6 * n;
    double *fx = buf + 7 * n, *fy = buf + 8 * n, *fz = buf + 9 * n;
    double *ulen = buf + 10 * n, *flen = buf + 11 * n;
    double *yq[4] = {buf + 12 * n, buf + 13 * n, buf + 14 * n, buf + 15 * n};
    double *tt = buf + 16 * n;
    vd *g = (vd *)(((uintptr_t)(buf + 17 * n) + 8 * LANES - 1) & ~(uintptr_t)(8 * LANES - 1));
    int status = 0;
    double upper_min = INFINITY, fore_min = INFINITY;
    for (int j = 0; j < n; j++) {
        int i = ((arm_head - n + j) % arm_cap + arm_cap) % arm_cap;
        slot[j] = i;
        t[j] = arm[i];
        sx[j] = arm[1 * arm_cap + i];
        sy[j] = arm[2 * arm_cap + i];
        sz[j] = arm[3 * arm_cap + i];
        double ex = arm[4 * arm_cap + i], ey = arm[5 * arm_cap + i], ez = arm[6 * arm_cap + i];
        double hx = arm[7 * arm_cap + i], hy = arm[8 * arm_cap + i], hz = arm[9 * arm_cap + i];
        double ax = ex - sx[j], ay = ey - sy[j], az = ez - sz[j];
        double bx = hx - ex, by = hy - ey, bz = hz - ez;
        ulen[j] = sqrt(ax * ax + ay * ay + az * az);
        flen[j] = sqrt(bx * bx + by * by + bz * bz);
        if (!(ulen[j] >= upper_min)) upper_min = ulen[j];
        if (!(flen[j] >= fore_min)) fore_min = flen[j];
        ux[j] = ax / ulen[j]; uy[j] = ay / ulen[j]; uz[j] = az / ulen[j];
        fx[j] = bx / flen[j]; fy[j] = by / flen[j]; fz[j] = bz / flen[j];
    }
    if (upper_min < 1e-6 || fore_min < 1e-6) goto done;
    /* the anchor: the largest flexion (smallest u.f, first of equals) */
    int k_anchor = 0;
    double best_dot = INFINITY;
    for (int j = 0; j < n; j++) {
        double d = ux[j] * fx[j] + uy[j] * fy[j] + uz[j] * fz[j];
        if (d < best_dot) { best_dot = d; k_anchor = j; }
    }
    const double t_anchor = t[k_anchor];
    int first = 0;
    while (first < n && t[first] < t_anchor - arm_pre_s) first++;
    const int nf = n - first;
    if (nf < 4) goto done;
    /* the swing plane's azimuth */
    double phi;
    {
        double nx = uy[k_anchor] * uz[n - 1] - uz[k_anchor] * uy[n - 1];
        double ny = uz[k_anchor] * ux[n - 1] - ux[k_anchor] * uz[n - 1];
        phi = hypot(nx, ny) < sin_min_swing ? forward_az : atan2(-nx, ny);
    }
    const double c = cos(phi), s = sin(phi);
    /* the chain's joint angles of the fitted samples */
    double yaw_min = INFINITY, yaw_max = -INFINITY;
    for (int j = 0; j < nf; j++) {
        int r = first + j;
        double ax = c * ux[r] + s * uy[r], ay = (-s) * ux[r] + c * uy[r], az = uz[r];
        double bx = c * fx[r] + s * fy[r], by = (-s) * fx[r] + c * fy[r], bz = fz[r];
        double sy = clip(ay, -1.0, 1.0);
        double roll = -asin(sy);
        double pitch = atan2(ax, -az);
        if (pitch < -0.5 * PI) pitch += 2.0 * PI;
        /* cos and sin of the two angles from the direction itself (the same values to
           rounding, four fewer transcendental calls per sample) */
        double h = sqrt(ax * ax + az * az);
        double cp = h > 0.0 ? -az / h : cos(pitch), sp = h > 0.0 ? ax / h : sin(pitch);
        double cr = sqrt(1.0 - sy * sy), sr = -sy;
        double x1 = cp * bx + sp * bz;
        double z1 = (-sp) * bx + cp * bz;
        double y2 = cr * by - sr * z1;
        double z2 = sr * by + cr * z1;
        double elbow = acos(clip(-z2, -1.0, 1.0));
        double yaw = atan2(-y2, x1);
        yq[0][j] = pitch; yq[1][j] = roll; yq[2][j] = yaw; yq[3][j] = elbow;
        if (yaw < yaw_min) yaw_min = yaw;
        if (yaw > yaw_max) yaw_max = yaw;
        tt[j] = t[r] - t_now;
    }
    if (yaw_max - yaw_min > PI) {  /* numpy's unwrap */
        double correction = 0.0, previous = yq[2][0];
        for (int j = 1; j < nf; j++) {
            double dd = yq[2][j] - previous;
            previous = yq[2][j];
            double ddmod = npy_mod(dd + PI, 2.0 * PI) - PI;
            if (ddmod == -PI && dd > 0.0) ddmod = PI;
            double fix = ddmod - dd;
            if (fabs(dd) < PI) fix = 0.0;
            correction += fix;
            yq[2][j] = yq[2][j] + correction;
        }
    }
    /* the clock fit (intent.ThrowDetector._fit_clock, elbow prior on column 3) */
    const double inv_n = 1.0 / nf;
    double y_mean[4], sst = 0.0;
    for (int k = 0; k < 4; k++) {
        double sum = 0.0;
        for (int j = 0; j < nf; j++) { yq[k][j] /= sigma; sum += yq[k][j]; }
        y_mean[k] = sum * inv_n;
    }
    for (int j = 0; j < nf; j++)
        for (int k = 0; k < 4; k++) {
            yq[k][j] -= y_mean[k];
            sst += yq[k][j] * yq[k][j];
        }
    double best_cost = INFINITY, best_lt = 0.0, best_ph = 0.0, best_ssr = sst;
    double best_amp[4] = {0.0, 0.0, 0.0, 0.0}, best_gmean = 0.0;
    for (int level = 0; level <= zoom_steps; level++) {
        /* the level's grid: rows of one log-duration, columns of phases; the points are
           evaluated LANES at a time and visited in the reference's order (row-major) */
        const int rows = warm ? 1 : (level == 0 ? m : 7), cols = level == 0 ? m : 7;
        const int points = rows * cols;
        double lvl_cost = INFINITY, lvl_lt = 0.0, lvl_ph = 0.0, lvl_ssr = 0.0, lvl_gmean = 0.0;
        double lvl_amp[4] = {0.0, 0.0, 0.0, 0.0};
        int found = 0;
        const double centre_lt = best_lt, centre_ph = best_ph;
        for (int row = 0; row < rows; row++) {
            const double lt = level == 0 ? coarse_lt[row] : centre_lt + log_step * spread[row];
            const double rate = exp(-lt);
            const double dl = (lt - log_prior) / log_sigma;
            for (int col = 0; col < cols; col++) {
                const int i = row * cols + col;
                pt_lt[i] = lt;
                pt_rate[i] = rate;
                pt_dl2[i] = dl * dl;
                pt_ph[i] = level == 0 ? coarse_ph[col]
                                      : clip(centre_ph + phase_step * spread[col], 0.0, 1.0);
            }
        }
        for (int i = points; i < points + LANES; i++) {  /* the last block's spare lanes */
            pt_lt[i] = pt_lt[points - 1];
            pt_rate[i] = pt_rate[points - 1];
            pt_dl2[i] = pt_dl2[points - 1];
            pt_ph[i] = pt_ph[points - 1];
        }
        for (int i0 = 0; i0 < points; i0 += LANES) {
            double g_mean[LANES], cost_b[LANES], ssr_b[LANES], amp_b[4][LANES];
            grid_block(nf, tt, pt_rate + i0, pt_ph + i0, pt_dl2 + i0, yq, inv_n, g, sst,
                       y_mean[3], elbow_end, elbow_sigma, g_mean, cost_b, ssr_b, amp_b);
            const int valid = points - i0 < LANES ? points - i0 : LANES;
            for (int b = 0; b < valid; b++) {
                const double cost = cost_b[b];
                if (!found || cost < lvl_cost) {
                    found = 1;
                    lvl_cost = cost; lvl_lt = pt_lt[i0 + b]; lvl_ph = pt_ph[i0 + b];
                    lvl_ssr = ssr_b[b]; lvl_gmean = g_mean[b];
                    for (int k = 0; k < 4; k++) lvl_amp[k] = amp_b[k][b];
                }
            }
        }
        if (level > 0) { log_step /= 3.0; phase_step /= 3.0; }
        if (lvl_cost < best_cost) {
            best_cost = lvl_cost; best_lt = lvl_lt; best_ph = lvl_ph; best_ssr = lvl_ssr;
            best_gmean = lvl_gmean;
            for (int k = 0; k < 4; k++) best_amp[k] = lvl_amp[k];
        }
    }
    double rms = sigma * sqrt((best_ssr > 0.0 ? best_ssr : 0.0) / (4.0 * nf));
    double duration = exp(best_lt);
    double onset = -best_ph * duration;
    double start[4], move[4];
    for (int k = 0; k < 4; k++) {
        start[k] = (y_mean[k] - best_amp[k] * best_gmean) * sigma;
        move[k] = best_amp[k] * sigma;
    }
    /* the prediction, every 2.5 ms from the first fitted sample to the end of the movement */
    double end_s = onset + duration;
    long k_end = (long)ceil(end_s / DT) + 2;
    if (k_end > horizon_steps) k_end = horizon_steps;
    long k_first = (long)floor(tt[0] / DT);
    long k_low = k_first > 0 ? k_first : 0;
    if (k_end <= k_low + 2) k_end = k_low + 3;
    int np_ = (int)(k_end - k_first + 1);
    double *pred = take(arena, 8 * (size_t)np_);
    if (!pred) { status = -1; goto done; }
    double *hx_ = pred, *hy_ = pred + np_, *hz_ = pred + 2 * np_;
    double *mt = pred + 3 * np_, *mx = pred + 4 * np_, *my = pred + 5 * np_;
    double *mz = pred + 6 * np_, *ms = pred + 7 * np_;
    /* the shoulder's drift over the last 30 ms of the fitted samples */
    double drift[3] = {0.0, 0.0, 0.0};
    {
        int n_recent = 0;
        double t_sum = 0.0, s_sum[3] = {0.0, 0.0, 0.0};
        for (int j = 0; j < nf; j++)
            if (tt[j] >= -0.03) {
                n_recent++;
                t_sum += tt[j];
                s_sum[0] += sx[first + j]; s_sum[1] += sy[first + j]; s_sum[2] += sz[first + j];
            }
        if (n_recent >= 2) {
            double t_mean = t_sum / n_recent, xx = 0.0, xs[3] = {0.0, 0.0, 0.0};
            double s_mean[3] = {s_sum[0] / n_recent, s_sum[1] / n_recent, s_sum[2] / n_recent};
            for (int j = 0; j < nf; j++)
                if (tt[j] >= -0.03) {
                    double x = tt[j] - t_mean;
                    xx += x * x;
                    xs[0] += x * (sx[first + j] - s_mean[0]);
                    xs[1] += x * (sy[first + j] - s_mean[1]);
                    xs[2] += x * (sz[first + j] - s_mean[2]);
                }
            if (xx > 0.0)
                for (int k = 0; k < 3; k++) drift[k] = xs[k] / xx;
        }
    }
    double lu = 0.0, lf = 0.0;
    for (int j = 0; j < n; j++) { lu += ulen[j]; lf += flen[j]; }
    lu = lu / n;
    lf = lf / n;
    const double s_last[3] = {sx[n - 1], sy[n - 1], sz[n - 1]};
    /* before the onset and after the end the angles stay put: their directions are reused */
    double x_prev = NAN, ux_ = 0.0, uy_ = 0.0, uz_ = 0.0, fx_ = 0.0, fy_ = 0.0, fz_ = 0.0;
    for (int j = 0; j < np_; j++) {
        double tg = (double)(k_first + j) * DT;
        double x = clip((tg - onset) / duration, 0.0, 1.0);
        if (x != x_prev) {
            x_prev = x;
            double progress = x * x * x * (10.0 - 15.0 * x + 6.0 * x * x);
            double pitch = start[0] + move[0] * progress, roll = start[1] + move[1] * progress;
            double yaw = start[2] + move[2] * progress, elbow = start[3] + move[3] * progress;
            double cp = cos(pitch), sp = sin(pitch), cr = cos(roll), sr = sin(roll);
            double se = sin(elbow);
            double lx = se * cos(yaw), ly = -se * sin(yaw), lz = -cos(elbow);
            double y1 = cr * ly + sr * lz;
            double z1 = (-sr) * ly + cr * lz;
            double bx = cp * lx - sp * z1, bz = sp * lx + cp * z1;
            double ax = cr * sp, ay = -sr, az = (-cr) * cp;
            ux_ = c * ax - s * ay; uy_ = s * ax + c * ay; uz_ = az;
            fx_ = c * bx - s * y1; fy_ = s * bx + c * y1; fz_ = bz;
        }
        hx_[j] = s_last[0] + tg * drift[0] + lu * ux_ + lf * fx_;
        hy_[j] = s_last[1] + tg * drift[1] + lu * uy_ + lf * fy_;
        hz_[j] = s_last[2] + tg * drift[2] + lu * uz_ + lf * fz_;
    }
    {
        int k_now = (int)(-k_first);
        const double *hand_x = arm + 7 * arm_cap, *hand_y = arm + 8 * arm_cap;
        const double *hand_z = arm + 9 * arm_cap;
        int i_last = slot[n - 1];
        double ox = hand_x[i_last] - hx_[k_now], oy = hand_y[i_last] - hy_[k_now];
        double oz = hand_z[i_last] - hz_[k_now];
        for (int j = 0; j < np_; j++) { hx_[j] += ox; hy_[j] += oy; hz_[j] += oz; }
    }
    for (int j = 0; j + 1 < np_; j++) {
        double dx = hx_[j + 1] - hx_[j], dy = hy_[j + 1] - hy_[j], dz = hz_[j + 1] - hz_[j];
        ms[j] = sqrt(dx * dx + dy * dy + dz * dz) / DT;
        mt[j] = ((double)(k_first + j) * DT + 0.5 * DT) + t_now;
        mx[j] = hx_[j + 1] - 0.5 * dx;
        my[j] = hy_[j + 1] - 0.5 * dy;
        mz[j] = hz_[j + 1] - 0.5 * dz;
    }
    double phase_out[4];
    fast_phase(np_ - 1, mt, mx, my, mz, ms, fraction, phase_out);
    /* the peak cannot be below a speed already seen (the causal estimates since the anchor) */
    double peak = phase_out[0];
    for (int age = 0; age < hist_count; age++) {
        int i = ((hist_head - 1 - age) % hist_cap + hist_cap) % hist_cap;
        if (hist[i] < t_anchor) break;
        if (hist[hist_cap + i] > peak) peak = hist[hist_cap + i];
    }
    out[0] = rms;
    out[1] = duration;
    out[2] = peak;
    out[3] = phase_out[1];
    out[4] = phase_out[2];
    out[5] = phase_out[3];
    out[6] = (double)nf;
    status = 1;
done:
    return status;
}

/* The entry points: one argument, ctx = {arm ring, its capacity, history ring, its capacity,
   parameters, io, scratch, its size in doubles} (pointers as integers); io holds the inputs t_now, arm head, arm count,
   history head, history count, since, mode, min extension (io[0..7]) and receives the
   outputs: chain io[10..16], baseline io[20..23], call_first's flexions io[24..25],
   decision and statuses io[26..28]. */
#define CTX_PTR(k) ((double *)(uintptr_t)ctx[k])

static arena_t ctx_arena(const uint64_t *ctx) {
    arena_t arena = {CTX_PTR(6), (size_t)ctx[7], 0};
    return arena;
}

int call_chain(const uint64_t *ctx) {
    double *io = CTX_PTR(5);
    arena_t arena = ctx_arena(ctx);
    return chain_forecast(CTX_PTR(0), (int)ctx[1], (int)io[1], (int)io[2], CTX_PTR(2),
                          (int)ctx[3], (int)io[3], (int)io[4], io[0], CTX_PTR(4), io + 10,
                          &arena, 0);
}

int call_baseline(const uint64_t *ctx) {
    double *io = CTX_PTR(5);
    const double *par = CTX_PTR(4);
    arena_t arena = ctx_arena(ctx);
    return baseline_forecast(CTX_PTR(2), (int)ctx[3], (int)io[3], (int)io[4], io[0], par[15],
                             (int)par[12], par[13], io + 20, &arena);
}

/* the frame a throw's first forecast may be issued on, in one call: with mode bit 1 the wait
   for the elbow's extension (ThrowDetector._extension_started: the newest arm row is this
   frame's, and the flexion has fallen by io[7] deg from its largest since io[5]); if it has
   begun (or without bit 1), the chain forecast (bit 2) and the baseline (bit 4). Returns 1
   when the first forecast is due (io[26]), 0 when it is not, -1 when the scratch is too small. */
int call_first(const uint64_t *ctx) {
    double *io = CTX_PTR(5);
    const double *arm = CTX_PTR(0);
    const int cap = (int)ctx[1], mode = (int)io[6];
    io[26] = 0.0;
    io[27] = 0.0;
    io[28] = 0.0;
    if (mode & 1) {
        const int head = (int)io[1], count = (int)io[2];
        if (count < 1) return 0;
        if (arm[((head - 1) % cap + cap) % cap] != io[0]) return 0;  /* a marker is occluded */
        flexions(arm, cap, head, count, io[5], io + 24);
        if (io[24] != io[24]) return 0;
        if (!(io[25] - io[24] >= io[7])) return 0;
    }
    io[26] = 1.0;
    if (mode & 2) {
        int status = call_chain(ctx);
        if (status < 0) return -1;
        io[27] = status;
    }
    if (mode & 4) {
        int status = call_baseline(ctx);
        if (status < 0) return -1;
        io[28] = status;
    }
    return 1;
}

/* keep the forecast's code and data in the caches (ThrowDetector calls it on a frame where a
   throw may be about to start): the elbow check, the chain forecast with one row per grid
   level (the same samples, scratch and code as a forecast, a tenth of the grid's work) and
   the baseline, on the detector's data. Reads io[0..5] like call_first and writes its
   results where call_first does (io[10..16], io[20..23], io[24..25], statuses io[27..28]):
   results of no use, but read by the caller through the same code as a first forecast's.
   Returns 1, or -1 when the scratch is too small. */
int call_warm(const uint64_t *ctx) {
    double *io = CTX_PTR(5);
    const double *arm = CTX_PTR(0), *par = CTX_PTR(4);
    const int cap = (int)ctx[1], head = (int)io[1], count = (int)io[2];
    flexions(arm, cap, head, count, io[5], io + 24);
    arena_t arena = ctx_arena(ctx);
    int status = chain_forecast(arm, cap, head, count, CTX_PTR(2), (int)ctx[3], (int)io[3],
                                (int)io[4], io[0], par, io + 10, &arena, 1);
    if (status < 0) return -1;
    io[27] = status;
    arena = ctx_arena(ctx);
    status = baseline_forecast(CTX_PTR(2), (int)ctx[3], (int)io[3], (int)io[4], io[0], par[15],
                               (int)par[12], par[13], io + 20, &arena);
    if (status < 0) return -1;
    io[28] = status;
    return 1;
}
"""

_FLAGS = ("-O3", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math")


@dataclass(frozen=True, slots=True)
class ForecastKernel:
    """The loaded kernel.

    Attributes:
        library: Path of the shared library.
        compile_s: Seconds spent compiling in this process (0 when loaded from the cache).
    """

    library: Path
    compile_s: float
    _dll: ctypes.CDLL

    def bind(self, arm: np.ndarray, history: np.ndarray, parameters: np.ndarray) -> BoundKernel:
        """Calls on these buffers (the detector's rings and its settings, see the module
        docstring), kept alive by the returned object."""
        return BoundKernel(self, arm, history, parameters)


class BoundKernel:
    """The kernel's calls on one detector's ring buffers. Each call is one ctypes call with one
    argument (a context of pointers resolved once): the inputs go through a small shared
    array, written through a memoryview (tens of ns per value)."""

    __slots__ = (
        "_arm",
        "_baseline",
        "_chain",
        "_ctx",
        "_ctx_arg",
        "_first",
        "_history",
        "_io",
        "_io_view",
        "_par",
        "_scratch",
        "_warm",
    )

    def __init__(
        self,
        kernel: ForecastKernel,
        arm: np.ndarray,
        history: np.ndarray,
        parameters: np.ndarray,
    ) -> None:
        for name, array, width in (("arm", arm, 10), ("history", history, 11)):
            if array.dtype != np.float64 or array.ndim != 2 or array.shape[0] != width:
                raise ValueError(
                    f"{name} ring: expected float64 ({width}, capacity), got "
                    f"{array.dtype} {array.shape}"
                )
            if not array.flags.c_contiguous:
                raise ValueError(f"{name} ring: expected a C-contiguous array")
        self._arm = arm
        self._history = history
        self._par = np.ascontiguousarray(parameters, dtype=np.float64)
        grid_size = int(self._par[14]) if self._par.size > 14 else 0
        expected = len(PARAMETERS) + 2 * grid_size + 7
        if self._par.size != expected:
            raise ValueError(
                f"parameters: expected {expected} values (PARAMETERS, 2 x grid_size={grid_size}"
                f" grid values, 7 zoom offsets), got {self._par.size}"
            )
        # scratch for the kernel (see the C source): the chain's 26 values per arm sample, 4 per
        # grid point and 8 per prediction step, or the baseline's 5 per observed and predicted
        # sample
        horizon_steps = int(self._par[12])
        search_steps = math.ceil(self._par[0] / 0.0025)
        max_points = max(grid_size * grid_size, 49) + 8
        size = max(
            26 * arm.shape[1] + 8 + 4 * max_points + 8 * (horizon_steps + search_steps + 8),
            5 * (history.shape[1] + horizon_steps + 1),
        )
        self._scratch = np.full(size, 0.0)  # written now: no page faults on the first call
        self._io = np.zeros(32)
        self._io_view = cast(MutableSequence[float], self._io.data)  # float items
        self._ctx = np.array(
            [
                arm.ctypes.data,
                arm.shape[1],
                history.ctypes.data,
                history.shape[1],
                self._par.ctypes.data,
                self._io.ctypes.data,
                self._scratch.ctypes.data,
                self._scratch.size,
            ],
            dtype=np.uint64,
        )
        self._ctx_arg = ctypes.c_void_p(self._ctx.ctypes.data)
        self._chain = kernel._dll.call_chain
        self._baseline = kernel._dll.call_baseline
        self._first = kernel._dll.call_first
        self._warm = kernel._dll.call_warm

    def _run(self, function: Any) -> int:
        """Call one of the kernel's entry points on this context; its status (>= 0)."""
        status = int(function(self._ctx_arg))
        if status < 0:
            raise RuntimeError("the forecast kernel's scratch is too small (a bug)")
        return status

    def _rings(
        self, t_now: float, arm_head: int, arm_count: int, hist_head: int, hist_count: int
    ) -> MutableSequence[float]:
        """The call's time and the rings' heads and counts in the io block; the block."""
        io = self._io_view
        io[0] = t_now
        io[1] = arm_head
        io[2] = arm_count
        io[3] = hist_head
        io[4] = hist_count
        return io

    def chain(
        self, t_now: float, arm_head: int, arm_count: int, hist_head: int, hist_count: int
    ) -> tuple[float, ...] | None:
        """The chain forecast at ``t_now`` [s]: ``(rms_rad, duration_s, peak_speed_mps,
        t_peak_s, azimuth_deg, elevation_deg, n_samples)``, or None when the samples cannot
        support it (too few, a segment without length)."""
        self._rings(t_now, arm_head, arm_count, hist_head, hist_count)
        status = self._run(self._chain)
        return self.last_chain(status)

    def last_chain(self, status: int = 1) -> tuple[float, ...] | None:
        """The result of the last chain forecast (of :meth:`chain` or :meth:`first`)."""
        return tuple(self._io_view[10:17]) if status else None

    def baseline(
        self, t_now: float, hist_head: int, hist_count: int
    ) -> tuple[float, float, float, float] | None:
        """The constant-acceleration baseline at ``t_now`` [s] (horizon and fast fraction from
        the parameters): ``(peak_speed_mps, t_peak_s, azimuth_deg, elevation_deg)``, or None
        with an empty history."""
        io = self._io_view
        io[0] = t_now
        io[3] = hist_head
        io[4] = hist_count
        status = self._run(self._baseline)
        return self.last_baseline(status)

    def last_baseline(self, status: int = 1) -> tuple[float, float, float, float] | None:
        """The result of the last baseline (of :meth:`baseline` or :meth:`first`)."""
        io = self._io_view
        return (io[20], io[21], io[22], io[23]) if status else None

    def first(
        self,
        t_now: float,
        arm_head: int,
        arm_count: int,
        hist_head: int,
        hist_count: int,
        *,
        since_s: float = 0.0,
        min_extension_deg: float = math.nan,
        chain: bool = True,
    ) -> tuple[bool, int, int]:
        """The frame a first forecast may be issued on, in one call: when ``min_extension_deg``
        is given, first the wait for the elbow (the newest arm row is this frame's and its
        flexion is at least that far [deg] below the largest since ``since_s`` [s]); if the
        forecast is due, the chain forecast (unless ``chain`` is False) and the baseline.
        Returns ``(due, chain status, baseline status)``; read the results with
        :meth:`last_chain` and :meth:`last_baseline`."""
        io = self._rings(t_now, arm_head, arm_count, hist_head, hist_count)
        io[5] = since_s
        check = min_extension_deg == min_extension_deg
        io[6] = (1 if check else 0) + (2 if chain else 0) + 4
        io[7] = min_extension_deg if check else 0.0
        status = self._run(self._first)
        return bool(status), int(io[27]), int(io[28])

    def warm(
        self, t_now: float, arm_head: int, arm_count: int, hist_head: int, hist_count: int
    ) -> tuple[int, int]:
        """Bring the forecast's code and data into the caches (a few us): the elbow check,
        the chain forecast (one row per grid level) and the baseline on the rings' samples.
        Returns ``(chain status, baseline status)`` like :meth:`first`; the results
        (of no use: read them with :meth:`last_chain` and :meth:`last_baseline` to warm the
        caller's code too) replace those of the previous call. A forecast made on a later
        frame then runs at its warm cost instead of paying for cache misses."""
        io = self._rings(t_now, arm_head, arm_count, hist_head, hist_count)
        io[5] = t_now - 0.05
        self._run(self._warm)
        return int(io[27]), int(io[28])


_LOCK = threading.Lock()
_LOADED: dict[tuple[str, str], ForecastKernel | None] = {}


def load_kernel(*, directory: Path | None = None, compiler: str = "gcc") -> ForecastKernel | None:
    """The compiled kernel (built on first use on a machine, then loaded from the cache; once
    per process), or None with a warning when it cannot be built (no compiler, or it fails)."""
    directory = directory or cache_dir()
    key = (str(directory), compiler)
    with _LOCK:
        if key not in _LOADED:
            _LOADED[key] = _build(directory, compiler)
        return _LOADED[key]


def _build(directory: Path, compiler: str) -> ForecastKernel | None:
    library, compile_s = compile_library(
        "throwopt_forecast",
        _SOURCE.encode(),
        directory=directory,
        compiler=compiler,
        flags=_FLAGS,
        libraries=("-lm",),
        timeout_s=120.0,
        fallback="the forecast runs in numpy (slower)",
    )
    if library is None:
        return None
    try:
        dll = ctypes.CDLL(str(library))
    except OSError as exc:
        logger.warning("loading %s failed (%s): the forecast runs in numpy", library, exc)
        return None
    for name in ("call_chain", "call_baseline", "call_first", "call_warm"):
        # no argtypes: the one argument is a ready c_void_p (the cheapest ctypes call)
        getattr(dll, name).restype = ctypes.c_int
    return ForecastKernel(library, compile_s, dll)
