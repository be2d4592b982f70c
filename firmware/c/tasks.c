/* On-chip tasks: see tasks.h and firmware/tasks.py (same expressions, same evaluation order, float32;
 * built with -ffp-contract=off). */
#include "tasks.h"

#include "f32math.h"
#include "model.h"
#include "trajectory.h"

#define DT ((float)1e-3)

void task_circle_reference(const float *p, int64_t k, int32_t n, float *r)
{
    (void)n;
    traj_reference(p, k, r);
}

void task_circle_feedforward(const float *p, int32_t n, float *r)
{
    (void)n;
    model_feedforward(p, r[0], r[1], r[2], r[3], r[4], r[5], r + 6);
}

void task_helix_ik(const float *p, float x, float y, float z, float *q)
{
    const float a2 = p[TASK_H_A2];
    const float a3 = p[TASK_H_A3];
    const float rr = f32_sqrtf(x * x + y * y);
    const float zz = z - p[TASK_H_D1];
    const float c3 = (rr * rr + zz * zz - a2 * a2 - a3 * a3) / (2.0f * a2 * a3);
    const float q3 = f32_atan2f(f32_sqrtf(1.0f - c3 * c3), c3);
    const float q2 = f32_atan2f(zz, rr) - f32_atan2f(a3 * f32_sinf(q3), a2 + a3 * f32_cosf(q3));
    q[0] = f32_atan2f(y, x);
    q[1] = q2;
    q[2] = q3;
}

void task_helix_reference(const float *p, int64_t k, int32_t n, float *r)
{
    const int64_t n_ticks = (int64_t)(p[TASK_H_T] / DT + 0.5f);
    const int32_t moving = k < n_ticks;
    const float t = (float)(moving ? k : n_ticks) * DT;
    const float wt = p[TASK_H_W] * t;
    const float cw = f32_cosf(wt);
    const float sw = f32_sinf(wt);
    const float rad = p[TASK_H_R];
    const float w = p[TASK_H_W];
    const float x = p[TASK_H_XC] + rad * cw;
    const float y = p[TASK_H_YC] + rad * sw;
    const float z = p[TASK_H_Z0] + p[TASK_H_VZ] * t;
    float q[3], vx, vy, vz, ax, ay, rho, rho_d, qd1, qdd1, rho_dd, a2, a3, c2, s2, c23, s23;
    float j11, j12, j21, j22, det, qd2, qd3, w2, w23, b1, b2;
    int32_t i;
    (void)n;
    task_helix_ik(p, x, y, z, q);
    r[0] = q[0];
    r[1] = q[1];
    r[2] = q[2];
    for (i = 3; i < 9; i++) {
        r[i] = 0.0f;
    }
    if (!moving) {
        return;
    }
    vx = -rad * w * sw;
    vy = rad * w * cw;
    vz = p[TASK_H_VZ];
    ax = -rad * w * w * cw;
    ay = -rad * w * w * sw;
    /* waist: polar angle of (x, y); the shoulder and elbow: a 2R arm in the (reach, height) plane */
    rho = f32_sqrtf(x * x + y * y);
    rho_d = (x * vx + y * vy) / rho;
    qd1 = (x * vy - y * vx) / (rho * rho);
    qdd1 = (x * ay - y * ax) / (rho * rho) - 2.0f * rho_d * qd1 / rho;
    rho_dd = (vx * vx + vy * vy + x * ax + y * ay) / rho - rho_d * rho_d / rho;
    a2 = p[TASK_H_A2];
    a3 = p[TASK_H_A3];
    c2 = f32_cosf(q[1]);
    s2 = f32_sinf(q[1]);
    c23 = f32_cosf(q[1] + q[2]);
    s23 = f32_sinf(q[1] + q[2]);
    /* J = d(rho, z)/d(q2, q3) = [[-a2 s2 - a3 s23, -a3 s23], [a2 c2 + a3 c23, a3 c23]], det = a2 a3 sin q3 */
    j11 = -a2 * s2 - a3 * s23;
    j12 = -a3 * s23;
    j21 = a2 * c2 + a3 * c23;
    j22 = a3 * c23;
    det = j11 * j22 - j12 * j21;
    qd2 = (j22 * rho_d - j12 * vz) / det;
    qd3 = (j11 * vz - j21 * rho_d) / det;
    w2 = qd2;
    w23 = qd2 + qd3;
    b1 = rho_dd + a2 * c2 * w2 * w2 + a3 * c23 * w23 * w23;
    b2 = a2 * s2 * w2 * w2 + a3 * s23 * w23 * w23; /* z'' = 0 on the helix */
    r[3] = qd1;
    r[4] = qd2;
    r[5] = qd3;
    r[6] = qdd1;
    r[7] = (j22 * b1 - j12 * b2) / det;
    r[8] = (j11 * b2 - j21 * b1) / det;
}

