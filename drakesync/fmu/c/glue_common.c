/* drakesync's self-contained (native) FMU: what FMI 2 and FMI 3 share.

   One translation unit per FMI version: fmi2_glue.c / fmi3_glue.c define
   GLUE_VR_BASE (the value reference of the variable table's first entry:
   0 in FMI 2, 1 in FMI 3 where 0 is `time`) and include this file, which
   includes
     network.c     the native engine's C (generated arm models + core.c of
                   drakesync/native, unchanged), used through its ds_*
                   functions only: ds_create, ds_init_at, ds_hold_leader, ...
     schedule.c    drakesync/native/schedule.c, unchanged: dss_draw, the
                   arrival schedule of lossy/jittery links (make_schedule's
                   draw, bit for bit)
     model_data.h  this scenario's constants and variable table, written at
                   export by drakesync/fmu/native.py (DS_* names).

   The parameters are read at exit-initialization: validated with the
   scenario loader's rules and words (and its memory estimate), turned into
   the core's ds_tables (links, each link's delay in periods, gains,
   initial messages) and a ds_sim is created.  Where the loss or the
   jitter J is nonzero every link is scheduled (scenario.varying_links) and
   its arrival schedule drawn from the seed as the Diagram FMU draws it: up
   to max(the bundled duration, the master's stop time), a doStep past it
   refused with the Diagram FMU's words; ds_create copies the schedule, so
   it is freed right after.  doStep advances the core to the communication
   point (ds_step_to stops at every period boundary and at that point).  An
   FMU state is a copy of the core's state array plus this instance's
   values; its serialized form carries a magic, the FMU's token hash, sizes
   and an FNV-1a checksum.  No globals: every instance owns its memory. */

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "network.c"
#include "schedule.c"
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

typedef struct {
    glue_values v;
    long state_len;                   /* 0: no simulation */
    double *state;
} Snapshot;

/* --- messages ------------------------------------------------------------ */

static void say(Instance *in, int status, const char *format, ...)
    __attribute__((format(printf, 3, 4)));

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

/* Python's repr of a float (the scenario loader's messages show values so):
   the shortest digits that read back, fixed notation for exponents in
   [-4, 16) with at least one decimal, else d.ddde±XX. */
static const char *repr(double x, char *buf, size_t size)
{
    if (isnan(x))
        return "nan";
    if (isinf(x))
        return x > 0 ? "inf" : "-inf";
    char digits[40];
    int precision = 1;
    for (; precision < 17; precision++) {
        snprintf(digits, sizeof digits, "%.*e", precision - 1, x);
        if (strtod(digits, NULL) == x)
            break;
    }
    snprintf(digits, sizeof digits, "%.*e", precision - 1, x);
    const int exponent = atoi(strchr(digits, 'e') + 1);
    if (exponent < -4 || exponent >= 16) {
        char *e = strchr(digits, 'e');
        const int sign = exponent < 0;
        snprintf(buf, size, "%.*se%c%02d", (int)(e - digits) & 31, digits, sign ? '-' : '+',
                 (sign ? -exponent : exponent) % 1000);
    } else {
        int decimals = precision - 1 - exponent;
        snprintf(buf, size, "%.*f", decimals > 0 ? decimals : 1, x);
    }
    return buf;
}

/* limits.format_size: "1.5 GiB", "320 MiB", "12 KiB", "800 B". */
static const char *format_size(double bytes, char *buf, size_t size)
{
    static const char *const units[] = {"TiB", "GiB", "MiB", "KiB"};
    for (int k = 0; k < 4; k++) {
        const double unit = ldexp(1.0, 10 * (4 - k));
        if (bytes >= unit) {
            snprintf(buf, size, "%.3g %s", bytes / unit, units[k]);
            return buf;
        }
    }
    snprintf(buf, size, "%.0f B", bytes);
    return buf;
}

/* limits.parse_size of $DRAKESYNC_MEMORY_LIMIT; -1 where it does not parse. */
static double parse_size(const char *text)
{
    static const struct { const char *name; double bytes; } units[] = {
        {"", 1}, {"b", 1}, {"kb", 1e3}, {"mb", 1e6}, {"gb", 1e9}, {"tb", 1e12},
        {"kib", 1024.0}, {"mib", 1048576.0}, {"gib", 1073741824.0}, {"tib", 1099511627776.0}};
    char *end;
    errno = 0;
    const double number = strtod(text, &end);
    if (end == text || errno || number < 0 || !isfinite(number))
        return -1;
    while (isspace((unsigned char)*end))
        end++;
    char unit[8] = {0};
    size_t k = 0;
    for (; isalpha((unsigned char)end[k]) && k < sizeof unit - 1; k++)
        unit[k] = (char)tolower((unsigned char)end[k]);
    for (const char *rest = end + k; *rest; rest++)
        if (!isspace((unsigned char)*rest))
            return -1;
    for (size_t u = 0; u < sizeof units / sizeof units[0]; u++)
        if (strcmp(unit, units[u].name) == 0)
            return floor(number * units[u].bytes);
    return -1;
}

