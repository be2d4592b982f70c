/* Single-source PID body: included by pid.c once per arithmetic macro set (arith_iq.h / arith_f32.h).
 * Mirrors firmware/pid.py make_pid_step line by line. */
#define SH_P (Q_ERR + Q_GAIN - Q_VOLT)
#define SH_I (Q_ERR + Q_COEF - Q_VOLT)
#define SH_D (Q_RATE + Q_GAIN - Q_VOLT)
#define SH_FA (Q_COEF)
#define SH_FB (Q_ERR + Q_GAIN - Q_RATE)

void A_SFX(pid_run)(A_STO *cs, const A_STO *gains, const A_STO *ref, const A_STO *qm, A_STO *out)
{
    const A_REG vmax = A_CONST(V_LIMIT, Q_VOLT);
    const A_REG vmin = A_CONST(-V_LIMIT, Q_VOLT);
    const A_REG zero = A_CONST(0.0, 0);
    const A_REG one = A_CONST(1.0, 0);
    int32_t j;
    for (j = 0; j < 2; j++) {
        const int32_t x = j * PID_NPJ;
        const int32_t g = j * PID_NGJ;
        const A_REG e = A_SUBS(A_LOAD(ref, REF_Q1 + j), A_LOAD(qm, j));
        A_REG e_prev, d, integ, u, v;
        if (A_LOAD(cs, x + PID_X_PRIMED) == zero) {
            e_prev = e;
            d = zero;
            integ = zero;
            A_STORE(cs, x + PID_X_PRIMED, one);
        } else {
            e_prev = A_LOAD(cs, x + PID_X_EPREV);
            d = A_LOAD(cs, x + PID_X_D);
            integ = A_LOAD(cs, x + PID_X_I);
        }
        d = A_ADDS(A_RSMPY(d, A_LOAD(gains, g + PID_G_FA), SH_FA),
                   A_RSMPY(A_SUBS(e, e_prev), A_LOAD(gains, g + PID_G_FB), SH_FB));
        u = A_ADDS(A_RSMPY(e, A_LOAD(gains, g + PID_G_KP), SH_P), integ);
        u = A_ADDS(u, A_RSMPY(d, A_LOAD(gains, g + PID_G_KD), SH_D));
        u = A_ADDS(u, A_LOAD(ref, REF_FF1 + j));
        v = A_SAT(u, vmin, vmax);
        if (!((u >= vmax && e > zero) || (u <= vmin && e < zero))) {
            integ = A_SAT(A_ADDS(integ, A_RSMPY(e, A_LOAD(gains, g + PID_G_KIDT), SH_I)), vmin, vmax);
        }
        A_STORE(cs, x + PID_X_I, integ);
        A_STORE(cs, x + PID_X_EPREV, e);
        A_STORE(cs, x + PID_X_D, d);
        A_STORE(out, j, v);
    }
}

void A_SFX(pid_reset)(A_SFX(PID_STRUCT) *p)
{
    int32_t i;
    for (i = 0; i < PID_N_STATE; i++) {
        p->x[i] = (A_STO)0;
    }
}

void A_SFX(pid_init)(A_SFX(PID_STRUCT) *p) { A_SFX(pid_reset)(p); }

#undef SH_P
#undef SH_I
#undef SH_D
#undef SH_FA
#undef SH_FB
