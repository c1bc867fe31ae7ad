/* drakesync native engine: the driver interface of the closed loop
   (core.c, which this text follows in one translation unit: the engine's
   `core_source` and every FMU join the two).  See core.c's header for
   what each function does; DS_API is set there. */

DS_API int ds_joints(void) { return NJ; }

/* Puts the network at t = 0: q0, v0, z1 = z2 = 0, every ring slot the
   initial message, the held inputs of the messages sent before t = 0; the
   scenario's sine as the desired trajectory. */
DS_API void ds_init(ds_sim *S)
{
    const ds_tables *tb = &S->tb;
    const int N = tb->n_robots;
    S->state[0] = S->state[1] = S->state[2] = 0.0;
    for (int i = 0; i < N; i++) {
        double *xi = S->x + i * X_LEN;
        for (int j = 0; j < NJ; j++) {
            xi[j] = tb->q0[i * NJ + j];
            xi[NJ + j] = tb->v0[i * NJ + j];
            xi[2 * NJ + j] = xi[3 * NJ + j] = 0.0;
        }
    }
    for (int d = 0; d < tb->depth; d++)
        for (int i = 0; i < N; i++) {
            memcpy(S->q_hist + (d * N + i) * NJ, tb->m0 + i * 2 * NJ, NJ * sizeof(double));
            memcpy(S->e2_hist + (d * N + i) * NJ, tb->m0 + i * 2 * NJ + NJ, NJ * sizeof(double));
        }
    if (!tb->direct)
        held_inputs(S, -1);
    memset(S->tau_ext, 0, (size_t)N * NJ * sizeof(double));
    S->leader_on = 0;
}

/* ds_init at start time t0 (s) instead of 0: the initial conditions and
   messages of ds_init, in the period k of t0; on the grid (t0 = k h) the
   time is k h and the messages of t_k are sampled by the first step, off
   it the time is t0 and period k counts as sampled (the delay lines keep
   the initial messages until t_{k+1}). */
DS_API void ds_init_at(ds_sim *S, double t0)
{
    const double h = S->tb.h, k = floor(t0 / h + 1e-9);
    const int on_grid = fabs(t0 - k * h) <= 1e-9 * h;
    ds_init(S);
    S->state[0] = on_grid ? k * h : t0;
    S->state[1] = k;
    S->state[2] = on_grid ? 0.0 : 1.0;
}

/* Holds the desired trajectory d (3, NJ): q_d, q̇_d, q̈_d, constant from
   now until the next call, in place of the scenario's sine; NULL: the sine
   again.  Not part of the state array (as τ_ext: an input of the steps). */
DS_API void ds_hold_leader(ds_sim *S, const double *d)
{
    S->leader_on = d != NULL;
    if (d)
        memcpy(S->leader, d, sizeof S->leader);
}

/* q_d, q̇_d, q̈_d in force at t (s) into d (3, NJ): the held leader where
   one is held, else the scenario's sine at t. */
DS_API void ds_desired(const ds_sim *S, double t, double *d)
{
    if (S->leader_on)
        memcpy(d, S->leader, sizeof S->leader);
    else
        desired(&S->tb, t, d);
}

static void *copy_table(char **cursor, const void *src, size_t bytes)
{
    void *dst = *cursor;
    memcpy(dst, src, bytes);
    *cursor += (bytes + 15) / 16 * 16;
    return dst;
}

/* The ring depth the tables need: their depth, raised to 1 + the largest
   age k − held[k][l] of the schedule (its periods: P). */
static long ring_depth(const ds_tables *tables, long P)
{
    long depth = tables->depth;
    for (long k = 0; k < P; k++)
        for (long l = 0; l < tables->n_links; l++) {
            const long age = k - tables->held[k * tables->n_links + l];
            if (age + 1 > depth)
                depth = age + 1;
        }
    return depth;
}

/* A new simulation of the network `tables` (copied), at t = 0; NULL when
   memory runs out.  Free with ds_free. */
