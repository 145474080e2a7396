/*
 * FMI 2.0 Co-Simulation entry points, written once for both grabtwin FMUs.
 *
 * Included at the end of a model source that has defined (see fmu_base.h):
 *   MODEL_GUID                          string, equal to modelDescription.xml's guid
 *   model_t                             parameters, inputs, states and outputs
 *   REAL_VARS[], N_REAL_VARS            fmu_var_t table of the Real variables
 *   INTEGER_VARS[], N_INTEGER_VARS      fmu_var_t table of the Integer variables
 *   static void model_set_defaults(model_t *m)     start values of modelDescription.xml
 *   static int  model_validate(const model_t *m, const fmu_log_t *log)
 *                                       cross-parameter checks, returns problems found
 *   static void model_initialize(model_t *m)       states and outputs from the parameters
 *   static int  model_do_step(model_t *m, double h, const fmu_log_t *log)
 *                                       advances by h with inputs held, 0 = success
 *
 * The FMU keeps no state outside its instance, so any number of instances of
 * either FMU may live in one process.
 */
#ifndef GRABTWIN_FMU_FMI2_CS_H
#define GRABTWIN_FMU_FMI2_CS_H

#include <stdlib.h>

typedef enum {
    MODE_INSTANTIATED,
    MODE_INITIALIZATION,
    MODE_STEP,
    MODE_TERMINATED,
    MODE_ERROR
} fmu_mode_t;

typedef struct {
    fmu_log_t log;
    char *instance_name;
    fmu_mode_t mode;
    double time_s;
    model_t model;
} fmu_instance_t;

static const char *fmu_mode_name(fmu_mode_t mode)
{
    switch (mode) {
    case MODE_INSTANTIATED: return "instantiated";
    case MODE_INITIALIZATION: return "initialization mode";
    case MODE_STEP: return "step mode";
    case MODE_TERMINATED: return "terminated";
    default: return "error state";
    }
}

/* Logs and returns fmi2Error unless the instance is in one of the modes set
 * in `allowed` (a bit mask of 1 << fmu_mode_t). */
static fmi2Status fmu_require_mode(const fmu_instance_t *inst, unsigned allowed, const char *function)
{
    if ((allowed & (1u << inst->mode)) != 0u) {
        return fmi2OK;
    }
    fmu_log_error(&inst->log, "%s is not allowed in %s", function, fmu_mode_name(inst->mode));
    return fmi2Error;
}

static const fmu_var_t *fmu_find_var(const fmu_var_t *table, size_t n, fmi2ValueReference vr)
{
    size_t i;
    for (i = 0; i < n; ++i) {
        if (table[i].vr == vr) {
            return &table[i];
        }
    }
    return NULL;
}

static double *fmu_real_at(fmu_instance_t *inst, const fmu_var_t *v)
{
    return (double *)((char *)&inst->model + v->offset);
}

static int *fmu_integer_at(fmu_instance_t *inst, const fmu_var_t *v)
{
    return (int *)((char *)&inst->model + v->offset);
}

/* Before the first step the outputs follow the start parameters, so a
 * master reading them in initialization mode sees consistent values. */
static void fmu_refresh_before_step(fmu_instance_t *inst)
{
    if (inst->mode == MODE_INSTANTIATED || inst->mode == MODE_INITIALIZATION) {
        model_initialize(&inst->model);
    }
}

/* Whether variable v may be set now: parameters are fixed once the FMU has
 * left initialization mode; inputs may be set until it terminates. */
static fmi2Status fmu_check_settable(const fmu_instance_t *inst, const fmu_var_t *v)
{
    if (v->causality == CAUSALITY_OUTPUT) {
        fmu_log_error(&inst->log, "variable %s is an output and cannot be set", v->name);
        return fmi2Error;
    }
    if (v->causality == CAUSALITY_PARAMETER &&
        !(inst->mode == MODE_INSTANTIATED || inst->mode == MODE_INITIALIZATION)) {
        fmu_log_error(&inst->log, "parameter %s has variability fixed and cannot be set in %s",
                      v->name, fmu_mode_name(inst->mode));
        return fmi2Error;
    }
    if (v->causality == CAUSALITY_INPUT && inst->mode != MODE_INSTANTIATED &&
        inst->mode != MODE_INITIALIZATION && inst->mode != MODE_STEP) {
        fmu_log_error(&inst->log, "input %s cannot be set in %s", v->name, fmu_mode_name(inst->mode));
        return fmi2Error;
    }
    return fmi2OK;
}

