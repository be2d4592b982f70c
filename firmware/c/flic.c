/* FLIC: float32 Mamdani inference, IQ surface interpolation, and the single-source controller body
 * flic_impl.h instantiated for both arithmetics. */
#include "flic.h"

#include "f32math.h"
#include "flic_table.h"
#include "iqmath.h"
#include "isr.h"
#include "qformats.h"

static float flic_gauss(float x, float c, float k)
{
    const float d = x - c;
    return f32_expf(-(d * d * k));
}

/* Aggregated output membership at point n: max_s min(a_s, OUT_MF[s][n]). */
static float flic_clipped(const float *a, int32_t n)
{
    float m = 0.0f;
    int32_t s;
    for (s = 0; s < 5; s++) {
        const float t = a[s] < FLIC_OUT_MF[s][n] ? a[s] : FLIC_OUT_MF[s][n];
        if (t > m) {
            m = t;
        }
    }
    return m;
}

float flic_flc_f32(float x, float y)
{
    float me[5], md[5], a[5] = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
    float num = 0.0f, den = 0.0f;
    int32_t i, j, n;
    for (i = 0; i < 5; i++) {
        me[i] = flic_gauss(x, FLIC_CE[i], FLIC_KE);
    }
    for (i = 0; i < 5; i++) {
        md[i] = flic_gauss(y, FLIC_CD[i], FLIC_KD);
    }
    for (i = 0; i < 5; i++) {
        for (j = 0; j < 5; j++) {
            const float w = md[i] < me[j] ? md[i] : me[j];
            const uint8_t s = FLIC_RULES[i][j];
            if (w > a[s]) {
                a[s] = w;
            }
        }
    }
    for (n = 0; n < FLIC_HALF_U; n++) {
        const int32_t p = FLIC_N_U - 1 - n;
        const float mp = flic_clipped(a, p);
        const float mn = flic_clipped(a, n);
        num = num + FLIC_U[p] * (mp - mn);
        den = den + (mp + mn);
    }
    den = den + flic_clipped(a, FLIC_HALF_U);
    return num / den;
}

/* Bilinear interpolation of FLIC_SURF (rows y); all intermediates bounded (see firmware/flic.py). */
int64_t flic_surface_iq(int64_t x, int64_t y)
{
    const int64_t one_f = (int64_t)1 << 20;
    const int64_t last = FLIC_N_T - 2;
    const int64_t px = (x + ((int64_t)1 << FLIC_Q_X)) * 2;
    const int64_t py = (y + FLIC_TEN_Y) * FLIC_Y_NUM / FLIC_Y_DEN; /* >= 0: '/' is floor */
    int64_t ix = px >> 20, iy = py >> 20, fx, fy, r0, r1, v00, v01, v10, v11, top, bot;
    fx = px - ix * one_f;
    fy = py - iy * one_f;
    if (ix > last) {
        ix = last;
        fx = one_f;
    }
    if (iy > last) {
        iy = last;
        fy = one_f;
    }
    r0 = iy * FLIC_N_T + ix;
    r1 = r0 + FLIC_N_T;
    v00 = FLIC_SURF[r0];
    v01 = FLIC_SURF[r0 + 1];
    v10 = FLIC_SURF[r1];
    v11 = FLIC_SURF[r1 + 1];
    top = v00 + iq_mpy(v01 - v00, fx, 20);
    bot = v10 + iq_mpy(v11 - v10, fx, 20);
    return top + iq_mpy(bot - top, fy, 20);
}

#define FLIC_STRUCT_iq FLIC_IQ
#define FLIC_STRUCT_f32 FLIC_F32

#ifdef BOARD_CTRL_V_LIMIT /* the controller body needs one output limit (flic_impl.h) */
static int64_t flic_surf_iq(int64_t x, int64_t y) { return flic_surface_iq(x, y); }
static float flic_surf_f32(float x, float y) { return flic_flc_f32(x, y); }
#endif

#include "arith_iq.h"
#include "flic_impl.h"
#include "arith_undef.h"

#include "arith_f32.h"
#include "flic_impl.h"
#include "arith_undef.h"
