/* One co-simulation exchange with an FMI 2.0 co-simulation FMU in a single
 * foreign call: check and scale the inputs, set them, do the step, get the
 * outputs, scale and check them.
 *
 * Why: from Python a ctypes call costs far more than the work the FMU does
 * in a 2 ms step, and the cost grows with the number of arguments (about
 * 0.13 us for one pointer passed by reference, 1.6 us for the twelve that
 * set, doStep and get need between them). Everything that stays the same from step to step
 * therefore lives in a plan filled in once; a step passes only the plan's
 * address, with the step's time and signals written beforehand into the
 * plan's io block. The FMU's own functions are called through the pointers
 * fmpy resolved, so any FMI 2.0 FMU works.
 *
 * Returns 0 when all went well; otherwise 16 * stage + detail:
 *   stage 1, 2, 3: fmi2SetReal (inputs), fmi2DoStep, fmi2GetReal (outputs)
 *                  returned the FMI status `detail` (> fmi2Warning);
 *   stage 4:       an output is not finite;
 *   stage 5:       input signal `detail` (0 position, 1 rate, 2 valve) is not
 *                  finite; nothing was passed to the FMU.
 */
#include <stddef.h>

typedef int (*set_real_fn)(void *, const unsigned int *, size_t, const double *);
typedef int (*do_step_fn)(void *, double, double, int);
typedef int (*get_real_fn)(void *, const unsigned int *, size_t, double *);

/* io block: [t, dt, position, rate, valve, output 0 .. output n_out-1], SI. */
enum { IO_T, IO_DT, IO_SIGNALS, IO_OUTPUTS = IO_SIGNALS + 3 };

typedef struct {
    void *component;
    set_real_fn set_real;
    do_step_fn do_step;
    get_real_fn get_real;
    size_t n_in;
    size_t n_out;
    const unsigned int *vr_in;
    const unsigned int *vr_out;
    const unsigned int *in_signal;  /* per input: which of the three signals */
    const double *in_factor;        /* per input: FMU unit per SI */
    const double *out_factor;       /* per output: SI per FMU unit */
    double *values_in;              /* n_in, FMU units */
    double *values_out;             /* n_out, FMU units, as the FMU returned them */
    double *io;
} grabtwin_fmi2_plan;

static int is_finite(double x)
{
    return x - x == 0.0; /* false for NaN and both infinities */
}

int grabtwin_fmi2_exchange(const grabtwin_fmi2_plan *p)
{
    int status;
    size_t i;
    double *io = p->io;
    for (i = 0; i < p->n_in; i++) {
        unsigned int k = p->in_signal[i];
        double x = io[IO_SIGNALS + k] * p->in_factor[i];
        if (!is_finite(x)) return 16 * 5 + (int)k;
        p->values_in[i] = x;
    }
    if (p->n_in > 0) {
        status = p->set_real(p->component, p->vr_in, p->n_in, p->values_in);
        if (status > 1) return 16 * 1 + status;
    }
    status = p->do_step(p->component, io[IO_T], io[IO_DT], 1);
    if (status > 1) return 16 * 2 + status;
    status = p->get_real(p->component, p->vr_out, p->n_out, p->values_out);
    if (status > 1) return 16 * 3 + status;
    for (i = 0; i < p->n_out; i++) {
        double x = p->values_out[i];
        if (!is_finite(x)) return 16 * 4;
        io[IO_OUTPUTS + i] = x * p->out_factor[i];
    }
    return 0;
}
