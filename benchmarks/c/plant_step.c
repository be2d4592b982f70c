/* C99 port of plant.robot.plant_step and the kernels it calls (plant.arm, plant.drivetrain). Every
 * expression keeps the Python operand order (left to right, no reassociation) so that, built with
 * -ffp-contract=off against the same libm, it gives the numba kernel's bits. */
#include "plant_step.h"

#include <math.h>

static double k_friction(double v, double g1, double g2, double g3, double g4, double g5, double g6)
{
    double f = g6 * v;
    double t2 = 0.0;
    if (g1 != 0.0) {
        t2 = tanh(g2 * v);
        f += g1 * (t2 - tanh(g3 * v));
    }
    if (g4 != 0.0) {
        f += g4 * ((g5 == g2 && g1 != 0.0) ? t2 : tanh(g5 * v));
    }
    return f;
}

/* k sigma s(v): the mesh loss per unit of transmitted torque tau */
static double k_loss_ratio(double tau, double v, double kf, double kr, double vs2, double kh)
{
    double k = tau * v >= 0.0 ? kf : kr;
    double wide = tau * kh;
    double b2 = wide * wide > vs2 ? wide * wide : vs2;
    double ks = k * v / sqrt(v * v + b2);
    return tau >= 0.0 ? ks : -ks;
}

static double k_backlash(double delta, double ddelta, double half_width, double k, double c)
{
    double t;
    if (delta > half_width) {
        t = k * (delta - half_width) + c * ddelta;
        return t > 0.0 ? t : 0.0;
    }
    if (delta < -half_width) {
        t = k * (delta + half_width) + c * ddelta;
        return t < 0.0 ? t : 0.0;
    }
    return 0.0;
}

/* Python min/max on finite values */
static double py_min(double a, double b) { return b < a ? b : a; }
static double py_max(double a, double b) { return b > a ? b : a; }

/* drive: DRIVE_ON (PWM), DRIVE_COAST (bridge off: diode clamp), DRIVE_BRAKE (low-side switches on: 0 V) */
static double k_armature_voltage(double duty, int64_t direction, int32_t drive, double emf, double v_supply)
{
    double d;
    if (drive == DRIVE_COAST) {
        return py_min(py_max(emf, -v_supply), v_supply);
    }
    if (drive == DRIVE_BRAKE) {
        return 0.0;
    }
    d = py_min(py_max(duty, 0.0), 1.0);
    return direction != 0 ? d * v_supply : -d * v_supply;
}

static int64_t k_encoder(double theta_m, double counts_per_rad)
{
    return (int64_t)floor(theta_m * counts_per_rad);
}

/* Per sub-step affine motor torque a - d v, effective rotor inertia j, armature voltage va, current limit in
 * force lim (+1 / -1 / 0); returns the open-circuit flag. */
static int32_t motor_torque_coefs(const double *pc, int o, double i0, double v, double duty, int64_t direction,
                                  int32_t drive, double *a, double *d, double *j, double *va, double *lim)
{
    double emf = pc[o + M_KBN] * v;
    double vs = pc[o + M_VS];
    double c = pc[o + M_CAVG];
    double kmn, vlim;
    *va = k_armature_voltage(duty, direction, drive, emf, vs);
    *lim = 0.0;
    if (drive == DRIVE_COAST && fabs(emf) <= vs) {
        *a = pc[o + M_KMN] * c * i0;
        *d = pc[o + M_B];
        *j = pc[o + M_J];
        return 1;
    }
    kmn = pc[o + M_KMN];
    vlim = pc[o + I_VLIM];
    if (drive == DRIVE_ON && vlim > 0.0) {
        /* chopper limit: V_a held within E +- R_a I_limit, itself within the rails */
        if (*va > emf + vlim) {
            *lim = emf + vlim >= -vs ? 1.0 : 0.0;
            *va = py_max(emf + vlim, -vs);
        } else if (*va < emf - vlim) {
            *lim = emf - vlim <= vs ? -1.0 : 0.0;
            *va = py_min(emf - vlim, vs);
        }
        if (*lim != 0.0) {
            *a = kmn * (c * i0 + (1.0 - c) * *lim * pc[o + I_MAX]);
            *d = pc[o + M_B];
            *j = pc[o + M_J];
            return 0;
        }
    }
    *a = kmn * (c * i0 + (1.0 - c) * pc[o + M_RINV] * *va);
    *d = pc[o + M_B] + kmn * (1.0 - c) * pc[o + M_RINV] * pc[o + M_KBN];
    *j = pc[o + M_J] - pc[o + M_LAG];
    return 0;
}

