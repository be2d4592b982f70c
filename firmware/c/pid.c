/* pid: the single-source body pid_impl.h instantiated for IQ and float32.
 * Generated from its ControllerSpec by `python -m firmware.generated`: do not edit by hand. */
#include "pid_layout.h"

#include "isr.h"
#include "qformats.h"

#define PID_STRUCT_iq PID_IQ
#define PID_STRUCT_f32 PID_F32

#include "arith_iq.h"
#include "pid_impl.h"
#include "arith_undef.h"

#include "arith_f32.h"
#include "pid_impl.h"
#include "arith_undef.h"
