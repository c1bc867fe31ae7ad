/* drakesync's SSP parts: the FMI 2.0 co-simulation functions of one robot
   FMU or of the network FMU of a composed network (drakesync/fmu/ssp,
   fmu/README.md "Co-simulation robot by robot").

   This file is the one translation unit.  unit_data.h (written at export)
   defines the unit's variable table (SSP_VARIABLES: name, kind, type,
   start, by value reference) and its constants, and SSP_ROBOT (1: robot,
   0: network); the unit's text (ssp_robot.inc or ssp_network.inc) defines

     unit *unit_new(const double *values, double stop_time, char *why)
     void  unit_free(unit *u)
     int   unit_step(unit *u, double *values, char *why)   one period
     void  unit_outputs(unit *u, double *values)           at its time

   Both step exactly one communication period h from a point of the grid
   t_k = k h: the robot holds the messages the network delivered for
   (t_k, t_{k+1}], the network stores the messages the robots sent and
   delivers those of the next period (docs/specification.md).  Every name
   but the FMI functions is static. */

#include "fmi2Functions.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#if defined(__GNUC__)
#define DS_API static __attribute__((unused))  /* the engine's interface, private to this unit */
#else
#define DS_API static
#endif

enum { ST_OK = 0, ST_WARNING = 1, ST_DISCARD = 2, ST_ERROR = 3 };
enum { SSP_PARAMETER, SSP_INPUT, SSP_OUTPUT };
enum { SSP_REAL, SSP_INTEGER };
typedef struct { const char *name; int kind, type; double start; } ssp_variable;

#define MESSAGE_MAX 1024
#define TIME_TOLERANCE 1e-9          /* relative to max(1, |t|), as the native FMU */

#include "unit_data.h"

#if SSP_ROBOT
static void arm_terms(int m, const double *q, const double *v, double s, double *M, double *b,
                      double *M1, double *b1);
#define DS_HELD_FROM_OUTSIDE
#include "network.inc"
#include "ssp_robot.inc"
#else
#include "schedule.inc"
#include "ssp_network.inc"
#endif

enum { PHASE_INSTANTIATED, PHASE_INIT, PHASE_STEP, PHASE_TERMINATED };

typedef struct {
    fmi2CallbackFunctions callbacks;
    char name[128];
    int logging_on;
    int phase;
    double time;                     /* the last communication point, s */
    double stop_time;                /* s; -INFINITY: none given */
    double values[SSP_N_VARS];       /* by value reference (integers as doubles) */
    int outputs_fresh;               /* values' outputs are those of the parameters */
    unit *u;
    char failed[MESSAGE_MAX];        /* why the instance cannot step (empty: it can) */
} Instance;

static void say(Instance *in, int status, const char *format, ...)
{
    if (!in->callbacks.logger || (status == ST_OK && !in->logging_on))
        return;
    char message[MESSAGE_MAX], escaped[2 * MESSAGE_MAX];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    size_t n = 0;                    /* the logger is printf-like: '%' doubled */
    for (const char *p = message; *p && n < sizeof escaped - 2; p++) {
        escaped[n++] = *p;
        if (*p == '%')
            escaped[n++] = '%';
    }
    escaped[n] = '\0';
    static const char *const categories[] = {"logAll", "logStatusWarning", "logStatusDiscard",
                                             "logStatusError"};
    in->callbacks.logger(in->callbacks.componentEnvironment, in->name, (fmi2Status)status,
                         categories[status], escaped);
}

static int glue_unsupported(Instance *in, const char *what)
{
    if (in)
        say(in, ST_ERROR, "%s is not supported by this FMU", what);
    return ST_ERROR;
}

#define INSTANCE(c) ((Instance *)(c))
#define CHECK(c) do { if (!(c)) return fmi2Error; } while (0)

/* Before exit-initialization the outputs are those of the current
   parameters (a unit built and freed); after it, the unit's. */
static void refresh_outputs(Instance *in)
{
    if (in->u || in->outputs_fresh)
        return;
    char why[MESSAGE_MAX];
    unit *u = unit_new(in->values, in->stop_time, why);
    if (u) {
        unit_outputs(u, in->values);
        unit_free(u);
    }
    in->outputs_fresh = 1;
}

