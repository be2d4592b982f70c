"""f32math: accuracy against float64 numpy and bit-exactness against firmware/c/f32math.c."""

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from firmware import f32math as fm

FUNCS = {
    "expf": (fm.expf, np.exp, (-87.0, 88.0), 2.0),
    "sinf": (fm.sinf, np.sin, (-100.0, 100.0), 2.0),
    "cosf": (fm.cosf, np.cos, (-100.0, 100.0), 2.0),
    "atanf": (fm.atanf, np.arctan, (-1e4, 1e4), 3.0),
}


ABS_FLOOR = 2.0**-29  # near the zeros of sin/cos the error is measured against this absolute LSB


def _err_ulp(got: np.float32, ref: float) -> float:
    """Error in ULP of the float32 result (ULP of the exact value, at least ABS_FLOOR)."""
    return abs(float(got) - ref) / max(float(np.spacing(np.float32(abs(ref)))), ABS_FLOOR)


@pytest.mark.parametrize("name", sorted(FUNCS))
def test_accuracy_against_float64(name) -> None:
    fn, ref, (lo, hi), tol = FUNCS[name]
    xs = np.random.default_rng(7).uniform(lo, hi, 20000).astype(np.float32)
    errs = [_err_ulp(np.float32(fn(x)), float(ref(np.float64(x)))) for x in xs]
    assert max(errs) <= tol, (name, max(errs))


def test_atan2_quadrants_and_accuracy() -> None:
    rng = np.random.default_rng(8)
    ys, xs = rng.uniform(-2, 2, (2, 5000)).astype(np.float32)
    errs = [_err_ulp(np.float32(fm.atan2f(y, x)), float(np.arctan2(np.float64(y), np.float64(x))))
            for y, x in zip(ys, xs, strict=True)]
    assert max(errs) <= 4.0
    f = np.float32
    assert fm.atan2f(f(1), f(0)) == np.float32(np.pi / 2) and fm.atan2f(f(0), f(0)) == 0.0
    assert fm.atan2f(f(0), f(-1)) == np.float32(np.pi)


def test_special_values() -> None:
    f = np.float32
    assert fm.expf(f(-100)) == 0.0 and fm.expf(f(100)) == np.inf and np.isnan(fm.expf(f(np.nan)))
    assert fm.expf(f(0)) == 1.0
    assert np.isnan(fm.sinf(f(1e6))) and np.isnan(fm.cosf(f(np.inf)))
    assert fm.sinf(f(0)) == 0.0 and fm.cosf(f(0)) == 1.0


F32 = st.floats(width=32, allow_nan=True, allow_infinity=True)


@pytest.mark.parametrize("name", ["expf", "sinf", "cosf", "atanf", "sqrtf"])
@given(x=F32)
@example(x=88.0).via("exp upper edge")
@example(x=-87.0).via("exp lower edge")
@example(x=float(np.float32(np.pi / 4))).via("reduction boundary")
def test_bit_exact_with_c(clib, name, x) -> None:
    x32 = np.float32(x)
    py = np.float32(getattr(fm, name)(x32))
    c = np.float32(getattr(clib, f"f32_{name}")(x32))
    assert py.tobytes() == c.tobytes() or (np.isnan(py) and np.isnan(c))


@given(y=F32, x=F32)
def test_atan2_bit_exact_with_c(clib, y, x) -> None:
    py = np.float32(fm.atan2f(np.float32(y), np.float32(x)))
    c = np.float32(clib.f32_atan2f(np.float32(y), np.float32(x)))
    assert py.tobytes() == c.tobytes() or (np.isnan(py) and np.isnan(c))
