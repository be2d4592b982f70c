"""A controller as one declarative object: :class:`ControllerSpec`.

A controller module (``firmware/pid.py``, ``flic.py``, ``smc.py``, or a user's own) states once:

- its **gains**, the values a user tunes (:class:`Gain`: name, unit, default per joint, bounds, meaning);
- its **encoded constants**, the entries of one joint's block of the gain array the chip reads
  (:class:`Encoded`: name, index key, Q format, how the SI value is derived from the gains and options);
- its **state**, one joint's block of the controller state (:class:`StateVar`: key, Q format, meaning);
- its **options** (:class:`Option`: e.g. SMC's ``phi``, the feed-forward switch);
- its **step factory** ``make_step(A) -> step`` (step signature of :mod:`firmware.isr`);
- its **linearisation** for the stability screen (``linearise(gains, options, joint, dt) -> (num, den)``
  of the discrete controller ``C(z)`` from the joint error to the voltage, or None where the law has none).

Everything else derives from the spec: the flat gain names (``kp1, ki1, kd1, kp2, ...``: joint-major), default
and bound arrays, the encoded layout and :meth:`ControllerSpec.encode_gains`, the index constants the step
kernel and its C twin use (``PID_X_I``, ``PID_G_KP``, ...), the C layout header ``firmware/c/<name>_layout.h``
(:meth:`ControllerSpec.layout_header`) and, for a controller with no C of its own beyond its body, the C
translation unit ``firmware/c/<name>.c`` that instantiates ``<name>_impl.h`` for both arithmetics
(:meth:`ControllerSpec.c_source`). The registry (:mod:`firmware.registry`) collects the specs; the CLI, gains
files, screening, header export and ``docs/controllers.md`` read them.

``python -m firmware.generated`` rewrites the generated C files and ``docs/controllers.md`` of the built-in
controllers (the tests check that they are fresh).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from firmware.arith import Arith
from firmware.model import MODEL

#: The control period (s): the ISR runs every 1 ms; encoded constants are derived for it.
DT_S = 1e-3

_C_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


@dataclass(frozen=True)
class Option:
    """One option of a controller, i.e. one keyword argument of its ``encode_gains``.

    Attributes
    ----------
    name : str
        Keyword (also the key in a gains file's ``[options]`` table).
    default : bool or float
        Value when not given; its type is the option's type (bool: ``True``/``False`` only).
    doc : str
        Meaning and unit, one line (the exported C header comments each option with it).
    allowed : str
        The allowed values as the error message states them, e.g. ``"(0, 500.0]"``.
    accepts : callable, optional
        ``accepts(x) -> bool`` for a finite float ``x`` (number options only).
    """

    name: str
    default: bool | float
    doc: str
    allowed: str = "true or false"
    accepts: Callable[[float], bool] | None = None

    def check(self, value: Any) -> bool | float:
        """``value`` as the option's type (``bool`` or ``float``) once it is allowed.

        Raises
        ------
        ValueError
            Naming the option, the value and the allowed values.
        """
        is_bool = isinstance(value, bool | np.bool_)
        if isinstance(self.default, bool):
            if not is_bool:
                raise ValueError(f"{self.name} = {value!r} is not a bool (allowed: {self.allowed})")
            return bool(value)
        if is_bool or not isinstance(value, int | float | np.integer | np.floating):
            raise ValueError(f"{self.name} = {value!r} is not a number (allowed range {self.allowed})")
        v = float(value)
        if not (math.isfinite(v) and (self.accepts is None or self.accepts(v))):
            raise ValueError(f"{self.name} = {v} is outside the allowed range {self.allowed}")
        return v



def check_options(options: Mapping[str, Any], table: Sequence[Option], controller: str) -> dict[str, Any]:
    """Every option of ``table``, in its order: the given ones validated, the others at their defaults.

    Raises
    ------
    ValueError
        For an option the controller does not have (naming it and the allowed ones) or a bad value.
    """
    known = {o.name: o for o in table}
    for name in options:
        if name not in known:
            raise ValueError(f"unknown option {name!r} for controller {controller!r}; "
                             f"allowed: {list(known)}")
    return {o.name: o.check(options[o.name]) if o.name in options else o.default for o in table}


def check_gains(values_si: np.ndarray, names: tuple[str, ...], lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``values_si`` as float64 after checking its shape and each gain against ``[lo, hi]`` (encode_gains).

    Raises
    ------
    ValueError
        Naming the gain, its value and the allowed range, for a wrong length, NaN or out-of-range value.
    """
    v = np.asarray(values_si, dtype=np.float64)
    if v.shape != (len(names),):
        raise ValueError(f"gains must have shape ({len(names)},) for {names}, got {v.shape}")
    for name, x, x_lo, x_hi in zip(names, v, lo, hi, strict=True):
        if not x_lo <= x <= x_hi:
            raise ValueError(f"gain {name} = {x} is outside the allowed range [{x_lo}, {x_hi}]")
    return v


@dataclass(frozen=True)
class Gain:
    """One tunable gain of a controller, present once per joint.

    Attributes
    ----------
    name : str
        Stem of the per-joint names: ``"kp"`` gives ``kp1``, ``kp2`` (gains files, CLI, reports).
    unit : str
        SI unit, e.g. ``"V/rad"`` (``"1"`` for a pure number).
    default : tuple of float
        Starting value per joint (``dsptwin simulate`` without a gains file, the tuner's start).
    lo, hi : float
        Allowed range, the tuner's search box.
    doc : str
        Meaning, one line.
    """

    name: str
    unit: str
    default: tuple[float, ...]
    lo: float
    hi: float
    doc: str


@dataclass(frozen=True)
class EncodeContext:
    """What an encoded constant is derived from, for one joint (argument of :attr:`Encoded.derive`).

    Attributes
    ----------
    gains : Mapping[str, float]
        This joint's SI gains by stem (``{"kp": 300.0, "ki": 3000.0, "kd": 8.0}``).
    options : Mapping[str, Any]
        Every option of the controller, resolved (given or default).
    joint : int
        Joint index, from 0.
    dt : float
        Control period (s).
    model : np.ndarray
        The firmware's nominal model data (:data:`firmware.model.MODEL` layout).
    """

    gains: Mapping[str, float]
    options: Mapping[str, Any]
    joint: int
    dt: float
    model: np.ndarray


@dataclass(frozen=True)
class Encoded:
    """One entry of a joint's block of the encoded gain array.

    Attributes
    ----------
    name : str
        Name in the exported C header (``ki_dt`` -> ``DSPTWIN_PID_KI_DT1_IQ``) and in reports.
    key : str
        Index key: the step kernel's ``G_<key>`` and the C ``<NAME>_G_<key>``.
    q : int
        Q format of the IQ encoding (0 for a 0/1 flag).
    derive : callable
        ``derive(ctx: EncodeContext) -> float``: the SI value from the joint's gains and the options.
    doc : str
        Meaning and unit, one line.
    """

    name: str
    key: str
    q: int
    derive: Callable[[EncodeContext], float]
    doc: str


@dataclass(frozen=True)
class StateVar:
    """One entry of a joint's block of the controller state (all zeros is the reset state).

    Attributes
    ----------
    key : str
        Index key: the step kernel's ``X_<key>`` and the C ``<NAME>_X_<key>``.
    q : int
        Q format in the IQ arithmetic (0 for a flag).
    doc : str
        Meaning and unit, one line.
    """

    key: str
    q: int
    doc: str


Linearise = Callable[[Mapping[str, float], Mapping[str, Any], int, float],
                     "tuple[np.ndarray, np.ndarray] | None"]


@dataclass(frozen=True)
class ControllerSpec:
    """Everything the twin needs to know of a controller (see the module docstring).

    Attributes
    ----------
    name : str
        Registry key and C prefix (``pid`` -> ``pid_run_iq``, ``PID_G_KP``); a lower-case C identifier.
    summary : str
        One line: the law, for docs and ``--help``.
    gains, encoded, state, options
        See :class:`Gain`, :class:`Encoded`, :class:`StateVar`, :class:`Option`.
    make_step : callable
        ``make_step(A) -> step(cs, gains, ref, qm, out)`` (:mod:`firmware.isr`).
    linearise : callable or None
        ``linearise(joint_gains, options, joint, dt) -> (num, den) or None``: polynomial coefficients in z
        (highest power first) of the controller's discrete transfer function from the joint error to the
        voltage; None (the callable or its result) means "no linearisation: not screened".
    c_constants : tuple of (str, int)
        Further integer constants of the C twin, written to the layout header as ``<NAME>_<key>``.
    own_c_source : bool
        The controller's ``<name>.c`` is written by hand (FLIC: its surface code); otherwise
        :meth:`c_source` generates it.
    n_joints : int
        Joints the controller serves (one block of state and gains each); :meth:`for_joints` gives the spec
        for another arm.
    dt : float
        Control period the encoded constants are derived for.
    uses_model : callable
        ``uses_model(options) -> bool``: True when the controller, with these options, reads the task's
        model-based feed-forward or load torque (``RQ_FF``, ``RQ_TAU``); a task without a model
        (:attr:`firmware.tasks.Task.has_model`) refuses it. Default: the option ``feedforward`` is on.
    task_hooks : tuple of str
        The task kernels the step calls (:attr:`firmware.tasks.Task.hooks`); a task without one of them is
        refused. A controller with hooks has a step factory ``make_step(A, task=...)``.
    doc : str
        The law in a few lines of Markdown, for ``docs/controllers.md`` (optional).
    """

    name: str
    summary: str
    gains: tuple[Gain, ...]
    encoded: tuple[Encoded, ...]
    state: tuple[StateVar, ...]
    options: tuple[Option, ...]
    make_step: Callable[[Arith], Callable] = field(repr=False)
    linearise: Linearise | None = field(default=None, repr=False)
    c_constants: tuple[tuple[str, int], ...] = ()
    own_c_source: bool = False
    n_joints: int = 2
    dt: float = DT_S
    uses_model: Callable[[dict[str, Any]], bool] = field(
        default=lambda options: bool(options.get("feedforward", False)), repr=False, compare=False)
    task_hooks: tuple[str, ...] = ()
    doc: str = field(default="", repr=False, compare=False)

    def __post_init__(self) -> None:
        where = f"controller spec {self.name!r}"
        if not (_C_IDENT.match(self.name) and self.name == self.name.lower()):
            raise ValueError(f"{where}: name must be a lower-case C identifier")
        if self.n_joints < 1:
            raise ValueError(f"{where}: n_joints = {self.n_joints} is outside [1, inf)")
        for kind, keys in (("gain", [g.name for g in self.gains]), ("encoded", [e.key for e in self.encoded]),
                           ("encoded name", [e.name for e in self.encoded]),
                           ("state", [s.key for s in self.state]), ("option", [o.name for o in self.options]),
                           ("constant", [k for k, _ in self.c_constants])):
            dup = sorted({k for k in keys if keys.count(k) > 1})
            if dup:
                raise ValueError(f"{where}: {kind} names {dup} appear twice")
            bad = [k for k in keys if not _C_IDENT.match(k)]
            if bad:
                raise ValueError(f"{where}: {kind} names {bad} are not identifiers")
        if not self.gains or not self.encoded:
            raise ValueError(f"{where}: needs at least one gain and one encoded constant")
        for g in self.gains:
            if len(g.default) != self.n_joints:
                raise ValueError(f"{where}: gain {g.name} has {len(g.default)} defaults for {self.n_joints} "
                                 f"joints")
            if not (g.lo <= min(g.default) and max(g.default) <= g.hi):
                raise ValueError(f"{where}: gain {g.name} defaults {g.default} are outside [{g.lo}, {g.hi}]")

    def for_joints(self, n_joints: int, defaults: dict[str, Any] | None = None) -> ControllerSpec:
        """This controller for an arm of ``n_joints`` joints, with its own starting gains.

        Parameters
        ----------
        n_joints : int
            Joints of the arm (1 .. 6).
        defaults : dict, optional
            Starting gains per joint, ``{gain name: [value per joint]}``; needed when ``n_joints`` differs
            from the spec's (the built-in defaults are hand-tuned for one arm). Gains not named keep theirs
            (only possible for the spec's own joint count).

        Raises
        ------
        ValueError
            Naming the gain, for a missing, unknown, wrongly sized or out-of-range default.
        """
        if not (isinstance(n_joints, int) and 1 <= n_joints <= 6):
            raise ValueError(f"controller {self.name!r}: n_joints = {n_joints!r} is outside the allowed "
                             "range 1..6")
        defaults = dict(defaults or {})
        names = [g.name for g in self.gains]
        unknown = sorted(set(defaults) - set(names))
        if unknown:
            raise ValueError(f"controller {self.name!r}: unknown gains {unknown}; its gains are {names}")
        if n_joints == self.n_joints and not defaults:
            return self
        missing = [g for g in names if g not in defaults] if n_joints != self.n_joints else []
        if missing:
            raise ValueError(f"controller {self.name!r} on {n_joints} joints needs starting gains for "
                             f"{missing} (one value per joint): its defaults are for {self.n_joints} joints")
        gains = []
        for g in self.gains:
            values = defaults.get(g.name, g.default)
            if isinstance(values, int | float):
                raise ValueError(f"controller {self.name!r}: gain {g.name} = {values!r} must be a list of "
                                 f"{n_joints} values, one per joint")
            values = tuple(float(v) for v in values)
            if len(values) != n_joints or not all(g.lo <= v <= g.hi for v in values):
                raise ValueError(f"controller {self.name!r}: gain {g.name} = {list(values)} must be "
                                 f"{n_joints} values in [{g.lo}, {g.hi}] {g.unit}")
            gains.append(dataclasses.replace(g, default=values))
        return dataclasses.replace(self, gains=tuple(gains), n_joints=n_joints)

    # ----------------------------------------------------------------------------------- derived layouts
    @functools.cached_property
    def gain_names(self) -> tuple[str, ...]:
        """Flat SI gain names, joint-major: ``kp1, ki1, kd1, kp2, ki2, kd2``."""
        return tuple(f"{g.name}{j + 1}" for j in range(self.n_joints) for g in self.gains)

    @functools.cached_property
    def default_gains(self) -> np.ndarray:
        """Default SI gains in :attr:`gain_names` order (read-only; copy it to change it)."""
        return _frozen([g.default[j] for j in range(self.n_joints) for g in self.gains])

    @functools.cached_property
    def gain_lo(self) -> np.ndarray:
        """Lower bounds in :attr:`gain_names` order."""
        return _frozen([g.lo for _ in range(self.n_joints) for g in self.gains])

    @functools.cached_property
    def gain_hi(self) -> np.ndarray:
        """Upper bounds in :attr:`gain_names` order."""
        return _frozen([g.hi for _ in range(self.n_joints) for g in self.gains])

    @property
    def npj(self) -> int:
        """State entries per joint."""
        return len(self.state)

    @property
    def ngj(self) -> int:
        """Encoded gain entries per joint."""
        return len(self.encoded)

    @property
    def n_state(self) -> int:
        """Length of the controller state (all joints)."""
        return self.n_joints * self.npj

    @property
    def n_gains(self) -> int:
        """Length of the encoded gain array (all joints)."""
        return self.n_joints * self.ngj

    @functools.cached_property
    def encoded_layout(self) -> tuple[tuple[str, int], ...]:
        """``(name, Q)`` of every entry of the encoded gain array (``ki_dt1``, ...; the header exporter)."""
        return tuple((f"{e.name}{j + 1}", e.q) for j in range(self.n_joints) for e in self.encoded)

    def joint_gains(self, values_si: Sequence[float], joint: int) -> dict[str, float]:
        """Joint ``joint``'s gains by stem from a flat SI array in :attr:`gain_names` order."""
        n = len(self.gains)
        return {g.name: float(values_si[joint * n + i]) for i, g in enumerate(self.gains)}

    # ------------------------------------------------------------------------------------------ encoding
    def resolve_options(self, options: Mapping[str, Any]) -> dict[str, Any]:
        """Every option, given ones validated (ValueError naming a bad one and the allowed values)."""
        return check_options(options, self.options, self.name)

    def encode_gains(self, values_si: np.ndarray, A: Arith, model: np.ndarray = MODEL,
                     **options: Any) -> np.ndarray:
        """Encoded gain array of ``A.dtype`` from SI gains (order :attr:`gain_names`).

        Parameters
        ----------
        values_si : array of float
            The SI gains.
        A : Arith
            Target arithmetic.
        model : np.ndarray[float32]
            Firmware model data the model-based constants come from.
        **options
            The controller's options (:attr:`options`); missing ones take their defaults.

        Raises
        ------
        ValueError
            Naming the gain (or option), its value and the allowed range, for a wrong length, NaN or
            out-of-range value, or an option the controller does not have.
        """
        v = check_gains(values_si, self.gain_names, self.gain_lo, self.gain_hi)
        resolved = self.resolve_options(options)
        si = []
        for j in range(self.n_joints):
            ctx = EncodeContext(self.joint_gains(v, j), resolved, j, self.dt, model)
            si += [e.derive(ctx) for e in self.encoded]
        return A.encode(si, [e.q for e in self.encoded] * self.n_joints)

    # ---------------------------------------------------------------------------------------- generated C
    @property
    def c_prefix(self) -> str:
        """Prefix of the C index constants (``PID``)."""
        return self.name.upper()

    def layout_header(self) -> str:
        """Text of ``firmware/c/<name>_layout.h``: index constants, sizes, state structs, prototypes."""
        up, n = self.c_prefix, self.name
        lines = [f"/* {n}: {_c_comment(self.summary)}",
                 " * Layout of its state and gain arrays, generated from its ControllerSpec by `python -m",
                 " * firmware.generated`: do not edit by hand (a test checks it is fresh). The state and the",
                 f" * gains are flat arrays of {up}_N_JOINTS blocks, one per joint of the board the",
                 f" * firmware is built for (board.h); {n}_run_* has the controller-step signature of the",
                 " * ISR (isr.h). */",
                 f"#ifndef DSPTWIN_{up}_LAYOUT_H", f"#define DSPTWIN_{up}_LAYOUT_H", "",
                 "#include <stdint.h>", "", '#include "board.h"', "",
                 f"#define {up}_N_JOINTS BOARD_N_JOINTS", "",
                 "/* State per joint (all zeros = reset). */"]
        lines += [f"#define {up}_X_{s.key} {i} /* {_c_comment(s.doc)}, Q{s.q} */"
                  for i, s in enumerate(self.state)]
        lines += [f"#define {up}_NPJ {self.npj}", f"#define {up}_N_STATE ({up}_N_JOINTS * {up}_NPJ)", "",
                  "/* Encoded gains per joint. */"]
        lines += [f"#define {up}_G_{e.key} {i} /* {e.name}: {_c_comment(e.doc)}, Q{e.q} */"
                  for i, e in enumerate(self.encoded)]
        lines += [f"#define {up}_NGJ {self.ngj}", f"#define {up}_N_GAINS ({up}_N_JOINTS * {up}_NGJ)"]
        if self.c_constants:
            lines += ["", *(f"#define {up}_{k} {v}" for k, v in self.c_constants)]
        for sfx, ctype, struct in (("iq", "int32_t", f"{up}_IQ"), ("f32", "float", f"{up}_F32")):
            lines += ["", "typedef struct {", f"    {ctype} x[{up}_N_STATE];", f"}} {struct};", "",
                      f"void {n}_init_{sfx}({struct} *p);", f"void {n}_reset_{sfx}({struct} *p);",
                      f"void {n}_run_{sfx}({ctype} *cs, const {ctype} *gains, const {ctype} *ref, "
                      f"const {ctype} *qm,", f"{' ' * len(f'void {n}_run_{sfx}(')}{ctype} *out);"]
        lines += ["", f"#endif /* DSPTWIN_{up}_LAYOUT_H */", ""]
        return "\n".join(lines)

    def c_source(self) -> str:
        """Text of the generated ``firmware/c/<name>.c``: ``<name>_impl.h`` instantiated for IQ and float32.

        Raises
        ------
        ValueError
            For a controller whose C source is its own (:attr:`own_c_source`).
        """
        if self.own_c_source:
            raise ValueError(f"controller {self.name!r} has its own {self.name}.c: nothing to generate")
        up, n = self.c_prefix, self.name
        return "\n".join([
            f"/* {n}: the single-source body {n}_impl.h instantiated for IQ and float32.",
            " * Generated from its ControllerSpec by `python -m firmware.generated`: do not edit by hand. */",
            f'#include "{n}_layout.h"', "", '#include "isr.h"', '#include "qformats.h"', "",
            f"#define {up}_STRUCT_iq {up}_IQ", f"#define {up}_STRUCT_f32 {up}_F32", "",
            '#include "arith_iq.h"', f'#include "{n}_impl.h"', '#include "arith_undef.h"', "",
            '#include "arith_f32.h"', f'#include "{n}_impl.h"', '#include "arith_undef.h"', ""])

    def generated_c_files(self) -> dict[str, str]:
        """``{file name: text}`` of every C file generated from this spec."""
        files = {f"{self.name}_layout.h": self.layout_header()}
        if not self.own_c_source:
            files[f"{self.name}.c"] = self.c_source()
        return files

    # -------------------------------------------------------------------------------------------- docs
    def doc_tables(self) -> str:
        """Markdown tables of gains, encoded constants, state and options (``docs/controllers.md``)."""
        out = [f"## `{self.name}`: {self.summary}", "", *([self.doc.strip(), ""] if self.doc else []),
               f"Gains per joint (names `<name>1` .. `<name>{self.n_joints}`):", "",
               "| gain | unit | default per joint | range | meaning |", "|---|---|---|---|---|"]
        out += [f"| `{g.name}` | {g.unit} | {', '.join(f'{d:g}' for d in g.default)} | [{g.lo:g}, {g.hi:g}] "
                f"| {g.doc} |" for g in self.gains]
        out += ["", f"Encoded gain block per joint (`{self.c_prefix}_G_*`, {self.ngj} entries):", "",
                "| index | key | name | Q | meaning |", "|---|---|---|---|---|"]
        out += [f"| {i} | `{e.key}` | `{e.name}` | {e.q} | {e.doc} |" for i, e in enumerate(self.encoded)]
        out += ["", f"State block per joint (`{self.c_prefix}_X_*`, {self.npj} entries; zeros = reset):", "",
                "| index | key | Q | meaning |", "|---|---|---|---|"]
        out += [f"| {i} | `{s.key}` | {s.q} | {s.doc} |" for i, s in enumerate(self.state)]
        out += ["", "Options:", ""]
        if self.options:
            out += ["| option | default | allowed | meaning |", "|---|---|---|---|"]
            out += [f"| `{o.name}` | {_option_text(o.default)} | {o.allowed} | {o.doc} |"
                    for o in self.options]
        else:
            out += ["none"]
        out += ["", "Stability screen: " + ("linearised (`tuning.screening`)" if self.linearise is not None
                                              else "none (not screened)"), ""]
        return "\n".join(out)


def _frozen(values: Sequence[float]) -> np.ndarray:
    a = np.array(values, dtype=np.float64)
    a.setflags(write=False)
    return a


def _c_comment(text: str) -> str:
    return text.replace("*/", "* /")


def _option_text(value: Any) -> str:
    return ("true" if value else "false") if isinstance(value, bool) else f"{value:g}"
