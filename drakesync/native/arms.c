/* drakesync native engine: what the generated arm functions share (drakesync/native/codegen.py).

   This text follows `#define NJ` and lanes.c and precedes the generated
   functions: the type of a structure's function and the dispatch of
   robots to lanes. */

/* One structure's terms on DS_LANES lanes: K its numbers, q, v, a (NJ
   lanes each), s the lanes' mass scales (vectors by address: no vector
   argument, whose passing depends on the instruction set); tau (NJ), and where not NULL r
   (NJ) and M1 (NJ × NJ, row-major) as arm_terms defines them. */
typedef void ds_lanes_fn(const ds_vdu *K, const ds_vdu *q, const ds_vdu *v, const ds_vdu *a,
                         const ds_vdu *s, ds_vdu *tau, ds_vdu *r, ds_vdu *M1);

/* An arm model: its structure's function and its numbers K (n_k). */
typedef struct {
    ds_lanes_fn *terms;
    const double *K;
    int n_k;
} ds_arm_model;

/* Lanes [0, n) of in (count entries per lane) into out, each lane ≥ n a
   copy of lane 0 (valid numbers: the padding lanes are computed too). */
static void ds_pad_lanes(int n, int count, const double *in, double *out)
{
    for (int k = 0; k < count; k++)
        for (int l = 0; l < DS_LANES; l++)
            out[k * DS_LANES + l] = in[k * DS_LANES + (l < n ? l : 0)];
}

/* Lanes of `src` whose model has the structure `terms` into `dst` (count
   entries per lane), the padding lanes with lane 0. */
static void ds_take_lanes(const ds_arm_model *models, const int *model, int n, ds_lanes_fn *terms,
                          int count, const ds_vd *src, ds_vdu *dst)
{
    for (int l = 0; l < DS_LANES; l++)
        if (models[model[l < n ? l : 0]].terms == terms)
            for (int k = 0; k < count; k++)
                DS_LANE(dst[k], l) = DS_LANE(src[k], l);
}

/* The numbers K of structure `terms` for lanes [0, n) of models `model`
   (a lane of another structure, or a padding lane, gets those of the
   first lane of this one): K (n_k lanes) is rebuilt only where K_models,
   the lanes' models it holds, differ. */
static void ds_numbers(const ds_arm_model *models, int n, const int *model, ds_lanes_fn *terms,
                       int first, ds_vdu *K, int *K_models)
{
    int lanes[DS_LANES], same = 1;
    for (int l = 0; l < DS_LANES; l++) {
        lanes[l] = l < n && models[model[l]].terms == terms ? model[l] : model[first];
        same &= lanes[l] == K_models[l];
    }
    if (same)
        return;
    for (int l = 0; l < DS_LANES; l++) {
        const double *numbers = models[lanes[l]].K;
        for (int k = 0; k < models[lanes[l]].n_k; k++)
            DS_LANE(K[k], l) = numbers[k];
        K_models[l] = lanes[l];
    }
}

/* The terms of n ≤ DS_LANES robots, lane l of model model[l] (an index
   into models), lane arrays as arm_terms reads them; K the lanes' numbers
   as ds_numbers keeps them.  One call per structure among the lanes. */
static void ds_arm_lanes(const ds_arm_model *models, int n, const int *model, const double *q,
                         const double *v, const double *a, const double *s, double *tau, double *r,
                         double *M1, ds_vdu *K, int *K_models)
{
    double in[3 * NJ * DS_LANES], scale[DS_LANES];
    const ds_vdu *x = (const ds_vdu *)in;
    if (n < DS_LANES) {
        ds_pad_lanes(n, NJ, q, in);
        ds_pad_lanes(n, NJ, v, in + NJ * DS_LANES);
        ds_pad_lanes(n, NJ, a, in + 2 * NJ * DS_LANES);
    }
    ds_pad_lanes(n, 1, s, scale);
    const ds_vdu *xq = n < DS_LANES ? x : (const ds_vdu *)q, *xv = n < DS_LANES ? x + NJ : (const ds_vdu *)v;
    const ds_vdu *xa = n < DS_LANES ? x + 2 * NJ : (const ds_vdu *)a;
    ds_vd s_lanes;
    for (int l = 0; l < DS_LANES; l++)
        DS_LANE(s_lanes, l) = scale[l];
    for (int first = 0; first < n; first++) {
        ds_lanes_fn *terms = models[model[first]].terms;
        int mine = 1, before = 0;
        for (int l = 0; l < n; l++) {
            mine &= models[model[l]].terms == terms;
            before |= l < first && models[model[l]].terms == terms;
        }
        if (before)
            continue;                            /* done with an earlier lane */
        ds_numbers(models, n, model, terms, first, K, K_models);
        if (mine) {                              /* every lane of this structure */
            terms(K, xq, xv, xa, &s_lanes, (ds_vdu *)tau, (ds_vdu *)r, (ds_vdu *)M1);
            return;
        }
        ds_vd tau_g[NJ], r_g[NJ], M1_g[NJ * NJ];
        terms(K, xq, xv, xa, &s_lanes, tau_g, r ? r_g : NULL, M1 ? M1_g : NULL);
        ds_take_lanes(models, model, n, terms, NJ, tau_g, (ds_vdu *)tau);
        if (r)
            ds_take_lanes(models, model, n, terms, NJ, r_g, (ds_vdu *)r);
        if (M1)
            ds_take_lanes(models, model, n, terms, NJ * NJ, M1_g, (ds_vdu *)M1);
    }
}