DS_API ds_sim *ds_create(const ds_tables *tables)
{
    const long P = tables->held ? tables->n_periods : 0;   /* periods of the schedule */
    const long N = tables->n_robots, L = tables->n_links, D = ring_depth(tables, P);
    const size_t I = sizeof(int), F = sizeof(double);
    const size_t sizes[] = {N * I, N * F, N * NJ * F, N * NJ * F, N * NJ * F, (N + 1) * I,
                            L * I, L * I, L * F, L * F, N * I, 4 * NJ * F, N * NJ * F,
                            N * NJ * F, N * 2 * NJ * F, P * L * I};
    size_t total = 0;
    for (size_t k = 0; k < sizeof sizes / sizeof sizes[0]; k++)
        total += (sizes[k] + 15) / 16 * 16;
    ds_sim *S = calloc(1, sizeof(ds_sim));
    if (!S)
        return NULL;
    S->tables_mem = malloc(total + 16);
    S->state_len = HEADER + N * X_LEN + N * 2 * NJ + 2 * D * N * NJ;
    const long scratch = (MAX_STAGES + 1) * N * X_LEN + 3 * N * NJ + 2 * N;
    S->state = malloc((size_t)(S->state_len + scratch) * F);
    S->lane_slots = (int)((N + DS_LANES - 1) / DS_LANES + 1);
    S->lane_K_len = arm_terms(0, NULL, NULL, NULL, NULL, NULL, NULL, NULL, NULL, NULL, NULL);
    S->lane_K = malloc((size_t)S->lane_slots * ((size_t)S->lane_K_len * F + DS_LANES * I));
    if (!S->tables_mem || !S->state || !S->lane_K) {
        free(S->tables_mem);
        free(S->state);
        free(S->lane_K);
        free(S);
        return NULL;
    }
    S->lane_models = (int *)(S->lane_K + (long)S->lane_slots * S->lane_K_len);
    for (int k = 0; k < S->lane_slots * DS_LANES; k++)
        S->lane_models[k] = -1;                            /* no numbers yet */
    char *cursor = S->tables_mem;
    ds_tables *tb = &S->tb;
    *tb = *tables;
    tb->model = copy_table(&cursor, tables->model, sizes[0]);
    tb->scale = copy_table(&cursor, tables->scale, sizes[1]);
    tb->kp = copy_table(&cursor, tables->kp, sizes[2]);
    tb->kd = copy_table(&cursor, tables->kd, sizes[3]);
    tb->lam = copy_table(&cursor, tables->lam, sizes[4]);
    tb->ptr = copy_table(&cursor, tables->ptr, sizes[5]);
    tb->sender = copy_table(&cursor, tables->sender, sizes[6]);
    tb->steps = copy_table(&cursor, tables->steps, sizes[7]);
    tb->beta = copy_table(&cursor, tables->beta, sizes[8]);
    tb->weight = copy_table(&cursor, tables->weight, sizes[9]);
    tb->own_max = copy_table(&cursor, tables->own_max, sizes[10]);
    tb->traj = copy_table(&cursor, tables->traj, sizes[11]);
    tb->q0 = copy_table(&cursor, tables->q0, sizes[12]);
    tb->v0 = copy_table(&cursor, tables->v0, sizes[13]);
    tb->m0 = copy_table(&cursor, tables->m0, sizes[14]);
    tb->depth = (int)D;
    tb->n_periods = (int)P;
    tb->held = P > 0 ? copy_table(&cursor, tables->held, sizes[15]) : NULL;
    S->x = S->state + HEADER;
    S->held = S->x + N * X_LEN;
    S->q_hist = S->held + N * 2 * NJ;
    S->e2_hist = S->q_hist + D * N * NJ;
    S->stage = S->state + S->state_len;
    S->trial = S->stage + MAX_STAGES * N * X_LEN;
    S->e2_now = S->trial + N * X_LEN;
    S->coupling_now = S->e2_now + N * NJ;
    S->tau_ext = S->coupling_now + N * NJ;
    S->beta_sum = S->tau_ext + N * NJ;
    S->gain_sum = S->beta_sum + N;
    for (int i = 0; i < N; i++) {
        S->beta_sum[i] = S->gain_sum[i] = 0.0;
        for (int l = tb->ptr[i]; l < tb->ptr[i + 1]; l++) {
            S->beta_sum[i] += tb->beta[l];
            S->gain_sum[i] += tb->weight[l];
        }
    }
    S->turn_dt = NAN;
    ds_init(S);
    return S;
}

