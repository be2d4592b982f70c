"""Arm files: the study's arm file is the default plant bit for bit, and bad input is named."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from plant.armfile import (
    ARMS_DIR,
    DEFAULT_ARM,
    DHLink,
    PlanarLink,
    load_arm,
    plant_params_from_file,
    shipped_arms,
)
from plant.perturb import draw_plants, perturbation_ranges
from plant.robot import PlantParams, initial_state, pack, plant_step

ROOT = Path(__file__).resolve().parents[2]
TEXT = DEFAULT_ARM.read_text()


def test_the_study_arm_is_the_default_plant() -> None:
    default = PlantParams.default()
    assert load_arm(DEFAULT_ARM).to_plant_params() == default
    assert plant_params_from_file(DEFAULT_ARM) == default == PlantParams.from_toml()
    assert pack(plant_params_from_file(DEFAULT_ARM)).tobytes() == pack(default).tobytes()


def _plant_run(params: PlantParams) -> bytes:
    """2000 plant steps under a seeded input sequence through drive, coast and brake: states and counts."""
    rng = np.random.default_rng(42)
    pc, s, c = pack(params), initial_state(params, (0.3, -0.4)), np.zeros(2, np.int64)
    out = []
    for k in range(2000):
        drive = 1 if k < 1500 else (0 if k < 1750 else 2)
        plant_step(s, pc, rng.uniform(), int(rng.integers(2)), rng.uniform(), int(rng.integers(2)), drive, c)
        out.append(np.concatenate([s, c.astype(np.float64)]))
    return np.array(out).tobytes()


def test_plant_steps_from_the_arm_file_are_bit_identical() -> None:
    payload = PlantParams.default(payload_kg=0.2)
    from_file = plant_params_from_file(DEFAULT_ARM)
    assert _plant_run(from_file) == _plant_run(PlantParams.default())
    assert _plant_run(from_file.replace(arm=payload.arm)) == _plant_run(payload)


@pytest.mark.parametrize("controller,arith", [("pid", "fixed"), ("smc", "float")])
def test_closed_loop_trace_hash_is_unchanged(controller: str, arith: str) -> None:
    from firmware import make_firmware
    from hil.loop import simulate

    def trace_hash(params: PlantParams) -> str:
        tr = simulate(make_firmware(controller, arith), plant_params=params, seconds=3.0)
        rows = np.column_stack([tr.q_des, tr.q_true, tr.q_meas, tr.volts, tr.counts])
        return hashlib.sha256(np.ascontiguousarray(rows).tobytes()).hexdigest()

    assert trace_hash(plant_params_from_file(DEFAULT_ARM)) == trace_hash(PlantParams.default())


def test_perturbation_ranges_and_draws_equal_those_of_the_plant_format(tmp_path) -> None:
    """The arm file's ranges, written out in the plant format (sections [motor1], ...), give the same ranges
    in the same order, hence the same draws (the order the old plant/defaults.toml had)."""
    legacy = tmp_path / "plant.toml"
    legacy.write_text(tomli_w.dumps(load_arm(DEFAULT_ARM).plant_dict()))
    mine, theirs = perturbation_ranges(), perturbation_ranges(legacy)
    assert list(mine) == list(theirs) and mine == theirs
    assert list(mine)[:5] == ["motor1.R_a", "motor1.K_m", "motor1.K_b", "motor1.J_m", "motor1.I_limit"]
    base = PlantParams.default()
    assert (draw_plants(base, 4, np.random.default_rng(7))
            == draw_plants(base, 4, np.random.default_rng(7), ranges=theirs))
    assert plant_params_from_file(legacy) == base


def test_plant_format_files_still_load(tmp_path) -> None:
    f = tmp_path / "p.toml"
    f.write_text("[arm]\npayload = 0.2\n[backlash2]\nwidth = 0.0\n")
    p = plant_params_from_file(f)
    assert p.arm.payload == 0.2 and p.backlash[1].width == 0.0 and p.motors == PlantParams.default().motors
    f.write_text("[arm]\nlength = 0.2\n")
    with pytest.raises(ValueError, match=r"p.toml: unknown key 'length' in \[arm\]"):
        plant_params_from_file(f)


def test_shipped_arms() -> None:
    arms = shipped_arms()
    assert {"prm2dof", "planar3r", "dh3dof"} <= set(arms)
    assert all(p.parent == ARMS_DIR for p in arms.values())
    assert ARMS_DIR == ROOT / "arms"
    r3, dh = load_arm(arms["planar3r"]), load_arm(arms["dh3dof"])
    assert r3.n_joints == dh.n_joints == 3 and r3.gravity == (0.0, -9.81, 0.0) and dh.gravity == (0, 0, -9.81)
    assert all(isinstance(j.link, PlanarLink) and j.motor is None and j.limits.effort == 15.0
               for j in r3.joints)
    assert all(isinstance(j.link, DHLink) and j.motor.K_m == 1.73 and j.gear.ratio == 119.0
               for j in dh.joints)


@pytest.mark.parametrize("name", ["planar3r", "dh3dof"])
def test_the_2dof_plant_refuses_other_arms(name: str) -> None:
    with pytest.raises(ValueError, match=f"{name}.toml: the 2-DOF plant step needs 2 planar joints"):
        plant_params_from_file(shipped_arms()[name])


def _one_joint_off(text: str) -> str:
    """prm2dof with its second joint's encoder removed."""
    head, tail = text.rsplit("[joint.encoder]", 1)
    return head + "[joint.friction]" + tail.split("[joint.friction]", 1)[1]