/* ---- common functions --------------------------------------------------- */

FMI2_Export const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

FMI2_Export const char *fmi2GetVersion(void) { return fmi2Version; }

FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                                           const fmi2String categories[])
{
    fmu_instance_t *inst = (fmu_instance_t *)c;
    FMU_UNUSED(nCategories);
    FMU_UNUSED(categories);
    if (inst == NULL) {
        return fmi2Error;
    }
    inst->log.debug_logging = loggingOn ? 1 : 0;
    return fmi2OK;
}

static void fmu_reset_to_defaults(fmu_instance_t *inst)
{
    memset(&inst->model, 0, sizeof inst->model);
    model_set_defaults(&inst->model);
    model_initialize(&inst->model);
    inst->mode = MODE_INSTANTIATED;
    inst->time_s = 0.0;
}

FMI2_Export fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                          fmi2String fmuResourceLocation,
                                          const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                          fmi2Boolean loggingOn)
{
    fmu_log_t log;
    fmu_instance_t *inst;
    size_t name_len;
    FMU_UNUSED(fmuResourceLocation);
    FMU_UNUSED(visible);

    if (functions == NULL) {
        return NULL;
    }
    log.functions = *functions;
    log.instance_name = instanceName != NULL ? instanceName : "";
    log.debug_logging = loggingOn ? 1 : 0;

    if (functions->allocateMemory == NULL || functions->freeMemory == NULL) {
        fmu_log_error(&log, "fmi2Instantiate: allocateMemory and freeMemory callbacks are required");
        return NULL;
    }
    if (instanceName == NULL || instanceName[0] == '\0') {
        fmu_log_error(&log, "fmi2Instantiate: instanceName must be a non-empty string");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        fmu_log_error(&log, "fmi2Instantiate: this FMU supports Co-Simulation only");
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        fmu_log_error(&log, "fmi2Instantiate: GUID %s does not match this binary's %s",
                      fmuGUID != NULL ? fmuGUID : "(null)", MODEL_GUID);
        return NULL;
    }

    inst = (fmu_instance_t *)functions->allocateMemory(1, sizeof(fmu_instance_t));
    if (inst == NULL) {
        fmu_log_error(&log, "fmi2Instantiate: out of memory");
        return NULL;
    }
    name_len = strlen(instanceName);
    inst->instance_name = (char *)functions->allocateMemory(name_len + 1, 1);
    if (inst->instance_name == NULL) {
        functions->freeMemory(inst);
        fmu_log_error(&log, "fmi2Instantiate: out of memory");
        return NULL;
    }
    memcpy(inst->instance_name, instanceName, name_len + 1);
    inst->log = log;
    inst->log.instance_name = inst->instance_name;
    fmu_reset_to_defaults(inst);
    fmu_log_debug(&inst->log, "instantiated %s", MODEL_GUID);
    return (fmi2Component)inst;
}

FMI2_Export void fmi2FreeInstance(fmi2Component c)
{
    fmu_instance_t *inst = (fmu_instance_t *)c;
    fmi2CallbackFreeMemory free_memory;
    if (inst == NULL) {
        return;
    }
    free_memory = inst->log.functions.freeMemory;
    free_memory(inst->instance_name);
    free_memory(inst);
}

FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                                           fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    fmu_instance_t *inst = (fmu_instance_t *)c;
    /* The internal sub-step is fixed by the stiffness analysis in
     * hydraulics.h, so a tolerance has nothing to act on. */
    FMU_UNUSED(toleranceDefined);
    FMU_UNUSED(tolerance);
    FMU_UNUSED(stopTimeDefined);
    FMU_UNUSED(stopTime);
    if (inst == NULL) {
        return fmi2Error;
    }
    if (fmu_require_mode(inst, FMU_MASK(MODE_INSTANTIATED), "fmi2SetupExperiment") != fmi2OK) {
        return fmi2Error;
    }
    if (!fmu_is_finite(startTime)) {
        fmu_log_error(&inst->log, "fmi2SetupExperiment: startTime = %g is not finite", startTime);
        return fmi2Error;
    }
    inst->time_s = startTime;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    fmu_instance_t *inst = (fmu_instance_t *)c;
    if (inst == NULL) {
        return fmi2Error;
    }
    if (fmu_require_mode(inst, FMU_MASK(MODE_INSTANTIATED), "fmi2EnterInitializationMode") != fmi2OK) {
        return fmi2Error;
    }
    inst->mode = MODE_INITIALIZATION;
    return fmi2OK;
}

/* Checks every parameter against its rule and the model's relations;
 * logs each problem by the parameter's name. */
static int fmu_validate_parameters(fmu_instance_t *inst)
{
    int problems = 0;
    size_t i;
    for (i = 0; i < N_REAL_VARS; ++i) {
        const fmu_var_t *v = &REAL_VARS[i];
        if (v->causality == CAUSALITY_PARAMETER) {
            problems += fmu_check_real_rule(&inst->log, v->name, v->rule, *fmu_real_at(inst, v));
        }
    }
    for (i = 0; i < N_INTEGER_VARS; ++i) {
        const fmu_var_t *v = &INTEGER_VARS[i];
        if (v->causality == CAUSALITY_PARAMETER) {
            problems += fmu_check_integer_rule(&inst->log, v->name, v->rule, *fmu_integer_at(inst, v));
        }
    }
    /* Relations only mean something once each value is valid on its own. */
    if (problems == 0) {
        problems += model_validate(&inst->model, &inst->log);
    }
    return problems;
}

FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    fmu_instance_t *inst = (fmu_instance_t *)c;
    if (inst == NULL) {
        return fmi2Error;
    }
    if (fmu_require_mode(inst, FMU_MASK(MODE_INITIALIZATION), "fmi2ExitInitializationMode") != fmi2OK) {
        return fmi2Error;
    }
    if (fmu_validate_parameters(inst) != 0) {
        inst->mode = MODE_ERROR;
        return fmi2Error;
    }
    model_initialize(&inst->model);
    inst->mode = MODE_STEP;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2Terminate(fmi2Component c)
{
    fmu_instance_t *inst = (fmu_instance_t *)c;
    if (inst == NULL) {
        return fmi2Error;
    }
    if (fmu_require_mode(inst, FMU_MASK(MODE_STEP) | FMU_MASK(MODE_ERROR), "fmi2Terminate") != fmi2OK) {
        return fmi2Error;
    }
    inst->mode = MODE_TERMINATED;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2Reset(fmi2Component c)
{
    fmu_instance_t *inst = (fmu_instance_t *)c;
    if (inst == NULL) {
        return fmi2Error;
    }
    fmu_reset_to_defaults(inst);
    return fmi2OK;
}

/* ---- getting and setting variables -------------------------------------- */

FMI2_Export fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    fmu_instance_t *inst = (fmu_instance_t *)c;
    size_t i;
    if (inst == NULL) {
        return fmi2Error;
    }
    fmu_refresh_before_step(inst);
    for (i = 0; i < nvr; ++i) {
        const fmu_var_t *v = fmu_find_var(REAL_VARS, N_REAL_VARS, vr[i]);
        if (v == NULL) {
            fmu_log_error(&inst->log, "fmi2GetReal: unknown value reference %u", (unsigned)vr[i]);
            return fmi2Error;
        }
        value[i] = *fmu_real_at(inst, v);
    }
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      fmi2Integer value[])
{
    fmu_instance_t *inst = (fmu_instance_t *)c;
    size_t i;
    if (inst == NULL) {
        return fmi2Error;
    }
    for (i = 0; i < nvr; ++i) {
        const fmu_var_t *v = fmu_find_var(INTEGER_VARS, N_INTEGER_VARS, vr[i]);
        if (v == NULL) {
            fmu_log_error(&inst->log, "fmi2GetInteger: unknown value reference %u", (unsigned)vr[i]);
            return fmi2Error;
        }
        value[i] = *fmu_integer_at(inst, v);
    }
    return fmi2OK;
}