/* --- parameters into the core's tables --------------------------------- */

/* The network a parameter set describes (ds_tables points into it). */
typedef struct {
    double K[DS_N_ROBOTS * DS_N_ROBOTS], beta[DS_N_ROBOTS * DS_N_ROBOTS];
    double kp[DS_N_ROBOTS * NJ], kd[DS_N_ROBOTS * NJ], lam[DS_N_ROBOTS * NJ];
    double m0[DS_N_ROBOTS * 2 * NJ];
    double delay[DS_N_ROBOTS * DS_N_ROBOTS];   /* s, of link j -> i at i * N + j */
    int ptr[DS_N_ROBOTS + 1], own_max[DS_N_ROBOTS];
    int sender[DS_MAX_LINKS], steps[DS_MAX_LINKS];
    double link_beta[DS_MAX_LINKS], link_weight[DS_MAX_LINKS];
    int n_links, delay_steps, local;  /* delay_steps: the longest link's */
    int varying;                      /* 1: every link follows an arrival schedule (loss or
                                         jitter J nonzero: scenario.varying_links) */
} network;

/* The scenario loader's first complaint about a non-finite value among
   the N×cols matrix m (`path[i][j]: must be finite, got nan`). */
static int finite_matrix(const char *path, const double *m, int rows, int cols, char *why)
{
    char number[40];
    for (int r = 0; r < rows; r++)
        for (int c = 0; c < cols; c++)
            if (!isfinite(m[r * cols + c])) {
                snprintf(why, MESSAGE_MAX, "%s[%d][%d]: must be finite, got %s", path, r, c,
                         repr(m[r * cols + c], number, sizeof number));
                return 0;
            }
    return 1;
}

static int positive(const char *path, const char *symbol, const double *m, int count, char *why)
{
    for (int k = 0; k < count; k++)
        if (m[k] <= 0) {
            snprintf(why, MESSAGE_MAX, "%s: %s must be positive", path, symbol);
            return 0;
        }
    return 1;
}

static int non_negative(const char *path, const double *m, char *why)
{
    for (int k = 0; k < DS_N_ROBOTS * DS_N_ROBOTS; k++)
        if (m[k] < 0) {
            snprintf(why, MESSAGE_MAX, "%s: weights must be non-negative", path);
            return 0;
        }
    return 1;
}

/* Gains, weights, delays and the delay model from the values (no checks). */
static void read_values(const glue_values *v, network *net)
{
    for (int k = 0; k < DS_N_ROBOTS * NJ; k++) {
        net->kp[k] = v->values[DS_KP_INDEX[k]];
        net->kd[k] = v->values[DS_KD_INDEX[k]];
        net->lam[k] = v->values[DS_INDEX_LAMBDA];
    }
    for (int k = 0; k < DS_N_ROBOTS * DS_N_ROBOTS; k++) {
        net->K[k] = DS_WEIGHT_INDEX[k] < 0 ? 0.0 : v->values[DS_WEIGHT_INDEX[k]];
        net->beta[k] = DS_BETA_INDEX[k] < 0 ? net->K[k] : v->values[DS_BETA_INDEX[k]];
        net->delay[k] = DS_DELAY_INDEX[k] < 0 ? DS_DELAY_FILE[k] : v->values[DS_DELAY_INDEX[k]];
    }
    net->local = strcmp(v->model, "local") == 0;
    net->varying = v->values[DS_INDEX_LOSS] != 0.0 || v->values[DS_INDEX_JITTER] != 0.0;
}

/* Where a directed graph (an asymmetric K or β) has no spanning tree: the
   loader's words, naming the groups of robots that listen to no robot
   outside themselves (`scenario._root_groups`); 1 where it has one. */
