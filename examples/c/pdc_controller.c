/* pdc_controller.c: the pdc-gains controller runtime in C99; see pdc_controller.h. Each function
 * follows core/src/controller.rs operation for operation, so that the two agree to rounding. */
#include "pdc_controller.h"

#include <math.h>

static const double PDC_PI = 3.14159265358979323846;
static const double PDC_TAU = 6.28318530717958647692;

double pdc_sinc(double x) {
    /* Below |x| = 0.05 the Taylor series to x^6 (remainder under 1.1e-16), as the Rust core. */
    if (fabs(x) < 0.05) {
        double x2 = x * x;
        return 1.0 - x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0));
    }
    return sin(x) / x;
}

double pdc_wrap(double a) {
    double r;
    if (a > -PDC_PI && a <= PDC_PI) {
        return a;
    }
    r = fmod(a, PDC_TAU);
    if (r < 0.0) {
        r += PDC_TAU;
    }
    return r > PDC_PI ? r - PDC_TAU : r;
}

void pdc_tracking_error(const double reference[3], const double q[3], double e[3]) {
    double dx = reference[0] - q[0];
    double dy = reference[1] - q[1];
    double s = sin(q[2]);
    double c = cos(q[2]);
    e[0] = c * dx + s * dy;
    e[1] = -s * dx + c * dy;
    e[2] = pdc_wrap(reference[2] - q[2]);
}

void pdc_schedule(const pdc_gains *g, double v_r, double w_r, const double e[3], pdc_scheduling *s) {
    double n[PDC_RUNTIME_PREMISES];
    double grade[PDC_RUNTIME_PREMISES];
    int p, k, len;
    n[0] = w_r;
    n[1] = v_r * pdc_sinc(e[2]);
    n[2] = e[1];
    n[3] = e[0];
    s->outside = 0;
    for (p = 0; p < PDC_RUNTIME_PREMISES; p++) {
        double lo = g->premise_lo[p];
        double hi = g->premise_hi[p];
        double x = (n[p] - lo) / (hi - lo);
        if (!(n[p] >= lo && n[p] <= hi)) {
            s->outside = 1;
        }
        grade[p] = x < 0.0 ? 0.0 : (x > 1.0 ? 1.0 : x);
        s->z[p] = lo + grade[p] * (hi - lo);
    }
    /* h_k = prod_p (bit p of k ? g_p : 1 - g_p), the first premise the most significant bit:
     * built premise by premise, doubling the list each time. */
    s->h[0] = 1.0;
    len = 1;
    for (p = 0; p < PDC_RUNTIME_PREMISES; p++) {
        for (k = len - 1; k >= 0; k--) {
            s->h[2 * k + 1] = s->h[k] * grade[p];
            s->h[2 * k] = s->h[k] * (1.0 - grade[p]);
        }
        len *= 2;
    }
}

void pdc_feedback(const pdc_gains *g, const pdc_scheduling *s, const double e_hat[3], double u_b[2]) {
    /* sum h_i F_i in four partial sums, added (0 + 1) + (2 + 3), as the Rust runtime. */
    double partial[4][2][3] = {{{0.0}}};
    double blended[2][3];
    int i, r, c;
    for (i = 0; i < PDC_RUNTIME_RULES; i++) {
        for (r = 0; r < 2; r++) {
            for (c = 0; c < 3; c++) {
                partial[i % 4][r][c] += g->f[i][r][c] * s->h[i];
            }
        }
    }
    for (r = 0; r < 2; r++) {
        for (c = 0; c < 3; c++) {
            blended[r][c] = (partial[0][r][c] + partial[1][r][c]) + (partial[2][r][c] + partial[3][r][c]);
        }
        u_b[r] = -(blended[r][0] * e_hat[0] + blended[r][1] * e_hat[1] + blended[r][2] * e_hat[2]);
    }
}

void pdc_command(double v_r, double w_r, const double e_hat[3], const double u_b[2], double u[2]) {
    u[0] = v_r * cos(e_hat[2]) + u_b[0];
    u[1] = w_r + u_b[1];
}

int pdc_control(const pdc_gains *g, double v_r, double w_r, const double e[3], const double e_hat[3],
                double u[2]) {
    pdc_scheduling s;
    double u_b[2];
    pdc_schedule(g, v_r, w_r, e, &s);
    pdc_feedback(g, &s, e_hat, u_b);
    pdc_command(v_r, w_r, e_hat, u_b, u);
    return s.outside;
}

void pdc_predictor_correction(const pdc_gains *g, const double measured[3], const double delayed_estimate[3],
                              double c[3]) {
    c[0] = (measured[0] - delayed_estimate[0]) * g->predictor_gain;
    c[1] = (measured[1] - delayed_estimate[1]) * g->predictor_gain;
    c[2] = pdc_wrap(measured[2] - delayed_estimate[2]) * g->predictor_gain;
}

void pdc_unicycle_step(const double q[3], const double u[2], const double c[3], double dt, double out[3]) {
    double rate = u[1] + c[2];
    double half = 0.5 * dt * rate;
    double s = sin(q[2] + half);
    double co = cos(q[2] + half);
    double chord = u[0] * dt * pdc_sinc(half);
    out[0] = q[0] + chord * co + c[0] * dt;
    out[1] = q[1] + chord * s + c[1] * dt;
    out[2] = q[2] + dt * rate;
}
