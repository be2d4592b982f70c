/* eQEP and ePWM conversions; bit-identical to firmware/peripherals.py (see there for the semantics).
 * TBCLK = 150 MHz, up-down count, TBPRD = 3750 -> 20 kHz, duty = CMPA / TBPRD. */
#ifndef DSPTWIN_PERIPHERALS_H
#define DSPTWIN_PERIPHERALS_H

#include <stdint.h>

#define PWM_TBPRD 3750
#define PWM_K_Q16 10240000       /* TBPRD / 24 V = 156.25 in Q16 */
#define PWM_K_F32 156.25f
#define QEP_K1 1428100321        /* rad per count of joint 1 in Q(24 + QEP_S1) */
#define QEP_S1 24
#define QEP_K2 1518979433        /* rad per count of joint 2 in Q(24 + QEP_S2) */
#define QEP_S2 23
#define QEP_LIMIT1 1238400       /* |counts| of the 2 pi joint-angle limit */
#define QEP_LIMIT2 582153
#define QEP_RPC1_F32 0x1.547c54p-18f
#define QEP_RPC2_F32 0x1.6a2726p-17f

int64_t qep_counts(int64_t qposcnt);
int32_t qep_in_range(int32_t j, int64_t counts);
int64_t qep_angle_iq(int32_t j, int64_t counts);
float qep_angle_f32(int32_t j, int64_t counts);
void pwm_from_volts_iq(int64_t v, int64_t *cmp, int64_t *dir);
void pwm_from_volts_f32(float v, int64_t *cmp, int64_t *dir);
/* The constants above, for the tests: K1, S1, K2, S2, LIMIT1, LIMIT2, TBPRD, K_Q16. */
void periph_constants(int64_t *out);
void periph_constants_f32(float *out);

#endif
