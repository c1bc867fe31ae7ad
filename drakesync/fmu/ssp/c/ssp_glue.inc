/* drakesync's SSP parts: what the FMI 2 and FMI 3 glue share (ssp_fmi2.c,
   ssp_fmi3.c: each is one translation unit that defines GLUE_VR_BASE, the
   value reference of the variable table's first entry, 0 in FMI 2 and 1
   in FMI 3 where 0 is `time`, and includes this file, then
   drakesync/fmu/c's fmi2_api.inc / fmi3_api.inc: the FMI functions the
   native FMU shares, over GLUE_TIME, GLUE_PHASE and the glue_* functions).

   unit_data.h (written at export) defines the unit's variable table
   (SSP_VARIABLES: name, kind, type, start, in value reference order) and
   its constants, and SSP_UNIT (SSP_UNIT_ROBOT, _NETWORK, _TORQUES);
   ssp_weights.inc reads the graph's weights for a robot and the network;
   the unit's text (ssp_robot.inc, ssp_network.inc or ssp_torques.inc)
   defines

     unit *unit_new(const double *values, double stop_time, char *why)
     void  unit_free(unit *u)
     int   unit_step(unit *u, double *values, char *why)   one period
     void  unit_outputs(unit *u, double *values)           at its time

   Both step exactly one communication period h from a point of the grid
   t_k = k h: the robot holds the messages the network delivered for
   (t_k, t_{k+1}], the network stores the messages the robots sent and
   delivers those of the next period (docs/specification.md, fmu/README.md
   "Co-simulation robot by robot").  Every name but the FMI functions is
   static. */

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
#define SSP_UNIT_NETWORK 0             /* parts.Unit */
#define SSP_UNIT_ROBOT 1
#define SSP_UNIT_TORQUES 2
enum { SSP_REAL, SSP_INTEGER };
typedef struct { const char *name; int kind, type; double start; } ssp_variable;

#define MESSAGE_MAX 1024
#define TIME_TOLERANCE 1e-9          /* relative to max(1, |t|), as the native FMU */

#include "unit_data.h"

#if SSP_UNIT == SSP_UNIT_ROBOT
#include "ssp_weights.inc"
static int arm_terms(int n, const int *model, const double *q, const double *v, const double *a,
                     const double *s, double *tau, double *r, double *M1, double *K, int *K_models);
#define DS_HELD_FROM_OUTSIDE
#include "network.inc"
#include "ssp_robot.inc"
#elif SSP_UNIT == SSP_UNIT_NETWORK
#include "ssp_weights.inc"
#include "schedule.inc"
#include "ssp_network.inc"
#else
#include "ssp_torques.inc"
#endif

enum { PHASE_INSTANTIATED, PHASE_INIT, PHASE_STEP, PHASE_TERMINATED };

/* The version glue's logger: (owner, status, message). */
typedef void glue_log_fn(void *owner, int status, const char *message);

typedef struct {
    glue_log_fn *log;
    void *owner;                     /* the version glue's instance, passed to log */
    int logging_on;
    int phase;
    double time;                     /* the last communication point, s */
    double stop_time;                /* s; -INFINITY: none given */
    double values[SSP_N_VARS];       /* by value reference (integers as doubles) */
    int outputs_fresh;               /* values' outputs are those of the parameters */
    unit *u;
    char failed[MESSAGE_MAX];        /* why the instance cannot step (empty: it can) */
} Instance;

/* What fmi2_api.inc / fmi3_api.inc read of an instance. */
#define GLUE_TIME(in) ((in)->time)
#define GLUE_PHASE(in) ((in)->phase)

static void say(Instance *in, int status, const char *format, ...)
{
    if (!in->log || (status == ST_OK && !in->logging_on))
        return;
    char message[MESSAGE_MAX];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    in->log(in->owner, status, message);
}

static int glue_unsupported(Instance *in, const char *what)
{
    if (in)
        say(in, ST_ERROR, "%s is not supported by this FMU", what);
    return ST_ERROR;
}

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

/* --- life cycle ------------------------------------------------------------ */

static Instance *glue_new(const char *token, int logging_on, glue_log_fn *log, void *owner)
{
    Instance *in = calloc(1, sizeof(Instance));
    if (!in)
        return NULL;
    in->log = log;
    in->owner = owner;
    in->logging_on = logging_on;
    if (token && strcmp(token, SSP_TOKEN) != 0) {
        say(in, ST_ERROR, "the instantiation token %.60s is not this FMU's %s", token, SSP_TOKEN);
        free(in);
        return NULL;
    }
    start_values(in);
    return in;
}