BAD = [
    # (old, new, message)
    ("ratio = 86.0", "ratio = -3.0",
     r"joint\[1\]\.gear\.ratio = -3\.0 is outside the allowed range \(0\.0, inf\)"),
    ("ratio = 291.0769230769231", "ratoi = 291.0",
     r"joint\[2\]\.gear\.ratoi is not a known key \(did you mean 'ratio'\?\)"),
    ("R_a = 7.31", "R_a = -1.0", r"joint\[2\]\.motor\.R_a = -1\.0 is outside the allowed range \(0, inf\)"),
    ("efficiency = 0.7 ", "efficiency = 1.5 ",
     r"joint\[1\]\.gear\.efficiency = 1\.5 is outside the allowed range \[0\.25, 1\]"),
    ("backlash_width = 0.008726646259971648", "backlash_width = 0.5",
     r"joint\[2\]\.gear\.backlash_width = 0\.5 rad is outside the allowed range \[0, 0\.1\] rad"),
    ('place = "motor"', 'place = "gear"',
     r"joint\[2\]\.encoder\.place = 'gear' is not one of \['link', 'motor'\]"),
    ("lines = 3600", "lines = 3600.5",
     r"joint\[1\]\.encoder\.lines = 3600\.5 is outside the allowed range 1\.\."),
    ("g4 = 0.1 ", "g4 = -0.1 ",
     r"joint\[2\]\.friction\.g4 = -0\.1 is outside the allowed range \[0\.0, inf\)"),
    ("length = 0.23", "length = 0.0",
     r"joint\[1\]\.link\.length = 0\.0 is outside the allowed range \(0, inf\) m"),
    ("com = [0.1195, 0.0]", "com = [0.1195]",
     r"joint\[1\]\.link\.com = \[0\.1195\] must be a list of 2 numbers"),
    ("mass = 0.36375", "mas = 0.36375",
     r"joint\[2\]\.link\.mas is not a known key \(did you mean 'mass'\?\)"),
    ('plane = "vertical"', 'plane = "vertikal"',
     r"arm\.plane = 'vertikal' is not one of \['vertical', 'horiz"),
    ("substeps = 2", "substeps = 0", r"plant\.substeps = 0 is outside the allowed range 1\.\.1000"),
    ("mass = 0.0 ", "mass = -0.1 ", r"payload\.mass = -0\.1 is outside the allowed range \[0, inf\) kg"),
    ("g1_range = [0.02, 0.1]", "g1_range = [0.06, 0.1]",
     r"joint\[1\]\.friction\.g1_range = \[0\.06, 0\.1\] does not contain the value 0\.05"),
    ('g5_range = "g2"', 'g5_range = "g9"',
     r"joint\[1\]\.friction\.g5_range = 'g9' must name another key of this table that has a range"),
    ("g5 = 50.0", "g5 = 50.0\ng5_range = [40.0, 60.0]", r"Cannot overwrite a value|not valid TOML"),
    ("L_a = 0.00027", "L_a_range = [0.0002, 0.0003]", r"joint\[1\]\.motor\.L_a is missing \(required\)"),
    ("[payload]", "[payloads]", r"payloads is not a known key \(did you mean 'payload'\?\)"),
    ("gear_loss_speed = 0.02", "gear_loss_speed = 0.0",
     r"plant\.gear_loss_speed = 0\.0 is outside the allowed range \(0, inf\) rad/s"),
    ("I_limit = 1.7", "I_limit = nan", r"joint\[2\]\.motor\.I_limit = nan must be a number"),
]


