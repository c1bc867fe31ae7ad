/* The network of a composed network: every link's delay line, loss and
   jitter, the arrival schedule drawn from the seed with schedule.inc
   (drakesync/native/schedule.c, the draw of every engine), and the paper
   model's own-history lines (docs/specification.md: communication and
   delays; lost and late messages).

   unit_data.h gives (NW_*): the robots NW_N, the links NW_L (by receiver,
   then sender: SSP_SENDER, SSP_RECEIVER), NW_DURATION (the bundled run,
   s), and the variables' indices:
     parameters  communication.link_delays_J_I per link (s)   NW_INDEX_DELAY
                 communication.loss, .jitter (Integer), .seed (Integer)
                 network.beta_I_J, every I != J              SSP_INDEX_BETA
     inputs      per robot: robotK.q[j], robotK.e2[j]         NW_INDEX_IN
                 per robot: robotK.period (Integer)          NW_INDEX_PERIOD
                 per robot: robotK.beta_digest (Integer)     NW_INDEX_DIGEST
     outputs     held_until (Integer)                         NW_INDEX_HELD_UNTIL
                 per link j -> i: robotI.from_robotJ.q[j], .e2[j],
                 robotI.own_robotJ.q[j], .e2[j]; then per robot
                 robotI.own_oldest.e2[j]                      NW_INDEX_OUT

   The network keeps every message by send period m (m = −1: the initial
   message, from the β parameters and every q0 (ssp_weights.inc); m = 0
   the message at t = 0, computed here as each robot's core does, so that a master that starts its connections at zero changes
   nothing); a robot's message with period m ≥ 1 is stored when it comes.
   The step from t_k delivers for (t_{k+1}, t_{k+2}] (held_until = k + 2):
   link l holds send period held[k + 1][l] (k + 1 − S without a schedule),
   or the newest message stored where that one has not come yet (a link
   of 0 periods under a master that exchanges after every step: one
   period late; fmu/README.md).  Under `paper` the receiver's own message
   of the same send period goes with it, and own_oldest is its own e2 at
   the oldest send period it holds (m̄, the Λ e2 term of (29)). */

#define NW_MSG (2 * NJ)                       /* doubles of one message [q, e2] */

typedef struct {
    int steps[NW_L + 1];                      /* S of each link, periods */
    int scheduled;                            /* 1: every link follows `held` (loss or jitter) */
    int *held;                                /* (n_periods, L), or NULL */
    long n_periods;
    double *hist;                             /* (capacity, N, 2 NJ): message of send period m at m + 1 */
    long capacity;
    long newest[NW_N + 1];                    /* the newest send period stored of each robot */
    long k;                                   /* the period the next step starts */
    double loss;
    int jitter;
    unsigned long long seed;
    double beta[NW_N * NW_N];                 /* β (N, N) of the parameters */
    long digest;                              /* beta_digest of its β parameters */
} unit;

/* The arrival schedule over n periods (the draw of every engine: a longer
   one starts with a shorter one's); 0, or -1 out of memory. */
static int draw(unit *u, long n)
{
    static const int receiver[NW_L + 1] = {NW_RECEIVER_LIST}, sender[NW_L + 1] = {NW_SENDER_LIST};
    int scheduled[NW_L + 1];
    double loss[NW_L + 1], *jitter = malloc((size_t)(u->jitter + 1) * sizeof(double));
    int *held = malloc((size_t)n * (NW_L + 1) * sizeof(int));
    for (int l = 0; l < NW_L; l++) {
        scheduled[l] = 1;
        loss[l] = u->loss;
    }
    for (int d = 0; jitter && d <= u->jitter; d++)
        jitter[d] = 1.0 / (u->jitter + 1);     /* the loader's uniform jitter J */
    const dss_spec spec = {(uint64_t)u->seed, NW_L, sender, receiver, u->steps, scheduled, loss,
                           0, 0.0, 0.0, 0.0, 0.0, u->jitter + 1, jitter};
    const int ok = held && jitter && dss_draw(&spec, n, held) == 0;
    free(jitter);
    if (!ok) {
        free(held);
        return -1;
    }
    free(u->held);
    u->held = held;
    u->n_periods = n;
    return 0;
}

