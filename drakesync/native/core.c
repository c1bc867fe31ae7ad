/* drakesync native engine: the closed loop of a robot network (docs/specification.md).

   This text follows a header that defines NJ (joints per arm), lanes.c
   (DS_LANES, ds_sincos) and declares arm_terms(n, model, q, v, a, s, tau,
   r, M1, K, K_models): of n ≤ DS_LANES robots, lane l of arm model
   model[l] at mass scale s[l], the controller's tau = M(q, s) a +
   b(q, v, s) (NJ), and where not NULL r = tau − M(q, 1) a − b(q, v, 1)
   (NJ) and M1 = M(q, 1) (NJ×NJ, row-major), the lanes interleaved (entry
   k of lane l at k DS_LANES + l); K, K_models the lanes' numbers it keeps
   (ds_sim.lane_K; arm_terms with n = 0 returns K's size).  The generated
   part defines it (drakesync/native/codegen.py traces it from recursive
   algorithms):
   the engine compiles the two as separate units, an FMU as one.
   Nothing here depends on the network: sizes, gains, links and delays are
   the run-time tables of ds_tables, so one compiled library serves every
   network of the same arm models.

   Per robot i the state is x_i = (q, q̇, z1, z2), NJ each, and

     e1 = (q − q_d) + Λ z1                                      (4)
     e  = e1 + z2,   ė = (q̇ − q̇_d) + Λ (q − q_d) + e2           (6)
     v̇_des = q̈_d − Kp e − Kd ė − Λ (q̇ − q̇_d) + coupling          (7)
     τ  = M(q, s_i) v̇_des + b(q, q̇, s_i)      controller model   (7)
     M(q, 1) q̈ = τ + τ_ext − b(q, q̇, 1)       the arm             (1)
        i.e. q̈ = v̇_des + M(q, 1)⁻¹ (r + τ_ext), r = τ − M(q, 1) v̇_des − b(q, q̇, 1)
     ż1 = q − q_d,   ż2 = e2

   with e2 and the coupling of (5)/(28) and (7)/(29):
     direct (every delay 0): e2_i = Σ β_ij (q_i − q_j),
        coupling = Σ K_ij (e2_i − e2_j) + Λ e2_i, all current;
     paper: e2_i = Σ β_ij [q_i − q_j](t_{k−S_ij}),
        coupling = Σ K_ij [e2_i − e2_j](t_{k−S_ij}) + Λ e2_i(t_{k−S̄_i});
     local: e2_i = Σ β_ij q_i − Σ β_ij q_j(t_{k−S_ij}),
        coupling = (Σ K_ij + Λ) e2_i − Σ K_ij e2_j(t_{k−S_ij}).
   Sampling (docs/specification.md): at t_k = k h robot i's message [q_i(t_k), e2_i(t_k⁻)]
   enters slot k mod depth of its ring; a link of S periods delivers the
   message of t_{k−S} on (t_k, t_{k+1}]; before t = 0 every slot holds the
   initial message.  Under an arrival schedule (lost and late messages,
   ds_tables.held) link l delivers the message of t_m, m = held[k][l], and
   the paper model compares it with the receiver's own message of the same
   t_m; its Λ e2_i term reads the oldest m the robot holds (m̄ of docs/specification.md).
   The held inputs of a period are summed once per period (ds_sim.held);
   inside a period only each robot's own state moves.

   Integration: an explicit Runge-Kutta method with a whole number of steps
   per period, restarted at every period boundary (the inputs jump there).

   Interface for drivers (Python through ctypes, an FMU; in driver.c,
   which follows this text): ds_create copies
   the tables, ds_step_to advances to a time with an external torque held,
   ds_outputs writes the signals at the current time (values before the
   update of a boundary, as Drake's loggers see them), ds_get_state /
   ds_set_state copy the whole state (one array of doubles), ds_init_at
   starts at a time other than 0, ds_hold_leader holds a desired trajectory
   from outside in place of the sine, ds_desired reads the one in force.
   No globals.

   DS_API is the interface's linkage: empty (exported) in the engine's
   library, which ctypes loads; an FMU that includes this text defines it
   `static` first, so that only its FMI functions are global (two FMUs in
   one process or one link never share an engine). */

#ifndef DS_API
#define DS_API
#endif

