/* Single-source CTC-NN body: included by ctc_nn.c once per arithmetic macro set (arith_iq.h /
 * arith_f32.h). Mirrors firmware/ctc_nn.py make_ctc_nn_step line by line: the 3-10-6 network in float32
 * (f32_expf, bit-identical to firmware.f32math.expf), then the law of ctc_law_impl.h. Left out of a build
 * whose board's task has no inverse dynamics (BOARD_TASK_HOOK_INVERSE_DYNAMICS). */
#include "ctc_law_impl.h"
#include "f32math.h"

#ifdef BOARD_TASK_HOOK_INVERSE_DYNAMICS
#define CTC_NN_IN 3
#define CTC_NN_HIDDEN 10
#define CTC_NN_OUT 6

#ifndef CTC_NN_ACTIVATIONS
#define CTC_NN_ACTIVATIONS
static inline float ctc_nn_logsig(float x) { return 1.0f / (1.0f + f32_expf(-x)); }
static inline float ctc_nn_tansig(float x) { return 2.0f / (1.0f + f32_expf(-2.0f * x)) - 1.0f; }
#endif

void A_SFX(ctc_nn_run)(A_STO *cs, const A_STO *gains, const A_STO *ref, const A_STO *qm, A_STO *out)
{
    float x[CTC_NN_IN], h[CTC_NN_HIDDEN];
    A_REG kp[CTC_NN_N_JOINTS], kd[CTC_NN_N_JOINTS];
    int32_t i, j, k;
    for (j = 0; j < CTC_NN_IN; j++) {
        x[j] = A_TO_F32(A_SUBS(A_LOAD(ref, REF_INDEX(RQ_Q, j)), A_LOAD(qm, j)), Q_ERR);
    }
    for (i = 0; i < CTC_NN_HIDDEN; i++) {
        float acc = A_TO_F32(A_LOAD(gains, CTC_NN_B_B1 + i), Q_COEF);
        for (j = 0; j < CTC_NN_IN; j++) {
            acc = acc + A_TO_F32(A_LOAD(gains, CTC_NN_B_W1 + CTC_NN_IN * i + j), Q_COEF) * x[j];
        }
        h[i] = ctc_nn_tansig(acc);
    }
    for (k = 0; k < CTC_NN_OUT; k++) {
        float acc = A_TO_F32(A_LOAD(gains, CTC_NN_B_B2 + k), Q_COEF);
        A_REG gain;
        for (i = 0; i < CTC_NN_HIDDEN; i++) {
            acc = acc + A_TO_F32(A_LOAD(gains, CTC_NN_B_W2 + CTC_NN_HIDDEN * k + i), Q_COEF) * h[i];
        }
        gain = A_FROM_F32(A_TO_F32(A_LOAD(gains, CTC_NN_B_S + k), Q_GAIN) * ctc_nn_logsig(acc), Q_GAIN);
        if (k < CTC_NN_N_JOINTS) {
            kp[k] = gain;
        } else {
            kd[k - CTC_NN_N_JOINTS] = gain;
        }
    }
    A_SFX(ctc_law)(cs, gains, ref, qm, out, kp, kd, CTC_NN_NPJ, CTC_NN_NGJ, CTC_NN_X_QPREV, CTC_NN_G_FA);
}

void A_SFX(ctc_nn_reset)(A_SFX(CTC_NN_STRUCT) *p) { A_SFX(ctrl_zero)(p->x, CTC_NN_N_STATE); }

void A_SFX(ctc_nn_init)(A_SFX(CTC_NN_STRUCT) *p) { A_SFX(ctc_nn_reset)(p); }

#undef CTC_NN_IN
#undef CTC_NN_HIDDEN
#undef CTC_NN_OUT
#endif
