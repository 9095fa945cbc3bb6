/* pdc_shim.c: the C runtime (examples/c/pdc_controller.c) as a shared library for ctypes, for the
 * MuJoCo closed loops of tests/physics/test_physics.py. Compiled with the table's header under its
 * served name, as examples/c/pdc_loop.c is:
 *     cc -std=c99 -O2 -shared -fPIC -DPDC_TABLE_HEADER='"pdc_gains_<id>.h"' -I DIR -I examples/c \
 *        tests/physics/pdc_shim.c examples/c/pdc_controller.c -lm -o libpdc_shim.so
 * One static runtime. The loop runs what pdc_runtime_init picks from the table (the predictor when
 * tau > 0, the TS observer when tau = 0), or, for the verification's other cases:
 *     SHIM_TS_OBSERVER  the TS observer on the delayed measurements (the estimator field of the
 *                       runtime set after init: the runtime's own step, which ignores the age);
 *     SHIM_DIRECT       the measured error fed back as it is (the verification's raw_delayed case,
 *                       and with undelayed, noise-free poses its ideal case), composed from
 *                       pdc_schedule, pdc_feedback and pdc_command as the Rust runtime's Direct. */
#include <string.h>

#include "pdc_controller.h"
#include PDC_TABLE_HEADER

#define SHIM_TABLE 0
#define SHIM_TS_OBSERVER 1
#define SHIM_DIRECT 2

static pdc_runtime rt;
static pdc_table table;
static int mode;

/* The numbers the library was compiled with, for the test to compare with the signed table:
 * control period, tau, sigma^2, predictor gain; F [16][2][3]; K [16][3][3]; premise bounds [4]. */
int shim_rules(void) { return PDC_RULES; }

void shim_numbers(double scalars[4], double *f, double *k, double *lo, double *hi) {
    table = (pdc_table)PDC_TABLE;
    scalars[0] = table.control_period;
    scalars[1] = table.tau;
    scalars[2] = table.sigma_squared;
    scalars[3] = table.gains.predictor_gain;
    memcpy(f, PDC_F, sizeof PDC_F);
    memcpy(k, PDC_K, sizeof PDC_K);
    memcpy(lo, PDC_PREMISE_LO, sizeof PDC_PREMISE_LO);
    memcpy(hi, PDC_PREMISE_HI, sizeof PDC_PREMISE_HI);
}

/* pdc_runtime_init for `which` (SHIM_*); its code (0 accepted, PDC_ERROR_* refused). */
int shim_init(int which, double period, const double first[3], double age, const double reference[3]) {
    int code;
    table = (pdc_table)PDC_TABLE;
    code = pdc_runtime_init(&rt, &table, period, first, age, reference);
    mode = which;
    if (code == 0 && which == SHIM_TS_OBSERVER) {
        rt.estimator = PDC_ESTIMATOR_TS_OBSERVER;
    }
    return code;
}

/* One control period; out = u[2], u_b[2], error[3] (the error the law fed back); the flags. */
int shim_step(const double *measured, double age, const double reference[3], double v_r, double w_r,
              double out[7]) {
    pdc_output o;
    if (mode == SHIM_DIRECT) {
        pdc_scheduling s;
        double e[3];
        const double *q = measured != 0 ? measured : rt.last;
        if (measured != 0) {
            memcpy(rt.last, measured, sizeof rt.last);
        }
        pdc_tracking_error(reference, q, e);
        pdc_schedule(&rt.table.gains, v_r, w_r, e, &s);
        pdc_feedback(&rt.table.gains, &s, e, o.u_b);
        pdc_command(v_r, w_r, e, o.u_b, o.u);
        memcpy(o.error, e, sizeof e);
        o.flags = s.outside ? PDC_FLAG_OUTSIDE : 0;
        if (o.u_b[0] * o.u_b[0] + o.u_b[1] * o.u_b[1] > rt.table.sigma_squared) {
            o.flags |= PDC_FLAG_OVER_INPUT_LIMIT;
        }
    } else {
        pdc_runtime_step(&rt, measured, age, reference, v_r, w_r, &o);
    }
    out[0] = o.u[0];
    out[1] = o.u[1];
    out[2] = o.u_b[0];
    out[3] = o.u_b[1];
    out[4] = o.error[0];
    out[5] = o.error[1];
    out[6] = o.error[2];
    return o.flags;
}
