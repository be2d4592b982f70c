/* Single-source CTC body: included by ctc.c once per arithmetic macro set (arith_iq.h / arith_f32.h).
 * Mirrors firmware/ctc.py make_ctc_step line by line; the law is ctc_law_impl.h. Left out of a build whose
 * board's task has no inverse dynamics (BOARD_TASK_HOOK_INVERSE_DYNAMICS). */
#include "ctc_law_impl.h"

#ifdef BOARD_TASK_HOOK_INVERSE_DYNAMICS
void A_SFX(ctc_run)(A_STO *cs, const A_STO *gains, const A_STO *ref, const A_STO *qm, A_STO *out)
{
    A_REG kp[CTC_N_JOINTS], kd[CTC_N_JOINTS];
    int32_t j;
    for (j = 0; j < CTC_N_JOINTS; j++) {
        kp[j] = A_LOAD(gains, j * CTC_NGJ + CTC_G_KP);
        kd[j] = A_LOAD(gains, j * CTC_NGJ + CTC_G_KD);
    }
    A_SFX(ctc_law)(cs, gains, ref, qm, out, kp, kd, CTC_NPJ, CTC_NGJ, CTC_X_QPREV, CTC_G_FA);
}

void A_SFX(ctc_reset)(A_SFX(CTC_STRUCT) *p) { A_SFX(ctrl_zero)(p->x, CTC_N_STATE); }

void A_SFX(ctc_init)(A_SFX(CTC_STRUCT) *p) { A_SFX(ctc_reset)(p); }
#endif
