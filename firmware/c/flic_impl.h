/* Single-source FLIC body: included by flic.c once per arithmetic macro set (arith_iq.h / arith_f32.h),
 * after defining A_SFX(flic_surf)(x, y). Mirrors firmware/flic.py make_flic_step line by line. */
#define SH_X (Q_ERR + Q_GAIN - FLIC_Q_X)
#define SH_Y (Q_RATE + Q_GAIN - Q_RATE)
#define SH_I (Q_ERR + Q_COEF - Q_VOLT)
#define SH_FA (Q_COEF)
#define SH_FB (Q_ERR + Q_GAIN - Q_RATE)

void A_SFX(flic_run)(A_STO *cs, const A_STO *gains, const A_STO *ref, const A_STO *qm, A_STO *out)
{
    const A_REG vmax = A_CONST(V_LIMIT, Q_VOLT);
    const A_REG vmin = A_CONST(-V_LIMIT, Q_VOLT);
    const A_REG xmax = A_CONST(1.0, FLIC_Q_X);
    const A_REG xmin = A_CONST(-1.0, FLIC_Q_X);
    const A_REG ymax = A_CONST(10.0, Q_RATE);
    const A_REG ymin = A_CONST(-10.0, Q_RATE);
    const A_REG zero = A_CONST(0.0, 0);
    const A_REG one = A_CONST(1.0, 0);
    int32_t j;
    for (j = 0; j < 2; j++) {
        const int32_t xo = j * FLIC_NPJ;
        const int32_t g = j * FLIC_NGJ;
        const A_REG e = A_SUBS(A_LOAD(ref, REF_Q1 + j), A_LOAD(qm, j));
        A_REG e_prev, d, integ, x, y, u, v;
        if (A_LOAD(cs, xo + FLIC_X_PRIMED) == zero) {
            e_prev = e;
            d = zero;
            integ = zero;
            A_STORE(cs, xo + FLIC_X_PRIMED, one);
        } else {
            e_prev = A_LOAD(cs, xo + FLIC_X_EPREV);
            d = A_LOAD(cs, xo + FLIC_X_D);
            integ = A_LOAD(cs, xo + FLIC_X_I);
        }
        d = A_ADDS(A_RSMPY(d, A_LOAD(gains, g + FLIC_G_FA), SH_FA),
                   A_RSMPY(A_SUBS(e, e_prev), A_LOAD(gains, g + FLIC_G_FB), SH_FB));
        x = A_SAT(A_RSMPY(e, A_LOAD(gains, g + FLIC_G_FKP), SH_X), xmin, xmax);
        y = A_SAT(A_RSMPY(d, A_LOAD(gains, g + FLIC_G_FKD), SH_Y), ymin, ymax);
        u = A_ADDS(A_SFX(flic_surf)(x, y), integ);
        v = A_SAT(u, vmin, vmax);
        if (!((u >= vmax && e > zero) || (u <= vmin && e < zero))) {
            integ = A_SAT(A_ADDS(integ, A_RSMPY(e, A_LOAD(gains, g + FLIC_G_FKIDT), SH_I)), vmin, vmax);
        }
        A_STORE(cs, xo + FLIC_X_I, integ);
        A_STORE(cs, xo + FLIC_X_EPREV, e);
        A_STORE(cs, xo + FLIC_X_D, d);
        A_STORE(out, j, v);
    }
}

void A_SFX(flic_reset)(A_SFX(FLIC_STRUCT) *p)
{
    int32_t i;
    for (i = 0; i < FLIC_N_STATE; i++) {
        p->x[i] = (A_STO)0;
    }
}

void A_SFX(flic_init)(A_SFX(FLIC_STRUCT) *p) { A_SFX(flic_reset)(p); }

#undef SH_X
#undef SH_Y
#undef SH_I
#undef SH_FA
#undef SH_FB
