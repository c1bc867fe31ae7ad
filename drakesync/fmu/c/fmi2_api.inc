/* The FMI 2.0 co-simulation functions every drakesync C FMU shares: the
   native FMU (fmi2_glue.c over glue_common.inc) and the SSP parts
   (drakesync/fmu/ssp/c/ssp_fmi2.c over ssp_glue.inc).  Shipped in each
   FMU's sources/ beside its glue; not a translation unit of its own.

   The including unit has included its glue first, which provides
     Instance, MESSAGE_MAX, ST_OK, ST_ERROR
     GLUE_TIME(in)            the instance's last communication point, s
     glue_new, glue_free, glue_setup, glue_enter_init, glue_exit_init,
     glue_terminate, glue_reset, glue_unsupported
     glue_do_step(in, t, dt)  one doStep from t (s) by dt (s)
     glue_get_real / glue_set_real        (in, vr, double * / double)
     glue_get_integer / glue_set_integer  (in, vr, int * / int)
   each returning an ST_* status; the unit defines what differs (Boolean
   and String variables, FMU states) after this file. */

typedef struct {
    Instance *in;
    fmi2CallbackFunctions callbacks;
    char name[128];
} Fmi2;

static void log_fmi2(void *owner, int status, const char *message)
{
    const Fmi2 *c = owner;
    if (!c->callbacks.logger)
        return;
    /* The logger is printf-like: every '%' of the message doubled. */
    char escaped[2 * MESSAGE_MAX];
    size_t n = 0;
    for (const char *p = message; *p && n < sizeof escaped - 2; p++) {
        escaped[n++] = *p;
        if (*p == '%')
            escaped[n++] = '%';
    }
    escaped[n] = '\0';
    static const char *const categories[] = {"logAll", "logStatusWarning", "logStatusDiscard",
                                             "logStatusError"};
    c->callbacks.logger(c->callbacks.componentEnvironment, c->name, (fmi2Status)status,
                        categories[status], escaped);
}

#define INSTANCE(c) (((Fmi2 *)(c))->in)
#define CHECK(c) do { if (!(c)) return fmi2Error; } while (0)
/* The per-value call `glue_call` over n value references; the worst status. */
#define EACH(c, n, glue_call)                                      \
    do {                                                           \
        CHECK(c);                                                  \
        int worst = ST_OK;                                         \
        for (size_t k = 0; k < (n); k++) {                         \
            const int st = (glue_call);                            \
            worst = st > worst ? st : worst;                       \
        }                                                          \
        return (fmi2Status)worst;                                  \
    } while (0)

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
    Fmi2 *c = calloc(1, sizeof(Fmi2));
    if (!c)
        return NULL;
    if (functions)
        c->callbacks = *functions;
    snprintf(c->name, sizeof c->name, "%s", instanceName ? instanceName : "");
    if (fmuType != fmi2CoSimulation) {
        log_fmi2(c, ST_ERROR, "this FMU is for co-simulation only");
        free(c);
        return NULL;
    }
    c->in = glue_new(fmuGUID, loggingOn, log_fmi2, c);
    if (!c->in) {
        free(c);
        return NULL;
    }
    return c;
}

void fmi2FreeInstance(fmi2Component c)
{
    if (c) {
        glue_free(INSTANCE(c));
        free(c);
    }
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    (void)toleranceDefined;
    (void)tolerance;
    CHECK(c);
    return (fmi2Status)glue_setup(INSTANCE(c), startTime, stopTimeDefined, stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    CHECK(c);
    return (fmi2Status)glue_enter_init(INSTANCE(c));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    CHECK(c);
    return (fmi2Status)glue_exit_init(INSTANCE(c));
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    CHECK(c);
    return (fmi2Status)glue_terminate(INSTANCE(c));
}

fmi2Status fmi2Reset(fmi2Component c)
{
    CHECK(c);
    return (fmi2Status)glue_reset(INSTANCE(c));
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    EACH(c, nvr, glue_get_real(INSTANCE(c), vr[k], &value[k]));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    EACH(c, nvr, glue_set_real(INSTANCE(c), vr[k], value[k]));
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    EACH(c, nvr, glue_get_integer(INSTANCE(c), vr[k], &value[k]));
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    EACH(c, nvr, glue_set_integer(INSTANCE(c), vr[k], value[k]));
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK(c);
    return (fmi2Status)glue_do_step(INSTANCE(c), currentCommunicationPoint, communicationStepSize);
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
    *value = GLUE_TIME(INSTANCE(c));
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
