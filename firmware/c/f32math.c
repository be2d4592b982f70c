/* float32 transcendental functions, bit-identical to firmware/f32math.py. */
#include "f32math.h"

#include <math.h>

#define EXP_LO (-87.0f)
#define EXP_HI (88.0f)
#define TRIG_MAX 65536.0f

float f32_ldexpf(float x, int32_t n)
{
    float base = n >= 0 ? 2.0f : 0.5f;
    int32_t m = n >= 0 ? n : -n;
    float p = 1.0f;
    while (m > 0) {
        if (m & 1) {
            p = p * base;
        }
        base = base * base;
        m = m >> 1;
    }
    return x * p;
}

static int32_t round_i32(float y) { return y >= 0.0f ? (int32_t)(y + 0.5f) : (int32_t)(y - 0.5f); }

float f32_sqrtf(float x) { return sqrtf(x); }

float f32_expf(float x)
{
    int32_t n;
    float fn, r, z, p;
    if (x != x) {
        return x;
    }
    if (x > EXP_HI) {
        return HUGE_VALF;
    }
    if (x < EXP_LO) {
        return 0.0f;
    }
    n = round_i32(x * 1.44269504088896341f);
    fn = (float)n;
    r = x - fn * 0.693359375f;
    r = r - fn * -2.12194440e-4f;
    z = r * r;
    p = 1.9875691500e-4f * r + 1.3981999507e-3f;
    p = p * r + 8.3334519073e-3f;
    p = p * r + 4.1665795894e-2f;
    p = p * r + 1.6666665459e-1f;
    p = p * r + 5.0000001201e-1f;
    p = p * z + r + 1.0f;
    return f32_ldexpf(p, n);
}

static float sin_poly(float r)
{
    float z = r * r;
    float p = -1.9515295891e-4f * z + 8.3321608736e-3f;
    p = p * z + -1.6666654611e-1f;
    return p * z * r + r;
}

static float cos_poly(float r)
{
    float z = r * r;
    float p = 2.443315711809948e-5f * z + -1.388731625493765e-3f;
    p = p * z + 4.166664568298827e-2f;
    return p * z * z - 0.5f * z + 1.0f;
}

static int32_t reduce_pio2(float x, float *r)
{
    int32_t k = round_i32(x * 0.636619772367581343f);
    float fk = (float)k;
    float t = x - fk * 1.5703125f;
    t = t - fk * 4.837512969970703125e-4f;
    t = t - fk * 7.54978995489188216e-8f;
    *r = t;
    return k & 3;
}

/* sin(r + quad pi/2) for the reduced argument r and quadrant quad in 0..3. */
static float sin_quadrant(float r, int32_t quad)
{
    if (quad == 0) {
        return sin_poly(r);
    }
    if (quad == 1) {
        return cos_poly(r);
    }
    if (quad == 2) {
        return -sin_poly(r);
    }
    return -cos_poly(r);
}

float f32_sinf(float x)
{
    float r;
    int32_t quad;
    if (!(x <= TRIG_MAX && x >= -TRIG_MAX)) {
        return NAN;
    }
    quad = reduce_pio2(x, &r);
    return sin_quadrant(r, quad);
}

/* cos(x) = sin(x + pi/2): one quadrant on. */
float f32_cosf(float x)
{
    float r;
    int32_t quad;
    if (!(x <= TRIG_MAX && x >= -TRIG_MAX)) {
        return NAN;
    }
    quad = reduce_pio2(x, &r);
    return sin_quadrant(r, (quad + 1) & 3);
}

float f32_atanf(float x)
{
    int32_t neg;
    float a, y, z, p;
    if (x != x) {
        return x;
    }
    neg = x < 0.0f;
    a = neg ? -x : x;
    if (a > 2.414213562373095f) {
        y = 1.57079632679489661923f;
        a = -(1.0f / a);
    } else if (a > 0.4142135623730950f) {
        y = 0.785398163397448309616f;
        a = (a - 1.0f) / (a + 1.0f);
    } else {
        y = 0.0f;
    }
    z = a * a;
    p = 8.05374449538e-2f * z + -1.38776856032e-1f;
    p = p * z + 1.99777106478e-1f;
    p = p * z + -3.33329491539e-1f;
    y = y + (p * z * a + a);
    return neg ? -y : y;
}

float f32_atan2f(float y, float x)
{
    float a;
    if (x != x || y != y) {
        return x + y;
    }
    if (x == 0.0f) {
        if (y > 0.0f) {
            return 1.57079632679489661923f;
        }
        if (y < 0.0f) {
            return -1.57079632679489661923f;
        }
        return 0.0f;
    }
    a = f32_atanf(y / x);
    if (x < 0.0f) {
        if (y < 0.0f) {
            return a - 3.14159265358979323846f;
        }
        return a + 3.14159265358979323846f;
    }
    return a;
}
