/* drakesync's FMI 2 binary: wrapper_common.c's wrapper for pythonfmu 0.7
 * (which ships its library prebuilt, without sources).  The time of the
 * state the outputs show (fmi2LastSuccessfulTime) is the slave's hidden
 * variable TIME_VR (`variables.TIME_CHANNEL`, not in the model
 * description). */
#define PY_SSIZE_T_CLEAN
#include <Python.h>             /* types only: every Python function through dlsym */

#include "fmi2Functions.h"

#define MASTER_FIELDS fmi2CallbackFunctions master; fmi2CallbackFunctions ours;
#include "wrapper_common.c"

static void report(Instance *in, int status, const char *category, const char *message) {
    if (in->worst < status) in->worst = status;
    if (status >= ST_ERROR) snprintf(in->last_error, sizeof in->last_error, "%s", message);
    if (!in->logging_on && status < 1) return;     /* fmiOK chatter only with loggingOn */
    if (in->master.logger != NULL)
        in->master.logger(in->master.componentEnvironment, in->name, (fmi2Status)status, category,
                          message);   /* as pythonfmu does: the message is the format */
    else if (status >= ST_ERROR)
        fprintf(stderr, "%s: %s\n", in->name, message);
}

/* pythonfmu passes its messages without format arguments. */
static void on_log(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)name;
    report((Instance *)env, (int)status, category, message);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

/* pythonfmu passes on what the slave's constructor logged only at the next
 * call: an empty fmi2GetBoolean hands it over now, so that an error logged
 * there fails the instantiation. */
static void flush_log(fmi2Component inner) {
    fmi2GetBooleanTYPE *get = (fmi2GetBooleanTYPE *)inner_symbol("fmi2GetBoolean");
    const fmi2ValueReference none = 0;
    fmi2Boolean unused;
    if (get != NULL && inner != NULL) get(inner, &none, 0, &unused);
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    char resources[4096], why[MESSAGE_MAX] = "";
    Instance *in = calloc(1, sizeof *in);
    if (in == NULL) return NULL;
    snprintf(in->name, sizeof in->name, "%s", name == NULL ? "" : name);
    if (functions != NULL) in->master = *functions;
    in->ours = in->master;
    in->ours.logger = on_log;
    in->ours.componentEnvironment = in;
    in->ours.stepFinished = NULL;
    path_of_uri(location, resources, sizeof resources);
    if (type != fmi2CoSimulation)
        snprintf(why, sizeof why, "drakesync FMU: co-simulation only (no model exchange)");
    else if (!no_resources(resources, why, sizeof why) && load_python(resources, why, sizeof why)
             && load_inner(why, sizeof why)) {
        fmi2InstantiateTYPE *real = (fmi2InstantiateTYPE *)inner_symbol("fmi2Instantiate");
        fmi2FreeInstanceTYPE *release = (fmi2FreeInstanceTYPE *)inner_symbol("fmi2FreeInstance");
        in->logging_on = loggingOn;
        in->inner = real(name, type, guid, location, &in->ours, visible, fmi2True);
        flush_log(in->inner);
        if (in->inner != NULL && in->worst < ST_ERROR) {
            __atomic_add_fetch(&live_instances, 1, __ATOMIC_SEQ_CST);
            return in;
        }
        if (in->inner != NULL) release(in->inner);
        else snprintf(why, sizeof why, "drakesync FMU: pythonfmu could not instantiate the slave");
    }
    if (why[0] != '\0') report(in, ST_ERROR, "logStatusError", why);
    failed_loudly(in, in->master.logger != NULL);
    free(in);
    release_leaked_gil();
    return NULL;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *in = c;
    fmi2FreeInstanceTYPE *real = (fmi2FreeInstanceTYPE *)inner_symbol("fmi2FreeInstance");
    fmi2FreeFMUstateTYPE *free_state = (fmi2FreeFMUstateTYPE *)inner_symbol("fmi2FreeFMUstate");
    if (in == NULL) return;
    while (in->n_states > 0 && free_state != NULL) {   /* the states left to us */
        fmi2FMUstate state = in->states[in->n_states - 1];
        free_state(in->inner, &state);
        in->n_states--;
    }
    if (real != NULL) real(in->inner);
    forget_instance(in);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    fmi2GetFMUstateTYPE *real = (fmi2GetFMUstateTYPE *)inner_symbol("fmi2GetFMUstate");
    Instance *in = begin_call(c);
    if (real == NULL || in == NULL || state == NULL) return fmi2Error;
    int status = end_call(in, real(in->inner, state));
    if (status < ST_ERROR) remember_state(in, *state);
    return (fmi2Status)status;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    fmi2FreeFMUstateTYPE *real = (fmi2FreeFMUstateTYPE *)inner_symbol("fmi2FreeFMUstate");
    Instance *in = begin_call(c);
    if (real == NULL || in == NULL || state == NULL) return fmi2Error;
    forget_state(in, *state);
    return (fmi2Status)end_call(in, real(in->inner, state));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                   fmi2FMUstate *state) {
    fmi2DeSerializeFMUstateTYPE *real = (fmi2DeSerializeFMUstateTYPE *)inner_symbol("fmi2DeSerializeFMUstate");
    Instance *in = begin_call(c);
    if (real == NULL || in == NULL || state == NULL) return fmi2Error;
    const char *refused = state_bytes_refused((const unsigned char *)bytes, size);
    if (refused != NULL) {
        char message[MESSAGE_MAX];
        snprintf(message, sizeof message, "deSerializeFMUstate: %zu bytes refused: %s", size, refused);
        report(in, ST_ERROR, "logStatusError", message);
        return fmi2Error;
    }
    int status = end_call(in, real(in->inner, bytes, size, state));
    if (status < ST_ERROR) remember_state(in, *state);
    return (fmi2Status)status;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Real *value) {
    fmi2GetRealTYPE *get = (fmi2GetRealTYPE *)inner_symbol("fmi2GetReal");
    fmi2GetRealStatusTYPE *real = (fmi2GetRealStatusTYPE *)inner_symbol("fmi2GetRealStatus");
    const fmi2ValueReference time_vr = TIME_VR;
    Instance *in = begin_call(c);
    if (get == NULL || real == NULL || in == NULL || value == NULL) return fmi2Error;
    if (kind != fmi2LastSuccessfulTime) return (fmi2Status)end_call(in, real(in->inner, kind, value));
    return (fmi2Status)end_call(in, get(in->inner, &time_vr, 1, value));
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    fmi2SetDebugLoggingTYPE *real = (fmi2SetDebugLoggingTYPE *)inner_symbol("fmi2SetDebugLogging");
    Instance *in = begin_call(c);
    if (real == NULL || in == NULL) return fmi2Error;
    in->logging_on = loggingOn;      /* pythonfmu keeps logging to the wrapper */
    return (fmi2Status)end_call(in, real(in->inner, fmi2True, nCategories, categories));
}

#include "forward.c"
