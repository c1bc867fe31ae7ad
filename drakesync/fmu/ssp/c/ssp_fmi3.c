/* drakesync's SSP parts: the FMI 3.0 co-simulation functions of one robot
   FMU or of the network FMU of a composed network (drakesync/fmu/ssp).

   The same shared glue as ssp_fmi2.c (ssp_glue.inc); value reference 0 is
   the independent variable `time`, the variable table starts at 1.  The
   FMI 3 functions these FMUs do not implement (model exchange, scheduled
   execution, clocks, event mode, FMU states, types other than Float64 and
   Int32) are generated at export into fmi3_unsupported.inc: each logs and
   returns fmi3Error (an instantiation function returns NULL). */

#include "fmi3Functions.h"

#define GLUE_VR_BASE 1
#include "ssp_glue.inc"

typedef struct {
    Instance *in;
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback logMessage;
} Fmi3;

static void log_fmi3(void *owner, int status, const char *message)
{
    const Fmi3 *c = owner;
    static const char *const categories[] = {"logAll", "logStatusWarning", "logStatusDiscard",
                                             "logStatusError"};
    if (c->logMessage)
        c->logMessage(c->environment, (fmi3Status)status, categories[status], message);
}

#define INSTANCE(c) (((Fmi3 *)(c))->in)
#define CHECK(c) do { if (!(c)) return fmi3Error; } while (0)
/* The per-value call `glue_call` over n value references; the worst status. */
#define EACH(c, n, glue_call)                                      \
    do {                                                           \
        CHECK(c);                                                  \
        int worst = ST_OK;                                         \
        for (size_t k = 0; k < (n); k++) {                         \
            const int st = (glue_call);                            \
            worst = st > worst ? st : worst;                       \
        }                                                          \
        return (fmi3Status)worst;                                  \
    } while (0)

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    (void)nCategories;
    (void)categories;
    CHECK(c);
    INSTANCE(c)->logging_on = loggingOn;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible,
                                         fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    (void)instanceName;
    (void)resourcePath;
    (void)visible;
    (void)eventModeUsed;
    (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    Fmi3 *c = calloc(1, sizeof(Fmi3));
    if (!c)
        return NULL;
    c->environment = instanceEnvironment;
    c->logMessage = logMessage;
    c->in = glue_new(instantiationToken, loggingOn, log_fmi3, c);
    if (!c->in) {
        free(c);
        return NULL;
    }
    return c;
}

void fmi3FreeInstance(fmi3Instance c)
{
    if (c) {
        glue_free(INSTANCE(c));
        free(c);
    }
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    (void)toleranceDefined;
    (void)tolerance;
    CHECK(c);
    const int st = glue_setup(INSTANCE(c), startTime, stopTimeDefined, stopTime);
    return (fmi3Status)(st != ST_OK ? st : glue_enter_init(INSTANCE(c)));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c)
{
    CHECK(c);
    return (fmi3Status)glue_exit_init(INSTANCE(c));
}

fmi3Status fmi3EnterStepMode(fmi3Instance c)
{
    CHECK(c);
    return INSTANCE(c)->phase == PHASE_STEP ? fmi3OK
                                            : (fmi3Status)glue_unsupported(INSTANCE(c),
                                                                           "fmi3EnterStepMode here");
}

fmi3Status fmi3Terminate(fmi3Instance c)
{
    CHECK(c);
    return (fmi3Status)glue_terminate(INSTANCE(c));
}

fmi3Status fmi3Reset(fmi3Instance c)
{
    CHECK(c);
    return (fmi3Status)glue_reset(INSTANCE(c));
}

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 values[], size_t nValues)
{
    (void)nValues;
    EACH(c, nvr, glue_get(INSTANCE(c), vr[k], SSP_REAL, &values[k]));
}

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues)
{
    (void)nValues;
    EACH(c, nvr, glue_set(INSTANCE(c), vr[k], SSP_REAL, values[k]));
}

static int get_int32(Instance *in, unsigned vr, fmi3Int32 *value)
{
    double x = 0.0;
    const int status = glue_get(in, vr, SSP_INTEGER, &x);
    *value = (fmi3Int32)x;
    return status;
}

fmi3Status fmi3GetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Int32 values[], size_t nValues)
{
    (void)nValues;
    EACH(c, nvr, get_int32(INSTANCE(c), vr[k], &values[k]));
}

fmi3Status fmi3SetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Int32 values[], size_t nValues)
{
    (void)nValues;
    EACH(c, nvr, glue_set(INSTANCE(c), vr[k], SSP_INTEGER, (double)values[k]));
}

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK(c);
    const int st = glue_do_step(INSTANCE(c), currentCommunicationPoint, communicationStepSize);
    if (eventHandlingNeeded)
        *eventHandlingNeeded = fmi3False;
    if (terminateSimulation)
        *terminateSimulation = fmi3False;
    if (earlyReturn)
        *earlyReturn = fmi3False;
    if (lastSuccessfulTime)
        *lastSuccessfulTime = INSTANCE(c)->time;
    return (fmi3Status)st;
}

#include "fmi3_unsupported.inc"