#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    int n_robots;            /* N */
    int n_links;             /* L, directed links, sorted by receiver */
    int depth;               /* messages kept per sender: longest delay + 1 */
    int substeps;            /* integrator steps per period */
    int method;              /* 0: RK4, 1: Dormand-Prince 5 (fixed step), 2: Butcher RK6 */
    int local;               /* delay model: 1 local, 0 paper */
    int direct;              /* 1: every delay zero, continuous wiring */
    int cancel;              /* 1: use r = 0 where s_i = 1 (see robot) */
    double h;                /* communication period, s */
    double divergence;       /* a joint beyond this (rad) or NaN stops the run */
    const int *model;        /* (N) arm model of each robot */
    const double *scale;     /* (N) mass scale of each controller's model */
    const double *kp;        /* (N, NJ) */
    const double *kd;        /* (N, NJ) */
    const double *lam;       /* (N, NJ) Λ */
    const int *ptr;          /* (N + 1) links into robot i: ptr[i] .. ptr[i + 1] − 1 */
    const int *sender;       /* (L) */
    const int *steps;        /* (L) delay in periods */
    const double *beta;      /* (L) β_ij (5) */
    const double *weight;    /* (L) K_ij (7) */
    const int *own_max;      /* (N) S̄_i = max_j S_ij (29) */
    const double *traj;      /* (4, NJ) offset, amplitude, ω (rad/s), φ (rad) */
    const double *q0;        /* (N, NJ) rad */
    const double *v0;        /* (N, NJ) rad/s */
    const double *m0;        /* (N, 2 NJ) initial messages [q, e2] */
    /* The arrival schedule (lost and late messages); n_periods = 0 / held
       NULL: none, every link delivers k − S.  ds_create raises depth to
       what the schedule needs. */
    int n_periods;           /* rows of held: periods k = 0 .. n_periods − 1 */
    const int *held;         /* (n_periods, L) send period link l holds on (t_k, t_{k+1}], −1 initial */
} ds_tables;

#define X_LEN (4 * NJ)            /* doubles of one robot's state */
#define HEADER 3                   /* state[0] t, [1] k, [2] sampled at t_k */
#define MAX_STAGES 7

typedef struct {
    ds_tables tb;                  /* pointers into tables_mem */
    void *tables_mem;
    double *beta_sum;              /* (N) Σ_j β_ij */
    double *gain_sum;              /* (N) Σ_j K_ij */
    double *state;                 /* HEADER + x + held + q_hist + e2_hist */
    long state_len;
    double *x;                     /* (N, 4, NJ) q, q̇, z1, z2 */
    double *held;                  /* (N, 2, NJ) the period's inputs (see held_inputs) */
    double *q_hist;                /* (depth, N, NJ) */
    double *e2_hist;               /* (depth, N, NJ) */
    double *stage;                 /* (MAX_STAGES, N, 4, NJ) */
    double *trial;                 /* (N, 4, NJ) */
    double *e2_now;                /* (N, NJ) direct wiring */
    double *coupling_now;          /* (N, NJ) direct wiring */
    double *tau_ext;               /* (N, NJ) N·m */
    double turn_dt;                /* the step of turn (NAN: none) */
    double turn[MAX_STAGES][NJ][2];  /* sin, cos (ω c_r dt) of each stage r and joint */
    double stage_d[MAX_STAGES][3 * NJ];  /* q_d, q̇_d, q̈_d at each stage's time */
    double *lane_K;                /* (lane_slots, arm_terms(0)) the arms' numbers, by lanes */
    int *lane_models;              /* (lane_slots, DS_LANES) the models lane_K holds */
    int lane_slots;                /* ceil(N / DS_LANES) + 1: derivative's batches, ds_torques */
    int lane_K_len;                /* doubles of one slot of lane_K */
    int leader_on;                 /* 1: leader replaces the sine (ds_hold_leader) */
    double leader[3 * NJ];         /* the held q_d, q̇_d, q̈_d */
} ds_sim;

/* --- Butcher tableaus -------------------------------------------------- */

typedef struct {
    int stages;
    double a[MAX_STAGES][MAX_STAGES];
    double b[MAX_STAGES];
    double c[MAX_STAGES];
} tableau;

