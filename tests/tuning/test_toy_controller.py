"""Adding a controller takes one Python module and its C body: the toy of ``tests/tuning/toy/`` (``toy.py``,
``toy_impl.h``), registered at run time, runs through simulate, tune and export-header on the command line,
is screened by its own linearisation, and its exported header compiles with firmware/c plus the toy's
generated layout header and translation unit into a program bit-exact to the Python firmware."""

import dataclasses
import importlib.util
import json
import math
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from test_export_header import assert_header_runs_bit_exact

from dsptwin.cli import main
from firmware import registry
from firmware.generated import write_spec_files
from plant.robot import PlantParams
from tuning import screening
from tuning.gainsfile import load_firmware_gains

TOY_DIR = Path(__file__).resolve().parent / "toy"


@pytest.fixture()
def toy():
    spec = importlib.util.spec_from_file_location("toy_controller", TOY_DIR / "toy.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # importable by name, as a user's module is (numba's cache needs that)
    spec.loader.exec_module(module)
    registry.register_controller(module.SPEC)
    yield module.SPEC
    registry.unregister_controller("toy")
    del sys.modules["toy_controller"]


@pytest.mark.slow  # ~20 s per arithmetic: a tune and a C build
@pytest.mark.parametrize("arith", ["fixed", "float"])
def test_the_toy_runs_through_simulate_tune_export_and_the_c_build(toy, tmp_path: Path, capsys,
                                                                   arith: str) -> None:
    assert "toy" in registry.controller_names()
    assert main(["simulate", "--controller", "toy", "--arith", arith, "--seconds", "1", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["controller"] == "toy" and set(summary["gains"]) == {"kp1", "ki1", "kp2", "ki2"}
    assert math.isfinite(summary["mrse_deg"])

    out = tmp_path / "tune"
    assert main(["tune", "--controller", "toy", "--arith", arith, "--particles", "4", "--iterations", "2",
                 "--seconds", "1", "--quiet", "--out", str(out)]) == 0
    header = tmp_path / f"gains_toy_{arith}.h"
    assert main(["export-header", "--gains", str(out / "gains.toml"), "--out", str(header)]) == 0
    assert '#include "toy_layout.h"' in header.read_text()

    c_dir = tmp_path / "toy_c"
    c_dir.mkdir()
    written = write_spec_files(toy, c_dir)
    assert sorted(p.name for p in written) == ["toy.c", "toy_layout.h"]
    shutil.copy(TOY_DIR / "toy_impl.h", c_dir)
    fw, gains = load_firmware_gains(out / "gains.toml", None, None, {})
    assert (fw.controller, fw.arith) == ("toy", arith)
    assert_header_runs_bit_exact(tmp_path, fw, gains, header, extra_dir=c_dir)


def test_the_toy_is_screened_by_its_own_linearisation(toy) -> None:
    fw = registry.make_firmware("toy", "fixed")
    plant = PlantParams.default()
    assert screening.is_stable(fw, fw.default_gains, plant)
    assert len(screening.closed_loop_poles(fw, fw.default_gains, plant)) == 4  # joint 1 at 3 poses, joint 2
    assert not screening.is_stable(fw, np.array([100.0, 20000.0, 100.0, 20000.0]), plant)  # ki >> kp


def test_a_registered_name_is_refused_twice_and_built_ins_stay(toy) -> None:
    with pytest.raises(ValueError, match="registered already"):
        registry.register_controller(dataclasses.replace(toy))  # an equal but distinct spec object
    with pytest.raises(ValueError, match="built in"):
        registry.unregister_controller("pid")
