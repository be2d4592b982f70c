"""Drive train and sensors: gears (with mesh losses), PWM H-bridge, joint friction, gear backlash, encoders.

Everything here is data (frozen dataclasses, validated on construction) plus small numba kernels that the
plant step (:mod:`plant.robot`) calls; the numpy-facing helpers call the same kernels.

Conventions. All joint-side quantities are on the link side of the gear. A motor shaft turning by
``theta_m`` moves the gear output by ``theta_m / n``; the rotor's inertia and viscous friction appear at the
joint as ``n^2 J_m`` and ``n^2 B_m``, its torque as ``n K_m i`` and its back-emf as ``K_b n qdot``.

PWM driver. An average-value H-bridge with sign-magnitude control in one of three states
(:mod:`hardware.driver`, the ``drive`` argument of the kernels). Driving (``DRIVE_ON``), it applies
``V_a = (2 dir - 1) * clip(duty, 0, 1) * V_supply`` (so the armature voltage saturates at +-V_supply, 24 V).
The PWM frequency is assumed well above 1/tau_e, i.e. continuous conduction. Coasting (``DRIVE_COAST``,
bridge off), no switch conducts and only the free-wheel diodes can: they clamp the armature terminals to the
rails, so ``V_a = clip(E, -V_supply, V_supply)`` with ``E`` the back-emf. Below the rails this is an open
circuit: the current decays to 0 (modelled with the armature's own L/R time constant, < 0.2 ms; the real
diode decay against the bus is faster still) and then stays exactly 0, so the motor neither drives nor
brakes. Above the rails (|K_b omega_m| > V_supply, e.g. a fast fall) the motor regenerates into the bus and
brakes. Braking (``DRIVE_BRAKE``, both low-side switches on), the armature is shorted: ``V_a = 0`` and the
back-emf drives ``-E / R_a`` through the winding, a torque opposing the motion in proportion to its speed.
The driver's current limit (``MotorParams.I_limit``) is applied by :mod:`plant.robot` while driving only (a
chopper acts on the drive pulses; shorted by the low-side switches, the current is not chopped). A
``drive`` of True / False is read as DRIVE_ON / DRIVE_COAST (the values 1 and 0).

Gear mesh losses (``GearParams.eta1``, ``eta2``). A gearhead's data-sheet efficiency is a Coulomb friction
between the teeth that grows with the torque they carry (the constant-efficiency model of Simscape
Driveline's gears and of Modelica's ``LossyGear``, with one efficiency for both power-flow directions)::

    tau_loss = k |tau_t| s(v),   k = 1/eta - 1 when the motor drives the link (tau_t v >= 0),
                                 k = 1 - eta   when the link drives the motor,

with ``tau_t`` the torque the gear passes to the link and ``v`` the gear's own rate (the rotor's, link
side). So the link receives ``eta`` of the motor's torque, and the rotor ``eta`` of a back-driving load's.
``s(v) = v / sqrt(v^2 + v_s^2)`` is a smooth sign (``v_s = GearParams.loss_speed``): ``tau_loss v >= 0``
always, so the loss only dissipates. Its slope at rest, ``k |tau_t| / v_s``, acts on the rotor like a
damper of rate ``k |tau_t| / (v_s J_r)`` (``J_r`` the reflected rotor inertia); so that it never exceeds
``1 / LOSS_TIME`` whatever the torque, the band is ``max(v_s, k_fwd |tau_t| LOSS_TIME / J_r)``, with
``LOSS_TIME = 0.5 ms``: the explicit RK4 of :mod:`plant.robot` stays inside its stability region for
sub-steps up to 2.78 LOSS_TIME, and the model does not change with the sub-step. At the defaults the band
widens only above ~2.8 N m at joint 1 and ~7 N m at joint 2. ``eta = 1`` is the ideal gear. The
torque-independent (no-load) part of the gear's friction is in eq. 16 below.

Friction (peer study eq. 16, at each joint, link side)::

    F(qd) = g1 (tanh(g2 qd) - tanh(g3 qd)) + g4 tanh(g5 qd) + g6 qd

``g1 + g4`` ~ breakaway torque, the ``g1`` term the Stribeck dip, ``g4`` Coulomb, ``g6`` viscous. The
defaults are the no-load friction of the drive seen at the link: the motor's static friction torque times
the gear ratio plus the gearhead's no-load running torque and the joint bearings of a laboratory-built arm
(see ``arms/prm2dof.toml`` for each value's source). The sharpness ``g2 = g5 = 50 s/rad`` develops the
Coulomb torque within ~0.02 rad/s (the gear loss's band too); sharper, its slope at rest would make the
bare links' friction rate exceed what RK4 integrates well at the 0.5 ms sub-step (:func:`plant.robot.pack`
checks it).

Backlash. The gear output and the link are separate bodies joined across a dead band of total width ``w``
(link-side rad): with ``delta = theta_m / n - (q - q0)`` the deflection (0 = centred), the gear passes
``tau_g = k (delta -+ w/2) + c ddelta`` once ``|delta| > w/2`` (clipped so that contact can push, not pull)
and nothing inside the band. ``k`` is the gear's torsional stiffness and ``c`` the contact damping.
``w = 0`` selects the rigid gear (no compliance at all): the plant then couples rotor and link exactly.

Encoders. Incremental, ``lines`` per revolution of the shaft they sit on (``place``: ``"link"``, the gear's
output shaft, or ``"motor"``; :mod:`hardware` states both for the firmware and the plant alike), decoded
x4, counting from 0 at power-up: ``counts = floor(angle * 4 lines / (2 pi))`` with ``angle`` the link angle
since power-up ``q - q0`` (after backlash and compliance) or the rotor angle ``theta_m`` (an edge at every
quarter line; floor keeps counting consistent through zero).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numba
import numpy as np

from hardware import DRIVE_BRAKE, DRIVE_COAST, DRIVE_NAMES, ENCODER_PLACES, EncoderSpec, default_encoders

__all__ = [
    "GearParams",
    "FrictionParams",
    "BacklashParams",
    "EncoderParams",
    "friction_torque",
    "gear_loss_torque",
    "backlash_torque",
    "armature_voltage",
    "encoder_counts",
    "k_friction",
    "k_gear_loss",
    "k_loss_ratio",
    "LOSS_TIME",
    "k_backlash",
    "k_armature_voltage",
    "k_encoder",
]

JOINT2_RATIO = 86.0 * 44.0 / 13.0  # 86:1 gearhead then the 44:13 bevel gear
#: Fastest time constant [s] of the gear loss's damping on the rotor near rest (its band widens with torque).
LOSS_TIME = 0.5e-3


def _check_fields(obj: object, lo: float = 0.0, strict: tuple[str, ...] = ()) -> None:
    for f in fields(obj):  # type: ignore[arg-type]
        v = getattr(obj, f.name)
        ok = isinstance(v, int | float) and math.isfinite(v) and (v > lo if f.name in strict else v >= lo)
        if not ok:
            rng = f"({lo}, inf)" if f.name in strict else f"[{lo}, inf)"
            raise ValueError(f"{type(obj).__name__}.{f.name} = {v!r} is outside the allowed range {rng}")


@dataclass(frozen=True)
class GearParams:
    """Gear trains: ratios, mesh efficiencies and the loss's smoothing speed.

    Parameters
    ----------
    n1, n2 : float
        Gear ratios (motor turns per joint turn), > 0: 86 and 86 * 44/13.
    eta1, eta2 : float
        Mesh efficiency of each train, in [0.25, 1] (1 = lossless). Defaults: 0.70 for joint 1's
        three-stage 86:1 planetary head (the "max. efficiency" that Faulhaber and maxon data sheets give
        for three-stage heads of this size, e.g. maxon GP 32 A, Faulhaber 30/1 and 38/1); 0.665 for
        joint 2, the same head times a 0.95 bevel stage (our estimate within the 0.90-0.98 usual for
        straight bevel gears).
    loss_speed : float
        Smoothing speed ``v_s`` of the loss's sign [rad/s, link side], > 0 (our estimate: ~10 % of the
        circle task's joint rates, so the loss is fully developed along the path).
    """

    n1: float = 86.0
    n2: float = JOINT2_RATIO
    eta1: float = 0.70
    eta2: float = 0.665
    loss_speed: float = 0.02

    def __post_init__(self) -> None:
        _check_fields(self, strict=("n1", "n2", "loss_speed"))
        for name in ("eta1", "eta2"):
            v = getattr(self, name)
            if not 0.25 <= v <= 1.0:
                raise ValueError(f"GearParams.{name} = {v!r} is outside the allowed range [0.25, 1]")

    @property
    def efficiencies(self) -> tuple[float, float]:
        """Mesh efficiencies (eta1, eta2)."""
        return self.eta1, self.eta2

    @classmethod
    def lossless(cls) -> GearParams:
        """The default ratios with ideal gears (eta = 1)."""
        return cls(eta1=1.0, eta2=1.0)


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

    @property
    def slope_at_rest(self) -> float:
        """``dF/dqd`` at rest, ``g1 (g2 - g3) + g4 g5 + g6`` [N m s/rad]: the friction's stiffness there."""
        return self.g1 * (self.g2 - self.g3) + self.g4 * self.g5 + self.g6

    @classmethod
    def joint1(cls) -> FrictionParams:
        """Default joint-1 friction: 0.05 N m Stribeck + 0.15 N m Coulomb + 0.01 N m s/rad viscous.

        Coulomb: motor 1's static friction (~1-2 mN m for a 35 mm coreless motor, Faulhaber data sheets)
        times 86, plus the gearhead's no-load torque and the joint bearings: our estimate.
        """
        return cls(g1=0.05, g2=50.0, g3=10.0, g4=0.15, g5=50.0, g6=0.01)

    @classmethod
    def joint2(cls) -> FrictionParams:
        """Default joint-2 friction: 0.03 N m Stribeck + 0.10 N m Coulomb + 0.005 N m s/rad viscous.

        Coulomb: motor 2's friction torque (no-load current x K_m less its viscous part at no-load speed,
        ~0.3-0.5 mN m) times 291, plus the bevel stage and bearings: our estimate.
        """
        return cls(g1=0.03, g2=50.0, g3=10.0, g4=0.10, g5=50.0, g6=0.005)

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
        """Default joint-1 backlash: 1.0 degree, 300 N m/rad, 1.0 N m s/rad (contact damping ratio ~0.2).

        1 degree: the no-load backlash that data sheets of 32-38 mm three-stage planetary heads state as
        their maximum (the study stresses higher backlash than industrial arms); stiffness: our estimate.
        """
        return cls(width=math.radians(1.0), stiffness=300.0, damping=1.0)

    @classmethod
    def joint2(cls) -> BacklashParams:
        """Default joint-2 backlash: 0.5 degree, 150 N m/rad, 0.4 N m s/rad (contact damping ratio ~0.2).

        0.5 degree at the link: the head's 1 degree divided by the 44:13 bevel ratio (0.3 degree) plus
        the bevel stage's own play (our estimate, 0.2 degree); stiffness: our estimate.
        """
        return cls(width=math.radians(0.5), stiffness=150.0, damping=0.4)

    @classmethod
    def rigid(cls) -> BacklashParams:
        """No backlash: a rigid gear."""
        return cls()