static int spanning_tree(const network *net, char *why)
{
    enum { N = DS_N_ROBOTS };
    static const char *const path = DS_HAS_BETA ? "network.weights, network.beta" : "network.weights";
    int symmetric = 1;
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++)
            symmetric &= net->K[i * N + j] == net->K[j * N + i] && net->beta[i * N + j] == net->beta[j * N + i];
    if (symmetric)
        return 1;
    unsigned char reach[N * N];                     /* reach[i][j]: i hears j, through others too */
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++)
            reach[i * N + j] = i == j || net->K[i * N + j] + net->beta[i * N + j] > 0;
    for (int k = 0; k < N; k++)
        for (int i = 0; i < N; i++)
            if (reach[i * N + k])
                for (int j = 0; j < N; j++)
                    reach[i * N + j] |= reach[k * N + j];
    char groups[MESSAGE_MAX] = "";
    int roots = 0;
    for (int g = 0; g < N; g++) {                   /* g: the smallest robot of its group */
        int smallest = 1, root = 1;
        for (int j = 0; j < g; j++)
            smallest &= !(reach[g * N + j] && reach[j * N + g]);
        for (int i = 0; smallest && i < N; i++)
            if (reach[g * N + i] && reach[i * N + g])
                for (int j = 0; j < N; j++)
                    root &= !(reach[i * N + j] && !(reach[j * N + g] && reach[g * N + j]));
        if (!smallest || !root)
            continue;
        size_t used = strlen(groups);
        snprintf(groups + used, sizeof groups - used, "%s{", roots++ ? "; " : "");
        for (int i = 0, first = 1; i < N; i++)
            if (reach[g * N + i] && reach[i * N + g]) {
                used = strlen(groups);
                snprintf(groups + used, sizeof groups - used, "%srobot%d", first ? "" : ", ", i + 1);
                first = 0;
            }
        used = strlen(groups);
        snprintf(groups + used, sizeof groups - used, "}");
    }
    if (roots > 1) {
        snprintf(why, MESSAGE_MAX, "%s: the directed graph has no spanning tree (no robot's messages"
                 " reach every robot): the groups %.700s listen to no robot outside themselves, so"
                 " they cannot synchronise", path, groups);
        return 0;
    }
    return 1;
}

/* The delay parameter k (s): non-negative, a whole number of periods. */
static int check_delay(int k, double delay, int whole, char *why)
{
    char a[40], b[40];
    if (!whole && delay < 0) {
        snprintf(why, MESSAGE_MAX, "%s: must be non-negative, got %s", DS_VARIABLES[k].name,
                 repr(delay, a, sizeof a));
        return 0;
    }
    const double steps = nearbyint(delay / DS_PERIOD);   /* numpy's round: half to even */
    if (whole && !(fabs(steps * DS_PERIOD - delay) <= 1e-9 * fmax(1.0, fabs(delay)))) {
        snprintf(why, MESSAGE_MAX, "%s: %s s is not a whole number of communication periods"
                 " h = %s s", DS_VARIABLES[k].name, repr(delay, a, sizeof a), repr(DS_PERIOD, b, sizeof b));
        return 0;
    }
    return 1;
}

/* The scenario loader's checks of the parameter values, in its order:
   the jitter J, finite numbers, positive gains, non-negative weights, a
   directed graph's spanning tree, the delay model, the delays
   (non-negative, whole periods), the loss probability, the seed; 0 with
   the reason in why. */
