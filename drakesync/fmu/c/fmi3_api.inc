/* The FMI 3.0 co-simulation functions every drakesync C FMU shares: the
   native FMU (fmi3_glue.c over glue_common.inc) and the SSP parts
   (drakesync/fmu/ssp/c/ssp_fmi3.c over ssp_glue.inc).  Shipped in each
   FMU's sources/ beside its glue; not a translation unit of its own.

   The including unit has included its glue first, which provides what
   fmi2_api.inc lists (glue_get_real is also the FMI 3 `time`, value
   reference 0) and GLUE_PHASE(in), the instance's phase (PHASE_STEP:
   stepping); the unit defines what differs after this file. */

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
    return GLUE_PHASE(INSTANCE(c)) == PHASE_STEP ? fmi3OK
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
    EACH(c, nvr, glue_get_real(INSTANCE(c), vr[k], &values[k]));
}

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues)
{
    (void)nValues;
    EACH(c, nvr, glue_set_real(INSTANCE(c), vr[k], values[k]));
}

static int get_int32(Instance *in, unsigned vr, fmi3Int32 *value)
{
    int v = 0;
    const int st = glue_get_integer(in, vr, &v);
    *value = v;
    return st;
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
    EACH(c, nvr, glue_set_integer(INSTANCE(c), vr[k], values[k]));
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
        *lastSuccessfulTime = GLUE_TIME(INSTANCE(c));
    return (fmi3Status)st;
}
