/* flic: fuzzy logic (Mamdani, centroid) plus integral + computed-torque feed-forward
 * Layout of its state and gain arrays, generated from its ControllerSpec by `python -m
 * firmware.generated`: do not edit by hand (a test checks it is fresh). The state and the
 * gains are flat arrays of FLIC_N_JOINTS blocks, one per joint of the board the
 * firmware is built for (board.h); flic_run_* has the controller-step signature of the
 * ISR (isr.h). */
#ifndef DSPTWIN_FLIC_LAYOUT_H
#define DSPTWIN_FLIC_LAYOUT_H

#include <stdint.h>

#include "board.h"

#define FLIC_N_JOINTS BOARD_N_JOINTS

/* State per joint (all zeros = reset). */
#define FLIC_X_I 0 /* integrator [V], Q20 */
#define FLIC_X_EPREV 1 /* previous joint error [rad], Q24 */
#define FLIC_X_D 2 /* filtered de/dt [rad/s], Q20 */
#define FLIC_X_PRIMED 3 /* 0 after a reset, 1 once the first call has set EPREV, Q0 */
#define FLIC_NPJ 4
#define FLIC_N_STATE (FLIC_N_JOINTS * FLIC_NPJ)

/* Encoded gains per joint. */
#define FLIC_G_FKP 0 /* fkp: fK_p [1/rad], Q16 */
#define FLIC_G_FKD 1 /* fkd: fK_d [1], Q16 */
#define FLIC_G_FKIDT 2 /* fki_dt: fK_i dt [V/rad per tick], Q24 */
#define FLIC_G_FA 3 /* filter_a: derivative filter pole a, Q24 */
#define FLIC_G_FB 4 /* filter_b: derivative filter gain b [1/s], Q16 */
#define FLIC_G_FF 5 /* feedforward: feed-forward flag 0/1 (the option feedforward), read at run time, Q0 */
#define FLIC_NGJ 6
#define FLIC_N_GAINS (FLIC_N_JOINTS * FLIC_NGJ)

#define FLIC_Q_X 24
#define FLIC_Q_SCALE 24

typedef struct {
    int32_t x[FLIC_N_STATE];
} FLIC_IQ;

void flic_init_iq(FLIC_IQ *p);
void flic_reset_iq(FLIC_IQ *p);
void flic_run_iq(int32_t *cs, const int32_t *gains, const int32_t *ref, const int32_t *qm,
                 int32_t *out);

typedef struct {
    float x[FLIC_N_STATE];
} FLIC_F32;

void flic_init_f32(FLIC_F32 *p);
void flic_reset_f32(FLIC_F32 *p);
void flic_run_f32(float *cs, const float *gains, const float *ref, const float *qm,
                  float *out);

#endif /* DSPTWIN_FLIC_LAYOUT_H */
