/* drakesync native engine: the closed loop of a robot network (docs/specification.md).

   This text follows a header that defines NJ (joints per arm) and
   declares arm_terms(m, q, v, s, M, b, M1, b1), M(q, s) (NJ×NJ, row-major)
   and b(q, v, s) (NJ) of arm model m, and where M1 is not NULL M(q, 1) and
   b(q, v, 1) into M1, b1, which the generated part defines
   (drakesync/native/codegen.py traces them from recursive algorithms):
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

   Interface for drivers (Python through ctypes, an FMU): ds_create copies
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
    int cancel;              /* 1: use τ − b = M v̇_des where s_i = 1 (see robot) */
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

/* Solves A x = r in place (r becomes x) for a symmetric positive definite
   A (NJ×NJ, overwritten by its LDLᵀ factors). */
static void solve_spd(double *A, double *r)
{
    for (int j = 0; j < NJ; j++) {
        for (int k = 0; k < j; k++)
            A[j * NJ + j] -= A[j * NJ + k] * A[j * NJ + k] * A[k * NJ + k];
        for (int i = j + 1; i < NJ; i++) {
            double sum = A[i * NJ + j];
            for (int k = 0; k < j; k++)
                sum -= A[i * NJ + k] * A[j * NJ + k] * A[k * NJ + k];
            A[i * NJ + j] = sum / A[j * NJ + j];
        }
    }
    for (int i = 0; i < NJ; i++)
        for (int k = 0; k < i; k++)
            r[i] -= A[i * NJ + k] * r[k];
    for (int i = 0; i < NJ; i++)
        r[i] /= A[i * NJ + i];
    for (int i = NJ - 1; i >= 0; i--)
        for (int k = i + 1; k < NJ; k++)
            r[i] -= A[k * NJ + i] * r[k];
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
    for (int j = 0; j < NJ; j++) {
        const double angle = tb->traj[2 * NJ + j] * t + tb->traj[3 * NJ + j];
        desired_joint(tb, j, sin(angle), cos(angle), d);
    }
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

/* τ = M v̇_des + b (7) of one robot: M (NJ×NJ), b and vdot (NJ) into tau. */
static inline void torque(const double *M, const double *b, const double *vdot, double *tau)
{
    for (int r = 0; r < NJ; r++) {
        double tau_r = b[r];
        for (int k = 0; k < NJ; k++)
            tau_r += M[r * NJ + k] * vdot[k];
        tau[r] = tau_r;
    }
}

/* Robot i at its state xi = (q, q̇, z1, z2) with e2 and coupling c and the
   desired values d (see desired): the rates dxi, the controller's torque
   tau_i and its v̇_des vdot_i (each where not NULL). */
static inline void robot(const ds_sim *S, int i, const double *d, const double *xi,
                         const double *e2, const double *c, double *dxi, double *tau_i,
                         double *vdot_i)
{
    const ds_tables *tb = &S->tb;
    const double *q = xi, *v = xi + NJ, *z1 = xi + 2 * NJ, *z2 = xi + 3 * NJ;
    const double *lam = tb->lam + i * NJ, *kp = tb->kp + i * NJ, *kd = tb->kd + i * NJ;
    const double *tau_ext = S->tau_ext + i * NJ;
    const double s = tb->scale[i];
    double vdot[NJ], M[NJ * NJ], b[NJ], tau[NJ], rhs[NJ];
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
    /* With the controller's model equal to the arm (s = 1) and tb->cancel,
       τ − b = M v̇_des exactly, so q̈ = v̇_des + M⁻¹ τ_ext: the terms are
       evaluated only for τ and a pushed arm. */
    const int cancel = tb->cancel && s == 1.0;
    /* Under model error one call also gives the arm's own terms (s = 1). */
    const int both = dxi && !cancel && s != 1.0;
    double M1[NJ * NJ], b1[NJ];
    if (tau_i || !cancel || pushed)
        arm_terms(tb->model[i], q, v, s, M, b, both ? M1 : NULL, both ? b1 : NULL);
    if (tau_i || !cancel) {
        torque(M, b, vdot, tau);                                                 /* τ (7) */
        for (int r = 0; r < NJ; r++)
            rhs[r] = tau[r] + tau_ext[r];
        if (tau_i)
            memcpy(tau_i, tau, sizeof tau);
    }
    if (!dxi)
        return;
    if (cancel) {
        for (int r = 0; r < NJ; r++)
            rhs[r] = tau_ext[r];
        if (pushed)
            solve_spd(M, rhs);                                                    /* M⁻¹ τ_ext */
        for (int r = 0; r < NJ; r++)
            rhs[r] += vdot[r];
    } else {
        for (int r = 0; r < NJ; r++)
            rhs[r] -= both ? b1[r] : b[r];
        solve_spd(both ? M1 : M, rhs);                                            /* q̈ (1) */
    }
    for (int j = 0; j < NJ; j++) {
        dxi[j] = v[j];
        dxi[NJ + j] = rhs[j];
        dxi[2 * NJ + j] = q[j] - d[j];                                           /* ż1 */
        dxi[3 * NJ + j] = e2[j];                                                 /* ż2 */
    }
}

/* dx = f(t, x) of the whole network (dx NULL: none) with d the desired
   values at t (see desired); tau (N, NJ) the controllers' torques, e2_out
   (N, NJ) each robot's e2 and vdot (N, NJ) each v̇_des, where not NULL. */
static void derivative(ds_sim *S, const double *d, const double *x, double *dx, double *tau,
                       double *e2_out, double *vdot)
{
    const ds_tables *tb = &S->tb;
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
        robot(S, i, d, xi, e2, c, dx ? dx + i * X_LEN : NULL, tau ? tau + i * NJ : NULL,
              vdot ? vdot + i * NJ : NULL);
        if (e2_out)
            memcpy(e2_out + i * NJ, e2, sizeof e2);
    }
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
    if (dt != S->turn_dt) {
        for (int r = 0; r < m->stages; r++)
            for (int j = 0; j < NJ; j++) {
                S->turn[r][j][0] = sin(tb->traj[2 * NJ + j] * m->c[r] * dt);
                S->turn[r][j][1] = cos(tb->traj[2 * NJ + j] * m->c[r] * dt);
            }
        S->turn_dt = dt;
    }
    for (int j = 0; j < NJ; j++) {
        const double angle = tb->traj[2 * NJ + j] * t + tb->traj[3 * NJ + j];
        const double sn = sin(angle), cs = cos(angle);
        for (int r = 0; r < m->stages; r++) {
            const double sr = S->turn[r][j][0], cr = S->turn[r][j][1];
            desired_joint(tb, j, sn * cr + cs * sr, cs * cr - sn * sr, S->stage_d[r]);
        }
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

/* --- the driver interface ---------------------------------------------- */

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
    if (!S->tables_mem || !S->state) {
        free(S->tables_mem);
        free(S->state);
        free(S);
        return NULL;
    }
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
   q, v, vdot (n, N, NJ) into tau (n, N, NJ): what ds_outputs computes. */
DS_API void ds_torques(const ds_sim *S, long n, const double *q, const double *v, const double *vdot,
                double *tau)
{
    const ds_tables *tb = &S->tb;
    double M[NJ * NJ], b[NJ];
    for (long e = 0; e < n * tb->n_robots; e++) {
        const int i = (int)(e % tb->n_robots);
        arm_terms(tb->model[i], q + e * NJ, v + e * NJ, tb->scale[i], M, b, NULL, NULL);
        torque(M, b, vdot + e * NJ, tau + e * NJ);
    }
}

/* M(q, s) and b(q, v, s) of arm model m (for tests against Drake). */
DS_API void ds_arm_terms(int m, const double *q, const double *v, double s, double *M, double *b)
{
    arm_terms(m, q, v, s, M, b, NULL, NULL);
}
