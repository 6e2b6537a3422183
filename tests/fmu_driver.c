/*
 * A driver that makes the FMI 2.0 calls of an importer on one flexrail FMU, linked with
 * its sources (tests/test_fmu.py builds it with -Werror and ASan/UBSan):
 *
 *   - two Co-Simulation instances at once, the second with every parameter 1 % larger,
 *     stepped in turn: their outputs must differ, and the first must equal a third
 *     instance run alone afterwards (no state shared between instances);
 *   - Model Exchange (if the FMU has it): the calls of an integrator, explicit Euler;
 *   - a bad parameter (the first one set to -1): fmi2ExitInitializationMode returns
 *     fmi2Error and the logger receives a message naming it;
 *   - calls in the wrong state and bad value references return fmi2Error, not a crash.
 *
 * Prints "ok" and exits 0 when every check holds.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmu_model.h"

typedef struct log_buffer {
    char text[2048];
    int errors;
} log_buffer;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    log_buffer *log = (log_buffer *)env;
    (void)name;
    (void)category;
    if (status == fmi2Error && log != NULL) {
        log->errors += 1;
        if (strcmp(message, "%s") == 0) {
            /* flexrail's layer passes its text as the one argument of "%s" */
            va_list ap;
            va_start(ap, message);
            strncat(log->text, va_arg(ap, const char *),
                    sizeof log->text - strlen(log->text) - 2);
            strcat(log->text, "\n");
            va_end(ap);
        }
    }
}

static int failures = 0;

#define CHECK(cond, what)                                                   \
    do {                                                                    \
        if (!(cond)) {                                                      \
            fprintf(stderr, "FAILED: %s (line %d)\n", what, __LINE__);      \
            failures += 1;                                                  \
        }                                                                   \
    } while (0)

static fmi2Component instantiate(fmi2Type type, log_buffer *log, const char *name)
{
    fmi2CallbackFunctions cb;
    cb.logger = logger;
    cb.allocateMemory = calloc;
    cb.freeMemory = free;
    cb.stepFinished = NULL;
    cb.componentEnvironment = log;
    return fmi2Instantiate(name, type, FMU_GUID, "file:///nowhere", &cb, fmi2False,
                           fmi2False);
}

/* Sets each parameter to its start value times `scale` and each input to a small value. */
static void set_values(fmi2Component c, double scale)
{
    fmi2ValueReference vr;
    for (vr = 0; vr < FMU_N_REALS; ++vr) {
        double v = fmu_start[vr] * scale;
        if (fmu_kind[vr] == FMU_KIND_PARAMETER) {
            CHECK(fmi2SetReal(c, &vr, 1, &v) == fmi2OK, "set a parameter");
        } else if (fmu_kind[vr] == FMU_KIND_INPUT) {
            v = 1e-3 * (double)(vr + 1);
            CHECK(fmi2SetReal(c, &vr, 1, &v) == fmi2OK, "set an input");
        }
    }
}

static void start(fmi2Component c, double scale)
{
    CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK, "setup");
    set_values(c, scale);
    CHECK(fmi2EnterInitializationMode(c) == fmi2OK, "enter initialization");
    CHECK(fmi2ExitInitializationMode(c) == fmi2OK, "exit initialization");
}

static void outputs(fmi2Component c, double *y)
{
    fmi2ValueReference vr[FMU_N_REALS];
    size_t k;
    for (k = 0; k < FMU_N_REALS; ++k) {
        vr[k] = (fmi2ValueReference)k;
    }
    CHECK(fmi2GetReal(c, vr, FMU_N_REALS, y) == fmi2OK, "get every Real");
    for (k = 0; k < FMU_N_REALS; ++k) {
        CHECK(isfinite(y[k]), "every value finite");
    }
}

static void run_cs(void)
{
    log_buffer log;
    fmi2Component a, b, alone;
    double ya[FMU_N_REALS], yb[FMU_N_REALS], y1[FMU_N_REALS];
    int k;
    size_t i;
    double differ = 0.0, same = 0.0;
    memset(&log, 0, sizeof log);
    a = instantiate(fmi2CoSimulation, &log, "a");
    b = instantiate(fmi2CoSimulation, &log, "b");
    CHECK(a != NULL && b != NULL, "two instances");
    if (a == NULL || b == NULL) {
        return;
    }
    start(a, 1.0);
    start(b, 1.01);
    for (k = 0; k < 200; ++k) {
        CHECK(fmi2DoStep(a, 1e-3 * k, 1e-3, fmi2True) == fmi2OK, "doStep a");
        CHECK(fmi2DoStep(b, 1e-3 * k, 1e-3, fmi2True) == fmi2OK, "doStep b");
    }
    outputs(a, ya);
    outputs(b, yb);
    alone = instantiate(fmi2CoSimulation, &log, "alone");
    CHECK(alone != NULL, "a third instance");
    if (alone != NULL) {
        start(alone, 1.0);
        for (k = 0; k < 200; ++k) {
            CHECK(fmi2DoStep(alone, 1e-3 * k, 1e-3, fmi2True) == fmi2OK, "doStep alone");
        }
        outputs(alone, y1);
        for (i = 0; i < FMU_N_OUTPUTS; ++i) {
            same += fabs(y1[FMU_OUTPUT_VR + i] - ya[FMU_OUTPUT_VR + i]);
        }
        CHECK(same == 0.0, "an instance gives the same outputs alone as beside another");
        fmi2FreeInstance(alone);
    }
    for (i = 0; i < FMU_N_OUTPUTS; ++i) {
        differ += fabs(yb[FMU_OUTPUT_VR + i] - ya[FMU_OUTPUT_VR + i]);
    }
    CHECK(FMU_N_STATES == 0 || differ > 0.0, "instances with other parameters differ");
    /* wrong state, wrong step, wrong reference: errors, not crashes */
    {
        fmi2ValueReference bad = FMU_N_REALS + 5, p;
        double v = 1.0;
        CHECK(fmi2GetReal(a, &bad, 1, &v) == fmi2Error, "unknown value reference");
        CHECK(fmi2DoStep(a, 123.0, 1e-3, fmi2True) == fmi2Error, "wrong communication point");
        CHECK(fmi2DoStep(a, 0.2, -1.0, fmi2True) == fmi2Error, "negative step");
        CHECK(fmi2EnterInitializationMode(a) == fmi2Error, "initialise twice");
        for (p = 0; p < FMU_N_REALS; ++p) {
            if (fmu_kind[p] == FMU_KIND_PARAMETER) {
                CHECK(fmi2SetReal(a, &p, 1, &v) == fmi2Error, "parameter after init");
                break;
            }
        }
        p = FMU_OUTPUT_VR;
        CHECK(fmi2SetReal(a, &p, 1, &v) == fmi2Error, "set an output");
    }
    CHECK(fmi2Terminate(a) == fmi2OK, "terminate");
    CHECK(fmi2Reset(b) == fmi2OK, "reset");
    fmi2FreeInstance(a);
    fmi2FreeInstance(b);
}

