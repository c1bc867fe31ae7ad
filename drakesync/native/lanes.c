/* drakesync native engine: the lanes of the arms' terms (drakesync/native/codegen.py).

   The generated arm code (after arms.c) and the core (core.c) read this
   text, once in a translation unit that has both (DS_LANES guards it); it
   also gives both the sine and cosine they use (ds_sincos).  The
   arms' terms are computed DS_LANES robots at a time, one robot per lane of
   a vector (GNU C vector extensions, GCC and Clang: 4 lanes, one AVX2
   register or two SSE2 ones; any other C99 compiler: 1 lane, plain double).
   Arrays of lanes are interleaved: x[k * DS_LANES + l] is entry k of
   lane l.  Each model's straight-line function reads its numbers from K,
   one vector per number with each lane's model's value, so robots whose
   models have the same structure (the same joints and frames; masses and
   inertias may differ: payloads) share one call. */

#ifndef DS_LANES
#if defined(__GNUC__)
#define DS_LANES 4
typedef double ds_vd __attribute__((vector_size(DS_LANES * sizeof(double))));
/* the same at any double's address, and of any double (arrays of doubles read as lanes) */
typedef double ds_vdu __attribute__((vector_size(DS_LANES * sizeof(double)), aligned(sizeof(double)),
                                     may_alias));
#define DS_LANE(x, l) ((x)[l])
#else
#define DS_LANES 1
typedef double ds_vd;
typedef double ds_vdu;
#define DS_LANE(x, l) (x)
#endif

/* sin and cos of x[0..n) into s, c: Cody-Waite reduction by π/2 (fdlibm's
   three-part π/2, exact for |x| < 1e5) and fdlibm's minimax kernels on
   [−π/4, π/4], within 2 ulp of libm's (of 2⁻⁸ near a zero); branch-free,
   so that the compiler vectorizes the loop; libm's sin and cos beyond 1e5
   and for NaN. */
static void ds_sincos(int n, const double *x, double *s, double *c)
{
    for (int k = 0; k < n; k++) {
        const double y = x[k];
        const double turn = (y * 6.36619772367581382433e-01 + 0x1.8p52) - 0x1.8p52;
        const int quarter = (int)turn;
        const double r = ((y - turn * 1.57079632673412561417e+00) - turn * 6.07710050630396597660e-11)
                         - turn * 2.02226624871116645580e-21;
        const double z = r * r;
        const double sin_r = r + z * r * (-1.66666666666666324348e-01 + z * (8.33333333332248946124e-03
                             + z * (-1.98412698298579493134e-04 + z * (2.75573137070700676789e-06
                             + z * (-2.50507602534068634195e-08 + z * 1.58969099521155010221e-10)))));
        const double hz = 0.5 * z, w = 1.0 - hz;
        const double cos_r = w + (((1.0 - w) - hz) + z * z * (4.16666666666666019037e-02
                             + z * (-1.38888888888741095749e-03 + z * (2.48015872894767294178e-05
                             + z * (-2.75573143513906633035e-07 + z * (2.08757232129817482790e-09
                             + z * -1.13596475577881948265e-11))))));
        const double sn = (quarter & 1) ? cos_r : sin_r, cs = (quarter & 1) ? sin_r : cos_r;
        s[k] = (quarter & 2) ? -sn : sn;
        c[k] = ((quarter + 1) & 2) ? -cs : cs;
    }
    for (int k = 0; k < n; k++)
        if (!(fabs(x[k]) < 1e5)) {
            s[k] = sin(x[k]);
            c[k] = cos(x[k]);
        }
}
#endif

