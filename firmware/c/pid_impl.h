/* Single-source PID body: included by pid.c once per arithmetic macro set (arith_iq.h / arith_f32.h).
 * Mirrors firmware/pid.py make_pid_step line by line; filter and integrator from ctrl_parts_impl.h. */
#include "ctrl_parts_impl.h"

#define SH_P (Q_ERR + Q_GAIN - Q_VOLT)
#define SH_D (Q_RATE + Q_GAIN - Q_VOLT)
/* The output and integrator limit: the board's bridge supply (make_pid_step's v_limit). A board whose
 * joints' full scales differ has none: the PID is left out of its build (pid_run_* undefined; the Python
 * firmware refuses the PID there too), the rest of the firmware builds. */
#ifdef BOARD_CTRL_V_LIMIT
#define PID_V_LIMIT BOARD_CTRL_V_LIMIT

void A_SFX(pid_run)(A_STO *cs, const A_STO *gains, const A_STO *ref, const A_STO *qm, A_STO *out)
{
    const A_REG vmax = A_CONST(PID_V_LIMIT, Q_VOLT);
    const A_REG vmin = A_CONST(-PID_V_LIMIT, Q_VOLT);
    int32_t j;
    for (j = 0; j < PID_N_JOINTS; j++) {
        A_STO *xs = cs + j * PID_NPJ;
        const A_STO *gs = gains + j * PID_NGJ;
        const A_REG e = A_SUBS(A_LOAD(ref, REF_INDEX(RQ_Q, j)), A_LOAD(qm, j));
        int32_t primed;
        const A_REG d = A_SFX(ctrl_error_filter)(xs, gs, PID_X_EPREV, PID_X_D, PID_X_PRIMED, PID_G_FA,
                                                 PID_G_FB, e, &primed);
        const A_REG integ = A_SFX(ctrl_integ_load)(xs, PID_X_I, primed);
        A_REG u = A_ADDS(A_RSMPY(e, A_LOAD(gs, PID_G_KP), SH_P), integ);
        u = A_ADDS(u, A_RSMPY(d, A_LOAD(gs, PID_G_KD), SH_D));
        u = A_SFX(ctrl_feedforward)(gs, PID_G_FF, ref, REF_INDEX(RQ_FF, j), u);
        A_SFX(ctrl_integ_update)(xs, gs, PID_X_I, PID_G_KIDT, integ, e, u, vmin, vmax);
        A_STORE(out, j, A_SAT(u, vmin, vmax));
    }
}

void A_SFX(pid_reset)(A_SFX(PID_STRUCT) *p) { A_SFX(ctrl_zero)(p->x, PID_N_STATE); }

void A_SFX(pid_init)(A_SFX(PID_STRUCT) *p) { A_SFX(pid_reset)(p); }

#undef PID_V_LIMIT
#endif /* BOARD_CTRL_V_LIMIT */
#undef SH_P
#undef SH_D