DS_API void ds_free(ds_sim *S)
{
    if (S) {
        free(S->tables_mem);
        free(S->state);
        free(S->lane_K);
        free(S);
    }
}

DS_API double ds_time(const ds_sim *S) { return S->state[0]; }

DS_API long ds_state_size(const ds_sim *S) { return S->state_len; }

/* The whole state (time, period, rings, held inputs, x) into out. */
DS_API void ds_get_state(const ds_sim *S, double *out)
{
    memcpy(out, S->state, (size_t)S->state_len * sizeof(double));
}

DS_API void ds_set_state(ds_sim *S, const double *in)
{
    memcpy(S->state, in, (size_t)S->state_len * sizeof(double));
}

/* Advances to time t_end (s, not before the current time) with tau_ext
   (N, NJ) N·m (NULL: zero) held on the interval.  Returns 0, 1 when a joint
   passed the divergence bound (checked at every period boundary and at
   t_end; the state stays where it was found), −1 for a t_end in the past,
   −2 for a period past the arrival schedule's last (the run stops at its
   start). */
DS_API int ds_step_to(ds_sim *S, double t_end, const double *tau_ext)
{
    const ds_tables *tb = &S->tb;
    const double h = tb->h, tol = 1e-9 * h, dt_max = h / tb->substeps;
    const size_t bytes = (size_t)tb->n_robots * NJ * sizeof(double);
    if (tau_ext)
        memcpy(S->tau_ext, tau_ext, bytes);
    else
        memset(S->tau_ext, 0, bytes);
    if (t_end < S->state[0] - tol)
        return -1;
    while (t_end > S->state[0] + tol) {
        const double t = S->state[0], t_next = (S->state[1] + 1.0) * h;
        const int to_boundary = t_end >= t_next - tol;
        const double end = to_boundary ? t_next : t_end;
        if (S->state[2] == 0.0) {
            if (tb->held && S->state[1] >= tb->n_periods)
                return -2;
            sample(S);
        }
        long steps = (long)ceil((end - t) / dt_max - 1e-6);
        if (steps < 1)
            steps = 1;
        const double dt = (end - t) / steps;
        for (long m = 0; m < steps; m++)
            rk_step(S, t + m * dt, dt);
        if (to_boundary) {
            S->state[1] += 1.0;
            S->state[0] = S->state[1] * h;
            S->state[2] = 0.0;
        } else {
            S->state[0] = end;
        }
        if (diverged(S))
            return 1;
    }
    return 0;
}

/* The signals at the current time, (N, NJ) each (any may be NULL): q, q̇,
   e2, the controllers' torques τ (without τ_ext) and their v̇_des. */
static void outputs(ds_sim *S, double *q, double *v, double *e2, double *tau, double *vdot)
{
    const int N = S->tb.n_robots;
    for (int i = 0; i < N; i++) {
        if (q)
            memcpy(q + i * NJ, S->x + i * X_LEN, NJ * sizeof(double));
        if (v)
            memcpy(v + i * NJ, S->x + i * X_LEN + NJ, NJ * sizeof(double));
    }
    if (e2 || tau || vdot) {
        double d[3 * NJ];
        ds_desired(S, S->state[0], d);
        derivative(S, d, S->x, NULL, tau, e2, vdot);
    }
}

/* q, q̇, e2 and τ at the current time (see outputs). */
DS_API void ds_outputs(ds_sim *S, double *q, double *v, double *e2, double *tau)
{
    outputs(S, q, v, e2, tau, NULL);
}

