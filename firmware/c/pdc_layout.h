/* pdc: position-domain PID: master joint 1 PID in time, slaves PID in the master's angle (reference/peer-3r-position-domain.md section 2.4)
 * Layout of its state and gain arrays, generated from its ControllerSpec by `python -m
 * firmware.generated`: do not edit by hand (a test checks it is fresh). The state and the
 * gains are flat arrays of PDC_N_JOINTS blocks, one per joint of the board the
 * firmware is built for (board.h); pdc_run_* has the controller-step signature of the
 * ISR (isr.h). */
#ifndef DSPTWIN_PDC_LAYOUT_H
#define DSPTWIN_PDC_LAYOUT_H

#include <stdint.h>

#include "board.h"

#define PDC_N_JOINTS BOARD_N_JOINTS

/* State per joint (all zeros = reset). */
#define PDC_X_I 0 /* integrator [N m], Q20 */
#define PDC_X_PRIMED 1 /* 0 after a reset, 1 once the first call has filled the ring, Q0 */
#define PDC_X_PTR 2 /* ring index of the oldest angle, Q0 */
#define PDC_X_H0 3 /* ring of past measured angles [rad], entry 0, Q24 */
#define PDC_X_H1 4 /* ring of past measured angles [rad], entry 1, Q24 */
#define PDC_X_H2 5 /* ring of past measured angles [rad], entry 2, Q24 */
#define PDC_X_H3 6 /* ring of past measured angles [rad], entry 3, Q24 */
#define PDC_X_H4 7 /* ring of past measured angles [rad], entry 4, Q24 */
#define PDC_X_H5 8 /* ring of past measured angles [rad], entry 5, Q24 */
#define PDC_X_H6 9 /* ring of past measured angles [rad], entry 6, Q24 */
#define PDC_X_H7 10 /* ring of past measured angles [rad], entry 7, Q24 */
#define PDC_X_H8 11 /* ring of past measured angles [rad], entry 8, Q24 */
#define PDC_X_H9 12 /* ring of past measured angles [rad], entry 9, Q24 */
#define PDC_NPJ 13
#define PDC_N_STATE (PDC_N_JOINTS * PDC_NPJ)

/* Encoded gains per joint. */
#define PDC_G_KP 0 /* kp: kp [N m/rad], Q16 */
#define PDC_G_KD 1 /* kd: kd [N m s/rad master, N m slaves], Q16 */
#define PDC_G_KIDT 2 /* ki_dt: master: ki dt [N m/rad per tick]; slaves 0, Q24 */
#define PDC_G_KIQ 3 /* ki_q: slaves: ki [N m/rad^2]; master 0, Q16 */
#define PDC_G_HOLD 4 /* hold: bumpless-start flag 0/1: pre-load the integrator with G(q0) (option bumpless, ki > 0), Q0 */
#define PDC_G_M 5 /* rate_ticks: rate window M [periods], Q0 */
#define PDC_G_INVMDT 6 /* inv_mdt: 1 / (M dt) [1/s], Q16 */
#define PDC_G_EPSDQ 7 /* eps_dq: epsilon M dt: the smallest master increment over M periods [rad], Q24 */
#define PDC_NGJ 8
#define PDC_N_GAINS (PDC_N_JOINTS * PDC_NGJ)

typedef struct {
    int32_t x[PDC_N_STATE];
} PDC_IQ;

void pdc_init_iq(PDC_IQ *p);
void pdc_reset_iq(PDC_IQ *p);
void pdc_run_iq(int32_t *cs, const int32_t *gains, const int32_t *ref, const int32_t *qm,
                int32_t *out);

typedef struct {
    float x[PDC_N_STATE];
} PDC_F32;

void pdc_init_f32(PDC_F32 *p);
void pdc_reset_f32(PDC_F32 *p);
void pdc_run_f32(float *cs, const float *gains, const float *ref, const float *qm,
                 float *out);

#endif /* DSPTWIN_PDC_LAYOUT_H */
