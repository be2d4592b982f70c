"""Build ``firmware/c`` with gcc into a shared library (cached by source hash) and load it with ctypes.

Used by the tests to run the C reference next to the Python routines. Flags: :data:`CFLAGS`
(``-std=c99 -O2 -Wall -Wextra -Werror -pedantic -ffp-contract=off -fPIC``), plus
``-fsanitize=undefined -fno-sanitize-recover`` with ``sanitize=True`` (any undefined behaviour aborts).
The library goes to ``$DSPTWIN_CBUILD_DIR`` or ``~/.cache/dsptwin/cbuild``, named by the SHA-256 of the
sources and flags; it is linked under a temporary name and renamed, so concurrent builds are safe.

The C firmware is built for one board (``firmware/c/board.h``): the study's by default, another with
``board_header=(file name, text)`` (:func:`firmware.peripherals.board_header`), which is written into a
folder of its own under the build directory and selected with ``-DDSPTWIN_BOARD_HEADER="<file name>"``.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

C_DIR = Path(__file__).resolve().parent / "c"
CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-ffp-contract=off", "-fPIC")
SANITIZE_FLAGS = ("-fsanitize=undefined", "-fno-sanitize-recover")

_LOADED: dict[Path, ctypes.CDLL] = {}


def sources() -> list[Path]:
    """All C sources and headers of the firmware, sorted."""
    return sorted(p for p in C_DIR.iterdir() if p.suffix in (".c", ".h"))


def build_dir() -> Path:
    """Directory of the cached libraries."""
    env = os.environ.get("DSPTWIN_CBUILD_DIR")
    return Path(env) if env else Path.home() / ".cache" / "dsptwin" / "cbuild"


def board_dir(header_name: str, text: str) -> Path:
    """A folder (under :func:`build_dir`, named by the header's SHA-256) holding the board header
    ``header_name`` with ``text``, written atomically; the same folder for the same header."""
    if not re.fullmatch(r"[A-Za-z0-9_.-]+\.h", header_name):
        raise ValueError(f"board header name {header_name!r} must be a plain file name ending in .h")
    h = hashlib.sha256(header_name.encode() + b"\0" + text.encode()).hexdigest()[:20]
    folder = build_dir() / f"board_{h}"
    path = folder / header_name
    if not (path.exists() and path.read_text() == text):
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(suffix=".h", dir=folder)
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    return folder


def board_flags(header_name: str, text: str) -> tuple[tuple[str, ...], Path]:
    """``(flags, include folder)`` that build ``firmware/c`` for the board header ``header_name``."""
    return (f'-DDSPTWIN_BOARD_HEADER="{header_name}"',), board_dir(header_name, text)


def build(sanitize: bool = False, cc: str = "gcc", extra_flags: tuple[str, ...] = (),
          extra_dir: Path | None = None, name: str = "fw",
          board_header: tuple[str, str] | None = None) -> Path:
    """Compile ``firmware/c/*.c`` into a shared library, or return the cached one.

    Parameters
    ----------
    sanitize : bool
        Add UBSan (``-fsanitize=undefined -fno-sanitize-recover``).
    cc : str
        Compiler executable.
    extra_flags : tuple of str
        Further compiler flags (part of the cache key).
    extra_dir : Path, optional
        A further folder of C sources and headers compiled into the same library (e.g. ``benchmarks/c``,
        which links the firmware with a C plant); it is also on the include path.
    name : str
        Library name stem (``libdsptwin_<name>_<hash>.so``).
    board_header : (str, str), optional
        ``(file name, text)`` of the board header to build for (:func:`board_flags`; part of the cache key);
        default the study's board (``board_prm2dof.h``).

    Returns
    -------
    Path
        The shared library.

    Raises
    ------
    RuntimeError
        If the compiler is missing or the build fails (with the compiler's messages).
    """
    if shutil.which(cc) is None:
        raise RuntimeError(f"C compiler {cc!r} not found: install gcc to build firmware/c")
    flags = CFLAGS + (SANITIZE_FLAGS if sanitize else ()) + tuple(extra_flags)
    srcs = sources()
    if extra_dir is not None:
        srcs += sorted(p for p in extra_dir.iterdir() if p.suffix in (".c", ".h"))
    board_include: list[str] = []
    if board_header is not None:
        b_flags, b_dir = board_flags(*board_header)
        flags += b_flags
        srcs.append(b_dir / board_header[0])
        board_include = ["-I", str(b_dir)]
    h = hashlib.sha256(" ".join((cc,) + flags).encode())
    for p in srcs:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    out_dir = build_dir()
    out_dir.mkdir(parents=True, exist_ok=True)
    lib = out_dir / f"libdsptwin_{name}_{h.hexdigest()[:20]}.so"
    if lib.exists():
        return lib
    c_files = [str(p) for p in srcs if p.suffix == ".c"]
    includes = ["-I", str(C_DIR)] + (["-I", str(extra_dir)] if extra_dir else []) + board_include
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out_dir)
    os.close(fd)
    cmd = [cc, *flags, "-shared", *includes, *c_files, "-o", tmp, "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        os.unlink(tmp)
        raise RuntimeError(f"building {name} failed:\n{' '.join(cmd)}\n{proc.stdout}{proc.stderr}")
    os.replace(tmp, lib)
    return lib


_I64 = ctypes.c_int64
_I32 = ctypes.c_int32
_F32 = ctypes.c_float
_P = ctypes.c_void_p


#: Functions a board's build may leave out: the PID on a board whose joints' full scales differ.
_OPTIONAL = frozenset({"pid_run_iq", "pid_run_f32"})


def _declare(lib: ctypes.CDLL) -> None:
    sigs = {
        "f32_expf": ([_F32], _F32), "f32_sinf": ([_F32], _F32), "f32_cosf": ([_F32], _F32),
        "f32_atanf": ([_F32], _F32), "f32_atan2f": ([_F32, _F32], _F32), "f32_sqrtf": ([_F32], _F32),
        "f32_ldexpf": ([_F32, _I32], _F32),
        "model_feedforward": ([_P] + [_F32] * 6 + [_P], None),
        "traj_reference": ([_P, _I64, _P], None),
        "task_circle_reference": ([_P, _I64, _I32, _P], None),
        "task_helix_reference": ([_P, _I64, _I32, _P], None),
        "task_quintic_reference": ([_P, _I64, _I32, _P], None),
        "task_helix_ik": ([_P, _F32, _F32, _F32, _P], None),
        "task_setpoint_reference": ([_P, _I64, _I32, _P], None),
        "task_model_feedforward": ([_P, _P, _I32, _P], None),
        "rnea_inverse_dynamics": ([_P, _I32, _P, _P, _P, _P], None),
        "task_contour_reference": ([_P, _I64, _I32, _P], None),
        "task_contour_position_reference": ([_P, _F32, _P], None),
        "task_circle_feedforward": ([_P, _I32, _P], None), "task_zero_feedforward": ([_P, _I32, _P], None),
        "isr_task": ([_P, _I64, _P], None), "isr_layout_constants": ([_P], None),
        "traj_ik": ([_P, _F32, _F32, _P, _P], None),
        "qep_counts": ([_I64], _I64), "qep_in_range": ([_I32, _I64], _I32),
        "qep_angle_iq": ([_I32, _I64], _I64), "qep_angle_f32": ([_I32, _I64], _F32),
        "pwm_from_volts_iq": ([_I32, _I64, _P, _P], None), "pwm_from_volts_f32": ([_I32, _F32, _P, _P], None),
        "periph_constants": ([_P], None), "periph_constants_f32": ([_P], None),
        "periph_constants_f64": ([_P], None),
        "pid_run_iq": ([_P] * 5, None), "pid_run_f32": ([_P] * 5, None),
        "isr_run_iq": ([_P, _P, _I32, _P, _P, _I32, _P, _P, _P, _P], None),
        "isr_run_f32": ([_P, _P, _I32, _P, _P, _I32, _P, _P, _P, _P], None),
        "isr_run_trace_iq": ([_P, _P, _I32, _P, _I64, _P, _P, _P, _P, _P, _P], None),
        "isr_run_trace_f32": ([_P, _P, _I32, _P, _I64, _P, _P, _P, _P, _P, _P], None),
        "iqt_mpy": ([_I64, _I64, _I32], _I64), "iqt_rmpy": ([_I64, _I64, _I32], _I64),
        "iqt_rsmpy": ([_I64, _I64, _I32], _I64), "iqt_smpy": ([_I64, _I64, _I32], _I64),
        "iqt_div": ([_I64, _I64, _I32], _I64), "iqt_add": ([_I64, _I64], _I64),
        "iqt_sub": ([_I64, _I64], _I64), "iqt_adds": ([_I64, _I64], _I64), "iqt_subs": ([_I64, _I64], _I64),
        "iqt_from_f32": ([_F32, _I32], _I64), "iqt_to_f32": ([_I64, _I32], _F32),
        "iqt_sat": ([_I64, _I64, _I64], _I64), "iqt_shl_sat": ([_I64, _I32], _I64),
    }
    for name, (args, res) in sigs.items():
        if name in _OPTIONAL and not hasattr(lib, name):
            continue
        fn = getattr(lib, name)
        fn.argtypes = args
        fn.restype = res


def load(sanitize: bool = False, board_header: tuple[str, str] | None = None) -> ctypes.CDLL:
    """Build (if needed) and load the firmware C library, with ctypes signatures declared.

    Parameters
    ----------
    sanitize : bool
        With UBSan.
    board_header : (str, str), optional
        ``(file name, text)`` of the board to build for (:func:`build`); default the study's.
    """
    path = build(sanitize=sanitize, board_header=board_header)
    if path not in _LOADED:
        lib = ctypes.CDLL(str(path))
        _declare(lib)
        _LOADED[path] = lib
    return _LOADED[path]


def load_for(fw, sanitize: bool = False) -> ctypes.CDLL:
    """The firmware C library built for the board and task of firmware ``fw`` (a
    :class:`firmware.registry.Firmware`): :func:`load` with its board header."""
    from firmware import peripherals

    text = peripherals.board_header(fw.io, fw.task)
    return load(sanitize, (peripherals.board_header_name(fw.io, fw.task), text))


def ptr(arr: np.ndarray) -> int:
    """Address of a C-contiguous numpy array, for the ``void *`` arguments."""
    if not arr.flags.c_contiguous:
        raise ValueError("array must be C-contiguous")
    return arr.ctypes.data


def fn_ptr(lib: ctypes.CDLL, name: str) -> int:
    """Address of a C function (e.g. a controller step passed to ``isr_run_*``)."""
    return ctypes.cast(getattr(lib, name), ctypes.c_void_p).value
