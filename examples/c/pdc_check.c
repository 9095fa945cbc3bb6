/* pdc_check.c: runs the C runtime on cases read from stdin, for the comparison with the Rust
 * runtime (core/tests/integration/c_runtime.rs). Compile with the table's header under its served name:
 *     cc -std=c99 -Wall -Wextra -Werror -DPDC_TABLE_HEADER='"pdc_gains_<id>.h"' -I DIR \
 *         pdc_check.c pdc_controller.c -lm
 * Each input line: v_r w_r e[3] e_hat[3] q_hat[3] measured[3] delayed_estimate[3] u[2] dt
 * reference[3]. Each output line: outside u[2] q_hat_next[3] error[3], where u is the law's
 * command at (e, e_hat), q_hat_next the predictor's step with the line's u (so the checks are
 * independent) and error the tracking error of q_hat from the reference pose. */
#include <stdio.h>

#include "pdc_controller.h"
#include PDC_TABLE_HEADER

int main(void) {
    pdc_gains g = {PDC_PREMISE_LO, PDC_PREMISE_HI, PDC_F, PDC_K, PDC_PREDICTOR_GAIN};
    double in[23];
    for (;;) {
        double u[2], c[3], next[3], error[3];
        int i, outside;
        for (i = 0; i < 23; i++) {
            if (scanf("%lf", &in[i]) != 1) {
                return i == 0 ? 0 : 1;
            }
        }
        outside = pdc_control(&g, in[0], in[1], &in[2], &in[5], u);
        pdc_predictor_correction(&g, &in[11], &in[14], c);
        pdc_unicycle_step(&in[8], &in[17], c, in[19], next);
        pdc_tracking_error(&in[20], &in[8], error);
        printf("%d %.17g %.17g %.17g %.17g %.17g %.17g %.17g %.17g\n", outside, u[0], u[1], next[0], next[1],
               next[2], error[0], error[1], error[2]);
    }
}
