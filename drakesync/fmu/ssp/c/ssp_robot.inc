/* One robot of a composed network: its arm and controller, the native
   engine's core for one robot (core.c compiled with DS_HELD_FROM_OUTSIDE),
   the network's delivered messages in (docs/specification.md,
   fmu/README.md "Co-simulation robot by robot").

   unit_data.h gives (RB_*): the robot RB_ROBOT (0-based), NJ's arm model
   RB_MODEL and mass scale, the trajectory, q0, v0, the incoming links'
   senders (RB_SENDER, RB_LINKS of them), RB_LOCAL (the delay model) and
   the variables' indices:
     parameters  kp[j], kd[j], lambda[j]          RB_INDEX_KP, _KD, _LAM
                 network.weights_I_J, J != I      RB_INDEX_WEIGHT (its row of K)
                 network.beta_I_J, every I != J   SSP_INDEX_BETA (ssp_weights.inc)
     inputs      tau_ext[j]                       RB_INDEX_TAU_EXT
                 held_until                       RB_INDEX_HELD_UNTIL (Integer)
                 per link l: from_robotJ.q[j], .e2[j], own_robotJ.q[j], .e2[j],
                 then own_oldest.e2[j]            RB_INDEX_DELIVERY (RB_DELIVERY_LEN)
     outputs     q[j], v[j], tau[j], e2[j]        RB_INDEX_OUT
                 period                           RB_INDEX_PERIOD (Integer)
                 beta_digest                      RB_INDEX_DIGEST (Integer, ssp_weights.inc)

   The network's deliveries with held_until = K hold on (t_{K−1}, t_K]; a
   step from t_k uses those of K = k + 1: the inputs of this step where
   they are those (a master that steps the network after the robots), else
   the ones kept from the step before (one that steps the network first),
   or before any message (k = 0, a master that starts its connections at
   zero) the initial ones: every link the initial messages, which the
   robot computes at initialization from the β parameters and every q0, as
   the network does.  The outputs at t_k are the message
   m_i = [q_i(t_k), e2_i(t_k⁻)] that the network stores, with period = k. */

/* core.c compiled with DS_HELD_FROM_OUTSIDE leaves the held inputs of a
   period (S->held: e2 and coupling, held_inputs' form) to this: they hold
   from the next step on until the next call. */
static void ds_hold_inputs(ds_sim *S, const double *held)
{
    memcpy(S->held, held, 2 * NJ * sizeof(double));
}

typedef struct {
    ds_sim *sim;
    long k;                                  /* the period the next step starts */
    double kept[2][RB_DELIVERY_LEN];         /* deliveries by held_until parity */
    long tag[2];                             /* their held_until (0: none) */
    double beta[RB_LINKS + 1];               /* β_ij of each incoming link (5) */
    double weight[RB_LINKS + 1];             /* K_ij (7) */
    double initial[RB_DELIVERY_LEN];         /* the deliveries before any message */
    double m0[SSP_N * 2 * NJ];               /* every robot's initial message */
    long digest;                             /* beta_digest of its β parameters */
} unit;

/* held_inputs of core.c from one robot's deliveries: (e2, coupling) under
   `paper` (28)-(29), (Σ β q_j, Σ K e2_j) under `local`, the same sums in
   the same order as the whole network's core. */
static void held_of(const unit *u, const double *delivery, const double *lam, double *held)
{
    for (int j = 0; j < 2 * NJ; j++)
        held[j] = 0.0;
    for (int l = 0; l < RB_LINKS; l++) {
        const double *qj = delivery + l * 4 * NJ, *e2j = qj + NJ, *qi = qj + 2 * NJ, *e2i = qj + 3 * NJ;
        for (int j = 0; j < NJ; j++)
            if (RB_LOCAL) {
                held[j] += u->beta[l] * qj[j];
                held[NJ + j] += u->weight[l] * e2j[j];
            } else {
                held[j] += u->beta[l] * (qi[j] - qj[j]);                          /* (28) */
                held[NJ + j] += u->weight[l] * (e2i[j] - e2j[j]);                 /* (29) */
            }
    }
    if (!RB_LOCAL)
        for (int j = 0; j < NJ; j++)
            held[NJ + j] += lam[j] * delivery[RB_LINKS * 4 * NJ + j];           /* Λ e2_i(t − τ̄_i) */
}

/* The weights of the parameters into u: its links' β and K, every
   robot's initial message and the deliveries before any message; 0, or
   -1 and why (read_weights). */
static int read_graph(unit *u, const double *values, char *why)
{
    double K[SSP_N * SSP_N] = {0}, beta[SSP_N * SSP_N] = {0};
    if (read_weights(values, RB_INDEX_WEIGHT, RB_ROBOT, RB_ROBOT + 1, K, why) != 0
        || read_weights(values, SSP_INDEX_BETA, 0, SSP_N, beta, why) != 0)
        return -1;
    initial_messages(beta, u->m0);
    const double *own = u->m0 + RB_ROBOT * 2 * NJ;
    for (int l = 0; l < RB_LINKS; l++) {
        u->beta[l] = beta[RB_ROBOT * SSP_N + RB_SENDER[l]];
        u->weight[l] = K[RB_ROBOT * SSP_N + RB_SENDER[l]];
        memcpy(u->initial + l * 4 * NJ, u->m0 + RB_SENDER[l] * 2 * NJ, 2 * NJ * sizeof(double));
        memcpy(u->initial + l * 4 * NJ + 2 * NJ, own, 2 * NJ * sizeof(double));
    }
    memcpy(u->initial + RB_LINKS * 4 * NJ, own + NJ, NJ * sizeof(double));
    u->digest = beta_digest(values);
    return 0;
}

