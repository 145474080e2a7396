/* One co-simulation exchange with an FMI 2.0 co-simulation FMU in a single
 * foreign call: set the inputs, do the step, get the outputs, check them.
 *
 * Why: from Python each of the three FMI calls costs a ctypes transition
 * (argument conversion, GIL release and re-acquire) that is several times
 * the work the FMU does in a 2 ms step; a twin with two drives pays six per
 * step. Through this function it pays one per FMU. The FMU's own functions
 * are called through the pointers fmpy resolved, so any FMI 2.0 FMU works.
 *
 * Returns 0 when all went well; otherwise 16 * stage + status, stage 1 set
 * inputs, 2 doStep, 3 get outputs (status the FMI status, > fmi2Warning), or
 * 16 * 4 when an output is not finite.
 */
#include <stddef.h>

typedef int (*set_real_fn)(void *, const unsigned int *, size_t, const double *);
typedef int (*do_step_fn)(void *, double, double, int);
typedef int (*get_real_fn)(void *, const unsigned int *, size_t, double *);

int grabtwin_fmi2_exchange(void *component, void *set_real, void *do_step, void *get_real,
                           const unsigned int *vr_in, size_t n_in, const double *values_in,
                           const unsigned int *vr_out, size_t n_out, double *values_out,
                           double t, double dt)
{
    int status;
    size_t i;
    if (n_in > 0) {
        status = ((set_real_fn)set_real)(component, vr_in, n_in, values_in);
        if (status > 1) return 16 + status;
    }
    status = ((do_step_fn)do_step)(component, t, dt, 1);
    if (status > 1) return 32 + status;
    status = ((get_real_fn)get_real)(component, vr_out, n_out, values_out);
    if (status > 1) return 48 + status;
    for (i = 0; i < n_out; i++) {
        double x = values_out[i];
        if (x - x != 0.0) return 64; /* NaN or infinite */
    }
    return 0;
}
