"""The exported C header: a C program that includes it and the firmware/c sources runs the exported
controller, with the options it was exported with, on a closed-loop input trace and gives bit-identical
output to the Python firmware; for an N-joint firmware with the board header exported beside it, and a
header compiled against another board than its own is refused at compile time."""

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from firmware import cbuild, make_firmware
from firmware.peripherals import board_header
from hil.loop import simulate
from hil.system import load_system
from tuning.export import (
    board_header_name,
    c_float,
    c_int32,
    encoded_layout,
    header_text,
    ships_with_firmware,
    write_header,
)

ROOT = Path(__file__).resolve().parents[2]

MAIN_C = r"""
#include <stdio.h>
#include <stdlib.h>
#include "isr.h"
#include "HEADER"

int main(int argc, char **argv) {
    FILE *in, *out;
    int64_t n, k, sys[N_SYS] = {0};
    CTYPE ctrl[N_ISR + N_CTRL] = {0};
    int64_t *counts, *pwm;
    int32_t *rx;
    float *dbg;
    if (argc != 3) return 2;
    in = fopen(argv[1], "rb");
    if (!in || fread(&n, sizeof n, 1, in) != 1) return 3;
    counts = malloc((size_t)n * BOARD_N_JOINTS * sizeof *counts);
    rx = malloc((size_t)n * sizeof *rx); pwm = malloc((size_t)n * N_PWM * sizeof *pwm);
    dbg = malloc((size_t)n * N_DBG * sizeof *dbg);
    if (fread(counts, sizeof *counts, (size_t)n * BOARD_N_JOINTS, in) != (size_t)n * BOARD_N_JOINTS) return 4;
    fclose(in);
    for (k = 0; k < n; k++) rx[k] = 1;
    sys[SYS_STATE] = STATE_RUN;
    sys[SYS_SAFE] = DRIVE_BRAKE; /* as Python's new_sys_state() */
    isr_run_trace_SFX(sys, ctrl, N_CTRL, GAINS, n, counts, rx, pwm, dbg, STEP, dsptwin_task_data);
    out = fopen(argv[2], "wb");
    if (!out) return 5;
    fwrite(pwm, sizeof *pwm, (size_t)n * N_PWM, out);
    fwrite(dbg, sizeof *dbg, (size_t)n * N_DBG, out);
    fclose(out);
    return 0;
}
"""


def test_c_literals_read_back_exactly() -> None:
    assert c_float(150.0) == "150.0f"
    for x in (0.1, 1.0 / 3.0, 1e-30, -123456.789, 3.4e38):
        text = c_float(x)
        assert text.endswith("f") and np.float32(float(text[:-1])) == np.float32(x)  # what a C compiler reads
    assert c_int32(-(2**31)) == "(-2147483647 - 1)"
    with pytest.raises(ValueError, match="not finite"):
        c_float(float("nan"))


def test_header_names_provenance_and_guard() -> None:
    fw = make_firmware("pid", "fixed")
    text = header_text(fw, fw.default_gains, {"cost": "mrse_deg", "cost_value": 0.01, "optimizer": "pso",
                                              "seed": 7, "project_version": "0.1.0", "date": "2026-12-12"})
    assert "#ifndef DSPTWIN_GAINS_PID_FIXED_H" in text and text.rstrip().endswith("*/")
    kp1 = float(fw.default_gains[0])
    for word in ("pso", "seed: 7", "mrse_deg = 0.01", "2026-12-12", "0.1.0", f"DSPTWIN_PID_KP1_F32 {kp1}f"):
        assert word in text
    assert f"/* Q16 = {kp1:g} */" in text


def _defines(text: str) -> dict[str, str]:
    return dict(re.findall(r"^#define (\w+) (.+?)(?: /\*.*)?$", text, re.M))


