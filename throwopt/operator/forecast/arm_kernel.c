/* The swing-twist forecast (forecast/arm.py, arm_forecast) and the speed bell (forecast/grid.py,
   grid_forecast) as C over the detector's rings.
   Compiled as one unit after kernel.c (kernel.py joins the two sources): it uses that file's
   arena, clip, fast_phase, vd/vl types and CTX_PTR. */

/* the arm settings after LINE_PARAMETERS (kernel.py ARM_PARAMETERS): the grid size n, the
   elbow-end prior (deg, sigma deg), then n durations, n log-duration prior terms and n x n
   onsets (row-major: duration major) */
#define ARM_PAR(par, m) (LINE_PAR(par, m) + 11)

static void cross(const double *a, const double *b, double *out) {
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

static double dot(const double *a, const double *b) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

/* v turned about the unit axis k by angle (arm.rodrigues) */
static void rodrigues(const double *v, const double *k, double angle, double *out) {
    const double c = cos(angle), s = sin(angle);
    double kv[3];
    cross(k, v, kv);
    const double along = dot(k, v);
    for (int i = 0; i < 3; i++) out[i] = v[i] * c + kv[i] * s + (along * k[i]) * (1.0 - c);
}

static int cmp_double(const void *a, const void *b) {
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* numpy's median of n values (sorted in place) */
static double median(double *v, int n) {
    qsort(v, (size_t)n, sizeof(double), cmp_double);
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

/* LANES grid points (1 / T, onset t0; per lane) of the arm clock fit on the centred scaled
   targets y (5 rows of nf): mean progress, var and the 5 covariances over the centred g */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
__attribute__((target_clones("avx2", "default")))
#endif
static void arm_block(int nf, const double *tt, const double *dur_p, const double *t0_p,
                      double *const *y, double inv_n, vd *g, double (*out)[LANES]) {
    vd rate, t0;  /* 1 / T: a product where numpy divides (equal to an ulp; a division per
                     sample and point would be most of the fit's time) */
    for (int b = 0; b < LANES; b++) { rate[b] = 1.0 / dur_p[b]; t0[b] = t0_p[b]; }
    const vd zero = rate * 0.0, one = zero + 1.0;
    vd g_sum = zero;
    for (int j = 0; j < nf; j++) {
        vd x = (tt[j] - t0) * rate;
        vl above = x > zero, below = x < one;
        x = (vd)((vl)x & above);
        x = (vd)(((vl)x & below) | ((vl)one & ~below));
        vd gj = x * x * x * (10.0 - 15.0 * x + 6.0 * x * x);
        g[j] = gj;
        g_sum += gj;
    }
    const vd mean = g_sum * inv_n;
    vd v = zero, c0 = zero, c1 = zero, c2 = zero, c3 = zero, c4 = zero;
    for (int j = 0; j < nf; j++) {
        const vd gc = g[j] - mean;
        v += gc * gc;
        c0 += gc * y[0][j];
        c1 += gc * y[1][j];
        c2 += gc * y[2][j];
        c3 += gc * y[3][j];
        c4 += gc * y[4][j];
    }
    for (int b = 0; b < LANES; b++) {
        out[0][b] = mean[b];
        out[1][b] = v[b];
        out[2][b] = c0[b];
        out[3][b] = c1[b];
        out[4][b] = c2[b];
        out[5][b] = c3[b];
        out[6][b] = c4[b];
    }
}

/* the swing-twist forecast at t_now. Returns 0 when the samples cannot support it (out
   untouched), 1 with out = peak_mps, t_peak_s, azimuth_deg, elevation_deg, duration_s,
   n_samples; -1 when the scratch is too small. */
static int arm_forecast(const double *arm, int cap, int head, int count, const double *hist,
                        int hist_cap, int hist_head, int hist_count, double t_now,
                        const double *par, double *out, arena_t *arena) {
    const int m = (int)par[14], horizon_steps = (int)par[12];
    const double *ap = ARM_PAR(par, m);
    const int grid = (int)ap[0];
    const double end_deg = ap[1], end_sigma_deg = ap[2];
    const double *durations = ap + 3, *duration_prior = ap + 3 + grid;
    const double *onsets = ap + 3 + 2 * grid;
    const double sigma = par[4], arm_pre_s = par[1], fraction = par[13];
    const double since = t_now - par[0];
    int n = 0;
    for (int age = 0; age < count; age++) {
        int i = ((head - 1 - age) % cap + cap) % cap;
        if (arm[i] < since) break;
        n++;
    }
    if (n < 6) return 0;
    /* per row: t, shoulder 3, hand 3, lengths 2, u 3, f 3, flexion, hinge 3, bent */
    double *buf = take(arena, 21 * (size_t)n);
    if (!buf) return -1;
    double *t = buf, *sh = buf + n, *hd = buf + 4 * n, *ulen = buf + 7 * n, *flen = buf + 8 * n;
    double *u = buf + 9 * n, *f = buf + 12 * n, *flex = buf + 15 * n, *hinge = buf + 16 * n;
    double *bent = buf + 19 * n, *spare = buf + 20 * n;
    for (int j = 0; j < n; j++) {
        const int i = ((head - n + j) % cap + cap) % cap;
        t[j] = arm[i];
        double up[3], fo[3];
        for (int k = 0; k < 3; k++) {
            sh[3 * j + k] = arm[(1 + k) * cap + i];
            hd[3 * j + k] = arm[(7 + k) * cap + i];
            up[k] = arm[(4 + k) * cap + i] - sh[3 * j + k];
            fo[k] = hd[3 * j + k] - arm[(4 + k) * cap + i];
        }
        ulen[j] = sqrt(dot(up, up));
        flen[j] = sqrt(dot(fo, fo));
        if (ulen[j] < 1e-6 || flen[j] < 1e-6) return 0;
        for (int k = 0; k < 3; k++) {
            u[3 * j + k] = up[k] / ulen[j];
            f[3 * j + k] = fo[k] / flen[j];
        }
        flex[j] = acos(clip(dot(u + 3 * j, f + 3 * j), -1.0, 1.0));
    }
    int k_anchor = 0;
    for (int j = 1; j < n; j++)
        if (flex[j] > flex[k_anchor]) k_anchor = j;
    int first = 0;
    while (first < n && !(t[first] >= t[k_anchor] - arm_pre_s)) first++;
    const int nf = n - first;
    /* the hinge axis u x f needs a bent elbow (sin 3 deg); straight-arm rows keep the last */
    for (int j = 0; j < n; j++) {
        double hj[3];
        cross(u + 3 * j, f + 3 * j, hj);
        const double len = sqrt(dot(hj, hj));
        bent[j] = len > 0.05;
        for (int k = 0; k < 3; k++) hinge[3 * j + k] = bent[j] != 0.0 ? hj[k] / len : NAN;
    }
    if (bent[k_anchor] == 0.0 || nf < 4) return 0;
    for (int j = 1; j < n; j++)
        if (bent[j] == 0.0)
            for (int k = 0; k < 3; k++) hinge[3 * j + k] = hinge[3 * (j - 1) + k];
    for (int j = 0; j < n; j++)
        if (hinge[3 * j] != hinge[3 * j])
            for (int k = 0; k < 3; k++) hinge[3 * j + k] = hinge[3 * k_anchor + k];
    const double *u_a = u + 3 * k_anchor, *y_a = hinge + 3 * k_anchor;
    /* the targets: swing (3), twist (unwrapped), flexion, over sigma; tt */
    double *tab = take(arena, 6 * (size_t)nf + LANES * (size_t)nf + LANES);
    if (!tab) return -1;
    double *y[5] = {tab, tab + nf, tab + 2 * nf, tab + 3 * nf, tab + 4 * nf};
    double *tt = tab + 5 * nf;
    vd *g = (vd *)(((uintptr_t)(tab + 6 * nf) + 8 * LANES - 1) & ~(uintptr_t)(8 * LANES - 1));
    for (int j = 0; j < nf; j++) {
        const int r = first + j;
        const double *uj = u + 3 * r, *yj = hinge + 3 * r;
        const double c = clip(dot(uj, u_a), -1.0, 1.0);
        double perp[3], tangent[3] = {0.0, 0.0, 0.0}, carried[3], axis[3], cy[3];
        for (int k = 0; k < 3; k++) perp[k] = uj[k] - c * u_a[k];
        const double s = sqrt(dot(perp, perp));
        const double angle = atan2(s, c);
        const int moving = s > 1e-12;
        if (moving)
            for (int k = 0; k < 3; k++) tangent[k] = perp[k] / s;
        for (int k = 0; k < 3; k++) y[k][j] = tangent[k] * angle;
        if (moving) {
            cross(u_a, tangent, axis);
            rodrigues(y_a, axis, angle, carried);
        } else {
            for (int k = 0; k < 3; k++) carried[k] = y_a[k];
        }
        cross(carried, yj, cy);
        y[3][j] = atan2(dot(cy, uj), dot(carried, yj));
        y[4][j] = flex[r];
        tt[j] = t[r] - t_now;
    }
    npy_unwrap(y[3], nf);  /* the twist, as numpy unwraps it */
    const double inv_n = 1.0 / nf;
    double y_mean[5], sst = 0.0;
    for (int k = 0; k < 5; k++) {
        double sum = 0.0;
        for (int j = 0; j < nf; j++) {
            y[k][j] /= sigma;
            sum += y[k][j];
        }
        y_mean[k] = sum * inv_n;
    }
    for (int k = 0; k < 5; k++)
        for (int j = 0; j < nf; j++) {
            y[k][j] -= y_mean[k];
            sst += y[k][j] * y[k][j];
        }
    /* the grid: every duration and onset, the first of the least costs (row-major) */
    const int points = grid * grid;
    double best = INFINITY, best_amp[5] = {0, 0, 0, 0, 0}, best_mean = 0.0;
    int best_i = 0;
    double dur_b[LANES], t0_b[LANES];
    for (int i0 = 0; i0 < points; i0 += LANES) {
        for (int b = 0; b < LANES; b++) {
            const int i = i0 + b < points ? i0 + b : points - 1;
            dur_b[b] = durations[i / grid];
            t0_b[b] = onsets[i];
        }
        double s[7][LANES];
        arm_block(nf, tt, dur_b, t0_b, y, inv_n, g, s);
        const int valid = points - i0 < LANES ? points - i0 : LANES;
        for (int b = 0; b < valid; b++) {
            const double var = s[1][b];
            if (!(var > 1e-9)) continue;
            double amp[5], explained = 0.0;
            for (int k = 0; k < 5; k++) {
                amp[k] = s[2 + k][b] / var;
                explained += s[2 + k][b] * s[2 + k][b];
            }
            const double ssr = sst - explained / var;
            const double off4 = y_mean[4] - amp[4] * s[0][b];
            const double end = (off4 + amp[4]) * sigma * RAD_TO_DEG;
            const double de = (end - end_deg) / end_sigma_deg;
            const double cost = ssr + de * de + duration_prior[(i0 + b) / grid];
            if (cost < best) {
                best = cost;
                best_i = i0 + b;
                best_mean = s[0][b];
                for (int k = 0; k < 5; k++) best_amp[k] = amp[k];
            }
        }
    }
    if (!(best < INFINITY)) {
        /* numpy's argmin over an all-infinite grid: the first point, var <= 1e-9 there */
        return 0;
    }
    const double duration = durations[best_i / grid], onset = onsets[best_i];
    double off[5];
    for (int k = 0; k < 5; k++) off[k] = y_mean[k] - best_amp[k] * best_mean;
    /* the shoulder's drift over the last 30 ms of the kept samples */
    double drift[3] = {0.0, 0.0, 0.0};
    {
        int n_recent = 0;
        double t_sum = 0.0, s_sum[3] = {0.0, 0.0, 0.0};
        for (int j = 0; j < nf; j++)
            if (tt[j] >= -0.03) {
                n_recent++;
                t_sum += tt[j];
                for (int k = 0; k < 3; k++) s_sum[k] += sh[3 * (first + j) + k];
            }
        if (n_recent >= 2) {
            const double t_mean = t_sum / n_recent;
            double xx = 0.0, xs[3] = {0.0, 0.0, 0.0};
            for (int j = 0; j < nf; j++)
                if (tt[j] >= -0.03) {
                    const double x = tt[j] - t_mean;
                    xx += x * x;
                    for (int k = 0; k < 3; k++)
                        xs[k] += x * (sh[3 * (first + j) + k] - s_sum[k] / n_recent);
                }
            if (xx > 0.0)
                for (int k = 0; k < 3; k++) drift[k] = xs[k] / xx;
        }
    }
    for (int j = 0; j < n; j++) spare[j] = ulen[j];
    const double lu = median(spare, n);
    for (int j = 0; j < n; j++) spare[j] = flen[j];
    const double lf = median(spare, n);
    /* the prediction every DT from the first kept sample to the horizon */
    const long k_first = (long)floor(tt[0] / DT);
    const int np_ = (int)(horizon_steps - k_first + 1);
    if (np_ < 2) return 0;
    double *pred = take(arena, 8 * (size_t)np_);
    if (!pred) return -1;
    double *tg = pred, *px = pred + np_, *py = pred + 2 * np_, *pz = pred + 3 * np_;
    double *ms = pred + 4 * np_, *mt = pred + 5 * np_;
    int k_now = 0;
    /* before the onset and after the end the arm stays put: its directions are reused */
    double x_prev = NAN, up[3] = {0.0, 0.0, 0.0}, fp[3] = {0.0, 0.0, 0.0};
    const double *s_last = sh + 3 * (n - 1);
    for (int j = 0; j < np_; j++) {
        tg[j] = (double)(k_first + j) * DT;
        if (fabs(tg[j]) < fabs(tg[k_now])) k_now = j;
        const double x = clip((tg[j] - onset) / duration, 0.0, 1.0);
        if (x != x_prev) {
        x_prev = x;
        const double progress = x * x * x * (10.0 - 15.0 * x + 6.0 * x * x);
        double p[5];
        for (int k = 0; k < 5; k++) p[k] = (off[k] + best_amp[k] * progress) * sigma;
        /* swing_twist_inverse */
        const double along = dot(p, u_a);
        double sw[3], tangent[3] = {0.0, 0.0, 0.0}, axis[3], carried[3], hinge_p[3];
        for (int k = 0; k < 3; k++) sw[k] = p[k] - along * u_a[k];
        const double angle = sqrt(dot(sw, sw));
        const int moving = angle > 1e-12;
        if (moving)
            for (int k = 0; k < 3; k++) tangent[k] = sw[k] / angle;
        const double ca = cos(angle), sa = sin(angle);
        for (int k = 0; k < 3; k++) up[k] = ca * u_a[k] + sa * tangent[k];
        if (moving) {
            cross(u_a, tangent, axis);
            rodrigues(y_a, axis, angle, carried);
        } else {
            for (int k = 0; k < 3; k++) carried[k] = y_a[k];
        }
        rodrigues(carried, up, p[3], hinge_p);
        double normal[3];
        cross(up, hinge_p, normal);
        const double ct = cos(p[4]), st = sin(p[4]);
        for (int k = 0; k < 3; k++) fp[k] = ct * up[k] - st * normal[k];
        }
        px[j] = s_last[0] + tg[j] * drift[0] + lu * up[0] + lf * fp[0];
        py[j] = s_last[1] + tg[j] * drift[1] + lu * up[1] + lf * fp[1];
        pz[j] = s_last[2] + tg[j] * drift[2] + lu * up[2] + lf * fp[2];
    }
    {
        const double *h_last = hd + 3 * (n - 1);
        const double ox = h_last[0] - px[k_now], oy = h_last[1] - py[k_now];
        const double oz = h_last[2] - pz[k_now];
        for (int j = 0; j < np_; j++) { px[j] += ox; py[j] += oy; pz[j] += oz; }
    }
    /* numpy's gradient along tg (second order inside, first order at the ends) */
    for (int j = 0; j < np_; j++) {
        double v[3];
        if (j == 0 || j == np_ - 1) {
            const int a = j == 0 ? 0 : np_ - 2;
            const double h = tg[a + 1] - tg[a];
            v[0] = (px[a + 1] - px[a]) / h;
            v[1] = (py[a + 1] - py[a]) / h;
            v[2] = (pz[a + 1] - pz[a]) / h;
        } else {
            const double h1 = tg[j] - tg[j - 1], h2 = tg[j + 1] - tg[j];
            const double a = -h2 / (h1 * (h1 + h2)), b = (h2 - h1) / (h1 * h2);
            const double c = h1 / (h2 * (h1 + h2));
            v[0] = a * px[j - 1] + b * px[j] + c * px[j + 1];
            v[1] = a * py[j - 1] + b * py[j] + c * py[j + 1];
            v[2] = a * pz[j - 1] + b * pz[j] + c * pz[j + 1];
        }
        ms[j] = sqrt(dot(v, v));
        mt[j] = tg[j] + t_now;
    }
    double phase_out[4];
    fast_phase(np_, mt, px, py, pz, ms, fraction, phase_out);
    double peak = phase_out[0];
    for (int age = 0; age < hist_count; age++) {
        const int i = ((hist_head - 1 - age) % hist_cap + hist_cap) % hist_cap;
        if (hist[i] < t[k_anchor]) break;
        if (hist[hist_cap + i] > peak) peak = hist[hist_cap + i];
    }
    out[0] = peak;
    out[1] = phase_out[1];
    out[2] = phase_out[2];
    out[3] = phase_out[3];
    out[4] = duration;
    out[5] = (double)nf;
    return 1;
}

/* the swing-twist forecast on the context's rings at io[0] (heads and counts io[1..4]);
   out io[40..45] */
int call_arm(const uint64_t *ctx) {
    double *io = CTX_PTR(5);
    arena_t arena = ctx_arena(ctx);
    return arm_forecast(CTX_PTR(0), (int)ctx[1], (int)io[1], (int)io[2], CTX_PTR(2),
                        (int)ctx[3], (int)io[3], (int)io[4], io[0], CTX_PTR(4), io + 40,
                        &arena);
}

/* ---- the speed-bell forecast (forecast/grid.py, grid_forecast), the last fallback ---- */

/* the grid settings after the swing-twist grid (kernel.py GRID_PARAMETERS): fit_window_s,
   the prediction's steps, max_turn_rad, then 20 durations, their 20 prior terms and 18 phases */
#define GRID_PAR(par, m) \
    (ARM_PAR(par, m) + 3 + 2 * (int)ARM_PAR(par, m)[0] + \
     (int)ARM_PAR(par, m)[0] * (int)ARM_PAR(par, m)[0])
#define GRID_DURATIONS 20
#define GRID_PHASES 18

/* the speed-bell forecast at t_now. Returns 0 without history (out untouched), 1 with out =
   peak_mps, t_peak_s, azimuth_deg, elevation_deg, duration_s, n_samples; -1 when the scratch
   is too small. */
static int grid_forecast(const double *hist, int cap, int head, int count, double t_now,
                         const double *par, double *out, arena_t *arena) {
    const int m = (int)par[14];
    const double *gp = GRID_PAR(par, m);
    const double fit_window_s = gp[0], max_turn = gp[2];
    const int steps = (int)gp[1];
    const double *durations = gp + 3, *prior = gp + 3 + GRID_DURATIONS;
    const double *phases = gp + 3 + 2 * GRID_DURATIONS;
    const double since = t_now - par[15], fraction = par[13];
    int n_obs = 0;
    for (int age = 0; age < count; age++) {
        int i = ((head - 1 - age) % cap + cap) % cap;
        if (hist[i] < since) break;
        n_obs++;
    }
    if (n_obs < 1) return 0;
    const int n_all = n_obs + steps;
    double *buf = take(arena, 6 * (size_t)n_all + 3 * (size_t)n_obs);
    if (!buf) return -1;
    double *t_all = buf, *s_all = buf + n_all, *px = buf + 2 * n_all, *py = buf + 3 * n_all;
    double *pz = buf + 4 * n_all, *tf = buf + 6 * n_all, *sf = tf + n_obs;
    int nf = 0;
    for (int j = 0; j < n_obs; j++) {
        const int i = ((head - n_obs + j) % cap + cap) % cap;
        t_all[j] = hist[i];
        s_all[j] = hist[cap + i];
        px[j] = hist[8 * cap + i];
        py[j] = hist[9 * cap + i];
        pz[j] = hist[10 * cap + i];
        if (t_all[j] >= t_now - fit_window_s) {
            tf[nf] = t_all[j];
            sf[nf] = s_all[j];
            nf++;
        }
    }
    const int newest = ((head - 1) % cap + cap) % cap;
    double v_now[3], a_now[3];
    for (int k = 0; k < 3; k++) {
        v_now[k] = hist[(2 + k) * cap + newest];
        a_now[k] = hist[(5 + k) * cap + newest];
    }
    const double p_now[3] = {px[n_obs - 1], py[n_obs - 1], pz[n_obs - 1]};
    const double speed_now = sqrt(dot(v_now, v_now));
    int k0 = 0;
    for (int j = 1; j < nf; j++)
        if (sf[j] < sf[k0]) k0 = j;
    tf += k0;
    sf += k0;
    nf = nf > 0 ? nf - k0 : 0;
    const double n = nf > 1 ? (double)nf : 1.0;
    double ss = 0.0, s_max = 0.0;
    for (int j = 0; j < nf; j++) {
        ss += sf[j];
        if (j == 0 || sf[j] > s_max) s_max = sf[j];
    }
    const double norm = (speed_now > 1.0 ? speed_now : 1.0) * (speed_now > 1.0 ? speed_now : 1.0);
    double best = INFINITY;
    int best_i = 0, best_j = 0;
    double best_base = 0.0, best_rise = 0.0;
    double *gv = sf + nf;  /* the bell at the samples, for the residual's pass */
    for (int i = 0; i < GRID_DURATIONS; i++) {
        const double d = durations[i], rate = 1.0 / d;  /* numpy divides: equal to an ulp */
        for (int jj = 0; jj < GRID_PHASES; jj++) {
            const double t0 = t_now - phases[jj] * d;
            double sg = 0.0, sgg = 0.0, sgs = 0.0;
            for (int j = 0; j < nf; j++) {
                const double tau = (tf[j] - t0) * rate;
                const double g = tau > 0.0 && tau < 1.0
                                     ? 16.0 * (tau * tau) * ((1.0 - tau) * (1.0 - tau))
                                     : 0.0;
                gv[j] = g;
                sg += g;
                sgg += g * g;
                sgs += g * sf[j];
            }
            const double det = n * sgg - sg * sg;
            const int ok = det > 1e-12;
            double rise = ok ? (n * sgs - sg * ss) / det : 0.0;
            double base = ok ? (ss - rise * sg) / n : 0.0;
            if (base < 0.0) base = 0.0;
            if (rise < s_max - base) rise = s_max - base;
            double resid = 0.0;
            for (int j = 0; j < nf; j++) {
                const double r = (sf[j] - base) - rise * gv[j];
                resid += r * r;
            }
            resid = nf > 0 ? resid / nf : NAN;
            const double cost = resid / norm + prior[i];
            if (cost < best || (i == 0 && jj == 0)) {
                best = cost;
                best_i = i;
                best_j = jj;
                best_base = base;
                best_rise = rise;
            }
        }
    }
    const double duration = durations[best_i];
    const double t0_fit = t_now - phases[best_j] * duration;
    const double peak = best_base + best_rise, base_fit = best_base;
    /* the prediction every 2.5 ms over the horizon, along the osculating arc (arc_path) */
    const double dt = 1.0 / 400.0;
    double tau_n = (t_now - t0_fit) / duration;
    tau_n = tau_n < 0.0 ? 0.0 : (tau_n > 1.0 ? 1.0 : tau_n);
    const double arc_n = 16.0 * (tau_n * tau_n * tau_n / 3.0 - tau_n * tau_n * tau_n * tau_n / 2.0 +
                                 tau_n * tau_n * tau_n * tau_n * tau_n / 5.0);
    double *sp = buf + 5 * n_all;  /* arc lengths of the predicted steps */
    for (int k = 0; k < steps; k++) {
        const double tp = t_now + (double)(k + 1) * dt;
        const double tau = clip((tp - t0_fit) / duration, 0.0, 1.0);
        const double arc =
            16.0 * (tau * tau * tau / 3.0 - tau * tau * tau * tau / 2.0 +
                    tau * tau * tau * tau * tau / 5.0);
        sp[k] = (peak - base_fit) * duration * (arc - arc_n) + base_fit * (tp - t_now);
        t_all[n_obs + k] = tp;
        s_all[n_obs + k] =
            base_fit + (peak - base_fit) * 16.0 * (tau * tau) * ((1.0 - tau) * (1.0 - tau));
    }
    const double total = steps > 0 ? sp[steps - 1] : 0.0;
    double e[3] = {0.0, 0.0, 0.0}, nrm[3] = {0.0, 0.0, 0.0}, kappa = 0.0;
    int mode = 0;  /* 0: stay at p_now, 1: a straight line, 2: the arc */
    if (speed_now >= 1e-9 && steps > 0) {
        for (int k = 0; k < 3; k++) e[k] = v_now[k] / speed_now;
        const double along = dot(a_now, e);
        double a_perp[3];
        for (int k = 0; k < 3; k++) a_perp[k] = a_now[k] - along * e[k];
        const double a_len = sqrt(dot(a_perp, a_perp));
        kappa = a_len / (speed_now * speed_now);
        if (!(kappa > 1e-9 && isfinite(kappa))) {
            mode = 1;
        } else {
            mode = 2;
            if (kappa * fabs(total) > max_turn) kappa = max_turn / fabs(total);
            for (int k = 0; k < 3; k++) nrm[k] = a_perp[k] / a_len;
        }
    }
    for (int k = 0; k < steps; k++) {
        double q[3];
        for (int c = 0; c < 3; c++) {
            if (mode == 0) {
                q[c] = p_now[c];
            } else if (mode == 1) {
                q[c] = p_now[c] + sp[k] * e[c];
            } else {
                const double phi = kappa * sp[k];
                q[c] = (p_now[c] + (sin(phi) / kappa) * e[c]) + ((1.0 - cos(phi)) / kappa) * nrm[c];
            }
        }
        px[n_obs + k] = q[0];
        py[n_obs + k] = q[1];
        pz[n_obs + k] = q[2];
    }
    double phase_out[4];
    fast_phase(n_all, t_all, px, py, pz, s_all, fraction, phase_out);
    out[0] = peak;
    out[1] = t0_fit + 0.5 * duration;
    out[2] = phase_out[2];
    out[3] = phase_out[3];
    out[4] = duration;
    out[5] = (double)nf;
    return 1;
}

/* the speed-bell forecast on the context's history ring at io[0] (head and count io[3..4]);
   out io[40..45] */
int call_grid(const uint64_t *ctx) {
    double *io = CTX_PTR(5);
    arena_t arena = ctx_arena(ctx);
    return grid_forecast(CTX_PTR(2), (int)ctx[3], (int)io[3], (int)io[4], io[0], CTX_PTR(4),
                         io + 40, &arena);
}