static const tableau METHODS[3] = {
    {4, {{0}, {0.5}, {0, 0.5}, {0, 0, 1.0}},
     {1.0 / 6, 1.0 / 3, 1.0 / 3, 1.0 / 6}, {0, 0.5, 0.5, 1.0}},
    {6, {{0}, {1.0 / 5}, {3.0 / 40, 9.0 / 40}, {44.0 / 45, -56.0 / 15, 32.0 / 9},
         {19372.0 / 6561, -25360.0 / 2187, 64448.0 / 6561, -212.0 / 729},
         {9017.0 / 3168, -355.0 / 33, 46732.0 / 5247, 49.0 / 176, -5103.0 / 18656}},
     {35.0 / 384, 0, 500.0 / 1113, 125.0 / 192, -2187.0 / 6784, 11.0 / 84},
     {0, 1.0 / 5, 3.0 / 10, 4.0 / 5, 8.0 / 9, 1.0}},
    /* Butcher's sixth-order method with seven stages */
    {7, {{0}, {1.0 / 3}, {0, 2.0 / 3}, {1.0 / 12, 1.0 / 3, -1.0 / 12},
         {-1.0 / 16, 9.0 / 8, -3.0 / 16, -3.0 / 8}, {0, 9.0 / 8, -3.0 / 8, -3.0 / 4, 1.0 / 2},
         {9.0 / 44, -9.0 / 11, 63.0 / 44, 18.0 / 11, 0, -16.0 / 11}},
     {11.0 / 120, 0, 27.0 / 40, 27.0 / 40, -4.0 / 15, -4.0 / 15, 11.0 / 120},
     {0, 1.0 / 3, 2.0 / 3, 1.0 / 3, 1.0 / 2, 1.0 / 2, 1.0}},
};

/* --- small linear algebra ---------------------------------------------- */

/* Solves A_l x_l = r_l in place (r_l becomes x_l) on the DS_LANES lanes
   l side by side (their chains of dependent operations overlap), each A_l
   symmetric positive definite (NJ×NJ, row-major, lanes interleaved as
   arm_terms writes M1: entry (j, k) of lane l at (j NJ + k) DS_LANES + l;
   only the lower triangle is read), r_l at j DS_LANES + l: A_l = L D Lᵀ
   row by row with the forward substitution, then the back substitution. */
static void solve_spd(const double *A, double *r)
{
    double L[NJ][NJ][DS_LANES], W[NJ][NJ][DS_LANES], dinv[NJ][DS_LANES];
    for (int j = 0; j < NJ; j++) {
        double d[DS_LANES], y[DS_LANES];
        for (int l = 0; l < DS_LANES; l++) {
            d[l] = A[(j * NJ + j) * DS_LANES + l];
            y[l] = r[j * DS_LANES + l];
        }
        for (int k = 0; k < j; k++) {
            double a[DS_LANES];
            for (int l = 0; l < DS_LANES; l++)
                a[l] = A[(j * NJ + k) * DS_LANES + l];
            for (int m = 0; m < k; m++)
                for (int l = 0; l < DS_LANES; l++)
                    a[l] -= W[j][m][l] * L[k][m][l];
            for (int l = 0; l < DS_LANES; l++) {
                W[j][k][l] = a[l];                                   /* L_jk d_k */
                L[j][k][l] = a[l] * dinv[k][l];
                d[l] -= a[l] * L[j][k][l];
                y[l] -= L[j][k][l] * r[k * DS_LANES + l];
            }
        }
        for (int l = 0; l < DS_LANES; l++) {
            dinv[j][l] = 1.0 / d[l];
            r[j * DS_LANES + l] = y[l];
        }
    }
    for (int i = NJ - 1; i >= 0; i--) {
        double x[DS_LANES];
        for (int l = 0; l < DS_LANES; l++)
            x[l] = r[i * DS_LANES + l] * dinv[i][l];
        for (int k = i + 1; k < NJ; k++)
            for (int l = 0; l < DS_LANES; l++)
                x[l] -= L[k][i][l] * r[k * DS_LANES + l];
        for (int l = 0; l < DS_LANES; l++)
            r[i * DS_LANES + l] = x[l];
    }
}

/* --- the closed loop --------------------------------------------------- */

/* q_d, q̇_d, q̈_d of joint j from sn, cs = sin, cos(ω t + φ) into d[j],
   d[NJ + j], d[2 NJ + j]. */
