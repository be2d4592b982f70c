/* Single-source SMC body: included by smc.c once per arithmetic macro set (arith_iq.h / arith_f32.h).
 * Mirrors firmware/smc.py make_smc_step line by line. */
#define SH_S (Q_ERR + Q_GAIN - Q_RATE)
#define SH_PHI (Q_RATE + Q_GAIN - SMC_Q_R)
#define SH_K (Q_VOLT + SMC_Q_R - Q_VOLT)
#define SH_C (Q_COEF + Q_RATE - Q_VOLT)
#define SH_T (Q_COEF + Q_TORQUE - Q_VOLT)
#define SH_FA (Q_COEF)
#define SH_FB (Q_ERR + Q_GAIN - Q_RATE)

void A_SFX(smc_run)(A_STO *cs, const A_STO *gains, const A_STO *ref, const A_STO *qm, A_STO *out)
{
    const A_REG vmax = A_CONST(V_LIMIT, Q_VOLT);
    const A_REG vmin = A_CONST(-V_LIMIT, Q_VOLT);
    const A_REG rmax = A_CONST(1.0, SMC_Q_R);
    const A_REG rmin = A_CONST(-1.0, SMC_Q_R);
    const A_REG zero = A_CONST(0.0, 0);
    const A_REG one = A_CONST(1.0, 0);
    int32_t j;
    for (j = 0; j < 2; j++) {
        const int32_t xo = j * SMC_NPJ;
        const int32_t g = j * SMC_NGJ;
        const A_REG e = A_SUBS(A_LOAD(ref, REF_Q1 + j), A_LOAD(qm, j));
        A_REG e_prev, z2, sigma, k, inv_phi, uc, ueq, v;
        if (A_LOAD(cs, xo + SMC_X_PRIMED) == zero) {
            e_prev = e;
            z2 = zero;
            A_STORE(cs, xo + SMC_X_PRIMED, one);
        } else {
            e_prev = A_LOAD(cs, xo + SMC_X_EPREV);
            z2 = A_LOAD(cs, xo + SMC_X_D);
        }
        z2 = A_ADDS(A_RSMPY(z2, A_LOAD(gains, g + SMC_G_FA), SH_FA),
                    A_RSMPY(A_SUBS(e, e_prev), A_LOAD(gains, g + SMC_G_FB), SH_FB));
        sigma = A_ADDS(A_RSMPY(e, A_LOAD(gains, g + SMC_G_S1), SH_S), z2);
        k = A_LOAD(gains, g + SMC_G_K);
        inv_phi = A_LOAD(gains, g + SMC_G_INVPHI);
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
        ueq = A_ADDS(A_RSMPY(A_LOAD(gains, g + SMC_G_CACC), A_LOAD(ref, REF_QDD1 + j), SH_C),
                     A_RSMPY(A_LOAD(gains, g + SMC_G_CVEL), A_LOAD(ref, REF_QD1 + j), SH_C));
        ueq = A_ADDS(ueq, A_RSMPY(A_LOAD(gains, g + SMC_G_CTAU), A_LOAD(ref, REF_TAU1 + j), SH_T));
        ueq = A_ADDS(ueq, A_RSMPY(A_LOAD(gains, g + SMC_G_KZ), z2, SH_C));
        v = A_SAT(A_ADDS(ueq, uc), vmin, vmax);
        A_STORE(cs, xo + SMC_X_EPREV, e);
        A_STORE(cs, xo + SMC_X_D, z2);
        A_STORE(cs, xo + SMC_X_SIG, sigma);
        A_STORE(cs, xo + SMC_X_UC, uc);
        A_STORE(out, j, v);
    }
}

void A_SFX(smc_reset)(A_SFX(SMC_STRUCT) *p)
{
    int32_t i;
    for (i = 0; i < SMC_N_STATE; i++) {
        p->x[i] = (A_STO)0;
    }
}

void A_SFX(smc_init)(A_SFX(SMC_STRUCT) *p) { A_SFX(smc_reset)(p); }

#undef SH_S
#undef SH_PHI
#undef SH_K
#undef SH_C
#undef SH_T
#undef SH_FA
#undef SH_FB
