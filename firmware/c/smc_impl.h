/* Single-source SMC body: included by smc.c once per arithmetic macro set (arith_iq.h / arith_f32.h).
 * Mirrors firmware/smc.py make_smc_step line by line; error filter from ctrl_parts_impl.h. */
#include "ctrl_parts_impl.h"

#define SH_S (Q_ERR + Q_GAIN - Q_RATE)
#define SH_PHI (Q_RATE + Q_GAIN - SMC_Q_R)
#define SH_K (Q_VOLT + SMC_Q_R - Q_VOLT)
#define SH_C (Q_COEF + Q_RATE - Q_VOLT)
#define SH_T (Q_COEF + Q_TORQUE - Q_VOLT)

/* The output limit: the board's bridge supply (make_smc_step's v_limit). A board whose joints' full scales
 * differ has none: the SMC is left out of its build, as the PID (pid_impl.h). */
#ifdef BOARD_CTRL_V_LIMIT
void A_SFX(smc_run)(A_STO *cs, const A_STO *gains, const A_STO *ref, const A_STO *qm, A_STO *out)
{
    const A_REG vmax = A_CONST(BOARD_CTRL_V_LIMIT, Q_VOLT);
    const A_REG vmin = A_CONST(-BOARD_CTRL_V_LIMIT, Q_VOLT);
    const A_REG rmax = A_CONST(1.0, SMC_Q_R);
    const A_REG rmin = A_CONST(-1.0, SMC_Q_R);
    const A_REG zero = A_CONST(0.0, 0);
    int32_t j;
    for (j = 0; j < SMC_N_JOINTS; j++) {
        A_STO *xs = cs + j * SMC_NPJ;
        const A_STO *gs = gains + j * SMC_NGJ;
        const A_REG e = A_SUBS(A_LOAD(ref, REF_INDEX(RQ_Q, j)), A_LOAD(qm, j));
        int32_t primed;
        const A_REG z2 = A_SFX(ctrl_error_filter)(xs, gs, SMC_X_EPREV, SMC_X_D, SMC_X_PRIMED, SMC_G_FA,
                                                  SMC_G_FB, e, &primed);
        A_REG sigma, k, inv_phi, uc, ueq;
        sigma = A_ADDS(A_RSMPY(e, A_LOAD(gs, SMC_G_S1), SH_S), z2);
        k = A_LOAD(gs, SMC_G_K);
        inv_phi = A_LOAD(gs, SMC_G_INVPHI);
        if (inv_phi == zero) {
            if (sigma > zero) {
                uc = k;
            } else if (sigma < zero) {
                uc = A_NEG(k);
            } else {
                uc = zero;
            }
        } else {
            uc = A_RSMPY(k, A_SAT(A_RSMPY(sigma, inv_phi, SH_PHI), rmin, rmax), SH_K);
        }
        ueq = A_ADDS(A_RSMPY(A_LOAD(gs, SMC_G_CACC), A_LOAD(ref, REF_INDEX(RQ_QDD, j)), SH_C),
                     A_RSMPY(A_LOAD(gs, SMC_G_CVEL), A_LOAD(ref, REF_INDEX(RQ_QD, j)), SH_C));
        ueq = A_ADDS(ueq, A_RSMPY(A_LOAD(gs, SMC_G_CTAU), A_LOAD(ref, REF_INDEX(RQ_TAU, j)), SH_T));
        ueq = A_ADDS(ueq, A_RSMPY(A_LOAD(gs, SMC_G_KZ), z2, SH_C));
        A_STORE(xs, SMC_X_SIG, sigma);
        A_STORE(xs, SMC_X_UC, uc);
        A_STORE(out, j, A_SAT(A_ADDS(ueq, uc), vmin, vmax));
    }
}

void A_SFX(smc_reset)(A_SFX(SMC_STRUCT) *p) { A_SFX(ctrl_zero)(p->x, SMC_N_STATE); }

void A_SFX(smc_init)(A_SFX(SMC_STRUCT) *p) { A_SFX(smc_reset)(p); }
#endif /* BOARD_CTRL_V_LIMIT */

#undef SH_S
#undef SH_PHI
#undef SH_K
#undef SH_C
#undef SH_T
