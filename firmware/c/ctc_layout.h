/* ctc: computed-torque control through the task's inverse dynamics (peer study sec. 3)
 * Layout of its state and gain arrays, generated from its ControllerSpec by `python -m
 * firmware.generated`: do not edit by hand (a test checks it is fresh). The state and the
 * gains are flat arrays of CTC_N_JOINTS blocks, one per joint of the board the
 * firmware is built for (board.h); ctc_run_* has the controller-step signature of the
 * ISR (isr.h). */
#ifndef DSPTWIN_CTC_LAYOUT_H
#define DSPTWIN_CTC_LAYOUT_H

#include <stdint.h>

#include "board.h"

#define CTC_N_JOINTS BOARD_N_JOINTS

/* State per joint (all zeros = reset). */
#define CTC_X_QPREV 0 /* previous measured joint angle [rad], Q24 */
#define CTC_X_QD 1 /* estimated joint rate: filtered backward difference [rad/s], Q20 */
#define CTC_X_PRIMED 2 /* 0 after a reset, 1 once the first call has set QPREV, Q0 */
#define CTC_NPJ 3
#define CTC_N_STATE (CTC_N_JOINTS * CTC_NPJ)

/* Encoded gains per joint. */
#define CTC_G_KP 0 /* kp: kp [1/s^2], Q16 */
#define CTC_G_KD 1 /* kd: kd [1/s], Q16 */
#define CTC_G_FA 2 /* filter_a: derivative filter pole a, Q24 */
#define CTC_G_FB 3 /* filter_b: derivative filter gain b [1/s], Q16 */
#define CTC_NGJ 4
#define CTC_N_GAINS (CTC_N_JOINTS * CTC_NGJ)

typedef struct {
    int32_t x[CTC_N_STATE];
} CTC_IQ;

void ctc_init_iq(CTC_IQ *p);
void ctc_reset_iq(CTC_IQ *p);
void ctc_run_iq(int32_t *cs, const int32_t *gains, const int32_t *ref, const int32_t *qm,
                int32_t *out);

typedef struct {
    float x[CTC_N_STATE];
} CTC_F32;

void ctc_init_f32(CTC_F32 *p);
void ctc_reset_f32(CTC_F32 *p);
void ctc_run_f32(float *cs, const float *gains, const float *ref, const float *qm,
                 float *out);

#endif /* DSPTWIN_CTC_LAYOUT_H */