_HW_ENCODERS = default_encoders()


@dataclass(frozen=True)
class EncoderParams:
    """Incremental encoders: lines per revolution and the shaft each sits on (x4 decoding).

    The defaults are the board's, read from :func:`hardware.default_encoders` (the file the firmware reads
    too): joint 1 3600 lines on the link (14,400 counts per link turn), joint 2 500 lines on motor 2.

    Parameters
    ----------
    lines1, lines2 : int
        Lines per revolution of the shaft the encoder sits on, 1..1,000,000.
    place1, place2 : {"link", "motor"}
        ``"link"``: the gear's output shaft (counts the link angle since power-up, after backlash and
        compliance); ``"motor"``: the motor shaft (counts the rotor angle).
    """

    lines1: int = _HW_ENCODERS[0].lines
    lines2: int = _HW_ENCODERS[1].lines
    place1: str = _HW_ENCODERS[0].place
    place2: str = _HW_ENCODERS[1].place

    def __post_init__(self) -> None:
        for name in ("lines1", "lines2"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 1_000_000):
                raise ValueError(f"EncoderParams.{name} = {v!r} is outside the allowed range 1..1000000")
        for name in ("place1", "place2"):
            v = getattr(self, name)
            if v not in ENCODER_PLACES:
                raise ValueError(f"EncoderParams.{name} = {v!r} is not one of {list(ENCODER_PLACES)}")

    @property
    def specs(self) -> tuple[EncoderSpec, EncoderSpec]:
        """The two encoders as :class:`hardware.EncoderSpec` (lines and place)."""
        return EncoderSpec(self.lines1, self.place1), EncoderSpec(self.lines2, self.place2)

    def counts_per_link_rad(self, ratios: tuple[float, float]) -> tuple[float, float]:
        """x4 counts per radian of each link for gear ratios ``ratios`` (to turn counts into joint angles)."""
        a, b = self.specs
        return a.counts_per_link_rad(ratios[0]), b.counts_per_link_rad(ratios[1])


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
def k_loss_ratio(tau: float, v: float, kf: float, kr: float, vs2: float, kh: float) -> float:
    """``k sigma s(v)``: the mesh loss per unit of transmitted torque ``tau`` (the loss is ``tau`` times it).

    ``kf``, ``kr``: loss per unit torque when the motor drives / is driven; ``vs2``: squared smoothing
    speed; ``kh``: band widening per unit torque, ``kf LOSS_TIME / J_r``.
    """
    k = kf if tau * v >= 0.0 else kr
    wide = tau * kh
    b2 = wide * wide if wide * wide > vs2 else vs2
    ks = k * v / math.sqrt(v * v + b2)
    return ks if tau >= 0.0 else -ks