/* Runs to the logging instants log_t (n_logs, ascending, s), writing the
   signals of each into q, v, e2 and vdot, each controller's v̇_des (n_logs,
   N, NJ; any may be NULL: not logged); ds_torques turns q, v and vdot into
   the torques afterwards (the arms' terms are then evaluated apart from
   the run, as a Diagram's logger reads τ apart from its steps).  tau_ext
   (n_tau, N, NJ) is held per period (row k on (t_k, t_{k+1}], the last row after
   n_tau periods); NULL or n_tau = 0: zero.  *n_logged receives the samples
   written; returns 0, or 1 when a joint passed the bound (the last sample
   written is the first logging instant at or after that), −1 for log
   instants out of order, −2 for log instants past the arrival schedule. */
DS_API int ds_run(ds_sim *S, long n_logs, const double *log_t, long n_tau, const double *tau_ext,
           double *q, double *v, double *e2, double *vdot, long *n_logged)
{
    const long block = (long)S->tb.n_robots * NJ;
    const double tol = 1e-9 * S->tb.h;
    int diverged_before = 0;
    *n_logged = 0;
    for (long m = 0; m < n_logs; m++) {
        while (log_t[m] > S->state[0] + tol) {
            const double t_next = (S->state[1] + 1.0) * S->tb.h;
            const double end = log_t[m] < t_next ? log_t[m] : t_next;
            const long row = (long)S->state[1] < n_tau ? (long)S->state[1] : n_tau - 1;
            const int status = ds_step_to(S, end, (tau_ext && n_tau > 0) ? tau_ext + row * block
                                                                        : NULL);
            if (status < 0)
                return status;
            diverged_before |= status;
        }
        outputs(S, q ? q + m * block : NULL, v ? v + m * block : NULL,
                e2 ? e2 + m * block : NULL, NULL, vdot ? vdot + m * block : NULL);
        *n_logged = m + 1;
        /* As the Diagram's runs: cut at the first logged sample past the bound. */
        if (diverged_before)
            return 1;
    }
    return 0;
}

/* τ = M(q, s_i) v̇_des + b(q, q̇, s_i) (7) of every robot at n samples of
   q, v, vdot (n, N, NJ) into tau (n, N, NJ): what ds_outputs computes,
   DS_LANES entries a call. */
DS_API void ds_torques(const ds_sim *S, long n, const double *q, const double *v, const double *vdot,
                double *tau)
{
    const ds_tables *tb = &S->tb;
    ds_batch B;
    B.slot = S->lane_slots - 1;
    for (long first = 0; first < n * tb->n_robots; first += DS_LANES) {
        const long rest = n * tb->n_robots - first;
        B.n = rest < DS_LANES ? (int)rest : DS_LANES;
        for (int l = 0; l < B.n; l++) {
            const long e = first + l;
            B.model[l] = tb->model[e % tb->n_robots];
            B.s[l] = tb->scale[e % tb->n_robots];
            for (int j = 0; j < NJ; j++) {
                B.q[j * DS_LANES + l] = q[e * NJ + j];
                B.v[j * DS_LANES + l] = v[e * NJ + j];
                B.a[j * DS_LANES + l] = vdot[e * NJ + j];
            }
        }
        arm_terms(B.n, B.model, B.q, B.v, B.a, B.s, B.tau, NULL, NULL,
                  S->lane_K + (long)B.slot * S->lane_K_len, S->lane_models + B.slot * DS_LANES);
        for (int l = 0; l < B.n; l++)
            for (int j = 0; j < NJ; j++)
                tau[(first + l) * NJ + j] = B.tau[j * DS_LANES + l];
    }
}

/* DS_LANES, and arm_terms itself (for tests against Drake): K and
   K_models as arm_terms wants them. */
DS_API int ds_lanes(void) { return DS_LANES; }

DS_API int ds_arm_terms(int n, const int *model, const double *q, const double *v, const double *a,
                        const double *s, double *tau, double *r, double *M1, double *K, int *K_models)
{
    return arm_terms(n, model, q, v, a, s, tau, r, M1, K, K_models);
}
