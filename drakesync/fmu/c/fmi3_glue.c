/* drakesync's native FMU: the FMI 3.0 co-simulation functions.

   The same shared glue as fmi2_glue.c, then fmi3_api.inc (the FMI 3
   functions the SSP parts share); value reference 0 is the independent
   variable `time`, the variable table starts at 1.  This file defines what
   only this FMU has: Boolean and String variables, FMU states.  The FMI 3
   functions this FMU does not implement (model exchange, scheduled
   execution, clocks, event mode, integers other than Int32, binary
   variables, derivatives) are generated at export into
   fmi3_unsupported.inc: each logs and returns fmi3Error (an instantiation
   function returns NULL). */

#include "fmi3Functions.h"

#define GLUE_VR_BASE 1
#include "glue_common.inc"
#include "fmi3_api.inc"

static int get_boolean3(Instance *in, unsigned vr, fmi3Boolean *value)
{
    int v = 0;
    const int st = glue_get_boolean(in, vr, &v);
    *value = v != 0;
    return st;
}

fmi3Status fmi3GetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Boolean values[], size_t nValues)
{
    (void)nValues;
    EACH(c, nvr, get_boolean3(INSTANCE(c), vr[k], &values[k]));
}

fmi3Status fmi3SetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Boolean values[], size_t nValues)
{
    (void)nValues;
    EACH(c, nvr, glue_set_boolean(INSTANCE(c), vr[k], values[k]));
}

fmi3Status fmi3GetString(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                         fmi3String values[], size_t nValues)
{
    (void)nValues;
    EACH(c, nvr, glue_get_string(INSTANCE(c), vr[k], &values[k]));
}

fmi3Status fmi3SetString(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                         const fmi3String values[], size_t nValues)
{
    (void)nValues;
    EACH(c, nvr, glue_set_string(INSTANCE(c), vr[k], values[k]));
}

fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *FMUState)
{
    CHECK(c && FMUState);
    return (fmi3Status)glue_get_state(INSTANCE(c), (Snapshot **)FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState FMUState)
{
    CHECK(c);
    return (fmi3Status)glue_set_state(INSTANCE(c), FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *FMUState)
{
    CHECK(c && FMUState);
    snapshot_free(*FMUState);
    *FMUState = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState FMUState, size_t *size)
{
    CHECK(c && size);
    return (fmi3Status)glue_serialized_size(FMUState, size);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size)
{
    CHECK(c);
    return (fmi3Status)glue_serialize(INSTANCE(c), FMUState, serializedState, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState)
{
    CHECK(c && FMUState);
    Snapshot *s = glue_deserialize(INSTANCE(c), serializedState, size);
    if (!s)
        return fmi3Error;
    snapshot_free(*FMUState);
    *FMUState = s;
    return fmi3OK;
}

#include "fmi3_unsupported.inc"
