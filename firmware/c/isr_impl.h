/* Single-source ISR body, included by isr.c once per arithmetic; mirrors firmware/isr.py line by line. */

static int32_t A_SFX(isr_finite_f)(float x) { return (x - x) == 0.0f; }

void A_SFX(isr_run)(int64_t *sys, A_STO *ctrl, int32_t n_ctrl, const A_STO *gains, int64_t qposcnt1,
                    int64_t qposcnt2, int32_t rx_ok, int64_t *pwm, float *dbg, A_SFX(ctrl_step) step,
                    const float *model)
{
    const A_REG vmax = A_CONST(V_LIMIT, Q_VOLT);
    const A_REG vmin = A_CONST(-V_LIMIT, Q_VOLT);
    const A_REG zero = A_CONST(0.0, 0);
    const int64_t k = sys[SYS_K];
    int64_t new_fault = 0, c1, c2, cmp1, dir1, cmp2, dir2, drive;
    int32_t in_range, i;
    float r[6], ff[4], qm1, qm2;
    A_REG v1, v2;
    if (rx_ok) {
        c1 = qep_counts(qposcnt1);
        c2 = qep_counts(qposcnt2);
        sys[SYS_MISS] = 0;
        sys[SYS_C1] = c1;
        sys[SYS_C2] = c2;
    } else {
        c1 = sys[SYS_C1];
        c2 = sys[SYS_C2];
        sys[SYS_MISS] = sys[SYS_MISS] + 1;
        if (sys[SYS_MISS] >= WATCHDOG_TICKS) {
            new_fault |= FAULT_WATCHDOG;
        }
    }
    in_range = qep_in_range(0, c1) && qep_in_range(1, c2);
    if (!in_range) {
        new_fault |= FAULT_RANGE;
    }
    traj_reference(model, k, r);
    model_feedforward(model, r[0], r[1], r[2], r[3], r[4], r[5], ff);
    for (i = 0; i < 6; i++) {
        if (!A_SFX(isr_finite_f)(r[i])) {
            new_fault |= FAULT_NONFINITE;
        }
    }
    for (i = 0; i < 4; i++) {
        if (!A_SFX(isr_finite_f)(ff[i])) {
            new_fault |= FAULT_NONFINITE;
        }
    }
    if (sys[SYS_CLEAR] != 0) { /* new_fault holds this period's input faults: range, reference */
        sys[SYS_CLEAR] = 0;
        if (sys[SYS_STATE] == STATE_FAULT) {
            if (rx_ok && new_fault == 0) {
                sys[SYS_STATE] = STATE_RUN;
                sys[SYS_FAULT] = 0;
                for (i = N_ISR; i < N_ISR + n_ctrl; i++) {
                    A_STORE(ctrl, i, zero);
                }
            } else {
                sys[SYS_CLEAR_REFUSED] = sys[SYS_CLEAR_REFUSED] + 1;
            }
        }
    }
    v1 = zero;
    v2 = zero;
    if (in_range) {
        qm1 = A_TO_F32(A_QEP_ANGLE(0, c1), Q_ANGLE);
        qm2 = A_TO_F32(A_QEP_ANGLE(1, c2), Q_ANGLE);
    } else {
        qm1 = (float)c1 * QEP_RPC1_F32;
        qm2 = (float)c2 * QEP_RPC2_F32;
    }
    if (new_fault == 0 && sys[SYS_STATE] == STATE_RUN) {
        A_STORE(ctrl, QM_Q1, A_QEP_ANGLE(0, c1));
        A_STORE(ctrl, QM_Q2, A_QEP_ANGLE(1, c2));
        A_STORE(ctrl, REF_Q1, A_FROM_F32(r[0], Q_ANGLE));
        A_STORE(ctrl, REF_Q2, A_FROM_F32(r[1], Q_ANGLE));
        A_STORE(ctrl, REF_QD1, A_FROM_F32(r[2], Q_RATE));
        A_STORE(ctrl, REF_QD2, A_FROM_F32(r[3], Q_RATE));
        A_STORE(ctrl, REF_QDD1, A_FROM_F32(r[4], Q_ACC));
        A_STORE(ctrl, REF_QDD2, A_FROM_F32(r[5], Q_ACC));
        A_STORE(ctrl, REF_FF1, A_FROM_F32(ff[0], Q_VOLT));
        A_STORE(ctrl, REF_FF2, A_FROM_F32(ff[1], Q_VOLT));
        A_STORE(ctrl, REF_TAU1, A_FROM_F32(ff[2], Q_TORQUE));
        A_STORE(ctrl, REF_TAU2, A_FROM_F32(ff[3], Q_TORQUE));
        step(ctrl + N_ISR, gains, ctrl + REF_Q1, ctrl + QM_Q1, ctrl + OUT_V1);
        v1 = A_LOAD(ctrl, OUT_V1);
        v2 = A_LOAD(ctrl, OUT_V2);
        if (!(A_FINITE(v1) && A_FINITE(v2))) {
            new_fault |= FAULT_NONFINITE;
            v1 = zero;
            v2 = zero;
        }
        v1 = A_SAT(v1, vmin, vmax);
        v2 = A_SAT(v2, vmin, vmax);
    }
    if (new_fault != 0) {
        sys[SYS_STATE] = STATE_FAULT;
        sys[SYS_FAULT] = sys[SYS_FAULT] | new_fault;
    }
    drive = DRIVE_ON;
    if (sys[SYS_STATE] == STATE_FAULT) {
        v1 = zero;
        v2 = zero;
        drive = sys[SYS_SAFE] != DRIVE_COAST ? DRIVE_BRAKE : DRIVE_COAST;
    }
    A_PWM(v1, &cmp1, &dir1);
    A_PWM(v2, &cmp2, &dir2);
    pwm[PWM_CMP1] = cmp1;
    pwm[PWM_DIR1] = dir1;
    pwm[PWM_CMP2] = cmp2;
    pwm[PWM_DIR2] = dir2;
    pwm[PWM_DRIVE] = drive;
    dbg[DBG_Q_DES1] = r[0];
    dbg[DBG_Q_DES2] = r[1];
    dbg[DBG_Q_MEAS1] = qm1;
    dbg[DBG_Q_MEAS2] = qm2;
    dbg[DBG_V1] = A_TO_F32(v1, Q_VOLT);
    dbg[DBG_V2] = A_TO_F32(v2, Q_VOLT);
    dbg[DBG_FAULT] = (float)sys[SYS_FAULT];
    dbg[DBG_STATE] = (float)sys[SYS_STATE];
    sys[SYS_K] = k + 1;
}

void A_SFX(isr_run_trace)(int64_t *sys, A_STO *ctrl, int32_t n_ctrl, const A_STO *gains, int64_t n_ticks,
                          const int64_t *qposcnt1, const int64_t *qposcnt2, const int32_t *rx_ok, int64_t *pwm,
                          float *dbg, A_SFX(ctrl_step) step, const float *model)
{
    int64_t t;
    for (t = 0; t < n_ticks; t++) {
        A_SFX(isr_run)(sys, ctrl, n_ctrl, gains, qposcnt1[t], qposcnt2[t], rx_ok[t], pwm + N_PWM * t, dbg + N_DBG * t,
                       step, model);
    }
}
