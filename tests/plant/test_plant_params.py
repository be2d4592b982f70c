"""Plant parameters as data: the packaged TOML equals the code defaults, and bad input is named."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from hardware import EncoderSpec, default_encoders
from hardware.encoders import DEFAULT_FILE as HARDWARE_FILE
from hardware.encoders import load_encoders
from plant.drivetrain import BacklashParams, EncoderParams, FrictionParams, GearParams
from plant.robot import NPCOEF, PlantParams, pack

DEFAULTS = Path(__file__).parents[2] / "arms" / "prm2dof.toml"


def test_packaged_toml_equals_code_defaults() -> None:
    assert PlantParams.from_toml() == PlantParams.default()


def test_encoders_are_stated_once_for_plant_and_firmware() -> None:
    """arms/prm2dof.toml's encoders == hardware/prm2dof.toml == EncoderParams() (the firmware reads the
    hardware file too)."""
    with DEFAULTS.open("rb") as fh:
        joints = tomllib.load(fh)["joint"]
    specs = tuple(EncoderSpec(**j["encoder"]) for j in joints)
    assert specs == load_encoders(HARDWARE_FILE) == default_encoders() == EncoderParams().specs
    assert PlantParams.from_toml().encoders == EncoderParams() == PlantParams.default().encoders


def test_dict_round_trip_with_payload() -> None:
    p = PlantParams.default(payload_kg=0.3).replace(substeps=3)
    assert PlantParams.from_dict(p.to_dict()) == p


def test_dict_round_trip_with_the_features_switched() -> None:
    motors = tuple(dataclasses.replace(m, I_limit=math.inf) for m in PlantParams.default().motors)
    p = PlantParams.default().replace(motors=motors, gears=GearParams.lossless(),
                                      encoders=EncoderParams(place1="motor"))
    d = p.to_dict()
    assert d["encoders"] == {"lines1": 3600, "lines2": 500, "place1": "motor", "place2": "motor"}
    assert d["gears"]["eta1"] == 1.0 and d["motor1"]["I_limit"] == math.inf
    assert PlantParams.from_dict(d) == p


def test_range_keys_are_skipped_only_beside_their_field(tmp_path) -> None:
    f = tmp_path / "p.toml"
    f.write_text('[friction1]\ng4 = 0.2\ng4_range = [0.1, 0.3]\n[motor1]\nK_b_range = "K_m"\n')
    assert PlantParams.from_toml(f).friction[0].g4 == 0.2
    f.write_text("[friction1]\nmu_range = [0.1, 0.3]\n")
    with pytest.raises(ValueError, match=r"unknown key 'mu_range' in \[friction1\]"):
        PlantParams.from_toml(f)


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
    ('[encoders]\nplace2 = "gear"\n', "EncoderParams.place2 = 'gear' is not one of"),
    ("[gears]\neta1 = 1.5\n", r"GearParams.eta1 = 1.5 is outside the allowed range \[0.25, 1\]"),
    ("[motor1]\nI_limit = -2.0\n", r"MotorParams.I_limit = -2.0 is outside the allowed range \[0, inf\]"),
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


def test_gear_losses_need_a_short_enough_substep() -> None:
    with pytest.raises(ValueError, match=r"PlantParams.substeps = 1: the sub-step 0.002 s is too long for"):
        pack(PlantParams.default().replace(dt=0.002, substeps=1))
    lossless = PlantParams.default().replace(dt=0.002, substeps=1, gears=GearParams.lossless())
    with pytest.raises(ValueError, match=r"PlantParams.friction: .* raise substeps to 2 or soften g2, g5"):
        pack(lossless)  # then the friction's rate at rest (~2000 1/s) is the limit
    pack(lossless.replace(friction=(FrictionParams.none(), FrictionParams.none())))
    pack(PlantParams.default().replace(substeps=1))  # 1 ms: inside RK4's stability region
