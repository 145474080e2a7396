/* One co-simulation exchange with an FMI 2.0 or FMI 3.0 co-simulation FMU
 * in a single foreign call: check and scale the inputs, set them, do the
 * step, get the outputs, scale and check them.
 *
 * Why: from Python a ctypes call costs far more than the work the FMU does
 * in a 2 ms step, and the cost grows with the number of arguments (about
 * 0.13 us for one pointer passed by reference, 1.6 us for the twelve that
 * set, doStep and get need between them in FMI 2.0, more for FMI 3.0's
 * fifteen). Everything that stays the same from step to step therefore
 * lives in a plan filled in once; a step passes only the plan's address,
 * with the step's time and signals written beforehand into the plan's io
 * block. The FMU's own functions are called through the pointers fmpy
 * resolved, so any FMI 2.0 / 3.0 FMU works.
 *
 * Scaling, per value: FMU value = SI * in_factor + in_offset (inputs),
 * SI = FMU value * out_factor + out_offset (outputs), exactly as the plain
 * Python path computes it (built with -ffp-contract=off: no fused
 * multiply-add, every operation rounds as Python's does).
 *
 * Returns 0 when all went well; otherwise 16 * stage + detail:
 *   stage 1, 2, 3: set inputs, doStep, get outputs returned the FMI status
 *                  `detail` (> Warning);
 *   stage 4:       an output is not finite;
 *   stage 5:       input signal `detail` (0 position, 1 rate, 2 valve) is not
 *                  finite; nothing was passed to the FMU;
 *   stage 6:       (FMI 3.0) fmi3DoStep set terminateSimulation; the outputs
 *                  were not read.
 */
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

typedef int (*fmi2_set_real_fn)(void *, const unsigned int *, size_t, const double *);
typedef int (*fmi2_do_step_fn)(void *, double, double, int);
typedef int (*fmi2_get_real_fn)(void *, const unsigned int *, size_t, double *);

typedef int (*fmi3_set_float64_fn)(void *, const uint32_t *, size_t, const double *, size_t);
typedef int (*fmi3_do_step_fn)(void *, double, double, bool, bool *, bool *, bool *, double *);
typedef int (*fmi3_get_float64_fn)(void *, const uint32_t *, size_t, double *, size_t);

/* io block: [t, dt, position, rate, valve, output 0 .. output n_out-1], SI. */
enum { IO_T, IO_DT, IO_SIGNALS, IO_OUTPUTS = IO_SIGNALS + 3 };

/* Any function pointer; cast to its real type before the call. */
typedef void (*any_fn)(void);

typedef struct {
    void *component;
    any_fn set_values;              /* fmi2SetReal or fmi3SetFloat64 */
    any_fn do_step;                 /* fmi2DoStep or fmi3DoStep */
    any_fn get_values;              /* fmi2GetReal or fmi3GetFloat64 */
    size_t n_in;
    size_t n_out;
    const uint32_t *vr_in;
    const uint32_t *vr_out;
    const uint32_t *in_signal;      /* per input: which of the three signals */
    const double *in_factor;        /* per input: FMU unit per SI */
    const double *in_offset;        /* per input: FMU value at SI zero */
    const double *out_factor;       /* per output: SI per FMU unit */
    const double *out_offset;       /* per output: SI at FMU zero */
    double *values_in;              /* n_in, FMU units */
    double *values_out;             /* n_out, FMU units, as the FMU returned them */
    double *io;
} grabtwin_plan;

static int is_finite(double x)
{
    return x - x == 0.0; /* false for NaN and both infinities */
}

/* Inputs from the io block into values_in; 0 or the code of stage 5. */
static int scale_inputs(const grabtwin_plan *p)
{
    size_t i;
    for (i = 0; i < p->n_in; i++) {
        uint32_t k = p->in_signal[i];
        double x = p->io[IO_SIGNALS + k] * p->in_factor[i] + p->in_offset[i];
        if (!is_finite(x)) return 16 * 5 + (int)k;
        p->values_in[i] = x;
    }
    return 0;
}

/* Outputs from values_out into the io block; 0 or the code of stage 4. */
static int scale_outputs(const grabtwin_plan *p)
{
    size_t i;
    for (i = 0; i < p->n_out; i++) {
        double x = p->values_out[i];
        if (!is_finite(x)) return 16 * 4;
        p->io[IO_OUTPUTS + i] = x * p->out_factor[i] + p->out_offset[i];
    }
    return 0;
}

int grabtwin_fmi2_exchange(const grabtwin_plan *p)
{
    int status = scale_inputs(p);
    if (status) return status;
    if (p->n_in > 0) {
        status = ((fmi2_set_real_fn)p->set_values)(p->component, p->vr_in, p->n_in, p->values_in);
        if (status > 1) return 16 * 1 + status;
    }
    status = ((fmi2_do_step_fn)p->do_step)(p->component, p->io[IO_T], p->io[IO_DT], 1);
    if (status > 1) return 16 * 2 + status;
    status = ((fmi2_get_real_fn)p->get_values)(p->component, p->vr_out, p->n_out, p->values_out);
    if (status > 1) return 16 * 3 + status;
    return scale_outputs(p);
}

int grabtwin_fmi3_exchange(const grabtwin_plan *p)
{
    bool event_handling_needed = false, terminate = false, early_return = false;
    double last_successful_time = 0.0;
    int status = scale_inputs(p);
    if (status) return status;
    if (p->n_in > 0) {
        status = ((fmi3_set_float64_fn)p->set_values)(p->component, p->vr_in, p->n_in, p->values_in, p->n_in);
        if (status > 1) return 16 * 1 + status;
    }
    status = ((fmi3_do_step_fn)p->do_step)(p->component, p->io[IO_T], p->io[IO_DT], true,
                                           &event_handling_needed, &terminate, &early_return,
                                           &last_successful_time);
    if (status > 1) return 16 * 2 + status;
    if (terminate) return 16 * 6;
    status = ((fmi3_get_float64_fn)p->get_values)(p->component, p->vr_out, p->n_out, p->values_out, p->n_out);
    if (status > 1) return 16 * 3 + status;
    return scale_outputs(p);
}
