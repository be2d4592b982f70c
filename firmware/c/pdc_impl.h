/* Single-source position-domain PID body: included by pdc.c once per arithmetic macro set (arith_iq.h /
 * arith_f32.h). Mirrors firmware/pdc.py make_pdc_step line by line. It calls the task's hook
 * "position_reference" (BOARD_TASK_HOOK_POSITION_REFERENCE, tasks.h) on the task data the chip carries
 * (BOARD_TASK_DATA_INIT): built only for a board whose task has that hook. */
#ifdef BOARD_TASK_HOOK_POSITION_REFERENCE
#include "ctrl_parts_impl.h"
#include "tasks.h"

#ifndef PDC_TASK_DATA_DEFINED
#define PDC_TASK_DATA_DEFINED
static const float pdc_task_data[BOARD_TASK_N_DATA] = BOARD_TASK_DATA_INIT;
#endif

#define SH_P (Q_ERR + Q_GAIN - Q_VOLT)
#define SH_D (Q_RATE + Q_GAIN - Q_VOLT)
#define SH_I (Q_ERR + Q_COEF - Q_VOLT)
#define Q_EDQ 30
#define SH_EDQ (Q_ERR + Q_ANGLE - Q_EDQ)
#define SH_IQ (Q_EDQ + Q_GAIN - Q_VOLT)
#define SH_R (Q_ANGLE + Q_GAIN - Q_RATE)
#ifndef BOARD_CTRL_V_LIMIT
#error "the board's joints have different full scales: the PDC needs one (BOARD_CTRL_V_LIMIT)"
#endif

/* (dq over M periods, dq over one period) of joint j's angle q; pushes q on the ring (filled, and the
 * integrator pre-loaded, on the first call after a reset). */
static void A_SFX(pdc_increments)(A_STO *xs, const A_STO *gs, A_REG q, int32_t j, A_REG *dq, A_REG *dq1)
{
    const A_REG zero = A_CONST(0.0, 0);
    const A_REG one = A_CONST(1.0, 0);
    const A_REG vmax = A_CONST(BOARD_CTRL_V_LIMIT, Q_VOLT);
    const A_REG vmin = A_CONST(-BOARD_CTRL_V_LIMIT, Q_VOLT);
    const int64_t m = (int64_t)A_LOAD(gs, PDC_G_M);
    int64_t ptr, last, h;
    if (A_LOAD(xs, PDC_X_PRIMED) == zero) {
        const A_REG hold = A_FROM_F32(pdc_task_data[TASK_C_HOLD + j], Q_VOLT);
        for (h = 0; h < m; h++) {
            A_STORE(xs, PDC_X_H0 + h, q);
        }
        A_STORE(xs, PDC_X_PTR, zero);
        A_STORE(xs, PDC_X_PRIMED, one);
        A_STORE(xs, PDC_X_I, A_LOAD(gs, PDC_G_HOLD) != zero ? A_SAT(hold, vmin, vmax) : zero);
    }
    ptr = (int64_t)A_LOAD(xs, PDC_X_PTR);
    last = (ptr + m - 1) % m;
    *dq = A_SUBS(q, A_LOAD(xs, PDC_X_H0 + ptr));
    *dq1 = A_SUBS(q, A_LOAD(xs, PDC_X_H0 + last));
    A_STORE(xs, PDC_X_H0 + ptr, q);
    A_STORE(xs, PDC_X_PTR, (A_REG)((ptr + 1) % m));
}

static void A_SFX(pdc_integrate)(A_STO *xs, A_REG integ, A_REG inc, A_REG e, A_REG u)
{
    const A_REG zero = A_CONST(0.0, 0);
    const A_REG vmax = A_CONST(BOARD_CTRL_V_LIMIT, Q_VOLT);
    const A_REG vmin = A_CONST(-BOARD_CTRL_V_LIMIT, Q_VOLT);
    if (!((u >= vmax && e > zero) || (u <= vmin && e < zero))) {
        integ = A_SAT(A_ADDS(integ, inc), vmin, vmax);
    }
    A_STORE(xs, PDC_X_I, integ);
}

