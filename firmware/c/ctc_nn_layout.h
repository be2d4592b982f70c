/* ctc_nn: computed-torque control, gains from a 3-10-6 network of the errors (peer study sec. 4)
 * Layout of its state and gain arrays, generated from its ControllerSpec by `python -m
 * firmware.generated`: do not edit by hand (a test checks it is fresh). The state and the
 * gains are flat arrays of CTC_NN_N_JOINTS blocks, one per joint of the board the
 * firmware is built for (board.h); ctc_nn_run_* has the controller-step signature of the
 * ISR (isr.h). */
#ifndef DSPTWIN_CTC_NN_LAYOUT_H
#define DSPTWIN_CTC_NN_LAYOUT_H

#include <stdint.h>

#include "board.h"

#define CTC_NN_N_JOINTS BOARD_N_JOINTS

/* State per joint (all zeros = reset). */
#define CTC_NN_X_QPREV 0 /* previous measured joint angle [rad], Q24 */
#define CTC_NN_X_QD 1 /* estimated joint rate: filtered backward difference [rad/s], Q20 */
#define CTC_NN_X_PRIMED 2 /* 0 after a reset, 1 once the first call has set QPREV, Q0 */
#define CTC_NN_NPJ 3
#define CTC_NN_N_STATE (CTC_NN_N_JOINTS * CTC_NN_NPJ)

/* Encoded gains per joint. */
#define CTC_NN_G_FA 0 /* filter_a: derivative filter pole a, Q24 */
#define CTC_NN_G_FB 1 /* filter_b: derivative filter gain b [1/s], Q16 */
#define CTC_NN_NGJ 2

/* Gain blocks, once per controller, after the joints' blocks. */
#define CTC_NN_B_W1 (CTC_NN_N_JOINTS * CTC_NN_NGJ) /* hidden-layer weights W1 (10 x 3), row by row, Q24 */
#define CTC_NN_B_W1_N 30
#define CTC_NN_B_B1 (CTC_NN_B_W1 + 30) /* hidden-layer biases b1, Q24 */
#define CTC_NN_B_B1_N 10
#define CTC_NN_B_W2 (CTC_NN_B_B1 + 10) /* output-layer weights W2 (6 x 10), row by row, Q24 */
#define CTC_NN_B_W2_N 60
#define CTC_NN_B_B2 (CTC_NN_B_W2 + 60) /* output-layer biases b2, Q24 */
#define CTC_NN_B_B2_N 6
#define CTC_NN_B_S (CTC_NN_B_B2 + 6) /* output scales: (Kp1, Kp2, Kp3, Kd1, Kd2, Kd3) = s * y, Q16 */
#define CTC_NN_B_S_N 6
#define CTC_NN_N_GAINS (CTC_NN_B_S + 6)

typedef struct {
    int32_t x[CTC_NN_N_STATE];
} CTC_NN_IQ;

void ctc_nn_init_iq(CTC_NN_IQ *p);
void ctc_nn_reset_iq(CTC_NN_IQ *p);
void ctc_nn_run_iq(int32_t *cs, const int32_t *gains, const int32_t *ref, const int32_t *qm,
                   int32_t *out);

typedef struct {
    float x[CTC_NN_N_STATE];
} CTC_NN_F32;

void ctc_nn_init_f32(CTC_NN_F32 *p);
void ctc_nn_reset_f32(CTC_NN_F32 *p);
void ctc_nn_run_f32(float *cs, const float *gains, const float *ref, const float *qm,
                    float *out);

#endif /* DSPTWIN_CTC_NN_LAYOUT_H */
