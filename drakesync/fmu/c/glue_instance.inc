/* --- outputs -------------------------------------------------------------- */

/* Every output of sim at its time into values (the variable table's
   output order: per robot the signals of DS_OUTPUT_SIGNALS, SignalLayout's
   order as indices into ds_outputs' q, v, e2, tau; q_d; tracking and sync
   errors). */
static void read_outputs(ds_sim *sim, double *values)
{
    double q[DS_N_ROBOTS * NJ], v[DS_N_ROBOTS * NJ], e2[DS_N_ROBOTS * NJ], tau[DS_N_ROBOTS * NJ];
    double d[3 * NJ];
    ds_outputs(sim, q, v, e2, tau);
    ds_desired(sim, ds_time(sim), d);
    const double *signal[4] = {q, v, e2, tau};
    double *out = values + DS_INDEX_OUTPUTS;
    double tracking = 0.0, sync = 0.0;
    for (int i = 0; i < DS_N_ROBOTS; i++)
        for (int s = 0; s < 4; s++)
            for (int j = 0; j < NJ; j++)
                *out++ = signal[DS_OUTPUT_SIGNALS[s]][i * NJ + j];
    for (int j = 0; j < NJ; j++) {
        double low = q[j], high = q[j];
        for (int i = 0; i < DS_N_ROBOTS; i++) {
            const double x = q[i * NJ + j];
            tracking = fmax(tracking, fabs(x - d[j]));
            low = fmin(low, x);
            high = fmax(high, x);
        }
        sync = fmax(sync, high - low);
        *out++ = d[j];
    }
    *out++ = tracking;
    *out = sync;
}

/* Before a successful initialization the outputs are the initial values of
   the current parameters, or of the exported ones where those are refused. */
static void refresh_initial_outputs(Instance *in)
{
    if (in->sim || in->outputs_fresh)
        return;
    char why[MESSAGE_MAX];
    ds_sim *sim = simulation(&in->v, NULL, why);
    if (!sim) {
        glue_values start = in->v;
        for (int k = 0; k < DS_N_VARS; k++)
            if (DS_VARIABLES[k].kind == DS_PARAMETER)
                start.values[k] = DS_VARIABLES[k].start;
        snprintf(start.model, STRING_MAX, "%s", DS_START_MODEL);
        sim = simulation(&start, NULL, why);
    }
    if (sim) {
        read_outputs(sim, in->v.values);
        ds_free(sim);
    }
    in->outputs_fresh = 1;
}

/* --- life cycle ----------------------------------------------------------- */

static void start_values(glue_values *v)
{
    memset(v, 0, sizeof *v);
    for (int k = 0; k < DS_N_VARS; k++)
        v->values[k] = DS_VARIABLES[k].start;
    snprintf(v->model, STRING_MAX, "%s", DS_START_MODEL);
    v->stop_time = -INFINITY;
}

static Instance *glue_new(const char *token, int logging_on, glue_log_fn *log, void *owner)
{
    Instance *in = calloc(1, sizeof(Instance));
    if (!in)
        return NULL;
    in->log = log;
    in->owner = owner;
    in->logging_on = logging_on;
    if (token && strcmp(token, DS_TOKEN) != 0) {
        say(in, ST_ERROR, "instantiation token %.60s is not this FMU's %s", token, DS_TOKEN);
        free(in);
        return NULL;
    }
    start_values(&in->v);
    return in;
}

static void glue_free(Instance *in)
{
    if (in) {
        ds_free(in->sim);
        free(in);
    }
}

static int glue_reset(Instance *in)
{
    ds_free(in->sim);
    in->sim = NULL;
    in->n_periods = 0;
    in->outputs_fresh = 0;
    start_values(&in->v);
    return ST_OK;
}

/* The master's start time and, where stop_defined, stop time (s). */
static int glue_setup(Instance *in, double start_time, int stop_defined, double stop_time)
{
    if (in->v.phase != PHASE_INSTANTIATED && in->v.phase != PHASE_INIT) {
        say(in, ST_ERROR, "the start time can be set only before exitInitializationMode");
        return ST_ERROR;
    }
    in->v.start_time = in->v.time = start_time;
    in->v.stop_time = stop_defined ? stop_time : -INFINITY;
    in->outputs_fresh = 0;
    return ST_OK;
}

static int glue_enter_init(Instance *in)
{
    if (in->v.phase != PHASE_INSTANTIATED) {
        say(in, ST_ERROR, "enterInitializationMode: only right after instantiation or reset");
        return ST_ERROR;
    }
    in->v.phase = PHASE_INIT;
    return ST_OK;
}

