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

/* tasks.two_link_rates: w = (qd_a, qd_b, qdd_a, qdd_b) of a planar 2R arm (links la, lb, angles qa, qb
 * relative) whose tip moves at (vx, vy) with acceleration (ax, ay): J qd = v, J qdd = a - Jdot qd */
static void task_two_link_rates(float la, float lb, float qa, float qb, float vx, float vy, float ax, float ay,
                                float *w)
{
    const float ca = f32_cosf(qa);
    const float sa = f32_sinf(qa);
    const float cab = f32_cosf(qa + qb);
    const float sab = f32_sinf(qa + qb);
    /* J = [[-la sa - lb sab, -lb sab], [la ca + lb cab, lb cab]], det = la lb sin qb */
    const float j11 = -la * sa - lb * sab;
    const float j12 = -lb * sab;
    const float j21 = la * ca + lb * cab;
    const float j22 = lb * cab;
    const float det = j11 * j22 - j12 * j21;
    const float qda = (j22 * vx - j12 * vy) / det;
    const float qdb = (j11 * vy - j21 * vx) / det;
    const float wa = qda;
    const float wab = qda + qdb;
    const float b1 = ax + la * ca * wa * wa + lb * cab * wab * wab; /* a - Jdot qd */
    const float b2 = ay + la * sa * wa * wa + lb * sab * wab * wab;
    w[0] = qda;
    w[1] = qdb;
    w[2] = (j22 * b1 - j12 * b2) / det;
    w[3] = (j11 * b2 - j21 * b1) / det;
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
    float q[3], vx, vy, vz, ax, ay, rho, rho_d, qd1, qdd1, rho_dd, jr[4];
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
    /* the shoulder and the elbow: a 2R arm in the (reach, height) plane, z'' = 0 on the helix */
    task_two_link_rates(p[TASK_H_A2], p[TASK_H_A3], q[1], q[2], rho_d, vz, rho_dd, 0.0f, jr);
    r[3] = qd1;
    r[4] = jr[0];
    r[5] = jr[1];
    r[6] = qdd1;
    r[7] = jr[2];
    r[8] = jr[3];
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
    float u, t_total, s, sd, sdd, c[6], q[3], vx, vy, ax, ay, jr[4];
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
    /* the wrist moves as the tip (phi is constant): links 1 and 2 are a 2R arm */
    task_two_link_rates(p[TASK_C_L1], p[TASK_C_L2], q[0], q[1], vx, vy, ax, ay, jr);
    r[0] = q[0];
    r[1] = q[1];
    r[2] = q[2];
    r[3] = jr[0];
    r[4] = jr[1];
    r[5] = -jr[0] - jr[1];
    r[6] = jr[2];
    r[7] = jr[3];
    r[8] = -jr[2] - jr[3];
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

/* ---- setpoints (any n): data (seconds, n_rows, home[n], rows (t, pose[n]), model block) ---------------- */
void task_setpoint_reference(const float *p, int64_t k, int32_t n, float *r)
{
    const int64_t n_rows = (int64_t)p[TASK_SP_ROWS];
    int64_t i, sel = TASK_SP_HOME;
    int32_t j;
    for (i = 0; i < n_rows; i++) {
        const int64_t o = TASK_SP_HOME + n + i * (n + 1);
        if (k >= (int64_t)(p[o] / DT + 0.5f)) {
            sel = o + 1;
        }
    }
    for (j = 0; j < n; j++) {
        r[j] = p[sel + j];
        r[n + j] = 0.0f;
        r[2 * n + j] = 0.0f;
    }
}

/* ---- the chip's recursive Newton-Euler (firmware/rnea.py, same expressions and order) ------------------ */
static void rnea_cross(float ax, float ay, float az, float bx, float by, float bz, float *c)
{
    c[0] = ay * bz - az * by;
    c[1] = az * bx - ax * bz;
    c[2] = ax * by - ay * bx;
}

/* R^T v, R = Rz(theta) Rx(alpha): frame i-1 coordinates into frame i */
static void rnea_rot_t(float ct, float st, float ca, float sa, float x, float y, float z, float *v)
{
    v[0] = ct * x + st * y;
    v[1] = -st * ca * x + ct * ca * y + sa * z;
    v[2] = st * sa * x - ct * sa * y + ca * z;
}

/* R v: frame i coordinates into frame i-1 */
static void rnea_rot(float ct, float st, float ca, float sa, float x, float y, float z, float *v)
{
    v[0] = ct * x - st * ca * y + st * sa * z;
    v[1] = st * x + ct * ca * y - ct * sa * z;
    v[2] = sa * y + ca * z;
}

static void rnea_inertia_mul(const float *l, float x, float y, float z, float *v)
{
    v[0] = l[RNEA_L_IXX] * x + l[RNEA_L_IXY] * y + l[RNEA_L_IXZ] * z;
    v[1] = l[RNEA_L_IXY] * x + l[RNEA_L_IYY] * y + l[RNEA_L_IYZ] * z;
    v[2] = l[RNEA_L_IXZ] * x + l[RNEA_L_IYZ] * y + l[RNEA_L_IZZ] * z;
}

void rnea_inverse_dynamics(const float *m, int32_t n, const float *q, const float *qd, const float *qdd,
                           float *tau)
{
    float w[8 * RNEA_MAX_JOINTS];
    float wx = 0.0f, wy = 0.0f, wz = 0.0f, ax = 0.0f, ay = 0.0f, az = 0.0f;
    float vx = -m[RNEA_M_GX], vy = -m[RNEA_M_GY], vz = -m[RNEA_M_GZ];
    float fx = 0.0f, fy = 0.0f, fz = 0.0f, nx = 0.0f, ny = 0.0f, nz = 0.0f;
    float t1[3], t2[3], t3[3], v[3], ia[3], iw[3];
    int32_t i;
    for (i = 0; i < n; i++) {
        const float *l = m + RNEA_N_HEAD + RNEA_N_LINK * i;
        const float th = q[i] + l[RNEA_L_TH];
        const float ct = f32_cosf(th);
        const float st = f32_sinf(th);
        const float sa = l[RNEA_L_SA];
        const float ca = l[RNEA_L_CA];
        /* angular acceleration before the rotation: wd + z qdd + w x z qd */
        const float ux = ax + wy * qd[i];
        const float uy = ay - wx * qd[i];
        const float uz = az + qdd[i];
        const float px = l[RNEA_L_A];
        const float py = l[RNEA_L_D] * sa;
        const float pz = l[RNEA_L_D] * ca;
        const float cx = l[RNEA_L_CX];
        const float cy = l[RNEA_L_CY];
        const float cz = l[RNEA_L_CZ];
        const float mass = l[RNEA_L_M];
        float *s = w + 8 * i;
        rnea_rot_t(ct, st, ca, sa, wx, wy, wz + qd[i], v);
        wx = v[0];
        wy = v[1];
        wz = v[2];
        rnea_rot_t(ct, st, ca, sa, ux, uy, uz, v);
        ax = v[0];
        ay = v[1];
        az = v[2];
        rnea_rot_t(ct, st, ca, sa, vx, vy, vz, v);
        rnea_cross(ax, ay, az, px, py, pz, t1);
        rnea_cross(wx, wy, wz, px, py, pz, t2);
        rnea_cross(wx, wy, wz, t2[0], t2[1], t2[2], t3);
        vx = t1[0] + t3[0] + v[0];
        vy = t1[1] + t3[1] + v[1];
        vz = t1[2] + t3[2] + v[2];
        rnea_cross(ax, ay, az, cx, cy, cz, t1);
        rnea_cross(wx, wy, wz, cx, cy, cz, t2);
        rnea_cross(wx, wy, wz, t2[0], t2[1], t2[2], t3);
        s[0] = ct;
        s[1] = st;
        s[2] = mass * (t1[0] + t3[0] + vx);
        s[3] = mass * (t1[1] + t3[1] + vy);
        s[4] = mass * (t1[2] + t3[2] + vz);
        rnea_inertia_mul(l, ax, ay, az, ia);
        rnea_inertia_mul(l, wx, wy, wz, iw);
        rnea_cross(wx, wy, wz, iw[0], iw[1], iw[2], t1);
        s[5] = ia[0] + t1[0];
        s[6] = ia[1] + t1[1];
        s[7] = ia[2] + t1[2];
    }
    for (i = n - 1; i >= 0; i--) {
        const float *l = m + RNEA_N_HEAD + RNEA_N_LINK * i;
        const float *s = w + 8 * i;
        float sa, ca, px, py, pz;
        if (i < n - 1) { /* link i + 1's force and moment, into frame i */
            const float *l1 = l + RNEA_N_LINK;
            rnea_rot(s[8], s[9], l1[RNEA_L_CA], l1[RNEA_L_SA], fx, fy, fz, v);
            fx = v[0];
            fy = v[1];
            fz = v[2];
            rnea_rot(s[8], s[9], l1[RNEA_L_CA], l1[RNEA_L_SA], nx, ny, nz, v);
            nx = v[0];
            ny = v[1];
            nz = v[2];
        }
        sa = l[RNEA_L_SA];
        ca = l[RNEA_L_CA];
        px = l[RNEA_L_A];
        py = l[RNEA_L_D] * sa;
        pz = l[RNEA_L_D] * ca;
        rnea_cross(px, py, pz, fx, fy, fz, t1);
        rnea_cross(px + l[RNEA_L_CX], py + l[RNEA_L_CY], pz + l[RNEA_L_CZ], s[2], s[3], s[4], t2);
        nx = nx + t1[0] + t2[0] + s[5];
        ny = ny + t1[1] + t2[1] + s[6];
        nz = nz + t1[2] + t2[2] + s[7];
        fx = fx + s[2];
        fy = fy + s[3];
        fz = fz + s[4];
        tau[i] = ny * sa + nz * ca;
    }
}

/* ---- the model-based feed-forward (firmware/tasks.py with_model, firmware/rnea.py drive_command) ------- */
static float drive_command(const float *d, int32_t j, float qd, float qdd, float tau)
{
    const float *b = d + RNEA_N_DRIVE * j;
    if (b[RNEA_D_KIND] == (float)RNEA_DRIVE_TORQUE)
        return tau;
    const float ra = b[RNEA_D_RA];
    const float km = b[RNEA_D_KM];
    const float jm = b[RNEA_D_JM];
    const float bm = b[RNEA_D_BM];
    const float n = b[RNEA_D_N];
    const float eta = b[RNEA_D_ETA];
    const float thd = n * qd;
    const float thdd = n * qdd;
    const float tau_m = tau * qd >= 0.0f ? tau / (eta * n) : eta * tau / n;
    return (ra * jm / km) * thdd + (ra * bm / km) * thd + (ra / km) * tau_m + b[RNEA_D_KB] * thd
           + (b[RNEA_D_LA] * bm / km) * thdd;
}

void task_model_feedforward(const float *m, const float *d, int32_t n, float *r)
{
    float tau[RNEA_MAX_JOINTS];
    rnea_inverse_dynamics(m, n, r, r + n, r + 2 * n, tau);
    for (int32_t j = 0; j < n; ++j) {
        r[4 * n + j] = tau[j];
        r[3 * n + j] = drive_command(d, j, r[n + j], r[2 * n + j], tau[j]);
    }
}
