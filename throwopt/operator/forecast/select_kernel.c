/* One forecast frame in one call: the chain forecast's hand-over to its fallbacks
   (forecast/forecaster.py, Forecaster._forecast with forecast_method "chain") and the error
   bounds of the forecast it issues (forecast/bounds.py, with_bounds, and the two clocks'
   spread, Forecaster._bounded).
   Compiled as one unit after kernel.c and arm_kernel.c (kernel.py joins the sources): it uses
   their forecasts, arena, CTX_PTR and parameter offsets. */

/* the selection's settings after the speed bell's grid (kernel.py SELECT_PARAMETERS):
   line_max_rms_m, RMS_REFERENCE_DEG, then one error-bound table per method code (BOUND_ROW
   values each: the number of knots, then BOUND_KNOTS knots, speed bounds, azimuth bounds) */
#define SELECT_PAR(par, m) (GRID_PAR(par, m) + 3 + 2 * GRID_DURATIONS + GRID_PHASES)
#define BOUND_KNOTS 9
#define BOUND_ROW (1 + 3 * BOUND_KNOTS)
/* the method codes (kernel.py METHODS) */
#define METHOD_CHAIN 0
#define METHOD_TWO_CLOCK 1
#define METHOD_LINE 2
#define METHOD_ARM 3
#define METHOD_GRID 4

/* bounds._interpolate: linear between the knots, flat beyond the end knots */
static double interpolate(int n, const double *knots, const double *values, double x) {
    if (x <= knots[0]) return values[0];
    for (int k = 1; k < n; k++)
        if (x <= knots[k]) {
            const double w = (x - knots[k - 1]) / (knots[k] - knots[k - 1]);
            return values[k - 1] + w * (values[k] - values[k - 1]);
        }
    return values[n - 1];
}

/* bounds.error_bounds of a method's table at speed_fraction, with the chain fit's RMS
   residual fit_rms_deg (NaN: not a chain forecast); out: speed bound, azimuth bound [deg] */
static void error_bounds(const double *table, double speed_fraction, double fit_rms_deg,
                         double rms_reference_deg, double *out) {
    if (speed_fraction != speed_fraction) {
        out[0] = NAN;
        out[1] = NAN;
        return;
    }
    const int n = (int)table[0];
    const double *knots = table + 1, *speed = knots + BOUND_KNOTS, *azimuth = speed + BOUND_KNOTS;
    /* Python's max(f, 0.0) and min(., 1.0) */
    double f = 0.0 > speed_fraction ? 0.0 : speed_fraction;
    f = 1.0 < f ? 1.0 : f;
    const double left = 1.0 - f;
    double scale = 1.0;
    if (fit_rms_deg == fit_rms_deg) {
        const double r = fit_rms_deg / rms_reference_deg;
        scale = r > 1.0 ? r : 1.0;
    }
    out[0] = scale * interpolate(n, knots, speed, left);
    const double a = scale * interpolate(n, knots, azimuth, left);
    out[1] = 180.0 < a ? 180.0 : a;
}

/* bounds.path_progress of a hand-path forecast made at t_now: m(x), x the clock's phase now */
static double path_progress(double t_now, double t_peak, double duration) {
    if (!(duration > 0.0)) return NAN;
    const double x = clip(0.5 + (t_now - t_peak) / duration, 0.0, 1.0);
    return x * x * x * (10.0 + x * (6.0 * x - 15.0));
}

/* the forecast the detector issues at io[0], the chain's result in io[10..19] (chain_status 1)
   or none (0): the chain when its residual is at most chain_max_rms and it does not put the peak
   behind a hand at its fastest yet and still gaining speed (Forecaster._is_behind); else the
   hand path when its residual is at most line_max_rms_m (tried when the chain exists or the arm
   ring has samples); else the swing-twist arm; else the chain; else the speed bell. Then its
   error bounds, widened to the two clocks' spread for a chain forecast (with warm, no
   fallback runs: the chain or nothing). Writes io[48..57]:
   method code (-1: none in the kernel, the speed bell has no history: the caller runs the
   numpy one), peak_mps, t_peak_s, azimuth_deg, elevation_deg, duration_s, n_samples,
   speed_error_bound, azimuth_error_bound_deg, fit_rms_deg. Returns 1, or -1 when the scratch is
   too small. */
