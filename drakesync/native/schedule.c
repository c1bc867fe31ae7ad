/* drakesync arrival schedules in C: drakesync.schedule.make_schedule's draw,
   bit for bit, for a driver without Python (a self-contained FMU draws its
   schedule at initialization from its loss, jitter and seed parameters).

   held[k][l] is the send period m whose message the receiver of link l
   holds throughout (t_k, t_{k+1}]; DSS_INITIAL (−1) the initial message
   that every robot sent before t = 0 (docs/specification.md: lost and late messages).
   A fixed link of S periods holds k − S (DSS_INITIAL while k < S).  A
   scheduled link holds the newest message by send time among those that
   have arrived: message m, unless lost, arrives at period m + S + d_m (d_m
   its jitter, periods); arrivals at or after n_periods are ignored.

   Draws (as drakesync.schedule): link j -> i (0-based robots) reads
   Philox4x64-10 with key = [seed, 2^32 j + i] and counter = [0, 0, 0,
   stream], one stream per use (DSS_LOSS_STREAM, DSS_JITTER_STREAM,
   DSS_STATE_STREAM), one uniform double per message and use, in send
   order, exactly as numpy.random.Generator(numpy.random.Philox(key=...,
   counter=...)).random(n_periods):
     - NumPy's Philox keeps a buffer of 4 outputs, empty at the start; when
       it is empty it first adds 1 to counter word 0 (carrying into words
       1, 2, 3), then encrypts the counter: the first block comes from
       counter [1, 0, 0, stream], not [0, 0, 0, stream];
     - a double is (next 64-bit output >> 11) · 2^−53, in [0, 1).
   Message m is lost when u_loss[m] < p: the link's Bernoulli probability,
   or under the Gilbert–Elliott chain loss_bad in the bad state and
   loss_good in the good one.  The chain starts in its stationary law (bad
   when u_state[0] < good_to_bad / (good_to_bad + bad_to_good)) and then
   moves at each message m ≥ 1 (good -> bad when u_state[m] < good_to_bad,
   bad stays bad when u_state[m] ≥ bad_to_good).  d_m is the number of
   cumulative jitter probabilities c_0 ≤ c_1 ≤ ... ≤ c_J that are ≤
   u_jitter[m], at most J (numpy.searchsorted(cumsum(p), u, side="right")
   clipped to J; c summed left to right, as numpy.cumsum).  Streams a draw
   does not need (the chain without Gilbert–Elliott, the jitter without
   jitter) are skipped: the counters make every stream independent of the
   others.  A longer schedule starts with a shorter one's.

   Interface: dss_draw fills held (n_periods, n_links) from a dss_spec;
   dss_ring_depth gives the ring of sent messages that held needs.  No
   globals, no output besides the arguments; dss_draw allocates one block
   (the cumulative jitter probabilities) and frees it before returning.
   Every other name is static and starts with dss_ / DSS_, so that this text
   can follow drakesync/native/core.c in one translation unit; DS_API is
   the two functions' linkage, as core.c's (empty: exported; an FMU makes
   them static). */

#ifndef DS_API
#define DS_API
#endif

#include <stdint.h>
#include <stdlib.h>
#include <limits.h>

#define DSS_INITIAL (-1)           /* the held send period of the initial message */
#define DSS_LOSS_STREAM 0          /* the Philox counter's word 3 of each use */
#define DSS_JITTER_STREAM 1
#define DSS_STATE_STREAM 2

typedef struct {
    uint64_t seed;             /* communication.seed (the Philox key's word 0) */
    int n_links;               /* L, directed links in Network.links order (by receiver, then sender) */
    const int *sender;         /* (L) 0-based robot j of link j -> i */
    const int *receiver;       /* (L) 0-based robot i */
    const int *steps;          /* (L) S, the link's delay in periods */
    const int *scheduled;      /* (L) 1: arrivals drawn, 0: fixed, holds k − S */
    const double *loss;        /* (L) Bernoulli loss probability of each link (loss_matrix[j][i]);
                                  not read under Gilbert–Elliott, may be NULL there */
    int gilbert_elliott;       /* 1: losses from the chain below instead of `loss` */
    double good_to_bad;        /* chain: P(good -> bad) per message */
    double bad_to_good;        /* chain: P(bad -> good) per message */
    double loss_good;          /* chain: loss probability in the good state */
    double loss_bad;           /* chain: loss probability in the bad state */
    int n_jitter;              /* J + 1; 0 (jitter NULL) or 1: no jitter */
    const double *jitter;      /* (J + 1) probabilities of 0 .. J extra periods (a uniform
                                  jitter J: 1.0 / (J + 1) each, as the scenario loader) */
} dss_spec;

/* Fills held (n_periods, n_links), row-major: held[k * n_links + l].
   Returns 0; −1 when memory runs out; −2 for arguments out of range
   (negative sizes, n_periods > INT_MAX, a NULL table that is needed, a
   negative delay or robot).  O(n_periods · n_links · log J) time. */
DS_API int dss_draw(const dss_spec *spec, long n_periods, int *held);

