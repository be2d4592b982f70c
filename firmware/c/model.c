/* Nominal model: see model.h and firmware/model.py (same expressions, same evaluation order). */
#include "model.h"

#include "f32math.h"

void model_inverse_dynamics(const float *p, float q1, float q2, float qd1, float qd2, float qdd1, float qdd2,
                            float *tau1, float *tau2)
{
    const float l1 = p[P_L1], m1 = p[P_M1], m2 = p[P_M2], c1x = p[P_C1X], c1y = p[P_C1Y];
    const float c2x = p[P_C2X], c2y = p[P_C2Y], g = p[P_G];
    const float s1 = f32_sinf(q1), c1 = f32_cosf(q1), s2 = f32_sinf(q2), c2 = f32_cosf(q2);
    const float s12 = f32_sinf(q1 + q2), c12 = f32_cosf(q1 + q2);
    const float r2 = m2 * (c2x * c2x + c2y * c2y) + p[P_I2];
    const float k = m2 * l1 * (c2x * c2 - c2y * s2);
    const float m11 = p[P_I1] + m1 * (c1x * c1x + c1y * c1y) + r2 + m2 * l1 * l1 + 2.0f * k;
    const float m12 = r2 + k;
    const float m22 = r2;
    const float h = -(m2 * l1 * (c2x * s2 + c2y * c2));
    const float g1 = g * m1 * (c1x * c1 - c1y * s1) + g * m2 * (l1 * c1 + c2x * c12 - c2y * s12);
    const float g2 = g * m2 * (c2x * c12 - c2y * s12);
    *tau1 = m11 * qdd1 + m12 * qdd2 + h * (2.0f * qd1 * qd2 + qd2 * qd2) + g1;
    *tau2 = m12 * qdd1 + m22 * qdd2 - h * qd1 * qd1 + g2;
}

float model_motor_voltage(const float *p, int32_t j, float qd, float qdd, float tau)
{
    const float jm = p[P_JM1 + j], ra = p[P_RA1 + j], la = p[P_LA1 + j], km = p[P_KM1 + j];
    const float kb = p[P_KB1 + j], bm = p[P_BM1 + j], n = p[P_N1 + j];
    const float thd = n * qd;
    const float thdd = n * qdd;
    return (ra * jm / km) * thdd + (ra * bm / km) * thd + (ra / (n * km)) * tau + kb * thd + (la * bm / km) * thdd;
}

void model_feedforward(const float *p, float q1, float q2, float qd1, float qd2, float qdd1, float qdd2,
                       float *out)
{
    float tau1, tau2;
    model_inverse_dynamics(p, q1, q2, qd1, qd2, qdd1, qdd2, &tau1, &tau2);
    out[0] = model_motor_voltage(p, 0, qd1, qdd1, tau1);
    out[1] = model_motor_voltage(p, 1, qd2, qdd2, tau2);
    out[2] = tau1;
    out[3] = tau2;
}