FMU_NO_VARIABLES(fmi2GetBoolean, fmi2Boolean, "Boolean")

FMU_NO_VARIABLES(fmi2GetString, fmi2String, "String")

FMI2_Export fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                   const fmi2Real value[])
{
    fmu_instance_t *inst = (fmu_instance_t *)c;
    size_t i;
    if (inst == NULL) {
        return fmi2Error;
    }
    for (i = 0; i < nvr; ++i) {
        const fmu_var_t *v = fmu_find_var(REAL_VARS, N_REAL_VARS, vr[i]);
        if (v == NULL) {
            fmu_log_error(&inst->log, "fmi2SetReal: unknown value reference %u", (unsigned)vr[i]);
            return fmi2Error;
        }
        if (fmu_check_settable(inst, v) != fmi2OK) {
            return fmi2Error;
        }
        /* A parameter is judged at fmi2ExitInitializationMode, where all
         * relations are known; a non-finite input is an error at once. */
        if (v->causality == CAUSALITY_INPUT && !fmu_is_finite(value[i])) {
            fmu_log_error(&inst->log, "input %s = %g is not finite", v->name, value[i]);
            return fmi2Error;
        }
        *fmu_real_at(inst, v) = value[i];
    }
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Integer value[])
{
    fmu_instance_t *inst = (fmu_instance_t *)c;
    size_t i;
    if (inst == NULL) {
        return fmi2Error;
    }
    for (i = 0; i < nvr; ++i) {
        const fmu_var_t *v = fmu_find_var(INTEGER_VARS, N_INTEGER_VARS, vr[i]);
        if (v == NULL) {
            fmu_log_error(&inst->log, "fmi2SetInteger: unknown value reference %u", (unsigned)vr[i]);
            return fmi2Error;
        }
        if (fmu_check_settable(inst, v) != fmi2OK) {
            return fmi2Error;
        }
        *fmu_integer_at(inst, v) = value[i];
    }
    return fmi2OK;
}

FMU_NO_VARIABLES(fmi2SetBoolean, const fmi2Boolean, "Boolean")

FMU_NO_VARIABLES(fmi2SetString, const fmi2String, "String")

/* ---- unsupported optional features (capability flags say false) -------- */

FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    FMU_UNUSED(FMUstate);
    FMU_NOT_SUPPORTED("fmi2GetFMUstate");
}

FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    FMU_UNUSED(FMUstate);
    FMU_NOT_SUPPORTED("fmi2SetFMUstate");
}

FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    FMU_UNUSED(FMUstate);
    FMU_NOT_SUPPORTED("fmi2FreeFMUstate");
}

FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    FMU_UNUSED(FMUstate);
    FMU_UNUSED(size);
    FMU_NOT_SUPPORTED("fmi2SerializedFMUstateSize");
}

FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                             size_t size)
{
    FMU_UNUSED(FMUstate);
    FMU_UNUSED(serializedState);
    FMU_UNUSED(size);
    FMU_NOT_SUPPORTED("fmi2SerializeFMUstate");
}

FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                               fmi2FMUstate *FMUstate)
{
    FMU_UNUSED(serializedState);
    FMU_UNUSED(size);
    FMU_UNUSED(FMUstate);
    FMU_NOT_SUPPORTED("fmi2DeSerializeFMUstate");
}

FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                                    size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                                    size_t nKnown, const fmi2Real dvKnown[],
                                                    fmi2Real dvUnknown[])
{
    FMU_UNUSED(vUnknown_ref);
    FMU_UNUSED(nUnknown);
    FMU_UNUSED(vKnown_ref);
    FMU_UNUSED(nKnown);
    FMU_UNUSED(dvKnown);
    FMU_UNUSED(dvUnknown);
    FMU_NOT_SUPPORTED("fmi2GetDirectionalDerivative");
}

FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                   const fmi2Integer order[], const fmi2Real value[])
{
    FMU_UNUSED(vr);
    FMU_UNUSED(nvr);
    FMU_UNUSED(order);
    FMU_UNUSED(value);
    FMU_NOT_SUPPORTED("fmi2SetRealInputDerivatives (canInterpolateInputs is false)");
}

FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                    const fmi2Integer order[], fmi2Real value[])
{
    FMU_UNUSED(vr);
    FMU_UNUSED(nvr);
    FMU_UNUSED(order);
    FMU_UNUSED(value);
    FMU_NOT_SUPPORTED("fmi2GetRealOutputDerivatives (maxOutputDerivativeOrder is 0)");
}

/* ---- stepping ------------------------------------------------------------ */

FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                                  fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    fmu_instance_t *inst = (fmu_instance_t *)c;
    double h = communicationStepSize;
    FMU_UNUSED(noSetFMUStatePriorToCurrentPoint);
    if (inst == NULL) {
        return fmi2Error;
    }
    if (fmu_require_mode(inst, FMU_MASK(MODE_STEP), "fmi2DoStep") != fmi2OK) {
        return fmi2Error;
    }
    if (!(fmu_is_finite(h) && h >= 0.0) || !fmu_is_finite(currentCommunicationPoint)) {
        fmu_log_error(&inst->log, "fmi2DoStep: communication point %g and step size %g must be finite, "
                      "step size >= 0", currentCommunicationPoint, h);
        inst->mode = MODE_ERROR;
        return fmi2Error;
    }
    /* Without FMU state rollback a step can only continue where the last
     * one ended; an earlier point means the master expects a rollback. */
    if (currentCommunicationPoint < inst->time_s - 1.0e-9 * (1.0 + fabs(inst->time_s))) {
        fmu_log_error(&inst->log, "fmi2DoStep: communication point %.12g lies before the FMU time %.12g "
                      "(rolling back is not supported)", currentCommunicationPoint, inst->time_s);
        inst->mode = MODE_ERROR;
        return fmi2Error;
    }
    if (h > 0.0 && model_do_step(&inst->model, h, &inst->log) != 0) {
        inst->mode = MODE_ERROR;
        return fmi2Error;
    }
    inst->time_s = currentCommunicationPoint + h;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2CancelStep(fmi2Component c)
{
    FMU_NOT_SUPPORTED("fmi2CancelStep (canRunAsynchronuously is false)");
}

FMI2_Export fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    FMU_UNUSED(s);
    FMU_UNUSED(value);
    FMU_NOT_SUPPORTED("fmi2GetStatus (steps never return fmi2Pending)");
}

FMI2_Export fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    fmu_instance_t *inst = (fmu_instance_t *)c;
    if (inst == NULL) {
        return fmi2Error;
    }
    if (s == fmi2LastSuccessfulTime) {
        *value = inst->time_s;
        return fmi2OK;
    }
    FMU_NOT_SUPPORTED("fmi2GetRealStatus for this status kind");
}

FMI2_Export fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    FMU_UNUSED(s);
    FMU_UNUSED(value);
    FMU_NOT_SUPPORTED("fmi2GetIntegerStatus");
}

FMI2_Export fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    fmu_instance_t *inst = (fmu_instance_t *)c;
    if (inst == NULL) {
        return fmi2Error;
    }
    if (s == fmi2Terminated) {
        /* The FMU never asks the master to stop. */
        *value = fmi2False;
        return fmi2OK;
    }
    FMU_NOT_SUPPORTED("fmi2GetBooleanStatus for this status kind");
}

FMI2_Export fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    FMU_UNUSED(s);
    FMU_UNUSED(value);
    FMU_NOT_SUPPORTED("fmi2GetStringStatus");
}

#endif /* GRABTWIN_FMU_FMI2_CS_H */
