"""Perturbed plants: ranges read from arms/prm2dof.toml, draws within them, reproducible, validated."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from plant.drivetrain import BacklashParams, FrictionParams, GearParams
from plant.perturb import LOG_RATIO, describe, draw_plants, perturbation_ranges
from plant.robot import MAX_RATE_STEP, PlantParams, friction_rate, initial_state, pack, plant_step

# what the study's robustness question names as uncertain (issue 8, item 9), per joint
UNCERTAIN = [f"friction{j}.g{i}" for j in (1, 2) for i in range(1, 7)] + [
    f"{s}{j}.{k}" for j in (1, 2)
    for s, k in (("backlash", "width"), ("backlash", "stiffness"), ("backlash", "damping"), ("motor", "J_m"),
                 ("motor", "K_m"), ("motor", "K_b"), ("motor", "R_a"))] + ["gears.eta1", "gears.eta2"]


def test_every_uncertain_value_has_a_range_around_its_default() -> None:
    r = perturbation_ranges()
    assert set(UNCERTAIN) <= set(r)
    d = PlantParams.default().to_dict()
    for name, e in r.items():
        section, key = name.split(".")
        assert e["default"] == d[section][key]
        if "same_as" in e:
            assert r[e["same_as"]]["default"] == e["default"]
        else:
            assert e["lo"] <= e["default"] <= e["hi"]
            assert e["law"] == ("log-uniform" if e["hi"] >= LOG_RATIO * e["lo"] else "uniform")
    assert r["motor1.K_b"]["same_as"] == "motor1.K_m" and r["friction2.g5"]["same_as"] == "friction2.g2"


def test_draws_lie_within_the_ranges_and_keep_the_rest() -> None:
    base = PlantParams.default(payload_kg=0.2).replace(substeps=3)
    r = perturbation_ranges()
    plants = draw_plants(base, 40, np.random.default_rng(1))
    assert len(plants) == 40 and len({p for p in plants}) == 40
    for p in plants:
        v = describe(p)
        for name, e in r.items():
            if "same_as" in e:
                assert v[name] == v[e["same_as"]]
            else:
                assert e["lo"] <= v[name] <= e["hi"], name
        assert p.arm == base.arm and p.substeps == 3 and p.encoders == base.encoders
        assert p.motors[0].L_a == base.motors[0].L_a and p.gears.n2 == base.gears.n2
    # the log-uniform ones spread over their decades (a uniform draw would sit mostly in the top one)
    w = np.array([p.backlash[0].width for p in plants])
    assert np.median(w) < 0.6 * r["backlash1.width"]["hi"]


def test_same_seed_same_plants_and_prefixes_agree() -> None:
    base = PlantParams.default()
    a = draw_plants(base, 5, np.random.default_rng(7))
    assert a == draw_plants(base, 5, np.random.default_rng(7))
    assert a[:3] == draw_plants(base, 3, np.random.default_rng(7))
    assert a != draw_plants(base, 5, np.random.default_rng(8))


def test_zero_plants_and_bad_arguments() -> None:
    base = PlantParams.default()
    assert draw_plants(base, 0, np.random.default_rng(0)) == []
    for bad in (-1, 1.5, True, 10**6, "3"):
        with pytest.raises(ValueError, match=rf"n = {bad!r} is outside the allowed range 0\.\.100000"):
            draw_plants(base, bad, np.random.default_rng(0))
    with pytest.raises(ValueError, match="rng must be a numpy.random.Generator"):
        draw_plants(base, 2, np.random.RandomState(0))
    with pytest.raises(ValueError, match="base must be a PlantParams"):
        draw_plants(base.to_dict(), 2, np.random.default_rng(0))


def test_switched_off_features_stay_off() -> None:
    motors = tuple(dataclasses.replace(m, I_limit=math.inf) for m in PlantParams.default().motors)
    base = PlantParams.default().replace(motors=motors, gears=GearParams.lossless(),
                                         backlash=(BacklashParams.rigid(), BacklashParams.joint2()))
    for p in draw_plants(base, 5, np.random.default_rng(2)):
        assert [m.I_limit for m in p.motors] == [math.inf, math.inf]
        assert p.gears.efficiencies == (1.0, 1.0) and p.backlash[0] == BacklashParams.rigid()
        assert p.backlash[1] != base.backlash[1] and p.friction != base.friction


def test_drawn_plants_run() -> None:
    """Every drawn plant packs and stays finite through a hard drive at the default step."""
    for p in draw_plants(PlantParams.default(0.3), 6, np.random.default_rng(3)):
        pc, s, c = pack(p), initial_state(p, (0.3, 0.5)), np.zeros(2, np.int64)
        for k in range(400):
            plant_step(s, pc, 1.0 if k < 200 else 0.2, k // 100 % 2, 0.8, 1, k < 350, c)
        assert np.all(np.isfinite(s)) and abs(s[0]) < 50.0


@pytest.mark.parametrize("line,match", [
    ("g1_range = [0.5, 0.9]", r"\[friction1\] g1_range = \[0.5, 0.9\] does not contain the value 0.05"),
    ("g1_range = [0.09, 0.01]", "must be \\[lo, hi\\] with finite lo <= hi"),
    ('g1_range = "g9"', "must name another key of \\[friction1\\]"),
    ('g1_range = "g5"', "follows friction1.g5, which has no \\[lo, hi\\] range"),
    ("g1_range = [0.05, 1e9]", None),
])
def test_bad_range_file_names_the_key(tmp_path, line: str, match: str | None) -> None:
    f = tmp_path / "p.toml"
    f.write_text(f"[friction1]\ng1 = 0.05\n{line}\ng5 = 100.0\n")
    if match is None:
        assert perturbation_ranges(f)["friction1.g1"]["law"] == "log-uniform"
        return
    with pytest.raises(ValueError, match=match):
        perturbation_ranges(f)


def test_range_end_outside_the_field_is_named(tmp_path) -> None:
    f = tmp_path / "p.toml"
    f.write_text("[gears]\neta1 = 0.7\neta1_range = [0.6, 1.2]\n")
    with pytest.raises(ValueError, match=r"p.toml: the hi ends of the ranges: GearParams.eta1 = 1.2 is out"):
        perturbation_ranges(f)


def test_the_stiffest_corner_of_the_friction_ranges_integrates_at_the_default_step() -> None:
    """All friction torques at their highest, sharpest (g2 = g5 high, g3 low), the lightest arm: pack accepts
    it at 2 sub-steps (friction rate below 2.5 / h); sharper still, it names the sub-steps needed."""
    r = perturbation_ranges()
    corner = []
    for j in (1, 2):
        v = {f"g{i}": r[f"friction{j}.g{i}"]["hi"] for i in (1, 2, 4, 6)}
        corner.append(FrictionParams(g3=r[f"friction{j}.g3"]["lo"], g5=v["g2"], **v))
    p = PlantParams.default().replace(friction=tuple(corner))
    pack(p)
    assert friction_rate(p) * p.dt / p.substeps <= MAX_RATE_STEP
    sharper = p.replace(friction=tuple(dataclasses.replace(f, g2=150.0, g5=150.0) for f in corner))
    with pytest.raises(ValueError, match=r"PlantParams.friction: .* raise substeps to \d+ or soften g2, g5"):
        pack(sharper)
    pack(sharper.replace(substeps=math.ceil(friction_rate(sharper) * p.dt / MAX_RATE_STEP)))