static void start_values(Instance *in)
{
    for (int k = 0; k < SSP_N_VARS; k++)
        in->values[k] = SSP_VARIABLES[k].start;
    in->phase = PHASE_INSTANTIATED;
    in->time = 0.0;
    in->stop_time = -INFINITY;
    in->outputs_fresh = 0;
    in->failed[0] = '\0';
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    (void)nCategories;
    (void)categories;
    CHECK(c);
    INSTANCE(c)->logging_on = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    (void)fmuResourceLocation;
    (void)visible;
    Instance *in = calloc(1, sizeof(Instance));
    if (!in)
        return NULL;
    if (functions)
        in->callbacks = *functions;
    snprintf(in->name, sizeof in->name, "%s", instanceName ? instanceName : "");
    in->logging_on = loggingOn;
    if (fmuType != fmi2CoSimulation || (fmuGUID && strcmp(fmuGUID, SSP_TOKEN) != 0)) {
        say(in, ST_ERROR, fmuType != fmi2CoSimulation ? "this FMU is for co-simulation only"
                                                      : "the GUID is not this FMU's %s", SSP_TOKEN);
        free(in);
        return NULL;
    }
    start_values(in);
    return in;
}

void fmi2FreeInstance(fmi2Component c)
{
    if (c) {
        unit_free(INSTANCE(c)->u);
        free(c);
    }
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    (void)toleranceDefined;
    (void)tolerance;
    CHECK(c);
    Instance *in = INSTANCE(c);
    if (in->phase != PHASE_INSTANTIATED) {
        say(in, ST_ERROR, "setupExperiment: only right after instantiation or reset");
        return fmi2Error;
    }
    if (fabs(startTime) > 0.0) {
        say(in, ST_ERROR, "setupExperiment: start time %g s; the parts of a composed network start"
            " at t = 0 (their delay lines start full of the initial messages there)", startTime);
        return fmi2Error;
    }
    in->stop_time = stopTimeDefined ? stopTime : -INFINITY;
    in->outputs_fresh = 0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    CHECK(c);
    Instance *in = INSTANCE(c);
    if (in->phase != PHASE_INSTANTIATED) {
        say(in, ST_ERROR, "enterInitializationMode: only right after instantiation or reset");
        return fmi2Error;
    }
    in->phase = PHASE_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    CHECK(c);
    Instance *in = INSTANCE(c);
    if (in->phase != PHASE_INIT) {
        say(in, ST_ERROR, "exitInitializationMode: not in initialization mode");
        return fmi2Error;
    }
    in->phase = PHASE_STEP;
    in->u = unit_new(in->values, in->stop_time, in->failed);
    if (!in->u) {
        say(in, ST_ERROR, "%s", in->failed);
        return fmi2Error;
    }
    unit_outputs(in->u, in->values);
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    CHECK(c);
    INSTANCE(c)->phase = PHASE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    CHECK(c);
    Instance *in = INSTANCE(c);
    unit_free(in->u);
    in->u = NULL;
    start_values(in);
    return fmi2OK;
}

/* The index of value reference vr if it is of `type`, else -1 (logged). */
static int lookup(Instance *in, fmi2ValueReference vr, int type, const char *call)
{
    if (vr >= SSP_N_VARS || SSP_VARIABLES[vr].type != type) {
        say(in, ST_ERROR, "%s: no variable of that type has value reference %u", call, vr);
        return -1;
    }
    return (int)vr;
}

static int settable(Instance *in, int k)
{
    if (SSP_VARIABLES[k].kind == SSP_OUTPUT) {
        say(in, ST_ERROR, "%s is an output: it cannot be set", SSP_VARIABLES[k].name);
        return 0;
    }
    if (SSP_VARIABLES[k].kind == SSP_PARAMETER) {
        if (in->phase >= PHASE_STEP) {
            say(in, ST_ERROR, "%s: a fixed parameter cannot change after initialization",
                SSP_VARIABLES[k].name);
            return 0;
        }
        in->outputs_fresh = 0;
    }
    return 1;
}