static int check_values(const glue_values *v, const network *net, char *why)
{
    const double lam = net->lam[0], loss = v->values[DS_INDEX_LOSS];
    const double jitter = v->values[DS_INDEX_JITTER], seed = v->values[DS_INDEX_SEED];
    char a[40];
    if (!(jitter >= 0 && jitter <= 10000)) {               /* scenario.MAX_JITTER_PERIODS */
        snprintf(why, MESSAGE_MAX, "communication.jitter: expected a whole number of periods J"
                 " (0 ... 10000) or a list of probabilities of 0, 1, ... extra periods, got %.0f", jitter);
        return 0;
    }
    if (!finite_matrix("gains.kp", net->kp, DS_N_ROBOTS, NJ, why)
        || !finite_matrix("gains.kd", net->kd, DS_N_ROBOTS, NJ, why)
        || !finite_matrix("gains.lambda", &lam, 1, 1, why)
        || !finite_matrix("network.weights", net->K, DS_N_ROBOTS, DS_N_ROBOTS, why)
        || (DS_HAS_BETA && !finite_matrix("network.beta", net->beta, DS_N_ROBOTS, DS_N_ROBOTS, why)))
        return 0;
    for (int d = 0; d < DS_N_DELAYS; d++) {
        const int k = DS_DELAY_PARAMETERS[d];
        if (!isfinite(v->values[k])) {
            snprintf(why, MESSAGE_MAX, "%s: must be finite, got %s", DS_VARIABLES[k].name,
                     repr(v->values[k], a, sizeof a));
            return 0;
        }
    }
    if (!isfinite(loss)) {
        snprintf(why, MESSAGE_MAX, "communication.loss: must be finite, got %s", repr(loss, a, sizeof a));
        return 0;
    }
    if (!positive("gains.kp", "Kp", net->kp, DS_N_ROBOTS * NJ, why)
        || !positive("gains.kd", "Kd", net->kd, DS_N_ROBOTS * NJ, why)
        || !positive("gains.lambda", "\xce\x9b", &lam, 1, why)
        || !non_negative("network.weights", net->K, why)
        || (DS_HAS_BETA && !non_negative("network.beta", net->beta, why))
        || !spanning_tree(net, why))
        return 0;
    if (strcmp(v->model, "paper") != 0 && strcmp(v->model, "local") != 0) {
        snprintf(why, MESSAGE_MAX, "communication.model: unknown delay model '%.57s' (use one of:"
                 " paper, local)", v->model);
        return 0;
    }
    for (int whole = 0; whole < 2; whole++)               /* the negative ones first, as the loader */
        for (int d = 0; d < DS_N_DELAYS; d++)
            if (!check_delay(DS_DELAY_PARAMETERS[d], v->values[DS_DELAY_PARAMETERS[d]], whole, why))
                return 0;
    if (!(loss >= 0 && loss <= 1)) {
        snprintf(why, MESSAGE_MAX, "communication.loss: must be a probability in [0, 1], got %s",
                 repr(loss, a, sizeof a));
        return 0;
    }
    if (seed < 0) {
        snprintf(why, MESSAGE_MAX, "communication.seed: must be a whole number in [0, 2^63), got %.0f", seed);
        return 0;
    }
    return 1;
}

/* Links, delays in periods and initial messages (Network.from_scenario:
   a link j -> i where K_ij > 0 or β_ij > 0, its delay in periods). */
static void make_links(network *net)
{
    net->n_links = 0;
    net->delay_steps = 0;
    for (int i = 0; i < DS_N_ROBOTS; i++) {
        net->ptr[i] = net->n_links;
        net->own_max[i] = 0;
        for (int j = 0; j < DS_N_ROBOTS; j++) {
            const int ij = i * DS_N_ROBOTS + j;
            if (j == i || !(net->K[ij] > 0 || net->beta[ij] > 0))
                continue;
            const int steps = (int)nearbyint(fmin(net->delay[ij] / DS_PERIOD, 1e9));
            net->sender[net->n_links] = j;
            net->steps[net->n_links] = steps;
            net->link_beta[net->n_links] = net->beta[ij];
            net->link_weight[net->n_links] = net->K[ij];
            net->own_max[i] = steps > net->own_max[i] ? steps : net->own_max[i];
            net->delay_steps = steps > net->delay_steps ? steps : net->delay_steps;
            net->n_links++;
        }
        for (int k = 0; k < NJ; k++) {                       /* m_i = [q_i0, e2_i0] (5) */
            double e2 = 0.0;
            for (int j = 0; j < DS_N_ROBOTS; j++)
                e2 += net->beta[i * DS_N_ROBOTS + j] * (DS_Q0[i * NJ + k] - DS_Q0[j * NJ + k]);
            net->m0[i * 2 * NJ + k] = DS_Q0[i * NJ + k];
            net->m0[i * 2 * NJ + NJ + k] = e2;
        }
    }
    net->ptr[DS_N_ROBOTS] = net->n_links;
}

/* The run's duration (s) as the Diagram FMU builds its scenario: the
   bundled one, or the master's stop time where that is longer and the
   links vary (their arrival schedule is drawn that far). */
static double run_duration(const glue_values *v, const network *net)
{
    return net->varying && v->stop_time > DS_DURATION ? v->stop_time : DS_DURATION;
}

/* The arrival schedule of net's links (every one scheduled: net->varying)
   under the values' loss, jitter J and seed, as schedule.make_schedule
   draws it over n_periods (schedule.n_periods_of of the run's duration):
   (n_periods, L) row-major, malloc'ed, the caller frees it; NULL where it
   does not fit in memory. */
