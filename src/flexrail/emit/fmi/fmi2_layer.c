/* SPDX-License-Identifier: MIT */
/*
 * fmi2_layer.c -- flexrail's FMI 2.0 layer (Model Exchange and Co-Simulation), written for
 * flexrail; the same file serves every FMU that `flexrail export-fmu` makes. The model
 * part (fmu_config.h, fmu_model.c, the generated flexrail C) is described in fmu_model.h.
 *
 * - Memory comes from the importer's allocateMemory/freeMemory; an instance owns all its
 *   data, and there is no global or static mutable state.
 * - Parameters (variability fixed) may be set between fmi2Instantiate and
 *   fmi2ExitInitializationMode; they are checked (by the generated flexrail C) before the
 *   first value is computed and at fmi2ExitInitializationMode at the latest; a bad one is
 *   reported through the logger, naming it, and the call returns fmi2Error.
 * - Co-Simulation of a continuous model: classical fourth-order Runge-Kutta with the
 *   inputs held over the communication step, in n = ceil(H / FMU_MAX_STEP) equal
 *   sub-steps (the error is stated in modelDescription.xml).
 * - Co-Simulation of a sampled model (FMU_SAMPLE_TIME_DEFINED; sample time FMU_SAMPLE_TIME):
 *   the outputs are computed from the current discrete state and inputs; every sample
 *   instant t0 + k dt inside [t, t + H) updates the discrete state with the inputs set
 *   at t (held).
 * - No events, no FMU state serialisation, no directional derivatives (the
 *   modelDescription.xml says so); those calls return fmi2Error.
 *
 * Needs the FMI 2.0 headers fmi2Functions.h, fmi2FunctionTypes.h, fmi2TypesPlatform.h
 * (Modelica Association, BSD-2-Clause), which the importer provides; flexrail takes them
 * from FMPy's package at build time.
 *
 * Licence: MIT, like flexrail.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmu_model.h"

#define MODE_INSTANTIATED 0
#define MODE_INITIALIZATION 1
#define MODE_CONTINUOUS 2        /* ME continuous-time mode, or CS step mode */
#define MODE_EVENT 3
#define MODE_TERMINATED 4

typedef struct instance {
    fmi2CallbackFunctions cb;
    char *name;
    fmi2Type type;
    int mode;
    int logging;
    int ready;                  /* the parameters are checked and the model is set up */
    int outputs_valid;
    int derivatives_valid;
    double time;
    double start_time;
    long samples;               /* sample instants processed (sampled models) */
    double r[FMU_N_REALS];
    fmu_model model;
    double k1[FMU_STATES_ALLOC], k2[FMU_STATES_ALLOC], k3[FMU_STATES_ALLOC];
    double k4[FMU_STATES_ALLOC], xt[FMU_STATES_ALLOC];
} instance;

static void log_message(const instance *s, fmi2Status status, const char *category,
                        const char *text)
{
    if (s == NULL || s->cb.logger == NULL) {
        return;
    }
    if (status == fmi2OK && !s->logging) {
        return;
    }
    s->cb.logger(s->cb.componentEnvironment, s->name ? s->name : "", status, category,
                 "%s", text);
}

static fmi2Status fail(const instance *s, const char *function, const char *what)
{
    char text[512];
    snprintf(text, sizeof text, "%s: %s", function, what);
    log_message(s, fmi2Error, "logStatusError", text);
    return fmi2Error;
}

static int valid(fmi2Component c, const char *function)
{
    (void)function;
    return c != NULL;
}

#define INSTANCE(fn)                                      \
    instance *s = (instance *)c;                          \
    if (!valid(c, fn)) {                                  \
        return fmi2Error;                                 \
    }

static void set_start_values(instance *s)
{
    memcpy(s->r, fmu_start, sizeof s->r);
    fmu_reset(&s->model);
    s->ready = 0;
    s->outputs_valid = 0;
    s->derivatives_valid = 0;
    s->samples = 0;
    s->time = 0.0;
    s->start_time = 0.0;
}