static void desired_joint(const ds_tables *tb, int j, double sn, double cs, double *d)
{
    const double amp = tb->traj[NJ + j], omega = tb->traj[2 * NJ + j];
    d[j] = tb->traj[j] + amp * sn;
    d[NJ + j] = amp * omega * cs;
    d[2 * NJ + j] = -amp * omega * omega * sn;
}

/* q_d, q̇_d, q̈_d at t: d[0..NJ), d[NJ..2NJ), d[2NJ..3NJ). */
static void desired(const ds_tables *tb, double t, double *d)
{
    double angle[NJ], sn[NJ], cs[NJ];
    for (int j = 0; j < NJ; j++)
        angle[j] = tb->traj[2 * NJ + j] * t + tb->traj[3 * NJ + j];
    ds_sincos(NJ, angle, sn, cs);
    for (int j = 0; j < NJ; j++)
        desired_joint(tb, j, sn[j], cs[j], d);
}

/* e2 and coupling of directly wired robots at state x (5), (7). */
static void direct_signals(ds_sim *S, const double *x)
{
    const ds_tables *tb = &S->tb;
    for (int i = 0; i < tb->n_robots; i++) {
        double *e2 = S->e2_now + i * NJ;
        for (int j = 0; j < NJ; j++)
            e2[j] = 0.0;
        for (int l = tb->ptr[i]; l < tb->ptr[i + 1]; l++) {
            const double *qj = x + tb->sender[l] * X_LEN;
            for (int j = 0; j < NJ; j++)
                e2[j] += tb->beta[l] * (x[i * X_LEN + j] - qj[j]);             /* (5) */
        }
    }
    for (int i = 0; i < tb->n_robots; i++) {
        const double *e2 = S->e2_now + i * NJ;
        double *c = S->coupling_now + i * NJ;
        for (int j = 0; j < NJ; j++)
            c[j] = tb->lam[i * NJ + j] * e2[j];
        for (int l = tb->ptr[i]; l < tb->ptr[i + 1]; l++) {
            const double *e2j = S->e2_now + tb->sender[l] * NJ;
            for (int j = 0; j < NJ; j++)
                c[j] += tb->weight[l] * (e2[j] - e2j[j]);                        /* (7) */
        }
    }
}

/* e2_i and its coupling under sampled wiring, from the held inputs. */
static inline void sampled_signals(const ds_sim *S, int i, const double *q, double *e2, double *c)
{
    const ds_tables *tb = &S->tb;
    const double *held = S->held + i * 2 * NJ;
    for (int j = 0; j < NJ; j++) {
        if (tb->local) {
            e2[j] = S->beta_sum[i] * q[j] - held[j];                             /* local (28) */
            c[j] = (S->gain_sum[i] + tb->lam[i * NJ + j]) * e2[j] - held[NJ + j]; /* local (29) */
        } else {
            e2[j] = held[j];                                                     /* (28) */
            c[j] = held[NJ + j];                                                 /* (29) */
        }
    }
}

/* Up to DS_LANES robots whose arms' terms one arm_terms call computes
   (see derivative); lanes interleaved as arm_terms reads them. */
typedef struct {
    int n;                               /* lanes in use */
    int slot;                            /* of S->lane_K */
    int robot[DS_LANES], model[DS_LANES];
    int solve[DS_LANES];                 /* q̈ = v̇_des + M1⁻¹ (r + τ_ext) */
    int cancel[DS_LANES];                /* r = 0 (see robot) */
    double q[NJ * DS_LANES], v[NJ * DS_LANES], a[NJ * DS_LANES], s[DS_LANES];
    double tau[NJ * DS_LANES], r[NJ * DS_LANES], M1[NJ * NJ * DS_LANES];
} ds_batch;

/* Robot i at its state xi = (q, q̇, z1, z2) with e2 and coupling c and the
   desired values d (see desired): the rates dxi with q̈ = v̇_des and its
   v̇_des vdot_i (each where not NULL); where its arm's terms are needed
   (the controller's torque wanted, or q̈ under model error or pushed), a
   lane of B. */