/* The fewest slots of a ring of sent messages (slot m mod depth holds the
   message of t_m) from which every held message of held (n_periods,
   n_links) can be read: 1 + the largest age k − held[k][l], DSS_INITIAL
   counting as sent at t_{−1}; 1 for an empty schedule. */
DS_API long dss_ring_depth(const int *held, long n_periods, int n_links);

/* --- Philox4x64-10 (Random123; numpy.random.Philox) -------------------- */

#define DSS_PHILOX_M0 UINT64_C(0xD2E7470EE14C6C93)    /* round multipliers */
#define DSS_PHILOX_M1 UINT64_C(0xCA5A826395121157)
#define DSS_PHILOX_W0 UINT64_C(0x9E3779B97F4A7C15)    /* key schedule (Weyl) increments */
#define DSS_PHILOX_W1 UINT64_C(0xBB67AE8584CAA73B)
#define DSS_PHILOX_ROUNDS 10

typedef struct {
    uint64_t key[2];
    uint64_t counter[4];       /* the counter of the block in buffer */
    uint64_t buffer[4];        /* the block's outputs */
    int pos;                   /* next output of buffer; 4: empty */
} dss_philox;

/* hi:lo = a · b, the full 128-bit product. */
static uint64_t dss_mulhilo(uint64_t a, uint64_t b, uint64_t *hi)
{
#if defined(__SIZEOF_INT128__) && !defined(DSS_NO_INT128)
    __extension__ typedef unsigned __int128 dss_u128;
    dss_u128 p = (dss_u128)a * b;
    *hi = (uint64_t)(p >> 64);
    return (uint64_t)p;
#else
    uint64_t a0 = a & 0xFFFFFFFFu, a1 = a >> 32, b0 = b & 0xFFFFFFFFu, b1 = b >> 32;
    uint64_t p00 = a0 * b0, p01 = a0 * b1, p10 = a1 * b0, p11 = a1 * b1;
    uint64_t mid = (p00 >> 32) + (p01 & 0xFFFFFFFFu) + (p10 & 0xFFFFFFFFu);
    *hi = p11 + (p01 >> 32) + (p10 >> 32) + (mid >> 32);
    return (mid << 32) | (p00 & 0xFFFFFFFFu);
#endif
}

/* out = Philox4x64-10(counter, key): 4 outputs. */
static void dss_philox_block(const uint64_t counter[4], const uint64_t key[2], uint64_t out[4])
{
    uint64_t c0 = counter[0], c1 = counter[1], c2 = counter[2], c3 = counter[3];
    uint64_t k0 = key[0], k1 = key[1];
    int round;
    for (round = 0; round < DSS_PHILOX_ROUNDS; round++) {
        uint64_t hi0, hi1, lo0, lo1;
        if (round) {                      /* the key is bumped before rounds 1 .. 9 */
            k0 += DSS_PHILOX_W0;
            k1 += DSS_PHILOX_W1;
        }
        lo0 = dss_mulhilo(DSS_PHILOX_M0, c0, &hi0);
        lo1 = dss_mulhilo(DSS_PHILOX_M1, c2, &hi1);
        c0 = hi1 ^ c1 ^ k0;
        c1 = lo1;
        c2 = hi0 ^ c3 ^ k1;
        c3 = lo0;
    }
    out[0] = c0;
    out[1] = c1;
    out[2] = c2;
    out[3] = c3;
}

/* A generator at numpy.random.Philox(key=key, counter=counter): empty buffer. */
static void dss_philox_init(dss_philox *g, const uint64_t key[2], const uint64_t counter[4])
{
    int i;
    for (i = 0; i < 2; i++)
        g->key[i] = key[i];
    for (i = 0; i < 4; i++) {
        g->counter[i] = counter[i];
        g->buffer[i] = 0;
    }
    g->pos = 4;
}

/* The generator of one link (sender -> receiver, 0-based) and stream. */
static void dss_philox_link(dss_philox *g, uint64_t seed, int sender, int receiver, int stream)
{
    uint64_t key[2], counter[4] = {0, 0, 0, 0};
    key[0] = seed;
    key[1] = ((uint64_t)(unsigned)sender << 32) + (uint64_t)(unsigned)receiver;
    counter[3] = (uint64_t)(unsigned)stream;
    dss_philox_init(g, key, counter);
}

/* The next 64-bit output (numpy's philox_next64). */
static uint64_t dss_philox_next(dss_philox *g)
{
    if (g->pos >= 4) {
        int i;
        for (i = 0; i < 4; i++)           /* counter + 1, carrying upwards */
            if (++g->counter[i] != 0)
                break;
        dss_philox_block(g->counter, g->key, g->buffer);
        g->pos = 0;
    }
    return g->buffer[g->pos++];
}

/* The next uniform double in [0, 1) (numpy's Generator.random). */
static double dss_philox_double(dss_philox *g)
{
    return (double)(dss_philox_next(g) >> 11) * (1.0 / 9007199254740992.0);
}

/* --- the draw ---------------------------------------------------------- */