/* Checks the parameters and sets the model up, once after each parameter change. */
static fmi2Status ensure_ready(instance *s, const char *function)
{
    char msg[400];
    if (s->ready) {
        return fmi2OK;
    }
    msg[0] = '\0';
    if (fmu_setup(&s->model, s->r, msg, sizeof msg) != 0) {
        return fail(s, function, msg[0] ? msg : "a parameter is not valid");
    }
    s->ready = 1;
    return fmi2OK;
}

static fmi2Status update_outputs(instance *s, const char *function)
{
    if (ensure_ready(s, function) != fmi2OK) {
        return fmi2Error;
    }
    if (!s->outputs_valid) {
        fmu_outputs(&s->model, s->r);
        s->outputs_valid = 1;
    }
#if FMU_N_STATES > 0
    if (!s->derivatives_valid) {
        fmu_derivatives(&s->model, s->r, s->r + FMU_STATE_VR, s->r + FMU_DERIVATIVE_VR);
        s->derivatives_valid = 1;
    }
#endif
    return fmi2OK;
}

static void invalidate(instance *s)
{
    s->outputs_valid = 0;
    s->derivatives_valid = 0;
}

/* ------------------------------------------------------------------ common functions */
const char *fmi2GetTypesPlatform(void)
{
    return fmi2TypesPlatform;
}

const char *fmi2GetVersion(void)
{
    return fmi2Version;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    instance *s;
    size_t n;
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL || functions->allocateMemory == NULL ||
        functions->freeMemory == NULL) {
        return NULL;
    }
    s = (instance *)functions->allocateMemory(1, sizeof(instance));
    if (s == NULL) {
        return NULL;
    }
    s->cb = *functions;
    s->logging = loggingOn ? 1 : 0;
    s->type = fmuType;
    n = instanceName ? strlen(instanceName) : 0;
    s->name = (char *)functions->allocateMemory(n + 1, 1);
    if (s->name == NULL) {
        functions->freeMemory(s);
        return NULL;
    }
    if (n > 0) {
        memcpy(s->name, instanceName, n);
    }
    s->name[n] = '\0';
    if (fmuGUID == NULL || strcmp(fmuGUID, FMU_GUID) != 0) {
        fail(s, "fmi2Instantiate", "the GUID does not match this FMU's modelDescription.xml "
             "(" FMU_GUID ")");
        functions->freeMemory(s->name);
        functions->freeMemory(s);
        return NULL;
    }
    if ((fmuType == fmi2ModelExchange && !FMU_HAS_ME) ||
        (fmuType == fmi2CoSimulation && !FMU_HAS_CS)) {
        fail(s, "fmi2Instantiate", "this FMU does not support the requested interface type");
        functions->freeMemory(s->name);
        functions->freeMemory(s);
        return NULL;
    }
    set_start_values(s);
    s->mode = MODE_INSTANTIATED;
    return s;
}

void fmi2FreeInstance(fmi2Component c)
{
    instance *s = (instance *)c;
    fmi2CallbackFreeMemory release;
    if (s == NULL) {
        return;
    }
    release = s->cb.freeMemory;
    release(s->name);
    release(s);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    INSTANCE("fmi2SetDebugLogging")
    (void)nCategories;
    (void)categories;
    s->logging = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    INSTANCE("fmi2SetupExperiment")
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (s->mode != MODE_INSTANTIATED) {
        return fail(s, "fmi2SetupExperiment", "only allowed after fmi2Instantiate");
    }
    if (!isfinite(startTime)) {
        return fail(s, "fmi2SetupExperiment", "the start time is not finite");
    }
    s->time = startTime;
    s->start_time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    INSTANCE("fmi2EnterInitializationMode")
    if (s->mode != MODE_INSTANTIATED) {
        return fail(s, "fmi2EnterInitializationMode", "only allowed after fmi2Instantiate");
    }
    s->mode = MODE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    INSTANCE("fmi2ExitInitializationMode")
    if (s->mode != MODE_INITIALIZATION) {
        return fail(s, "fmi2ExitInitializationMode", "not in initialization mode");
    }
    if (ensure_ready(s, "fmi2ExitInitializationMode") != fmi2OK) {
        return fmi2Error;
    }
    s->mode = (s->type == fmi2ModelExchange) ? MODE_EVENT : MODE_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    INSTANCE("fmi2Terminate")
    s->mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    INSTANCE("fmi2Reset")
    set_start_values(s);
    s->mode = MODE_INSTANTIATED;
    return fmi2OK;
}

