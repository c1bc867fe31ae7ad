/* The graph's weights as parameters, what a robot part and the network
   part share (ssp_glue.inc includes this before the unit's text).

   unit_data.h gives the exported links (SSP_L of them, by receiver, then
   sender: SSP_SENDER, SSP_RECEIVER), every robot's q0 (SSP_Q0, (SSP_N,
   NJ)) and SSP_INDEX_BETA, the first of the parameters network.beta_I_J
   (β_IJ of eq. 5, every ordered pair I != J, by I then J).  A robot part
   also has its row of network.weights_I_J (K_IJ, eq. 7).  The weights are
   parameters; the links are the archive's structure: a weight > 0 on a
   pair without a link is refused (docs/specification.md: the network).
   Every part must hold the same β: a robot outputs beta_digest, the
   network compares it with its own (beta_digest). */

#include <stdint.h>

/* 1 where the export has the link b -> a (robot a receives robot b's messages). */
static int linked(int a, int b)
{
    for (int l = 0; l < SSP_L; l++)
        if (SSP_RECEIVER[l] == a && SSP_SENDER[l] == b)
            return 1;
    return 0;
}

/* Rows a_from .. a_to − 1 of a weight matrix from the parameters that
   start at values[first] (each row's columns b != a, ascending) into
   dense (SSP_N, SSP_N); 0, or -1 and why for a weight that is negative,
   not finite, or > 0 without its link. */
static int read_weights(const double *values, int first, int a_from, int a_to, double *dense, char *why)
{
    int k = first;
    for (int a = a_from; a < a_to; a++)
        for (int b = 0; b < SSP_N; b++) {
            if (b == a)
                continue;
            const double x = values[k];
            if (!(x >= 0.0) || !isfinite(x)) {
                snprintf(why, MESSAGE_MAX, "parameters refused: %s: %s must be a non-negative number,"
                         " got %g", SSP_NAME, SSP_VARIABLES[k].name, x);
                return -1;
            }
            if (x != 0.0 && !linked(a, b)) {
                snprintf(why, MESSAGE_MAX, "parameters refused: %s: %s = %g needs the link robot%d ->"
                         " robot%d, which the exported network does not have (the graph is the"
                         " archive's structure): export the scenario again with this weight", SSP_NAME,
                         SSP_VARIABLES[k].name, x, b + 1, a + 1);
                return -1;
            }
            dense[a * SSP_N + b] = x;
            k++;
        }
    return 0;
}

/* FNV-1a of the β parameters' bytes (−0.0 read as 0.0), in 1 .. 2^31 − 1
   (an FMI Integer): parts.beta_digest computes the same. */
static long beta_digest(const double *values)
{
    uint32_t h = 2166136261u;
    for (int k = 0; k < SSP_N * (SSP_N - 1); k++) {
        const double x = values[SSP_INDEX_BETA + k] == 0.0 ? 0.0 : values[SSP_INDEX_BETA + k];
        unsigned char bytes[sizeof x];
        memcpy(bytes, &x, sizeof x);
        for (size_t b = 0; b < sizeof x; b++) {
            h ^= bytes[b];
            h *= 16777619u;
        }
    }
    h &= 0x7fffffffu;
    return h ? (long)h : 1;
}

/* Every robot's initial message m_i = [q_i(0), Σ_j β_ij (q_i(0) − q_j(0))]
   (docs/specification.md: initial history), (SSP_N, 2 NJ), from the dense
   β, the sum in link order (the order of every part's sums). */
static void initial_messages(const double *beta, double *m0)
{
    for (int i = 0; i < SSP_N; i++)
        for (int j = 0; j < NJ; j++) {
            m0[i * 2 * NJ + j] = SSP_Q0[i * NJ + j];
            m0[i * 2 * NJ + NJ + j] = 0.0;
        }
    for (int l = 0; l < SSP_L; l++) {
        const int i = SSP_RECEIVER[l], s = SSP_SENDER[l];
        for (int j = 0; j < NJ; j++)
            m0[i * 2 * NJ + NJ + j] += beta[i * SSP_N + s] * (SSP_Q0[i * NJ + j] - SSP_Q0[s * NJ + j]);
    }
}
