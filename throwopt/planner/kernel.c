/* The fast path's constraint Jacobian: the chain rule from the point function's Jacobians
 * (wrt z = (q, dq, ddq) at each of the P points) to the reduced unknowns theta, for the rows
 * of throwopt/planner/condensed.py's CondensedProblem.add_jacobians (its numpy code is the
 * reference; tests/test_planner_kernel.py compares them). See throwopt.planner.kernel.py.
 *
 * Layouts (all float64):
 *   y    (P, ny) row-major: the point function's outputs at each point
 *   jac  column-major (ny, P w), w = 3 nq: jac[(p w + m nq + j) ny + i] = d y_i / d z_(m, j) at p
 *   G    (P, 3, nb) row-major: d z_(m, j) / d theta_(b, j) at point p (the same for every j)
 *   C    (rows, nb nq) row-major, theta column b nq + j; rows: P nq torques, n_hold holds,
 *        1 push, 7 release (ball velocity 3, the normal in the release frame 3, separation)
 *   Jr   (N nq, nb nq) row-major: the effort residuals (the middle point of each frame)
 */
#include <math.h>
#include <string.h>

typedef int (*point_fn)(const double **arg, double **res, long long *iw, double *w, int mem);

typedef struct {
    int P, nq, nb, ny, split, n_hold, push_pt, rel_pt;
    double g0;
    const int *hold_pts;     /* n_hold */
    const double *G;         /* P 3 nb */
    const double *tau_limit; /* nq */
    const double *effort;    /* nq */
    const double *gravity;   /* 3 */
    /* the evaluation's */
    int N;
    double h;
    const double *offset;    /* P: each point's instant in its frame [s] */
    const double *q_mid;     /* nq */
    const double *q_half;    /* nq */
    const double *dq_limit;  /* nq */
    const double *vel_scale; /* (N + 1) nq */
    point_fn point;
    long long *iw;
    double *w;
    point_fn point_value;    /* the point function's outputs alone (no Jacobian), or NULL */
    int n_c;                 /* constraint rows */
    const double *lo, *hi;   /* n_c: their scaled bounds (+-inf where open) */
    /* the point function in parts (throwopt/planner/pointparts.py), each in its layout and NaN
     * in the outputs it does not compute, or NULL (then the whole function there): the points
     * before the release point (carried: tau_loaded, n_pocket, a_ball) and after it (braking:
     * tau_free), with their Jacobians and without */
    point_fn carried, carried_value, braking, braking_value;
} jac_setup;

/* The function that evaluates point p: its part (with the Jacobian or without), else the whole
 * point function (NULL: no function without the Jacobian) */
static point_fn point_at(const jac_setup *s, int p, int with_jacobian)
{
    point_fn part = NULL;
    if (p < s->rel_pt) part = with_jacobian ? s->carried : s->carried_value;
    else if (p > s->rel_pt) part = with_jacobian ? s->braking : s->braking_value;
    if (part) return part;
    return with_jacobian ? s->point : s->point_value;
}

/* row[b nq + j] = sum_m jz[m nq + j] G[p, m, b] * factor */
static void chain_row(const jac_setup *s, const double *jz, int p, double factor, double *row)
{
    const int nq = s->nq, nb = s->nb;
    const double *g = s->G + (long)p * 3 * nb;
    for (int b = 0; b < nb; ++b) {
        const double g0 = g[b] * factor, g1 = g[nb + b] * factor, g2 = g[2 * nb + b] * factor;
        double *out = row + b * nq;
        if (g0 == 0.0 && g1 == 0.0 && g2 == 0.0) {
            for (int j = 0; j < nq; ++j) out[j] = 0.0;
            continue;
        }
        for (int j = 0; j < nq; ++j)
            out[j] = jz[j] * g0 + jz[nq + j] * g1 + jz[2 * nq + j] * g2;
    }
}

