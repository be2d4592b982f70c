/* ctc: the single-source body ctc_impl.h instantiated for IQ and float32.
 * Generated from its ControllerSpec by `python -m firmware.generated`: do not edit by hand. */
#include "ctc_layout.h"

#include "isr.h"
#include "qformats.h"

#define CTC_STRUCT_iq CTC_IQ
#define CTC_STRUCT_f32 CTC_F32

#include "arith_iq.h"
#include "ctc_impl.h"
#include "arith_undef.h"

#include "arith_f32.h"
#include "ctc_impl.h"
#include "arith_undef.h"
