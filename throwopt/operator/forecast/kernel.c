
#include <math.h>
#include <stdint.h>
#include <stddef.h>
#include <stdlib.h>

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

/* the ring slot `offset` slots after `head` (negative: before), for |offset| <= cap */
static inline int ring_slot(int head, int offset, int cap) {
    int i = head + offset;
    if (i < 0) i += cap;
    if (i >= cap) i -= cap;
    return i;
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

static void npy_unwrap(double *row, int n) {
    /* numpy's unwrap of an angle series [rad], in place */
    double correction = 0.0, previous = row[0];
    for (int j = 1; j < n; j++) {
        const double dd = row[j] - previous;
        previous = row[j];
        double ddmod = npy_mod(dd + PI, 2.0 * PI) - PI;
        if (ddmod == -PI && dd > 0.0) ddmod = PI;
        double fix = ddmod - dd;
        if (fabs(dd) < PI) fix = 0.0;
        correction += fix;
        row[j] = row[j] + correction;
    }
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
        int i = ring_slot(head, -1 - age, cap);
        if (ht[i] < t_now - horizon_s) break;
        n_obs++;
    }
    int n = n_obs + horizon_steps;
    double *buf = take(arena, 5 * (size_t)(n > 0 ? n : 1));
    if (!buf) return -1;
    double *t = buf, *s = buf + n, *px = buf + 2 * n, *py = buf + 3 * n, *pz = buf + 4 * n;
    for (int j = 0; j < n_obs; j++) {
        int i = ring_slot(head, j - n_obs, cap);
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
        int i = ring_slot(head, -1 - age, cap);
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
   ssr = sst - sum_k cov_k amp_k (cov_k also returned) and the cost (ssr plus the priors: dl2, the elbow's end;
   infinite when var <= 1e-9 or the phase is outside [0, 1]). With columns 2 only y_0 and y_1
   are fitted (cov and amp 0 for the others; the cost then is finite exactly where it would
   be). Each lane performs the scalar
   operations in the reference's order (the same values as one point at a time; the lanes
   only run side by side). On x86-64 a clone for AVX2 is chosen at load time when the CPU has
   it (no FMA: the same roundings as the default clone). */
#define LANES 4
typedef double vd __attribute__((vector_size(8 * LANES)));
typedef long long vl __attribute__((vector_size(8 * LANES)));
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
__attribute__((target_clones("avx2", "default")))
#endif
static void grid_block(int columns, int nf, const double *tt, const double *rate_p,
                       const double *ph_p, const double *dl2_p, double *const *yq, double inv_n,
                       vd *g, double sst,
                       double y_mean3, double elbow_end, double elbow_sigma, double *g_mean,
                       double *cost, double *ssr, double (*amp)[LANES],
                       double (*cov)[LANES]) {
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
    if (columns > 2)
        for (int j = 0; j < nf; j++) {
            const vd gc = g[j] - mean;
            v += gc * gc;
            c0 += gc * y0[j];
            c1 += gc * y1[j];
            c2 += gc * y2[j];
            c3 += gc * y3[j];
        }
    else
        for (int j = 0; j < nf; j++) {
            const vd gc = g[j] - mean;
            v += gc * gc;
            c0 += gc * y0[j];
            c1 += gc * y1[j];
        }
    const vl ok = v > 1e-9;
    const vd safe = (vd)(((vl)v & ok) | ((vl)one & ~ok));
    const vd a0 = c0 / safe, a1 = c1 / safe;
    const vd a2 = columns > 2 ? c2 / safe : zero, a3 = columns > 2 ? c3 / safe : zero;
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
        cov[0][b] = c0[b];
        cov[1][b] = c1[b];
        cov[2][b] = c2[b];
        cov[3][b] = c3[b];
    }
}

/* sine and cosine of LANES angles [rad] (|a| < 2^20 pi / 2): the argument reduced by pi / 2
   in three parts (Cody-Waite, the reduced argument with its tail) and fdlibm's polynomials on
   [-pi / 4, pi / 4] (__kernel_sin, __kernel_cos), within an ulp of libm's sin and cos */
static inline void sincos_lanes(vd a, vd *sin_out, vd *cos_out) {
    const vd zero = {0.0, 0.0, 0.0, 0.0}, one = zero + 1.0, half = zero + 0.5;
    const vd shift = zero + 6755399441055744.0; /* 1.5 * 2^52: adding it rounds to an integer */
    const vd fn = (a * 6.36619772367581382433e-01 + shift) - shift;
    const vd t = a - fn * 1.57079632673412561417e+00; /* pio2_1: 33 bits, exact product */
    vd w = fn * 6.07710050630396597660e-11;           /* pio2_2: 33 bits */
    const vd r = t - w;
    w = fn * 2.02226624879595063154e-21 - ((t - r) - w); /* pio2_2t */
    const vd x = r - w, y = (r - x) - w;
    const vd z = x * x, v = z * x;
    const vd ps = 8.33333333332248946124e-03 +
                  z * (-1.98412698298579493134e-04 +
                       z * (2.75573137070700676789e-06 +
                            z * (-2.50507602534068634195e-08 + z * 1.58969099521155010221e-10)));
    const vd sin_r = x - ((z * (half * y - v * ps) - y) - v * -1.66666666666666324348e-01);
    const vd pc =
        z * (4.16666666666666019037e-02 +
             z * (-1.38888888888741095749e-03 +
                  z * (2.48015872894767294178e-05 +
                       z * (-2.75573143513906633035e-07 +
                            z * (2.08757232129817482790e-09 + z * -1.13596475577881948265e-11)))));
    const vd hz = half * z, ww = one - hz;
    const vd cos_r = ww + (((one - ww) - hz) + (z * pc - x * y));
    vl q;
    for (int b = 0; b < LANES; b++) q[b] = (long long)fn[b];
    const vl odd = -(q & 1); /* all ones in the odd quadrants */
    const vl sin_neg = -((q >> 1) & 1), cos_neg = -(((q + 1) >> 1) & 1);
    const vl sign = (vl)(-zero); /* -0.0: the sign bit in every lane */
    const vl s_bits = ((vl)sin_r & ~odd) | ((vl)cos_r & odd);
    const vl c_bits = ((vl)cos_r & ~odd) | ((vl)sin_r & odd);
    *sin_out = (vd)(s_bits ^ (sign & sin_neg));
    *cos_out = (vd)(c_bits ^ (sign & cos_neg));
}

/* the hand path predicted by the fitted angles (chain.py _predicted_peak): every 2.5 ms from
   the first fitted sample (tt0) to the end of the movement, the chain's forward kinematics in
   the swing frame (c, s), the shoulder drifting from s_last, the mean segment lengths lu, lf,
   offset to the current hand; clocks = onset and duration of the pitch/roll clock, then of
   the yaw/elbow clock. LANES steps at a time, each lane doing the reference's operations in
   order (sincos_lanes for the sines and cosines). out: peak, t_peak, azimuth, elevation. -1
   when the scratch is too small. */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