/* Room for send periods up to m in hist; 0, or -1 out of memory. */
static int reserve(unit *u, long m)
{
    if (m + 1 < u->capacity)
        return 0;
    long capacity = u->capacity ? u->capacity : 64;
    while (capacity <= m + 1)
        capacity *= 2;
    double *hist = realloc(u->hist, (size_t)capacity * NW_N * NW_MSG * sizeof(double));
    if (!hist)
        return -1;
    u->hist = hist;
    u->capacity = capacity;
    return 0;
}

static double *message(const unit *u, long m, int robot)
{
    return u->hist + ((m + 1) * NW_N + robot) * NW_MSG;
}

/* Reads and checks the parameters into u; 0, or -1 with why. */
static int read_parameters(unit *u, const double *values, char *why)
{
    for (int l = 0; l < NW_L; l++) {
        const double delay = values[NW_INDEX_DELAY + l], steps = round(delay / SSP_PERIOD);
        if (!(delay >= 0.0) || !isfinite(delay)
            || fabs(delay - steps * SSP_PERIOD) > 1e-9 * fmax(1.0, delay)) {
            snprintf(why, MESSAGE_MAX, "parameters refused: %s: %s: %g s is not a non-negative whole"
                     " number of communication periods h = %g s", SSP_NAME,
                     SSP_VARIABLES[NW_INDEX_DELAY + l].name, delay, SSP_PERIOD);
            return -1;
        }
        u->steps[l] = (int)steps;
    }
    u->loss = values[NW_INDEX_LOSS];
    u->jitter = (int)values[NW_INDEX_JITTER];
    u->seed = (unsigned long long)values[NW_INDEX_SEED];
    if (!(u->loss >= 0.0 && u->loss <= 1.0) || u->jitter < 0 || values[NW_INDEX_SEED] < 0) {
        snprintf(why, MESSAGE_MAX, "parameters refused: %s: communication.loss must lie in [0, 1],"
                 " communication.jitter and communication.seed must be >= 0", SSP_NAME);
        return -1;
    }
    u->scheduled = NW_L > 0 && (u->loss > 0.0 || u->jitter > 0);
    u->digest = beta_digest(values);
    return read_weights(values, SSP_INDEX_BETA, 0, SSP_N, u->beta, why);
}

/* The message of t = 0 of robot i as its core computes it: q0 and the e2
   of the initial messages, Σ β_ij (q_i − q_j)(0) in link order. */
static void first_message(unit *u, int i)
{
    const double *m0 = message(u, -1, 0);
    double *m = message(u, 0, i);
    for (int j = 0; j < NJ; j++) {
        m[j] = SSP_Q0[i * NJ + j];
        m[NJ + j] = 0.0;
    }
    for (int l = 0; l < NW_L; l++)
        if (SSP_RECEIVER[l] == i)
            for (int j = 0; j < NJ; j++)
                m[NJ + j] += u->beta[i * NW_N + SSP_SENDER[l]]
                             * (m0[i * NW_MSG + j] - m0[SSP_SENDER[l] * NW_MSG + j]);
}

static unit *unit_new(const double *values, double stop_time, char *why)
{
    unit *u = calloc(1, sizeof(unit));
    if (!u || read_parameters(u, values, why) != 0) {
        if (!u)
            snprintf(why, MESSAGE_MAX, "out of memory");
        free(u);
        return NULL;
    }
    const double duration = fmax(NW_DURATION, stop_time);
    if (reserve(u, 1) != 0 || (u->scheduled && draw(u, (long)floor(duration / SSP_PERIOD + 1e-9) + 2))) {
        snprintf(why, MESSAGE_MAX, "out of memory for the arrival schedule");
        free(u->hist);
        free(u);
        return NULL;
    }
    initial_messages(u->beta, message(u, -1, 0));
    for (int i = 0; i < NW_N; i++)
        first_message(u, i);
    return u;
}