static int *draw_schedule(const glue_values *v, const network *net, double n_periods)
{
    const int L = net->n_links, J = (int)v->values[DS_INDEX_JITTER];
    int receiver[DS_MAX_LINKS], scheduled[DS_MAX_LINKS];
    double loss[DS_MAX_LINKS];
    for (int i = 0; i < DS_N_ROBOTS; i++)
        for (int l = net->ptr[i]; l < net->ptr[i + 1]; l++) {
            receiver[l] = i;
            scheduled[l] = 1;
            loss[l] = v->values[DS_INDEX_LOSS];
        }
    if (n_periods > INT_MAX)
        return NULL;
    int *held = malloc((size_t)n_periods * (size_t)L * sizeof(int));
    double *jitter = malloc((size_t)(J + 1) * sizeof(double));
    for (int d = 0; jitter && d <= J; d++)
        jitter[d] = 1.0 / (J + 1);                  /* as the loader's uniform jitter J */
    const dss_spec spec = {(uint64_t)v->values[DS_INDEX_SEED], L, net->sender, receiver, net->steps,
                           scheduled, loss, 0, 0.0, 0.0, 0.0, 0.0, J + 1, jitter};
    if (!held || !jitter || dss_draw(&spec, (long)n_periods, held) != 0) {
        free(held);
        held = NULL;
    }
    free(jitter);
    return held;
}

/* The ring depth that link l's column of held (n_periods, L) needs:
   1 + its largest age k − held[k][l] (schedule.ring_depth). */
static double column_depth(const int *held, long n_periods, int L, int l)
{
    long oldest = 0;
    for (long k = 0; k < n_periods; k++)
        oldest = k - held[k * L + l] > oldest ? k - held[k * L + l] : oldest;
    return oldest + 1.0;
}

/* limits.check_memory: the Diagram run's estimated peak over duration (s)
   against the limit.  held (n_periods, L): the arrival schedule (NULL:
   none), whose lines keep the ring their column needs. */
static int check_memory(const network *net, const int *held, long n_periods, double duration,
                        char *why)
{
    const int direct = net->delay_steps == 0 && !held;     /* Network.direct */
    double slots[DS_MAX_LINKS];                            /* messages kept by link l's line */
    double lines = 0.0;                                    /* Σ slots of every delay line */
    for (int l = 0; !direct && l < net->n_links; l++) {
        slots[l] = held ? column_depth(held, n_periods, net->n_links, l) : net->steps[l] + 1;
        lines += slots[l];
    }
    /* paper: robot i's own history (Network.own_history): one line per
       distinct delay into i (one of 0 without any); under a schedule one
       line like-aged with each link and the OLDEST line, as deep as the
       deepest of them */
    for (int i = 0; !direct && !net->local && i < DS_N_ROBOTS; i++) {
        double oldest = 0.0;
        lines += net->ptr[i + 1] > net->ptr[i] ? 0 : 1;
        for (int l = net->ptr[i]; l < net->ptr[i + 1]; l++) {
            int first = 1;
            for (int m = net->ptr[i]; m < l; m++)
                first &= net->steps[m] != net->steps[l];
            lines += held || first ? slots[l] : 0;
            oldest = fmax(oldest, slots[l]);
        }
        lines += held ? oldest : 0;
    }
    const double delay_bytes = lines * 2 * NJ * 8;
    const double samples = floor(duration / DS_LOG_PERIOD + 1e-9) + 1;
    const double log_bytes = samples * (4.0 * NJ * DS_N_ROBOTS + NJ) * 8;
    const double peak = 6 * delay_bytes + 2 * log_bytes;
    const char *text = getenv("DRAKESYNC_MEMORY_LIMIT");
    const double limit = text ? parse_size(text) : DEFAULT_MEMORY_LIMIT;
    if (limit < 0) {
        snprintf(why, MESSAGE_MAX, "DRAKESYNC_MEMORY_LIMIT=%.40s: expected bytes or a size such as"
                 " 16GiB", text);
        return 0;
    }
    if (peak > limit) {
        char p[32], d[32], l[32], m[32];
        snprintf(why, MESSAGE_MAX, "the run would need about %s of memory (delay lines %s of state,"
                 " logs %s for %.0f samples), past the limit of %s; shorten the delays or the run,"
                 " raise simulation.log_period, or set DRAKESYNC_MEMORY_LIMIT (e.g. 16GiB) to allow it",
                 format_size(peak, p, sizeof p), format_size(delay_bytes, d, sizeof d),
                 format_size(log_bytes, l, sizeof l), samples, format_size(limit, m, sizeof m));
        return 0;
    }
    return 1;
}

/* Holds the leader inputs (q_d, q̇_d, q̈_d of the values) in sim where
   external_trajectory is true: constant over the next step, as the Diagram
   FMU fixes its input ports for a doStep. */
