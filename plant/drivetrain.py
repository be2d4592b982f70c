"""Drive train and sensors: gears, PWM H-bridge, joint friction, gear backlash and quadrature encoders.

Everything here is data (frozen dataclasses, validated on construction) plus small numba kernels that the
plant step (:mod:`plant.robot`) calls; the numpy-facing helpers call the same kernels.

Conventions. All joint-side quantities are on the link side of the gear. A motor shaft turning by
``theta_m`` moves the gear output by ``theta_m / n``; the rotor's inertia and viscous friction appear at the
joint as ``n^2 J_m`` and ``n^2 B_m``, its torque as ``n K_m i`` and its back-emf as ``K_b n qdot``.
The gear itself is ideal (no efficiency loss); its imperfections are the backlash dead band below.

PWM driver. An average-value H-bridge with sign-magnitude control: enabled, it applies
``V_a = (2 dir - 1) * clip(duty, 0, 1) * V_supply`` (so the armature voltage saturates at +-V_supply, 24 V).
The PWM frequency is assumed well above 1/tau_e, i.e. continuous conduction. Disabled (bridge off), no
switch conducts and only the free-wheel diodes can: they clamp the armature terminals to the rails, so
``V_a = clip(E, -V_supply, V_supply)`` with ``E`` the back-emf. Below the rails this is an open circuit:
the current decays to 0 (modelled with the armature's own L/R time constant, < 0.2 ms; the real diode
decay against the bus is faster still) and then stays exactly 0, so the motor neither drives nor brakes.
Above the rails (|K_b omega_m| > V_supply, e.g. a fast fall) the motor regenerates into the bus and brakes.

Friction (peer study eq. 16, at each joint, link side)::

    F(qd) = g1 (tanh(g2 qd) - tanh(g3 qd)) + g4 tanh(g5 qd) + g6 qd

``g1 + g4`` ~ breakaway torque, the ``g1`` term the Stribeck dip, ``g4`` Coulomb, ``g6`` viscous. The 3R
study's values (g1 = 3 N m, ...) are for a heavier arm; the defaults here are scaled to this arm's gravity
torques (about 2.3 N m at joint 1, 0.43 N m at joint 2): breakaway ~3 % and ~7 % of them.

Backlash. The gear output and the link are separate bodies joined across a dead band of total width ``w``
(link-side rad): with ``delta = theta_m / n - (q - q0)`` the deflection (0 = centred), the gear passes
``tau_g = k (delta -+ w/2) + c ddelta`` once ``|delta| > w/2`` (clipped so that contact can push, not pull)
and nothing inside the band. ``k`` is the gear's torsional stiffness and ``c`` the contact damping.
``w = 0`` selects the rigid gear (no compliance at all): the plant then couples rotor and link exactly.

Encoders. Incremental, ``lines`` per motor-shaft revolution, decoded x4, counting from 0 at power-up:
``counts = floor(theta_m * 4 lines / (2 pi))`` (an edge at every quarter line; floor keeps counting
consistent through zero).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numba
import numpy as np

__all__ = [
    "GearParams",
    "FrictionParams",
    "BacklashParams",
    "EncoderParams",
    "friction_torque",
    "backlash_torque",
    "armature_voltage",
    "encoder_counts",
    "k_friction",
    "k_backlash",
    "k_armature_voltage",
    "k_encoder",
]

JOINT2_RATIO = 86.0 * 44.0 / 13.0  # 86:1 gearhead then the 44:13 bevel gear


def _check_fields(obj: object, lo: float = 0.0, strict: tuple[str, ...] = ()) -> None:
    for f in fields(obj):  # type: ignore[arg-type]
        v = getattr(obj, f.name)
        ok = isinstance(v, int | float) and math.isfinite(v) and (v > lo if f.name in strict else v >= lo)
        if not ok:
            rng = f"({lo}, inf)" if f.name in strict else f"[{lo}, inf)"
            raise ValueError(f"{type(obj).__name__}.{f.name} = {v!r} is outside the allowed range {rng}")


@dataclass(frozen=True)
class GearParams:
    """Gear ratios (motor turns per joint turn) of joint 1 and joint 2."""

    n1: float = 86.0
    n2: float = JOINT2_RATIO

    def __post_init__(self) -> None:
        _check_fields(self, strict=("n1", "n2"))


@dataclass(frozen=True)
class FrictionParams:
    """Joint friction of eq. 16 (link side): torques in N m, rates in rad/s."""

    g1: float = 0.0
    g2: float = 0.0
    g3: float = 0.0
    g4: float = 0.0
    g5: float = 0.0
    g6: float = 0.0

    def __post_init__(self) -> None:
        _check_fields(self)

    @classmethod
    def joint1(cls) -> FrictionParams:
        """Default joint-1 friction: 0.02 N m Stribeck + 0.05 N m Coulomb + 0.01 N m s/rad viscous."""
        return cls(g1=0.02, g2=100.0, g3=10.0, g4=0.05, g5=100.0, g6=0.01)

    @classmethod
    def joint2(cls) -> FrictionParams:
        """Default joint-2 friction: 0.01 N m Stribeck + 0.02 N m Coulomb + 0.005 N m s/rad viscous."""
        return cls(g1=0.01, g2=100.0, g3=10.0, g4=0.02, g5=100.0, g6=0.005)

    @classmethod
    def none(cls) -> FrictionParams:
        """No joint friction."""
        return cls()


@dataclass(frozen=True)
class BacklashParams:
    """Gear backlash: dead band ``width`` [rad, link side], ``stiffness`` [N m/rad], ``damping`` [N m s/rad].

    ``stiffness`` must be positive when ``width > 0``; with ``width == 0`` the gear is rigid and the other
    two fields are not used.
    """

    width: float = 0.0
    stiffness: float = 0.0
    damping: float = 0.0

    def __post_init__(self) -> None:
        _check_fields(self)
        if self.width > 0.1:
            raise ValueError(
                f"BacklashParams.width = {self.width!r} rad is outside the allowed range [0, 0.1] rad")
        if self.width > 0.0 and self.stiffness <= 0.0:
            raise ValueError(
                f"BacklashParams.stiffness = {self.stiffness!r} is outside (0, inf) N m/rad (width > 0)")

    @classmethod
    def joint1(cls) -> BacklashParams:
        """Default joint-1 backlash: 0.1 degree, 300 N m/rad, 1.0 N m s/rad (contact damping ratio ~0.2)."""
        return cls(width=math.radians(0.1), stiffness=300.0, damping=1.0)

    @classmethod
    def joint2(cls) -> BacklashParams:
        """Default joint-2 backlash: 0.1 degree, 150 N m/rad, 0.4 N m s/rad (contact damping ratio ~0.2)."""
        return cls(width=math.radians(0.1), stiffness=150.0, damping=0.4)

    @classmethod
    def rigid(cls) -> BacklashParams:
        """No backlash: a rigid gear."""
        return cls()


@dataclass(frozen=True)
class EncoderParams:
    """Incremental encoder lines per motor-shaft revolution (x4 decoding gives 4 * lines counts/rev)."""

    lines1: int = 3600
    lines2: int = 500

    def __post_init__(self) -> None:
        for name in ("lines1", "lines2"):
            v = getattr(self, name)
            if not (isinstance(v, int) and 1 <= v <= 1_000_000):
                raise ValueError(f"EncoderParams.{name} = {v!r} is outside the allowed range 1..1000000")


@numba.njit(cache=True)
def k_friction(v: float, g1: float, g2: float, g3: float, g4: float, g5: float, g6: float) -> float:
    """Eq. 16 friction torque at joint rate ``v``."""
    f = g6 * v
    t2 = 0.0
    if g1 != 0.0:
        t2 = math.tanh(g2 * v)
        f += g1 * (t2 - math.tanh(g3 * v))
    if g4 != 0.0:
        # the usual parameter sets share the Stribeck and Coulomb sharpness: reuse that tanh
        f += g4 * (t2 if (g5 == g2 and g1 != 0.0) else math.tanh(g5 * v))
    return f


@numba.njit(cache=True)
def k_backlash(delta: float, ddelta: float, half_width: float, k: float, c: float) -> float:
    """Gear torque on the link from deflection ``delta`` and its rate (dead band +-half_width)."""
    if delta > half_width:
        t = k * (delta - half_width) + c * ddelta
        return t if t > 0.0 else 0.0
    if delta < -half_width:
        t = k * (delta + half_width) + c * ddelta
        return t if t < 0.0 else 0.0
    return 0.0


@numba.njit(cache=True)
def k_armature_voltage(duty: float, direction: int, enable: bool, emf: float, v_supply: float) -> float:
    """H-bridge output voltage: PWM average when enabled, diode clamp of the back-emf when disabled."""
    if not enable:
        return min(max(emf, -v_supply), v_supply)
    d = min(max(duty, 0.0), 1.0)
    return d * v_supply if direction != 0 else -d * v_supply


@numba.njit(cache=True)
def k_encoder(theta_m: float, counts_per_rad: float) -> np.int64:
    """x4 quadrature count of a motor-shaft angle (0 at power-up)."""
    return np.int64(math.floor(theta_m * counts_per_rad))


def friction_torque(v: float | np.ndarray, p: FrictionParams) -> np.ndarray:
    """Friction torque [N m] at joint rate(s) ``v`` [rad/s] (numpy wrapper of :func:`k_friction`)."""
    vv = np.asarray(v, dtype=np.float64)
    return np.vectorize(lambda x: k_friction(x, p.g1, p.g2, p.g3, p.g4, p.g5, p.g6), otypes=[float])(vv)


def backlash_torque(delta: float, ddelta: float, p: BacklashParams) -> float:
    """Gear torque [N m] on the link for deflection ``delta`` [rad] and rate ``ddelta`` [rad/s]."""
    return float(k_backlash(delta, ddelta, 0.5 * p.width, p.stiffness, p.damping))


def armature_voltage(duty: float, direction: int, enable: bool, emf: float, v_supply: float) -> float:
    """Armature voltage [V] from the PWM driver (see the module docstring)."""
    if direction not in (0, 1):
        raise ValueError(f"direction = {direction!r} is outside the allowed set {{0, 1}}")
    return float(k_armature_voltage(float(duty), int(direction), bool(enable), float(emf), float(v_supply)))


def encoder_counts(theta_m: float, lines: int) -> int:
    """x4 quadrature count [counts] of motor-shaft angle ``theta_m`` [rad] for a ``lines``-line encoder."""
    return int(k_encoder(float(theta_m), 4.0 * lines / (2.0 * math.pi)))