static inline void robot(const ds_sim *S, int i, const double *d, const double *xi,
                         const double *e2, const double *c, double *dxi, double *vdot_i,
                         int want_tau, ds_batch *B)
{
    const ds_tables *tb = &S->tb;
    const double *q = xi, *v = xi + NJ, *z1 = xi + 2 * NJ, *z2 = xi + 3 * NJ;
    const double *lam = tb->lam + i * NJ, *kp = tb->kp + i * NJ, *kd = tb->kd + i * NJ;
    const double *tau_ext = S->tau_ext + i * NJ;
    const double s = tb->scale[i];
    double vdot[NJ];
    for (int j = 0; j < NJ; j++) {
        const double err = q[j] - d[j];
        const double e = err + lam[j] * z1[j] + z2[j];                           /* (4), (6) */
        const double e_dot = (v[j] - d[NJ + j]) + lam[j] * err + e2[j];
        vdot[j] = d[2 * NJ + j] - kp[j] * e - kd[j] * e_dot
                  - lam[j] * (v[j] - d[NJ + j]) + c[j];                          /* (7) */
    }
    if (vdot_i)
        memcpy(vdot_i, vdot, sizeof vdot);
    int pushed = 0;
    for (int j = 0; j < NJ; j++)
        pushed |= tau_ext[j] != 0.0;
    /* The arm under τ + τ_ext moves as q̈ = v̇_des + M(q, 1)⁻¹ (r + τ_ext) (1),
       r = τ − M(q, 1) v̇_des − b(q, q̇, 1) (see arm_terms).  With the
       controller's model equal to the arm (s = 1) and tb->cancel, r = 0
       exactly: the terms are evaluated only for τ and a pushed arm. */
    const int cancel = tb->cancel && s == 1.0;
    const int solve = dxi && (!cancel || pushed);
    if (dxi)
        for (int j = 0; j < NJ; j++) {
            dxi[j] = v[j];
            dxi[NJ + j] = vdot[j];
            dxi[2 * NJ + j] = q[j] - d[j];                                       /* ż1 */
            dxi[3 * NJ + j] = e2[j];                                             /* ż2 */
        }
    if (!want_tau && !solve)
        return;
    const int l = B->n++;
    B->robot[l] = i;
    B->model[l] = tb->model[i];
    B->s[l] = s;
    B->solve[l] = solve;
    B->cancel[l] = cancel;
    for (int j = 0; j < NJ; j++) {
        B->q[j * DS_LANES + l] = q[j];
        B->v[j * DS_LANES + l] = v[j];
        B->a[j * DS_LANES + l] = vdot[j];
    }
}

/* The arms' terms of B's robots: their torques τ (7) into tau (N, NJ, where
   not NULL), their q̈ += M1⁻¹ (r + τ_ext) (1) into dx; B emptied. */
static void finish(const ds_sim *S, ds_batch *B, double *dx, double *tau)
{
    if (B->n == 0)
        return;
    int solve = 0, error = 0;
    for (int l = 0; l < B->n; l++) {
        solve |= B->solve[l];
        error |= B->solve[l] && !B->cancel[l];
    }
    arm_terms(B->n, B->model, B->q, B->v, B->a, B->s, B->tau, error ? B->r : NULL,
              solve ? B->M1 : NULL, S->lane_K + (long)B->slot * S->lane_K_len,
              S->lane_models + B->slot * DS_LANES);
    for (int l = 0; tau && l < B->n; l++)
        for (int j = 0; j < NJ; j++)
            tau[B->robot[l] * NJ + j] = B->tau[j * DS_LANES + l];                /* τ (7) */
    if (solve) {
        for (int l = 0; l < DS_LANES; l++) {
            const int on = l < B->n && B->solve[l];
            const double *tau_ext = S->tau_ext + (on ? B->robot[l] : 0) * NJ;
            for (int j = 0; j < NJ; j++) {
                const double r = error && !B->cancel[l] ? B->r[j * DS_LANES + l] : 0.0;
                B->r[j * DS_LANES + l] = on ? r + tau_ext[j] : 0.0;
            }
        }
        solve_spd(B->M1, B->r);                                                  /* q̈ (1) */
        for (int l = 0; l < B->n; l++)
            for (int j = 0; B->solve[l] && j < NJ; j++)
                dx[B->robot[l] * X_LEN + NJ + j] += B->r[j * DS_LANES + l];
    }
    B->n = 0;
    B->slot++;
}

/* dx = f(t, x) of the whole network (dx NULL: none) with d the desired
   values at t (see desired); tau (N, NJ) the controllers' torques, e2_out
   (N, NJ) each robot's e2 and vdot (N, NJ) each v̇_des, where not NULL.
   The arms' terms are computed DS_LANES robots at a time (finish). */
