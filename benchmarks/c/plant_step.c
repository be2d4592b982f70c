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

static double k_armature_voltage(double duty, int64_t direction, int32_t enable, double emf, double v_supply)
{
    double d;
    if (!enable) {
        return py_min(py_max(emf, -v_supply), v_supply);
    }
    d = py_min(py_max(duty, 0.0), 1.0);
    return direction != 0 ? d * v_supply : -d * v_supply;
}

static int64_t k_encoder(double theta_m, double counts_per_rad)
{
    return (int64_t)floor(theta_m * counts_per_rad);
}

/* Per sub-step affine motor torque a - d v, effective rotor inertia j, armature voltage va; returns the
 * open-circuit flag. */
static int32_t motor_torque_coefs(const double *pc, int o, double i0, double v, double duty, int64_t direction,
                                  int32_t enable, double *a, double *d, double *j, double *va)
{
    double emf = pc[o + M_KBN] * v;
    double c = pc[o + M_CAVG];
    double kmn;
    *va = k_armature_voltage(duty, direction, enable, emf, pc[o + M_VS]);
    if ((!enable) && fabs(emf) <= pc[o + M_VS]) {
        *a = pc[o + M_KMN] * c * i0;
        *d = pc[o + M_B];
        *j = pc[o + M_J];
        return 1;
    }
    kmn = pc[o + M_KMN];
    *a = kmn * (c * i0 + (1.0 - c) * pc[o + M_RINV] * *va);
    *d = pc[o + M_B] + kmn * (1.0 - c) * pc[o + M_RINV] * pc[o + M_KBN];
    *j = pc[o + M_J] - pc[o + M_LAG];
    return 0;
}

static double current_update(const double *pc, int o, double i0, double va, double v0, double v1,
                             int32_t open_circuit, int32_t regen)
{
    double e0, e1, i;
    if (open_circuit) {
        return pc[o + M_AE] * i0;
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
    double tg;
    if (pc[o + BL_RIGID] != 0.0) {
        *tl = a - d * w - fr;
        *am = 0.0;
        *jr = jm;
        return;
    }
    tg = k_backlash(dl, dd, pc[o + BL_HALF], pc[o + BL_K], pc[o + BL_C]);
    *tl = tg - fr;
    *am = (a - d * (w + dd) - tg) / jm;
    *jr = 0.0;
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
    *e1 = jr1 != 0.0 ? 0.0 : am1 - *qa1;
    *e2 = jr2 != 0.0 ? 0.0 : am2 - *qa2;
}

void plant_step(double *state, const double *pcoef, double duty1, int64_t dir1, double duty2, int64_t dir2,
                int32_t enable, int64_t *counts_out)
{
    const int o1 = P_MOT, o2 = P_MOT + NMOT;
    const double h = pcoef[P_H];
    const double hh = 0.5 * h;
    const double h6 = h / 6.0;
    double q1 = state[PS_Q1], q2 = state[PS_Q2], w1 = state[PS_QD1], w2 = state[PS_QD2];
    double d1 = state[PS_DEL1], d2 = state[PS_DEL2], v1 = state[PS_DELD1], v2 = state[PS_DELD2];
    double i1 = state[PS_I1], i2 = state[PS_I2];
    double n1, n2, th1, th2;
    int sub, nsub = (int)pcoef[P_NSUB];
    for (sub = 0; sub < nsub; sub++) {
        double r1 = w1 + v1, r2 = w2 + v2;
        double va1, va2, ka1, ka2, ke1, ke2, kb1, kb2, kf1, kf2, kc1, kc2, kg1, kg2, kd1, kd2, kh1, kh2;
        double w1b, w2b, v1b, v2b, w1c, w2c, v1c, v2c, w1d, w2d, v1d, v2d, dq1, dq2, dd1, dd2;
        torque_t t;
        int32_t open1 = motor_torque_coefs(pcoef, o1, i1, r1, duty1, dir1, enable, &t.a1, &t.b1, &t.j1, &va1);
        int32_t open2 = motor_torque_coefs(pcoef, o2, i2, r2, duty2, dir2, enable, &t.a2, &t.b2, &t.j2, &va2);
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
        i1 = current_update(pcoef, o1, i1, va1, r1, w1 + v1, open1, !enable);
        i2 = current_update(pcoef, o2, i2, va2, r2, w2 + v2, open2, !enable);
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
    counts_out[0] = k_encoder(th1, pcoef[o1 + M_CPR]);
    counts_out[1] = k_encoder(th2, pcoef[o2 + M_CPR]);
}
