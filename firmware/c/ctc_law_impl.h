/* The computed-torque law, single source (firmware/ctc.py make_ctc_law, line by line): included by the
 * bodies of the controllers that run it (ctc_impl.h, ctc_nn_impl.h), i.e. once per arithmetic macro set.
 * The task's hook BOARD_TASK_HOOK_INVERSE_DYNAMICS (board header) on the task's data compiled in: a board
 * whose task has no inverse dynamics leaves these controllers out (their run functions undefined; the
 * Python firmware refuses them there too). */
#include "ctrl_parts_impl.h"
#include "tasks.h"

#ifdef BOARD_TASK_HOOK_INVERSE_DYNAMICS
#ifndef CTC_LAW_TASK_DATA
#define CTC_LAW_TASK_DATA
/* The chip's copy of the task's data (its nominal model), as the Python law captures it. */
static const float ctc_law_task_data[BOARD_TASK_N_DATA] = BOARD_TASK_DATA_INIT;
#endif

#define CTC_SH_P (Q_ERR + Q_GAIN - Q_ACC)
#define CTC_SH_D (Q_RATE + Q_GAIN - Q_ACC)

/* e = q_d - q_m, rate estimate, v = qdd_d + kd e_dot + kp e, tau = inverse_dynamics(q_m, qd_m, v) (float32),
 * out = tau (Q20 N m). npj / ngj: a joint's state / gain block; x_rate / g_filter: the rate estimator's
 * state (QPREV, QD, PRIMED) and filter coefficients (FA, FB) inside them. */
static inline void A_SFX(ctc_law)(A_STO *cs, const A_STO *gains, const A_STO *ref, const A_STO *qm,
                                  A_STO *out, const A_REG *kp, const A_REG *kd, int32_t npj, int32_t ngj,
                                  int32_t x_rate, int32_t g_filter)
{
    float q_f[BOARD_N_JOINTS], qd_f[BOARD_N_JOINTS], v_f[BOARD_N_JOINTS], tau[BOARD_N_JOINTS];
    int32_t j, primed;
    for (j = 0; j < BOARD_N_JOINTS; j++) {
        const A_REG q = A_LOAD(qm, j);
        const A_REG e = A_SUBS(A_LOAD(ref, REF_INDEX(RQ_Q, j)), q);
        const A_REG qd = A_SFX(ctrl_error_filter)(cs + j * npj, gains + j * ngj, x_rate, x_rate + 1,
                                                  x_rate + 2, g_filter, g_filter + 1, q, &primed);
        const A_REG e_dot = A_SUBS(A_LOAD(ref, REF_INDEX(RQ_QD, j)), qd);
        const A_REG v = A_ADDS(A_ADDS(A_LOAD(ref, REF_INDEX(RQ_QDD, j)), A_RSMPY(e_dot, kd[j], CTC_SH_D)),
                               A_RSMPY(e, kp[j], CTC_SH_P));
        q_f[j] = A_TO_F32(q, Q_ANGLE);
        qd_f[j] = A_TO_F32(qd, Q_RATE);
        v_f[j] = A_TO_F32(v, Q_ACC);
    }
    BOARD_TASK_HOOK_INVERSE_DYNAMICS(ctc_law_task_data, BOARD_N_JOINTS, q_f, qd_f, v_f, tau);
    for (j = 0; j < BOARD_N_JOINTS; j++) {
        A_STORE(out, j, A_FROM_F32(tau[j], Q_VOLT));
    }
}

#undef CTC_SH_P
#undef CTC_SH_D
#endif /* BOARD_TASK_HOOK_INVERSE_DYNAMICS */
