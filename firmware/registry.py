"""Controller registry and :func:`make_firmware`: names -> controller factories -> compiled firmware.

Adding a controller (FLIC / SMC helper): write ``make_<name>_step(A)`` with the step signature of
:mod:`firmware.isr`, an ``encode_gains(values_si, A) -> np.ndarray`` that raises ValueError naming the gain,
its value and the allowed range, and add a :class:`ControllerSpec` to :data:`CONTROLLERS` below (see the
marked place). Import inside :func:`_controllers` to keep import of this module cheap.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np

from firmware import arith as _arith
from firmware import isr as _isr
from firmware import peripherals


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


def _controllers() -> dict[str, ControllerSpec]:
    from firmware import pid

    specs = {
        "pid": ControllerSpec(pid.make_pid_step, pid.N_STATE, pid.GAIN_NAMES, pid.DEFAULT_GAINS, pid.GAIN_LO,
                              pid.GAIN_HI, pid.encode_gains),
    }
    # --- FLIC / SMC: add "flic" and "smc" entries here -------------------------------------------------
    from firmware import flic, smc

    specs["flic"] = ControllerSpec(flic.make_flic_step, flic.N_STATE, flic.GAIN_NAMES, flic.DEFAULT_GAINS,
                                   flic.GAIN_LO, flic.GAIN_HI, flic.encode_gains)
    specs["smc"] = ControllerSpec(smc.make_smc_step, smc.N_STATE, smc.GAIN_NAMES, smc.DEFAULT_GAINS,
                                  smc.GAIN_LO, smc.GAIN_HI, smc.encode_gains)
    return specs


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
    options: dict[str, Any] = field(default_factory=dict)

    def new_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Power-up ``(sys_state int64[N_SYS], ctrl_state dtype[N_ISR + n_ctrl])``."""
        return _isr.new_sys_state(), np.zeros(_isr.N_ISR + self.n_ctrl, dtype=self.dtype)

    def new_outputs(self) -> tuple[np.ndarray, np.ndarray]:
        """Preallocated ``(pwm_out int64[4], dbg float32[8])``."""
        return np.zeros(_isr.N_PWM, dtype=np.int64), np.zeros(_isr.N_DBG, dtype=np.float32)

    def encode_gains(self, values_si: np.ndarray) -> np.ndarray:
        """Gain array in the firmware's dtype from SI values (ValueError naming a bad gain and its range)."""
        return self._encode(values_si)


_CACHE: dict[tuple[str, str, tuple], Firmware] = {}


def make_firmware(controller: str, arith: str, **options: Any) -> Firmware:
    """Build (and cache) the firmware for ``controller`` in ``arith``.

    Parameters
    ----------
    controller : {"pid", "flic", "smc"}
    arith : {"fixed", "float"}
    **options
        Passed to the controller's ``encode_gains`` (PID: ``fc_hz``, derivative filter corner frequency).

    Raises
    ------
    ValueError
        For an unknown controller or arithmetic.
    """
    A = _arith.get(arith)
    specs = _controllers()
    if controller not in specs:
        raise ValueError(f"controller = {controller!r} is not one of {sorted(specs)}")
    key = (controller, arith, tuple(sorted(options.items())))
    if key not in _CACHE:
        spec = specs[controller]
        spec.encode_gains(spec.default_gains, A, **options)  # validate the options early
        _CACHE[key] = Firmware(
            controller=controller, arith=arith, isr=_isr.make_isr(spec.make_step, A, spec.n_state),
            dtype=A.dtype, gain_names=spec.gain_names, default_gains=spec.default_gains.copy(),
            gain_bounds=(spec.gain_lo.copy(), spec.gain_hi.copy()), tbprd=peripherals.TBPRD,
            n_ctrl=spec.n_state, _encode=partial(spec.encode_gains, A=A, **options), options=dict(options),
        )
    return _CACHE[key]
