/* Single-source FLIC body: included by flic.c once per arithmetic macro set (arith_iq.h / arith_f32.h),
 * after defining A_SFX(flic_surf)(x, y). Mirrors firmware/flic.py make_flic_step line by line; filter and
 * integrator from ctrl_parts_impl.h. */
#include "ctrl_parts_impl.h"

#define SH_X (Q_ERR + Q_GAIN - FLIC_Q_X)
#define SH_Y (Q_RATE + Q_GAIN - Q_RATE)

/* The board's bridge supply (make_flic_step's v_limit): the output universe is scaled by V_s / 24 (not at
 * 24 V, the study's board), the output and the integrator limited to +-V_s. A board whose joints' full
 * scales differ has none: the FLIC is left out of its build, as the PID (pid_impl.h). */
#ifdef BOARD_CTRL_V_LIMIT
void A_SFX(flic_run)(A_STO *cs, const A_STO *gains, const A_STO *ref, const A_STO *qm, A_STO *out)
{
    const A_REG vmax = A_CONST(BOARD_CTRL_V_LIMIT, Q_VOLT);
    const A_REG vmin = A_CONST(-BOARD_CTRL_V_LIMIT, Q_VOLT);
    const int32_t scaled = BOARD_CTRL_V_LIMIT != V_LIMIT;
    const A_REG k_scale = A_CONST(BOARD_CTRL_V_LIMIT / V_LIMIT, FLIC_Q_SCALE);
    const A_REG xmax = A_CONST(1.0, FLIC_Q_X);
    const A_REG xmin = A_CONST(-1.0, FLIC_Q_X);
    const A_REG ymax = A_CONST(10.0, Q_RATE);
    const A_REG ymin = A_CONST(-10.0, Q_RATE);
    int32_t j;
    for (j = 0; j < FLIC_N_JOINTS; j++) {
        A_STO *xs = cs + j * FLIC_NPJ;
        const A_STO *gs = gains + j * FLIC_NGJ;
        const A_REG e = A_SUBS(A_LOAD(ref, REF_INDEX(RQ_Q, j)), A_LOAD(qm, j));
        int32_t primed;
        const A_REG d = A_SFX(ctrl_error_filter)(xs, gs, FLIC_X_EPREV, FLIC_X_D, FLIC_X_PRIMED, FLIC_G_FA,
                                                 FLIC_G_FB, e, &primed);
        const A_REG integ = A_SFX(ctrl_integ_load)(xs, FLIC_X_I, primed);
        const A_REG x = A_SAT(A_RSMPY(e, A_LOAD(gs, FLIC_G_FKP), SH_X), xmin, xmax);
        const A_REG y = A_SAT(A_RSMPY(d, A_LOAD(gs, FLIC_G_FKD), SH_Y), ymin, ymax);
        A_REG fuzzy = A_SFX(flic_surf)(x, y);
        if (scaled)
            fuzzy = A_RSMPY(fuzzy, k_scale, FLIC_Q_SCALE);
        const A_REG u = A_SFX(ctrl_feedforward)(gs, FLIC_G_FF, ref, REF_INDEX(RQ_FF, j),
                                                A_ADDS(fuzzy, integ));
        A_SFX(ctrl_integ_update)(xs, gs, FLIC_X_I, FLIC_G_FKIDT, integ, e, u, vmin, vmax);
        A_STORE(out, j, A_SAT(u, vmin, vmax));
    }
}

void A_SFX(flic_reset)(A_SFX(FLIC_STRUCT) *p) { A_SFX(ctrl_zero)(p->x, FLIC_N_STATE); }

void A_SFX(flic_init)(A_SFX(FLIC_STRUCT) *p) { A_SFX(flic_reset)(p); }
#endif /* BOARD_CTRL_V_LIMIT */

#undef SH_X
#undef SH_Y
