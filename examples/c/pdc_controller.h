/* pdc_controller.h: the pdc-gains controller runtime in C99, for a robot whose controller is in C.
 *
 * What it computes is what the Rust runtime computes (core/src/control/runtime.rs and
 * core/src/control/controller.rs), and the tests hold it to that within 1e-12 over whole closed loops
 * (core/tests/integration/c_runtime.rs). The numbers come from a gain table's C header, served as
 * `pdc_gains_<id>.h` (`GET /v1/gain-tables/{id}?format=c-header`, or `pdc-gains export TABLE
 * --format c-header`); verify the table's JWS before trusting them.
 *
 * What the gains prove is decided before they are loaded, not here: this runtime parses no JSON
 * and cannot see a table's `verdict`. A table whose `verdict` is "covered" proves the
 * state-feedback run from its requested initial error e(0) (that start lies in the invariant
 * ellipsoid {e' X^-1 e <= c*} inside the error box); one whose verdict is "start_not_covered"
 * proves its LMIs and smaller starts (`guarantee.claim` says which), and the run from e(0) is
 * simulated only. A robot that needs a proven start must check `verdict == "covered"` when it
 * fetches the table, before it compiles or loads these numbers: `pdc-gains verify TABLE
 * --require-covered` (re-proves the guarantee exactly and refuses otherwise) or
 * `examples/client.py --require-covered` (refuses otherwise, and re-proves the coverage).
 * Neither proves the loop with the delay, the observer and the noise: that is simulated.
 *
 * The whole control period, as the verification runs it:
 *
 *     #include "pdc_controller.h"
 *     #include "pdc_gains_<id>.h"      (the table's header, under the name it is served with)
 *
 *     pdc_table table = PDC_TABLE;     (automatic storage: the header's numbers are const
 *                                       variables, not constant expressions)
 *     pdc_runtime rt;                  (about 25 KB: static or on the heap on a small stack)
 *     int err = pdc_runtime_init(&rt, &table, my_control_period, first_pose, first_age,
 *                                reference_pose);
 *     if (err) { puts(pdc_runtime_error(err)); refuse the table; }
 *     every control period:
 *         pdc_output cmd;
 *         pdc_runtime_step(&rt, new_pose_or_NULL, its_age, reference_pose, v_r, w_r, &cmd);
 *         apply cmd.u = (v, w) until the next period; watch cmd.flags (PDC_FLAG_*), cmd.u_b.
 *
 * What the runtime decides, once for every robot (core/src/control/runtime.rs says why):
 *  - the estimator: the predictor observer (Eq. 22, sign corrected) when the table has a delay
 *    (tau > 0), the TS observer (Eq. 17, one RK4 step per period) when it has none;
 *  - the start: the estimate starts at the first measurement (the predictor's history too: the
 *    robot is taken to have stood there), the TS observer's estimate at its error;
 *  - the history holds q_hat at each control instant before that period's step;
 *  - a measurement is compared with the estimate at the instant it was taken, `age` seconds ago,
 *    interpolated linearly between control instants (13.2 periods are 13.2, not 13); an age
 *    within 1e-9 of a whole number of periods is taken as whole; no new measurement (NULL):
 *    the last one is reused, a period older;
 *  - a measurement older than the predictor tolerates (pi / (2 l)) or than the history holds is
 *    not used (PDC_FLAG_STALE); one that is not finite or has a negative age is refused
 *    (PDC_FLAG_REJECTED);
 *  - init refuses a table verified for another control period than the robot's (to 1e-9
 *    relative), one whose predictor fails 0 < l tau < pi/2, and a tau longer than the history.
 *
 * The parts (pdc_schedule, pdc_feedback, pdc_control, pdc_predictor_correction,
 * pdc_unicycle_step) stay available for a robot that composes its own loop. A premise outside its
 * bounds has its grade clamped to [0, 1] (the law uses the nearest point of the polytope, which
 * the certificate covers, though the TS model there no longer equals the plant); the step
 * reports it. No allocation, no global state; link with -lm. */
#ifndef PDC_CONTROLLER_H
#define PDC_CONTROLLER_H

/* Control periods of predictor history: raise it (-DPDC_RUNTIME_HISTORY=...) for a delay of
 * more than PDC_RUNTIME_HISTORY - 2 periods; the Rust runtime's HISTORY_CAPACITY is the same. */
#ifndef PDC_RUNTIME_HISTORY
#define PDC_RUNTIME_HISTORY 1024
#endif

/* Two sector bounds for each of four premises. */
#define PDC_RUNTIME_RULES 16
#define PDC_RUNTIME_PREMISES 4

/* The numbers of one table, as its C header declares them. */
typedef struct pdc_gains {
    /* Premise bounds in the order w_r, v_r sinc(e_theta), e_y, e_x: [4] each. */
    const double *premise_lo;
    const double *premise_hi;
    /* PDC gains F_i, rule order: [16][2][3]. */
    const double (*f)[2][3];
    /* TS observer gains K_i, rule order: [16][3][3] (not used by these functions). */
    const double (*k)[3][3];
    /* The predictor's gain l per axis; 0 when the table has no predictor (tau = 0). */
    double predictor_gain;
} pdc_gains;