/* d = the count of cumulative[0 .. n − 1] (non-decreasing) that are ≤ u,
   at most n − 1. */
static int dss_jitter_periods(const double *cumulative, int n, double u)
{
    int lo = 0, hi = n;                  /* the first index with cumulative > u lies in [lo, hi] */
    while (lo < hi) {
        int mid = lo + (hi - lo) / 2;
        if (cumulative[mid] <= u)
            lo = mid + 1;
        else
            hi = mid;
    }
    return lo < n - 1 ? lo : n - 1;
}

/* One scheduled link's column of held (n_periods rows, stride n_links).
   cumulative (n_cumulative) the cumulative jitter probabilities, NULL for
   no jitter. */
static void dss_draw_link(const dss_spec *spec, int l, long n_periods, const double *cumulative,
                          int n_cumulative, int *held)
{
    const long stride = spec->n_links;
    const long long steps = spec->steps[l];
    dss_philox loss_u, jitter_u, state_u;
    double p_stationary = 0.0;
    int bad = 0;
    long m, k;
    int newest;

    dss_philox_link(&loss_u, spec->seed, spec->sender[l], spec->receiver[l], DSS_LOSS_STREAM);
    dss_philox_link(&jitter_u, spec->seed, spec->sender[l], spec->receiver[l], DSS_JITTER_STREAM);
    dss_philox_link(&state_u, spec->seed, spec->sender[l], spec->receiver[l], DSS_STATE_STREAM);
    if (spec->gilbert_elliott)
        p_stationary = spec->good_to_bad / (spec->good_to_bad + spec->bad_to_good);

    for (k = 0; k < n_periods; k++)
        held[k * stride + l] = DSS_INITIAL;
    /* held[a] = the newest message arriving at period a (messages come in
       send order, so the last one written is the newest). */
    for (m = 0; m < n_periods; m++) {
        double p, u = dss_philox_double(&loss_u);
        long long arrival;
        if (spec->gilbert_elliott) {
            double v = dss_philox_double(&state_u);
            bad = m == 0 ? v < p_stationary : bad ? v >= spec->bad_to_good : v < spec->good_to_bad;
            p = bad ? spec->loss_bad : spec->loss_good;
        } else {
            p = spec->loss[l];
        }
        arrival = m + steps;
        if (cumulative)
            arrival += dss_jitter_periods(cumulative, n_cumulative, dss_philox_double(&jitter_u));
        if (!(u < p) && arrival < n_periods)
            held[arrival * stride + l] = (int)m;
    }
    /* Each period holds the newest message arrived so far. */
    newest = DSS_INITIAL;
    for (k = 0; k < n_periods; k++) {
        int *h = &held[k * stride + l];
        if (*h > newest)
            newest = *h;
        *h = newest;
    }
}

DS_API int dss_draw(const dss_spec *spec, long n_periods, int *held)
{
    double *cumulative = NULL;
    int n_cumulative = 0, l;
    long k;

    if (!spec || n_periods < 0 || n_periods > INT_MAX || spec->n_links < 0
            || (n_periods > 0 && spec->n_links > 0 && !held))
        return -2;
    if (n_periods == 0 || spec->n_links == 0)
        return 0;
    if (!spec->sender || !spec->receiver || !spec->steps || !spec->scheduled)
        return -2;
    for (l = 0; l < spec->n_links; l++) {
        if (spec->sender[l] < 0 || spec->receiver[l] < 0 || spec->steps[l] < 0)
            return -2;
        if (spec->scheduled[l] && !spec->gilbert_elliott && !spec->loss)
            return -2;
    }
    if (spec->n_jitter > 1) {
        double sum = 0.0;
        int i;
        if (!spec->jitter)
            return -2;
        cumulative = (double *)malloc((size_t)spec->n_jitter * sizeof(double));
        if (!cumulative)
            return -1;
        for (i = 0; i < spec->n_jitter; i++) {   /* left to right, as numpy.cumsum */
            sum += spec->jitter[i];
            cumulative[i] = sum;
        }
        n_cumulative = spec->n_jitter;
    }

    for (l = 0; l < spec->n_links; l++) {
        if (spec->scheduled[l]) {
            dss_draw_link(spec, l, n_periods, cumulative, n_cumulative, held);
        } else {
            for (k = 0; k < n_periods; k++) {
                long m = k - spec->steps[l];
                held[k * spec->n_links + l] = m > DSS_INITIAL ? (int)m : DSS_INITIAL;
            }
        }
    }
    free(cumulative);
    return 0;
}

DS_API long dss_ring_depth(const int *held, long n_periods, int n_links)
{
    long k, oldest;                      /* the largest age k − held[k][l] */
    int l;
    if (!held || n_periods <= 0 || n_links <= 0)
        return 1;
    oldest = LONG_MIN;
    for (k = 0; k < n_periods; k++)
        for (l = 0; l < n_links; l++) {
            long age = k - (long)held[k * n_links + l];
            if (age > oldest)
                oldest = age;
        }
    return oldest + 1;
}
