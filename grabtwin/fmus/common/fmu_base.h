/*
 * Shared scaffolding of the grabtwin FMI 2.0 Co-Simulation FMUs: variable
 * tables, parameter rules, logging, and every macro the FMUs use (defined
 * here once, as the Modelica Reference FMUs keep theirs in one place).
 *
 * Each FMU is one translation unit: the model source includes this header
 * first, defines its model_t, variable tables and model_* functions, and
 * includes fmu_fmi2_cs.h last, which writes the FMI entry points once for
 * both models. Everything here is static so that two FMUs loaded into the
 * same process cannot interpose each other's internals.
 */
#ifndef GRABTWIN_FMU_BASE_H
#define GRABTWIN_FMU_BASE_H

#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* A parameter an entry point must take but does not use. */
#define FMU_UNUSED(x) (void)(x)

/* Number of entries of a variable table. */
#define FMU_COUNT(table) (sizeof(table) / sizeof((table)[0]))

/* A bit mask of one fmu_mode_t, for fmu_require_mode. */
#define FMU_MASK(mode) (1u << (mode))

/* Entries of a model's variable tables (value reference, the model_t field
 * that holds it, named as in modelDescription.xml). Expanded in the model
 * source, after its model_t. */
#define REAL_PARAM(vr, field, rule) {vr, #field, CAUSALITY_PARAMETER, rule, offsetof(model_t, field)}
#define REAL_INPUT(vr, field) {vr, #field, CAUSALITY_INPUT, RULE_NONE, offsetof(model_t, field)}
#define REAL_OUTPUT(vr, field) {vr, #field, CAUSALITY_OUTPUT, RULE_NONE, offsetof(model_t, field)}
#define INTEGER_PARAM(vr, field, rule) {vr, #field, CAUSALITY_PARAMETER, rule, offsetof(model_t, field)}

/* The body of every optional FMI function the FMU does not support (its
 * capability flag says false): log the function by name, return fmi2Error.
 * The stubs differ only in their signatures, which FMI fixes. */
#define FMU_NOT_SUPPORTED(function)                                                 \
    do {                                                                            \
        fmu_instance_t *inst_ = (fmu_instance_t *)c;                                \
        if (inst_ != NULL) {                                                        \
            fmu_log_error(&inst_->log, "%s is not supported by this FMU", function); \
        }                                                                           \
        return fmi2Error;                                                           \
    } while (0)

/* A getter or setter of a variable type the FMU has none of: fine for no
 * value references, an error (logged by name) for any. */
#define FMU_NO_VARIABLES(function, value_type, type_name)                                      \
    FMI2_Export fmi2Status function(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, \
                                    value_type value[])                                        \
    {                                                                                          \
        fmu_instance_t *inst = (fmu_instance_t *)c;                                            \
        FMU_UNUSED(vr);                                                                        \
        FMU_UNUSED(value);                                                                     \
        if (inst == NULL) {                                                                    \
            return fmi2Error;                                                                  \
        }                                                                                      \
        if (nvr > 0) {                                                                         \
            fmu_log_error(&inst->log, #function ": this FMU has no " type_name " variables");  \
            return fmi2Error;                                                                  \
        }                                                                                      \
        return fmi2OK;                                                                         \
    }

/* What a parameter must satisfy before the FMU leaves initialization mode.
 * Cross-parameter relations (rod < piston, start pressure within
 * tank..relief) are checked by the model's own model_validate. */
typedef enum {
    RULE_NONE = 0,      /* inputs and outputs: no rule */
    RULE_POSITIVE,      /* finite, > 0 */
    RULE_NON_NEGATIVE,  /* finite, >= 0 */
    RULE_FRACTION,      /* finite, 0 < x <= 1 */
    RULE_FINITE,        /* finite, any sign */
    RULE_AT_LEAST_ONE   /* integers: >= 1 */
} param_rule_t;

typedef enum { CAUSALITY_PARAMETER, CAUSALITY_INPUT, CAUSALITY_OUTPUT } causality_t;

/* One FMI variable: its value reference, name as in modelDescription.xml
 * (used in every log message, so that the message names what the user set),
 * and where it lives inside model_t. */
typedef struct {
    fmi2ValueReference vr;
    const char *name;
    causality_t causality;
    param_rule_t rule;
    size_t offset;
} fmu_var_t;

/* What a log call needs; kept apart from the instance so that the model code
 * can log without knowing the instance layout. */
typedef struct {
    fmi2CallbackFunctions functions;
    const char *instance_name;
    int debug_logging;
} fmu_log_t;

#define FMU_MESSAGE_MAX 512

static void fmu_log_v(const fmu_log_t *log, fmi2Status status, const char *category,
                      const char *fmt, va_list args)
{
    char message[FMU_MESSAGE_MAX];
    size_t i;
    if (log == NULL || log->functions.logger == NULL) {
        return;
    }
    vsnprintf(message, sizeof message, fmt, args);
    /* The message travels as the logger's format string (without variadic
     * arguments), which works with both formatting and non-formatting
     * loggers as long as it holds no conversion character. */
    for (i = 0; message[i] != '\0'; ++i) {
        if (message[i] == '%') {
            message[i] = '?';
        }
    }
    log->functions.logger(log->functions.componentEnvironment, log->instance_name, status,
                          category, message);
}

/* Errors and warnings are always logged: a failed call with no reason is of
 * no use to the master. Debug messages only when the master asked for them. */
static void fmu_log_error(const fmu_log_t *log, const char *fmt, ...)
{
    va_list args;
    va_start(args, fmt);
    fmu_log_v(log, fmi2Error, "logStatusError", fmt, args);
    va_end(args);
}

static void fmu_log_debug(const fmu_log_t *log, const char *fmt, ...)
{
    va_list args;
    if (log == NULL || !log->debug_logging) {
        return;
    }
    va_start(args, fmt);
    fmu_log_v(log, fmi2OK, "logAll", fmt, args);
    va_end(args);
}

static int fmu_is_finite(double x) { return isfinite(x) ? 1 : 0; }

/* Returns the number of violated rules (0 = all good), logging each one by
 * the parameter's name. */
static int fmu_check_real_rule(const fmu_log_t *log, const char *name, param_rule_t rule, double v)
{
    switch (rule) {
    case RULE_POSITIVE:
        if (!(fmu_is_finite(v) && v > 0.0)) {
            fmu_log_error(log, "parameter %s = %g is invalid: it must be finite and > 0", name, v);
            return 1;
        }
        return 0;
    case RULE_NON_NEGATIVE:
        if (!(fmu_is_finite(v) && v >= 0.0)) {
            fmu_log_error(log, "parameter %s = %g is invalid: it must be finite and >= 0", name, v);
            return 1;
        }
        return 0;
    case RULE_FRACTION:
        if (!(fmu_is_finite(v) && v > 0.0 && v <= 1.0)) {
            fmu_log_error(log, "parameter %s = %g is invalid: it must lie in (0, 1]", name, v);
            return 1;
        }
        return 0;
    case RULE_FINITE:
        if (!fmu_is_finite(v)) {
            fmu_log_error(log, "parameter %s = %g is invalid: it must be finite", name, v);
            return 1;
        }
        return 0;
    default:
        return 0;
    }
}

static int fmu_check_integer_rule(const fmu_log_t *log, const char *name, param_rule_t rule, int v)
{
    if (rule == RULE_AT_LEAST_ONE && v < 1) {
        fmu_log_error(log, "parameter %s = %d is invalid: it must be an integer >= 1", name, v);
        return 1;
    }
    return 0;
}

#endif /* GRABTWIN_FMU_BASE_H */