static double current_update(const double *pc, int o, double i0, double va, double v0, double v1,
                             int32_t open_circuit, int32_t regen, double lim)
{
    double e0, e1, i;
    if (open_circuit) {
        return pc[o + M_AE] * i0;
    }
    if (lim != 0.0) {
        /* the limited bridge tracks the back-emf: V_a - E stays +-R_a I_limit through the sub-step */
        return pc[o + M_AE] * i0 + pc[o + M_BE] * (lim * pc[o + I_VLIM]);
    }
    e0 = pc[o + M_KBN] * v0;
    e1 = pc[o + M_KBN] * v1;
    i = pc[o + M_AE] * i0 + pc[o + M_BE] * (va - e0) - (1.0 - pc[o + M_CAVG]) * pc[o + M_RINV] * (e1 - e0);
    if (regen) {
        /* bridge off, free-wheel diodes conducting: current only flows back into the bus (V_a i <= 0) */
        i = va > 0.0 ? py_min(i, 0.0) : py_max(i, 0.0);
    }
    return i;
}

/* (torque on the link, net torque on the rotor / inertia, rotor inertia added to M) for one joint */
static void joint_terms(const double *pc, int o, double w, double dl, double dd, double a, double d, double jm,
                        double *tl, double *am, double *jr)
{
    double fr = k_friction(w, pc[o + F_G1], pc[o + F_G2], pc[o + F_G3], pc[o + F_G4], pc[o + F_G5],
                           pc[o + F_G6]);
    double tg, t;
    if (pc[o + BL_RIGID] != 0.0) {
        *tl = a - d * w - fr;
        *am = 0.0;
        *jr = jm;
        return;
    }
    tg = k_backlash(dl, dd, pc[o + BL_HALF], pc[o + BL_K], pc[o + BL_C]);
    t = a - d * (w + dd) - tg;
    if (pc[o + G_KF] != 0.0) {
        /* mesh loss on the rotor side: it carries tg and turns at the rotor's rate */
        t -= tg * k_loss_ratio(tg, w + dd, pc[o + G_KF], pc[o + G_KR], pc[o + G_VS2], pc[o + G_KH]);
    }
    *tl = tg - fr;
    *am = t / jm;
    *jr = 0.0;
}

/* beta with a rigid gear's loss = beta (u - jr qdd) for a transmitted torque like t (its sign and band);
 * *t_used = t, or 0 for a lossless or compliant gear */
static double rigid_beta(const double *pc, int o, double t, double w, double *t_used)
{
    double ks;
    *t_used = 0.0;
    if (pc[o + G_RL] == 0.0 || t == 0.0) {
        return 0.0;
    }
    *t_used = t;
    ks = k_loss_ratio(t, w, pc[o + G_KF], pc[o + G_KR], pc[o + G_VS2], pc[o + G_KH]);
    return ks / (1.0 + ks);
}

/* whether t_new gives the beta that t gave: same sign and both in the unwidened band */
static int32_t same_beta(const double *pc, int o, double t, double t_new)
{
    double w0, w1;
    if (pc[o + G_RL] == 0.0) {
        return 1;
    }
    w0 = t * pc[o + G_KH];
    w1 = t_new * pc[o + G_KH];
    return t * t_new > 0.0 && w0 * w0 <= pc[o + G_VS2] && w1 * w1 <= pc[o + G_VS2];
}

