/* Arithmetic macro set "IQ" for the single-source controller implementations (*_impl.h).
 * Registers are int64_t holding int32 values, storage is int32_t. Same semantics as firmware/arith.py IQ.
 * Include arith_undef.h after the implementation to switch arithmetic. */
#include "iqmath.h"

#define A_SFX(name) name##_iq
#define A_REG int64_t
#define A_STO int32_t
#define A_LOAD(arr, i) ((int64_t)(arr)[(i)])
#define A_STORE(arr, i, x) ((arr)[(i)] = (int32_t)iq_wrap32(x))
#define A_ADD(a, b) iq_add((a), (b))
#define A_SUB(a, b) iq_sub((a), (b))
#define A_ADDS(a, b) iq_adds((a), (b))
#define A_SUBS(a, b) iq_subs((a), (b))
#define A_MPY(a, b, s) iq_mpy((a), (b), (s))
#define A_RMPY(a, b, s) iq_rmpy((a), (b), (s))
#define A_SMPY(a, b, s) iq_smpy((a), (b), (s))
#define A_RSMPY(a, b, s) iq_rsmpy((a), (b), (s))
#define A_DIV(a, b, s) iq_div((a), (b), (s))
#define A_SAT(x, lo, hi) iq_sat((x), (lo), (hi))
#define A_NEG(a) iq_neg(a)
#define A_FROM_F32(x, q) f32_to_iq((x), (q))
#define A_TO_F32(a, q) iq_to_f32((a), (q))
#define A_RESCALE(a, qf, qt) iq_rescale((a), (qf), (qt))
#define A_FINITE(x) ((void)(x), 1)
/* Compile-time constant like _IQ(x): truncation toward zero of x * 2^q (the Python A.const). */
#define A_CONST(x, q) ((int64_t)((x) * (double)((int64_t)1 << (q))))
