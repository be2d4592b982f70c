"""eQEP (encoder counts -> joint angle) and ePWM (voltage -> compare value + direction) conversions.

eQEP: the 32-bit position counter QPOSCNT (0 .. 2**32 - 1, wraps) is read as int32 by two's complement
(``(int32_t)QPOSCNT``: counting down through 0 gives -1). x4 quadrature decoding. Which shaft each encoder
sits on is a hardware fact read from :mod:`hardware` (``hardware/prm2dof.toml``), the same place the plant
reads it: joint 1's 3600-line encoder on the 86:1 gearmotor's output shaft, i.e. the link (14,400 counts per
link turn, 0.025 deg per count), joint 2's 500-line encoder on the back of motor 2 (2000 counts per motor
turn, joint angle = motor angle / n2 with n2 = 86 * 44 / 13). Counts are 0 at power-up, with the arm at
``q = (0, 0)``. The constants go to the C firmware as the generated ``firmware/c/qep_constants.h``.

- IQ: ``angle_Q24 = (counts * K) >> s`` (:func:`firmware.iqmath.iqmpy`, floor) with
  ``K = round(rad_per_count * 2**(24 + s))`` and the largest ``s`` that keeps ``K`` in int32 (so ``K`` has 31
  significant bits: relative error <= 2**-31, i.e. < 1 Q24 LSB over the whole angle range). The product fits
  int64 for every int32 count; the result fits Q24 because counts beyond :data:`COUNT_LIMIT` (the angle
  limit) are rejected before the conversion (the ISR latches a range fault).
- float32: ``angle = (float)counts * rad_per_count_f32`` (exact conversion: ``|counts| <= 2**24``).

ePWM: TBCLK = SYSCLKOUT = 150 MHz, up-down count mode with TBPRD = 3750 gives a 20 kHz symmetric PWM, and
with the action qualifier set on CMPA up-match / cleared on CMPA down-match the duty is exactly
``CMPA / TBPRD``; so the duty is quantised in steps of 1/3750 (6.4 mV of the 24 V supply). The compare value
is ``round_half_up(|V| * TBPRD / 24 V)`` clamped to [0, TBPRD]; the direction pin is 1 for V > 0, else 0.
IQ: ``cmp = (|V_Q20| * K_PWM_Q16 + 2**35) >> 36`` with ``K_PWM = TBPRD / 24 = 156.25`` exact in Q16;
float32: ``cmp = (int32)(|V| * 156.25f + 0.5f)``.
"""

from __future__ import annotations

import numpy as np

from firmware import iqmath
from firmware.arith import Arith
from firmware.f32math import c_literal
from firmware.kernel import kernel
from firmware.model import N1, N2
from firmware.qformats import ANGLE_LIMIT, Q_ANGLE, Q_VOLT, V_LIMIT
from hardware import default_encoders

SYSCLK_HZ = 150_000_000
PWM_HZ = 20_000
TBPRD = SYSCLK_HZ // (2 * PWM_HZ)  # up-down count: period = 2 * TBPRD cycles
V_SUPPLY = 24.0
ENCODERS = default_encoders()
LINES = tuple(e.lines for e in ENCODERS)
#: Shaft of each joint's encoder: "link" (gear output) or "motor".
ENCODER_PLACE = tuple(e.place for e in ENCODERS)
GEAR = (N1, N2)
#: x4 counts per link revolution (14,400 for joint 1 on the link).
COUNTS_PER_LINK_REV = tuple(e.counts_per_link_rad(n) * 2.0 * np.pi
                            for e, n in zip(ENCODERS, GEAR, strict=True))
RAD_PER_COUNT = tuple(1.0 / e.counts_per_link_rad(n) for e, n in zip(ENCODERS, GEAR, strict=True))
#: Largest |counts| accepted per joint (the angle limit of :mod:`firmware.qformats`).
COUNT_LIMIT = tuple(int(np.floor(ANGLE_LIMIT / r)) for r in RAD_PER_COUNT)


def _count_scale(rpc: float) -> tuple[int, int]:
    s = 0
    while round(rpc * 2.0 ** (Q_ANGLE + s + 1)) < 2**31:
        s += 1
    return int(round(rpc * 2.0 ** (Q_ANGLE + s))), s