int throwopt_jacobian(const jac_setup *s, const double *y, const double *jac, const double *frame,
                      double *C, double *Jr, double *scratch)
{
    const int P = s->P, nq = s->nq, ny = s->ny, w = 3 * nq, n = s->nb * nq;
    const int iv = 2 * nq, in_ = 2 * nq + 3, ia = 2 * nq + 6;
    const double *d = frame + 6;
    double *jz = scratch; /* w */
    long row = 0;
    for (int p = 0; p < P; ++p) {
        const int sel = p < s->split ? 0 : nq;
        const double *jp = jac + (long)p * w * ny;
        for (int i = 0; i < nq; ++i, ++row) {
            for (int c = 0; c < w; ++c) jz[c] = jp[(long)c * ny + sel + i];
            double *out = C + row * n;
            chain_row(s, jz, p, 1.0 / s->tau_limit[i], out);
            if (p % 3 == 1) {
                double *r = Jr + ((long)(p / 3) * nq + i) * n;
                const double scale = s->effort[i] * s->tau_limit[i];
                for (int k = 0; k < n; ++k) r[k] = out[k] * scale;
            }
        }
    }
    for (int h = 0; h < s->n_hold; ++h, ++row) {
        const int p = s->hold_pts[h];
        const double *jp = jac + (long)p * w * ny, *yp = y + (long)p * ny;
        double normal[3], acc[3];
        for (int c = 0; c < 3; ++c) {
            normal[c] = yp[in_ + c];
            acc[c] = yp[ia + c] - s->gravity[c];
        }
        for (int k = 0; k < w; ++k) {
            const double *col = jp + (long)k * ny;
            jz[k] = normal[0] * col[ia] + normal[1] * col[ia + 1] + normal[2] * col[ia + 2] +
                    acc[0] * col[in_] + acc[1] * col[in_ + 1] + acc[2] * col[in_ + 2];
        }
        chain_row(s, jz, p, 1.0 / s->g0, C + row * n);
    }
    {
        const double *jp = jac + (long)s->push_pt * w * ny;
        for (int k = 0; k < w; ++k) {
            const double *col = jp + (long)k * ny;
            jz[k] = d[0] * col[ia] + d[1] * col[ia + 1] + d[2] * col[ia + 2];
        }
        chain_row(s, jz, s->push_pt, 1.0 / s->g0, C + row * n);
        ++row;
    }
    {
        const double *jp = jac + (long)s->rel_pt * w * ny;
        for (int r = 0; r < 7; ++r, ++row) {
            for (int k = 0; k < w; ++k) {
                const double *col = jp + (long)k * ny;
                if (r < 3) {
                    jz[k] = col[iv + r];
                } else if (r < 6) {
                    const double *e = frame + 3 * (r - 3);
                    jz[k] = e[0] * col[in_] + e[1] * col[in_ + 1] + e[2] * col[in_ + 2];
                } else {
                    jz[k] = d[0] * col[ia] + d[1] * col[ia + 1] + d[2] * col[ia + 2];
                }
            }
            chain_row(s, jz, s->rel_pt, r == 6 ? 1.0 / s->g0 : 1.0, C + row * n);
        }
    }
    return 0;
}

/* The largest violation of any row and their l1 sum (each NaN when a row's distance to a bound
 * is: as numpy's max and sum of condensed.py's violation() and _l1()). */
static void violation_l1(const jac_setup *s, const double *c, double *measures)
{
    double worst = 0.0, below = 0.0, above = 0.0;
    int nan = 0;
    for (int i = 0; i < s->n_c; ++i) {
        const double under = s->lo[i] - c[i], over = c[i] - s->hi[i];
        if (under != under || over != over) nan = 1;
        if (under > 0.0) {
            below += under;
            if (under > worst) worst = under;
        }
        if (over > 0.0) {
            above += over;
            if (over > worst) worst = over;
        }
    }
    measures[0] = nan ? NAN : worst;
    measures[1] = nan ? NAN : below + above;
}

