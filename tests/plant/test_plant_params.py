"""Plant parameters as data: the packaged TOML equals the code defaults, and bad input is named."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant.drivetrain import BacklashParams
from plant.robot import NPCOEF, PlantParams, pack


def test_packaged_toml_equals_code_defaults() -> None:
    assert PlantParams.from_toml() == PlantParams.default()


def test_dict_round_trip_with_payload() -> None:
    p = PlantParams.default(payload_kg=0.3).replace(substeps=3)
    assert PlantParams.from_dict(p.to_dict()) == p


def test_partial_toml_keeps_defaults(tmp_path) -> None:
    f = tmp_path / "p.toml"
    f.write_text("[arm]\npayload = 0.2\n[backlash2]\nwidth = 0.0\n")
    p = PlantParams.from_toml(f)
    assert p.arm.payload == 0.2 and p.backlash[1] == BacklashParams(width=0.0, stiffness=150.0, damping=0.4)
    assert p.motors == PlantParams.default().motors


@pytest.mark.parametrize("text,match", [
    ("[arms]\nl1 = 0.2\n", r"unknown plant parameter section \[arms\]"),
    ("[arm]\nlength = 0.2\n", r"unknown key 'length' in \[arm\]"),
    ("[plant]\nsubsteps = 0\n", "PlantParams.substeps = 0"),
    ("[motor2]\nR_a = -1.0\n", "MotorParams.R_a = -1.0"),
    ("[encoders]\nlines1 = 3600.5\n", "EncoderParams.lines1"),
])
def test_bad_toml_names_the_field(tmp_path, text: str, match: str) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ValueError, match=match):
        PlantParams.from_toml(f)


def test_pack_is_finite_and_uses_the_zoh_of_the_substep() -> None:
    p = PlantParams.default()
    pc = pack(p)
    assert pc.shape == (NPCOEF,) and np.all(np.isfinite(pc))
    h = p.dt / p.substeps
    m = p.motors[0]
    pole = math.exp(-m.R_a / m.L_a * h)  # G1's ZOH pole at the sub-step (python-control vs closed form)
    assert np.min(np.abs(pc / pole - 1.0)) < 1e-12


def test_backlash_needs_link_inertia() -> None:
    from plant.arm import ArmParams

    with pytest.raises(ValueError, match="positive inertia"):
        pack(PlantParams.default().replace(arm=ArmParams(m1=0.0, m2=0.0, Izz1=0.0, Izz2=0.0)))
