/* drakesync's FMI 2 binary: wrapper_common.c's wrapper for pythonfmu 0.7
 * (which ships its library prebuilt, without sources). */
#include <unistd.h>

#include "fmi2Functions.h"

#define MASTER_FIELDS fmi2CallbackFunctions master; fmi2CallbackFunctions ours;
#include "wrapper_common.c"

static void report(Instance *in, int status, const char *category, const char *message) {
    if (in->worst < status) in->worst = status;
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
    char resources[4096], module[4200], why[MESSAGE_MAX] = "";
    Instance *in = calloc(1, sizeof *in);
    if (in == NULL) return NULL;
    snprintf(in->name, sizeof in->name, "%s", name == NULL ? "" : name);
    if (functions != NULL) in->master = *functions;
    in->ours = in->master;
    in->ours.logger = on_log;
    in->ours.componentEnvironment = in;
    in->ours.stepFinished = NULL;
    path_of_uri(location, resources, sizeof resources);
    snprintf(module, sizeof module, "%s/slavemodule.txt", resources);
    if (type != fmi2CoSimulation)
        snprintf(why, sizeof why, "drakesync FMU: co-simulation only (no model exchange)");
    else if (access(module, R_OK) != 0)     /* pythonfmu 0.7 segfaults without it */
        snprintf(why, sizeof why, "drakesync FMU: no resources folder at %s", resources);
    else if (load_python(resources, why, sizeof why) && load_inner(why, sizeof why)) {
        fmi2InstantiateTYPE *real = (fmi2InstantiateTYPE *)inner_symbol("fmi2Instantiate");
        fmi2FreeInstanceTYPE *release = (fmi2FreeInstanceTYPE *)inner_symbol("fmi2FreeInstance");
        in->logging_on = loggingOn;
        in->inner = real(name, type, guid, location, &in->ours, visible, fmi2True);
        flush_log(in->inner);
        if (in->inner != NULL && in->worst < ST_ERROR) {
            in->next = instances;
            instances = in;
            return in->inner;
        }
        if (in->inner != NULL) release(in->inner);
        else snprintf(why, sizeof why, "drakesync FMU: pythonfmu could not instantiate the slave");
    }
    if (why[0] != '\0') report(in, ST_ERROR, "logStatusError", why);
    free(in);
    release_leaked_gil();
    return NULL;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *in = find_instance(c);
    fmi2FreeInstanceTYPE *real = (fmi2FreeInstanceTYPE *)inner_symbol("fmi2FreeInstance");
    if (real != NULL && c != NULL) real(c);
    if (in != NULL) forget_instance(in);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    fmi2SetDebugLoggingTYPE *real = (fmi2SetDebugLoggingTYPE *)inner_symbol("fmi2SetDebugLogging");
    Instance *in = begin_call(c);
    if (real == NULL || in == NULL) return fmi2Error;
    in->logging_on = loggingOn;      /* pythonfmu keeps logging to the wrapper */
    return (fmi2Status)end_call(in, real(c, fmi2True, nCategories, categories));
}

#include "forward.c"
