/* drakesync's self-contained (native) FMU: what FMI 2 and FMI 3 share.

   One translation unit per FMI version: fmi2_glue.c / fmi3_glue.c define
   GLUE_VR_BASE (the value reference of the variable table's first entry:
   0 in FMI 2, 1 in FMI 3 where 0 is `time`) and include this file, then
   fmi2_api.inc / fmi3_api.inc (the FMI functions the SSP parts share:
   over GLUE_TIME, GLUE_PHASE and the glue_* functions).  This file
   includes (none of them a translation unit of its own: `.inc`)
     network.inc        the native engine's C (generated arm models +
                        core.c of drakesync/native), used through its ds_*
                        functions only: ds_create, ds_init_at, ...
     schedule.inc       drakesync/native/schedule.c: dss_draw, the arrival
                        schedule of lossy/jittery links (make_schedule's
                        draw, bit for bit)
     model_data.h       this scenario's constants and variable table,
                        written at export by drakesync/fmu/native.py (DS_*)
     glue_messages.inc  log lines, numbers in the loader's words
     glue_network.inc   the parameters into the core's tables, checked
     glue_instance.inc  life cycle, doStep, the variables
     glue_state.inc     FMU states and their serialized form.
   Every name but the FMI functions is static (DS_API, the engine's
   linkage, is defined static here; network.inc opens with a static
   declaration of the arm models' dispatch arm_terms, whose definition
   without `static` then keeps internal linkage, C99 6.2.2): two of these
   FMUs share nothing in a process that loads both globally, nor in one
   link.

   The parameters are read at exit-initialization: validated with the
   scenario loader's rules and words (and its memory estimate), turned into
   the core's ds_tables (links, each link's delay in periods, gains,
   initial messages) and a ds_sim is created.  Where the loss or the
   jitter J is nonzero every link is scheduled (scenario.varying_links) and
   its arrival schedule drawn from the seed as the Diagram FMU draws it: up
   to max(the bundled duration, the master's stop time), and further on
   demand (glue_network.inc: a longer draw starts with a shorter one's);
   ds_create copies the schedule, so it is freed right after.  doStep
   advances the core to the communication point (ds_step_to stops at every
   period boundary and at that point).  An FMU state is a copy of the
   core's state array plus this instance's values; its serialized form
   carries a magic, the FMU's token hash, sizes and an FNV-1a checksum.  No
   globals: every instance owns its memory. */

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#if defined(__GNUC__)
#define DS_API static __attribute__((unused))  /* the engine's interface, private to this unit */
#else
#define DS_API static
#endif

#include "network.inc"
#include "schedule.inc"
#include "model_data.h"

enum { ST_OK = 0, ST_WARNING = 1, ST_DISCARD = 2, ST_ERROR = 3 };
enum { PHASE_INSTANTIATED, PHASE_INIT, PHASE_STEP, PHASE_TERMINATED };

#define MESSAGE_MAX 1024
#define STRING_MAX 64
/* A communication point within this of the FMU's time is the FMU's time
   (relative to max(1, |t|)), as the Diagram FMU's runtime. */
#define TIME_TOLERANCE 1e-9
#define DEFAULT_MEMORY_LIMIT (4.0 * 1073741824.0)

/* The version glue's logger: (owner, status, message). */
typedef void glue_log_fn(void *owner, int status, const char *message);

typedef struct {
    int phase;
    double start_time;
    double stop_time;                 /* the master's stop time, s (-INFINITY: none given) */
    double time;                      /* the last communication point, s */
    double values[DS_N_VARS];         /* reals, integers and booleans (0/1) by table index */
    char model[STRING_MAX];           /* the string parameter communication.model */
    char failed[MESSAGE_MAX];         /* why stepping is refused ("" where it is not) */
} glue_values;

typedef struct {
    glue_values v;
    ds_sim *sim;                      /* NULL before a successful exit-initialization */
    long n_periods;                   /* rows of sim's arrival schedule (0: none) */
    int logging_on;
    glue_log_fn *log;
    void *owner;
    int outputs_fresh;                /* v.values' outputs match the parameters (before init) */
} Instance;

/* What fmi2_api.inc / fmi3_api.inc read of an instance. */
#define GLUE_TIME(in) ((in)->v.time)
#define GLUE_PHASE(in) ((in)->v.phase)

typedef struct {
    glue_values v;
    long state_len;                   /* 0: no simulation */
    double *state;
} Snapshot;


#include "glue_messages.inc"
#include "glue_network.inc"
#include "glue_instance.inc"
#include "glue_state.inc"