/* X (N + 1, 2 nq), c (rows), r (N nq + (N + 1) nq), y (P, ny), jac (as above; NULL: only the
 * outputs, by point_value), measures (2: the largest violation and the l1 violation of c);
 * returns the point function's status (0: fine, -1: jac NULL without point_value) */
int throwopt_evaluate(const jac_setup *s, const double *a, const double *x0,
                      const double *v_target, const double *frame, double *X, double *c,
                      double *r, double *y, double *jac, double *z, double *measures)
{
    const int N = s->N, nq = s->nq, P = s->P, ny = s->ny, w = 3 * nq, n2 = 2 * nq;
    const double h = s->h;
    const int iv = 2 * nq, in_ = 2 * nq + 3, ia = 2 * nq + 6;
    const double *d = frame + 6;
    for (int j = 0; j < n2; ++j) X[j] = x0[j];
    for (int k = 0; k < N; ++k) {
        const double *xk = X + k * n2, *ak = a + k * nq;
        double *xn = X + (k + 1) * n2;
        for (int j = 0; j < nq; ++j) {
            xn[j] = xk[j] + h * xk[nq + j] + 0.5 * h * h * ak[j];
            xn[nq + j] = xk[nq + j] + h * ak[j];
        }
    }
    for (int p = 0; p < P; ++p) {
        const int k = p / 3;
        const double t = s->offset[p];
        const double *xk = X + k * n2, *ak = a + k * nq;
        for (int j = 0; j < nq; ++j) {
            z[j] = xk[j] + t * xk[nq + j] + 0.5 * t * t * ak[j];
            z[nq + j] = xk[nq + j] + t * ak[j];
            z[2 * nq + j] = ak[j];
        }
        const double *arg[1] = {z};
        double *res[2] = {y + (long)p * ny, jac ? jac + (long)p * w * ny : NULL};
        const point_fn f = point_at(s, p, jac != NULL);
        if (!f) return -1;
        const int status = f(arg, res, s->iw, s->w, 0);
        if (status) return status;
    }
    long i = 0;
    for (int p = 0; p < P; ++p) {
        const double *yp = y + (long)p * ny + (p < s->split ? 0 : nq);
        for (int j = 0; j < nq; ++j) c[i++] = yp[j] / s->tau_limit[j];
    }
    for (int q = 0; q < s->n_hold; ++q) {
        const double *yp = y + (long)s->hold_pts[q] * ny;
        double sum = 0.0;
        for (int e = 0; e < 3; ++e) sum += (yp[ia + e] - s->gravity[e]) * yp[in_ + e];
        c[i++] = sum / s->g0;
    }
    {
        const double *yp = y + (long)s->push_pt * ny;
        double sum = 0.0;
        for (int e = 0; e < 3; ++e) sum += (yp[ia + e] - s->gravity[e]) * d[e];
        c[i++] = sum / s->g0;
    }
    {
        const double *yp = y + (long)s->rel_pt * ny;
        for (int e = 0; e < 3; ++e) c[i++] = yp[iv + e] - v_target[e];
        for (int row = 0; row < 3; ++row) {
            const double *f = frame + 3 * row;
            c[i++] = yp[in_] * f[0] + yp[in_ + 1] * f[1] + yp[in_ + 2] * f[2];
        }
        double sum = 0.0;
        for (int e = 0; e < 3; ++e) sum += (yp[ia + e] - s->gravity[e]) * d[e];
        c[i++] = sum / s->g0;
    }
    for (int k = 1; k <= N; ++k)
        for (int j = 0; j < nq; ++j) c[i++] = (X[k * n2 + j] - s->q_mid[j]) / s->q_half[j];
    for (int k = 1; k <= N; ++k)
        for (int j = 0; j < nq; ++j) c[i++] = X[k * n2 + nq + j] / s->dq_limit[j];
    long m = 0;
    for (int k = 0; k < N; ++k) {
        const double *yp = y + (long)(3 * k + 1) * ny + (3 * k + 1 < s->split ? 0 : nq);
        for (int j = 0; j < nq; ++j) r[m++] = yp[j] * s->effort[j];
    }
    for (int k = 0; k <= N; ++k)
        for (int j = 0; j < nq; ++j) r[m++] = X[k * n2 + nq + j] * s->vel_scale[k * nq + j];
    violation_l1(s, c, measures);
    return 0;
}