static void derivative(ds_sim *S, const double *d, const double *x, double *dx, double *tau,
                       double *e2_out, double *vdot)
{
    const ds_tables *tb = &S->tb;
    ds_batch B;
    B.n = B.slot = 0;
    if (tb->direct)
        direct_signals(S, x);
    for (int i = 0; i < tb->n_robots; i++) {
        const double *xi = x + i * X_LEN;
        double e2[NJ], c[NJ];
        if (tb->direct) {
            memcpy(e2, S->e2_now + i * NJ, sizeof e2);
            memcpy(c, S->coupling_now + i * NJ, sizeof c);
        } else {
            sampled_signals(S, i, xi, e2, c);
        }
        robot(S, i, d, xi, e2, c, dx ? dx + i * X_LEN : NULL, vdot ? vdot + i * NJ : NULL, tau != NULL,
              &B);
        if (e2_out)
            memcpy(e2_out + i * NJ, e2, sizeof e2);
        if (B.n == DS_LANES)
            finish(S, &B, dx, tau);
    }
    finish(S, &B, dx, tau);
}

static long mod(long a, long m)
{
    const long r = a % m;
    return r < 0 ? r + m : r;
}

/* The send period of the message link l holds on (t_k, t_{k+1}]: k − S,
   or the schedule's (the initial message, −1, before t = 0). */
static inline long sent_period(const ds_tables *tb, long k, int l)
{
    if (!tb->held)
        return k - tb->steps[l];
    return k < 0 ? -1 : tb->held[k * tb->n_links + l];
}

/* The ring slot of send period `sent` at period k (now = k mod depth):
   ages k − sent lie in [0, depth). */
static inline long ring_slot(long now, long k, long sent, long depth)
{
    const long slot = now - (k - sent);
    return slot < 0 ? slot + depth : slot;
}

#ifndef DS_HELD_FROM_OUTSIDE
/* What the delay lines deliver on (t_k, t_{k+1}]: held (N, 2, NJ) is
   (e2, coupling) under `paper`, (Σ β q_j, Σ K e2_j) under `local`. */
static void held_inputs(ds_sim *S, long k)
{
    const ds_tables *tb = &S->tb;
    const int N = tb->n_robots;
    const long now = mod(k, tb->depth);
    for (int i = 0; i < N; i++) {
        double *held = S->held + i * 2 * NJ;
        long oldest = k - tb->own_max[i];                  /* m̄: fixed links k − S̄_i */
        for (int j = 0; j < 2 * NJ; j++)
            held[j] = 0.0;
        for (int l = tb->ptr[i]; l < tb->ptr[i + 1]; l++) {
            const long sent = sent_period(tb, k, l);
            if (tb->held && (l == tb->ptr[i] || sent < oldest))
                oldest = sent;                              /* the oldest held send time */
            const long slot = ring_slot(now, k, sent, tb->depth) * N;
            const double *qj = S->q_hist + (slot + tb->sender[l]) * NJ;
            const double *e2j = S->e2_hist + (slot + tb->sender[l]) * NJ;
            const double *qi = S->q_hist + (slot + i) * NJ;
            const double *e2i = S->e2_hist + (slot + i) * NJ;
            const double beta = tb->beta[l], weight = tb->weight[l];
            if (tb->local)
                for (int j = 0; j < NJ; j++) {
                    held[j] += beta * qj[j];
                    held[NJ + j] += weight * e2j[j];
                }
            else
                for (int j = 0; j < NJ; j++) {
                    held[j] += beta * (qi[j] - qj[j]);                            /* (28) */
                    held[NJ + j] += weight * (e2i[j] - e2j[j]);                   /* (29) */
                }
        }
        if (!tb->local) {
            const double *e2i = S->e2_hist + (ring_slot(now, k, oldest, tb->depth) * N + i) * NJ;
            for (int j = 0; j < NJ; j++)
                held[NJ + j] += tb->lam[i * NJ + j] * e2i[j];                    /* Λ e2_i(t − τ̄_i) */
        }
    }
}

#else   /* one robot of a composed network: S->held set from outside (drakesync/fmu/ssp) */
static void held_inputs(ds_sim *S, long k) { (void)S; (void)k; }
#endif

/* The update at t_k: messages [q_i(t_k), e2_i(t_k⁻)] into the rings, then
   the held inputs of (t_k, t_{k+1}]. */