void A_SFX(pdc_run)(A_STO *cs, const A_STO *gains, const A_STO *ref, const A_STO *qm, A_STO *out)
{
    const A_REG zero = A_CONST(0.0, 0);
    const A_REG vmax = A_CONST(BOARD_CTRL_V_LIMIT, Q_VOLT);
    const A_REG vmin = A_CONST(-BOARD_CTRL_V_LIMIT, Q_VOLT);
    const A_REG q1 = A_LOAD(qm, 0);
    A_REG dqm, dqm1, e, ed, integ, u, eps, den;
    float pr[4];
    int32_t j;
    A_SFX(pdc_increments)(cs, gains, q1, 0, &dqm, &dqm1);
    /* master: time-domain PID */
    e = A_SUBS(A_LOAD(ref, REF_INDEX(RQ_Q, 0)), q1);
    ed = A_SUBS(A_LOAD(ref, REF_INDEX(RQ_QD, 0)), A_RSMPY(dqm, A_LOAD(gains, PDC_G_INVMDT), SH_R));
    integ = A_LOAD(cs, PDC_X_I);
    u = A_ADDS(A_ADDS(A_RSMPY(e, A_LOAD(gains, PDC_G_KP), SH_P), A_RSMPY(ed, A_LOAD(gains, PDC_G_KD), SH_D)),
               integ);
    A_SFX(pdc_integrate)(cs, integ, A_RSMPY(e, A_LOAD(gains, PDC_G_KIDT), SH_I), e, u);
    A_STORE(out, 0, A_SAT(u, vmin, vmax));
    /* slaves: position-domain PID at the measured master angle */
    BOARD_TASK_HOOK_POSITION_REFERENCE(pdc_task_data, A_TO_F32(q1, Q_ANGLE), pr);
    eps = A_LOAD(gains, PDC_G_EPSDQ);
    den = dqm;
    if (den >= zero) {
        if (den < eps) {
            den = eps;
        }
    } else if (den > -eps) {
        den = -eps;
    }
    for (j = 1; j < PDC_N_JOINTS; j++) {
        A_STO *xs = cs + j * PDC_NPJ;
        const A_STO *gs = gains + j * PDC_NGJ;
        const A_REG qj = A_LOAD(qm, j);
        A_REG dqj, dqj1, ep, inc;
        A_SFX(pdc_increments)(xs, gs, qj, j, &dqj, &dqj1);
        (void)dqj1;
        e = A_SUBS(A_FROM_F32(pr[j - 1], Q_ANGLE), qj);
        ep = A_SUBS(A_FROM_F32(pr[1 + j], Q_RATE), A_DIV(dqj, den, Q_RATE));
        integ = A_LOAD(xs, PDC_X_I);
        u = A_ADDS(A_ADDS(A_RSMPY(e, A_LOAD(gs, PDC_G_KP), SH_P), A_RSMPY(ep, A_LOAD(gs, PDC_G_KD), SH_D)),
                   integ);
        inc = A_RSMPY(A_RSMPY(e, dqm1, SH_EDQ), A_LOAD(gs, PDC_G_KIQ), SH_IQ);
        A_SFX(pdc_integrate)(xs, integ, inc, e, u);
        A_STORE(out, j, A_SAT(u, vmin, vmax));
    }
}

void A_SFX(pdc_reset)(A_SFX(PDC_STRUCT) *p) { A_SFX(ctrl_zero)(p->x, PDC_N_STATE); }

void A_SFX(pdc_init)(A_SFX(PDC_STRUCT) *p) { A_SFX(pdc_reset)(p); }

#undef SH_P
#undef SH_D
#undef SH_I
#undef Q_EDQ
#undef SH_EDQ
#undef SH_IQ
#undef SH_R
#endif /* BOARD_TASK_HOOK_POSITION_REFERENCE */
