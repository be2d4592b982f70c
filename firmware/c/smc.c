/* smc: the single-source body smc_impl.h instantiated for IQ and float32.
 * Generated from its ControllerSpec by `python -m firmware.generated`: do not edit by hand. */
#include "smc_layout.h"

#include "isr.h"
#include "qformats.h"

#define SMC_STRUCT_iq SMC_IQ
#define SMC_STRUCT_f32 SMC_F32

#include "arith_iq.h"
#include "smc_impl.h"
#include "arith_undef.h"

#include "arith_f32.h"
#include "smc_impl.h"
#include "arith_undef.h"