@numba.njit(cache=True)
def k_gear_loss(tau: float, v: float, kf: float, kr: float, vs2: float, kh: float) -> float:
    """Mesh-loss torque ``k |tau| s(v)`` opposing the gear rate ``v`` for transmitted torque ``tau``."""
    return tau * k_loss_ratio(tau, v, kf, kr, vs2, kh)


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
def k_armature_voltage(duty: float, direction: int, drive: int, emf: float, v_supply: float) -> float:
    """H-bridge output voltage: PWM average driving, diode clamp of the back-emf coasting, 0 braking."""
    if drive == DRIVE_COAST:
        return min(max(emf, -v_supply), v_supply)
    if drive == DRIVE_BRAKE:
        return 0.0
    d = min(max(duty, 0.0), 1.0)
    return d * v_supply if direction != 0 else -d * v_supply


@numba.njit(cache=True)
def k_encoder(angle: float, counts_per_rad: float) -> np.int64:
    """x4 quadrature count of the angle of the shaft the encoder sits on (0 at power-up)."""
    return np.int64(math.floor(angle * counts_per_rad))


def friction_torque(v: float | np.ndarray, p: FrictionParams) -> np.ndarray:
    """Friction torque [N m] at joint rate(s) ``v`` [rad/s] (numpy wrapper of :func:`k_friction`)."""
    vv = np.asarray(v, dtype=np.float64)
    return np.vectorize(lambda x: k_friction(x, p.g1, p.g2, p.g3, p.g4, p.g5, p.g6), otypes=[float])(vv)