_SCALES = tuple(_count_scale(r) for r in RAD_PER_COUNT)
K_COUNT = tuple(k for k, _ in _SCALES)
S_COUNT = tuple(s for _, s in _SCALES)
RPC_F32 = tuple(np.float32(r) for r in RAD_PER_COUNT)
K_PWM_Q16 = int(iqmath.iq(TBPRD / V_SUPPLY, 16))
assert K_PWM_Q16 / 2.0**16 == TBPRD / V_SUPPLY, "TBPRD / 24 must be exact in Q16"
K_PWM_F32 = np.float32(TBPRD / V_SUPPLY)

_K1, _K2 = np.int64(K_COUNT[0]), np.int64(K_COUNT[1])
_S1, _S2 = np.int64(S_COUNT[0]), np.int64(S_COUNT[1])
_L1, _L2 = np.int64(COUNT_LIMIT[0]), np.int64(COUNT_LIMIT[1])
_R1, _R2 = RPC_F32


@kernel
def qposcnt_to_counts(qposcnt):
    """eQEP QPOSCNT (int64 holding 0 .. 2**32-1; higher bits ignored) -> signed int32 counts."""
    return iqmath.wrap32(qposcnt & np.int64(0xFFFFFFFF))


@kernel
def counts_in_range(j, counts):
    """True when ``|counts|`` of joint ``j`` is within :data:`COUNT_LIMIT`."""
    lim = _L1 if j == 0 else _L2
    return counts <= lim and counts >= -lim


def make_counts_to_angle(A: Arith):
    """Kernel ``(j, counts) -> joint angle`` of joint ``j`` in ``A`` (Q24 register or float32)."""
    if A.fixed:
        def conv(j, counts):
            if j == 0:
                return iqmath.iqmpy(counts, _K1, _S1)
            return iqmath.iqmpy(counts, _K2, _S2)
    else:
        def conv(j, counts):
            if j == 0:
                return np.float32(counts) * _R1
            return np.float32(counts) * _R2
    return kernel(conv)


def make_volts_to_pwm(A: Arith):
    """Kernel ``v -> (cmp, dir)``: ePWM compare value (0 .. TBPRD) and direction pin of a voltage."""
    tbprd = np.int64(TBPRD)
    if A.fixed:
        k_pwm = np.int64(K_PWM_Q16)
        shift = np.int64(Q_VOLT + 16)

        def conv(v):
            mag = v if v >= 0 else -v
            c = iqmath.iqrmpy(mag, k_pwm, shift)
            c = c if c < tbprd else tbprd
            return c, np.int64(1) if v > 0 else np.int64(0)
    else:
        half = np.float32(0.5)
        vmax = np.float32(V_LIMIT)

        def conv(v):
            mag = v if v >= np.float32(0.0) else -v
            if mag != mag:  # NaN: no drive (the ISR latches a fault before this anyway)
                mag = np.float32(0.0)
            mag = mag if mag < vmax else vmax  # also keeps the float -> int conversion defined
            c = np.int64(np.int32(mag * K_PWM_F32 + half))
            c = c if c < tbprd else tbprd
            return c, np.int64(1) if v > np.float32(0.0) else np.int64(0)
    return kernel(conv)


def qep_header() -> str:
    """Text of ``firmware/c/qep_constants.h``: this board's eQEP constants, generated from :mod:`hardware`."""
    lines = [
        "/* GENERATED by `python -m firmware.generated` from hardware/prm2dof.toml: do not edit.",
        " * counts -> joint angle: IQ (counts * QEP_Kj) >> QEP_Sj in Q24, float32 counts * QEP_RPCj_F32. */",
        "#ifndef DSPTWIN_QEP_CONSTANTS_H", "#define DSPTWIN_QEP_CONSTANTS_H", "",
    ]
    for j in range(len(ENCODERS)):
        n = j + 1
        lines += [
            f"/* joint {n}: {LINES[j]} lines on the {ENCODER_PLACE[j]} shaft, "
            f"{COUNTS_PER_LINK_REV[j]:.1f} counts per link revolution */",
            f"#define QEP_K{n} {K_COUNT[j]}", f"#define QEP_S{n} {S_COUNT[j]}",
            f"#define QEP_LIMIT{n} {COUNT_LIMIT[j]}       /* |counts| of the joint-angle limit */",
            f"#define QEP_RPC{n}_F32 {c_literal(RPC_F32[j])}",
        ]
    lines += ["", "#endif", ""]
    return "\n".join(lines)
