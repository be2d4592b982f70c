/* float32 transcendental functions, bit-identical to firmware/f32math.py (see there for the algorithms).
 * Only IEEE float + - * /, comparisons, exact int32 <-> float conversions and exact power-of-two scaling:
 * no libm except sqrtf (correctly rounded by IEEE 754). Compile with -ffp-contract=off. */
#ifndef DSPTWIN_F32MATH_H
#define DSPTWIN_F32MATH_H

#include <stdint.h>

float f32_ldexpf(float x, int32_t n);
float f32_sqrtf(float x);
float f32_expf(float x);
float f32_sinf(float x);
float f32_cosf(float x);
float f32_atanf(float x);
float f32_atan2f(float y, float x);

/* Clamp with comparisons: NaN passes through (same as the Python F32.sat). */
static inline float f32_sat(float x, float lo, float hi) { return x > hi ? hi : (x < lo ? lo : x); }

#endif
