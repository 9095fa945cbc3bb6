/* pdc_controller.h: the pdc-gains controller runtime in C99, for a robot whose controller is in C.
 *
 * What it computes is what the Rust runtime computes (core/src/controller.rs), and the tests hold
 * it to that within 1e-12 (core/tests/c_runtime.rs): the memberships from the premises, the PDC
 * law u = u_F - sum h_i F_i e_hat with u_F = (v_r cos e_theta_hat, w_r), and one step of the
 * predictor observer (Eq. 22 with its sign corrected). The numbers come from a gain table's C
 * header (`pdc-gains export TABLE --format c-header`, or `GET /v1/gain-tables/{id}?format=c-header`);
 * verify the table's JWS before trusting them.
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
 *     #include "pdc_gains.h"        (the table's header: PDC_PREMISE_LO, PDC_F, ...)
 *     #include "pdc_controller.h"
 *     pdc_gains g = {PDC_PREMISE_LO, PDC_PREMISE_HI, PDC_F, PDC_K, PDC_PREDICTOR_GAIN};
 *
 * Every control period, with the reference (pose, v_r, w_r) and the latest measurement, which is
 * tau old:
 *  1. e = pdc_tracking_error(reference pose, q_hat): the predicted pose's error;
 *  2. pdc_control(&g, v_r, w_r, e, e, u): the command to apply now;
 *  3. c = pdc_predictor_correction(&g, measurement, q_hat as it was tau ago), then
 *     q_hat = pdc_unicycle_step(q_hat, u, c, dt). The robot keeps the last tau/dt values of q_hat
 *     (a ring buffer) for the second argument.
 *
 * A premise outside its bounds has its grade clamped to [0, 1] (the law uses the nearest point of
 * the polytope, which the certificate covers, though the TS model there no longer equals the
 * plant); pdc_schedule reports it. No allocation, no global state; link with -lm. */
#ifndef PDC_CONTROLLER_H
#define PDC_CONTROLLER_H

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