static int glue_exit_init(Instance *in)
{
    if (in->v.phase != PHASE_INIT) {
        say(in, ST_ERROR, "exitInitializationMode: not in initialization mode");
        return ST_ERROR;
    }
    in->v.phase = PHASE_STEP;
    in->sim = simulation(&in->v, &in->n_periods, in->v.failed);
    if (!in->sim) {
        say(in, ST_ERROR, "%s", in->v.failed);
        return ST_ERROR;
    }
    in->v.failed[0] = '\0';
    read_outputs(in->sim, in->v.values);
    char a[40];
    say(in, ST_OK, "%s: native core ready, h = %g s, start %s s", DS_SCENARIO, DS_PERIOD,
        repr(in->v.start_time, a, sizeof a));
    return ST_OK;
}

static int glue_terminate(Instance *in)
{
    in->v.phase = PHASE_TERMINATED;
    return ST_OK;
}

/* Why a doStep from t (s) by dt (s) cannot start (logged; the status),
   or ST_OK: the phase, the time, the step size, finite inputs. */
static int step_refused(Instance *in, double t, double dt)
{
    char a[40], b[40];
    if (in->v.failed[0]) {
        say(in, ST_ERROR, "cannot step: %s", in->v.failed);
        return ST_ERROR;
    }
    if (in->v.phase != PHASE_STEP || !in->sim) {
        say(in, ST_ERROR, "doStep before exitInitializationMode");
        return ST_ERROR;
    }
    if (fabs(t - in->v.time) > TIME_TOLERANCE * fmax(1.0, fabs(in->v.time))) {
        say(in, ST_ERROR, "doStep from t = %s s, but the FMU is at t = %s s (restore a saved state"
            " to go back)", repr(t, a, sizeof a), repr(in->v.time, b, sizeof b));
        return ST_ERROR;
    }
    if (!(dt > 0.0)) {
        say(in, ST_ERROR, "doStep with communicationStepSize %s: must be > 0", repr(dt, a, sizeof a));
        return ST_ERROR;
    }
    const int external = in->v.values[DS_INDEX_EXTERNAL] != 0.0;
    const int n_inputs = DS_N_ROBOTS * NJ + (external ? 3 * NJ : 0);
    for (int k = 0; k < n_inputs; k++) {
        const int index = k < DS_N_ROBOTS * NJ ? DS_INDEX_TAU_EXT + k : DS_INDEX_LEADER + k - DS_N_ROBOTS * NJ;
        if (!isfinite(in->v.values[index])) {
            say(in, ST_DISCARD, "doStep from t = %s s: input %s is %s; set a finite %s", repr(t, a, sizeof a),
                DS_VARIABLES[index].name, repr(in->v.values[index], b, sizeof b),
                k < DS_N_ROBOTS * NJ ? "torque" : "leader value");
            return ST_DISCARD;
        }
    }
    /* A period past the arrival schedule: refused before the core moves
       (ds_step_to would stop at the schedule's end with −2), in the
       Diagram FMU's words and tolerance; a target within it is the end. */
    const double last = in->n_periods ? in->n_periods * DS_PERIOD : INFINITY;   /* s */
    if (t + dt > last + TIME_TOLERANCE * fmax(1.0, last)) {
        say(in, ST_ERROR, "doStep to t = %.6g s: the arrival schedule of the lossy/jittery links ends"
            " at t = %.6g s; give the experiment a stop time or set communication.horizon (it is"
            " drawn up to the later of the two)", t + dt, last);
        return ST_ERROR;
    }
    return ST_OK;
}

/* One doStep from t (s, the FMU's time) by dt (s); afterwards v.time is
   the time of the state the outputs show (the FMU's time, or where the
   network diverged).  A target behind the core's time (a step that ends
   within the tolerance of the current time) leaves the core where it is. */
