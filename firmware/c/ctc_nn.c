/* ctc_nn: the single-source body ctc_nn_impl.h instantiated for IQ and float32.
 * Generated from its ControllerSpec by `python -m firmware.generated`: do not edit by hand. */
#include "ctc_nn_layout.h"

#include "isr.h"
#include "qformats.h"

#define CTC_NN_STRUCT_iq CTC_NN_IQ
#define CTC_NN_STRUCT_f32 CTC_NN_F32

#include "arith_iq.h"
#include "ctc_nn_impl.h"
#include "arith_undef.h"

#include "arith_f32.h"
#include "ctc_nn_impl.h"
#include "arith_undef.h"
