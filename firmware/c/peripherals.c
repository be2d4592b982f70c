/* eQEP and ePWM conversions: see peripherals.h. */
#include "peripherals.h"

#include "iqmath.h"

int64_t qep_counts(int64_t qposcnt) { return iq_wrap32(qposcnt & (int64_t)0xFFFFFFFF); }

int32_t qep_in_range(int32_t j, int64_t counts)
{
    const int64_t lim = j == 0 ? QEP_LIMIT1 : QEP_LIMIT2;
    return counts <= lim && counts >= -lim;
}

int64_t qep_angle_iq(int32_t j, int64_t counts)
{
    if (j == 0) {
        return iq_mpy(counts, QEP_K1, QEP_S1);
    }
    return iq_mpy(counts, QEP_K2, QEP_S2);
}

float qep_angle_f32(int32_t j, int64_t counts)
{
    if (j == 0) {
        return (float)counts * QEP_RPC1_F32;
    }
    return (float)counts * QEP_RPC2_F32;
}

void pwm_from_volts_iq(int64_t v, int64_t *cmp, int64_t *dir)
{
    const int64_t mag = v >= 0 ? v : -v;
    int64_t c = iq_rmpy(mag, PWM_K_Q16, 20 + 16);
    *cmp = c < PWM_TBPRD ? c : PWM_TBPRD;
    *dir = v > 0 ? 1 : 0;
}

void pwm_from_volts_f32(float v, int64_t *cmp, int64_t *dir)
{
    float mag = v >= 0.0f ? v : -v;
    int64_t c;
    if (mag != mag) {
        mag = 0.0f;
    }
    mag = mag < 24.0f ? mag : 24.0f;
    c = (int64_t)(int32_t)(mag * PWM_K_F32 + 0.5f);
    *cmp = c < PWM_TBPRD ? c : PWM_TBPRD;
    *dir = v > 0.0f ? 1 : 0;
}

void periph_constants(int64_t *out)
{
    out[0] = QEP_K1;
    out[1] = QEP_S1;
    out[2] = QEP_K2;
    out[3] = QEP_S2;
    out[4] = QEP_LIMIT1;
    out[5] = QEP_LIMIT2;
    out[6] = PWM_TBPRD;
    out[7] = PWM_K_Q16;
}

void periph_constants_f32(float *out)
{
    out[0] = QEP_RPC1_F32;
    out[1] = QEP_RPC2_F32;
    out[2] = PWM_K_F32;
}