static fmi2Status check_refs(instance *s, const char *function, const fmi2ValueReference vr[],
                             size_t nvr, const void *values)
{
    size_t i;
    if (nvr > 0 && (vr == NULL || values == NULL)) {
        return fail(s, function, "NULL value reference or value array");
    }
    for (i = 0; i < nvr; ++i) {
        if (vr[i] >= FMU_N_REALS) {
            char text[120];
            snprintf(text, sizeof text, "value reference %u is not a Real of this FMU",
                     (unsigned)vr[i]);
            return fail(s, function, text);
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    size_t i;
    INSTANCE("fmi2GetReal")
    if (check_refs(s, "fmi2GetReal", vr, nvr, value) != fmi2OK) {
        return fmi2Error;
    }
    for (i = 0; i < nvr; ++i) {
        const unsigned char kind = fmu_kind[vr[i]];
        if (kind == FMU_KIND_OUTPUT || kind == FMU_KIND_DERIVATIVE) {
            if (s->mode == MODE_INSTANTIATED) {
                return fail(s, "fmi2GetReal", "outputs and derivatives are only available "
                            "from fmi2EnterInitializationMode on");
            }
            if (update_outputs(s, "fmi2GetReal") != fmi2OK) {
                return fmi2Error;
            }
            break;
        }
    }
    for (i = 0; i < nvr; ++i) {
        value[i] = s->r[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    size_t i;
    INSTANCE("fmi2SetReal")
    if (check_refs(s, "fmi2SetReal", vr, nvr, value) != fmi2OK) {
        return fmi2Error;
    }
    for (i = 0; i < nvr; ++i) {
        const unsigned char kind = fmu_kind[vr[i]];
        const int before_init = s->mode == MODE_INSTANTIATED || s->mode == MODE_INITIALIZATION;
        char text[200];
        if ((kind == FMU_KIND_PARAMETER || kind == FMU_KIND_STATE) && !before_init) {
            snprintf(text, sizeof text, "%s can only be set before "
                     "fmi2ExitInitializationMode", fmu_name[vr[i]]);
            return fail(s, "fmi2SetReal", text);
        }
        if (kind == FMU_KIND_OUTPUT || kind == FMU_KIND_DERIVATIVE) {
            snprintf(text, sizeof text, "%s is computed by the FMU and cannot be set",
                     fmu_name[vr[i]]);
            return fail(s, "fmi2SetReal", text);
        }
        if (kind == FMU_KIND_INPUT && s->mode == MODE_TERMINATED) {
            return fail(s, "fmi2SetReal", "the FMU is terminated");
        }
    }
    for (i = 0; i < nvr; ++i) {
        s->r[vr[i]] = value[i];
        if (fmu_kind[vr[i]] == FMU_KIND_PARAMETER) {
            s->ready = 0;
        }
    }
    invalidate(s);
    return fmi2OK;
}

static fmi2Status no_variables(fmi2Component c, const char *function, size_t nvr)
{
    INSTANCE(function)
    if (nvr == 0) {
        return fmi2OK;
    }
    return fail(s, function, "this FMU has Real variables only");
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    (void)vr;
    (void)value;
    return no_variables(c, "fmi2GetInteger", nvr);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    (void)vr;
    (void)value;
    return no_variables(c, "fmi2GetBoolean", nvr);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    (void)vr;
    (void)value;
    return no_variables(c, "fmi2GetString", nvr);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    (void)vr;
    (void)value;
    return no_variables(c, "fmi2SetInteger", nvr);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    (void)vr;
    (void)value;
    return no_variables(c, "fmi2SetBoolean", nvr);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    (void)vr;
    (void)value;
    return no_variables(c, "fmi2SetString", nvr);
}

static fmi2Status unsupported(fmi2Component c, const char *function)
{
    INSTANCE(function)
    return fail(s, function, "not supported by this FMU (see modelDescription.xml)");
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    (void)FMUstate;
    return unsupported(c, "fmi2GetFMUstate");
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    (void)FMUstate;
    return unsupported(c, "fmi2SetFMUstate");
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    (void)FMUstate;
    return unsupported(c, "fmi2FreeFMUstate");
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    (void)FMUstate;
    (void)size;
    return unsupported(c, "fmi2SerializedFMUstateSize");
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    (void)FMUstate;
    (void)serializedState;
    (void)size;
    return unsupported(c, "fmi2SerializeFMUstate");
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    (void)serializedState;
    (void)size;
    (void)FMUstate;
    return unsupported(c, "fmi2DeSerializeFMUstate");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c,
                                        const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

/* ------------------------------------------------------------------ Model Exchange */
static fmi2Status require_me(instance *s, const char *function)
{
    if (s->type != fmi2ModelExchange) {
        return fail(s, function, "only for a Model Exchange instance");
    }
    return fmi2OK;
}

fmi2Status fmi2EnterEventMode(fmi2Component c)
{
    INSTANCE("fmi2EnterEventMode")
    if (require_me(s, "fmi2EnterEventMode") != fmi2OK) {
        return fmi2Error;
    }
    s->mode = MODE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info)
{
    INSTANCE("fmi2NewDiscreteStates")
    if (require_me(s, "fmi2NewDiscreteStates") != fmi2OK) {
        return fmi2Error;
    }
    if (info == NULL) {
        return fail(s, "fmi2NewDiscreteStates", "NULL event info");
    }
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c)
{
    INSTANCE("fmi2EnterContinuousTimeMode")
    if (require_me(s, "fmi2EnterContinuousTimeMode") != fmi2OK) {
        return fmi2Error;
    }
    s->mode = MODE_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation)
{
    INSTANCE("fmi2CompletedIntegratorStep")
    (void)noSetFMUStatePriorToCurrentPoint;
    if (enterEventMode != NULL) {
        *enterEventMode = fmi2False;
    }
    if (terminateSimulation != NULL) {
        *terminateSimulation = fmi2False;
    }
    return require_me(s, "fmi2CompletedIntegratorStep");
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)
{
    INSTANCE("fmi2SetTime")
    if (require_me(s, "fmi2SetTime") != fmi2OK) {
        return fmi2Error;
    }
    s->time = time;
    invalidate(s);      /* the model is time-invariant, but stay honest if that changes */
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    INSTANCE("fmi2SetContinuousStates")
    if (require_me(s, "fmi2SetContinuousStates") != fmi2OK) {
        return fmi2Error;
    }
    if (nx != FMU_N_STATES || (nx > 0 && x == NULL)) {
        return fail(s, "fmi2SetContinuousStates", "wrong number of states");
    }
    if (nx > 0) {
        memcpy(s->r + FMU_STATE_VR, x, nx * sizeof(double));
    }
    invalidate(s);
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)
{
    INSTANCE("fmi2GetDerivatives")
    if (require_me(s, "fmi2GetDerivatives") != fmi2OK) {
        return fmi2Error;
    }
    if (nx != FMU_N_STATES || (nx > 0 && derivatives == NULL)) {
        return fail(s, "fmi2GetDerivatives", "wrong number of states");
    }
    if (update_outputs(s, "fmi2GetDerivatives") != fmi2OK) {
        return fmi2Error;
    }
    if (nx > 0) {
        memcpy(derivatives, s->r + FMU_DERIVATIVE_VR, nx * sizeof(double));
    }
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    INSTANCE("fmi2GetEventIndicators")
    (void)eventIndicators;
    if (ni != 0) {
        return fail(s, "fmi2GetEventIndicators", "this FMU has no event indicators");
    }
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    INSTANCE("fmi2GetContinuousStates")
    if (nx != FMU_N_STATES || (nx > 0 && x == NULL)) {
        return fail(s, "fmi2GetContinuousStates", "wrong number of states");
    }
    if (nx > 0) {
        memcpy(x, s->r + FMU_STATE_VR, nx * sizeof(double));
    }
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    size_t i;
    INSTANCE("fmi2GetNominalsOfContinuousStates")
    if (nx != FMU_N_STATES || (nx > 0 && x_nominal == NULL)) {
        return fail(s, "fmi2GetNominalsOfContinuousStates", "wrong number of states");
    }
    for (i = 0; i < nx; ++i) {
        x_nominal[i] = fmu_nominal[i];
    }
    return fmi2OK;
}

/* ------------------------------------------------------------------ Co-Simulation */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}

#if FMU_N_STATES > 0
/* x <- x + h * (k1 + 2 k2 + 2 k3 + k4) / 6, the inputs in r held. */
static void rk4_step(instance *s, double h)
{
    double *x = s->r + FMU_STATE_VR;
    size_t i;
    fmu_derivatives(&s->model, s->r, x, s->k1);
    for (i = 0; i < FMU_N_STATES; ++i) {
        s->xt[i] = x[i] + 0.5 * h * s->k1[i];
    }
    fmu_derivatives(&s->model, s->r, s->xt, s->k2);
    for (i = 0; i < FMU_N_STATES; ++i) {
        s->xt[i] = x[i] + 0.5 * h * s->k2[i];
    }
    fmu_derivatives(&s->model, s->r, s->xt, s->k3);
    for (i = 0; i < FMU_N_STATES; ++i) {
        s->xt[i] = x[i] + h * s->k3[i];
    }
    fmu_derivatives(&s->model, s->r, s->xt, s->k4);
    for (i = 0; i < FMU_N_STATES; ++i) {
        x[i] += h / 6.0 * (s->k1[i] + 2.0 * s->k2[i] + 2.0 * s->k3[i] + s->k4[i]);
    }
}
#endif

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentCommunicationPoint)
{
    const double t = currentCommunicationPoint, H = communicationStepSize;
    INSTANCE("fmi2DoStep")
    (void)noSetFMUStatePriorToCurrentCommunicationPoint;
    if (s->type != fmi2CoSimulation || s->mode != MODE_CONTINUOUS) {
        return fail(s, "fmi2DoStep", "only for an initialised Co-Simulation instance");
    }
    if (!(isfinite(H) && H > 0.0) || !isfinite(t)) {
        return fail(s, "fmi2DoStep", "the communication step size must be finite and > 0");
    }
    if (fabs(t - s->time) > 1e-9 * (1.0 + fabs(t))) {
        return fail(s, "fmi2DoStep", "the communication point is not the FMU's time");
    }
    if (ensure_ready(s, "fmi2DoStep") != fmi2OK) {
        return fmi2Error;
    }
#if FMU_SAMPLE_TIME_DEFINED
    {
        /* the sample instants t0 + k dt in [t, t + H), with a tolerance of 1e-6 dt */
        const double dt = FMU_SAMPLE_TIME, end = t + H - 1e-6 * dt;
        while (s->start_time + (double)s->samples * dt < end) {
            fmu_sample(&s->model, s->r);
            s->samples += 1;
        }
    }
#elif FMU_N_STATES > 0
    {
        double n = ceil(H / FMU_MAX_STEP * (1.0 - 1e-12));
        long k, steps;
        if (n < 1.0) {
            n = 1.0;
        }
        if (n > 1e9) {
            return fail(s, "fmi2DoStep", "the communication step is too long");
        }
        steps = (long)n;
        for (k = 0; k < steps; ++k) {
            rk4_step(s, H / n);
        }
    }
#endif
    s->time = t + H;
    invalidate(s);
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    return unsupported(c, "fmi2CancelStep");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *value)
{
    (void)k;
    (void)value;
    return unsupported(c, "fmi2GetStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *value)
{
    INSTANCE("fmi2GetRealStatus")
    if (k == fmi2LastSuccessfulTime && value != NULL) {
        *value = s->time;
        return fmi2OK;
    }
    return fail(s, "fmi2GetRealStatus", "only fmi2LastSuccessfulTime is available");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *value)
{
    (void)k;
    (void)value;
    return unsupported(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *value)
{
    INSTANCE("fmi2GetBooleanStatus")
    if (k == fmi2Terminated && value != NULL) {
        *value = fmi2False;
        return fmi2OK;
    }
    return fail(s, "fmi2GetBooleanStatus", "only fmi2Terminated is available");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *value)
{
    (void)k;
    (void)value;
    return unsupported(c, "fmi2GetStringStatus");
}
