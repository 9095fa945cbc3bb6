/* pdc_loop.c: the C runtime (pdc_runtime_*) driven line by line, for the closed-loop comparison
 * with the Rust runtime (core/tests/integration/c_runtime.rs), whose plant answers each command with the
 * next measurement. Compile with the table's header under its served name:
 *     cc -std=c99 -DPDC_TABLE_HEADER='"pdc_gains_<id>.h"' -I DIR pdc_loop.c pdc_controller.c -lm
 * Input lines, answered one output line each:
 *     i robot_period first[3] age reference[3]          -> i code
 *     s has_measurement measured[3] age reference[3] v_r w_r
 *                                                       -> s flags u[2] u_b[2] error[3] h[16] */
#include <stdio.h>

#include "pdc_controller.h"
#include PDC_TABLE_HEADER

static int read_doubles(double *x, int n) {
    int i;
    for (i = 0; i < n; i++) {
        if (scanf("%lf", &x[i]) != 1) {
            return 0;
        }
    }
    return 1;
}

int main(void) {
    static pdc_runtime rt;
    pdc_table table = PDC_TABLE;
    char op[2];
    while (scanf("%1s", op) == 1) {
        if (op[0] == 'i') {
            double x[8];
            if (!read_doubles(x, 8)) {
                return 1;
            }
            printf("i %d\n", pdc_runtime_init(&rt, &table, x[0], &x[1], x[4], &x[5]));
        } else if (op[0] == 's') {
            double x[10];
            pdc_output out;
            int i;
            if (!read_doubles(x, 10)) {
                return 1;
            }
            pdc_runtime_step(&rt, x[0] != 0.0 ? &x[1] : NULL, x[4], &x[5], x[8], x[9], &out);
            printf("s %d %.17g %.17g %.17g %.17g %.17g %.17g %.17g", out.flags, out.u[0], out.u[1], out.u_b[0],
                   out.u_b[1], out.error[0], out.error[1], out.error[2]);
            for (i = 0; i < PDC_RUNTIME_RULES; i++) {
                printf(" %.17g", out.h[i]);
            }
            printf("\n");
        } else {
            return 1;
        }
        fflush(stdout);
    }
    return 0;
}
