/* Nominal model the chip carries (float32): arm inverse dynamics and computed-torque feed-forward.
 * Bit-identical to firmware/model.py; the parameter array has the layout of model.MODEL. */
#ifndef DSPTWIN_MODEL_H
#define DSPTWIN_MODEL_H

#include <stdint.h>

#define P_L1 0
#define P_L2 1
#define P_M1 2
#define P_M2 3
#define P_C1X 4
#define P_C1Y 5
#define P_C2X 6
#define P_C2Y 7
#define P_I1 8
#define P_I2 9
#define P_G 10
#define P_JM1 11
#define P_JM2 12
#define P_RA1 13
#define P_RA2 14
#define P_LA1 15
#define P_LA2 16
#define P_KM1 17
#define P_KM2 18
#define P_KB1 19
#define P_KB2 20
#define P_BM1 21
#define P_BM2 22
#define P_N1 23
#define P_N2 24
#define N_MODEL 25

void model_inverse_dynamics(const float *p, float q1, float q2, float qd1, float qd2, float qdd1, float qdd2,
                            float *tau1, float *tau2);
float model_motor_voltage(const float *p, int32_t j, float qd, float qdd, float tau);
/* out = (v1, v2, tau1, tau2) */
void model_feedforward(const float *p, float q1, float q2, float qd1, float qd2, float qdd1, float qdd2,
                       float *out);

#endif
