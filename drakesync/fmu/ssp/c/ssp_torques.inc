/* The external torques of a composed network: robot K's tau_ext[j], held
   at the constants of the parameters robotK.torque[j] (N.m; the archive's
   torques.ssv, 0 as exported).  Its outputs robotK.tau_ext[j] are wired to
   each robot's inputs tau_ext[j]: a user replaces this component by a
   model of their own with those outputs (fmu/README.md), whose output at
   t_k the robot holds on (t_k, t_{k+1}] (docs/specification.md).

   unit_data.h gives TQ_N (robots × joints), TQ_INDEX_TORQUE (the first
   parameter) and TQ_INDEX_OUT (the first output), both in the same
   robot-then-joint order. */

typedef struct {
    long k;                                   /* the period the next step starts */
} unit;

static unit *unit_new(const double *values, double stop_time, char *why)
{
    (void)stop_time;
    for (int k = 0; k < TQ_N; k++)
        if (!isfinite(values[TQ_INDEX_TORQUE + k])) {
            snprintf(why, MESSAGE_MAX, "parameters refused: %s: %s must be a finite number, got %g",
                     SSP_NAME, SSP_VARIABLES[TQ_INDEX_TORQUE + k].name, values[TQ_INDEX_TORQUE + k]);
            return NULL;
        }
    unit *u = calloc(1, sizeof(unit));
    if (!u)
        snprintf(why, MESSAGE_MAX, "out of memory");
    return u;
}

static void unit_free(unit *u)
{
    free(u);
}

static void unit_outputs(unit *u, double *values)
{
    (void)u;
    memcpy(values + TQ_INDEX_OUT, values + TQ_INDEX_TORQUE, TQ_N * sizeof(double));
}

static int unit_step(unit *u, double *values, char *why)
{
    (void)why;
    u->k++;
    unit_outputs(u, values);
    return ST_OK;
}
