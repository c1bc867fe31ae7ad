/* drakesync's FMU binary, the part both FMI versions share (see binary.py).
 *
 * The FMU's binary is this small wrapper around pythonfmu's library
 * (`pythonfmu-export.so`, beside it).  At the first instantiation it
 *   - loads libpython RTLD_GLOBAL where the host has no Python in its
 *     process (a C or C++ master): pythonfmu's library links no libpython;
 *   - loads pythonfmu's library and forwards every FMI function to it;
 * and on every call it watches the log: a call that logged an Error returns
 * Error (pythonfmu can only return OK or Discard from Python code); pythonfmu
 * always logs to the wrapper, which passes the master what its loggingOn
 * asks for, and warnings and errors always.  Where
 * something is missing, instantiation fails with one log line (on stderr
 * when the master gives no logger), never a crash.
 */
#include <dlfcn.h>
#include <libgen.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define ST_ERROR 3          /* fmi2Error == fmi3Error */
#define MESSAGE_MAX 1024

typedef struct Instance {
    void *inner;            /* pythonfmu's instance */
    int worst;              /* worst status logged during the current call */
    int logging_on;         /* the master's loggingOn: else only warnings and errors reach it */
    struct Instance *next;
    char name[256];
    MASTER_FIELDS           /* the master's logger and environment (per version) */
} Instance;

static Instance *instances;
static void *inner_library;

static Instance *find_instance(void *inner) {
    for (Instance *in = instances; in != NULL; in = in->next)
        if (in->inner == inner) return in;
    return NULL;
}

static void forget_instance(Instance *gone) {
    for (Instance **p = &instances; *p != NULL; p = &(*p)->next)
        if (*p == gone) { *p = gone->next; free(gone); return; }
}

static Instance *begin_call(void *inner) {
    Instance *in = find_instance(inner);
    if (in != NULL) in->worst = 0;
    return in;
}

static int end_call(Instance *in, int status) {
    return (in != NULL && in->worst >= ST_ERROR && status < ST_ERROR) ? ST_ERROR : status;
}

/* The value of `key = value` in a pyvenv.cfg, into out. */
static int read_home(const char *cfg, char *out, size_t n) {
    FILE *f = fopen(cfg, "r");
    char line[1024];
    int found = 0;
    if (f == NULL) return 0;
    while (!found && fgets(line, sizeof line, f) != NULL) {
        char *eq = strchr(line, '=');
        if (strncmp(line, "home", 4) != 0 || eq == NULL) continue;
        for (eq++; *eq == ' '; eq++) {}
        eq[strcspn(eq, "\r\n")] = '\0';
        snprintf(out, n, "%s", eq);
        found = 1;
    }
    fclose(f);
    return found;
}

/* The Python environment named for this FMU: $DRAKESYNC_FMU_PYTHON, else
 * resources/python_environment.txt; its folder (not its python). */
static int environment(const char *resources, char *out, size_t n) {
    const char *named = getenv("DRAKESYNC_FMU_PYTHON");
    char path[4096];
    if (named != NULL && named[0] != '\0') {
        snprintf(out, n, "%s", named);
    } else {
        snprintf(path, sizeof path, "%s/python_environment.txt", resources);
        FILE *f = fopen(path, "r");
        if (f == NULL) return 0;
        if (fgets(out, (int)n, f) == NULL) out[0] = '\0';
        fclose(f);
        out[strcspn(out, "\r\n")] = '\0';
    }
    size_t len = strlen(out);
    const char *tail = "/bin/python";
    char *bin = strstr(out, "/bin/");
    if (bin != NULL && strncmp(bin, tail, strlen(tail)) == 0) *bin = '\0';   /* .../bin/python3.11 */
    return len > 0;
}

/* Loads libpython RTLD_GLOBAL unless the process has Python already; 0 and
 * one line in why where it cannot. */
static int load_python(const char *resources, char *why, size_t n) {
    char env[2048], home[2048], candidate[4096];
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized") != NULL) return 1;
    int have_env = environment(resources, env, sizeof env);
    if (have_env) {
        snprintf(candidate, sizeof candidate, "%s/lib/%s", env, PYTHON_LIBRARY);
        if (dlopen(candidate, RTLD_NOW | RTLD_GLOBAL) != NULL) return 1;
        snprintf(candidate, sizeof candidate, "%s/pyvenv.cfg", env);
        if (read_home(candidate, home, sizeof home)) {
            snprintf(candidate, sizeof candidate, "%s/../lib/%s", home, PYTHON_LIBRARY);
            if (dlopen(candidate, RTLD_NOW | RTLD_GLOBAL) != NULL) return 1;
        }
    }
    if (dlopen(PYTHON_LIBRARY, RTLD_NOW | RTLD_GLOBAL) != NULL) return 1;
    snprintf(why, n, "drakesync FMU: no shared %s found (the host process has no Python);"
             " set DRAKESYNC_FMU_PYTHON to a Python %s environment with drake%s%s",
             PYTHON_LIBRARY, PYTHON_VERSION, have_env ? ", not " : "", have_env ? env : "");
    return 0;
}

/* Loads pythonfmu's library from the folder of this binary. */
static int load_inner(char *why, size_t n) {
    Dl_info info;
    char folder[4096], path[4096];
    if (inner_library != NULL) return 1;
    if (dladdr((void *)&load_inner, &info) == 0 || info.dli_fname == NULL) {
        snprintf(why, n, "drakesync FMU: cannot find its own binary");
        return 0;
    }
    snprintf(folder, sizeof folder, "%s", info.dli_fname);
    snprintf(path, sizeof path, "%s/%s", dirname(folder), INNER_LIBRARY);
    inner_library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (inner_library == NULL) {
        snprintf(why, n, "drakesync FMU: cannot load %s: %s", path, dlerror());
        return 0;
    }
    return 1;
}

/* After a failed instantiation with no instance alive: where the calling
 * thread still holds the GIL (pythonfmu3 throws its "Unable to find class"
 * out of the constructor without releasing the state it took), release it,
 * keeping the thread state: else the interpreter's own thread, which
 * finalizes Python when the library unloads at exit, waits for the GIL for
 * ever and a C master that exits hangs. */
static void release_leaked_gil(void) {
    int (*initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    int (*holds)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "PyGILState_Check");
    void *(*save)(void) = (void *(*)(void))dlsym(RTLD_DEFAULT, "PyEval_SaveThread");
    if (instances != NULL || initialized == NULL || holds == NULL || save == NULL) return;
    if (initialized() && holds()) save();
}

static void *inner_symbol(const char *name) {
    return inner_library == NULL ? NULL : dlsym(inner_library, name);
}

/* "file:///a/b" or "file:/a/b" -> "/a/b" (FMI 2's fmuResourceLocation). */
static void path_of_uri(const char *uri, char *out, size_t n) {
    const char *p = uri == NULL ? "" : uri;
    if (strncmp(p, "file://", 7) == 0) p += 7;
    else if (strncmp(p, "file:", 5) == 0) p += 5;
    snprintf(out, n, "%s", p);
    size_t len = strlen(out);
    if (len > 1 && out[len - 1] == '/') out[len - 1] = '\0';
}
