/* drakesync's SSP parts: the FMI 3.0 co-simulation functions of one robot
   FMU or of the network FMU of a composed network (drakesync/fmu/ssp).

   The same shared glue as ssp_fmi2.c (ssp_glue.inc), then fmi3_api.inc
   (drakesync/fmu/c: the FMI 3 functions the native FMU shares); value
   reference 0 is the independent variable `time`, the variable table
   starts at 1.  The FMI 3 functions these FMUs do not implement (model
   exchange, scheduled execution, clocks, event mode, FMU states, types
   other than Float64 and Int32) are generated at export into
   fmi3_unsupported.inc: each logs and returns fmi3Error (an instantiation
   function returns NULL). */

#include "fmi3Functions.h"

#define GLUE_VR_BASE 1
#include "ssp_glue.inc"
#include "fmi3_api.inc"

#include "fmi3_unsupported.inc"
