/* --- FMU state ------------------------------------------------------------ */

static void snapshot_free(Snapshot *s)
{
    if (s) {
        free(s->state);
        free(s);
    }
}

/* A copy of the instance (into *slot, reusing it where given). */
static int glue_get_state(Instance *in, Snapshot **slot)
{
    Snapshot *s = *slot ? *slot : calloc(1, sizeof(Snapshot));
    if (!s)
        return ST_ERROR;
    const long len = in->sim ? ds_state_size(in->sim) : 0;
    if (len != s->state_len) {
        free(s->state);
        s->state = len ? malloc((size_t)len * sizeof(double)) : NULL;
        s->state_len = s->state ? len : 0;
        if (len && !s->state) {
            if (!*slot)
                free(s);
            say(in, ST_ERROR, "getFMUstate: out of memory");
            return ST_ERROR;
        }
    }
    refresh_initial_outputs(in);
    s->v = in->v;
    if (len)
        ds_get_state(in->sim, s->state);
    *slot = s;
    return ST_OK;
}

/* 1 where the parameters of a and b are the same. */
static int same_parameters(const glue_values *a, const glue_values *b)
{
    if (strcmp(a->model, b->model) != 0 || a->start_time != b->start_time
        || a->stop_time != b->stop_time)
        return 0;
    for (int k = 0; k < DS_N_VARS; k++)
        if (DS_VARIABLES[k].kind == DS_PARAMETER && a->values[k] != b->values[k])
            return 0;
    return 1;
}

static int glue_set_state(Instance *in, const Snapshot *s)
{
    if (!s) {
        say(in, ST_ERROR, "setFMUstate: no state");
        return ST_ERROR;
    }
    if (s->state_len && !(in->sim && same_parameters(&in->v, &s->v))) {
        char why[MESSAGE_MAX];
        long n_periods;
        ds_sim *sim = simulation(&s->v, &n_periods, why);
        if (!sim) {
            say(in, ST_ERROR, "setFMUstate: %s", why);
            return ST_ERROR;
        }
        ds_free(in->sim);
        in->sim = sim;
        in->n_periods = n_periods;
    }
    if (s->state_len && ds_state_size(in->sim) != s->state_len) {
        say(in, ST_ERROR, "setFMUstate: the state holds %ld numbers, this network %ld",
            s->state_len, ds_state_size(in->sim));
        return ST_ERROR;
    }
    if (s->state_len) {
        ds_set_state(in->sim, s->state);
    } else {
        ds_free(in->sim);
        in->sim = NULL;
        in->n_periods = 0;
    }
    in->v = s->v;
    in->outputs_fresh = 1;
    return ST_OK;
}

/* Serialized: magic, format, token hash, sizes, the values, the core's
   state, an FNV-1a checksum of everything before it. */
#define MAGIC "dsNatFMU"
#define FORMAT 2u                 /* 2: glue_values has the stop time */

typedef struct {
    char magic[8];
    uint32_t format, n_vars;
    uint64_t token, values_bytes;
    int64_t state_len;
} wire_header;

static uint64_t fnv1a(const unsigned char *bytes, size_t n)
{
    uint64_t h = 14695981039346656037ull;
    for (size_t k = 0; k < n; k++)
        h = (h ^ bytes[k]) * 1099511628211ull;
    return h;
}

static size_t serialized_size(const Snapshot *s)
{
    return sizeof(wire_header) + sizeof(glue_values) + (size_t)s->state_len * sizeof(double)
           + sizeof(uint64_t);
}

static int glue_serialized_size(const Snapshot *s, size_t *size)
{
    if (!s)
        return ST_ERROR;
    *size = serialized_size(s);
    return ST_OK;
}

static int glue_serialize(Instance *in, const Snapshot *s, unsigned char *out, size_t size)
{
    if (!s || size < serialized_size(s)) {
        say(in, ST_ERROR, "serializeFMUstate: the buffer is smaller than serializedFMUstateSize");
        return ST_ERROR;
    }
    wire_header h = {MAGIC, FORMAT, DS_N_VARS, fnv1a((const unsigned char *)DS_TOKEN, strlen(DS_TOKEN)),
                     sizeof(glue_values), s->state_len};
    unsigned char *p = out;
    memcpy(p, &h, sizeof h);
    p += sizeof h;
    memcpy(p, &s->v, sizeof s->v);
    p += sizeof s->v;
    if (s->state_len)
        memcpy(p, s->state, (size_t)s->state_len * sizeof(double));
    p += (size_t)s->state_len * sizeof(double);
    const uint64_t sum = fnv1a(out, (size_t)(p - out));
    memcpy(p, &sum, sizeof sum);
    return ST_OK;
}

/* A snapshot from serialized bytes; NULL (logged) for anything that is not
   a state of this FMU. */
static Snapshot *glue_deserialize(Instance *in, const unsigned char *bytes, size_t size)
{
    wire_header h;
    const char *problem = NULL;
    if (!bytes || size < sizeof h + sizeof(glue_values) + sizeof(uint64_t)) {
        problem = "too short";
    } else {
        memcpy(&h, bytes, sizeof h);
        uint64_t sum;
        memcpy(&sum, bytes + size - sizeof sum, sizeof sum);
        if (memcmp(h.magic, MAGIC, 8) != 0 || h.format != FORMAT)
            problem = "not a drakesync native FMU state";
        else if (h.n_vars != DS_N_VARS || h.values_bytes != sizeof(glue_values)
                 || h.token != fnv1a((const unsigned char *)DS_TOKEN, strlen(DS_TOKEN)))
            problem = "a state of another FMU";
        else if (h.state_len < 0 || (size_t)h.state_len != (size - sizeof h - sizeof(glue_values)
                                                             - sizeof sum) / sizeof(double)
                 || size != sizeof h + sizeof(glue_values) + (size_t)h.state_len * sizeof(double)
                            + sizeof sum)
            problem = "its length does not match its header";
        else if (sum != fnv1a(bytes, size - sizeof sum))
            problem = "checksum mismatch (corrupt)";
    }
    Snapshot *s = problem ? NULL : calloc(1, sizeof(Snapshot));
    if (s) {
        memcpy(&s->v, bytes + sizeof h, sizeof s->v);
        s->state_len = h.state_len;
        s->state = h.state_len ? malloc((size_t)h.state_len * sizeof(double)) : NULL;
        if (h.state_len && !s->state) {
            free(s);
            s = NULL;
            problem = "out of memory";
        } else if (h.state_len) {
            memcpy(s->state, bytes + sizeof h + sizeof s->v, (size_t)h.state_len * sizeof(double));
        }
        if (s && (s->v.phase < PHASE_INSTANTIATED || s->v.phase > PHASE_TERMINATED
                  || !memchr(s->v.model, 0, STRING_MAX) || !memchr(s->v.failed, 0, MESSAGE_MAX))) {
            snapshot_free(s);
            s = NULL;
            problem = "its fields are out of range";
        }
    }
    if (!s)
        say(in, ST_ERROR, "deserializeFMUstate: %zu bytes refused: %s", size,
            problem ? problem : "out of memory");
    return s;
}

/* A status function this FMU does not implement. */
static int glue_unsupported(Instance *in, const char *name)
{
    if (in)
        say(in, ST_ERROR, "%s is not supported by this FMU (co-simulation only)", name);
    return ST_ERROR;
}