void task_quintic_reference(const float *p, int64_t k, int32_t n, float *r)
{
    const int64_t n_ticks = (int64_t)(p[0] / DT + 0.5f);
    const float u = (float)(k < n_ticks ? k : n_ticks) / (float)n_ticks;
    const float t_total = p[0];
    const float s = u * u * u * (10.0f + u * (-15.0f + 6.0f * u));
    const float sd = 30.0f * u * u * (1.0f - u) * (1.0f - u) / t_total;
    const float sdd = 60.0f * u * (1.0f - u) * (1.0f - 2.0f * u) / (t_total * t_total);
    int32_t j;
    for (j = 0; j < n; j++) {
        const float span = p[1 + n + j] - p[1 + j];
        r[j] = p[1 + j] * (1.0f - s) + p[1 + n + j] * s; /* exactly home at u = 0 and exactly goal at u = 1 */
        r[n + j] = span * sd;
        r[2 * n + j] = span * sdd;
    }
}

/* contour_path: tip point and its first and second derivative in s (x, y, xs, ys, xss, yss) */
static void task_contour_path(const float *p, float s, float *c)
{
    if (p[TASK_C_SHAPE] == 0.0f) {
        const float dx = p[TASK_C_X1] - p[TASK_C_X0];
        const float dy = p[TASK_C_Y1] - p[TASK_C_Y0];
        c[0] = p[TASK_C_X0] + s * dx;
        c[1] = p[TASK_C_Y0] + s * dy;
        c[2] = dx;
        c[3] = dy;
        c[4] = 0.0f;
        c[5] = 0.0f;
    } else {
        const float w = (float)(2.0 * 3.141592653589793) * p[TASK_C_TURNS];
        const float th = p[TASK_C_THETA0] + w * s;
        const float co = f32_cosf(th);
        const float sn = f32_sinf(th);
        const float rad = p[TASK_C_RADIUS];
        c[0] = p[TASK_C_XC] + rad * co;
        c[1] = p[TASK_C_YC] + rad * sn;
        c[2] = -rad * w * sn;
        c[3] = rad * w * co;
        c[4] = -rad * w * w * co;
        c[5] = -rad * w * w * sn;
    }
}

/* contour_ik: joint angles of tip (x, y) at path parameter s, q2 > 0, unwrapped against the guide angle */
static void task_contour_ik(const float *p, float s, float x, float y, float *q)
{
    const float l1 = p[TASK_C_L1];
    const float l2 = p[TASK_C_L2];
    const float phi = p[TASK_C_PHI];
    const float wx = x - p[TASK_C_L3] * f32_cosf(phi);
    const float wy = y - p[TASK_C_L3] * f32_sinf(phi);
    const float c2 = (wx * wx + wy * wy - l1 * l1 - l2 * l2) / (2.0f * l1 * l2);
    const float q2 = f32_atan2f(f32_sqrtf(1.0f - c2 * c2), c2);
    const float g = p[TASK_C_GUIDE0] + p[TASK_C_GUIDE_RATE] * s;
    const float cg = f32_cosf(g);
    const float sg = f32_sinf(g);
    const float aw = g + f32_atan2f(cg * wy - sg * wx, cg * wx + sg * wy);
    const float q1 = aw - f32_atan2f(l2 * f32_sinf(q2), l1 + l2 * f32_cosf(q2));
    q[0] = q1;
    q[1] = q2;
    q[2] = phi - q1 - q2;
}