/* (M + diag((1 - beta) jr)) qdd = r - beta u: the rigid body with losses beta (u - jr qdd) */
static void solve_lossy(double m11, double m12, double m22, double r1, double r2, double be1, double be2, double u1,
                        double u2, double jr1, double jr2, double *x1, double *x2)
{
    double n11 = m11 - be1 * jr1;
    double n22 = m22 - be2 * jr2;
    double s1 = r1 - be1 * u1;
    double s2 = r2 - be2 * u2;
    double inv = 1.0 / (n11 * n22 - m12 * m12);
    *x1 = (n22 * s1 - m12 * s2) * inv;
    *x2 = (n11 * s2 - m12 * s1) * inv;
}

/* link accelerations with the rigid gears' mesh losses solved with them (qa1, qa2: loss-free in, result out) */
static void rigid_loss_acc(const double *pc, double m11, double m12, double m22, double r1, double r2,
                           double w1, double w2, double u1, double u2, double jr1, double jr2, double *qa1,
                           double *qa2)
{
    double t1, t2, be1, be2, x1, x2, n1, n2;
    int32_t f1, f2;
    /* loss-free torques give the signs; one more pass gives the bands the torques actually transmitted */
    be1 = rigid_beta(pc, P_MOT, u1 - jr1 * *qa1, w1, &t1);
    be2 = rigid_beta(pc, P_MOT + NMOT, u2 - jr2 * *qa2, w2, &t2);
    solve_lossy(m11, m12, m22, r1, r2, be1, be2, u1, u2, jr1, jr2, &x1, &x2);
    n1 = (1.0 - be1) * (u1 - jr1 * x1);
    n2 = (1.0 - be2) * (u2 - jr2 * x2);
    if (!(same_beta(pc, P_MOT, t1, n1) && same_beta(pc, P_MOT + NMOT, t2, n2))) {
        be1 = rigid_beta(pc, P_MOT, n1, w1, &t1);
        be2 = rigid_beta(pc, P_MOT + NMOT, n2, w2, &t2);
        solve_lossy(m11, m12, m22, r1, r2, be1, be2, u1, u2, jr1, jr2, &x1, &x2);
    }
    f1 = (u1 - jr1 * x1) * t1 < 0.0;
    f2 = (u2 - jr2 * x2) * t2 < 0.0;
    if (f1 || f2) {
        /* the other gear's loss flipped this one's (near-zero) torque through M12: this gear lossless here */
        if (f1) {
            be1 = 0.0;
            t1 = 0.0;
        }
        if (f2) {
            be2 = 0.0;
            t2 = 0.0;
        }
        solve_lossy(m11, m12, m22, r1, r2, be1, be2, u1, u2, jr1, jr2, &x1, &x2);
        if ((u1 - jr1 * x1) * t1 < 0.0 || (u2 - jr2 * x2) * t2 < 0.0) {
            return; /* never a wrong-signed (energy-injecting) loss: lossless at this stage */
        }
    }
    *qa1 = x1;
    *qa2 = x2;
}

/* The motor torque model of one sub-step for both joints (a, d, j per joint). */
typedef struct {
    double a1, b1, j1, a2, b2, j2;
} torque_t;