/* The memberships for one instant. */
typedef struct pdc_scheduling {
    double h[PDC_RUNTIME_RULES];
    /* The premises after clipping to their bounds. */
    double z[PDC_RUNTIME_PREMISES];
    /* 1 when a premise lay outside its bounds (and its grade was clamped). */
    int outside;
} pdc_scheduling;

/* A table's numbers for the runtime: the table's header initialises one with PDC_TABLE. */
typedef struct pdc_table {
    pdc_gains gains;
    /* The control period the table was verified for (s). */
    double control_period;
    /* The measurement delay the table was made for (s); 0: no predictor, the TS observer. */
    double tau;
    /* The input limit: |u_B|^2 above it is flagged. */
    double sigma_squared;
} pdc_table;

/* Which estimate the law feeds back (pdc_runtime_init picks the table's). */
enum pdc_estimator { PDC_ESTIMATOR_PREDICTOR = 0, PDC_ESTIMATOR_TS_OBSERVER = 1 };

/* Flags of one step. */
#define PDC_FLAG_OUTSIDE 1          /* a premise lay outside its bounds (grade clamped) */
#define PDC_FLAG_OVER_INPUT_LIMIT 2 /* |u_B|^2 > sigma^2 */
#define PDC_FLAG_STALE 4            /* no measurement within the predictor's reach: predicted only */
#define PDC_FLAG_REJECTED 8         /* this step's measurement was not finite or had a negative age */

/* pdc_runtime_init's refusals (0: accepted). */
#define PDC_ERROR_CONTROL_PERIOD (-1)
#define PDC_ERROR_OTHER_CONTROL_PERIOD (-2)
#define PDC_ERROR_TAU (-3)
#define PDC_ERROR_PREDICTOR_GAIN (-4)
#define PDC_ERROR_UNSTABLE (-5)
#define PDC_ERROR_HISTORY (-6)
#define PDC_ERROR_SIGMA_SQUARED (-7)
#define PDC_ERROR_FIRST_MEASUREMENT (-8)

/* The runtime's state between control periods. */
typedef struct pdc_runtime {
    pdc_table table;
    int estimator;
    /* The oldest age a correction uses (s). */
    double reach;
    /* q_hat at the last control instants, newest at head. */
    double history[PDC_RUNTIME_HISTORY][3];
    int head;
    double q_hat[3];
    double e_hat[3];
    /* The last usable measurement and its age now (s). */
    double last[3];
    double last_age;
} pdc_runtime;

/* One control period's output. */
typedef struct pdc_output {
    /* (v, w) to apply until the next step. */
    double u[2];
    /* The feedback part -sum h_i F_i e_hat. */
    double u_b[2];
    /* The error the law fed back: the predicted pose's, or the TS observer's estimate. */
    double error[3];
    /* The memberships h_i. */
    double h[PDC_RUNTIME_RULES];
    /* PDC_FLAG_* */
    int flags;
} pdc_output;

/* Starts a runtime for `table`, called every `robot_period` seconds, from the first measurement
 * (`age` seconds old) and the reference at that instant; 0, or a PDC_ERROR_* refusal. */
int pdc_runtime_init(pdc_runtime *rt, const pdc_table *table, double robot_period, const double first[3],
                     double age, const double reference[3]);
/* Starts again from a measurement, as init does (the table kept). */
void pdc_runtime_reset(pdc_runtime *rt, const double first[3], double age, const double reference[3]);
/* One control period: the measurement that arrived since the last step (NULL: none) and its age,
 * the reference pose and velocities at this instant; the command to apply until the next step. */
void pdc_runtime_step(pdc_runtime *rt, const double *measured, double age, const double reference[3], double v_r,
                      double w_r, pdc_output *out);
/* What a PDC_ERROR_* code means. */
const char *pdc_runtime_error(int code);

/* sin(x)/x, continuous at 0. */
double pdc_sinc(double x);
/* The representative of a in (-pi, pi]. */
double pdc_wrap(double a);
/* The tracking error in the robot frame (Eq. 2), heading error wrapped. */
void pdc_tracking_error(const double reference[3], const double q[3], double e[3]);
/* Memberships for the reference velocities and the error the controller sees. */
void pdc_schedule(const pdc_gains *g, double v_r, double w_r, const double e[3], pdc_scheduling *s);
/* u_B = -sum h_i F_i e_hat. */
void pdc_feedback(const pdc_gains *g, const pdc_scheduling *s, const double e_hat[3], double u_b[2]);
/* u = (v_r cos e_hat_theta, w_r) + u_B. */
void pdc_command(double v_r, double w_r, const double e_hat[3], const double u_b[2], double u[2]);
/* The whole law: schedule on e (the error the premises take), feed back e_hat; returns whether
 * a premise lay outside its bounds. With the predictor both are the predicted pose's error. */
int pdc_control(const pdc_gains *g, double v_r, double w_r, const double e[3], const double e_hat[3],
                double u[2]);
/* The predictor's correction l (measured - delayed_estimate), heading difference wrapped: the
 * measurement is tau old, and so is the estimate it is compared with. */
void pdc_predictor_correction(const pdc_gains *g, const double measured[3], const double delayed_estimate[3],
                              double c[3]);
/* The unicycle over dt with u = (v, w) and the drift c held, integrated exactly (what the predictor
 * steps with): the heading turns at w + c_theta, the position moves along the arc. */
void pdc_unicycle_step(const double q[3], const double u[2], const double c[3], double dt, double out[3]);

#endif /* PDC_CONTROLLER_H */