/* The 1 ms samples of a plan and the frames' points (throwopt/planner/samples.py's PlanSampler):
 * the state at each evaluated instant of the frames' exact quadratics, and its torque by the
 * generated RNEA of the model with the ball (loaded) or without it. */
typedef struct {
    int n, nq, N;           /* evaluated instants, joints, frames */
    const int *frame_of;    /* n: the frame whose start state it starts from (N: at rest at the end) */
    const double *offset;   /* n: its instant inside that frame [s] */
    const int *loaded;      /* n: with the ball (1) or without (0) */
    point_fn rnea_loaded, rnea_free;
    long long *iw;
    double *w;
} sample_setup;

/* X (N + 1, 2 nq), A (N, nq); q, dq, ddq, tau (n, nq) row-major; returns the RNEA's status */
int throwopt_samples(const sample_setup *s, const double *X, const double *A, double *q,
                     double *dq, double *ddq, double *tau)
{
    const int nq = s->nq, n2 = 2 * s->nq;
    for (int i = 0; i < s->n; ++i) {
        const int k = s->frame_of[i];
        double *qi = q + (long)i * nq, *dqi = dq + (long)i * nq, *ai = ddq + (long)i * nq;
        if (k >= s->N) {
            const double *xk = X + (long)s->N * n2;
            for (int j = 0; j < nq; ++j) {
                qi[j] = xk[j];
                dqi[j] = 0.0;
                ai[j] = 0.0;
            }
        } else {
            const double t = s->offset[i];
            const double *xk = X + (long)k * n2, *ak = A + (long)k * nq;
            for (int j = 0; j < nq; ++j) {
                qi[j] = xk[j] + t * xk[nq + j] + 0.5 * t * t * ak[j];
                dqi[j] = xk[nq + j] + t * ak[j];
                ai[j] = ak[j];
            }
        }
        double z[3 * 16];
        if (nq > 16) return -1;
        for (int j = 0; j < nq; ++j) {
            z[j] = qi[j];
            z[nq + j] = dqi[j];
            z[2 * nq + j] = ai[j];
        }
        const double *arg[1] = {z};
        double *res[1] = {tau + (long)i * nq};
        int status = (s->loaded[i] ? s->rnea_loaded : s->rnea_free)(arg, res, s->iw, s->w, 0);
        if (status) return status;
    }
    return 0;
}

/* Whether every sample is within the limits, tol of slack, as samples.py's limit_problem: q in
 * [min_q - tol, max_q + tol], |dq| <= max_dq + tol, |tau| <= max_tau + tol (a NaN fails every
 * comparison). q, dq, tau (n, nq) row-major; the limits (nq). 1: within, 0: not. */
int throwopt_within_limits(int n, int nq, const double *q, const double *dq, const double *tau,
                           const double *min_q, const double *max_q, const double *max_dq,
                           const double *max_tau, double tol)
{
    for (int i = 0; i < n; ++i) {
        const double *qi = q + (long)i * nq, *dqi = dq + (long)i * nq, *ti = tau + (long)i * nq;
        for (int j = 0; j < nq; ++j) {
            if (!(qi[j] >= min_q[j] - tol) || !(qi[j] <= max_q[j] + tol)) return 0;
            if (!(fabs(dqi[j]) <= max_dq[j] + tol) || !(fabs(ti[j]) <= max_tau[j] + tol)) return 0;
        }
    }
    return 1;
}
