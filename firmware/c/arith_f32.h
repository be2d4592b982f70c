/* Arithmetic macro set "F32" for the single-source controller implementations (*_impl.h).
 * Registers and storage are float; every operation is one IEEE float32 operation (compile with
 * -ffp-contract=off). Q arguments are ignored. Same semantics as firmware/arith.py F32. */
#include "f32math.h"

#define A_SFX(name) name##_f32
#define A_REG float
#define A_STO float
#define A_LOAD(arr, i) ((arr)[(i)])
#define A_STORE(arr, i, x) ((arr)[(i)] = (x))
#define A_ADD(a, b) ((a) + (b))
#define A_SUB(a, b) ((a) - (b))
#define A_ADDS(a, b) ((a) + (b))
#define A_SUBS(a, b) ((a) - (b))
#define A_MPY(a, b, s) ((void)(s), (a) * (b))
#define A_RMPY(a, b, s) A_MPY(a, b, s)
#define A_SMPY(a, b, s) A_MPY(a, b, s)
#define A_RSMPY(a, b, s) A_MPY(a, b, s)
#define A_DIV(a, b, s) ((void)(s), (a) / (b))
#define A_SAT(x, lo, hi) f32_sat((x), (lo), (hi))
#define A_NEG(a) (-(a))
#define A_FROM_F32(x, q) ((void)(q), (x))
#define A_TO_F32(a, q) ((void)(q), (a))
#define A_RESCALE(a, qf, qt) ((void)(qf), (void)(qt), (a))
#define A_FINITE(x) (((x) - (x)) == 0.0f)
/* Constant: the double literal rounded to float, as np.float32(x) does in the Python A.const. */
#define A_CONST(x, q) ((float)(x))