static void sample(ds_sim *S)
{
    const ds_tables *tb = &S->tb;
    const long k = (long)S->state[1];
    if (!tb->direct) {
        const long slot = mod(k, tb->depth) * tb->n_robots;
        for (int i = 0; i < tb->n_robots; i++) {
            const double *q = S->x + i * X_LEN;
            double e2[NJ], c[NJ];
            sampled_signals(S, i, q, e2, c);
            memcpy(S->q_hist + (slot + i) * NJ, q, sizeof e2);
            memcpy(S->e2_hist + (slot + i) * NJ, e2, sizeof e2);
        }
        held_inputs(S, k);
    }
    S->state[2] = 1.0;
}

/* out += w · v over n doubles. */
static void axpy(long n, double w, const double *restrict v, double *restrict out)
{
    for (long e = 0; e < n; e++)
        out[e] += w * v[e];
}

/* q_d, q̇_d, q̈_d at every stage's time of a step of length dt from t into
   stage_d: the held leader, or the sine by angle addition from its value
   at t (one sine and cosine per joint and step). */
static void stage_desired(ds_sim *S, const tableau *m, double t, double dt)
{
    const ds_tables *tb = &S->tb;
    if (S->leader_on) {
        for (int r = 0; r < m->stages; r++)
            memcpy(S->stage_d[r], S->leader, sizeof S->leader);
        return;
    }
    if (dt != S->turn_dt) {              /* (a step's length moves by an ulp from period to period) */
        double angle[MAX_STAGES * NJ], sn[MAX_STAGES * NJ], cs[MAX_STAGES * NJ];
        for (int r = 0; r < MAX_STAGES; r++)             /* c[r] = 0 past the method's stages */
            for (int j = 0; j < NJ; j++)
                angle[r * NJ + j] = tb->traj[2 * NJ + j] * m->c[r] * dt;
        ds_sincos(MAX_STAGES * NJ, angle, sn, cs);
        for (int r = 0; r < m->stages; r++)
            for (int j = 0; j < NJ; j++) {
                S->turn[r][j][0] = sn[r * NJ + j];
                S->turn[r][j][1] = cs[r * NJ + j];
            }
        S->turn_dt = dt;
    }
    double angle[NJ], sn[NJ], cs[NJ];
    for (int j = 0; j < NJ; j++)
        angle[j] = tb->traj[2 * NJ + j] * t + tb->traj[3 * NJ + j];
    ds_sincos(NJ, angle, sn, cs);
    for (int j = 0; j < NJ; j++)
        for (int r = 0; r < m->stages; r++) {
            const double sr = S->turn[r][j][0], cr = S->turn[r][j][1];
            desired_joint(tb, j, sn[j] * cr + cs[j] * sr, cs[j] * cr - sn[j] * sr, S->stage_d[r]);
        }
}

/* One explicit Runge-Kutta step of length dt from time t. */
static void rk_step(ds_sim *S, double t, double dt)
{
    const tableau *m = &METHODS[S->tb.method];
    const long len = (long)S->tb.n_robots * X_LEN;
    stage_desired(S, m, t, dt);
    for (int r = 0; r < m->stages; r++) {
        const double *at = S->x;
        if (r > 0) {
            /* trial = x + dt Σ_s a_rs k_s (the first term written, not added) */
            const double w = dt * m->a[r][0];
            const double *restrict k0 = S->stage, *restrict x = S->x;
            double *restrict trial = S->trial;
            for (long e = 0; e < len; e++)
                trial[e] = x[e] + w * k0[e];
            for (int s = 1; s < r; s++)
                if (m->a[r][s] != 0.0)
                    axpy(len, dt * m->a[r][s], S->stage + s * len, S->trial);
            at = S->trial;
        }
        derivative(S, S->stage_d[r], at, S->stage + r * len, NULL, NULL, NULL);
    }
    for (int s = 0; s < m->stages; s++)
        if (m->b[s] != 0.0)
            axpy(len, dt * m->b[s], S->stage + s * len, S->x);
}

static int diverged(const ds_sim *S)
{
    for (int i = 0; i < S->tb.n_robots; i++)
        for (int j = 0; j < NJ; j++)
            if (!(fabs(S->x[i * X_LEN + j]) <= S->tb.divergence))
                return 1;
    return 0;
}
