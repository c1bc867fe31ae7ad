/* drakesync's SSP parts: the FMI 2.0 co-simulation functions of one robot
   FMU or of the network FMU of a composed network (drakesync/fmu/ssp).

   This file is the one translation unit: it includes ssp_glue.inc (what
   FMI 2 and FMI 3 share; it says what the unit's files are), then
   fmi2_api.inc (drakesync/fmu/c: the FMI 2 functions the native FMU
   shares), and defines what differs: these FMUs have no Boolean or String
   variable.  The FMI 2 functions these FMUs do not implement (model
   exchange, FMU states, derivatives) are generated at export into
   fmi2_unsupported.inc: each logs and returns fmi2Error. */

#include "fmi2Functions.h"

#define GLUE_VR_BASE 0
#include "ssp_glue.inc"
#include "fmi2_api.inc"

/* A get or set of nvr variables of a type these FMUs have none of. */
static fmi2Status no_variables(fmi2Component c, size_t nvr, const char *what)
{
    CHECK(c);
    return nvr ? (fmi2Status)glue_unsupported(INSTANCE(c), what) : fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    (void)vr;
    (void)value;
    return no_variables(c, nvr, "a Boolean variable");
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    (void)vr;
    (void)value;
    return no_variables(c, nvr, "a Boolean variable");
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    (void)vr;
    (void)value;
    return no_variables(c, nvr, "a String variable");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    (void)vr;
    (void)value;
    return no_variables(c, nvr, "a String variable");
}

#include "fmi2_unsupported.inc"