__attribute__((target_clones("avx2", "default")))
#endif
static int predict_path(const double *clocks, const double *start, const double *move,
                        double tt0, double c, double s, const double *drift, double lu,
                        double lf, const double *s_last, const double *hand_last,
                        int horizon_steps, double t_now, double fraction, arena_t *arena,
                        double *out) {
    const double onset_p = clocks[0], duration_p = clocks[1];
    const double onset_d = clocks[2], duration_d = clocks[3];
    const double end_p = onset_p + duration_p, end_d = onset_d + duration_d;
    double end_s = end_d > end_p ? end_d : end_p;
    long k_end = (long)ceil(end_s / DT) + 2;
    if (k_end > horizon_steps) k_end = horizon_steps;
    long k_first = (long)floor(tt0 / DT);
    long k_low = k_first > 0 ? k_first : 0;
    if (k_end <= k_low + 2) k_end = k_low + 3;
    int np_ = (int)(k_end - k_first + 1);
    double *pred = take(arena, 8 * (size_t)np_);
    if (!pred) return -1;
    double *hx_ = pred, *hy_ = pred + np_, *hz_ = pred + 2 * np_;
    double *mt = pred + 3 * np_, *mx = pred + 4 * np_, *my = pred + 5 * np_;
    double *mz = pred + 6 * np_, *ms = pred + 7 * np_;
    const vd zero = (vd){0.0, 0.0, 0.0, 0.0}, one = zero + 1.0;
    for (int j0 = 0; j0 < np_; j0 += LANES) {
        vd tg;
        for (int b = 0; b < LANES; b++) tg[b] = (double)(k_first + j0 + b) * DT;
        vd xp = (tg - onset_p) / duration_p, xd = (tg - onset_d) / duration_d;
        /* clip to [0, 1] as numpy: below 0 to 0, then above 1 to 1 */
        xp = (vd)(((vl)xp & ~(xp < zero)));
        xp = (vd)(((vl)xp & ~(xp > one)) | ((vl)one & (xp > one)));
        xd = (vd)(((vl)xd & ~(xd < zero)));
        xd = (vd)(((vl)xd & ~(xd > one)) | ((vl)one & (xd > one)));
        const vd gp = xp * xp * xp * (10.0 - 15.0 * xp + 6.0 * xp * xp);
        const vd gd = xd * xd * xd * (10.0 - 15.0 * xd + 6.0 * xd * xd);
        const vd pitch = start[0] + move[0] * gp, roll = start[1] + move[1] * gp;
        const vd yaw = start[2] + move[2] * gd, elbow = start[3] + move[3] * gd;
        vd sp, cp, sr, cr, sy, cy, se, ce;
        sincos_lanes(pitch, &sp, &cp);
        sincos_lanes(roll, &sr, &cr);
        sincos_lanes(yaw, &sy, &cy);
        sincos_lanes(elbow, &se, &ce);
        const vd lx = se * cy, ly = -se * sy, lz = -ce;
        const vd y1 = cr * ly + sr * lz;
        const vd z1 = (-sr) * ly + cr * lz;
        const vd bx = cp * lx - sp * z1, bz = sp * lx + cp * z1;
        const vd ax = cr * sp, ay = -sr, az = (-cr) * cp;
        const vd ux_ = c * ax - s * ay, uy_ = s * ax + c * ay, uz_ = az;
        const vd fx_ = c * bx - s * y1, fy_ = s * bx + c * y1, fz_ = bz;
        const vd px = s_last[0] + tg * drift[0] + lu * ux_ + lf * fx_;
        const vd py = s_last[1] + tg * drift[1] + lu * uy_ + lf * fy_;
        const vd pz = s_last[2] + tg * drift[2] + lu * uz_ + lf * fz_;
        const int valid = np_ - j0 < LANES ? np_ - j0 : LANES;
        for (int b = 0; b < valid; b++) {
            hx_[j0 + b] = px[b];
            hy_[j0 + b] = py[b];
            hz_[j0 + b] = pz[b];
        }
    }
    {
        int k_now = (int)(-k_first);
        double ox = hand_last[0] - hx_[k_now], oy = hand_last[1] - hy_[k_now];
        double oz = hand_last[2] - hz_[k_now];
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
    fast_phase(np_ - 1, mt, mx, my, mz, ms, fraction, out);
    return 1;
}

/* the coupling prior of a pitch/roll clock (lt_p, onset_p) and a yaw/elbow clock (lt_d,
   onset_d): the lag and the log duration ratio about their priors (lagged.py) */
static double coupling(double lt_p, double onset_p, double lt_d, double onset_d,
                       const double *lag_par) {
    const double lag = ((onset_d - onset_p) - lag_par[0]) / lag_par[1];
    const double ratio = ((lt_d - lt_p) - lag_par[2]) / lag_par[3];
    return lag * lag + ratio * ratio;
}

/* one clock's cost at one grid point from the grid's per-point figures (grid_block's: the
   mean progress, the four amplitudes and covariances, valid = its cost is finite): group 0,
   the pitch/roll clock, its squared residual plus the ln-duration prior; group 1, the
   yaw/elbow clock, plus the elbow-end prior (lagged._group_costs). res: ssr (infinite when
   not valid), the group's two amplitudes, the mean progress, the cost */
static void group_cost(int group, double lt, int valid, double mean, const double *amp,
                       const double *cov, const double *y_mean, const double *sst,
                       const double *par, double *res) {
    const int k = 2 * group;
    res[0] = valid ? sst[group] - (cov[k] * amp[k] + cov[k + 1] * amp[k + 1]) : INFINITY;
    res[1] = amp[k];
    res[2] = amp[k + 1];
    res[3] = mean;
    if (group == 0) {
        const double dl = (lt - par[7]) / par[8];
        res[4] = res[0] + dl * dl;
    } else {
        const double end = y_mean[3] + amp[3] * (1.0 - mean);
        const double de = (end - par[5]) / par[6];
        res[4] = res[0] + de * de;
    }
}

/* the two coupled clocks (lagged.fit_lagged_clocks) on the centred angles yq (over sigma):
   each clock's cost at every point of the coarse grid (from the one-clock fit's coarse
   level: coarse, `points` rows of lt, ph, mean progress, valid, 4 amplitudes, 4
   covariances), then every pair with the coupling prior (a pair whose two costs alone reach
   the best total is skipped: the coupling is never negative), then zoom_steps alternating
   7 x 7 zooms (with warm, one row each), each evaluated by grid_block. out: onset and duration
   of each clock (out[0..3]: pitch/roll onset, duration, yaw/elbow onset, duration), start and
   move over sigma (out[4..7], out[8..11]) and the squared residuals over sigma^2 (out[12]).
   -1 when the scratch is too small. */
#define LAG_ROW 12
#define RATIO_ROWS 16 /* the coarse grid's rows the ratio table holds (more: no table) */
static int lagged_fit(int nf, const double *tt, double *const *yq, const double *y_mean,
                      double inv_n, const double *par, int m, const double *coarse,
                      int points, const double *spread, double log_step, double phase_step,
                      int zoom_steps, int warm, vd *g, arena_t *arena, double *out) {
    const double *lag_par = par + 16 + 2 * m + 7 + 1;
    double *tab = take(arena, 12 * (size_t)points + 5 * (49 + LANES));
    if (!tab) return -1;
    double *pt_lt = tab + 12 * points, *pt_rate = pt_lt + 49 + LANES;
    double *pt_dl2 = pt_rate + 49 + LANES, *pt_ph = pt_dl2 + 49 + LANES;
    double *pt_duration = pt_ph + 49 + LANES; /* exp(lt), once per row of a zoom */
    double sst[2] = {0.0, 0.0};
    for (int j = 0; j < nf; j++) {
        sst[0] += yq[0][j] * yq[0][j] + yq[1][j] * yq[1][j];
        sst[1] += yq[2][j] * yq[2][j] + yq[3][j] * yq[3][j];
    }
    /* per coarse point: onset, then per clock ssr, a, b, mean, cost */
    double *po = tab, *rp = tab + points, *rd = tab + 6 * points;
    double row_lt = NAN, row_duration = NAN; /* exp(lt), once per row of the coarse grid */
    for (int i = 0; i < points; i++) {
        const double *row = coarse + LAG_ROW * i;
        if (!(row[0] == row_lt)) {
            row_lt = row[0];
            row_duration = exp(row_lt);
        }
        po[i] = (-row[1]) * row_duration;
        double res[5];
        for (int grp = 0; grp < 2; grp++) {
            group_cost(grp, row[0], row[3] != 0.0, row[2], row + 4, row + 8, y_mean, sst, par,
                       res);
            double *r = grp == 0 ? rp : rd;
            for (int k = 0; k < 5; k++) r[k * points + i] = res[k];
        }
    }
    const double *cp = rp + 4 * points, *cd = rd + 4 * points;
    /* the best pair, in the reference's order (the first of equal totals, row-major): from the
       pair of the two clocks' best points, a bound that only the pairs whose costs alone stay
       below it can beat (the coupling is never negative); those distal points are listed once */
    int bi = 0, bj = 0;
    for (int i = 1; i < points; i++) {
        if (cp[i] < cp[bi]) bi = i;
        if (cd[i] < cd[bj]) bj = i;
    }
    const double min_p = cp[bi], min_d = cd[bj];
    double best = (cp[bi] + cd[bj]) +
                  coupling(coarse[LAG_ROW * bi], po[bi], coarse[LAG_ROW * bj], po[bj], lag_par);
    if (!(best < INFINITY)) {  /* nothing finite: the reference's first pair */
        bi = 0;
        bj = 0;
        best = (cp[0] + cd[0]) + coupling(coarse[0], po[0], coarse[0], po[0], lag_par);
    }
    /* The coupling's duration-ratio term depends on the two points' log-durations only: one
       value per pair of the coarse grid's rows (the points of a row share its lt), computed
       once as coupling() computes it. A pair whose two costs plus that term alone exceed the
       best total cannot win (the lag term is never negative, and a sum never falls when an
       addend grows), and is skipped before the lag's division. */
    int *near = (int *)take(arena, (size_t)points);  /* points doubles hold points ints */
    int *lt_row = (int *)take(arena, (size_t)points);
    if (!near || !lt_row) return -1;
    double lt_of_row[RATIO_ROWS], ratio2[RATIO_ROWS * RATIO_ROWS];
    int n_lt = 0;
    for (int i = 0; i < points; i++) {
        const double lt = coarse[LAG_ROW * i];
        if (n_lt == 0 || !(lt == lt_of_row[n_lt - 1])) {
            if (n_lt == RATIO_ROWS) { n_lt = -1; break; } /* not a grid of rows: no table */
            lt_of_row[n_lt++] = lt;
        }
        lt_row[i] = n_lt - 1;
    }
    for (int a = 0; a < n_lt; a++)
        for (int b = 0; b < n_lt; b++) {
            const double ratio = ((lt_of_row[b] - lt_of_row[a]) - lag_par[2]) / lag_par[3];
            ratio2[a * RATIO_ROWS + b] = ratio * ratio;
        }
    int n_near = 0;
    for (int j = 0; j < points; j++)
        if (min_p + cd[j] <= best) near[n_near++] = j;
    for (int i = 0; i < points; i++) {
        if (cp[i] + min_d > best) continue;
        const double lt_i = coarse[LAG_ROW * i];
        const double *ratio2_i = n_lt > 0 ? ratio2 + RATIO_ROWS * lt_row[i] : NULL;
        for (int q = 0; q < n_near; q++) {
            const int j = near[q];
            const double both = cp[i] + cd[j];
            if (both > best) continue;
            double v;
            if (ratio2_i) {
                const double r2 = ratio2_i[lt_row[j]];
                if (both + r2 > best) continue;
                const double lag = ((po[j] - po[i]) - lag_par[0]) / lag_par[1];
                v = both + (lag * lag + r2);
            } else {
                v = both + coupling(lt_i, po[i], coarse[LAG_ROW * j], po[j], lag_par);
            }
            if (v < best || (v == best && i * points + j < bi * points + bj)) {
                best = v;
                bi = i;
                bj = j;
            }
        }
    }
    /* per clock: lt, ph, ssr, a, b, mean, cost */
    double clk[2][7];
    for (int grp = 0; grp < 2; grp++) {
        const int i = grp == 0 ? bi : bj;
        const double *r = grp == 0 ? rp : rd;
        clk[grp][0] = coarse[LAG_ROW * i];
        clk[grp][1] = coarse[LAG_ROW * i + 1];
        for (int k = 0; k < 5; k++) clk[grp][2 + k] = r[k * points + i];
    }
    const int rows = warm ? 1 : 7, zoom_points = rows * 7;
    for (int level = 0; level < zoom_steps; level++) {
        for (int grp = 0; grp < 2; grp++) {
            const double base_lt = clk[grp][0], base_ph = clk[grp][1];
            const double *other = clk[1 - grp];
            const double other_onset = (-other[1]) * exp(other[0]);
            for (int row = 0; row < rows; row++) {
                const double lt = base_lt + log_step * spread[row];
                const double rate = exp(-lt), duration = exp(lt);
                for (int col = 0; col < 7; col++) {
                    const int i = row * 7 + col;
                    pt_lt[i] = lt;
                    pt_rate[i] = rate;
                    pt_duration[i] = duration;
                    pt_dl2[i] = 0.0;
                    pt_ph[i] = clip(base_ph + phase_step * spread[col], 0.0, 1.0);
                }
            }
            for (int i = zoom_points; i < zoom_points + LANES; i++) {
                pt_lt[i] = pt_lt[zoom_points - 1];
                pt_rate[i] = pt_rate[zoom_points - 1];
                pt_duration[i] = pt_duration[zoom_points - 1];
                pt_dl2[i] = 0.0;
                pt_ph[i] = pt_ph[zoom_points - 1];
            }
            double *const yg[4] = {yq[2 * grp], yq[2 * grp + 1], yq[2 * grp], yq[2 * grp + 1]};
            double lvl = INFINITY, lvl_clk[7] = {0, 0, 0, 0, 0, 0, 0};
            int found = 0;
            for (int i0 = 0; i0 < zoom_points; i0 += LANES) {
                double g_mean[LANES], cost_b[LANES], ssr_b[LANES], amp_b[4][LANES];
                double cov_b[4][LANES];
                grid_block(2, nf, tt, pt_rate + i0, pt_ph + i0, pt_dl2 + i0, yg, inv_n, g, 0.0,
                           0.0, 0.0, 1.0, g_mean, cost_b, ssr_b, amp_b, cov_b);
                const int valid = zoom_points - i0 < LANES ? zoom_points - i0 : LANES;
                /* per point group_cost and coupling, LANES points side by side (each lane the
                   scalar operations in order); the group's columns are the block's first two */
                vd lt, ph, duration, mean, a0, a1, c0, c1;
                vl is_valid;
                for (int b = 0; b < LANES; b++) {
                    lt[b] = pt_lt[i0 + b];
                    ph[b] = pt_ph[i0 + b];
                    duration[b] = pt_duration[i0 + b];
                    mean[b] = g_mean[b];
                    a0[b] = amp_b[0][b];
                    a1[b] = amp_b[1][b];
                    c0[b] = cov_b[0][b];
                    c1[b] = cov_b[1][b];
                    is_valid[b] = cost_b[b] != INFINITY ? -1 : 0;
                }
                const vd inf = (vd){INFINITY, INFINITY, INFINITY, INFINITY};
                vd ssr = sst[grp] - (c0 * a0 + c1 * a1);
                ssr = (vd)(((vl)ssr & is_valid) | ((vl)inf & ~is_valid));
                vd cost, total;
                const vd onset = (-ph) * duration;
                if (grp == 0) {
                    const vd dl = (lt - par[7]) / par[8];
                    cost = ssr + dl * dl;
                    const vd lag = ((other_onset - onset) - lag_par[0]) / lag_par[1];
                    const vd ratio = ((other[0] - lt) - lag_par[2]) / lag_par[3];
                    total = (cost + other[6]) + (lag * lag + ratio * ratio);
                } else {
                    const vd end = y_mean[3] + a1 * (1.0 - mean);
                    const vd de = (end - par[5]) / par[6];
                    cost = ssr + de * de;
                    const vd lag = ((onset - other_onset) - lag_par[0]) / lag_par[1];
                    const vd ratio = ((lt - other[0]) - lag_par[2]) / lag_par[3];
                    total = (other[6] + cost) + (lag * lag + ratio * ratio);
                }
                for (int b = 0; b < valid; b++) {
                    if (!found || total[b] < lvl) {
                        found = 1;
                        lvl = total[b];
                        lvl_clk[0] = lt[b];
                        lvl_clk[1] = ph[b];
                        lvl_clk[2] = ssr[b];
                        lvl_clk[3] = a0[b];
                        lvl_clk[4] = a1[b];
                        lvl_clk[5] = mean[b];
                        lvl_clk[6] = cost[b];
                    }
                }
            }
            if (lvl < best) {
                best = lvl;
                for (int k = 0; k < 7; k++) clk[grp][k] = lvl_clk[k];
            }
        }
        log_step /= 3.0;
        phase_step /= 3.0;
    }
    for (int grp = 0; grp < 2; grp++) {
        const double duration = exp(clk[grp][0]);
        out[2 * grp] = -clk[grp][1] * duration;
        out[2 * grp + 1] = duration;
        for (int k = 0; k < 2; k++) {
            const int col = 2 * grp + k;
            const double amp = clk[grp][3 + k];
            out[4 + col] = y_mean[col] - amp * clk[grp][5];
            out[8 + col] = amp;
        }
    }
    out[12] = clk[0][2] + clk[1][2];
    return 1;
}

/* warm (call_warm): the chain on the newest WARM_SAMPLES arm samples only, its predictions from
   the first fitted sample to 2.5 ms after now */
#define WARM_SAMPLES 12

/* the chain forecast (forecast.chain: one clock, and the two-clock model beside it).
   Returns 0 when the samples cannot support it (out untouched), 1 with
   out = rms_rad, duration_s, peak_mps, t_peak_s, azimuth_deg, elevation_deg, n_samples,
   is_two_clock, spread_speed (relative; NaN for a zero peak), spread_azimuth_deg;
   -1 when the scratch is too small. With warm, one row per grid level on the newest
   WARM_SAMPLES samples, short predictions (the same code, a fraction of the work: call_warm).
   With one_clock (and chain_clocks 0), the one clock only: its results are the full
   forecast's but for is_two_clock (0), the azimuth and elevation where the two clocks would
   have been preferred, and the spread (NaN): what a hand-path-only first forecast's gate
   needs (call_first's mode bit 64); with due_leads (lo, hi; chain_clocks 0) the same where
   the one clock's peak is not lo < t_peak - t_now <= hi away (call_first's bit 128: a first
   forecast the gate cannot pass). *partial (if given): 1 where the coupled clocks were
   left out so, else 0. */
static int chain_forecast(const double *arm, int arm_cap, int arm_head, int arm_count,
                   const double *hist, int hist_cap, int hist_head, int hist_count,
                   double t_now, const double *par, double *out, arena_t *arena, int warm,
                   int one_clock, const double *due_leads, int *partial) {
    const double arm_search_s = par[0], arm_pre_s = par[1], sin_min_swing = par[2];
    const double forward_az = par[3], sigma = par[4], elbow_end = par[5];
    const double elbow_sigma = par[6], log_prior = par[7], log_sigma = par[8];
    double log_step = par[9], phase_step = par[10];
    const int zoom_steps = (int)par[11], horizon_steps = (int)par[12];
    const double fraction = par[13];
    const int m = (int)par[14];
    const double *coarse_lt = par + 16, *coarse_ph = par + 16 + m, *spread = par + 16 + 2 * m;
    const int clock_mode = (int)par[16 + 2 * m + 7];

    /* the arm samples since t_now - arm_search_s, oldest first */
    const double since = t_now - arm_search_s;
    int n = 0;
    for (int age = 0; age < arm_count; age++) {
        if (arm[ring_slot(arm_head, -1 - age, arm_cap)] < since) break;
        n++;
    }
    if (n < 6) return 0;
    if (warm && n > WARM_SAMPLES) n = WARM_SAMPLES; /* the newest only: the code, not the work */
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
        int i = ring_slot(arm_head, j - n, arm_cap);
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
    if (yaw_max - yaw_min > PI) npy_unwrap(yq[2], nf);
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
    const int coarse_points = warm ? m : m * m;
    double *coarse_tab = NULL;
    if (clock_mode != 1) {
        coarse_tab = take(arena, LAG_ROW * (size_t)coarse_points);
        if (!coarse_tab) { status = -1; goto done; }
    }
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
            double cov_b[4][LANES];
            grid_block(4, nf, tt, pt_rate + i0, pt_ph + i0, pt_dl2 + i0, yq, inv_n, g, sst,
                       y_mean[3], elbow_end, elbow_sigma, g_mean, cost_b, ssr_b, amp_b, cov_b);
            const int valid = points - i0 < LANES ? points - i0 : LANES;
            for (int b = 0; b < valid; b++) {
                const double cost = cost_b[b];
                if (level == 0 && coarse_tab) {  /* kept for the coupled clocks */
                    double *row = coarse_tab + LAG_ROW * (i0 + b);
                    row[0] = pt_lt[i0 + b];
                    row[1] = pt_ph[i0 + b];
                    row[2] = g_mean[b];
                    row[3] = cost != INFINITY ? 1.0 : 0.0;
                    for (int k = 0; k < 4; k++) {
                        row[4 + k] = amp_b[k][b];
                        row[8 + k] = cov_b[k][b];
                    }
                }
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
    const int i_last = slot[n - 1];
    const double hand_last[3] = {arm[7 * arm_cap + i_last], arm[8 * arm_cap + i_last],
                                 arm[9 * arm_cap + i_last]};
    double phase_out[4];
    const double clocks[4] = {onset, duration, onset, duration};
    if (predict_path(clocks, start, move, tt[0], c, s, drift, lu, lf, s_last, hand_last,
                     warm ? 0 : horizon_steps, t_now, fraction, arena, phase_out) < 0) {
        status = -1;
        goto done;
    }
    double is_lagged = 0.0, spread_speed = NAN, spread_azimuth = NAN;
    /* the coupled clocks, unless the one-clock fit already refuses the chain (chain.py) */
    const double max_rms = par[16 + 2 * m + 7 + 6];
    /* the two clocks' weight in the peak: where it is not 0 they change the peak and its
       time, so the gate's lead window cannot be read off the one clock (no due_leads
       shortcut); the wait for the elbow's one clock (one_clock) stays: the chain is chosen
       or not on the one clock's residual and, with both peaks ahead, whatever its peak */
    const double speed_weight = par[16 + 2 * m + 7 + 7];
    if (clock_mode == 0 && rms <= max_rms && due_leads && !(speed_weight > 0.0)) {
        const double lead = phase_out[1] - t_now; /* the gate's t_peak_s - t_s */
        if (!(lead > due_leads[0] && lead <= due_leads[1])) one_clock = 1;
    }
    if (partial) *partial = clock_mode == 0 && rms <= max_rms && one_clock;
    if (clock_mode == 2 || (clock_mode == 0 && rms <= max_rms && !one_clock)) {
        /* the shoulder's pitch/roll and the yaw/elbow on two coupled clocks (lagged.py) */
        double fit[13];
        if (lagged_fit(nf, tt, yq, y_mean, inv_n, par, m, coarse_tab, coarse_points, spread,
                       par[9], par[10], zoom_steps, warm, g, arena, fit) < 0) {
            status = -1;
            goto done;
        }
        const double ssr_lagged = sigma * sigma * (fit[12] > 0.0 ? fit[12] : 0.0);
        const double ssr_one = rms * rms * (double)(4 * nf);
        const double n_values = (double)(4 * nf);
        const double two_clock_ratio = par[16 + 2 * m + 7 + 5];
        /* lagged.prefers_lagged */
        const int prefers = ssr_lagged > 0.0 && ssr_one > 0.0 && 4 * nf > 1 &&
                            sqrt(ssr_one / n_values) >
                                two_clock_ratio * sqrt(ssr_lagged / n_values) &&
                            n_values * log(ssr_one / ssr_lagged) > 2.0 * log(n_values);
        double l_start[4], l_move[4], l_out[4];
        for (int k = 0; k < 4; k++) {
            l_start[k] = fit[4 + k] * sigma;
            l_move[k] = fit[8 + k] * sigma;
        }
        if (predict_path(fit, l_start, l_move, tt[0], c, s, drift, lu, lf, s_last, hand_last,
                         warm ? 0 : horizon_steps, t_now, fraction, arena, l_out) < 0) {
            status = -1;
            goto done;
        }
        /* how far the two models' forecasts lie apart (relative speed, azimuth [deg]) */
        spread_speed = phase_out[0] > 0.0 ? fabs(l_out[0] / phase_out[0] - 1.0) : NAN;
        spread_azimuth = fabs(npy_mod(l_out[2] - phase_out[2] + 180.0, 360.0) - 180.0);
        if (clock_mode == 2 || prefers) {
            phase_out[2] = l_out[2];
            phase_out[3] = l_out[3];
            if (clock_mode == 2) {
                rms = sqrt(ssr_lagged / (double)(4 * nf));
                phase_out[0] = l_out[0];
                phase_out[1] = l_out[1];
                duration = fit[1] > fit[3] ? fit[1] : fit[3];
            } else if (speed_weight > 0.0 && phase_out[1] > t_now && l_out[1] > t_now) {
                /* chain.py: their time, the blended peak (both peaks ahead) */
                phase_out[1] = l_out[1];
                if (phase_out[0] > 0.0 && l_out[0] > 0.0)
                    phase_out[0] = exp((1.0 - speed_weight) * log(phase_out[0]) +
                                       speed_weight * log(l_out[0]));
            }
            is_lagged = 1.0;
        }
    }
    /* the peak cannot be below a speed already seen (the causal estimates since the anchor) */
    double peak = phase_out[0];
    for (int age = 0; age < hist_count; age++) {
        int i = ring_slot(hist_head, -1 - age, hist_cap);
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
    out[7] = is_lagged;
    out[8] = spread_speed;
    out[9] = spread_azimuth;
    status = 1;
done:
    return status;
}

/* The entry points: one argument, ctx = {arm ring, its capacity, history ring, its capacity,
   parameters, io, scratch, its size in doubles, hand ring (or 0), its capacity} (pointers as
   integers); io holds the inputs t_now, arm head, arm count,
   history head, history count, since, mode, min extension (io[0..7]) and receives the
   outputs: chain io[10..19], baseline io[20..23], call_first's flexions io[24..25],
   decision and statuses io[26..28], the hand path io[32..38], the swing-twist arm or the
   speed bell io[40..45], the issued forecast io[48..57] (select_kernel.c). */
#define CTX_PTR(k) ((double *)(uintptr_t)ctx[k])

static arena_t ctx_arena(const uint64_t *ctx) {
    arena_t arena = {CTX_PTR(6), (size_t)ctx[7], 0};
    return arena;
}

/* the chain forecast at io[0] (one_clock, due_leads: chain_forecast's; io[58] = whether the
   coupled clocks were left out) */
static int chain_call(const uint64_t *ctx, int one_clock, const double *due_leads) {
    double *io = CTX_PTR(5);
    arena_t arena = ctx_arena(ctx);
    int partial = 0;
    const int status = chain_forecast(CTX_PTR(0), (int)ctx[1], (int)io[1], (int)io[2],
                                      CTX_PTR(2), (int)ctx[3], (int)io[3], (int)io[4], io[0],
                                      CTX_PTR(4), io + 10, &arena, 0, one_clock, due_leads,
                                      &partial);
    io[58] = status > 0 ? (double)partial : 0.0;
    return status;
}

int call_chain(const uint64_t *ctx) { return chain_call(ctx, 0, NULL); }

int call_baseline(const uint64_t *ctx) {
    double *io = CTX_PTR(5);
    const double *par = CTX_PTR(4);
    arena_t arena = ctx_arena(ctx);
    return baseline_forecast(CTX_PTR(2), (int)ctx[3], (int)io[3], (int)io[4], io[0], par[15],
                             (int)par[12], par[13], io + 20, &arena);
}

/* the chain's fallbacks and the issued forecast's error bounds (select_kernel.c) */
static int select_forecast(const uint64_t *ctx, int chain_status, int warm);

/* the frame a throw's first forecast may be issued on, in one call: with mode bit 1 the wait
   for the elbow's extension (ThrowDetector._extension_started: the newest arm row is this
   frame's, and the flexion has fallen by io[7] deg from its largest since io[5]); if it has
   begun (or without bit 1), the chain forecast (bit 2), the baseline (bit 4) and, with bit 8
   (and bit 2), the forecast issued on the chain's result (select_forecast: io[48..57]);
   with bit 64, the chain's one clock only (chain_forecast's one_clock: for a first forecast
   that may only be the hand path's, whose gate needs nothing of the coupled clocks); with bit
   128, the same where the one clock's peak is not io[8] < t_peak - t_now <= io[9] away
   (chain_forecast's due_leads). io[58]: 1 where the coupled clocks were left out.
   Returns 1 when the first forecast is due (io[26]), 0 when it is not, -1 when the scratch is
   too small. With mode bit 16, call_warm instead (io[26] = 0: never due), so that a warm
   frame runs the caller's code of a first forecast's frame too; with bit 32, nothing (the
   caller's code on the last call's results). */
int call_warm(const uint64_t *ctx);
int call_first(const uint64_t *ctx) {
    double *io = CTX_PTR(5);
    const double *arm = CTX_PTR(0);
    const int cap = (int)ctx[1], mode = (int)io[6];
    io[26] = 0.0;
    if (mode & 32) return 0;  /* nothing run: the io block keeps the last call's results */
    io[58] = 0.0;
    io[27] = 0.0;
    io[28] = 0.0;
    if (mode & 16) return call_warm(ctx) < 0 ? -1 : 0;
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
        int status = chain_call(ctx, (mode & 64) != 0, (mode & 128) ? io + 8 : NULL);
        if (status < 0) return -1;
        io[27] = status;
    }
    if (mode & 4) {
        int status = call_baseline(ctx);
        if (status < 0) return -1;
        io[28] = status;
    }
    if ((mode & 8) && (mode & 2) && select_forecast(ctx, (int)io[27], 0) < 0) return -1;
    return 1;
}

/* keep the forecast's code and data in the caches (ThrowDetector calls it on a frame where a
   throw may be about to start): the elbow check, the chain forecast with one row per grid
   level (the same samples, scratch and code as a forecast, a tenth of the grid's work) and
   the baseline, on the detector's data, and the selection on that chain (without running a
   fallback). Reads io[0..5] like call_first and writes its results where call_first does
   (io[10..19], io[20..23], io[24..25], statuses io[27..28], io[48..57]): results of no use,
   but read by the caller through the same code as a first forecast's.
   Returns 1, or -1 when the scratch is too small. */
int call_warm(const uint64_t *ctx) {
    double *io = CTX_PTR(5);
    const double *arm = CTX_PTR(0), *par = CTX_PTR(4);
    const int cap = (int)ctx[1], head = (int)io[1], count = (int)io[2];
    flexions(arm, cap, head, count, io[5], io + 24);
    arena_t arena = ctx_arena(ctx);
    int status = chain_forecast(arm, cap, head, count, CTX_PTR(2), (int)ctx[3], (int)io[3],
                                (int)io[4], io[0], par, io + 10, &arena, 1, 0, NULL, NULL);
    if (status < 0) return -1;
    io[27] = status;
    arena = ctx_arena(ctx);
    status = baseline_forecast(CTX_PTR(2), (int)ctx[3], (int)io[3], (int)io[4], io[0], par[15],
                               (int)par[12], par[13], io + 20, &arena);
    if (status < 0) return -1;
    io[28] = status;
    return select_forecast(ctx, (int)io[27], 1);
}

/* ---- the hand-path forecast (forecast/line.py), on the history ring ---- */

/* the line settings after LAGGED_PARAMETERS (kernel.py LINE_PARAMETERS) */
#define LINE_PAR(par, m) ((par) + 16 + 2 * (m) + 7 + 8)

/* LANES grid points (rate = 1 / T, phase ph; per lane) of the hand-path fit on the centred
   scaled positions y0..y2: the minimum-jerk progress g of the samples (and h = g^2 when
   bowed), their means and, over the centred g and h, s_gg, s_gh, s_hh and the covariances
   r_g, r_h with each coordinate (line._fit_path's costs). out: 11 rows of LANES: g_mean,
   h_mean, s_gg, s_gh, s_hh, r_g (3), r_h (3). */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
__attribute__((target_clones("avx2", "default")))
#endif
static void line_block(int n, const double *tt, const double *rate_p, const double *ph_p,
                       const double *y0, const double *y1, const double *y2, double inv_n,
                       int bowed, vd *g, vd *h, double (*out)[LANES]) {
    vd rate, ph;
    for (int b = 0; b < LANES; b++) { rate[b] = rate_p[b]; ph[b] = ph_p[b]; }
    const vd zero = rate * 0.0, one = zero + 1.0;
    vd g_sum = zero, h_sum = zero;
    for (int j = 0; j < n; j++) {
        vd x = rate * tt[j] + ph;
        vl above = x > zero, below = x < one;
        x = (vd)((vl)x & above);
        x = (vd)(((vl)x & below) | ((vl)one & ~below));
        vd gj = x * x * x * (10.0 + x * (6.0 * x - 15.0));
        g[j] = gj;
        g_sum += gj;
    }
    const vd g_mean = g_sum * inv_n;
    vd s_gg = zero, s_gh = zero, s_hh = zero;
    vd rg0 = zero, rg1 = zero, rg2 = zero, rh0 = zero, rh1 = zero, rh2 = zero;
    if (!bowed) {
        for (int j = 0; j < n; j++) {
            const vd gc = g[j] - g_mean;
            s_gg += gc * gc;
            rg0 += gc * y0[j];
            rg1 += gc * y1[j];
            rg2 += gc * y2[j];
        }
    } else {
        for (int j = 0; j < n; j++) {
            const vd hj = g[j] * g[j];
            h[j] = hj;
            h_sum += hj;
        }
    }
    const vd h_mean = h_sum * inv_n;
    if (bowed) {
        for (int j = 0; j < n; j++) {
            const vd gc = g[j] - g_mean, hc = h[j] - h_mean;
            s_gg += gc * gc;
            rg0 += gc * y0[j];
            rg1 += gc * y1[j];
            rg2 += gc * y2[j];
            s_gh += gc * hc;
            s_hh += hc * hc;
            rh0 += hc * y0[j];
            rh1 += hc * y1[j];
            rh2 += hc * y2[j];
        }
    }
    for (int b = 0; b < LANES; b++) {
        out[0][b] = g_mean[b];
        out[1][b] = h_mean[b];
        out[2][b] = s_gg[b];
        out[3][b] = s_gh[b];
        out[4][b] = s_hh[b];
        out[5][b] = rg0[b];
        out[6][b] = rg1[b];
        out[7][b] = rg2[b];
        out[8][b] = rh0[b];
        out[9][b] = rh1[b];
        out[10][b] = rh2[b];
    }
}

/* the hand path fitted with the bow's ridge weight `ridge` (bowed = 0: a straight line) on
   the samples tt (relative to now) and the centred scaled positions y (3 rows of n) with
   means y_mean and sum of squares sst; end: the end prior (shoulder xyz, distance, spread;
   has_end = 0: none). fit out: ln T, phase, ssr, start (3), move (3), bow (3), all scaled
   (line._fit_path). */
/* the hand-path fit's closed-form end points and costs at LANES grid points from
   line_block's sums s (phases ph_p, ln-duration prior terms dl2_p), each lane the scalar
   operations of line._fit_path in order (the same values; the divisions and square roots
   of the lanes side by side): per lane the cost (infinite where the fit is singular or the
   phase outside [0, 1]), the squared residual, the start, move and bow. */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
__attribute__((target_clones("avx2", "default")))
#endif
static void line_costs(double (*s)[LANES], const double *ph_p, const double *dl2_p,
                       const double *y_mean, double sst, int bowed, double ridge,
                       double sigma, int has_end, const double *end, double *cost_out,
                       double *ssr_out, double (*start_out)[LANES], double (*bb_out)[LANES],
                       double (*cc_out)[LANES]) {
    vd s_gg, s_gh, s_hh, s0, s1, ph, dl2, rg[3], rh[3];
    for (int b = 0; b < LANES; b++) {
        s0[b] = s[0][b];
        s1[b] = s[1][b];
        s_gg[b] = s[2][b];
        s_gh[b] = s[3][b];
        s_hh[b] = bowed ? s[4][b] + ridge : s[4][b];
        for (int k = 0; k < 3; k++) {
            rg[k][b] = s[5 + k][b];
            rh[k][b] = s[8 + k][b];
        }
        ph[b] = ph_p[b];
        dl2[b] = dl2_p[b];
    }
    const vd zero = {0.0, 0.0, 0.0, 0.0}, one = zero + 1.0;
    vd bb[3], cc[3];
    vl ok;
    if (bowed) {
        const vd det = s_gg * s_hh - s_gh * s_gh;
        const vd product = s_gg * s_hh;
        const vl is_above = product > 1e-300;
        const vd scale = (vd)(((vl)product & is_above) | ((vl)(zero + 1e-300) & ~is_above));
        ok = (s_gg > 1e-9) & (det > 1e-12 * scale);
        const vd inv = one / (vd)(((vl)det & ok) | ((vl)one & ~ok));
        for (int k = 0; k < 3; k++) {
            bb[k] = (s_hh * rg[k] - s_gh * rh[k]) * inv;
            cc[k] = (s_gg * rh[k] - s_gh * rg[k]) * inv;
        }
    } else {
        ok = s_gg > 1e-9;
        const vd div = (vd)(((vl)s_gg & ok) | ((vl)one & ~ok));
        for (int k = 0; k < 3; k++) {
            bb[k] = rg[k] / div;
            cc[k] = zero;
        }
    }
    const vd s_hh_data = bowed ? s_hh - ridge : s_hh;
    const vd b_b = bb[0] * bb[0] + bb[1] * bb[1] + bb[2] * bb[2];
    const vd b_c = bb[0] * cc[0] + bb[1] * cc[1] + bb[2] * cc[2];
    const vd c_c = cc[0] * cc[0] + cc[1] * cc[1] + cc[2] * cc[2];
    const vd fitted = b_b * s_gg + 2.0 * b_c * s_gh + c_c * s_hh_data;
    const vd b_r = bb[0] * rg[0] + bb[1] * rg[1] + bb[2] * rg[2];
    const vd c_r = cc[0] * rh[0] + cc[1] * rh[1] + cc[2] * rh[2];
    const vd ssr = sst - 2.0 * (b_r + c_r) + fitted;
    vd start[3];
    for (int k = 0; k < 3; k++) start[k] = y_mean[k] - bb[k] * s0 - cc[k] * s1;
    vd cost = ssr + dl2;
    if (bowed) cost = cost + ridge * c_c;
    if (has_end) {
        vd e2 = zero;
        for (int k = 0; k < 3; k++) {
            const vd e = (start[k] + bb[k] + cc[k]) * sigma - end[k];
            e2 += e * e;
        }
        vd root;
        for (int b = 0; b < LANES; b++) root[b] = sqrt(e2[b]);
        const vd de = (root - end[3]) / end[4];
        cost = cost + de * de;
    }
    const vl keep = ok & ~(ph < zero) & ~(ph > one);
    cost = (vd)(((vl)cost & keep) | ((vl)(zero + INFINITY) & ~keep));
    for (int b = 0; b < LANES; b++) {
        cost_out[b] = cost[b];
        ssr_out[b] = ssr[b];
        for (int k = 0; k < 3; k++) {
            start_out[k][b] = start[k][b];
            bb_out[k][b] = bb[k][b];
            cc_out[k][b] = cc[k][b];
        }
    }
}

static int line_fit(int n, const double *tt, double *const *y, const double *y_mean,
                    double sst, double inv_n, const double *par, int bowed, double ridge,
                    int has_end, const double *end, vd *g, vd *h, arena_t *arena,
                    double *fit) {
    const int m = (int)par[14], zoom_steps = (int)par[11];
    const double log_prior = par[7], log_sigma = par[8];
    const double *coarse_lt = par + 16, *coarse_ph = par + 16 + m, *spread = par + 16 + 2 * m;
    const double sigma = LINE_PAR(par, m)[1];
    double log_step = par[9], phase_step = par[10];
    double best_cost = INFINITY, best_lt = 0.0, best_ph = 0.0, best_ssr = sst;
    double best_start[3] = {y_mean[0], y_mean[1], y_mean[2]};
    double best_move[3] = {0.0, 0.0, 0.0}, best_bow[3] = {0.0, 0.0, 0.0};
    const int max_points = (m > 7 ? m * m : 49) + LANES;
    double *pt = take(arena, 4 * (size_t)max_points);
    if (!pt) return -1;
    double *pt_lt = pt, *pt_rate = pt + max_points, *pt_ph = pt + 2 * max_points;
    double *pt_dl2 = pt + 3 * max_points;
    for (int level = 0; level <= zoom_steps; level++) {
        const int rows = level == 0 ? m : 7, cols = level == 0 ? m : 7;
        const int points = rows * cols;
        const double centre_lt = best_lt, centre_ph = best_ph;
        for (int row = 0; row < rows; row++) {
            const double lt = level == 0 ? coarse_lt[row] : centre_lt + log_step * spread[row];
            const double rate = exp(-lt), dl = (lt - log_prior) / log_sigma;
            for (int col = 0; col < cols; col++) {
                const int i = row * cols + col;
                pt_lt[i] = lt;
                pt_rate[i] = rate;
                pt_dl2[i] = dl * dl;
                pt_ph[i] = level == 0 ? coarse_ph[col]
                                      : clip(centre_ph + phase_step * spread[col], 0.0, 1.0);
            }
        }
        for (int i = points; i < points + LANES; i++) {
            pt_lt[i] = pt_lt[points - 1];
            pt_rate[i] = pt_rate[points - 1];
            pt_dl2[i] = pt_dl2[points - 1];
            pt_ph[i] = pt_ph[points - 1];
        }
        double lvl_cost = INFINITY, lvl_lt = 0.0, lvl_ph = 0.0, lvl_ssr = 0.0;
        double lvl_start[3] = {0, 0, 0}, lvl_move[3] = {0, 0, 0}, lvl_bow[3] = {0, 0, 0};
        int found = 0;
        for (int i0 = 0; i0 < points; i0 += LANES) {
            double s[11][LANES];
            line_block(n, tt, pt_rate + i0, pt_ph + i0, y[0], y[1], y[2], inv_n, bowed, g, h, s);
            double cost_b[LANES], ssr_b[LANES], start_b[3][LANES], bb_b[3][LANES];
            double cc_b[3][LANES];
            line_costs(s, pt_ph + i0, pt_dl2 + i0, y_mean, sst, bowed, ridge, sigma, has_end,
                       end, cost_b, ssr_b, start_b, bb_b, cc_b);
            const int valid = points - i0 < LANES ? points - i0 : LANES;
            for (int b = 0; b < valid; b++) {
                const double cost = cost_b[b], ssr = ssr_b[b];
                const double start[3] = {start_b[0][b], start_b[1][b], start_b[2][b]};
                const double bb[3] = {bb_b[0][b], bb_b[1][b], bb_b[2][b]};
                const double cc[3] = {cc_b[0][b], cc_b[1][b], cc_b[2][b]};
                if (!found || cost < lvl_cost) {
                    found = 1;
                    lvl_cost = cost;
                    lvl_lt = pt_lt[i0 + b];
                    lvl_ph = pt_ph[i0 + b];
                    lvl_ssr = ssr;
                    for (int k = 0; k < 3; k++) {
                        lvl_start[k] = start[k];
                        lvl_move[k] = bb[k];
                        lvl_bow[k] = cc[k];
                    }
                }
            }
        }
        if (level > 0) { log_step /= 3.0; phase_step /= 3.0; }
        if (lvl_cost < best_cost) {
            best_cost = lvl_cost;
            best_lt = lvl_lt;
            best_ph = lvl_ph;
            best_ssr = lvl_ssr;
            for (int k = 0; k < 3; k++) {
                best_start[k] = lvl_start[k];
                best_move[k] = lvl_move[k];
                best_bow[k] = lvl_bow[k];
            }
        }
    }
    fit[0] = best_lt;
    fit[1] = best_ph;
    fit[2] = best_ssr;
    for (int k = 0; k < 3; k++) {
        fit[3 + k] = best_start[k];
        fit[6 + k] = best_move[k];
        fit[9 + k] = best_bow[k];
    }
    arena->used -= 4 * (size_t)max_points;  /* the grid's scratch is the call's own */
    return 1;
}

/* how many of the newest n_rows rows are the movement's (line._movement_start): those from
   the last one slower than fraction of the newest speed on (all n_rows when none is) */
static int movement_rows(const double *hist, int cap, int head, int n_rows, double fraction) {
    const double slow_below = fraction * hist[cap + ((head - 1) % cap + cap) % cap];
    for (int age = 0; age < n_rows; age++)
        if (hist[cap + ((head - 1 - age) % cap + cap) % cap] < slow_below) return age + 1;
    return n_rows;
}

/* the hand-path fit at t_now to the newest n rows (the movement's: movement_rows). Returns 0
   when the samples cannot support it (fewer than line_min_samples samples, unless 4 span
   line_min_span_s; out untouched), 1 with out = peak_mps, t_peak_s, azimuth_deg,
   elevation_deg, duration_s, n_samples, rms_m; -1 when the scratch is too small. */
static int line_attempt(const double *arm, int arm_cap, int arm_head, int arm_count,
                        const double *hist, int cap, int head, int count, double t_now,
                        const double *par, int n, double *out, arena_t *arena) {
    const int m = (int)par[14], horizon_steps = (int)par[12];
    const double *lp = LINE_PAR(par, m);
    const double sigma = lp[1], ridge = lp[2], min_f = lp[3];
    const double cos_end = lp[4], cos_end_spread = lp[5];
    const int has_bow = lp[6] != 0.0, min_samples = (int)lp[7];
    const double min_span_s = lp[8];
    const double since = t_now - par[0];
    const int newest = ((head - 1) % cap + cap) % cap;
    if (n < 4) return 0;
    if (n < min_samples &&
        hist[newest] - hist[((head - n) % cap + cap) % cap] < min_span_s)
        return 0;
    double *buf = take(arena, 4 * (size_t)n);
    double *gh = take(arena, 2 * LANES * (size_t)n + LANES);
    if (!buf || !gh) return -1;
    vd *g = (vd *)(((uintptr_t)gh + 8 * LANES - 1) & ~(uintptr_t)(8 * LANES - 1));
    vd *h = g + n;
    double *tt = buf;
    double *y[3] = {buf + n, buf + 2 * n, buf + 3 * n};
    double y_mean[3] = {0.0, 0.0, 0.0};
    const double t_first = hist[((head - n) % cap + cap) % cap];
    for (int j = 0; j < n; j++) {
        int i = ((head - n + j) % cap + cap) % cap;
        tt[j] = hist[i] - t_now;
        for (int k = 0; k < 3; k++) {
            y[k][j] = hist[(8 + k) * cap + i] / sigma;
            y_mean[k] += y[k][j];
        }
    }
    const double inv_n = 1.0 / n;
    double sst = 0.0;
    for (int k = 0; k < 3; k++) y_mean[k] = y_mean[k] * inv_n;
    for (int j = 0; j < n; j++)
        for (int k = 0; k < 3; k++) {
            y[k][j] -= y_mean[k];
            sst += y[k][j] * y[k][j];
        }
    /* the end prior (line._end_prior): the arm rows since `since` */
    double end[5] = {0.0, 0.0, 0.0, 0.0, 1.0};
    int has_end = 0;
    {
        int n_arm = 0;
        double lu = 0.0, lf = 0.0;
        for (int age = 0; age < arm_count; age++) {
            int i = ((arm_head - 1 - age) % arm_cap + arm_cap) % arm_cap;
            if (arm[i] < since) break;
            double d2u = 0.0, d2f = 0.0;
            for (int k = 0; k < 3; k++) {
                double du = arm[(4 + k) * arm_cap + i] - arm[(1 + k) * arm_cap + i];
                double df = arm[(7 + k) * arm_cap + i] - arm[(4 + k) * arm_cap + i];
                d2u += du * du;
                d2f += df * df;
            }
            lu += sqrt(d2u);
            lf += sqrt(d2f);
            n_arm++;
        }
        if (n_arm > 0) {
            lu /= n_arm;
            lf /= n_arm;
            if (lu > 1e-3 && lf > 1e-3) {
                const int i = ((arm_head - 1) % arm_cap + arm_cap) % arm_cap;
                const double l2 = lu * lu + lf * lf;
                const double distance = sqrt(l2 + 2.0 * lu * lf * cos_end);
                const double spread = distance - sqrt(l2 + 2.0 * lu * lf * cos_end_spread);
                for (int k = 0; k < 3; k++) end[k] = arm[(1 + k) * arm_cap + i];
                end[3] = distance;
                end[4] = spread > 1e-3 ? spread : 1e-3;
                has_end = 1;
            }
        }
    }
    double fit[12];
    if (line_fit(n, tt, y, y_mean, sst, inv_n, par, 0, 0.0, has_end, end, g, h, arena, fit) < 0)
        return -1;
    if (has_bow && 3 * n > 9) {
        /* the F test of the bow at the straight line's clock (line.fit_path), unscaled */
        const double duration = exp(fit[0]), onset = -fit[1] * duration;
        double g_sum = 0.0, h_sum = 0.0;
        double *gs = (double *)g, *hs = (double *)h;
        for (int j = 0; j < n; j++) {
            const double x = clip((tt[j] - onset) / duration, 0.0, 1.0);
            const double gj = x * x * x * (10.0 - 15.0 * x + 6.0 * x * x);
            gs[j] = gj;
            hs[j] = gj * gj;
            g_sum += gj;
            h_sum += gj * gj;
        }
        const double g_mean = g_sum * inv_n, h_mean = h_sum * inv_n;
        double s_gg = 0.0, s_gh = 0.0, s_hh = 0.0, rg[3] = {0, 0, 0}, rh[3] = {0, 0, 0};
        for (int j = 0; j < n; j++) {
            const double gc = gs[j] - g_mean, hc = hs[j] - h_mean;
            s_gg += gc * gc;
            s_gh += gc * hc;
            s_hh += hc * hc;
            for (int k = 0; k < 3; k++) {
                rg[k] += gc * y[k][j] * sigma;
                rh[k] += hc * y[k][j] * sigma;
            }
        }
        /* least squares on 1, g, h: the residual left after the projection */
        double explained = 0.0;
        const double det = s_gg * s_hh - s_gh * s_gh;
        if (s_gg > 0.0 && det > 1e-12 * s_gg * s_hh) {
            for (int k = 0; k < 3; k++) {
                const double bk = (s_hh * rg[k] - s_gh * rh[k]) / det;
                const double ck = (s_gg * rh[k] - s_gh * rg[k]) / det;
                explained += bk * rg[k] + ck * rh[k];
            }
        } else if (s_gg > 0.0) {
            for (int k = 0; k < 3; k++) explained += rg[k] * rg[k] / s_gg;
        }
        const double ssr_bowed = sigma * sigma * sst - explained;
        const double rms = sigma * sqrt((fit[2] > 0.0 ? fit[2] : 0.0) / (3.0 * n));
        const double ssr_straight = rms * rms * (3.0 * n);
        if (ssr_bowed > 0.0) {
            const double f_stat = ((ssr_straight - ssr_bowed) / 3.0) / (ssr_bowed / (3 * n - 9));
            if (!(f_stat < min_f) &&
                line_fit(n, tt, y, y_mean, sst, inv_n, par, 1, ridge, has_end, end, g, h,
                         arena, fit) < 0)
                return -1;
        }
    }
    const double duration = exp(fit[0]), onset = -fit[1] * duration;
    const double rms_m = sigma * sqrt((fit[2] > 0.0 ? fit[2] : 0.0) / (3.0 * n));
    double start[3], move[3], bow[3], move2 = 0.0;
    for (int k = 0; k < 3; k++) {
        start[k] = fit[3 + k] * sigma;
        move[k] = fit[6 + k] * sigma;
        bow[k] = fit[9 + k] * sigma;
        move2 += move[k] * move[k];
    }
    if (!(move2 > 0.0) || !isfinite(rms_m)) return 0;
    /* the predicted path every DT from the first sample to the end of the movement */
    long k_first = (long)floor(tt[0] / DT);
    long k_end = (long)ceil((onset + duration) / DT) + 2;
    if (k_end > horizon_steps) k_end = horizon_steps;
    const long k_low = k_first > 0 ? k_first : 0;
    if (k_end < k_low + 3) k_end = k_low + 3;
    const int np_ = (int)(k_end - k_first + 1);
    double *pred = take(arena, 8 * (size_t)np_);
    if (!pred) return -1;
    double *px = pred, *py = pred + np_, *pz = pred + 2 * np_;
    double *mt = pred + 3 * np_, *mx = pred + 4 * np_, *my = pred + 5 * np_;
    double *mz = pred + 6 * np_, *ms = pred + 7 * np_;
    for (int j = 0; j < np_; j++) {
        const double tg = (double)(k_first + j) * DT;
        const double x = clip((tg - onset) / duration, 0.0, 1.0);
        const double mm = x * x * x * (10.0 - 15.0 * x + 6.0 * x * x);
        px[j] = start[0] + mm * move[0] + (mm * mm) * bow[0];
        py[j] = start[1] + mm * move[1] + (mm * mm) * bow[1];
        pz[j] = start[2] + mm * move[2] + (mm * mm) * bow[2];
    }
    double max_speed = 0.0;
    for (int j = 0; j + 1 < np_; j++) {
        const double dx = px[j + 1] - px[j], dy = py[j + 1] - py[j], dz = pz[j + 1] - pz[j];
        ms[j] = sqrt(dx * dx + dy * dy + dz * dz) / DT;
        if (ms[j] > max_speed) max_speed = ms[j];
        mt[j] = ((double)(k_first + j) * DT + 0.5 * DT) + t_now;
        mx[j] = px[j + 1] - 0.5 * dx;
        my[j] = py[j + 1] - 0.5 * dy;
        mz[j] = pz[j + 1] - 0.5 * dz;
    }
    if (!(max_speed > 0.0)) return 0;
    double phase_out[4];
    fast_phase(np_ - 1, mt, mx, my, mz, ms, par[13], phase_out);
    /* the peak cannot be below a speed already seen since the movement's first sample */
    double peak = phase_out[0];
    for (int age = 0; age < count; age++) {
        int i = ((head - 1 - age) % cap + cap) % cap;
        if (hist[i] < t_first) break;
        if (hist[cap + i] > peak) peak = hist[cap + i];
    }
    out[0] = peak;
    out[1] = phase_out[1];
    out[2] = phase_out[2];
    out[3] = phase_out[3];
    out[4] = duration;
    out[5] = (double)n;
    out[6] = rms_m;
    return 1;
}

/* the hand-path forecast (line.line_forecast) at t_now: fitted from where the hand was last
   slower than line_start_fraction of its speed, and again from line_restart_fraction's start
   (a later one) when that fit's RMS residual is above line_max_rms_m. Returns as line_attempt,
   out the fit returned. */
static int line_forecast(const double *arm, int arm_cap, int arm_head, int arm_count,
                         const double *hist, int cap, int head, int count, double t_now,
                         const double *par, double *out, arena_t *arena) {
    const double *lp = LINE_PAR(par, (int)par[14]);
    const double since = t_now - par[0];
    int n_rows = 0;
    for (int age = 0; age < count; age++) {
        if (hist[((head - 1 - age) % cap + cap) % cap] < since) break;
        n_rows++;
    }
    const int n = movement_rows(hist, cap, head, n_rows, lp[0]);
    const size_t mark = arena->used;
    int status = line_attempt(arm, arm_cap, arm_head, arm_count, hist, cap, head, count, t_now,
                              par, n, out, arena);
    if (status != 1 || !(out[6] > lp[10])) return status;
    const int n_later = movement_rows(hist, cap, head, n_rows, lp[9]);
    if (n_later >= n) return status;
    arena->used = mark;  /* the first fit's scratch is done with */
    const int again = line_attempt(arm, arm_cap, arm_head, arm_count, hist, cap, head, count,
                                   t_now, par, n_later, out, arena);
    return again < 0 ? again : 1;
}

/* the hand-path forecast on the context's rings at io[0] (rings' heads and counts io[1..4]);
   out io[32..38] */
int call_line(const uint64_t *ctx) {
    double *io = CTX_PTR(5);
    arena_t arena = ctx_arena(ctx);
    return line_forecast(CTX_PTR(0), (int)ctx[1], (int)io[1], (int)io[2], CTX_PTR(2),
                         (int)ctx[3], (int)io[3], (int)io[4], io[0], CTX_PTR(4), io + 32,
                         &arena);
}