static void hold_leader(ds_sim *sim, const glue_values *v)
{
    if (v->values[DS_INDEX_EXTERNAL] != 0.0)
        ds_hold_leader(sim, v->values + DS_INDEX_LEADER);
}

/* A simulation of the values' parameters at their start time (the leader
   held where external), *n_periods (where given) the rows of its arrival
   schedule (0: none); NULL with the reason in why (a refused value, out of
   memory). */
static ds_sim *simulation(const glue_values *v, long *n_periods, char *why)
{
    network net;
    char detail[MESSAGE_MAX];
    read_values(v, &net);
    if (!check_values(v, &net, detail)) {
        snprintf(why, MESSAGE_MAX, "parameters refused: %.60s: %.900s", DS_SCENARIO, detail);
        return NULL;
    }
    make_links(&net);
    const int L = net.n_links;
    const double duration = run_duration(v, &net);
    /* schedule.n_periods_of the run; none without a scheduled link */
    const double periods = net.varying && L > 0 ? floor(duration / DS_PERIOD + 1e-9) + 1 : 0;
    int *held = periods ? draw_schedule(v, &net, periods) : NULL;
    if (periods && !held) {
        snprintf(why, MESSAGE_MAX, "out of memory for the arrival schedule of %.0f periods of %d"
                 " links", periods, L);
        return NULL;
    }
    if (!check_memory(&net, held, (long)periods, duration, detail)) {
        free(held);
        snprintf(why, MESSAGE_MAX, "parameters refused: %.60s: %.900s", DS_SCENARIO, detail);
        return NULL;
    }
    /* ctypes' rule of engine.py: a valid pointer even for no links. */
    ds_tables tables = {
        DS_N_ROBOTS, L, net.delay_steps + 1, DS_SUBSTEPS, DS_METHOD, net.local,
        L == 0 || (net.delay_steps == 0 && !held), 1, DS_PERIOD, DS_DIVERGENCE,
        DS_MODEL, DS_SCALE, net.kp, net.kd, net.lam, net.ptr, net.sender, net.steps,
        net.link_beta, net.link_weight, net.own_max, DS_TRAJ, DS_Q0, DS_V0, net.m0,
        (int)periods, held};
    ds_sim *sim = ds_create(&tables);
    free(held);                                         /* ds_create keeps a copy */
    if (!sim) {
        snprintf(why, MESSAGE_MAX, "out of memory for the network of %d robots", DS_N_ROBOTS);
        return NULL;
    }
    ds_init_at(sim, v->start_time);
    hold_leader(sim, v);
    if (n_periods)
        *n_periods = (long)periods;
    return sim;
}

/* --- outputs -------------------------------------------------------------- */

/* Every output of sim at its time into values (the variable table's
   output order: per robot q, v, tau, e2; q_d; tracking and sync errors). */
