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
 * something is missing, instantiation fails with one log line (also on
 * stderr, whatever the master's logger), never a crash.
 *
 * In a host without Python the wrapper starts the interpreter itself
 * (start_python): in UTF-8 mode whatever the locale (pydrake's import
 * needs it; `python` itself does so under the C locale), with the named
 * environment's python as its program, so that it finds its standard
 * library whatever PATH says, and without signal handlers; it is never
 * finalized (pythonfmu's own thread then has nothing to wait for at exit).
 * pythonfmu's library releases its interpreter state twice at exit (a
 * static shared_ptr's destructor, then its unload hook on the destroyed
 * object): an exit handler the wrapper registers after loading it empties
 * the pointer first.  The FMU states a master leaves when it frees the
 * instance are freed with it.  A serialized state carries a magic and a
 * CRC-32 of its JSON (the slave's `_fmu_state_to_bytes`), checked before
 * pythonfmu sees the bytes.
 */
#include <dlfcn.h>
#include <libgen.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#define ST_ERROR 3          /* fmi2Error == fmi3Error */
#define MESSAGE_MAX 1024

typedef struct Instance {
    void *inner;            /* pythonfmu's instance */
    int worst;              /* worst status logged during the current call */
    int logging_on;         /* the master's loggingOn: else only warnings and errors reach it */
    void **states;          /* the FMU states of this instance not yet freed */
    size_t n_states, states_max;
    char name[256];
    char last_error[MESSAGE_MAX];   /* the last error logged (stderr too when instantiation fails) */
    MASTER_FIELDS           /* the master's logger and environment (per version) */
} Instance;

static void *inner_library;
static int live_instances;      /* instances made and not yet freed (this copy of the library) */

/* The component a master holds is the wrapper's Instance (pythonfmu's is
 * in->inner): no table to look it up in, so a master that loads the library
 * twice, or calls one instance's functions through the other copy (ecos),
 * reaches the right instance. */
static void forget_instance(Instance *gone) {
    __atomic_sub_fetch(&live_instances, 1, __ATOMIC_SEQ_CST);
    free(gone->states);
    free(gone);
}

/* An FMU state pythonfmu made for `in` (getFMUstate, deserialize). */
static void remember_state(Instance *in, void *state) {
    if (in == NULL || state == NULL) return;
    for (size_t k = 0; k < in->n_states; k++)
        if (in->states[k] == state) return;
    if (in->n_states == in->states_max) {
        size_t more = in->states_max ? 2 * in->states_max : 8;
        void **grown = realloc(in->states, more * sizeof *grown);
        if (grown == NULL) return;
        in->states = grown;
        in->states_max = more;
    }
    in->states[in->n_states++] = state;
}

static void forget_state(Instance *in, void *state) {
    for (size_t k = 0; in != NULL && k < in->n_states; k++)
        if (in->states[k] == state) { in->states[k] = in->states[--in->n_states]; return; }
}

/* The serialized state's envelope (the slave's `_fmu_state_to_bytes`):
 * STATE_MAGIC, the CRC-32 (zlib's) of the JSON that follows, little endian. */
#define STATE_MAGIC "dsDiaFMU"
#define STATE_HEAD 12

static uint32_t crc32_of(const unsigned char *p, size_t n) {
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t k = 0; k < n; k++) {
        crc ^= p[k];
        for (int b = 0; b < 8; b++) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
    }
    return ~crc;
}

/* Why `bytes` are no serialized state of this FMU (NULL: they are one). */
static const char *state_bytes_refused(const unsigned char *bytes, size_t size) {
    if (bytes == NULL || size < STATE_HEAD) return "too short";
    if (memcmp(bytes, STATE_MAGIC, 8) != 0) return "not a drakesync Diagram FMU state";
    uint32_t sum = (uint32_t)bytes[8] | (uint32_t)bytes[9] << 8 | (uint32_t)bytes[10] << 16
                   | (uint32_t)bytes[11] << 24;
    return sum == crc32_of(bytes + STATE_HEAD, size - STATE_HEAD) ? NULL : "checksum mismatch (corrupt)";
}

static Instance *begin_call(void *component) {
    Instance *in = component;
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
 * resources/python_environment.txt; its folder (not its python), and in
 * *source where it was named. */
static int environment(const char *resources, char *out, size_t n, const char **source) {
    const char *named = getenv("DRAKESYNC_FMU_PYTHON");
    char path[4096];
    if (named != NULL && named[0] != '\0') {
        snprintf(out, n, "%s", named);
        *source = "DRAKESYNC_FMU_PYTHON";
    } else {
        snprintf(path, sizeof path, "%s/python_environment.txt", resources);
        FILE *f = fopen(path, "r");
        if (f == NULL) return 0;
        if (fgets(out, (int)n, f) == NULL) out[0] = '\0';
        fclose(f);
        out[strcspn(out, "\r\n")] = '\0';
        *source = "resources/python_environment.txt";
    }
    size_t len = strlen(out);
    const char *tail = "/bin/python";
    char *bin = strstr(out, "/bin/");
    if (bin != NULL && strncmp(bin, tail, strlen(tail)) == 0) *bin = '\0';   /* .../bin/python3.11 */
    return len > 0;
}

/* The python of environment env (a venv or an installation) into out; 0
 * where env has none. */
static int environment_python(const char *env, char *out, size_t n) {
    snprintf(out, n, "%s/bin/python%s", env, PYTHON_VERSION);
    if (access(out, X_OK) == 0) return 1;
    snprintf(out, n, "%s/bin/python3", env);
    return access(out, X_OK) == 0;
}

/* Starts the interpreter of the libpython just loaded (module doc): UTF-8
 * mode, `python` the program (its standard library found from it, not
 * from PATH), no signal handlers; the GIL released.  0 and why otherwise. */
static int start_python(const char *python, char *why, size_t n) {
    void (*pre_init)(PyPreConfig *) = (void (*)(PyPreConfig *))dlsym(RTLD_DEFAULT, "PyPreConfig_InitPythonConfig");
    PyStatus (*pre_start)(const PyPreConfig *) = (PyStatus (*)(const PyPreConfig *))dlsym(RTLD_DEFAULT, "Py_PreInitialize");
    void (*init)(PyConfig *) = (void (*)(PyConfig *))dlsym(RTLD_DEFAULT, "PyConfig_InitPythonConfig");
    PyStatus (*set)(PyConfig *, wchar_t **, const char *) =
        (PyStatus (*)(PyConfig *, wchar_t **, const char *))dlsym(RTLD_DEFAULT, "PyConfig_SetBytesString");
    PyStatus (*start)(const PyConfig *) = (PyStatus (*)(const PyConfig *))dlsym(RTLD_DEFAULT, "Py_InitializeFromConfig");
    void (*clear)(PyConfig *) = (void (*)(PyConfig *))dlsym(RTLD_DEFAULT, "PyConfig_Clear");
    int (*failed)(PyStatus) = (int (*)(PyStatus))dlsym(RTLD_DEFAULT, "PyStatus_Exception");
    PyThreadState *(*save)(void) = (PyThreadState * (*)(void))dlsym(RTLD_DEFAULT, "PyEval_SaveThread");
    if (!pre_init || !pre_start || !init || !set || !start || !clear || !failed || !save) {
        snprintf(why, n, "drakesync FMU: %s is not a Python %s library", PYTHON_LIBRARY, PYTHON_VERSION);
        return 0;
    }
    PyPreConfig pre;
    pre_init(&pre);
    pre.utf8_mode = 1;
    PyStatus status = pre_start(&pre);
    PyConfig config;
    if (!failed(status)) {
        init(&config);
        config.install_signal_handlers = 0;
        config.parse_argv = 0;
        if (python != NULL) status = set(&config, &config.program_name, python);
        if (!failed(status)) status = start(&config);
        clear(&config);
    }
    if (failed(status)) {
        snprintf(why, n, "drakesync FMU: Python %s did not start: %s", PYTHON_VERSION,
                 status.err_msg ? status.err_msg : "no reason given");
        return 0;
    }
    save();
    return 1;
}

/* Loads libpython RTLD_GLOBAL and starts it unless the process has Python
 * already; 0 and one line in why where it cannot. */
static int load_python(const char *resources, char *why, size_t n) {
    char env[2048], home[2048], candidate[4096], python[4096];
    const char *source = NULL;
    int (*initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    int have_env = environment(resources, env, sizeof env, &source);
    int have_python = have_env && environment_python(env, python, sizeof python);
    if (initialized != NULL)                 /* the host's own libpython */
        return initialized() || start_python(have_python ? python : NULL, why, n);
    snprintf(candidate, sizeof candidate, "%s/pyvenv.cfg", env);
    if (have_env && !have_python && access(candidate, R_OK) != 0) {
        snprintf(why, n, "drakesync FMU: %s names %s, which is not a Python environment (no bin/python3,"
                 " no pyvenv.cfg); name a Python %s environment with drake", source, env, PYTHON_VERSION);
        return 0;
    }
    void *library = NULL;
    if (have_env) {
        snprintf(candidate, sizeof candidate, "%s/lib/%s", env, PYTHON_LIBRARY);
        library = dlopen(candidate, RTLD_NOW | RTLD_GLOBAL);
        snprintf(candidate, sizeof candidate, "%s/pyvenv.cfg", env);
        if (library == NULL && read_home(candidate, home, sizeof home)) {
            snprintf(candidate, sizeof candidate, "%s/../lib/%s", home, PYTHON_LIBRARY);
            library = dlopen(candidate, RTLD_NOW | RTLD_GLOBAL);
        }
    }
    if (library == NULL) library = dlopen(PYTHON_LIBRARY, RTLD_NOW | RTLD_GLOBAL);
    if (library == NULL) {
        snprintf(why, n, "drakesync FMU: no shared %s found (the host process has no Python);"
                 " set DRAKESYNC_FMU_PYTHON to a Python %s environment with drake%s%s",
                 PYTHON_LIBRARY, PYTHON_VERSION, have_env ? ", not " : "", have_env ? env : "");
        return 0;
    }
    initialized = (int (*)(void))dlsym(library, "Py_IsInitialized");
    if (initialized != NULL && initialized()) return 1;
    return start_python(have_python ? python : NULL, why, n);
}

/* The exit handler (module doc): pythonfmu's interpreter state released
 * once, before its library's own destructors run. */
static void release_python_state(void) {
    void (*release)(void) = (void (*)(void))(inner_library ? dlsym(inner_library, "finalizePythonInterpreter") : NULL);
    if (release != NULL) release();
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
    atexit(release_python_state);      /* after the library's own handlers: runs before them */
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
    if (__atomic_load_n(&live_instances, __ATOMIC_SEQ_CST) > 0 || initialized == NULL || holds == NULL
        || save == NULL)
        return;
    if (initialized() && holds()) save();
}

/* A failed instantiation's reason on stderr as well, where the master's
 * logger got it (ecos shows it only at -l debug). */
static void failed_loudly(const Instance *in, int has_logger) {
    if (has_logger && in->last_error[0] != '\0') fprintf(stderr, "%s: %s\n", in->name, in->last_error);
}

static void *inner_symbol(const char *name) {
    return inner_library == NULL ? NULL : dlsym(inner_library, name);
}

/* Where resources (a folder) holds no pythonfmu slave (slavemodule.txt):
 * pythonfmu 0.7 and pythonfmu3 segfault without it; 1 and why then. */
static int no_resources(const char *resources, char *why, size_t n) {
    char module[4200];
    snprintf(module, sizeof module, "%s/slavemodule.txt", resources);
    if (access(module, R_OK) == 0) return 0;
    snprintf(why, n, "drakesync FMU: no resources folder at %s", resources);
    return 1;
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