static unit *unit_new(const double *values, double stop_time, char *why)
{
    (void)stop_time;
    for (int j = 0; j < 3 * NJ; j++)
        if (!(values[RB_INDEX_KP + j] > 0.0) || !isfinite(values[RB_INDEX_KP + j])) {
            snprintf(why, MESSAGE_MAX, "parameters refused: %s: %s must be a positive number, got %g",
                     SSP_NAME, SSP_VARIABLES[RB_INDEX_KP + j].name, values[RB_INDEX_KP + j]);
            return NULL;
        }
    unit *u = calloc(1, sizeof(unit));
    if (!u) {
        snprintf(why, MESSAGE_MAX, "out of memory");
        return NULL;
    }
    if (read_graph(u, values, why) != 0) {
        free(u);
        return NULL;
    }
    static const int model[1] = {RB_MODEL}, ptr[2] = {0, RB_LINKS}, own_max[1] = {0};
    static const double scale[1] = {RB_SCALE};
    int sender[RB_LINKS + 1], steps[RB_LINKS + 1];
    memset(sender, 0, sizeof sender);
    memset(steps, 0, sizeof steps);
    ds_tables tables = {
        1, RB_LINKS, 1, RB_SUBSTEPS, RB_METHOD, RB_LOCAL, 0, 1, SSP_PERIOD, RB_DIVERGENCE,
        model, scale, values + RB_INDEX_KP, values + RB_INDEX_KD, values + RB_INDEX_LAM, ptr, sender,
        steps, u->beta, u->weight, own_max, RB_TRAJ, RB_Q0, RB_V0, u->m0 + RB_ROBOT * 2 * NJ, 0, NULL};
    u->sim = ds_create(&tables);
    if (!u->sim) {
        free(u);
        snprintf(why, MESSAGE_MAX, "out of memory");
        return NULL;
    }
    double held[2 * NJ];                        /* before t = 0: the initial messages */
    held_of(u, u->initial, values + RB_INDEX_LAM, held);
    ds_hold_inputs(u->sim, held);
    return u;
}

static void unit_free(unit *u)
{
    if (u) {
        ds_free(u->sim);
        free(u);
    }
}

static void unit_outputs(unit *u, double *values)
{
    double *out = values + RB_INDEX_OUT;
    ds_outputs(u->sim, out, out + NJ, out + 3 * NJ, out + 2 * NJ);
    values[RB_INDEX_PERIOD] = (double)u->k;
    values[RB_INDEX_DIGEST] = (double)u->digest;
}

/* The deliveries for the step from t_k (see the top), or NULL. */
static const double *deliveries(unit *u, const double *values)
{
    const long stamp = (long)values[RB_INDEX_HELD_UNTIL], need = u->k + 1;
    if (stamp >= 1 && stamp <= need + 1) {
        memcpy(u->kept[stamp & 1], values + RB_INDEX_DELIVERY, sizeof u->kept[0]);
        u->tag[stamp & 1] = stamp;
    }
    if (u->tag[need & 1] == need)
        return u->kept[need & 1];
    return u->k == 0 ? u->initial : NULL;
}

static int unit_step(unit *u, double *values, char *why)
{
    for (int j = 0; j < NJ; j++)
        if (!isfinite(values[RB_INDEX_TAU_EXT + j])) {
            snprintf(why, MESSAGE_MAX, "doStep at period %ld: input %s is not finite", u->k,
                     SSP_VARIABLES[RB_INDEX_TAU_EXT + j].name);
            return ST_DISCARD;
        }
    const double *delivery = deliveries(u, values);
    if (!delivery) {
        snprintf(why, MESSAGE_MAX, "doStep from t = %.6g s: no delivered messages for period %ld"
                 " (input held_until is %ld, needs %ld): connect the network FMU's held_until and"
                 " step it every period with this one", u->k * SSP_PERIOD, u->k,
                 (long)values[RB_INDEX_HELD_UNTIL], u->k + 1);
        return ST_ERROR;
    }
    double held[2 * NJ];
    held_of(u, delivery, values + RB_INDEX_LAM, held);
    ds_hold_inputs(u->sim, held);
    const int code = ds_step_to(u->sim, (u->k + 1) * SSP_PERIOD, values + RB_INDEX_TAU_EXT);
    if (code < 0) {
        snprintf(why, MESSAGE_MAX, "the native core refused the step (code %d)", code);
        return ST_ERROR;
    }
    u->k++;
    unit_outputs(u, values);
    if (code) {
        snprintf(why, MESSAGE_MAX, "diverged at t = %.6g s: a joint angle passed %g rad",
                 ds_time(u->sim), RB_DIVERGENCE);
        return ST_DISCARD;
    }
    return ST_OK;
}
