"""Controller specs: the generated files are fresh, the index constants the kernels and the C use are the
spec's, the derived arrays agree with the spec, and a malformed spec is refused naming what is wrong."""

import dataclasses

import numpy as np
import pytest

from firmware import arith, flic, generated, peripherals, pid, registry, smc
from firmware.spec import ControllerSpec, Gain


def test_every_generated_file_is_fresh() -> None:
    assert generated.stale_files() == [], "stale generated files: run `python -m firmware.generated`"


@pytest.mark.parametrize("module", [pid, flic, smc], ids=lambda m: m.__name__)
def test_the_modules_index_constants_are_the_specs(module) -> None:
    spec = module.SPEC
    assert registry.get_spec(spec.name) is spec
    for i, s in enumerate(spec.state):
        assert getattr(module, f"X_{s.key}") == i, s.key
    for i, e in enumerate(spec.encoded):
        assert getattr(module, f"G_{e.key}") == i, e.key
    assert (module.NPJ, module.NGJ, module.SPEC.n_state) == (spec.npj, spec.ngj, spec.n_joints * spec.npj)
    assert len(module.SPEC.encoded_layout) == spec.n_gains == spec.n_joints * spec.ngj
    assert len(spec.gain_names) == len(spec.default_gains) == len(spec.gain_lo) == len(spec.gain_hi)
    assert np.all((spec.gain_lo <= spec.default_gains) & (spec.default_gains <= spec.gain_hi))


def test_gain_names_are_joint_major_and_encoding_follows_the_spec() -> None:
    assert pid.SPEC.gain_names == ("kp1", "ki1", "kd1", "kp2", "ki2", "kd2")
    assert smc.SPEC.gain_names == ("s1", "k1", "s2", "k2")
    g = np.array([100.0, 1000.0, 5.0, 200.0, 2000.0, 7.0])
    enc = pid.encode_gains(g, arith.F32, feedforward=False)
    a, b = pid.filter_coefficients(pid.DEFAULT_FC_HZ)
    expect = np.array([100.0, 1000.0 * 1e-3, 5.0, a, b, 0.0, 200.0, 2000.0 * 1e-3, 7.0, a, b, 0.0],
                      np.float32)
    assert enc.tobytes() == expect.tobytes()


def test_options_are_checked_when_encoding() -> None:
    with pytest.raises(ValueError, match="unknown option 'phi' for controller 'pid'"):
        pid.encode_gains(pid.SPEC.default_gains, arith.IQ, phi=0.5)
    with pytest.raises(ValueError, match="fc_hz = 900.0 is outside the allowed range"):
        smc.encode_gains(smc.SPEC.default_gains, arith.IQ, fc_hz=900.0)


def _spec(**changes) -> ControllerSpec:
    return dataclasses.replace(pid.SPEC, **changes)


@pytest.mark.parametrize(("changes", "message"), [
    ({"name": "My PID"}, "lower-case C identifier"),
    ({"gains": (Gain("kp", "V/rad", (1.0,), 0.0, 2.0, "x"),)}, "1 defaults for 2 joints"),
    ({"gains": (Gain("kp", "V/rad", (1.0, 3.0), 0.0, 2.0, "x"),)}, r"outside \[0.0, 2.0\]"),
    ({"gains": pid.GAINS + pid.GAINS[:1]}, r"gain names \['kp'\] appear twice"),
    ({"encoded": ()}, "at least one gain and one encoded constant"),
    ({"n_joints": 0}, r"n_joints = 0 is outside \[1, inf\)"),
])
def test_a_malformed_spec_is_refused_naming_the_field(changes, message) -> None:
    with pytest.raises(ValueError, match=message):
        _spec(**changes)


def test_unknown_controllers_name_the_registered_ones() -> None:
    names = ", ".join(repr(n) for n in sorted(registry.BUILTIN_CONTROLLERS))  # the built-in ones at least
    with pytest.raises(ValueError, match=r"controller = 'lqr' is not one of \[" + names):
        registry.get_spec("lqr")


def test_a_spec_for_other_joints_than_the_boards_needs_starting_gains() -> None:
    three = dataclasses.replace(pid.SPEC, name="pid3", n_joints=3,
                                gains=tuple(dataclasses.replace(g, default=g.default + g.default[-1:])
                                            for g in pid.SPEC.gains))
    registry.register_controller(three)
    try:
        with pytest.raises(ValueError, match=r"'pid3' on 2 joints needs starting gains for \['kp', 'ki'"):
            registry.make_firmware("pid3", "fixed")
    finally:
        registry.unregister_controller("pid3")


def test_the_c_layout_takes_its_joints_from_the_board_header() -> None:
    """The generated layout sizes its arrays by BOARD_N_JOINTS (board.h), so one generated file serves every
    board: the spec for another arm generates the same text."""
    text = pid.SPEC.layout_header()
    assert '#include "board.h"' in text and "#define PID_N_JOINTS BOARD_N_JOINTS" in text
    assert "#define PID_N_STATE (PID_N_JOINTS * PID_NPJ)" in text
    assert "#define PID_N_GAINS (PID_N_JOINTS * PID_NGJ)" in text
    three = pid.SPEC.for_joints(3, {"kp": [1.0] * 3, "ki": [1.0] * 3, "kd": [1.0] * 3})
    assert three.n_joints == 3 and three.generated_c_files() == pid.SPEC.generated_c_files()


def test_the_default_board_header_is_the_study_board_and_task() -> None:
    text = (generated.C_DIR / peripherals.DEFAULT_BOARD_HEADER).read_text()
    assert "#define BOARD_N_JOINTS 2" in text and "#define BOARD_TASK_REFERENCE task_circle_reference" in text
    assert "#define BOARD_CTRL_V_LIMIT 24.0 " in text
    assert "qep_constants.h" not in {p.name for p in generated.C_DIR.iterdir()}  # the board header's now


def test_a_broken_controller_plug_in_is_left_out_with_a_warning(monkeypatch) -> None:
    class Broken:
        name, value = "bad", "nowhere:SPEC"

        def load(self):
            raise ImportError("no module named nowhere")

    monkeypatch.setattr(registry, "entry_points", lambda group: [Broken()])
    monkeypatch.setattr(registry, "_LOADED", False)
    monkeypatch.setattr(registry, "_SPECS", {})
    with pytest.warns(UserWarning, match="'bad' .* does not load and is left out"):
        names = registry.controller_names()
    assert names == registry.BUILTIN_CONTROLLERS