static void unit_free(unit *u)
{
    if (u) {
        free(u->held);
        free(u->hist);
        free(u);
    }
}

/* The send period link l holds on (t_p, t_{p+1}], or the newest stored. */
static long sent(const unit *u, long p, int l)
{
    long m = u->scheduled ? u->held[p * NW_L + l] : p - u->steps[l];
    if (m < -1)
        m = -1;
    const long have = u->newest[SSP_SENDER[l]] < u->newest[SSP_RECEIVER[l]] ? u->newest[SSP_SENDER[l]]
                                                                         : u->newest[SSP_RECEIVER[l]];
    return m < have ? m : have;
}

/* The deliveries for (t_p, t_{p+1}] into values (held_until = p + 1). */
static void deliver(const unit *u, long p, double *values)
{
    double *out = values + NW_INDEX_OUT;
    long oldest[NW_N + 1];
    for (int i = 0; i < NW_N; i++)
        oldest[i] = p;
    for (int l = 0; l < NW_L; l++) {
        const long m = sent(u, p, l);
        const int i = SSP_RECEIVER[l];
        memcpy(out, message(u, m, SSP_SENDER[l]), NW_MSG * sizeof(double));
        memcpy(out + NW_MSG, message(u, m, i), NW_MSG * sizeof(double));
        out += 2 * NW_MSG;
        oldest[i] = m < oldest[i] ? m : oldest[i];
    }
    for (int i = 0; i < NW_N; i++) {
        const long m = oldest[i] < u->newest[i] ? oldest[i] : u->newest[i];
        memcpy(out + i * NJ, message(u, m, i) + NJ, NJ * sizeof(double));
    }
    values[NW_INDEX_HELD_UNTIL] = (double)(p + 1);
}

static void unit_outputs(unit *u, double *values)
{
    deliver(u, u->k, values);
}

static int unit_step(unit *u, double *values, char *why)
{
    for (int i = 0; i < NW_N; i++) {
        const long m = (long)values[NW_INDEX_PERIOD + i];
        if (m <= u->newest[i])
            continue;                             /* before any message, or already stored */
        const long digest = (long)values[NW_INDEX_DIGEST + i];
        if (digest != 0 && digest != u->digest) {
            snprintf(why, MESSAGE_MAX, "doStep from t = %.6g s: robot%d's network.beta_I_J differ from the"
                     " network's (beta_digest %ld, the network's %ld): give every part's .ssv the same"
                     " network.beta_I_J", u->k * SSP_PERIOD, i + 1, digest, u->digest);
            return ST_ERROR;
        }
        if (m != u->newest[i] + 1 || m > u->k + 1) {
            snprintf(why, MESSAGE_MAX, "doStep from t = %.6g s: robot%d's message of period %ld"
                     " follows that of period %ld: a robot FMU missed a step", u->k * SSP_PERIOD,
                     i + 1, m, u->newest[i]);
            return ST_ERROR;
        }
        if (reserve(u, m) != 0) {
            snprintf(why, MESSAGE_MAX, "out of memory for the messages");
            return ST_ERROR;
        }
        for (int j = 0; j < NJ; j++) {
            message(u, m, i)[j] = values[NW_INDEX_IN + i * NW_MSG + j];
            message(u, m, i)[NJ + j] = values[NW_INDEX_IN + i * NW_MSG + NJ + j];
        }
        u->newest[i] = m;
    }
    if (u->scheduled && u->k + 2 > u->n_periods && draw(u, 2 * u->n_periods) != 0) {
        snprintf(why, MESSAGE_MAX, "out of memory for the arrival schedule");
        return ST_ERROR;
    }
    u->k++;
    deliver(u, u->k, values);
    return ST_OK;
}
