/* The control ISR (one call = one 1 ms period), generic over the controller; bit-identical to
 * firmware/isr.py (see there for the sequence, the state layout and the fault handling). */
#ifndef DSPTWIN_ISR_H
#define DSPTWIN_ISR_H

#include <stdint.h>

#define REF_Q1 0
#define REF_Q2 1
#define REF_QD1 2
#define REF_QD2 3
#define REF_QDD1 4
#define REF_QDD2 5
#define REF_FF1 6
#define REF_FF2 7
#define REF_TAU1 8
#define REF_TAU2 9
#define QM_Q1 10
#define QM_Q2 11
#define OUT_V1 12
#define OUT_V2 13
#define N_REF 10
#define N_ISR 14

#define SYS_K 0
#define SYS_STATE 1
#define SYS_FAULT 2
#define SYS_MISS 3
#define SYS_OVERRUN 4
#define SYS_CLEAR 5
#define SYS_C1 6
#define SYS_C2 7
#define SYS_CLEAR_REFUSED 8
#define SYS_SAFE 9
#define N_SYS 10
#define STATE_RUN 1
#define STATE_FAULT 2
#define FAULT_WATCHDOG 1
#define FAULT_RANGE 2
#define FAULT_NONFINITE 4
#define WATCHDOG_TICKS 20
#define N_PWM 5
#define PWM_CMP1 0
#define PWM_DIR1 1
#define PWM_CMP2 2
#define PWM_DIR2 3
#define PWM_DRIVE 4
#define N_DBG 8
#define DBG_Q_DES1 0
#define DBG_Q_DES2 1
#define DBG_Q_MEAS1 2
#define DBG_Q_MEAS2 3
#define DBG_V1 4
#define DBG_V2 5
#define DBG_FAULT 6
#define DBG_STATE 7
/* Driver states (hardware/driver.py): pwm[4] and the sys[SYS_SAFE] configuration register. */
#define DRIVE_COAST 0
#define DRIVE_ON 1
#define DRIVE_BRAKE 2

/* Controller step: (own state, gains, ref[N_REF], qm[2], out[2]); its reset state is all zeros. */
typedef void (*ctrl_step_iq_fn)(int32_t *cs, const int32_t *gains, const int32_t *ref, const int32_t *qm,
                                int32_t *out);
typedef void (*ctrl_step_f32_fn)(float *cs, const float *gains, const float *ref, const float *qm, float *out);

/* ctrl has N_ISR + n_ctrl elements; pwm = (cmp1, dir1, cmp2, dir2, drive); dbg = (qd1, qd2, qm1, qm2, v1,
 * v2, fault_flags, state); model = the firmware model data (model.h layout). sys[SYS_SAFE] is set at power-up
 * (DRIVE_BRAKE or DRIVE_COAST): the driver state while a fault is latched. */
void isr_run_iq(int64_t *sys, int32_t *ctrl, int32_t n_ctrl, const int32_t *gains, int64_t qposcnt1,
                int64_t qposcnt2, int32_t rx_ok, int64_t *pwm, float *dbg, ctrl_step_iq_fn step,
                const float *model);
void isr_run_f32(int64_t *sys, float *ctrl, int32_t n_ctrl, const float *gains, int64_t qposcnt1,
                 int64_t qposcnt2, int32_t rx_ok, int64_t *pwm, float *dbg, ctrl_step_f32_fn step,
                 const float *model);
/* Many periods at once (a recorded input trace): arrays of n_ticks; pwm/dbg get N_PWM/N_DBG values per
 * tick. */
void isr_run_trace_iq(int64_t *sys, int32_t *ctrl, int32_t n_ctrl, const int32_t *gains, int64_t n_ticks,
                      const int64_t *qposcnt1, const int64_t *qposcnt2, const int32_t *rx_ok, int64_t *pwm,
                      float *dbg, ctrl_step_iq_fn step, const float *model);
void isr_run_trace_f32(int64_t *sys, float *ctrl, int32_t n_ctrl, const float *gains, int64_t n_ticks,
                       const int64_t *qposcnt1, const int64_t *qposcnt2, const int32_t *rx_ok, int64_t *pwm,
                       float *dbg, ctrl_step_f32_fn step, const float *model);

#endif