def gear_loss_torque(tau: float, v: float, eta: float, loss_speed: float, kh: float = 0.0) -> float:
    """Mesh-loss torque [N m] opposing gear rate ``v`` [rad/s] when the gear passes ``tau`` [N m].

    ``kh`` [rad/s per N m] widens the smoothing band as the plant does (0 = the plain ``loss_speed``).
    """
    return float(k_gear_loss(float(tau), float(v), 1.0 / eta - 1.0, 1.0 - eta, loss_speed * loss_speed, kh))


def backlash_torque(delta: float, ddelta: float, p: BacklashParams) -> float:
    """Gear torque [N m] on the link for deflection ``delta`` [rad] and rate ``ddelta`` [rad/s]."""
    return float(k_backlash(delta, ddelta, 0.5 * p.width, p.stiffness, p.damping))


def armature_voltage(duty: float, direction: int, drive: int, emf: float, v_supply: float) -> float:
    """Armature voltage [V] from the PWM driver in state ``drive`` (see the module docstring)."""
    if direction not in (0, 1):
        raise ValueError(f"direction = {direction!r} is outside the allowed set {{0, 1}}")
    if int(drive) not in DRIVE_NAMES:
        raise ValueError(f"drive = {drive!r} is outside the allowed set {sorted(DRIVE_NAMES)}")
    return float(k_armature_voltage(float(duty), int(direction), int(drive), float(emf), float(v_supply)))


def encoder_counts(angle: float, lines: int) -> int:
    """x4 quadrature count [counts] of a shaft angle ``angle`` [rad] for a ``lines``-line encoder on it."""
    return int(k_encoder(float(angle), 4.0 * lines / (2.0 * math.pi)))
