"""eQEP constants come from the hardware file: joint 1 on the link (14,400 counts/rev), joint 2 on motor 2."""

import math
from fractions import Fraction

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from firmware import arith
from firmware import peripherals as P
from hardware import default_encoders


def test_joint1_encoder_on_the_link_counts_14400_per_link_revolution() -> None:
    assert P.ENCODER_PLACE == ("link", "motor")
    assert P.COUNTS_PER_LINK_REV[0] == 14400.0
    assert math.degrees(P.RAD_PER_COUNT[0]) == 0.025
    assert P.COUNTS_PER_LINK_REV[1] == 2000 * 86 * 44 / 13


def test_firmware_reads_the_hardware_file() -> None:
    assert P.LINES == tuple(e.lines for e in default_encoders())
    assert P.ENCODER_PLACE == tuple(e.place for e in default_encoders())


@given(j=st.sampled_from([0, 1]), frac=st.fractions(-1, 1))
def test_iq_angle_within_one_lsb_of_the_exact_angle(j: int, frac: Fraction) -> None:
    counts = int(frac * P.COUNT_LIMIT[j])
    conv = P.make_counts_to_angle(arith.IQ)
    got = int(conv(j, np.int64(counts)))
    # exact oracle: what the firmware computes, floor(counts * K / 2^s) ...
    assert got == (counts * P.K_COUNT[j]) >> P.S_COUNT[j]
    # ... is within 1 LSB (the floor) plus K's rounding of the exact angle in Q24
    exact = Fraction(counts) * Fraction(P.RAD_PER_COUNT[j]) * 2**24
    k_error = abs(Fraction(P.K_COUNT[j], 2**P.S_COUNT[j]) - Fraction(P.RAD_PER_COUNT[j]) * 2**24)
    assert exact - 1 - abs(counts) * k_error < got <= exact + abs(counts) * k_error
