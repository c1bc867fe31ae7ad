/* drakesync's FMI 3 binary: wrapper_common.c's wrapper for pythonfmu3 0.3,
 * which also hands the master's start time over (pythonfmu3 drops it in
 * fmi3EnterInitializationMode): it is set through the independent variable
 * `time` (value reference TIME_VR) just before; the stop time, where the
 * master gives one, through the slave's hidden variable STOP_VR (which the
 * model description leaves out) before that.  `time` is also the time of
 * the state the outputs show: doStep's lastSuccessfulTime. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>             /* types only: every Python function through dlsym */

#include "fmi3Functions.h"

#define MASTER_FIELDS fmi3InstanceEnvironment environment; fmi3LogMessageCallback logger;
#include "wrapper_common.c"

static void report(Instance *in, int status, const char *category, const char *message) {
    if (in->worst < status) in->worst = status;
    if (status >= ST_ERROR) snprintf(in->last_error, sizeof in->last_error, "%s", message);
    if (!in->logging_on && status < 1) return;     /* fmiOK chatter only with loggingOn */
    if (in->logger != NULL)
        in->logger(in->environment, (fmi3Status)status, category, message);
    else if (status >= ST_ERROR)
        fprintf(stderr, "%s: %s\n", in->name, message);
}

static void on_log(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message) {
    report((Instance *)env, (int)status, category, message);
}

const char *fmi3GetVersion(void) { return fmi3Version; }

/* pythonfmu3 passes on what the slave's constructor logged only at the next
 * call: an empty fmi3GetBoolean hands it over now, so that an error logged
 * there fails the instantiation. */
static void flush_log(fmi3Instance inner) {
    fmi3GetBooleanTYPE *get = (fmi3GetBooleanTYPE *)inner_symbol("fmi3GetBoolean");
    const fmi3ValueReference none = 0;
    fmi3Boolean unused;
    if (get != NULL && inner != NULL) get(inner, &none, 0, &unused, 0);
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String name, fmi3String token, fmi3String resources, fmi3Boolean visible, fmi3Boolean loggingOn,
    fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed, const fmi3ValueReference required[],
    size_t nRequired, fmi3InstanceEnvironment environment, fmi3LogMessageCallback logMessage,
    fmi3IntermediateUpdateCallback intermediateUpdate) {
    char folder[4096], why[MESSAGE_MAX] = "";
    Instance *in = calloc(1, sizeof *in);
    (void)intermediateUpdate;     /* pythonfmu3 calls none */
    if (in == NULL) return NULL;
    snprintf(in->name, sizeof in->name, "%s", name == NULL ? "" : name);
    in->environment = environment;
    in->logger = logMessage;
    path_of_uri(resources, folder, sizeof folder);
    if (!no_resources(folder, why, sizeof why) && load_python(folder, why, sizeof why)
        && load_inner(why, sizeof why)) {
        fmi3InstantiateCoSimulationTYPE *real =
            (fmi3InstantiateCoSimulationTYPE *)inner_symbol("fmi3InstantiateCoSimulation");
        fmi3FreeInstanceTYPE *release = (fmi3FreeInstanceTYPE *)inner_symbol("fmi3FreeInstance");
        in->logging_on = loggingOn;
        in->inner = real(name, token, resources, visible, fmi3True, eventModeUsed, earlyReturnAllowed,
                         required, nRequired, in, on_log, NULL);
        flush_log(in->inner);
        if (in->inner != NULL && in->worst < ST_ERROR) {
            __atomic_add_fetch(&live_instances, 1, __ATOMIC_SEQ_CST);
            return in;
        }
        if (in->inner != NULL) release(in->inner);
        else snprintf(why, sizeof why, "drakesync FMU: pythonfmu3 could not instantiate the slave");
    }
    if (why[0] != '\0') report(in, ST_ERROR, "logStatusError", why);
    failed_loudly(in, in->logger != NULL);
    free(in);
    release_leaked_gil();
    return NULL;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String resources,
                                          fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment environment,
                                          fmi3LogMessageCallback logMessage) {
    (void)name; (void)token; (void)resources; (void)visible; (void)loggingOn;
    if (logMessage != NULL)
        logMessage(environment, fmi3Error, "logStatusError", "drakesync FMU: co-simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String name, fmi3String token, fmi3String resources, fmi3Boolean visible, fmi3Boolean loggingOn,
    fmi3InstanceEnvironment environment, fmi3LogMessageCallback logMessage,
    fmi3ClockUpdateCallback clockUpdate, fmi3LockPreemptionCallback lock,
    fmi3UnlockPreemptionCallback unlock) {
    (void)clockUpdate; (void)lock; (void)unlock;
    return fmi3InstantiateModelExchange(name, token, resources, visible, loggingOn, environment, logMessage);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined,
                                       fmi3Float64 stopTime) {
    fmi3SetFloat64TYPE *set = (fmi3SetFloat64TYPE *)inner_symbol("fmi3SetFloat64");
    fmi3EnterInitializationModeTYPE *real =
        (fmi3EnterInitializationModeTYPE *)inner_symbol("fmi3EnterInitializationMode");
    const fmi3ValueReference time_vr = TIME_VR, stop_vr = STOP_VR;
    Instance *in = begin_call(c);
    if (set == NULL || real == NULL || in == NULL) return fmi3Error;
    int status = stopTimeDefined ? set(in->inner, &stop_vr, 1, &stopTime, 1) : fmi3OK;
    if (status < ST_ERROR) {
        const int started = set(in->inner, &time_vr, 1, &startTime, 1);
        status = started > status ? started : status;
    }
    if (status < ST_ERROR) {
        int entered = real(in->inner, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime);
        status = entered > status ? entered : status;
    }
    return (fmi3Status)end_call(in, status);
}

void fmi3FreeInstance(fmi3Instance c) {
    Instance *in = c;
    fmi3FreeInstanceTYPE *real = (fmi3FreeInstanceTYPE *)inner_symbol("fmi3FreeInstance");
    fmi3FreeFMUStateTYPE *free_state = (fmi3FreeFMUStateTYPE *)inner_symbol("fmi3FreeFMUState");
    if (in == NULL) return;
    while (in->n_states > 0 && free_state != NULL) {   /* the states left to us */
        fmi3FMUState state = in->states[in->n_states - 1];
        free_state(in->inner, &state);
        in->n_states--;
    }
    if (real != NULL) real(in->inner);
    forget_instance(in);
}

fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *state) {
    fmi3GetFMUStateTYPE *real = (fmi3GetFMUStateTYPE *)inner_symbol("fmi3GetFMUState");
    Instance *in = begin_call(c);
    if (real == NULL || in == NULL || state == NULL) return fmi3Error;
    int status = end_call(in, real(in->inner, state));
    if (status < ST_ERROR) remember_state(in, *state);
    return (fmi3Status)status;
}

fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *state) {
    fmi3FreeFMUStateTYPE *real = (fmi3FreeFMUStateTYPE *)inner_symbol("fmi3FreeFMUState");
    Instance *in = begin_call(c);
    if (real == NULL || in == NULL || state == NULL) return fmi3Error;
    forget_state(in, *state);
    return (fmi3Status)end_call(in, real(in->inner, state));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte bytes[], size_t size,
                                   fmi3FMUState *state) {
    fmi3DeserializeFMUStateTYPE *real = (fmi3DeserializeFMUStateTYPE *)inner_symbol("fmi3DeserializeFMUState");
    Instance *in = begin_call(c);
    if (real == NULL || in == NULL || state == NULL) return fmi3Error;
    const char *refused = state_bytes_refused((const unsigned char *)bytes, size);
    if (refused != NULL) {
        char message[MESSAGE_MAX];
        snprintf(message, sizeof message, "deserializeFMUState: %zu bytes refused: %s", size, refused);
        report(in, ST_ERROR, "logStatusError", message);
        return fmi3Error;
    }
    int status = end_call(in, real(in->inner, bytes, size, state));
    if (status < ST_ERROR) remember_state(in, *state);
    return (fmi3Status)status;
}

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    fmi3DoStepTYPE *real = (fmi3DoStepTYPE *)inner_symbol("fmi3DoStep");
    fmi3GetFloat64TYPE *get = (fmi3GetFloat64TYPE *)inner_symbol("fmi3GetFloat64");
    const fmi3ValueReference time_vr = TIME_VR;
    Instance *in = begin_call(c);
    if (real == NULL || get == NULL || in == NULL) return fmi3Error;
    int status = real(in->inner, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint,
                      eventHandlingNeeded, terminateSimulation, earlyReturn, lastSuccessfulTime);
    if (lastSuccessfulTime != NULL) get(in->inner, &time_vr, 1, lastSuccessfulTime, 1);   /* the outputs' time */
    return (fmi3Status)end_call(in, status);
}

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    fmi3SetDebugLoggingTYPE *real = (fmi3SetDebugLoggingTYPE *)inner_symbol("fmi3SetDebugLogging");
    Instance *in = begin_call(c);
    if (real == NULL || in == NULL) return fmi3Error;
    in->logging_on = loggingOn;      /* pythonfmu3 keeps logging to the wrapper */
    return (fmi3Status)end_call(in, real(in->inner, fmi3True, nCategories, categories));
}

#include "forward.c"
