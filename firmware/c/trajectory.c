/* On-chip trajectory: see trajectory.h and firmware/trajectory.py (same expressions, same order).
 * Constants are written as (float)<double> to round exactly like np.float32(<python float>). */
#include "trajectory.h"

#include "f32math.h"
#include "model.h"

#define DT ((float)1e-3)
#define T_APPROACH ((float)4.0)
#define T_CIRCLE ((float)24.0)
#define T_BLEND ((float)1.0)
#define CX ((float)0.30)
#define CY ((float)0.30)
#define RADIUS ((float)0.05)
#define PHI0 ((float)(-3.141592653589793 / 2.0))
#define PHI_TOTAL ((float)(2.0 * 3.141592653589793 * 3.0))
#define W_C (PHI_TOTAL / (T_CIRCLE - T_BLEND))

void traj_smoothstep5(float u, float *s, float *ds, float *dds)
{
    const float v = 1.0f - u;
    *s = u * u * u * (10.0f - 15.0f * u + 6.0f * u * u);
    *ds = 30.0f * u * u * v * v;
    *dds = 60.0f * u * v * (1.0f - 2.0f * u);
}

void traj_circle_phase(float tau, float *phi, float *phid, float *phidd)
{
    float u, h, dh, ddh, u4;
    if (tau <= 0.0f) {
        *phi = 0.0f;
        *phid = 0.0f;
        *phidd = 0.0f;
        return;
    }
    if (tau >= T_CIRCLE) {
        *phi = PHI_TOTAL;
        *phid = 0.0f;
        *phidd = 0.0f;
        return;
    }
    if (tau < T_BLEND) {
        u = tau / T_BLEND;
        traj_smoothstep5(u, &h, &dh, &ddh);
        u4 = u * u * u * u;
        *phi = W_C * T_BLEND * (u4 * (2.5f - 3.0f * u + u * u));
        *phid = W_C * h;
        *phidd = W_C * dh / T_BLEND;
        return;
    }
    if (tau <= T_CIRCLE - T_BLEND) {
        *phi = W_C * (0.5f * T_BLEND + (tau - T_BLEND));
        *phid = W_C;
        *phidd = 0.0f;
        return;
    }
    u = (T_CIRCLE - tau) / T_BLEND;
    traj_smoothstep5(u, &h, &dh, &ddh);
    u4 = u * u * u * u;
    *phi = PHI_TOTAL - W_C * T_BLEND * (u4 * (2.5f - 3.0f * u + u * u));
    *phid = W_C * h;
    *phidd = -(W_C * dh / T_BLEND);
}

void traj_ik(const float *p, float x, float y, float *q1, float *q2)
{
    const float l1 = p[P_L1], l2 = p[P_L2];
    float c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2.0f * l1 * l2);
    float s2;
    if (c2 > 1.0f) {
        c2 = 1.0f;
    }
    if (c2 < -1.0f) {
        c2 = -1.0f;
    }
    s2 = f32_sqrtf(1.0f - c2 * c2);
    *q2 = f32_atan2f(s2, c2);
    *q1 = f32_atan2f(y, x) - f32_atan2f(l2 * s2, l1 + l2 * c2);
}

void traj_ik_rates(const float *p, float q1, float q2, float vx, float vy, float ax, float ay, float *out)
{
    const float l1 = p[P_L1], l2 = p[P_L2];
    const float s1 = f32_sinf(q1), c1 = f32_cosf(q1), s12 = f32_sinf(q1 + q2), c12 = f32_cosf(q1 + q2);
    const float j11 = -(l1 * s1) - l2 * s12;
    const float j12 = -(l2 * s12);
    const float j21 = l1 * c1 + l2 * c12;
    const float j22 = l2 * c12;
    const float det = j11 * j22 - j12 * j21;
    const float qd1 = (j22 * vx - j12 * vy) / det;
    const float qd2 = (j11 * vy - j21 * vx) / det;
    const float w = qd1 + qd2;
    const float bx = ax - (-(l1 * c1 * qd1 * qd1) - l2 * c12 * w * w);
    const float by = ay - (-(l1 * s1 * qd1 * qd1) - l2 * s12 * w * w);
    out[0] = qd1;
    out[1] = qd2;
    out[2] = (j22 * bx - j12 * by) / det;
    out[3] = (j11 * by - j21 * bx) / det;
}

void traj_reference(const float *p, int64_t k, float *out)
{
    float t, s, ds, dds, xs, ys, qs1, qs2, phi, phid, phidd, ang, ca, sa, x, y, vx, vy, ax, ay;
    int32_t i;
    if (k <= 0) {
        for (i = 0; i < 6; i++) {
            out[i] = 0.0f;
        }
        return;
    }
    t = (float)k * DT;
    if (t < T_APPROACH) {
        xs = CX + RADIUS * f32_cosf(PHI0);
        ys = CY + RADIUS * f32_sinf(PHI0);
        traj_ik(p, xs, ys, &qs1, &qs2);
        traj_smoothstep5(t / T_APPROACH, &s, &ds, &dds);
        ds = ds / T_APPROACH;
        dds = dds / (T_APPROACH * T_APPROACH);
        out[0] = qs1 * s;
        out[1] = qs2 * s;
        out[2] = qs1 * ds;
        out[3] = qs2 * ds;
        out[4] = qs1 * dds;
        out[5] = qs2 * dds;
        return;
    }
    traj_circle_phase(t - T_APPROACH, &phi, &phid, &phidd);
    ang = PHI0 + phi;
    ca = f32_cosf(ang);
    sa = f32_sinf(ang);
    x = CX + RADIUS * ca;
    y = CY + RADIUS * sa;
    vx = -(RADIUS * sa * phid);
    vy = RADIUS * ca * phid;
    ax = -(RADIUS * ca * phid * phid) - RADIUS * sa * phidd;
    ay = -(RADIUS * sa * phid * phid) + RADIUS * ca * phidd;
    traj_ik(p, x, y, &out[0], &out[1]);
    traj_ik_rates(p, out[0], out[1], vx, vy, ax, ay, &out[2]);
}
