"""The two arithmetics of the firmware, as interchangeable namespaces of kernels: :data:`F32` and :data:`IQ`.

How to write a controller once for both arithmetics
---------------------------------------------------
Write a *factory* that takes an arithmetic namespace ``A`` and returns a plain step function. Bind every
kernel you need to a local name first (numba cannot look up attributes of a Python object inside a compiled
function, but it treats captured jitted functions and numpy scalars as compile-time constants), then compile
the returned function with :func:`firmware.kernel.kernel`::

    from firmware import arith, qformats as Q
    from firmware.kernel import kernel

    def make_p_step(A):
        mpy, adds, sat, load, store = A.rsmpy, A.adds, A.sat, A.load, A.store
        vmax, vmin = A.const(24.0, Q.Q_VOLT), A.const(-24.0, Q.Q_VOLT)
        shift = Q.Q_ERR + Q.Q_GAIN - Q.Q_VOLT          # e(Q24) * kp(Q16) >> 20 -> V(Q20)

        def step(state, gains, e_arr, out):
            e = load(e_arr, 0)
            u = sat(mpy(e, load(gains, 0), shift), vmin, vmax)
            store(out, 0, u)
        return step

    p_step_iq = kernel(make_p_step(arith.IQ))
    p_step_f32 = kernel(make_p_step(arith.F32))

Rules:

- Registers (local values) are ``np.int64`` holding int32 values in :data:`IQ` and ``np.float32`` in
  :data:`F32`. Stored arrays (state, gains, outputs) have ``A.dtype`` (``np.int32`` / ``np.float32``): read
  them with ``A.load(arr, i)`` and write them with ``A.store(arr, i, x)``.
- Every operation carries its Q bookkeeping as arguments even though :data:`F32` ignores it: ``mpy(a, b, s)``
  gives Q = Qa + Qb - s; ``div(a, b, s)`` gives Q = Qa - Qb + s; ``rescale(a, q_from, q_to)``;
  ``from_f32(x, q)`` / ``to_f32(a, q)`` convert at run time (float32 feed-forward into an IQ controller).
  Choose the formats from :mod:`firmware.qformats`.
- Constants: ``A.const(x, q)`` in the factory (host side, like ``_IQ(x)``: truncation toward zero; float32
  for :data:`F32`). Never write a Python float or int literal into arithmetic on registers: in IQ it would be
  a wrong-Q value, in F32 it would promote to float64.
- Pick the operation the C uses: ``mpy`` (floor, wraps: only where the product provably fits), ``rmpy``
  (round half up, wraps), ``smpy``/``rsmpy`` (floor/round, saturate), ``add``/``sub`` (wrap),
  ``adds``/``subs`` (saturate), ``neg`` (saturating), ``sat(x, lo, hi)``. In F32 all multiplies are ``a*b``,
  all adds ``a+b``, ``sat`` clamps with comparisons (NaN passes through, as in the C).
- Comparisons (``<``, ``>``, ``==``) are native for both and mean the same thing.
- In C the same controller is one ``*_impl.h`` included twice, after ``arith_f32.h`` and after ``arith_iq.h``
  (macros ``A_MPY``, ``A_ADDS``, ... with identical semantics; see ``firmware/c/arith_iq.h``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware import iqmath
from firmware.kernel import kernel


# ----------------------------------------------------------------------------------------------- float32
@kernel
def _f_load(arr, i):
    return arr[i]


@kernel
def _f_store(arr, i, x):
    arr[i] = x


@kernel
def _f_add(a, b):
    return a + b


@kernel
def _f_sub(a, b):
    return a - b


@kernel
def _f_mpy(a, b, shift):
    return a * b


@kernel
def _f_div(a, b, shift):
    return a / b


@kernel
def _f_sat(x, lo, hi):
    if x > hi:
        return hi
    if x < lo:
        return lo
    return x


@kernel
def _f_neg(a):
    return -a


@kernel
def _f_conv(x, q):
    return x


@kernel
def _f_rescale(a, q_from, q_to):
    return a


# ---------------------------------------------------------------------------------------------------- IQ
@kernel
def _i_load(arr, i):
    return np.int64(arr[i])


@kernel
def _i_store(arr, i, x):
    arr[i] = iqmath.wrap32(x)


@kernel
def _i_rescale(a, q_from, q_to):
    if q_to >= q_from:
        return iqmath.iqshl_sat(a, q_to - q_from)
    return a >> (q_from - q_to)


@dataclass(frozen=True)
class Arith:
    """A namespace of scalar kernels implementing one arithmetic (see the module docstring)."""

    name: str
    dtype: Any
    fixed: bool
    load: Any
    store: Any
    add: Any
    sub: Any
    adds: Any
    subs: Any
    mpy: Any
    rmpy: Any
    smpy: Any
    rsmpy: Any
    div: Any
    sat: Any
    neg: Any
    from_f32: Any
    to_f32: Any
    rescale: Any

    def const(self, x: float, q: int) -> Any:
        """Host-side constant: ``np.int64`` holding ``_IQ(x)`` at Q ``q`` (IQ) or ``np.float32(x)`` (F32)."""
        if self.fixed:
            return np.int64(iqmath.iq(x, q))
        return np.float32(x)

    def encode(self, x: Any, q: Any) -> np.ndarray:
        """Host-side array of constants in storage dtype; ``q`` scalar or one per element."""
        xs = np.atleast_1d(np.asarray(x, dtype=np.float64))
        qs = np.broadcast_to(np.asarray(q), xs.shape)
        if self.fixed:
            return np.array([iqmath.iq(v, int(qq)) for v, qq in zip(xs, qs, strict=True)], dtype=np.int32)
        return xs.astype(np.float32)

    def decode(self, a: Any, q: Any) -> np.ndarray:
        """Host-side float64 values of stored constants/state (reports and tests)."""
        arr = np.atleast_1d(np.asarray(a))
        if self.fixed:
            return arr.astype(np.float64) / np.power(2.0, np.broadcast_to(np.asarray(q), arr.shape))
        return arr.astype(np.float64)


F32 = Arith(
    name="float", dtype=np.float32, fixed=False, load=_f_load, store=_f_store, add=_f_add, sub=_f_sub,
    adds=_f_add, subs=_f_sub, mpy=_f_mpy, rmpy=_f_mpy, smpy=_f_mpy, rsmpy=_f_mpy, div=_f_div, sat=_f_sat,
    neg=_f_neg, from_f32=_f_conv, to_f32=_f_conv, rescale=_f_rescale,
)

IQ = Arith(
    name="fixed", dtype=np.int32, fixed=True, load=_i_load, store=_i_store, add=iqmath.iqadd,
    sub=iqmath.iqsub, adds=iqmath.iqadds, subs=iqmath.iqsubs, mpy=iqmath.iqmpy, rmpy=iqmath.iqrmpy,
    smpy=iqmath.iqsmpy, rsmpy=iqmath.iqrsmpy, div=iqmath.iqdiv, sat=iqmath.iqsat, neg=iqmath.iqneg,
    from_f32=iqmath.f32_to_iq, to_f32=iqmath.iq_to_f32, rescale=_i_rescale,
)

ARITHS: dict[str, Arith] = {"float": F32, "fixed": IQ}


def get(name: str) -> Arith:
    """The arithmetic called ``name`` ("fixed" or "float")."""
    if name not in ARITHS:
        raise ValueError(f"arith = {name!r} is not one of {sorted(ARITHS)}")
    return ARITHS[name]