static int select_forecast(const uint64_t *ctx, int chain_status, int warm) {
    double *io = CTX_PTR(5);
    const double *par = CTX_PTR(4), *hist = CTX_PTR(2);
    const int m = (int)par[14], hist_cap = (int)ctx[3];
    const int hist_head = (int)io[3], hist_count = (int)io[4];
    const double *sp = SELECT_PAR(par, m);
    const double line_max_rms = sp[0], rms_reference = sp[1];
    const double max_chain_rms = par[16 + 2 * m + 7 + 6];
    const double t_now = io[0];
    const double *chain = io + 10;
    const int newest = ((hist_head - 1) % hist_cap + hist_cap) % hist_cap;
    const double *from = NULL;
    int code = -1;
    if (chain_status) {
        int is_behind = 0;
        if (!(chain[3] > t_now) && hist_count && !(hist[hist_cap + newest] < chain[2])) {
            const double *v = hist + 2 * hist_cap, *a = hist + 5 * hist_cap;
            is_behind = v[newest] * a[newest] + v[hist_cap + newest] * a[hist_cap + newest] +
                            v[2 * hist_cap + newest] * a[2 * hist_cap + newest] >
                        0.0;
        }
        if (chain[0] <= max_chain_rms && !is_behind) {
            code = chain[7] != 0.0 ? METHOD_TWO_CLOCK : METHOD_CHAIN;
            from = chain + 2;
        }
    }
    if (code < 0 && warm) {
        io[48] = -1.0;
        return 1;
    }
    if (code < 0 && line_max_rms > 0.0 && (chain_status || (int)io[2] > 0)) {
        const int status = call_line(ctx);
        if (status < 0) return -1;
        if (status && io[38] <= line_max_rms) {
            code = METHOD_LINE;
            from = io + 32;
        }
    }
    if (code < 0) {
        const int status = call_arm(ctx);
        if (status < 0) return -1;
        if (status) {
            code = METHOD_ARM;
            from = io + 40;
        }
    }
    if (code < 0 && chain_status) {
        code = chain[7] != 0.0 ? METHOD_TWO_CLOCK : METHOD_CHAIN;
        from = chain + 2;
    }
    if (code < 0) {
        const int status = call_grid(ctx);
        if (status < 0) return -1;
        if (!status) {
            io[48] = -1.0;
            return 1;
        }
        code = METHOD_GRID;
        from = io + 40;
    }
    double *out = io + 48;
    const int is_chain = code == METHOD_CHAIN || code == METHOD_TWO_CLOCK;
    double peak, t_peak, azimuth, elevation, duration, n_samples;
    if (is_chain) { /* rms, duration, peak, t_peak, azimuth, elevation, n */
        duration = chain[1];
        peak = chain[2];
        t_peak = chain[3];
        azimuth = chain[4];
        elevation = chain[5];
        n_samples = chain[6];
    } else { /* peak, t_peak, azimuth, elevation, duration, n */
        peak = from[0];
        t_peak = from[1];
        azimuth = from[2];
        elevation = from[3];
        duration = from[4];
        n_samples = from[5];
    }
    const double current = hist_count ? hist[hist_cap + newest] : 0.0;
    const double fit_rms_deg = is_chain ? chain[0] * RAD_TO_DEG : NAN;
    double fraction;
    if (code == METHOD_LINE)
        fraction = path_progress(t_now, t_peak, duration);
    else
        fraction = peak > 0.0 ? current / peak : 0.0;
    double bounds[2];
    error_bounds(sp + 2 + BOUND_ROW * code, fraction, fit_rms_deg, rms_reference, bounds);
    if (is_chain && (chain[8] > bounds[0] || chain[9] > bounds[1])) {
        /* the one-clock and the two-clock forecasts lie further apart than the bounds:
           the bounds take in both (Python's max and min) */
        if (chain[8] > bounds[0]) bounds[0] = chain[8];
        const double a = chain[9] > bounds[1] ? chain[9] : bounds[1];
        bounds[1] = 180.0 < a ? 180.0 : a;
    }
    out[0] = (double)code;
    out[1] = peak;
    out[2] = t_peak;
    out[3] = azimuth;
    out[4] = elevation;
    out[5] = duration;
    out[6] = n_samples;
    out[7] = bounds[0];
    out[8] = bounds[1];
    out[9] = fit_rms_deg;
    return 1;
}

/* the issued forecast at io[0] in one call: the chain forecast (io[10..19], its status
   io[27]), then the selection (io[48..57]). Returns 1, or -1 when the scratch is too small. */
int call_forecast(const uint64_t *ctx) {
    double *io = CTX_PTR(5);
    const int status = call_chain(ctx);
    if (status < 0) return -1;
    io[27] = status;
    return select_forecast(ctx, status, 0);
}
