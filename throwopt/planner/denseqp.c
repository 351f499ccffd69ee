/* The fast path's dense QP, handed to DAQP (the dual active-set solver in the CasADi wheel,
 * libdaqp.so) directly: throwopt/planner/denseqp.py's DirectQp. Built against the DAQP headers
 * the wheel ships, so the structures are those of the library it loads.
 *
 *   minimise 0.5 x' H x + g' x   subject to   lba <= A x <= uba
 *
 * with H = U' U (U upper triangular, column-major (n, n)) and the rows already whitened by the
 * caller, M = A U^-1 (row-major (m, n); BLAS does that product). With x = U^-1 (w - v) and
 * v = U^-T g it is DAQP's own least-distance form
 *
 *   minimise 0.5 w' w   subject to   lba + M v <= M w <= uba + M v
 *
 * (bounds beyond +-1e20 clamped there); no simple bounds (ms = 0) and no padding rows. The
 * least-distance problem's multipliers are the QP's (w + M' lam = 0 is H x + g + A' lam = 0
 * multiplied by U^-T).
 *
 * sense (m) is DAQP's starting state of each row with warm (1: ACTIVE, 3: ACTIVE at the lower
 * bound, 0: inactive); a warm start that does not end optimal is solved again from cold (sense
 * cleared). Returns DAQP's exit flag (1: optimal) and writes lam (m), the iterations, and on
 * success x (n), max |lam| and whether x is finite and holds every row within 1e-6 relative
 * (DAQP's own tolerance is relative: the check of denseqp.py's _checked). lo, hi (m) and v (n)
 * are scratch, w (n) DAQP's answer.
 */
#include <math.h>

#include "api.h"

static int daqp_ldp_solve(int n, int m, const double *M, double *lo, double *hi, int *sense,
                          double primal_tol, int iter_limit, double *w, double *lam,
                          int *iterations)
{
    DAQPProblem qp = {0};
    DAQPSettings settings;
    DAQPResult res = {0};
    daqp_default_settings(&settings);
    settings.primal_tol = primal_tol;
    if (iter_limit > 0) settings.iter_limit = iter_limit;
    qp.n = n;
    qp.m = m;
    qp.ms = 0;
    qp.A = (c_float *)M;
    qp.blower = lo;
    qp.bupper = hi;
    qp.sense = sense;
    res.x = w;
    res.lam = lam;
    daqp_quadprog(&res, &qp, &settings);
    *iterations = res.iter;
    return res.exitflag;
}

int throwopt_qp(int n, int m, const double *U, const double *g, const double *M,
                const double *A, const double *lba, const double *uba, int *sense, int warm,
                double primal_tol, int iter_limit, double *lo, double *hi, double *v, double *w,
                double *x, double *lam, int *iterations, double *lam_max, int *holds)
{
    const double big = 1e20;
    /* v = U^-T g: forward substitution with U' (lower), U's columns contiguous */
    for (int i = 0; i < n; ++i) {
        double sum = g[i];
        const double *col = U + (long)i * n;
        for (int k = 0; k < i; ++k) sum -= col[k] * v[k];
        v[i] = sum / col[i];
    }
    for (int i = 0; i < m; ++i) {
        const double *row = M + (long)i * n;
        double shift = 0.0;
        for (int j = 0; j < n; ++j) shift += row[j] * v[j];
        const double l = lba[i] + shift, u = uba[i] + shift;
        lo[i] = l > -big ? l : -big; /* as numpy's maximum: NaN stays NaN */
        hi[i] = u < big ? u : big;
        if (l != l) lo[i] = l;
        if (u != u) hi[i] = u;
    }
    int flag = 0;
    if (warm) flag = daqp_ldp_solve(n, m, M, lo, hi, sense, primal_tol, iter_limit, w, lam, iterations);
    if (flag != 1) {
        for (int i = 0; i < m; ++i) sense[i] = 0;
        flag = daqp_ldp_solve(n, m, M, lo, hi, sense, primal_tol, iter_limit, w, lam, iterations);
    }
    *holds = 0;
    if (flag != 1) return flag;
    /* x = U^-1 (w - v): back substitution */
    for (int i = n - 1; i >= 0; --i) {
        double sum = w[i] - v[i];
        for (int k = i + 1; k < n; ++k) sum -= U[i + (long)k * n] * x[k];
        x[i] = sum / U[i + (long)i * n];
    }
    for (int i = 0; i < n; ++i)
        if (!isfinite(x[i])) return flag;
    /* the rows at x, within 1e-6 of their largest magnitude (plus one) */
    double largest = 0.0;
    for (int i = 0; i < m; ++i) {
        const double *row = A + (long)i * n;
        double sum = 0.0;
        for (int j = 0; j < n; ++j) sum += row[j] * x[j];
        lo[i] = sum; /* lo is free again: the rows' values */
        if (fabs(sum) > largest) largest = fabs(sum);
    }
    const double tol = 1e-6 * (1.0 + largest);
    for (int i = 0; i < m; ++i)
        if (lo[i] < lba[i] - tol || lo[i] > uba[i] + tol) return flag;
    double top = 0.0;
    for (int i = 0; i < m; ++i)
        if (fabs(lam[i]) > top) top = fabs(lam[i]);
    *lam_max = top;
    *holds = 1;
    return flag;
}
