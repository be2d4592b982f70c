"""IQmath-style fixed-point arithmetic with TMS320C28x semantics.

A value in Q format ``q`` is an int32 ``a`` standing for ``a / 2**q``. Inside the firmware a value being
computed ("register") is an ``np.int64`` that holds an int32 value, exactly like the C28x ACC/P registers
feeding a 32x32->64 multiply; stored values (state arrays, gains) are ``np.int32``.

Semantics, identical to ``firmware/c/iqmath.h``:

- ``iq(x, q)``: host-side constant conversion like ``_IQ(x)``: ``trunc(x * 2**q)`` (toward zero); a constant
  outside int32 raises ValueError (the C macro would silently overflow: that is a bug, not a feature).
- ``iq_to_float(a, q)``: exact float64 value, for reports only (never inside the fixed-point path).
- ``wrap32(x)``: int64 -> int32 two's-complement wrap, what gcc's ``(int32_t)`` cast of an int64 does.
- ``sat32(x)``: clamp int64 to [INT32_MIN, INT32_MAX].
- ``iqmpy(a, b, q)`` = ``wrap32((a * b) >> q)``, 64-bit product, arithmetic right shift (= floor), like
  ``_IQmpy``. ``iqrmpy`` adds ``1 << (q - 1)`` before the shift (round half up, like ``_IQrmpy``),
  ``iqrsmpy`` additionally saturates to int32 instead of wrapping (``_IQrsmpy``). ``q`` may be any shift
  0..62 (mixed-Q multiply: the result has Q = Qa + Qb - q; ``iqxmpy`` is the same function under the name
  of the explicit-shift variant). ``q = 0`` with rounding is a plain product.
- ``iqdiv(a, b, q)`` = ``sat32(trunc((a * 2**q) / b))``: the exact quotient truncated toward zero (C99
  integer division), saturated to int32; ``b == 0`` saturates by the sign of ``a`` (``a == 0`` -> 0). This is
  exact integer division, not the library's table + Newton-Raphson ``_IQdiv`` (whose last bit may differ).
- ``iqadd``/``iqsub``: int32 wrap-around, as the C ``(int32_t)(a + b)`` does on the chip;
  ``iqadds``/``iqsubs``: saturating (what the firmware uses on every signal that can reach a limit).
- ``iqsat(x, lo, hi)``: clamp.
- ``f32_to_iq(x, q)``: run-time float32 -> IQ: ``x * 2**q`` in float32 (exact power-of-two scaling), then
  saturated to int32 and truncated toward zero, i.e. C ``(int32_t)(x * 0x1p{q}f)`` with the saturation done
  before the cast (the bare C cast is undefined out of range). NaN -> 0.
- ``iq_to_f32(a, q)``: run-time IQ -> float32: ``(float)a * 2**-q`` (int32 -> float32 rounds to nearest).

Every function here is a numba kernel over scalars (``np.int64`` registers). The public names also accept
numpy integer arrays: the array path runs the *same* source (``.py_func``) elementwise with numpy int64,
so there is one definition of each operation. Python ints given to the public functions are converted to
``np.int64`` first; no Python unbounded int or float64 takes part in a result.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from firmware.kernel import kernel

INT32_MIN = -(2**31)
INT32_MAX = 2**31 - 1
_TWO31 = 2**31
_MASK32 = 2**32 - 1
MAX_SHIFT = 62


# ----------------------------------------------------------------------------------------- kernel bodies
# Written with operators and np.minimum/np.maximum only, so the same body works on int64 scalars (numba)
# and on int64 arrays (numpy).

@kernel
def wrap32(x):
    """Wrap an int64 to the int32 range (two's complement), as gcc's ``(int32_t)`` cast does."""
    return ((x + _TWO31) & _MASK32) - _TWO31


@kernel
def sat32(x):
    """Saturate an int64 to [INT32_MIN, INT32_MAX]."""
    return np.minimum(np.maximum(x, INT32_MIN), INT32_MAX)


@kernel
def iqsat(x, lo, hi):
    """Clamp ``x`` to ``[lo, hi]`` (all in the same Q)."""
    return np.minimum(np.maximum(x, lo), hi)


@kernel
def iqmpy(a, b, q):
    """``(a * b) >> q`` (floor), wrapped to int32 (``_IQmpy``)."""
    return wrap32((a * b) >> q)


@kernel
def iqrmpy(a, b, q):
    """``(a * b + 2**(q-1)) >> q`` (round half up), wrapped to int32 (``_IQrmpy``); ``q >= 1``."""
    return wrap32((a * b + (np.int64(1) << (q - 1))) >> q)


@kernel
def iqrsmpy(a, b, q):
    """Round half up like :func:`iqrmpy`, then saturate to int32 (``_IQrsmpy``); ``q >= 1``."""
    return sat32((a * b + (np.int64(1) << (q - 1))) >> q)


@kernel
def iqsmpy(a, b, q):
    """Floor like :func:`iqmpy`, then saturate to int32 instead of wrapping; any ``q >= 0``."""
    return sat32((a * b) >> q)


@kernel
def iqdiv(a, b, q):
    """``trunc(a * 2**q / b)`` saturated to int32; ``b == 0`` saturates by the sign of ``a``."""
    n = a * (np.int64(1) << q)
    zero = (b == 0) * np.int64(1)
    d = b + zero  # avoid the division by zero; the result is replaced below
    quo = (np.abs(n) // np.abs(d)) * (np.sign(n) * np.sign(d))  # truncation toward zero, like C99
    by_sign = (a > 0) * np.int64(INT32_MAX) + (a < 0) * np.int64(INT32_MIN)
    return sat32(quo) * (1 - zero) + by_sign * zero


@kernel
def iqadd(a, b):
    """``a + b`` with int32 wrap-around."""
    return wrap32(a + b)


@kernel
def iqsub(a, b):
    """``a - b`` with int32 wrap-around."""
    return wrap32(a - b)


@kernel
def iqadds(a, b):
    """``a + b`` saturated to int32."""
    return sat32(a + b)


@kernel
def iqsubs(a, b):
    """``a - b`` saturated to int32."""
    return sat32(a - b)


@kernel
def iqneg(a):
    """``-a`` saturated (``-INT32_MIN`` -> ``INT32_MAX``)."""
    return sat32(-a)


@kernel
def iqshl_sat(a, s):
    """``a * 2**s`` (left shift by ``s >= 0``, done as a multiply: no UB in C) saturated to int32."""
    return sat32(a * (np.int64(1) << s))


@kernel
def iqshr(a, s):
    """``a >> s`` (floor), ``s >= 0``."""
    return a >> s


@kernel
def f32_to_iq(x, q):
    """Run-time float32 -> IQ: ``(int32)(x * 2**q)`` computed in float32, saturated, NaN -> 0 (scalar)."""
    y = x * _pow2_f32(q)
    if y != y:
        return np.int64(0)
    if y >= np.float32(2147483648.0):
        return np.int64(INT32_MAX)
    if y <= np.float32(-2147483648.0):
        return np.int64(INT32_MIN)
    return np.int64(y)  # truncation toward zero, like the C cast


@kernel
def iq_to_f32(a, q):
    """Run-time IQ -> float32: ``(float)a * 2**-q`` (scalar)."""
    return np.float32(a) * _pow2_f32(-q)


@kernel
def _pow2_f32(n):
    """Exact float32 ``2**n`` for ``-126 <= n <= 127`` by squaring (every product is a power of two)."""
    base = np.float32(2.0) if n >= 0 else np.float32(0.5)
    m = n if n >= 0 else -n
    r = np.float32(1.0)
    while m > 0:
        if m & 1:
            r = r * base
        base = base * base
        m = m >> 1
    return r


# ------------------------------------------------------------------------------------------ public API

def _as_i64(x: Any) -> Any:
    """np.int64 scalar or int64 array; rejects floats (a float in a fixed-point path is a bug)."""
    arr = np.asarray(x)
    if arr.dtype.kind not in "iub":
        raise ValueError(f"fixed-point operand must be an integer, got dtype {arr.dtype}")
    if arr.ndim == 0:
        return np.int64(arr)
    return arr.astype(np.int64)


def _check_shift(q: Any, name: str = "q", lo: int = 0) -> int:
    q = int(q)
    if not lo <= q <= MAX_SHIFT:
        raise ValueError(f"{name} = {q} is outside the allowed range [{lo}, {MAX_SHIFT}]")
    return q


def _out(x: Any) -> Any:
    """int32 result (scalar np.int32 or int32 array)."""
    if np.ndim(x) == 0:
        return np.int32(x)
    return np.asarray(x).astype(np.int32)


def _py(fn: Any) -> Any:
    """The interpreted source of a kernel (also when NUMBA_DISABLE_JIT=1 left it a plain function)."""
    return getattr(fn, "py_func", fn)


def _public2(fn: Any, a: Any, b: Any, q: int, qlo: int = 0) -> Any:
    return _out(_py(fn)(_as_i64(a), _as_i64(b), np.int64(_check_shift(q, lo=qlo))))


def iq(x: float | np.ndarray, q: int) -> Any:
    """Convert a real constant to Q ``q`` like ``_IQ(x)``: truncation toward zero.

    Parameters
    ----------
    x : float or array of float
        Real value(s).
    q : int
        Number of fractional bits, 0..31.

    Returns
    -------
    np.int32 or np.ndarray[int32]

    Raises
    ------
    ValueError
        If ``q`` is out of range or a value does not fit in int32 at that Q.
    """
    if not 0 <= int(q) <= 31:
        raise ValueError(f"q = {q} is outside the allowed range [0, 31]")
    v = np.trunc(np.asarray(x, dtype=np.float64) * np.float64(2.0 ** int(q)))
    if not np.all(np.isfinite(v)) or np.any(v > INT32_MAX) or np.any(v < INT32_MIN):
        lo, hi = INT32_MIN / 2.0 ** int(q), INT32_MAX / 2.0 ** int(q)
        raise ValueError(f"x = {x} does not fit in Q{q}: allowed range [{lo}, {hi}]")
    return _out(v.astype(np.int64))


def iq_to_float(a: Any, q: int) -> Any:
    """Exact real value of ``a`` in Q ``q`` (float64; for reports and tests, not for the firmware path)."""
    return np.asarray(_as_i64(a), dtype=np.float64) / np.float64(2.0 ** int(q)) if np.ndim(a) else \
        float(np.int64(a)) / 2.0 ** int(q)


def mpy(a: Any, b: Any, q: int) -> Any:
    """Public :func:`iqmpy` on scalars or arrays (see module docstring)."""
    return _public2(iqmpy, a, b, q)


def rmpy(a: Any, b: Any, q: int) -> Any:
    """Public :func:`iqrmpy` on scalars or arrays; ``q >= 1``."""
    return _public2(iqrmpy, a, b, q, qlo=1)


def rsmpy(a: Any, b: Any, q: int) -> Any:
    """Public :func:`iqrsmpy` on scalars or arrays; ``q >= 1``."""
    return _public2(iqrsmpy, a, b, q, qlo=1)


def smpy(a: Any, b: Any, q: int) -> Any:
    """Public :func:`iqsmpy` on scalars or arrays."""
    return _public2(iqsmpy, a, b, q)


def xmpy(a: Any, b: Any, shift: int) -> Any:
    """Mixed-Q multiply: ``(a * b) >> shift``, result Q = Qa + Qb - shift (wraps like :func:`mpy`)."""
    return _public2(iqmpy, a, b, shift)


def div(a: Any, b: Any, q: int) -> Any:
    """Public :func:`iqdiv` on scalars or arrays: result Q = Qa - Qb + q."""
    return _public2(iqdiv, a, b, q)


def add(a: Any, b: Any) -> Any:
    """int32 wrap-around addition."""
    return _out(_py(iqadd)(_as_i64(a), _as_i64(b)))


def sub(a: Any, b: Any) -> Any:
    """int32 wrap-around subtraction."""
    return _out(_py(iqsub)(_as_i64(a), _as_i64(b)))


def adds(a: Any, b: Any) -> Any:
    """Saturating addition."""
    return _out(_py(iqadds)(_as_i64(a), _as_i64(b)))


def subs(a: Any, b: Any) -> Any:
    """Saturating subtraction."""
    return _out(_py(iqsubs)(_as_i64(a), _as_i64(b)))


def sat(x: Any, lo: Any, hi: Any) -> Any:
    """Clamp to ``[lo, hi]``."""
    return _out(_py(iqsat)(_as_i64(x), _as_i64(lo), _as_i64(hi)))


def from_f32(x: Any, q: int) -> Any:
    """Run-time float32 -> IQ conversion (:func:`f32_to_iq`) on scalars or arrays."""
    q = _check_shift(q)
    arr = np.asarray(x)
    if arr.dtype != np.float32:
        raise ValueError(f"from_f32 needs float32 input, got dtype {arr.dtype}")
    with np.errstate(over="ignore", invalid="ignore"):  # x * 2**q may overflow to inf: saturates below
        flat = np.array([_py(f32_to_iq)(v, np.int64(q)) for v in arr.ravel()], dtype=np.int64)
    return _out(flat.reshape(arr.shape)) if arr.ndim else np.int32(flat[0])


def to_f32(a: Any, q: int) -> Any:
    """Run-time IQ -> float32 conversion (:func:`iq_to_f32`) on scalars or arrays."""
    q = _check_shift(q)
    arr = _as_i64(a)
    if np.ndim(arr) == 0:
        return _py(iq_to_f32)(arr, np.int64(q))
    return np.array([_py(iq_to_f32)(v, np.int64(q)) for v in arr.ravel()], dtype=np.float32).reshape(
        arr.shape)