static void read_outputs(ds_sim *sim, double *values)
{
    double q[DS_N_ROBOTS * NJ], v[DS_N_ROBOTS * NJ], e2[DS_N_ROBOTS * NJ], tau[DS_N_ROBOTS * NJ];
    double d[3 * NJ];
    ds_outputs(sim, q, v, e2, tau);
    ds_desired(sim, ds_time(sim), d);
    const double *signal[4] = {q, v, tau, e2};
    double *out = values + DS_INDEX_OUTPUTS;
    double tracking = 0.0, sync = 0.0;
    for (int i = 0; i < DS_N_ROBOTS; i++)
        for (int s = 0; s < 4; s++)
            for (int j = 0; j < NJ; j++)
                *out++ = signal[s][i * NJ + j];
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

/* One doStep from t (s, the FMU's time) by dt (s); *end receives the
   time reached. */
static int glue_do_step(Instance *in, double t, double dt, double *end)
{
    char a[40], b[40];
    *end = in->v.time;
    if (in->v.phase != PHASE_STEP || !in->sim) {
        if (in->v.failed[0])
            say(in, ST_ERROR, "cannot step: %s", in->v.failed);
        else
            say(in, ST_ERROR, "doStep before exitInitializationMode");
        return ST_ERROR;
    }
    if (in->v.failed[0]) {
        say(in, ST_ERROR, "cannot step: %s", in->v.failed);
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
    const double *tau = in->v.values + DS_INDEX_TAU_EXT;
    for (int k = 0; k < DS_N_ROBOTS * NJ; k++)
        if (!isfinite(tau[k])) {
            say(in, ST_DISCARD, "doStep from t = %s s: input %s is %s; set a finite torque",
                repr(t, a, sizeof a), DS_VARIABLES[DS_INDEX_TAU_EXT + k].name, repr(tau[k], b, sizeof b));
            return ST_DISCARD;
        }
    const int external = in->v.values[DS_INDEX_EXTERNAL] != 0.0;
    for (int k = 0; external && k < 3 * NJ; k++)
        if (!isfinite(in->v.values[DS_INDEX_LEADER + k])) {
            say(in, ST_DISCARD, "doStep from t = %s s: input %s is %s; set a finite leader value",
                repr(t, a, sizeof a), DS_VARIABLES[DS_INDEX_LEADER + k].name,
                repr(in->v.values[DS_INDEX_LEADER + k], b, sizeof b));
            return ST_DISCARD;
        }
    /* A period past the arrival schedule: refused before the core moves
       (ds_step_to would stop at the schedule's end with −2), in the
       Diagram FMU's words and tolerance; a target within it is the end. */
    const double last = in->n_periods ? in->n_periods * DS_PERIOD : INFINITY;   /* s */
    if (t + dt > last + TIME_TOLERANCE * fmax(1.0, last)) {
        say(in, ST_ERROR, "doStep to t = %.6g s: the arrival schedule of the lossy/jittery links ends"
            " at t = %.6g s; give the experiment a stop time (it is drawn up to the stop time)",
            t + dt, last);
        return ST_ERROR;
    }
    hold_leader(in->sim, &in->v);
    const int diverged = ds_step_to(in->sim, fmin(t + dt, last), tau);
    in->v.time = t + dt;
    *end = in->v.time;
    read_outputs(in->sim, in->v.values);
    if (diverged) {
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

/* --- FMU state ------------------------------------------------------------ */

static void snapshot_free(Snapshot *s)
{
    if (s) {
        free(s->state);
        free(s);
    }
}

/* A copy of the instance (into *slot, reusing it where given). */
static int glue_get_state(Instance *in, Snapshot **slot)
{
    Snapshot *s = *slot ? *slot : calloc(1, sizeof(Snapshot));
    if (!s)
        return ST_ERROR;
    const long len = in->sim ? ds_state_size(in->sim) : 0;
    if (len != s->state_len) {
        free(s->state);
        s->state = len ? malloc((size_t)len * sizeof(double)) : NULL;
        s->state_len = s->state ? len : 0;
        if (len && !s->state) {
            if (!*slot)
                free(s);
            say(in, ST_ERROR, "getFMUstate: out of memory");
            return ST_ERROR;
        }
    }
    refresh_initial_outputs(in);
    s->v = in->v;
    if (len)
        ds_get_state(in->sim, s->state);
    *slot = s;
    return ST_OK;
}

/* 1 where the parameters of a and b are the same. */
static int same_parameters(const glue_values *a, const glue_values *b)
{
    if (strcmp(a->model, b->model) != 0 || a->start_time != b->start_time
        || a->stop_time != b->stop_time)
        return 0;
    for (int k = 0; k < DS_N_VARS; k++)
        if (DS_VARIABLES[k].kind == DS_PARAMETER && a->values[k] != b->values[k])
            return 0;
    return 1;
}

static int glue_set_state(Instance *in, const Snapshot *s)
{
    if (!s) {
        say(in, ST_ERROR, "setFMUstate: no state");
        return ST_ERROR;
    }
    if (s->state_len && !(in->sim && same_parameters(&in->v, &s->v))) {
        char why[MESSAGE_MAX];
        long n_periods;
        ds_sim *sim = simulation(&s->v, &n_periods, why);
        if (!sim) {
            say(in, ST_ERROR, "setFMUstate: %s", why);
            return ST_ERROR;
        }
        ds_free(in->sim);
        in->sim = sim;
        in->n_periods = n_periods;
    }
    if (s->state_len && ds_state_size(in->sim) != s->state_len) {
        say(in, ST_ERROR, "setFMUstate: the state holds %ld numbers, this network %ld",
            s->state_len, ds_state_size(in->sim));
        return ST_ERROR;
    }
    if (s->state_len) {
        ds_set_state(in->sim, s->state);
    } else {
        ds_free(in->sim);
        in->sim = NULL;
        in->n_periods = 0;
    }
    in->v = s->v;
    in->outputs_fresh = 1;
    return ST_OK;
}

/* Serialized: magic, format, token hash, sizes, the values, the core's
   state, an FNV-1a checksum of everything before it. */
#define MAGIC "dsNatFMU"
#define FORMAT 2u                 /* 2: glue_values has the stop time */

typedef struct {
    char magic[8];
    uint32_t format, n_vars;
    uint64_t token, values_bytes;
    int64_t state_len;
} wire_header;

static uint64_t fnv1a(const unsigned char *bytes, size_t n)
{
    uint64_t h = 14695981039346656037ull;
    for (size_t k = 0; k < n; k++)
        h = (h ^ bytes[k]) * 1099511628211ull;
    return h;
}

static size_t serialized_size(const Snapshot *s)
{
    return sizeof(wire_header) + sizeof(glue_values) + (size_t)s->state_len * sizeof(double)
           + sizeof(uint64_t);
}

static int glue_serialized_size(const Snapshot *s, size_t *size)
{
    if (!s)
        return ST_ERROR;
    *size = serialized_size(s);
    return ST_OK;
}

static int glue_serialize(Instance *in, const Snapshot *s, unsigned char *out, size_t size)
{
    if (!s || size < serialized_size(s)) {
        say(in, ST_ERROR, "serializeFMUstate: the buffer is smaller than serializedFMUstateSize");
        return ST_ERROR;
    }
    wire_header h = {MAGIC, FORMAT, DS_N_VARS, fnv1a((const unsigned char *)DS_TOKEN, strlen(DS_TOKEN)),
                     sizeof(glue_values), s->state_len};
    unsigned char *p = out;
    memcpy(p, &h, sizeof h);
    p += sizeof h;
    memcpy(p, &s->v, sizeof s->v);
    p += sizeof s->v;
    if (s->state_len)
        memcpy(p, s->state, (size_t)s->state_len * sizeof(double));
    p += (size_t)s->state_len * sizeof(double);
    const uint64_t sum = fnv1a(out, (size_t)(p - out));
    memcpy(p, &sum, sizeof sum);
    return ST_OK;
}

/* A snapshot from serialized bytes; NULL (logged) for anything that is not
   a state of this FMU. */
static Snapshot *glue_deserialize(Instance *in, const unsigned char *bytes, size_t size)
{
    wire_header h;
    const char *problem = NULL;
    if (!bytes || size < sizeof h + sizeof(glue_values) + sizeof(uint64_t)) {
        problem = "too short";
    } else {
        memcpy(&h, bytes, sizeof h);
        uint64_t sum;
        memcpy(&sum, bytes + size - sizeof sum, sizeof sum);
        if (memcmp(h.magic, MAGIC, 8) != 0 || h.format != FORMAT)
            problem = "not a drakesync native FMU state";
        else if (h.n_vars != DS_N_VARS || h.values_bytes != sizeof(glue_values)
                 || h.token != fnv1a((const unsigned char *)DS_TOKEN, strlen(DS_TOKEN)))
            problem = "a state of another FMU";
        else if (h.state_len < 0 || (size_t)h.state_len != (size - sizeof h - sizeof(glue_values)
                                                             - sizeof sum) / sizeof(double)
                 || size != sizeof h + sizeof(glue_values) + (size_t)h.state_len * sizeof(double)
                            + sizeof sum)
            problem = "its length does not match its header";
        else if (sum != fnv1a(bytes, size - sizeof sum))
            problem = "checksum mismatch (corrupt)";
    }
    Snapshot *s = problem ? NULL : calloc(1, sizeof(Snapshot));
    if (s) {
        memcpy(&s->v, bytes + sizeof h, sizeof s->v);
        s->state_len = h.state_len;
        s->state = h.state_len ? malloc((size_t)h.state_len * sizeof(double)) : NULL;
        if (h.state_len && !s->state) {
            free(s);
            s = NULL;
            problem = "out of memory";
        } else if (h.state_len) {
            memcpy(s->state, bytes + sizeof h + sizeof s->v, (size_t)h.state_len * sizeof(double));
        }
        if (s && (s->v.phase < PHASE_INSTANTIATED || s->v.phase > PHASE_TERMINATED
                  || !memchr(s->v.model, 0, STRING_MAX) || !memchr(s->v.failed, 0, MESSAGE_MAX))) {
            snapshot_free(s);
            s = NULL;
            problem = "its fields are out of range";
        }
    }
    if (!s)
        say(in, ST_ERROR, "deserializeFMUstate: %zu bytes refused: %s", size,
            problem ? problem : "out of memory");
    return s;
}

/* A status function this FMU does not implement. */
static int glue_unsupported(Instance *in, const char *name)
{
    if (in)
        say(in, ST_ERROR, "%s is not supported by this FMU (co-simulation only)", name);
    return ST_ERROR;
}
