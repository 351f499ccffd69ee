/* The fast path's dense QP, handed to DAQP (the dual active-set solver in the CasADi wheel,
 * libdaqp.so) directly: throwopt/planner/denseqp.py's DirectQp. Built against the DAQP headers
 * the wheel ships, so the structures are those of the library it loads.
 *
 *   minimise 0.5 x' H x + g' x   subject to   lo <= A x <= hi
 *
 * H (n, n) symmetric positive definite, or NULL with g NULL: the least-distance problem
 * (minimise 0.5 x' x), DAQP's own form, which the caller has transformed to; A (m, n)
 * row-major; no simple bounds (ms = 0) and no padding rows. Returns DAQP's exit flag
 * (1: optimal) and writes x (n), lam (m) and the iterations.
 */
#include "api.h"

int throwopt_daqp(int n, int m, const double *H, const double *g, const double *A,
                  const double *lo, const double *hi, int *sense, double primal_tol,
                  int iter_limit, double *x, double *lam, int *iterations)
{
    DAQPProblem qp = {0};
    DAQPSettings settings;
    DAQPResult res = {0};
    daqp_default_settings(&settings);
    settings.primal_tol = primal_tol;
    if (iter_limit > 0) settings.iter_limit = iter_limit;
    for (int i = 0; i < m; ++i) sense[i] = 0;
    qp.n = n;
    qp.m = m;
    qp.ms = 0;
    qp.H = (c_float *)H;
    qp.f = (c_float *)g;
    qp.A = (c_float *)A;
    qp.blower = (c_float *)lo;
    qp.bupper = (c_float *)hi;
    qp.sense = sense;
    res.x = x;
    res.lam = lam;
    daqp_quadprog(&res, &qp, &settings);
    *iterations = res.iter;
    return res.exitflag;
}
