"""Controller registry and :func:`make_firmware`: names -> controller factories -> compiled firmware.

Adding a controller (FLIC / SMC helper): write ``make_<name>_step(A)`` with the step signature of
:mod:`firmware.isr`, an ``encode_gains(values_si, A, **options) -> np.ndarray`` that raises ValueError
naming the gain, its value and the allowed range, an ``OPTIONS`` table of
:class:`firmware.ctrlparts.Option` (one per keyword of ``encode_gains``), an ``ENCODED_LAYOUT``, and add a
:class:`ControllerSpec` in :func:`_controllers` below (see the marked place). Import inside
:func:`_controllers` to keep import of this module cheap.

Options (``make_firmware(controller, arith, **options)``) are validated against the controller's table
before anything is built, and resolved: :attr:`Firmware.options` holds every option of the controller,
given or default, so a firmware says exactly how it was built (gains files, headers and screening read it).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np

from firmware import arith as _arith
from firmware import isr as _isr
from firmware import peripherals
from firmware.ctrlparts import Option, check_options
from hardware.driver import DEFAULT_SAFE_STATE, safe_drive


@dataclass(frozen=True)
class ControllerSpec:
    """What the registry needs to know of a controller."""

    make_step: Callable[[_arith.Arith], Callable]
    n_state: int
    gain_names: tuple[str, ...]
    default_gains: np.ndarray
    gain_lo: np.ndarray
    gain_hi: np.ndarray
    encode_gains: Callable[..., np.ndarray]  # (values_si, A, **options) -> A.dtype array
    options: tuple[Option, ...]  # the keywords encode_gains takes
    encoded_layout: tuple[tuple[str, int], ...]  # (name, Q) of each entry of the encoded gain array


def _controllers() -> dict[str, ControllerSpec]:
    from firmware import pid

    specs = {
        "pid": ControllerSpec(pid.make_pid_step, pid.N_STATE, pid.GAIN_NAMES, pid.DEFAULT_GAINS, pid.GAIN_LO,
                              pid.GAIN_HI, pid.encode_gains, pid.OPTIONS, pid.ENCODED_LAYOUT),
    }
    # --- FLIC / SMC: add "flic" and "smc" entries here -------------------------------------------------
    from firmware import flic, smc

    specs["flic"] = ControllerSpec(flic.make_flic_step, flic.N_STATE, flic.GAIN_NAMES, flic.DEFAULT_GAINS,
                                   flic.GAIN_LO, flic.GAIN_HI, flic.encode_gains, flic.OPTIONS,
                                   flic.ENCODED_LAYOUT)
    specs["smc"] = ControllerSpec(smc.make_smc_step, smc.N_STATE, smc.GAIN_NAMES, smc.DEFAULT_GAINS,
                                  smc.GAIN_LO, smc.GAIN_HI, smc.encode_gains, smc.OPTIONS, smc.ENCODED_LAYOUT)
    return specs


def controller_options(controller: str) -> tuple[Option, ...]:
    """The options table of ``controller`` (what ``make_firmware`` accepts as keywords).

    Raises
    ------
    ValueError
        For an unknown controller.
    """
    return _spec(controller).options


def _spec(controller: str) -> ControllerSpec:
    specs = _controllers()
    if controller not in specs:
        raise ValueError(f"controller = {controller!r} is not one of {sorted(specs)}")
    return specs[controller]


CONTROLLER_NAMES = ("pid", "flic", "smc")


@dataclass
class Firmware:
    """A compiled firmware image: ISR kernel plus the host-side helpers to feed it (see docs/contracts.md)."""

    controller: str
    arith: str
    isr: Any
    dtype: Any
    gain_names: tuple[str, ...]
    default_gains: np.ndarray
    gain_bounds: tuple[np.ndarray, np.ndarray]
    tbprd: int
    n_ctrl: int
    _encode: Callable[[np.ndarray], np.ndarray] = field(repr=False)
    options: dict[str, Any] = field(default_factory=dict)  # every option of the controller, resolved
    encoded_layout: tuple[tuple[str, int], ...] = ()  # (name, Q) of each entry of encode_gains' array
    safe_state: str = DEFAULT_SAFE_STATE  # the driver state of the latched safe state: "brake" or "coast"

    def new_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Power-up ``(sys_state int64[N_SYS], ctrl_state dtype[N_ISR + n_ctrl])``, with ``safe_state``."""
        return _isr.new_sys_state(self.safe_state), np.zeros(_isr.N_ISR + self.n_ctrl, dtype=self.dtype)

    def with_safe_state(self, safe_state: str) -> Firmware:
        """The same image configured for another safe state (``"brake"`` or ``"coast"``; ValueError else)."""
        safe_drive(safe_state)
        return dataclasses.replace(self, safe_state=safe_state)

    def new_outputs(self) -> tuple[np.ndarray, np.ndarray]:
        """Preallocated ``(pwm_out int64[N_PWM], dbg float32[N_DBG])`` (layouts in :mod:`firmware.isr`)."""
        return np.zeros(_isr.N_PWM, dtype=np.int64), np.zeros(_isr.N_DBG, dtype=np.float32)

    def encode_gains(self, values_si: np.ndarray) -> np.ndarray:
        """Gain array in the firmware's dtype from SI values (ValueError naming a bad gain and its range)."""
        return self._encode(values_si)


_CACHE: dict[tuple[str, str, tuple], Firmware] = {}
_ISRS: dict[tuple[str, str], Any] = {}  # options live in the gain array: one ISR build serves them all


def make_firmware(controller: str, arith: str, **options: Any) -> Firmware:
    """Build (and cache) the firmware for ``controller`` in ``arith``.

    Parameters
    ----------
    controller : {"pid", "flic", "smc"}
    arith : {"fixed", "float"}
    **options
        Passed to the controller's ``encode_gains``, see its ``OPTIONS`` (:func:`controller_options`):
        ``fc_hz`` (all: derivative filter corner frequency, Hz), ``feedforward`` (PID, FLIC: bool, default
        True), ``phi`` (SMC: boundary layer, default 0 = sign law).

    Raises
    ------
    ValueError
        For an unknown controller or arithmetic, an option the controller does not have (naming the
        allowed ones) or an option value outside its allowed range.
    """
    A = _arith.get(arith)
    spec = _spec(controller)
    resolved = check_options(options, spec.options, controller)
    key = (controller, arith, tuple(resolved.items()))
    if key not in _CACHE:
        spec.encode_gains(spec.default_gains, A, **resolved)  # the encoder's own checks, before any build
        if (controller, arith) not in _ISRS:
            _ISRS[controller, arith] = _isr.make_isr(spec.make_step, A, spec.n_state)
        _CACHE[key] = Firmware(
            controller=controller, arith=arith, isr=_ISRS[controller, arith],
            dtype=A.dtype, gain_names=spec.gain_names, default_gains=spec.default_gains.copy(),
            gain_bounds=(spec.gain_lo.copy(), spec.gain_hi.copy()), tbprd=peripherals.TBPRD,
            n_ctrl=spec.n_state, _encode=partial(spec.encode_gains, A=A, **resolved), options=resolved,
            encoded_layout=spec.encoded_layout,
        )
    return _CACHE[key]