@pytest.mark.parametrize("old,new,match", BAD)
def test_bad_arm_file_names_the_file_and_the_field(tmp_path, old: str, new: str, match: str) -> None:
    assert TEXT.count(old) >= 1, old
    f = tmp_path / "bad_arm.toml"
    f.write_text(TEXT.replace(old, new, 1))
    with pytest.raises(ValueError, match="bad_arm.toml: " + match):
        load_arm(f)


@pytest.mark.parametrize("text,match", [
    ('[arm]\nname = "x"\nkind = "dh"\ng = 9.81\n[[joint]]\n[joint.link]\na = 0.1\nalpha = 0.0\nd = 0.0\n'
     "mass = 1.0\ncom = [0.0, 0.0, 0.0]\ninertia = [1.0, 1.0, 3.0, 0.0, 0.0, 0.0]\n",
     r"joint\[1\]\.link\.inertia = .* is not a rigid body's inertia about its COM"),
    ('[arm]\nname = "x"\nkind = "dh"\ng = 9.81\n[[joint]]\n[joint.link]\na = 0.1\nalpha = 0.0\nd = 0.0\n'
     "mass = 1.0\ncom = [0.0, 0.0, 0.0]\ninertia = [[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\n",
     r"joint\[1\]\.link\.inertia = .* must be symmetric"),
    ('[arm]\nname = "x"\nkind = "dh"\ng = 9.81\ngravity = [0.0, 0.0, -9.81]\n[[joint]]\n[joint.link]\n'
     "a = 0.1\nalpha = 0.0\nd = 0.0\nmass = 1.0\ncom = [0.0, 0.0, 0.0]\n"
     "inertia = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n",
     r"arm of kind 'dh' needs either g \(along -z0\) or gravity"),
    ('[arm]\nname = "x"\nkind = "planar"\nplane = "vertical"\n[[joint]]\n[joint.link]\nlength = 0.1\n'
     "mass = 1.0\ncom = [0.0, 0.0]\ninertia = 0.0\n[joint.limits]\nlower = 1.0\nupper = -1.0\n",
     r"joint\[1\]\.limits lower = 1\.0 is above upper = -1\.0"),
    ('[arm]\nname = "x"\nkind = "planar"\nplane = "vertical"\n',
     r"joint needs at least one \[\[joint\]\] entry"),
    ('[arm]\nname = "x"\nkind = "planar"\nplane = "vertical"\n[[joint]]\nname = "a"\n',
     r"joint\[1\]\.link is missing \(required\)"),
    ("[arm\nname = 1\n", "not valid TOML"),
])
def test_bad_structure_is_named(tmp_path, text: str, match: str) -> None:
    f = tmp_path / "bad_arm.toml"
    f.write_text(text)
    with pytest.raises(ValueError, match="bad_arm.toml: " + match):
        load_arm(f)


def test_the_2dof_plant_needs_an_encoder_on_each_joint(tmp_path) -> None:
    f = tmp_path / "arm.toml"
    f.write_text(_one_joint_off(TEXT))
    assert load_arm(f).joints[1].encoder is None
    with pytest.raises(ValueError, match=r"arm.toml: the 2-DOF plant step .*; joint\[2\] has no encoder"):
        plant_params_from_file(f)


def test_the_toy_arm_of_the_docs_loads(tmp_path) -> None:
    """docs/arms.md's annotated example is a working arm file."""
    doc = (ROOT / "docs" / "arms.md").read_text()
    block = re.search(r"```toml\n(# toy arm.*?)```", doc, re.S)
    assert block is not None
    f = tmp_path / "toy.toml"
    f.write_text(block.group(1))
    arm = load_arm(f)
    assert arm.name == "toy" and arm.n_joints == 2 and arm.payload == 0.1
    assert isinstance(arm.joints[0].link, DHLink) and arm.joints[1].motor is None
    assert arm.ranges == (("joint[1].motor.R_a", [2.0, 2.4]),)
