/* drakesync's native FMU: the FMI 2.0 co-simulation functions.

   This file is the translation unit: it includes the shared glue
   (glue_common.inc, which includes the engine and the scenario's data),
   then fmi2_api.inc, the FMI 2 functions the SSP parts share, and defines
   what only this FMU has: Boolean and String variables, FMU states.  The
   FMI 2 functions this FMU does not implement (model exchange, directional
   derivatives, input derivatives) are generated at export into
   fmi2_unsupported.inc: each logs and returns fmi2Error. */

#include "fmi2Functions.h"

#define GLUE_VR_BASE 0
#include "glue_common.inc"
#include "fmi2_api.inc"

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    EACH(c, nvr, glue_get_boolean(INSTANCE(c), vr[k], &value[k]));
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    EACH(c, nvr, glue_get_string(INSTANCE(c), vr[k], &value[k]));
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    EACH(c, nvr, glue_set_boolean(INSTANCE(c), vr[k], value[k]));
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    EACH(c, nvr, glue_set_string(INSTANCE(c), vr[k], value[k]));
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    CHECK(c && FMUstate);
    return (fmi2Status)glue_get_state(INSTANCE(c), (Snapshot **)FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    CHECK(c);
    return (fmi2Status)glue_set_state(INSTANCE(c), FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    CHECK(c && FMUstate);
    snapshot_free(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    CHECK(c && size);
    return (fmi2Status)glue_serialized_size(FMUstate, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size)
{
    CHECK(c);
    return (fmi2Status)glue_serialize(INSTANCE(c), FMUstate, (unsigned char *)serializedState, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    CHECK(c && FMUstate);
    Snapshot *s = glue_deserialize(INSTANCE(c), (const unsigned char *)serializedState, size);
    if (!s)
        return fmi2Error;
    snapshot_free(*FMUstate);
    *FMUstate = s;
    return fmi2OK;
}

#include "fmi2_unsupported.inc"