@pytest.mark.parametrize(("controller", "options", "define", "literal"), [
    ("smc", {}, "DSPTWIN_SMC_PHI_F32", "0.0f"),
    ("smc", {"phi": 0.5}, "DSPTWIN_SMC_PHI_F32", "0.5f"),
    ("smc", {"phi": 1e-3}, "DSPTWIN_SMC_PHI_F32", c_float(1e-3)),
    ("pid", {}, "DSPTWIN_PID_FEEDFORWARD", "1"),
    ("pid", {"feedforward": False}, "DSPTWIN_PID_FEEDFORWARD", "0"),
    ("flic", {"feedforward": False}, "DSPTWIN_FLIC_FEEDFORWARD", "0"),
])
@pytest.mark.parametrize("arith", ["fixed", "float"])
def test_header_states_the_options_and_encodes_them(controller, options, define, literal, arith) -> None:
    """Round trip: the option read back from the header is the firmware's (float32 for numbers), and the
    encoded array written there is the array the firmware runs (1/phi, feed-forward flags)."""
    fw = make_firmware(controller, arith, **options)
    text = header_text(fw, fw.default_gains)
    defs = _defines(text)
    assert defs[define] == literal
    name = define.split("_", 2)[2].removesuffix("_F32").lower()
    value = fw.options[name]
    if isinstance(value, bool):
        assert int(defs[define]) == int(value)
    else:
        assert np.float32(float(defs[define][:-1])) == np.float32(value)
    assert f"{name} = {str(value).lower() if isinstance(value, bool) else repr(value)}" in text  # provenance
    init = re.search(r"_GAINS_\w+_INIT \{ \\\n(.*?)\}", text, re.S).group(1)
    written = [v.split(",")[0].strip() for v in init.strip().splitlines()]
    encoded = fw.encode_gains(fw.default_gains)
    if fw.arith == "fixed":
        assert [int(v) for v in written] == [int(a) for a in encoded]
    else:
        assert np.array([float(v[:-1]) for v in written], np.float32).tobytes() == encoded.tobytes()
    assert len(encoded_layout(fw)) == encoded.size


CASES = [("pid", "fixed", {}), ("pid", "float", {"feedforward": False}), ("flic", "fixed", {}),
         ("flic", "float", {"feedforward": False}), ("smc", "fixed", {}), ("smc", "float", {"phi": 0.5})]


@pytest.mark.parametrize(("controller", "arith", "options"), CASES,
                         ids=[f"{c}-{a}-{'-'.join(f'{k}={v}' for k, v in o.items()) or 'default'}"
                              for c, a, o in CASES])
def test_exported_header_compiles_and_runs_bit_exact(tmp_path: Path, controller: str, arith: str,
                                                     options: dict) -> None:
    if shutil.which("gcc") is None:
        pytest.fail("gcc is required to build the firmware C sources")
    fw = make_firmware(controller, arith, **options)
    lo, hi = fw.gain_bounds
    gains = np.clip(fw.default_gains * np.linspace(1.3, 0.7, fw.default_gains.size), lo, hi)  # not defaults
    header = write_header(tmp_path / f"gains_{controller}_{arith}.h", fw, gains, {"cost": "mrse_deg"})
    assert_header_runs_bit_exact(tmp_path, fw, gains, header)


def _dh3():
    return load_system(ROOT / "arms" / "dh3dof.toml")


@pytest.mark.parametrize("arith", ["fixed", "float"])
def test_n_joint_header_comes_with_its_board_header_and_runs_bit_exact(tmp_path: Path, arith: str) -> None:
    """An N-joint firmware's export: the gains header and, beside it, the board header the firmware sources
    compile against (N and the eQEP/ePWM constants and the task from it); the closed loop's counts through
    the C give the Python ISR's outputs."""
    system = _dh3()
    fw = system.firmware("pid", arith, feedforward=False)
    assert fw.n_joints == 3 and not ships_with_firmware(fw)
    gains = fw.default_gains * np.linspace(1.2, 0.8, fw.default_gains.size)
    header = write_header(tmp_path / f"gains_pid_{arith}.h", fw, gains, {"cost": "mrse_deg"})
    board = tmp_path / board_header_name(fw)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([header.name, board.name])
    assert board.read_text() == board_header(fw.io, fw.task)
    assert "#define BOARD_N_JOINTS 3" in board.read_text()
    text = header.read_text()
    assert f'#define DSPTWIN_GAINS_BOARD_HEADER "{board.name}"' in text and "board: dh3dof (3 joints)" in text
    assert_header_runs_bit_exact(tmp_path, fw, gains, header, plant=system.arm)