void task_contour_reference(const float *p, int64_t k, int32_t n, float *r)
{
    const int64_t n_ticks = (int64_t)(p[TASK_C_SECONDS] / DT + 0.5f);
    int64_t kk = k < n_ticks ? k : n_ticks;
    float u, t_total, s, sd, sdd, c[6], q[3], vx, vy, ax, ay, l1, l2, c1, s1, c12, s12;
    float j11, j12, j21, j22, det, qd1, qd2, w1, w12, bx, by, qdd1, qdd2;
    (void)n;
    if (kk < 0) {
        kk = 0;
    }
    u = (float)kk / (float)n_ticks;
    t_total = p[TASK_C_SECONDS];
    s = u * u * u * (10.0f + u * (-15.0f + 6.0f * u));
    sd = 30.0f * u * u * (1.0f - u) * (1.0f - u) / t_total;
    sdd = 60.0f * u * (1.0f - u) * (1.0f - 2.0f * u) / (t_total * t_total);
    task_contour_path(p, s, c);
    task_contour_ik(p, s, c[0], c[1], q);
    vx = c[2] * sd;
    vy = c[3] * sd;
    ax = c[4] * sd * sd + c[2] * sdd;
    ay = c[5] * sd * sd + c[3] * sdd;
    l1 = p[TASK_C_L1];
    l2 = p[TASK_C_L2];
    c1 = f32_cosf(q[0]);
    s1 = f32_sinf(q[0]);
    c12 = f32_cosf(q[0] + q[1]);
    s12 = f32_sinf(q[0] + q[1]);
    /* J = d(Wx, Wy)/d(q1, q2) = [[-l1 s1 - l2 s12, -l2 s12], [l1 c1 + l2 c12, l2 c12]] */
    j11 = -l1 * s1 - l2 * s12;
    j12 = -l2 * s12;
    j21 = l1 * c1 + l2 * c12;
    j22 = l2 * c12;
    det = j11 * j22 - j12 * j21;
    qd1 = (j22 * vx - j12 * vy) / det;
    qd2 = (j11 * vy - j21 * vx) / det;
    w1 = qd1;
    w12 = qd1 + qd2;
    bx = ax + l1 * c1 * w1 * w1 + l2 * c12 * w12 * w12; /* a - Jdot qd */
    by = ay + l1 * s1 * w1 * w1 + l2 * s12 * w12 * w12;
    qdd1 = (j22 * bx - j12 * by) / det;
    qdd2 = (j11 * by - j21 * bx) / det;
    r[0] = q[0];
    r[1] = q[1];
    r[2] = q[2];
    r[3] = qd1;
    r[4] = qd2;
    r[5] = -qd1 - qd2;
    r[6] = qdd1;
    r[7] = qdd2;
    r[8] = -qdd1 - qdd2;
}

void task_contour_position_reference(const float *p, float qm, float *out)
{
    const int64_t n_tab = (int64_t)p[TASK_C_N_TABLE];
    const float h = p[TASK_C_DQM];
    const float u = (qm - p[TASK_C_QM0]) / h;
    int64_t i;
    float t, t2, t3, h00, h10, h01, h11;
    int32_t j;
    if (!(u > 0.0f)) { /* also a NaN angle: the start values */
        i = 0;
        t = 0.0f;
    } else if (u >= (float)(n_tab - 1)) {
        i = n_tab - 2;
        t = 1.0f;
    } else {
        i = (int64_t)u;
        t = u - (float)i;
    }
    t2 = t * t;
    t3 = t2 * t;
    h00 = 2.0f * t3 - 3.0f * t2 + 1.0f;
    h10 = t3 - 2.0f * t2 + t;
    h01 = 3.0f * t2 - 2.0f * t3;
    h11 = t3 - t2;
    for (j = 0; j < 2; j++) {
        const int64_t oq = TASK_C_TABLE + j * n_tab + i;
        const int64_t od = TASK_C_TABLE + (2 + j) * n_tab + i;
        const float d0 = p[od];
        const float d1 = p[od + 1];
        out[j] = h00 * p[oq] + h10 * (d0 * h) + h01 * p[oq + 1] + h11 * (d1 * h);
        out[2 + j] = d0 + t * (d1 - d0);
    }
}

void task_zero_feedforward(const float *p, int32_t n, float *r)
{
    int32_t i;
    (void)p;
    for (i = 3 * n; i < 5 * n; i++) {
        r[i] = 0.0f;
    }
}