static void run_me(void)
{
#if FMU_HAS_ME
    log_buffer log;
    fmi2Component c;
    fmi2EventInfo info;
    fmi2Boolean enter, stop;
    double x[FMU_STATES_ALLOC], dx[FMU_STATES_ALLOC], nominal[FMU_STATES_ALLOC];
    double y[FMU_N_REALS];
    int k;
    size_t i;
    memset(&log, 0, sizeof log);
    c = instantiate(fmi2ModelExchange, &log, "me");
    CHECK(c != NULL, "ME instance");
    if (c == NULL) {
        return;
    }
    start(c, 1.0);
    CHECK(fmi2NewDiscreteStates(c, &info) == fmi2OK && !info.newDiscreteStatesNeeded,
          "no discrete states");
    CHECK(fmi2EnterContinuousTimeMode(c) == fmi2OK, "continuous time mode");
    CHECK(fmi2GetNominalsOfContinuousStates(c, nominal, FMU_N_STATES) == fmi2OK, "nominals");
    CHECK(fmi2GetContinuousStates(c, x, FMU_N_STATES) == fmi2OK, "states");
    for (k = 0; k < 1000; ++k) {
        CHECK(fmi2SetTime(c, 1e-5 * k) == fmi2OK, "set time");
        CHECK(fmi2SetContinuousStates(c, x, FMU_N_STATES) == fmi2OK, "set states");
        CHECK(fmi2GetDerivatives(c, dx, FMU_N_STATES) == fmi2OK, "derivatives");
        for (i = 0; i < FMU_N_STATES; ++i) {
            x[i] += 1e-5 * dx[i];
        }
        CHECK(fmi2CompletedIntegratorStep(c, fmi2True, &enter, &stop) == fmi2OK && !enter,
              "completed step");
    }
    outputs(c, y);
    CHECK(fmi2GetDerivatives(c, dx, FMU_N_STATES + 1) == fmi2Error, "wrong state count");
    CHECK(fmi2DoStep(c, 0.0, 1e-3, fmi2True) == fmi2Error, "doStep on an ME instance");
    fmi2FreeInstance(c);
#endif
}

static void run_bad_parameter(void)
{
    log_buffer log;
    fmi2Component c;
    fmi2ValueReference vr;
    double v = -1.0;
    for (vr = 0; vr < FMU_N_REALS; ++vr) {
        if (fmu_kind[vr] == FMU_KIND_PARAMETER) {
            break;
        }
    }
    if (vr == FMU_N_REALS) {
        return;         /* the controller has no parameters */
    }
    memset(&log, 0, sizeof log);
    c = instantiate(fmi2CoSimulation, &log, "bad");
    CHECK(c != NULL, "instance for the bad parameter");
    if (c == NULL) {
        return;
    }
    CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK, "setup");
    CHECK(fmi2SetReal(c, &vr, 1, &v) == fmi2OK, "a bad value is accepted until init");
    CHECK(fmi2EnterInitializationMode(c) == fmi2OK, "enter initialization");
    CHECK(fmi2ExitInitializationMode(c) == fmi2Error, "a bad parameter fails the init");
    CHECK(log.errors >= 1 && strstr(log.text, fmu_name[vr]) != NULL,
          "the log names the parameter");
    printf("logged: %s", log.text);
    fmi2FreeInstance(c);
}

int main(void)
{
    log_buffer log;
    memset(&log, 0, sizeof log);
    {
        fmi2CallbackFunctions cb;
        cb.logger = logger;
        cb.allocateMemory = calloc;
        cb.freeMemory = free;
        cb.stepFinished = NULL;
        cb.componentEnvironment = &log;
        CHECK(fmi2Instantiate("x", fmi2CoSimulation, "{not-the-guid}", "", &cb, fmi2False,
                              fmi2False) == NULL, "a wrong GUID is refused");
        CHECK(log.errors == 1, "and logged");
    }
    CHECK(strcmp(fmi2GetVersion(), "2.0") == 0, "version");
    run_cs();
    run_me();
    run_bad_parameter();
    if (failures) {
        fprintf(stderr, "%d checks failed\n", failures);
        return 1;
    }
    printf("ok\n");
    return 0;
}
