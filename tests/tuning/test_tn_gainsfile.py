"""Gains files: round trip, atomic writes and every load error."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware.registry import BUILTIN_CONTROLLERS
from tuning.gainsfile import load_firmware_gains, load_gains, read_gains, save_gains
from tuning.optimizer import Bounds

NAMES = ["kp1", "kd1", "ki1", "kp2", "kd2", "ki2"]
BOUNDS = Bounds(np.zeros(6), np.array([500.0, 50.0, 100.0, 500.0, 50.0, 100.0]), names=NAMES)


def write(tmp_path: Path, gains: str, head: str = 'controller = "pid"\narith = "fixed"\n') -> Path:
    p = tmp_path / "gains.toml"
    p.write_text(head + "[gains]\n" + gains)
    return p


GOOD = "kp1 = 120.0\nkd1 = 4.5\nki1 = 10\nkp2 = 80.0\nkd2 = 2.0\nki2 = 5.0\n"


@given(values=st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=6, max_size=6))
def test_round_trip_is_exact(values):
    with tempfile.TemporaryDirectory() as d:
        meta = {
            "cost": np.float64(0.0123),
            "optimizer": "pso",
            "seed": np.int64(1),
            "history": np.array([1.0, 0.5]),
        }
        p = save_gains(Path(d) / "g.toml", "pid", "fixed", NAMES, values, meta)
        controller, got, meta_back = load_gains(p, expected_names=NAMES)
        assert controller == "pid" and list(got) == NAMES
        assert [got[n] for n in NAMES] == [float(v) for v in values]  # bit for bit, signed zeros included
        assert all(
            math.copysign(1, got[n]) == math.copysign(1, v) for n, v in zip(NAMES, values, strict=True)
        )
        assert meta_back == {"cost": 0.0123, "optimizer": "pso", "seed": 1, "history": [1.0, 0.5]}
        assert sorted(x.name for x in Path(d).iterdir()) == ["g.toml"]  # no temporary file left


def test_file_is_human_editable_and_read_gains_gives_arith(tmp_path):
    p = write(tmp_path, GOOD + "\n[meta]\ncost = 0.5\n")
    g = read_gains(p, NAMES, BOUNDS)
    assert g.controller == "pid" and g.arith == "fixed" and g.meta == {"cost": 0.5}
    assert g.values["ki1"] == 10.0 and isinstance(g.values["ki1"], float)  # TOML integers accepted
    save_gains(p, "smc", "float", ["s1", "k1"], [1.5, 2.0])
    text = p.read_text()
    assert 'controller = "smc"' in text and "[gains]" in text and "s1 = 1.5" in text and "[meta]" not in text


def test_bounds_as_mapping_and_unordered_file(tmp_path):
    p = write(tmp_path, "kd1 = 1.0\nkp1 = 2.0\n")
    _, values, _ = load_gains(p, ["kp1", "kd1"], {"kp1": (0.0, 3.0), "kd1": (1.0, 1.0)})
    assert list(values.items()) == [("kp1", 2.0), ("kd1", 1.0)]  # ordered like expected_names
    _, values, _ = load_gains(p)
    assert list(values) == ["kd1", "kp1"]


@pytest.mark.parametrize(
    "gains, match",
    [
        (GOOD.replace("kd2 = 2.0\n", ""), r"gain 'kd2' is missing.*allowed range \[0.0, 50.0\]"),
        (GOOD + "kx = 1.0\n", r"unknown gain 'kx' = 1.0"),
        (GOOD.replace("kp1 = 120.0", "kp1 = nan"), r"gain 'kp1' = nan is not finite.*\[0.0, 500.0\]"),
        (GOOD.replace("kp1 = 120.0", "kp1 = -inf"), r"gain 'kp1' = -inf is not finite"),
        (GOOD.replace("kp1 = 120.0", 'kp1 = "120"'), r"gain 'kp1' = '120' is not a number.*\[0.0, 500.0\]"),
        (GOOD.replace("kp1 = 120.0", "kp1 = true"), r"gain 'kp1' = True is not a number"),
        (GOOD.replace("kp1 = 120.0", "kp1 = [1.0]"), r"gain 'kp1' = \[1.0\] is not a number"),
        (
            GOOD.replace("kd1 = 4.5", "kd1 = 50.5"),
            r"gain 'kd1' = 50.5 is out of bounds \(allowed range \[0.0, 50.0\]\)",
        ),
        (GOOD.replace("ki2 = 5.0", "ki2 = -0.1"), r"gain 'ki2' = -0.1 is out of bounds"),
    ],
)
def test_each_gain_error_names_file_gain_value_and_range(tmp_path, gains, match):
    p = write(tmp_path, gains)
    with pytest.raises(ValueError, match=match) as exc:
        load_gains(p, expected_names=NAMES, bounds=BOUNDS)
    assert str(p) in str(exc.value)


@pytest.mark.parametrize(
    "text, match",
    [
        ('controller = "pid"\narith = "fixed"\n', r"non-empty \[gains\] table"),
        ('controller = "pid"\narith = "fixed"\ngains = 3\n', r"\[gains\] table"),
        ('arith = "fixed"\n[gains]\nkp1 = 1.0\n', "'controller' must be a non-empty string"),
        ('controller = "pid"\n[gains]\nkp1 = 1.0\n', "'arith' must be a non-empty string"),
        ('controller = "pid"\narith = "fixed"\nmeta = 1\n[gains]\nkp1 = 1.0\n', "'meta' must be a table"),
        ("controller = pid\n", "not a valid TOML"),
    ],
)
def test_file_level_errors(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ValueError, match=match) as exc:
        load_gains(p)
    assert str(p) in str(exc.value)


def test_missing_file_and_unnamed_bounds(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        load_gains(tmp_path / "nope.toml")
    p = write(tmp_path, "a = 1.0\nb = 5.0\n")
    unnamed = Bounds([0.0, 0.0], [2.0, 2.0])
    with pytest.raises(ValueError, match=r"gain 'b' = 5.0 is out of bounds \(allowed range \[0.0, 2.0\]\)"):
        load_gains(p, expected_names=["a", "b"], bounds=unnamed)
    with pytest.raises(ValueError, match="bounds without names"):
        load_gains(p, bounds=unnamed)


@pytest.mark.parametrize(
    "args, match",
    [
        (("pid", "fixed", ["a", "b"], [1.0]), "2 gain names for 1 values"),
        (("pid", "fixed", ["a", "a"], [1.0, 2.0]), "unique"),
        (("pid", "fixed", ["a b"], [1.0]), "bare TOML key"),
        (("pid", "fixed", ["a"], [math.inf]), "'a' = inf is not finite"),
        (("", "fixed", ["a"], [1.0]), "'controller'"),
    ],
)
def test_save_rejects_bad_gains_and_leaves_the_old_file(tmp_path, args, match):
    p = save_gains(tmp_path / "g.toml", "pid", "fixed", ["a"], [1.0])
    before = p.read_bytes()
    with pytest.raises(ValueError, match=match):
        save_gains(p, *args)
    assert p.read_bytes() == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["g.toml"]


def test_failed_write_leaves_no_temporary(tmp_path):
    p = save_gains(tmp_path / "g.toml", "pid", "fixed", ["a"], [1.0])
    with pytest.raises(TypeError):
        save_gains(p, "pid", "fixed", ["a"], [2.0], meta={"obj": object()})  # not TOML-serialisable
    assert load_gains(p)[1] == {"a": 1.0}
    assert sorted(x.name for x in tmp_path.iterdir()) == ["g.toml"]


def test_failed_rename_cleans_up_the_temporary(tmp_path, monkeypatch):
    p = save_gains(tmp_path / "g.toml", "pid", "fixed", ["a"], [1.0])

    def broken_replace(src, dst):
        assert Path(src).exists() and Path(src).parent == tmp_path  # written beside the target first
        raise OSError("disk full")

    monkeypatch.setattr("hil.files.os.replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        save_gains(p, "pid", "fixed", ["a"], [2.0])
    assert load_gains(p)[1] == {"a": 1.0}
    assert sorted(x.name for x in tmp_path.iterdir()) == ["g.toml"]


# ---------------------------------------------------------------------------------------------- options
def _table(controller: str):
    from firmware.registry import controller_options

    return controller_options(controller)


@given(phi=st.one_of(st.just(0.0), st.floats(1e-3, 100.0)), fc=st.floats(1e-3, 500.0))
def test_options_round_trip_exactly(phi, fc):
    with tempfile.TemporaryDirectory() as d:
        p = save_gains(Path(d) / "g.toml", "smc", "fixed", ["s1", "k1", "s2", "k2"], [20.0, 4.0, 20.0, 4.0],
                       options={"fc_hz": fc, "phi": phi})
        g = read_gains(p, controller="smc", options=_table("smc"))
        assert g.options == {"fc_hz": fc, "phi": phi}  # bit for bit
        assert "[options]" in p.read_text()
    with tempfile.TemporaryDirectory() as d:
        p = save_gains(Path(d) / "g.toml", "pid", "fixed", NAMES, np.ones(6), options={"feedforward": False})
        g = read_gains(p, options=_table("pid"))
        assert g.options == {"feedforward": False} and g.options["feedforward"] is False


def test_file_without_options_reads_as_empty_and_is_written_without_a_table(tmp_path):
    p = write(tmp_path, GOOD)
    assert read_gains(p, NAMES, BOUNDS, controller="pid", options=_table("pid")).options == {}
    save_gains(p, "pid", "fixed", NAMES, np.ones(6), options={})
    assert "[options]" not in p.read_text()


def test_a_hand_written_options_table(tmp_path):
    p = write(tmp_path, GOOD + "\n[options]\nfeedforward = false\nfc_hz = 40\n")
    g = read_gains(p, NAMES, BOUNDS, options=_table("pid"))
    assert g.options == {"feedforward": False, "fc_hz": 40.0} and isinstance(g.options["fc_hz"], float)


@pytest.mark.parametrize(
    "controller, table, match",
    [
        ("pid", "phi = 0.5", r"unknown option 'phi' = 0.5 for controller 'pid'; allowed: \['fc_hz', "
                             r"'feedforward'\]"),
        ("pid", "feedforward = 1", r"option feedforward = 1 is not a bool \(allowed: true or false\)"),
        ("pid", 'feedforward = "off"', r"option feedforward = 'off' is not a bool"),
        ("smc", "phi = -0.5", r"option phi = -0.5 is outside the allowed range 0 or \[0.001, 100.0\]"),
        ("smc", "phi = 1e-4", r"option phi = 0.0001 is outside the allowed range"),
        ("smc", "phi = nan", r"option phi = nan is outside the allowed range"),
        ("smc", "phi = true", r"option phi = True is not a number \(allowed range 0 or \[0.001, 100.0\]\)"),
        ("flic", "fc_hz = 600.0", r"option fc_hz = 600.0 is outside the allowed range \(0, 500.0\]"),
    ],
)
def test_each_option_error_names_file_option_value_and_range(tmp_path, controller, table, match):
    p = tmp_path / "g.toml"
    p.write_text(f'controller = "{controller}"\narith = "fixed"\n[gains]\na = 1.0\n[options]\n{table}\n')
    with pytest.raises(ValueError, match=match) as exc:
        read_gains(p, options=_table(controller))
    assert str(p) in str(exc.value)


def test_option_table_and_controller_errors(tmp_path):
    p = write(tmp_path, GOOD, head='controller = "pid"\narith = "fixed"\noptions = 3\n')
    with pytest.raises(ValueError, match="'options' must be a table, got int"):
        read_gains(p)
    p = write(tmp_path, GOOD + '\n[options]\nphi = "x"\n')
    with pytest.raises(ValueError, match="option 'phi' = 'x' must be a bool or a number"):
        read_gains(p)  # without the controller's table: only the TOML type is checked
    p = write(tmp_path, GOOD)
    with pytest.raises(ValueError, match=r"is for controller 'pid', the command runs 'smc'") as exc:
        read_gains(p, controller="smc")
    assert str(p) in str(exc.value)


@pytest.mark.parametrize(
    "options, match",
    [({"phi": math.nan}, "option 'phi' = nan must be a bool or a finite number"),
     ({"phi": "0"}, "option 'phi' = '0' must be a bool or a finite number"),
     ({"a b": 1.0}, "option name 'a b' must be a bare TOML key")],
)
def test_save_rejects_bad_options_and_leaves_the_old_file(tmp_path, options, match):
    p = save_gains(tmp_path / "g.toml", "pid", "fixed", ["a"], [1.0])
    before = p.read_bytes()
    with pytest.raises(ValueError, match=match):
        save_gains(p, "pid", "fixed", ["a"], [1.0], options=options)
    assert p.read_bytes() == before


# ------------------------------------------------------------- what is wrong, and which firmware it is for
PID = ["kp1", "ki1", "kd1", "kp2", "ki2", "kd2"]  # firmware.registry's order for pid
PID_GOOD = "kp1 = 120.0\nki1 = 10.0\nkd1 = 4.5\nkp2 = 80.0\nki2 = 5.0\nkd2 = 2.0\n"
SMC_FILE = 'controller = "smc"\narith = "float"\n[gains]\ns1 = 25.0\nk1 = 5.0\ns2 = 22.0\nk2 = 3.5\n'


def test_a_typod_gain_is_named_with_the_nearest_valid_name_and_the_valid_ones(tmp_path):
    p = write(tmp_path, PID_GOOD.replace("kp1 = ", "kpp1 = "))
    with pytest.raises(ValueError) as exc:
        load_firmware_gains(p, "pid", "fixed")
    assert str(exc.value) == (
        f"{p}: unknown gain 'kpp1' = 120.0 for controller 'pid' (did you mean 'kp1'?); "
        f"allowed: {PID}")  # not "gain 'kp1' is missing": the typo is what to fix
    p = write(tmp_path, PID_GOOD + "gain = 1.0\n")  # nothing close: no guess, still the list
    with pytest.raises(ValueError) as exc:
        read_gains(p, PID)
    assert str(exc.value) == f"{p}: unknown gain 'gain' = 1.0 for controller 'pid'; allowed: {PID}"


@pytest.mark.parametrize(
    "text, message",
    [
        ('controller = "pid"\narith = "fixed"\n[gain]\nkp1 = 1.0\n',
         "unknown table [gain] (did you mean 'gains'?); allowed at the top: controller = \"...\", "
         "arith = \"...\", [gains], [options], [meta]"),
        ('controller = "pid"\narith = "fixed"\n[option]\nphi = 1.0\n[gains]\nkp1 = 1.0\n',
         "unknown table [option] (did you mean 'options'?); allowed at the top"),
        ('controler = "pid"\narith = "fixed"\n[gains]\nkp1 = 1.0\n',
         "unknown top-level key 'controler' = 'pid' (did you mean 'controller'?); allowed at the top"),
        ('controller = "pid"\narith = "fixed"\nkp1 = 1.0\n[gains]\nki1 = 1.0\n',
         "unknown top-level key 'kp1' = 1.0 (a gain or an option? they go under [gains] or [options]); "
         "allowed at the top"),
        ('[gains]\nkp1 = 1.0\ncontroller = "pid"\narith = "fixed"\n',
         "'controller' is inside [gains]; a TOML key belongs to the table above it, so put controller = ... "
         "at the top of the file, before [gains]"),
    ],
)
def test_unknown_top_level_keys_and_tables_are_named(tmp_path, text, message):
    p = tmp_path / "g.toml"
    p.write_text(text)
    for load in (lambda: read_gains(p), lambda: load_firmware_gains(p, None, None)):
        with pytest.raises(ValueError) as exc:
            load()
        assert str(exc.value).startswith(f"{p}: {message}")


def test_a_typod_option_is_named_with_the_nearest_valid_name(tmp_path):
    p = write(tmp_path, PID_GOOD + "[options]\nfc_hx = 40.0\n")
    with pytest.raises(ValueError) as exc:
        load_firmware_gains(p, "pid", "fixed")
    assert str(exc.value) == (f"{p}: unknown option 'fc_hx' = 40.0 for controller 'pid' (did you mean "
                              f"'fc_hz'?); allowed: ['fc_hz', 'feedforward']")


def test_a_file_for_another_controller_is_refused_saying_so(tmp_path):
    p = tmp_path / "smc.toml"
    p.write_text(SMC_FILE)
    with pytest.raises(ValueError) as exc:
        load_firmware_gains(p, "pid", "float")
    assert str(exc.value) == (f"gains file {p} is for controller 'smc', the command runs 'pid': "
                              f"pass --controller smc or another file")
    with pytest.raises(ValueError, match="is for controller 'smc', the command runs 'flic'"):
        load_firmware_gains(p, "flic", None)  # checked before the arith, which the caller left open


def test_controller_and_arith_none_take_the_files(tmp_path):
    p = tmp_path / "smc.toml"
    p.write_text(SMC_FILE + "[options]\nphi = 0.25\n")
    fw, gains = load_firmware_gains(p, None, None)
    assert (fw.controller, fw.arith) == ("smc", "float")
    assert fw.options["phi"] == 0.25 and list(gains) == [25.0, 5.0, 22.0, 3.5]
    fw2, gains2 = load_firmware_gains(p, "smc", "float")  # explicit and consistent: the same firmware
    assert fw2 is fw and np.array_equal(gains2, gains)
    fw3, _ = load_firmware_gains(p, None, "float", {"phi": 0.0})  # overrides still win over the file
    assert fw3.options["phi"] == 0.0


def test_an_explicit_other_arith_is_refused_saying_how_to_proceed(tmp_path):
    p = tmp_path / "smc.toml"
    p.write_text(SMC_FILE)
    with pytest.raises(ValueError) as exc:
        load_firmware_gains(p, "smc", "fixed")
    assert str(exc.value) == (
        f"gains file {p} is for arith 'float', the command runs 'fixed': leave --arith out (or pass "
        f"--arith float) to use the file's; to run these SI gains in 'fixed' on purpose, set "
        f'arith = "fixed" in the file')
    with pytest.raises(ValueError, match="is for arith 'float', the command runs 'fixed'"):
        read_gains(p, arith="fixed")
    p.write_text(SMC_FILE.replace('arith = "float"', 'arith = "fixed"'))  # the advised edit: now it runs
    fw, _ = load_firmware_gains(p, "smc", "fixed")
    assert fw.arith == "fixed"


@pytest.mark.parametrize(
    "head, message",
    [('controller = "pdi"\narith = "fixed"\n',
      f"controller = 'pdi' is not known (did you mean 'pid'?); allowed: {list(BUILTIN_CONTROLLERS)}"),
     ('controller = "pid"\narith = "fixd"\n',
      "arith = 'fixd' is not known (did you mean 'fixed'?); allowed: ['fixed', 'float']")],
)
def test_a_file_naming_an_unknown_controller_or_arith(tmp_path, head, message):
    p = write(tmp_path, PID_GOOD, head=head)
    with pytest.raises(ValueError) as exc:
        load_firmware_gains(p, None, None)
    assert str(exc.value) == f"{p}: {message}"


def test_without_a_file_controller_and_arith_must_be_named():
    fw, gains = load_firmware_gains(None, "pid", "fixed")
    assert np.array_equal(gains, fw.default_gains) and gains is not fw.default_gains
    with pytest.raises(ValueError, match=r"controller = None: without a gains file, name the controller"):
        load_firmware_gains(None, None, "fixed")
    with pytest.raises(ValueError, match=r"arith = None: without a gains file, name the arith"):
        load_firmware_gains(None, "pid", None)


def test_a_correct_file_loads_as_before(tmp_path):
    """Explicit, consistent controller and arith: the firmware of the file's options, gains in order."""
    from firmware.registry import make_firmware

    p = write(tmp_path, "kd2 = 2.0\n" + PID_GOOD.replace("kd2 = 2.0\n", "") + "[options]\nfc_hz = 40\n")
    fw, gains = load_firmware_gains(p, "pid", "fixed", {"feedforward": False})
    assert fw is make_firmware("pid", "fixed", fc_hz=40.0, feedforward=False)
    assert list(fw.gain_names) == PID
    assert gains.tolist() == [120.0, 10.0, 4.5, 80.0, 5.0, 2.0] and gains.dtype == np.float64
    assert load_firmware_gains(p, None, None, {"feedforward": False})[0] is fw
