/* The hand's causal velocity and acceleration (operator/velocity.py, fit_hand) as C over the
   detector's hand ring, the same operations in the same order (equal to the Python bit for
   bit). Compiled as one unit after kernel.c (kernel.py joins the sources): it uses CTX_PTR. */

/* the quadratic least-squares fit of the hand samples over the window ending at t_now, on the
   hand ring ctx[8] (capacity ctx[9]; columns t, x, y, z in the detector's forward frame):
   io[64] t_now, io[65] the ring's head, io[66] its count, io[67] window_s, io[68]
   min_samples; out io[70..78] vx, vy, vz, ax, ay, az, px, py, pz at t_now. Returns 1, or 0
   with no estimate (fewer than min_samples samples, or a singular fit). */
int call_velocity(const uint64_t *ctx) {
    double *io = CTX_PTR(5);
    const double *ring = CTX_PTR(8);
    const int cap = (int)ctx[9];
    if (!ring || cap < 1) return 0;
    const double t_now = io[64], window_s = io[67];
    const int head = (int)io[65], count = (int)io[66], min_samples = (int)io[68];
    const double *ts = ring, *xs = ring + cap, *ys = ring + 2 * cap, *zs = ring + 3 * cap;
    const double scale = 1.0 / window_s;
    double s1 = 0.0, s2 = 0.0, s3 = 0.0, s4 = 0.0;
    double bx0 = 0.0, bx1 = 0.0, bx2 = 0.0, by0 = 0.0, by1 = 0.0, by2 = 0.0;
    double bz0 = 0.0, bz1 = 0.0, bz2 = 0.0;
    int n = 0;
    int i = head - 1;
    for (int k = 0; k < count; k++) {
        if (i < 0) i += cap;
        const double d = (ts[i] - t_now) * scale;
        /* the window stretches (to at most 2.5 windows) until it holds enough samples */
        if (d < -1.0 - 1e-9 && (n >= min_samples || d < -2.5)) break;
        const double d2 = d * d;
        s1 += d;
        s2 += d2;
        s3 += d2 * d;
        s4 += d2 * d2;
        const double x = xs[i], y = ys[i], z = zs[i];
        bx0 += x;
        bx1 += x * d;
        bx2 += x * d2;
        by0 += y;
        by1 += y * d;
        by2 += y * d2;
        bz0 += z;
        bz1 += z * d;
        bz2 += z * d2;
        n++;
        i--;
    }
    if (n < min_samples) return 0;
    const double s0 = (double)n;
    /* normal equations [[s0 s1 s2][s1 s2 s3][s2 s3 s4]] c = b, by Cramer's rule */
    const double c00 = s2 * s4 - s3 * s3;
    const double c01 = s1 * s4 - s2 * s3;
    const double c02 = s1 * s3 - s2 * s2;
    const double det = s0 * c00 - s1 * c01 + s2 * c02;
    if (fabs(det) < 1e-12) return 0;
    const double inv = 1.0 / det;
    const double m00 = c00, m01 = -(s1 * s4 - s3 * s2), m02 = s1 * s3 - s2 * s2;
    const double m11 = s0 * s4 - s2 * s2, m12 = -(s0 * s3 - s2 * s1), m22 = s0 * s2 - s1 * s1;
    const double b[3][3] = {{bx0, bx1, bx2}, {by0, by1, by2}, {bz0, bz1, bz2}};
    double *out = io + 70;
    for (int axis = 0; axis < 3; axis++) {
        const double b0 = b[axis][0], b1 = b[axis][1], b2 = b[axis][2];
        out[6 + axis] = (m00 * b0 + m01 * b1 + m02 * b2) * inv;
        out[axis] = (m01 * b0 + m11 * b1 + m12 * b2) * inv * scale;
        out[3 + axis] = 2.0 * (m02 * b0 + m12 * b1 + m22 * b2) * inv * scale * scale;
    }
    return 1;
}