static int glue_do_step(Instance *in, double t, double dt)
{
    const int refused = step_refused(in, t, dt);
    if (refused != ST_OK)
        return refused;
    const double last = in->n_periods ? in->n_periods * DS_PERIOD : INFINITY;   /* s */
    hold_leader(in->sim, &in->v);
    const double target = fmax(fmin(t + dt, last), ds_time(in->sim));
    const int code = ds_step_to(in->sim, target, in->v.values + DS_INDEX_TAU_EXT);
    read_outputs(in->sim, in->v.values);
    if (code < 0) {                                     /* −1 past, −2 past the schedule: checked above */
        snprintf(in->v.failed, MESSAGE_MAX, "the native core refused the step to t = %.17g s (code %d)",
                 target, code);
        say(in, ST_ERROR, "%s", in->v.failed);
        return ST_ERROR;
    }
    in->v.time = code ? ds_time(in->sim) : t + dt;
    if (code) {
        double largest = 0.0;
        for (int i = 0; i < DS_N_ROBOTS; i++)
            for (int j = 0; j < NJ; j++)
                largest = fmax(largest, fabs(in->v.values[DS_INDEX_OUTPUTS + i * 4 * NJ + j]));
        snprintf(in->v.failed, MESSAGE_MAX, "diverged at t = %.6g s: a joint angle passed %g rad"
                 " (max |q| = %.3g)", ds_time(in->sim), DS_DIVERGENCE, largest);
        say(in, ST_DISCARD, "%s", in->v.failed);
        return ST_DISCARD;
    }
    return ST_OK;
}

/* --- variables ------------------------------------------------------------ */

/* The table index of value reference vr of `type`, or -1 (logged). */
static int lookup(Instance *in, unsigned vr, int type, const char *call)
{
    const long k = (long)vr - GLUE_VR_BASE;
    if (k < 0 || k >= DS_N_VARS || DS_VARIABLES[k].type != type) {
        say(in, ST_ERROR, "%s: no variable of that type has value reference %u", call, vr);
        return -1;
    }
    return (int)k;
}

/* May variable k be set now?  Parameters are fixed after initialization,
   outputs never. */
static int settable(Instance *in, int k)
{
    if (DS_VARIABLES[k].kind == DS_OUTPUT) {
        say(in, ST_ERROR, "%s is an output: it cannot be set", DS_VARIABLES[k].name);
        return 0;
    }
    if (DS_VARIABLES[k].kind == DS_PARAMETER && in->v.phase >= PHASE_STEP) {
        say(in, ST_ERROR, "%s: a fixed parameter cannot change after initialization",
            DS_VARIABLES[k].name);
        return 0;
    }
    if (DS_VARIABLES[k].kind == DS_PARAMETER)
        in->outputs_fresh = 0;
    return 1;
}

static int glue_get_real(Instance *in, unsigned vr, double *value)
{
    if (GLUE_VR_BASE == 1 && vr == 0) {                   /* FMI 3: time */
        *value = in->v.time;
        return ST_OK;
    }
    const int k = lookup(in, vr, DS_REAL, "getReal");
    if (k < 0)
        return ST_ERROR;
    if (DS_VARIABLES[k].kind == DS_OUTPUT)
        refresh_initial_outputs(in);
    *value = in->v.values[k];
    return ST_OK;
}

static int glue_set_real(Instance *in, unsigned vr, double value)
{
    const int k = lookup(in, vr, DS_REAL, "setReal");
    if (k < 0 || !settable(in, k))
        return ST_ERROR;
    in->v.values[k] = value;
    return ST_OK;
}

static int glue_get_boolean(Instance *in, unsigned vr, int *value)
{
    const int k = lookup(in, vr, DS_BOOLEAN, "getBoolean");
    if (k < 0)
        return ST_ERROR;
    *value = in->v.values[k] != 0.0;
    return ST_OK;
}

static int glue_set_boolean(Instance *in, unsigned vr, int value)
{
    const int k = lookup(in, vr, DS_BOOLEAN, "setBoolean");
    if (k < 0 || !settable(in, k))
        return ST_ERROR;
    in->v.values[k] = value ? 1.0 : 0.0;
    return ST_OK;
}

static int glue_get_integer(Instance *in, unsigned vr, int *value)
{
    const int k = lookup(in, vr, DS_INTEGER, "getInteger");
    if (k < 0)
        return ST_ERROR;
    *value = (int)in->v.values[k];
    return ST_OK;
}

static int glue_set_integer(Instance *in, unsigned vr, int value)
{
    const int k = lookup(in, vr, DS_INTEGER, "setInteger");
    if (k < 0 || !settable(in, k))
        return ST_ERROR;
    in->v.values[k] = value;
    return ST_OK;
}

static int glue_get_string(Instance *in, unsigned vr, const char **value)
{
    const int k = lookup(in, vr, DS_STRING, "getString");
    if (k < 0)
        return ST_ERROR;
    *value = in->v.model;
    return ST_OK;
}

static int glue_set_string(Instance *in, unsigned vr, const char *value)
{
    const int k = lookup(in, vr, DS_STRING, "setString");
    if (k < 0 || !settable(in, k))
        return ST_ERROR;
    snprintf(in->v.model, STRING_MAX, "%s", value ? value : "");
    return ST_OK;
}