static void glue_free(Instance *in)
{
    if (in) {
        unit_free(in->u);
        free(in);
    }
}

/* The master's start time and (stop_defined) stop time, s. */
static int glue_setup(Instance *in, double start_time, int stop_defined, double stop_time)
{
    if (in->phase != PHASE_INSTANTIATED) {
        say(in, ST_ERROR, "the experiment can be set up only right after instantiation or reset");
        return ST_ERROR;
    }
    if (fabs(start_time) > 0.0) {
        say(in, ST_ERROR, "start time %g s: the parts of a composed network start at t = 0 (their"
            " delay lines start full of the initial messages there)", start_time);
        return ST_ERROR;
    }
    in->stop_time = stop_defined ? stop_time : -INFINITY;
    in->outputs_fresh = 0;
    return ST_OK;
}

static int glue_enter_init(Instance *in)
{
    if (in->phase != PHASE_INSTANTIATED) {
        say(in, ST_ERROR, "enterInitializationMode: only right after instantiation or reset");
        return ST_ERROR;
    }
    in->phase = PHASE_INIT;
    return ST_OK;
}

static int glue_exit_init(Instance *in)
{
    if (in->phase != PHASE_INIT) {
        say(in, ST_ERROR, "exitInitializationMode: not in initialization mode");
        return ST_ERROR;
    }
    in->phase = PHASE_STEP;
    in->u = unit_new(in->values, in->stop_time, in->failed);
    if (!in->u) {
        say(in, ST_ERROR, "%s", in->failed);
        return ST_ERROR;
    }
    unit_outputs(in->u, in->values);
    return ST_OK;
}

static int glue_terminate(Instance *in)
{
    in->phase = PHASE_TERMINATED;
    return ST_OK;
}

static int glue_reset(Instance *in)
{
    unit_free(in->u);
    in->u = NULL;
    start_values(in);
    return ST_OK;
}

/* --- variables ---------------------------------------------------------------- */

/* The table index of value reference vr if it is of `type`, else -1 (logged). */
static int lookup(Instance *in, unsigned vr, int type, const char *call)
{
    const long k = (long)vr - GLUE_VR_BASE;
    if (k < 0 || k >= SSP_N_VARS || SSP_VARIABLES[k].type != type) {
        say(in, ST_ERROR, "%s: no variable of that type has value reference %u", call, vr);
        return -1;
    }
    return (int)k;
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

/* Variable vr of `type` (SSP_REAL, SSP_INTEGER) into *value. */
static int glue_get(Instance *in, unsigned vr, int type, double *value)
{
    if (GLUE_VR_BASE == 1 && vr == 0 && type == SSP_REAL) {     /* FMI 3: time */
        *value = in->time;
        return ST_OK;
    }
    const int k = lookup(in, vr, type, type == SSP_REAL ? "getReal" : "getInteger");
    if (k < 0)
        return ST_ERROR;
    refresh_outputs(in);
    *value = in->values[k];
    return ST_OK;
}

static int glue_set(Instance *in, unsigned vr, int type, double value)
{
    const int k = lookup(in, vr, type, type == SSP_REAL ? "setReal" : "setInteger");
    if (k < 0 || !settable(in, k))
        return ST_ERROR;
    in->values[k] = value;
    return ST_OK;
}

/* The typed accessors fmi2_api.inc / fmi3_api.inc call (integers are
   held as doubles). */
static int glue_get_real(Instance *in, unsigned vr, double *value)
{
    return glue_get(in, vr, SSP_REAL, value);
}

static int glue_set_real(Instance *in, unsigned vr, double value)
{
    return glue_set(in, vr, SSP_REAL, value);
}

static int glue_get_integer(Instance *in, unsigned vr, int *value)
{
    double x = 0.0;
    const int status = glue_get(in, vr, SSP_INTEGER, &x);
    *value = (int)x;
    return status;
}

static int glue_set_integer(Instance *in, unsigned vr, int value)
{
    return glue_set(in, vr, SSP_INTEGER, (double)value);
}

/* --- stepping ----------------------------------------------------------------- */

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

static int glue_do_step(Instance *in, double t, double dt)
{
    const int refused = step_refused(in, t, dt);
    if (refused != ST_OK)
        return refused;
    const int status = unit_step(in->u, in->values, in->failed);
    if (status != ST_OK) {
        say(in, status, "%s", in->failed);
        return status;
    }
    in->time = t + dt;
    return ST_OK;
}
