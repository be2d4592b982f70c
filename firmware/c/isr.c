/* ISR: the single-source body isr_impl.h instantiated for IQ and float32. */
#include "isr.h"

#include "model.h"
#include "peripherals.h"
#include "qformats.h"
#include "trajectory.h"

#define ctrl_step_iq ctrl_step_iq_fn
#define ctrl_step_f32 ctrl_step_f32_fn

#include "arith_iq.h"
#define A_QEP_ANGLE(j, c) qep_angle_iq((j), (c))
#define A_PWM(v, c, d) pwm_from_volts_iq((v), (c), (d))
#include "isr_impl.h"
#undef A_QEP_ANGLE
#undef A_PWM
#include "arith_undef.h"

#include "arith_f32.h"
#define A_QEP_ANGLE(j, c) qep_angle_f32((j), (c))
#define A_PWM(v, c, d) pwm_from_volts_f32((v), (c), (d))
#include "isr_impl.h"
#undef A_QEP_ANGLE
#undef A_PWM
#include "arith_undef.h"