static void acc(const double *pc, double q1, double q2, double w1, double w2, double d1, double d2, double dd1,
                double dd2, const torque_t *t, double *qa1, double *qa2, double *e1, double *e2)
{
    const int o1 = P_MOT, o2 = P_MOT + NMOT;
    double s1 = sin(q1), c1 = cos(q1);
    double s2 = sin(q2), c2 = cos(q2);
    double s12 = s1 * c2 + c1 * s2;
    double c12 = c1 * c2 - s1 * s2;
    double ak = pc[ARM_L1HX] * c2 - pc[ARM_L1HY] * s2; /* k_mass */
    double m22 = pc[ARM_I2];
    double m12 = m22 + ak;
    double m11 = pc[ARM_I1] + pc[ARM_M2L1SQ] + m22 + 2.0 * ak;
    double b = -(pc[ARM_L1HX] * s2 + pc[ARM_L1HY] * c2); /* k_coriolis */
    double cq1 = b * (2.0 * w1 * w2 + w2 * w2);
    double cq2 = -b * w1 * w1;
    double g2 = pc[ARM_G_HX] * c12 - pc[ARM_G_HY] * s12; /* k_gravity */
    double g1 = pc[ARM_G_M1CX] * c1 - pc[ARM_G_M1CY] * s1 + pc[ARM_G_M2L1] * c1 + g2;
    double tl1, am1, jr1, tl2, am2, jr2, r1, r2, inv;
    joint_terms(pc, o1, w1, d1, dd1, t->a1, t->b1, t->j1, &tl1, &am1, &jr1);
    joint_terms(pc, o2, w2, d2, dd2, t->a2, t->b2, t->j2, &tl2, &am2, &jr2);
    m11 += jr1;
    m22 += jr2;
    r1 = tl1 - cq1 - g1;
    r2 = tl2 - cq2 - g2;
    inv = 1.0 / (m11 * m22 - m12 * m12);
    *qa1 = (m22 * r1 - m12 * r2) * inv;
    *qa2 = (m11 * r2 - m12 * r1) * inv;
    if (pc[o1 + G_RL] != 0.0 || pc[o2 + G_RL] != 0.0) {
        rigid_loss_acc(pc, m11, m12, m22, r1, r2, w1, w2, t->a1 - t->b1 * w1, t->a2 - t->b2 * w2, jr1, jr2, qa1,
                       qa2);
    }
    *e1 = jr1 != 0.0 ? 0.0 : am1 - *qa1;
    *e2 = jr2 != 0.0 ? 0.0 : am2 - *qa2;
}

