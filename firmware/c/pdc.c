/* pdc: the single-source body pdc_impl.h instantiated for IQ and float32.
 * Generated from its ControllerSpec by `python -m firmware.generated`: do not edit by hand. */
#include "pdc_layout.h"

#include "isr.h"
#include "qformats.h"

#define PDC_STRUCT_iq PDC_IQ
#define PDC_STRUCT_f32 PDC_F32

#include "arith_iq.h"
#include "pdc_impl.h"
#include "arith_undef.h"

#include "arith_f32.h"
#include "pdc_impl.h"
#include "arith_undef.h"