static fmi2Status get_values(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, int type,
                             double *reals, fmi2Integer *ints)
{
    CHECK(c);
    Instance *in = INSTANCE(c);
    refresh_outputs(in);
    for (size_t k = 0; k < nvr; k++) {
        const int i = lookup(in, vr[k], type, type == SSP_REAL ? "getReal" : "getInteger");
        if (i < 0)
            return fmi2Error;
        if (reals)
            reals[k] = in->values[i];
        else
            ints[k] = (fmi2Integer)in->values[i];
    }
    return fmi2OK;
}

static fmi2Status set_values(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, int type,
                             const double *reals, const fmi2Integer *ints)
{
    CHECK(c);
    Instance *in = INSTANCE(c);
    for (size_t k = 0; k < nvr; k++) {
        const int i = lookup(in, vr[k], type, type == SSP_REAL ? "setReal" : "setInteger");
        if (i < 0 || !settable(in, i))
            return fmi2Error;
        in->values[i] = reals ? reals[k] : (double)ints[k];
    }
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    return get_values(c, vr, nvr, SSP_REAL, value, NULL);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    return get_values(c, vr, nvr, SSP_INTEGER, NULL, value);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    return set_values(c, vr, nvr, SSP_REAL, value, NULL);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    return set_values(c, vr, nvr, SSP_INTEGER, NULL, value);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    (void)vr;
    (void)value;
    CHECK(c);
    return nvr ? (fmi2Status)glue_unsupported(INSTANCE(c), "a Boolean variable") : fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    (void)vr;
    (void)value;
    CHECK(c);
    return nvr ? (fmi2Status)glue_unsupported(INSTANCE(c), "a Boolean variable") : fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    (void)vr;
    (void)value;
    CHECK(c);
    return nvr ? (fmi2Status)glue_unsupported(INSTANCE(c), "a String variable") : fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    (void)vr;
    (void)value;
    CHECK(c);
    return nvr ? (fmi2Status)glue_unsupported(INSTANCE(c), "a String variable") : fmi2OK;
}

/* Why a doStep from t by dt cannot run (logged), or ST_OK: one whole
   period from the FMU's time. */
static int step_refused(Instance *in, double t, double dt)
{
    if (in->failed[0]) {
        say(in, ST_ERROR, "cannot step: %s", in->failed);
        return ST_ERROR;
    }
    if (in->phase != PHASE_STEP || !in->u) {
        say(in, ST_ERROR, "doStep before exitInitializationMode");
        return ST_ERROR;
    }
    if (fabs(t - in->time) > TIME_TOLERANCE * fmax(1.0, fabs(in->time))) {
        say(in, ST_ERROR, "doStep from t = %.17g s, but the FMU is at t = %.17g s", t, in->time);
        return ST_ERROR;
    }
    if (fabs(dt - SSP_PERIOD) > TIME_TOLERANCE * SSP_PERIOD) {
        say(in, ST_ERROR, "doStep by %.17g s: the parts of a composed network step one communication"
            " period h = %g s at a time; set the master's step to h", dt, SSP_PERIOD);
        return ST_ERROR;
    }
    return ST_OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK(c);
    Instance *in = INSTANCE(c);
    const int refused = step_refused(in, currentCommunicationPoint, communicationStepSize);
    if (refused != ST_OK)
        return (fmi2Status)refused;
    const int status = unit_step(in->u, in->values, in->failed);
    if (status != ST_OK) {
        say(in, status, "%s", in->failed);
        if (status == ST_DISCARD)
            return fmi2Discard;
        return fmi2Error;
    }
    in->time = currentCommunicationPoint + communicationStepSize;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    CHECK(c);
    return (fmi2Status)glue_unsupported(INSTANCE(c), "fmi2CancelStep");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s;
    CHECK(c && value);
    *value = fmi2OK;
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    CHECK(c && value);
    if (s != fmi2LastSuccessfulTime)
        return (fmi2Status)glue_unsupported(INSTANCE(c), "fmi2GetRealStatus of that kind");
    *value = INSTANCE(c)->time;
    return fmi2OK;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    CHECK(c && value);
    if (s != fmi2Terminated)
        return (fmi2Status)glue_unsupported(INSTANCE(c), "fmi2GetBooleanStatus of that kind");
    *value = fmi2False;
    return fmi2OK;
}

#include "fmi2_unsupported.inc"