void plant_step(double *state, const double *pcoef, double duty1, int64_t dir1, double duty2, int64_t dir2,
                int32_t drive, int64_t *counts_out)
{
    const int o1 = P_MOT, o2 = P_MOT + NMOT;
    const double h = pcoef[P_H];
    const double hh = 0.5 * h;
    const double h6 = h / 6.0;
    double q1 = state[PS_Q1], q2 = state[PS_Q2], w1 = state[PS_QD1], w2 = state[PS_QD2];
    double d1 = state[PS_DEL1], d2 = state[PS_DEL2], v1 = state[PS_DELD1], v2 = state[PS_DELD2];
    double i1 = state[PS_I1], i2 = state[PS_I2];
    double pk1 = state[PS_IPK1], pk2 = state[PS_IPK2];
    int32_t hit1 = 0, hit2 = 0;
    double n1, n2, th1, th2, x1, x2;
    int sub, nsub = (int)pcoef[P_NSUB];
    for (sub = 0; sub < nsub; sub++) {
        double r1 = w1 + v1, r2 = w2 + v2;
        double lim1, lim2;
        double va1, va2, ka1, ka2, ke1, ke2, kb1, kb2, kf1, kf2, kc1, kc2, kg1, kg2, kd1, kd2, kh1, kh2;
        double w1b, w2b, v1b, v2b, w1c, w2c, v1c, v2c, w1d, w2d, v1d, v2d, dq1, dq2, dd1, dd2;
        torque_t t;
        int32_t open1 = motor_torque_coefs(pcoef, o1, i1, r1, duty1, dir1, drive, &t.a1, &t.b1, &t.j1, &va1,
                                           &lim1);
        int32_t open2 = motor_torque_coefs(pcoef, o2, i2, r2, duty2, dir2, drive, &t.a2, &t.b2, &t.j2, &va2,
                                           &lim2);
        hit1 = hit1 || lim1 != 0.0;
        hit2 = hit2 || lim2 != 0.0;
        acc(pcoef, q1, q2, w1, w2, d1, d2, v1, v2, &t, &ka1, &ka2, &ke1, &ke2);
        w1b = w1 + hh * ka1;
        w2b = w2 + hh * ka2;
        v1b = v1 + hh * ke1;
        v2b = v2 + hh * ke2;
        acc(pcoef, q1 + hh * w1, q2 + hh * w2, w1b, w2b, d1 + hh * v1, d2 + hh * v2, v1b, v2b, &t, &kb1, &kb2,
            &kf1, &kf2);
        w1c = w1 + hh * kb1;
        w2c = w2 + hh * kb2;
        v1c = v1 + hh * kf1;
        v2c = v2 + hh * kf2;
        acc(pcoef, q1 + hh * w1b, q2 + hh * w2b, w1c, w2c, d1 + hh * v1b, d2 + hh * v2b, v1c, v2c, &t, &kc1,
            &kc2, &kg1, &kg2);
        w1d = w1 + h * kc1;
        w2d = w2 + h * kc2;
        v1d = v1 + h * kg1;
        v2d = v2 + h * kg2;
        acc(pcoef, q1 + h * w1c, q2 + h * w2c, w1d, w2d, d1 + h * v1c, d2 + h * v2c, v1d, v2d, &t, &kd1, &kd2,
            &kh1, &kh2);
        dq1 = h6 * (w1 + 2.0 * w1b + 2.0 * w1c + w1d);
        dq2 = h6 * (w2 + 2.0 * w2b + 2.0 * w2c + w2d);
        dd1 = h6 * (v1 + 2.0 * v1b + 2.0 * v1c + v1d);
        dd2 = h6 * (v2 + 2.0 * v2b + 2.0 * v2c + v2d);
        q1 += dq1;
        q2 += dq2;
        d1 += dd1;
        d2 += dd2;
        w1 += h6 * (ka1 + 2.0 * kb1 + 2.0 * kc1 + kd1);
        w2 += h6 * (ka2 + 2.0 * kb2 + 2.0 * kc2 + kd2);
        v1 += h6 * (ke1 + 2.0 * kf1 + 2.0 * kg1 + kh1);
        v2 += h6 * (ke2 + 2.0 * kf2 + 2.0 * kg2 + kh2);
        i1 = current_update(pcoef, o1, i1, va1, r1, w1 + v1, open1, drive == DRIVE_COAST, lim1);
        i2 = current_update(pcoef, o2, i2, va2, r2, w2 + v2, open2, drive == DRIVE_COAST, lim2);
        pk1 = py_max(pk1, fabs(i1));
        pk2 = py_max(pk2, fabs(i2));
    }
    state[PS_Q1] = q1;
    state[PS_Q2] = q2;
    state[PS_QD1] = w1;
    state[PS_QD2] = w2;
    state[PS_DEL1] = d1;
    state[PS_DEL2] = d2;
    state[PS_DELD1] = v1;
    state[PS_DELD2] = v2;
    state[PS_I1] = i1;
    state[PS_I2] = i2;
    n1 = pcoef[o1 + M_N];
    n2 = pcoef[o2 + M_N];
    th1 = n1 * (q1 - state[PS_Q01] + d1);
    th2 = n2 * (q2 - state[PS_Q02] + d2);
    state[PS_TH1] = th1;
    state[PS_TH2] = th2;
    state[PS_WM1] = n1 * (w1 + v1);
    state[PS_WM2] = n2 * (w2 + v2);
    state[PS_T] += pcoef[P_DT];
    if (hit1) {
        state[PS_ILIM1] += 1.0;
    }
    if (hit2) {
        state[PS_ILIM2] += 1.0;
    }
    state[PS_IPK1] = pk1;
    state[PS_IPK2] = pk2;
    x1 = pcoef[o1 + M_ELINK] != 0.0 ? q1 - state[PS_Q01] : th1;
    x2 = pcoef[o2 + M_ELINK] != 0.0 ? q2 - state[PS_Q02] : th2;
    counts_out[0] = k_encoder(x1, pcoef[o1 + M_CPR]);
    counts_out[1] = k_encoder(x2, pcoef[o2 + M_CPR]);
}
