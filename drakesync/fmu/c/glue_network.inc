/* --- parameters into the core's tables --------------------------------- */

/* How many instants 0, step, 2 step, ... lie in [0, duration]
   (drakesync/timegrid.py: instants, its relative slack 1e-9). */
static double instants(double duration, double step)
{
    return floor(duration / step + 1e-9) + 1;
}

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

/* The loader's complaint about the first parameter that is not finite
   (gains, weights, delays, the loss, the horizon); 1 where all are. */
static int all_finite(const glue_values *v, const network *net, char *why)
{
    const double lam = net->lam[0], loss = v->values[DS_INDEX_LOSS];
    char a[40];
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
    const double horizon = v->values[DS_INDEX_HORIZON];
    if (!(isfinite(horizon) && horizon >= 0)) {                /* as the Diagram FMU's runtime.scenario */
        snprintf(why, MESSAGE_MAX, "communication.horizon: must be a finite time >= 0 s, got %s",
                 repr(horizon, a, sizeof a));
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
    if (!all_finite(v, net, why))
        return 0;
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
   bundled one, or where the links vary (their arrival schedule is drawn
   that far) the master's stop time or communication.horizon where longer. */
static double run_duration(const glue_values *v, const network *net)
{
    const double wanted = fmax(v->stop_time, v->values[DS_INDEX_HORIZON]);
    return net->varying && wanted > DS_DURATION ? wanted : DS_DURATION;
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
    const double samples = instants(duration, DS_LOG_PERIOD);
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
    /* the run's periods (schedule.n_periods_of); none without a scheduled link */
    const double periods = net.varying && L > 0 ? instants(duration, DS_PERIOD) : 0;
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