def test_a_header_built_against_another_board_is_refused_naming_the_flag(tmp_path: Path) -> None:
    fw = _dh3().firmware("pid", "fixed", feedforward=False)
    write_header(tmp_path / "gains.h", fw, fw.default_gains)
    (tmp_path / "main.c").write_text('#include "gains.h"\nint main(void) { return 0; }\n')
    cmd = ["gcc", *cbuild.CFLAGS, f"-I{cbuild.C_DIR}", f"-I{tmp_path}", "-c", str(tmp_path / "main.c"),
           "-o", str(tmp_path / "main.o")]
    proc = subprocess.run(cmd, capture_output=True, text=True)  # the default board: refused
    assert proc.returncode != 0
    assert f'DSPTWIN_BOARD_HEADER=\\"{board_header_name(fw)}\\"' in proc.stderr, proc.stderr
    assert "gains for board dh3dof running task dh3-helix" in proc.stderr
    proc = subprocess.run(cmd[:1] + [f'-DDSPTWIN_BOARD_HEADER="{board_header_name(fw)}"'] + cmd[1:],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    default = write_header(tmp_path / "default.h", make_firmware("pid", "fixed"), fw.default_gains[:6])
    (tmp_path / "main.c").write_text(f'#include "{default.name}"\nint main(void) {{ return 0; }}\n')
    proc = subprocess.run(cmd[:1] + [f'-DDSPTWIN_BOARD_HEADER="{board_header_name(fw)}"'] + cmd[1:],
                          capture_output=True, text=True)  # the study's gains on the 3-joint board: refused
    assert proc.returncode != 0 and "gains for board prm2dof running task prm2dof-circle" in proc.stderr


def assert_header_runs_bit_exact(tmp_path: Path, fw, gains: np.ndarray, header: Path,
                                 extra_dir: Path | None = None, plant=None) -> None:
    """Build a C program from ``header``, firmware/c (and ``extra_dir``'s sources: a user's controller), for
    the board the header names (its board header beside it unless it is firmware/c's), run it on a 3 s
    closed-loop count trace (on ``plant``, default the study's) and require the Python firmware's outputs,
    bit for bit."""
    trace = simulate(fw, gains, plant, seconds=3.0)
    counts = np.ascontiguousarray(trace.counts & 0xFFFFFFFF, np.int64)
    n, n_joints = counts.shape
    n_pwm, n_dbg = len(fw.layout.pwm), len(fw.layout.dbg)
    sfx = "iq" if fw.arith == "fixed" else "f32"
    controller, up = fw.controller, fw.controller.upper()
    main = (MAIN_C.replace("HEADER", header.name).replace("CTYPE", "int32_t" if sfx == "iq" else "float")
            .replace("N_CTRL", f"{up}_N_STATE").replace("SFX", sfx)
            .replace("GAINS", f"dsptwin_{controller}_gains_{sfx}").replace("STEP", f"{controller}_run_{sfx}"))
    (tmp_path / "main.c").write_text(main)
    exe = tmp_path / "run"
    srcs = [str(p) for p in cbuild.sources() if p.suffix == ".c"]
    includes = [f"-I{cbuild.C_DIR}", f"-I{header.parent}"]
    if extra_dir is not None:
        srcs += [str(p) for p in sorted(extra_dir.glob("*.c"))]
        includes.append(f"-I{extra_dir}")
    board = re.search(r'^#define DSPTWIN_GAINS_BOARD_HEADER "(.+)"$', header.read_text(), re.M).group(1)
    cmd = ["gcc", *cbuild.CFLAGS, "-fsanitize=undefined", "-fno-sanitize-recover",
           f'-DDSPTWIN_BOARD_HEADER="{board}"', *includes, str(tmp_path / "main.c"), *srcs, "-lm", "-o",
           str(exe)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    (tmp_path / "in.bin").write_bytes(np.int64(n).tobytes() + counts.tobytes())
    subprocess.run([str(exe), str(tmp_path / "in.bin"), str(tmp_path / "out.bin")], check=True)
    raw = (tmp_path / "out.bin").read_bytes()
    c_pwm = np.frombuffer(raw[: n * 8 * n_pwm], np.int64).reshape(n, n_pwm)
    c_dbg = np.frombuffer(raw[n * 8 * n_pwm:], np.float32).reshape(n, n_dbg)

    # The Python firmware with the same gains on the same input trace.
    s, cs = fw.new_state()
    pwm, dbg = fw.new_outputs()
    encoded = fw.encode_gains(gains)
    py_pwm, py_dbg = np.zeros((n, n_pwm), np.int64), np.zeros((n, n_dbg), np.float32)
    for k in range(n):
        fw.isr(s, cs, encoded, counts[k], True, pwm, dbg)
        py_pwm[k], py_dbg[k] = pwm, dbg
    assert np.array_equal(c_pwm, py_pwm)
    assert np.array_equal(c_dbg.view(np.uint32), py_dbg.view(np.uint32))
    # and the closed loop's own record of the commanded voltages is the same run
    v = fw.layout.dbg.index("v1")
    assert np.array_equal(py_dbg[:, v:v + n_joints].astype(np.float64), trace.volts)
    # the run drives the arm (a set-point task may leave joint 1 at rest for its first seconds)
    assert np.any(py_pwm[:, 0:2 * n_joints:2] > 0)
