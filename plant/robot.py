r"""The whole plant as one fixed-step kernel: two PWM-driven DC motors, gears with backlash, the 2-DOF arm.

Inputs per control period ``dt`` (1 ms): PWM duty and direction per motor and the driver state (drive,
coast or brake, :mod:`hardware.driver`).
Output: the x4 quadrature counts of both encoders, each on the shaft :mod:`hardware` places it on (joint 1
on the link, joint 2 on motor 2 by default). See docs/contracts.md ("Plant").

Model
-----
Per joint ``j`` with gear ratio ``n``, link angle ``q`` and gear deflection ``delta = theta_m/n - (q - q0)``
(link side; 0 when centred in the backlash band)::

    L_a di/dt + R_a i = V_a - K_b n (qd + ddelta)                      (armature)
    n^2 J_m (qdd + dddelta) = n K_m i - n^2 B_m (qd + ddelta) - tau_g - tau_loss   (rotor, reflected)
    M(q) qdd + C(q, qd) qd + G(q) + F(qd) = tau_g                     (arm, plant.arm; joint friction F)

with ``tau_g`` the backlash spring/damper and ``tau_loss`` the gear's mesh loss (load-dependent friction
``k |tau_g| s(qd + ddelta)``, efficiency ``eta``) of :mod:`plant.drivetrain`. A rigid gear (backlash width
0) has ``delta == 0``: the rotor equation is added to the arm's, giving ONE coupled rigid body
``(M(q) + diag(n^2 J_m)) qdd = n K_m i - n^2 B_m qd - tau_loss - C qd - G - F``. This is the prm2dof.md
pitfall done right: the reflected rotor inertia and the link inertia are never split across a one-step lag.
The rigid gear's transmitted torque is ``tau_t = n K_m i - n^2 B_m qd - tau_loss - n^2 J_m qdd``; with the
loss ``k sigma s tau_t`` linear in it once its sign ``sigma`` and its smoothing band are fixed, the loss is
solved exactly with the accelerations: the sign from the loss-free solution (exact for one joint alone),
then once more with the band and sign of the torque that solution transmits (the compliant gear's band
follows its actual torque; this makes the rigid gear its stiff limit). Where the other gear's loss flips a
near-zero tau_t through M12, that gear is evaluated lossless at that stage (and both if that flips the
other), so the loss never injects energy.

Driver current limit (``MotorParams.I_limit``). A chopper driver ends each PWM pulse once the current
reaches its limit; averaged over the PWM period, it holds the armature voltage within ``E +- R_a I_limit``
so that the current's steady value ``(V_a - E)/R_a`` stays within the limit. Per sub-step, when the bridge
is driving and the commanded ``V_a`` lies outside that band (at the sub-step's starting back-emf ``E0``),
the bridge applies the band's edge instead and tracks ``E`` through the sub-step: the current then relaxes
exactly (ZOH) towards ``+-I_limit``, ``i1 = a1 i0 + (1 - a1) (+-I_limit)``, its mean is
``c i0 + (1 - c) (+-I_limit)`` and the motor torque no longer depends on the rotor rate (no back-emf
damping, no lag correction). The current approaches the limit with the armature's own time constant
(<= 0.17 ms) rather than the chopper's faster rise. The band's edge is itself clipped to the rails: beyond
them (|E| > V_supply + R_a I_limit) the bridge cannot hold the current and it exceeds the limit, as it would
on a real bridge. A coasting bridge is not limited (its diodes conduct whatever the current), nor a braking
one (its low-side switches stay on). The state
counts the control periods in which each limit acted (``S_ILIM1``, ``S_ILIM2``) and keeps each motor's peak
|current| since power-up (``S_IPK1``, ``S_IPK2``).

Integration scheme (per sub-step ``h = dt / substeps``)
-----------------------------------------------------
1. Electrical, exact ZOH. The armature current obeys G1(s) = 1/(L_a s + R_a) driven by ``V_a - E``. For a
   back-emf constant over the sub-step, the current is ``i(t) = i_ss + (i0 - i_ss) e^{-t/tau_e}``, so its
   mean over the sub-step is ``c i0 + (1 - c) (V_a - E)/R_a`` with ``c = (1 - a1)/(alpha_1 h) = b1 L_a / h``
   and the end value ``a1 i0 + b1 (V_a - E)``, where ``a1, b1`` are python-control's ``c2d(G1, h, 'zoh')``
   coefficients. The mean motor torque is therefore affine in the rotor rate:
   ``tau_m(v) = A - D v`` with ``A = n K_m (c i0 + (1 - c) V_a / R_a)`` and
   ``D = n^2 K_m K_b (1 - c) / R_a + n^2 B_m``.
2. Mechanical, classical RK4 on the coupled rigid body (plus the two deflections when backlash is on),
   with ``tau_m(v)`` evaluated at every stage's own rate. The back-emf braking (up to ~250 1/s at joint 2)
   thus enters implicitly in each stage instead of one sub-step late, and rotor + link inertia are one
   matrix, so the scheme is stable at the 1 ms control period.
   Electrical lag: the mean above holds the back-emf constant; with the rotor accelerating, the current
   trails its quasi-static value by ~tau_e, which misses a torque ``lambda * acceleration`` with
   ``lambda = n^2 K_m K_b ((1 - c) tau_e - c h/2) / R_a`` (0 <= lambda << n^2 J_m: 1e-3 of it at joint 1,
   h = 0.5 ms). Being proportional to the acceleration it is folded exactly into the rotor inertia,
   ``n^2 J_m - lambda``, whenever current can flow (not for an open-circuited armature). This makes the
   electro-mechanical coupling second order in h (checked against a Radau solution of the full 6-state
   ODE in the tests).
3. The current is advanced by the exact ZOH response to a back-emf ramping linearly over the sub-step
   from its start to its end value: ``i1 = a1 i0 + b1 (V_a - E0) - (1 - c) (E1 - E0) / R_a``. With the
   bridge off and the diodes conducting, the current is kept one-signed (``V_a i <= 0``).

Why RK4 and not a symplectic scheme: the arm's Hamiltonian is not separable (M depends on q), so the
explicit symplectic schemes (Stormer-Verlet, symplectic Euler) are not symplectic in the (q, qd) form the
plant needs, and the implicit ones (implicit midpoint) need a nonlinear solve per step. RK4 is explicit,
4th order, and at the arm's frequencies (omega h ~ 0.005 at h = 0.5 ms) its secular energy error,
O((omega h)^4) per period, is negligible (tests/plant/test_plant_validation.py prints the measured drift
for the unforced frictionless arm, rigid and with the undamped backlash springs, whose contact modes of
120-140 rad/s and the kink at the band edge dominate it). Stability: RK4's real-axis limit is 2.78 / h.
The stiffest rates are the joint friction's slope at rest, ``g1 (g2 - g3) + g4 g5 + g6`` acting on the bare
links (largest eigenvalue of ``M(q)^-1 diag(F'(0))`` over q2; about 1 / h at the defaults), and the gear
loss's damping of the rotors, at most ``1 / LOSS_TIME`` (see :mod:`plant.drivetrain`); :func:`pack`
rejects a plant whose friction rate exceeds 2.5 / h, naming the sub-steps it needs. Back-emf braking
(~250 1/s) and contact damping (~60 1/s) are far below, and the electrical pole (~9000 1/s) never enters
the RK4 stages at all.

The motor's mechanical ZOH block G2 = 1/(J_m s + B_m) describes the rotor alone; coupled to the arm the
rotor's pole moves with M(q) (this is exactly the pitfall), so G2's coefficients (see
:func:`plant.motor.zoh_tf`) are the oracle of the free-rotor block-diagram test, not a stage of the
coupled update; the rotor's B_m enters the coupled body as the viscous term n^2 B_m.

Backlash width 0 on a joint selects the rigid branch for that joint (delta and its rate stay exactly 0 and
the rotor inertia joins M(q)); a joint with width > 0 carries the compliant dead-band gear.

Switched off (``eta = 1``, ``I_limit`` 0 or inf, encoders on the motors), each feature's code path is
skipped and the kernel gives the bits of the plant before these features existed (tests/plant keeps a
recording of them).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numba
import numpy as np

from hardware import DRIVE_COAST, DRIVE_NAMES, DRIVE_ON, EncoderSpec
from plant.arm import (
    ARM_I1,
    ARM_I2,
    NARM,
    ArmParams,
    k_coriolis,
    k_gravity,
    k_mass,
    pack_arm,
    potential_energy,
)
from plant.drivetrain import (
    LOSS_TIME,
    BacklashParams,
    EncoderParams,
    FrictionParams,
    GearParams,
    k_armature_voltage,
    k_backlash,
    k_encoder,
    k_friction,
    k_loss_ratio,
)
from plant.motor import MotorParams, zoh_coefficients

__all__ = [
    "PlantParams",
    "pack",
    "pack_joint",
    "initial_state",
    "plant_step",
    "joint_angles",
    "plant_energy",
    "friction_rate",
    "Robot",
    "NSTATE",
    "S_Q1",
    "S_Q2",
    "S_QD1",
    "S_QD2",
    "S_I1",
    "S_I2",
    "S_DEL1",
    "S_DEL2",
    "S_DELD1",
    "S_DELD2",
    "S_TH1",
    "S_TH2",
    "S_WM1",
    "S_WM2",
    "S_Q01",
    "S_Q02",
    "S_T",
    "S_ILIM1",
    "S_ILIM2",
    "S_IPK1",
    "S_IPK2",
]

# ---- true state indices --------------------------------------------------------------------------------
S_Q1, S_Q2 = 0, 1  # link angles [rad]
S_QD1, S_QD2 = 2, 3  # link rates [rad/s]
S_I1, S_I2 = 4, 5  # armature currents [A]
S_DEL1, S_DEL2 = 6, 7  # gear deflection theta_m/n - (q - q0) [rad, link side]; 0 = centred in the band
S_DELD1, S_DELD2 = 8, 9  # deflection rates [rad/s]
S_TH1, S_TH2 = 10, 11  # motor-shaft angles since power-up [rad, motor side] (derived each step)
S_WM1, S_WM2 = 12, 13  # motor-shaft rates [rad/s, motor side] (derived each step)
S_Q01, S_Q02 = 14, 15  # link angles at power-up [rad]
S_T = 16  # time since power-up [s]
S_ILIM1, S_ILIM2 = 17, 18  # control periods in which each motor's driver current limit acted [periods]
S_IPK1, S_IPK2 = 19, 20  # peak |armature current| since power-up [A]
NSTATE = 21

# ---- pcoef layout: arm block first (plant.arm ARM_* indices), then globals, then one block per motor --
P_DT = NARM
P_H = NARM + 1
P_NSUB = NARM + 2
P_MOT = NARM + 3
# offsets inside a motor block
M_AE, M_BE, M_CAVG, M_RINV, M_KBN, M_KMN, M_J, M_B, M_VS, M_N, M_CPR = range(11)
F_G1, F_G2, F_G3, F_G4, F_G5, F_G6 = range(11, 17)
BL_RIGID, BL_HALF, BL_K, BL_C = range(17, 21)
M_LAG = 21
M_ELINK = 22  # 1 = encoder on the link (counts q - q0), 0 = on the motor (theta_m); M_CPR is per its shaft
# gear loss: k driving / driven, v_s^2, band widening per N m, 1 = rigid gear with a loss
G_KF, G_KR, G_VS2, G_KH, G_RL = range(23, 28)
I_VLIM, I_MAX = 28, 29  # current limit: R_a I_limit [V] (0 = none) and I_limit [A]
NMOT = 30
NPCOEF = P_MOT + 2 * NMOT


#: Suffix of the perturbation-range keys in a parameter file (``g1_range = [lo, hi]`` beside ``g1``).
RANGE_SUFFIX = "_range"


def _pair(value: object, cls: type, name: str) -> None:
    if not (isinstance(value, tuple) and len(value) == 2 and all(isinstance(v, cls) for v in value)):
        raise ValueError(f"PlantParams.{name} must be a tuple of two {cls.__name__}, got {value!r}")


@dataclass(frozen=True)
class PlantParams:
    """Everything the plant needs, as data. Validated on construction; use ``dataclasses.replace``.

    Parameters
    ----------
    motors : tuple of MotorParams
        Joint-1 and joint-2 motors (Table 3). Their ``V_supply`` and ``I_limit`` are the H-bridge's bus
        voltage and current limit (2.2 A and 1.7 A by default), so the driver has no separate field.
    arm : ArmParams
        Links and payload (Table 2).
    gears : GearParams
        Ratios 86 and 86 * 44/13, mesh efficiencies (0.70, 0.665) and the loss's smoothing speed.
    friction : tuple of FrictionParams
        Joint friction (eq. 16), link side; its slope at rest must suit the sub-step (see :func:`pack`).
    backlash : tuple of BacklashParams
        Gear dead bands; width 0 = rigid gear.
    encoders : EncoderParams
        Lines and shaft per joint (joint 1: 3600 on the link, joint 2: 500 on motor 2; from
        :mod:`hardware`), decoded x4.
    dt : float
        Control period [s], in (0, 0.1].
    substeps : int
        Internal integration sub-steps per ``dt``, 1..1000.
    """

    motors: tuple[MotorParams, MotorParams] = field(default_factory=lambda: (MotorParams.joint1(),
                                                                             MotorParams.joint2()))
    arm: ArmParams = field(default_factory=ArmParams)
    gears: GearParams = field(default_factory=GearParams)
    friction: tuple[FrictionParams, FrictionParams] = field(
        default_factory=lambda: (FrictionParams.joint1(), FrictionParams.joint2()))
    backlash: tuple[BacklashParams, BacklashParams] = field(
        default_factory=lambda: (BacklashParams.joint1(), BacklashParams.joint2()))
    encoders: EncoderParams = field(default_factory=EncoderParams)
    dt: float = 1e-3
    substeps: int = 2

    def __post_init__(self) -> None:
        _pair(self.motors, MotorParams, "motors")
        _pair(self.friction, FrictionParams, "friction")
        _pair(self.backlash, BacklashParams, "backlash")
        for name, cls in (("arm", ArmParams), ("gears", GearParams), ("encoders", EncoderParams)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"PlantParams.{name} must be a {cls.__name__}, got {getattr(self, name)!r}")
        if not (isinstance(self.dt, int | float) and math.isfinite(self.dt) and 0.0 < self.dt <= 0.1):
            raise ValueError(f"PlantParams.dt = {self.dt!r} s is outside the allowed range (0, 0.1]")
        if not (isinstance(self.substeps, int) and 1 <= self.substeps <= 1000):
            raise ValueError(f"PlantParams.substeps = {self.substeps!r} is outside the allowed range 1..1000")

    @classmethod
    def default(cls, payload_kg: float = 0.0) -> PlantParams:
        """The study's arm and motors with default friction and backlash and a tip payload [kg]."""
        return cls(arm=ArmParams(payload=payload_kg))

    @property
    def ratios(self) -> tuple[float, float]:
        """Gear ratios (n1, n2)."""
        return self.gears.n1, self.gears.n2

    def replace(self, **changes: object) -> PlantParams:
        """A copy with ``changes`` applied (validated)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, dict[str, float | int]]:
        """Plain nested dict with the sections that :meth:`from_dict` reads."""
        d: dict[str, dict[str, float | int]] = {"plant": {"dt": self.dt, "substeps": self.substeps}}
        for section, obj in _sections(self).items():
            d[section] = dataclasses.asdict(obj)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, dict[str, object]]) -> PlantParams:
        """Build from a nested dict (e.g. parsed TOML); missing sections/keys keep the defaults.

        A key ``<field>_range`` beside a field is its perturbation range (read by :mod:`plant.perturb`) and
        is skipped here; a ``_range`` key without its field is unknown.

        Raises ValueError naming an unknown section or key, or any field outside its allowed range.
        """
        base = cls()
        known = {"plant"} | set(_sections(base))
        for section, table in data.items():
            if section not in known:
                raise ValueError(f"unknown plant parameter section [{section}]; allowed: {sorted(known)}")
            if not isinstance(table, dict):
                raise ValueError(f"plant parameter section [{section}] must be a table")
        objs = {}
        for section, obj in _sections(base).items():
            names = {f.name for f in dataclasses.fields(obj)}
            table = {k: v for k, v in data.get(section, {}).items()
                     if not (k.endswith(RANGE_SUFFIX) and k[:-len(RANGE_SUFFIX)] in names)}
            for key in table:
                if key not in names:
                    raise ValueError(f"unknown key {key!r} in [{section}]; allowed: {sorted(names)}")
            objs[section] = dataclasses.replace(obj, **table)
        top = dict(data.get("plant", {}))
        for key in top:
            if key not in ("dt", "substeps"):
                raise ValueError(f"unknown key {key!r} in [plant]; allowed: ['dt', 'substeps']")
        return cls(motors=(objs["motor1"], objs["motor2"]), arm=objs["arm"], gears=objs["gears"],
                   friction=(objs["friction1"], objs["friction2"]),
                   backlash=(objs["backlash1"], objs["backlash2"]), encoders=objs["encoders"],
                   dt=top.get("dt", base.dt), substeps=top.get("substeps", base.substeps))

    @classmethod
    def from_toml(cls, path: str | Path | None = None) -> PlantParams:
        """Load an arm file or a plant-parameter file (default: the study's arm, ``arms/prm2dof.toml``).

        See :func:`plant.armfile.plant_params_from_file`.
        """
        from plant.armfile import DEFAULT_ARM, plant_params_from_file  # the arm files build on this module

        return plant_params_from_file(DEFAULT_ARM if path is None else path)


def _sections(p: PlantParams) -> dict[str, object]:
    return {"motor1": p.motors[0], "motor2": p.motors[1], "arm": p.arm, "gears": p.gears,
            "friction1": p.friction[0], "friction2": p.friction[1], "backlash1": p.backlash[0],
            "backlash2": p.backlash[1], "encoders": p.encoders}


#: Largest (stiffest rate) x (sub-step) that :func:`pack` accepts; RK4's real-axis limit is 2.78.
MAX_RATE_STEP = 2.5


def friction_rate(params: PlantParams) -> float:
    """The stiffest rate [1/s] of the joint friction near rest: the largest eigenvalue, over q2, of
    ``M_eff(q2)^-1 diag(F1'(0), F2'(0))`` (``M_eff``: the links' inertia plus the rotors' of rigid gears)."""
    arm = pack_arm(params.arm)
    slope = [f.slope_at_rest for f in params.friction]
    jr = [n * n * m.J_m if b.width == 0.0 else 0.0
          for m, n, b in zip(params.motors, params.ratios, params.backlash, strict=True)]
    worst = 0.0
    for q2 in np.linspace(-math.pi, math.pi, 361):
        m11, m12, m22 = k_mass(math.cos(q2), math.sin(q2), arm)
        m11, m22 = m11 + jr[0], m22 + jr[1]
        det = m11 * m22 - m12 * m12
        if det <= 0.0:  # massless links (no backlash): nothing for the friction to act on but the rotors
            continue
        tr = (m22 * slope[0] + m11 * slope[1]) / det
        worst = max(worst, 0.5 * tr + math.sqrt(max(0.25 * tr * tr - slope[0] * slope[1] / det, 0.0)))
    return worst


def _check_friction_rate(params: PlantParams, h: float) -> None:
    lam = friction_rate(params)
    if lam * h > MAX_RATE_STEP:
        need, top = math.ceil(lam * params.dt / MAX_RATE_STEP), MAX_RATE_STEP / h
        raise ValueError(f"PlantParams.friction: its slope at rest, g1 (g2 - g3) + g4 g5 + g6, gives the "
                         f"links a rate of {lam:.0f} 1/s, beyond {MAX_RATE_STEP} / h = {top:.0f} 1/s at "
                         f"substeps = {params.substeps}: raise substeps to {need} or soften g2, g5")


def pack_joint(pc: np.ndarray, o: int, m: MotorParams, n: float, fr: FrictionParams, bl: BacklashParams,
               eta: float, loss_speed: float, encoder: EncoderSpec, h: float, where: str) -> None:
    """Fill one joint's block of ``NMOT`` coefficients at ``pc[o:]`` (``M_*``, ``F_*``, ``BL_*``, ``G_*``,
    ``I_*`` offsets): motor ZOH at the sub-step ``h``, gear, friction, backlash, encoder. Shared with the
    N-joint plant (:mod:`plant.chain`); ``where`` names the motor in errors."""
    a1, b1, _, _ = zoh_coefficients(m, h)
    pc[o + M_AE], pc[o + M_BE] = a1, b1
    pc[o + M_CAVG] = b1 * m.L_a / h  # mean of the ZOH current response, (1 - a1) / (alpha_1 h)
    pc[o + M_RINV] = 1.0 / m.R_a
    pc[o + M_KBN] = m.K_b * n
    pc[o + M_KMN] = m.K_m * n
    # Electrical lag correction: the armature current trails its quasi-static value by ~tau_e, which
    # the sub-step mean above misses by ((1 - c) tau_e - c h / 2) dE/dt / R_a. dE/dt = K_b n * rotor
    # acceleration, so the missed torque is exactly an inertia term: fold it into the rotor inertia.
    c = pc[o + M_CAVG]
    lag = ((1.0 - c) * m.L_a / m.R_a - c * h / 2.0) * (n * m.K_m) * (n * m.K_b) / m.R_a
    pc[o + M_J] = n * n * m.J_m
    pc[o + M_LAG] = lag
    if lag >= 0.5 * n * n * m.J_m:
        raise ValueError(f"{where}: electrical lag inertia {lag:.3g} kg m^2 is not small "
                         f"against the reflected rotor inertia {n * n * m.J_m:.3g}: raise substeps")
    pc[o + M_B] = n * n * m.B_m
    pc[o + M_VS] = m.V_supply
    pc[o + M_N] = n
    # counts per radian of the shaft the encoder sits on (the link's or the rotor's)
    pc[o + M_CPR] = 4.0 * encoder.lines / (2.0 * math.pi)
    pc[o + M_ELINK] = 1.0 if encoder.place == "link" else 0.0
    if eta < 1.0:
        pc[o + G_KF], pc[o + G_KR] = 1.0 / eta - 1.0, 1.0 - eta
        pc[o + G_VS2] = loss_speed ** 2
        # widen the smooth sign's band with the torque: the loss's damper on the rotor never acts faster
        # than LOSS_TIME, whatever the torque (RK4 is stable for h < 2.78 LOSS_TIME)
        pc[o + G_KH] = pc[o + G_KF] * LOSS_TIME / (pc[o + M_J] - lag)
        pc[o + G_RL] = 1.0 if bl.width == 0.0 else 0.0
    i_lim = m.current_limit
    if i_lim < math.inf:
        pc[o + I_VLIM], pc[o + I_MAX] = m.R_a * i_lim, i_lim
    pc[o + F_G1: o + F_G6 + 1] = (fr.g1, fr.g2, fr.g3, fr.g4, fr.g5, fr.g6)
    pc[o + BL_RIGID] = 1.0 if bl.width == 0.0 else 0.0
    pc[o + BL_HALF], pc[o + BL_K], pc[o + BL_C] = 0.5 * bl.width, bl.stiffness, bl.damping


def pack(params: PlantParams) -> np.ndarray:
    """Coefficient vector ``pcoef`` read by :func:`plant_step` (includes python-control ZOH coefficients)."""
    pc = np.zeros(NPCOEF)
    pc[:NARM] = pack_arm(params.arm)
    h = params.dt / params.substeps
    pc[P_DT], pc[P_H], pc[P_NSUB] = params.dt, h, float(params.substeps)
    encoders = params.encoders.specs
    if h > MAX_RATE_STEP * LOSS_TIME and min(params.gears.efficiencies) < 1.0:
        raise ValueError(f"PlantParams.substeps = {params.substeps}: the sub-step {h:.3g} s is too long for "
                         f"the gear losses (at most {MAX_RATE_STEP * LOSS_TIME:.3g} s): raise substeps")
    _check_friction_rate(params, h)
    if any(b.width > 0.0 for b in params.backlash) and (pc[ARM_I1] <= 0.0 or pc[ARM_I2] <= 0.0):
        raise ValueError("PlantParams.arm: with backlash the links are bodies of their own and need positive "
                         f"inertia about their joints (got {pc[ARM_I1]!r}, {pc[ARM_I2]!r} kg m^2)")
    for j in range(2):
        pack_joint(pc, P_MOT + j * NMOT, params.motors[j], params.ratios[j], params.friction[j],
                   params.backlash[j], params.gears.efficiencies[j], params.gears.loss_speed, encoders[j], h,
                   f"PlantParams.motors[{j}]")
    return pc


def initial_state(params: PlantParams, q0: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Arm at rest at link angles ``q0`` [rad], no current, backlash centred, encoders at 0."""
    q = np.asarray(q0, dtype=np.float64)
    if q.shape != (2,) or not np.all(np.isfinite(q)):
        raise ValueError(f"q0 = {q0!r} must be two finite angles in rad")
    s = np.zeros(NSTATE)
    s[S_Q1], s[S_Q2] = q
    s[S_Q01], s[S_Q02] = q
    return s


@numba.njit(cache=True, inline="always")  # inlined in numba IR: ~15 % faster step
def _motor_torque_coefs(pc: np.ndarray, o: int, i0: float, v: float, duty: float, direction: int,
                        drive: int) -> tuple[float, float, float, float, bool, float]:
    """Per sub-step affine motor torque ``A - D v``, effective rotor inertia, armature voltage, open flag,
    and the current limit in force (+1 / -1: the current relaxes to +-I_limit; 0: not limited)."""
    emf = pc[o + M_KBN] * v
    vs = pc[o + M_VS]
    va = k_armature_voltage(duty, direction, drive, emf, vs)
    c = pc[o + M_CAVG]
    if drive == DRIVE_COAST and abs(emf) <= vs:
        # bridge off below the rails: open circuit, the current only decays
        return pc[o + M_KMN] * c * i0, pc[o + M_B], pc[o + M_J], va, True, 0.0
    kmn = pc[o + M_KMN]
    vlim = pc[o + I_VLIM]
    if drive == DRIVE_ON and vlim > 0.0:
        # chopper limit: V_a held within E +- R_a I_limit, itself within the rails
        lim = 0.0
        if va > emf + vlim:
            lim = 1.0 if emf + vlim >= -vs else 0.0
            va = max(emf + vlim, -vs)
        elif va < emf - vlim:
            lim = -1.0 if emf - vlim <= vs else 0.0
            va = min(emf - vlim, vs)
        if lim != 0.0:
            # the current relaxes to +-I_limit whatever the rotor rate: no back-emf damping, no lag term
            return kmn * (c * i0 + (1.0 - c) * lim * pc[o + I_MAX]), pc[o + M_B], pc[o + M_J], va, False, lim
    a = kmn * (c * i0 + (1.0 - c) * pc[o + M_RINV] * va)
    d = pc[o + M_B] + kmn * (1.0 - c) * pc[o + M_RINV] * pc[o + M_KBN]
    return a, d, pc[o + M_J] - pc[o + M_LAG], va, False, 0.0


@numba.njit(cache=True)
def _current_update(pc: np.ndarray, o: int, i0: float, va: float, v0: float, v1: float, open_circuit: bool,
                    regen: bool, lim: float) -> float:
    """Exact armature current after a sub-step for a back-emf ramping from K_b n v0 to K_b n v1."""
    if open_circuit:
        return pc[o + M_AE] * i0
    if lim != 0.0:
        # the limited bridge tracks the back-emf: V_a - E stays +-R_a I_limit through the sub-step
        return pc[o + M_AE] * i0 + pc[o + M_BE] * (lim * pc[o + I_VLIM])
    e0 = pc[o + M_KBN] * v0
    e1 = pc[o + M_KBN] * v1
    i = pc[o + M_AE] * i0 + pc[o + M_BE] * (va - e0) - (1.0 - pc[o + M_CAVG]) * pc[o + M_RINV] * (e1 - e0)
    if regen:
        # bridge off, free-wheel diodes conducting: they only pass current back into the bus (V_a i <= 0)
        i = min(i, 0.0) if va > 0.0 else max(i, 0.0)
    return i


@numba.njit(cache=True, inline="always")  # inlined in numba IR: ~15 % faster step
def _joint_terms(pc: np.ndarray, o: int, w: float, dl: float, dd: float, a: float,
                 d: float, jm: float) -> tuple[float, float, float]:
    """(torque on the link, rotor acceleration, rotor inertia to add to M) for one joint.

    Rigid gear: the rotor joins the link (its inertia is added to M, its torque acts on the link).
    Compliant gear: the link feels the gear torque, the rotor accelerates on its own.
    """
    fr = k_friction(w, pc[o + F_G1], pc[o + F_G2], pc[o + F_G3], pc[o + F_G4], pc[o + F_G5], pc[o + F_G6])
    if pc[o + BL_RIGID] != 0.0:
        return a - d * w - fr, 0.0, jm
    tg = k_backlash(dl, dd, pc[o + BL_HALF], pc[o + BL_K], pc[o + BL_C])
    t = a - d * (w + dd) - tg
    if pc[o + G_KF] != 0.0:
        # mesh loss on the rotor side: it carries tg and turns at the rotor's rate
        t -= tg * k_loss_ratio(tg, w + dd, pc[o + G_KF], pc[o + G_KR], pc[o + G_VS2], pc[o + G_KH])
    return tg - fr, t / jm, 0.0


@numba.njit(cache=True)
def _rigid_beta(pc: np.ndarray, o: int, t: float, w: float) -> tuple[float, float]:
    """``(beta, t)``: a rigid gear's loss is ``beta (u - jr qdd)`` for a transmitted torque like ``t``.

    The loss ``k sigma s tau_t`` with ``tau_t = (u - jr qdd) / (1 + k sigma s)`` gives
    ``beta = k sigma s / (1 + k sigma s)`` (``1 + k sigma s > 0``: ``k < 1`` whenever ``sigma s < 0``);
    ``t`` sets the sign ``sigma`` and the smoothing band. ``(0, 0)`` for a lossless or compliant gear.
    """
    if pc[o + G_RL] == 0.0 or t == 0.0:
        return 0.0, 0.0
    ks = k_loss_ratio(t, w, pc[o + G_KF], pc[o + G_KR], pc[o + G_VS2], pc[o + G_KH])
    return ks / (1.0 + ks), t


@numba.njit(cache=True)
def _same_beta(pc: np.ndarray, o: int, t: float, t_new: float) -> bool:
    """Whether ``t_new`` gives the beta that ``t`` gave: same sign and both in the unwidened band."""
    if pc[o + G_RL] == 0.0:
        return True
    w0 = t * pc[o + G_KH]  # as k_loss_ratio widens the band
    w1 = t_new * pc[o + G_KH]
    return t * t_new > 0.0 and w0 * w0 <= pc[o + G_VS2] and w1 * w1 <= pc[o + G_VS2]


@numba.njit(cache=True)
def _solve_lossy(m11: float, m12: float, m22: float, r1: float, r2: float, be1: float, be2: float, u1: float,
                 u2: float, jr1: float, jr2: float) -> tuple[float, float]:
    """``(M + diag((1 - beta) jr)) qdd = r - beta u``: the rigid body with losses ``beta (u - jr qdd)``."""
    n11 = m11 - be1 * jr1
    n22 = m22 - be2 * jr2
    s1 = r1 - be1 * u1
    s2 = r2 - be2 * u2
    inv = 1.0 / (n11 * n22 - m12 * m12)
    return (n22 * s1 - m12 * s2) * inv, (n11 * s2 - m12 * s1) * inv


@numba.njit(cache=True)
def _rigid_loss_acc(pc: np.ndarray, m11: float, m12: float, m22: float, r1: float, r2: float, qa1: float,
                    qa2: float, w1: float, w2: float, u1: float, u2: float, jr1: float,
                    jr2: float) -> tuple[float, float]:
    """Link accelerations with the rigid gears' mesh losses solved with them (see the module notes)."""
    o1, o2 = P_MOT, P_MOT + NMOT
    # the loss-free transmitted torques give the losses' signs; one more pass gives their bands the torques
    # actually transmitted, (1 - beta)(u - jr qdd), as the compliant gear has them
    be1, t1 = _rigid_beta(pc, o1, u1 - jr1 * qa1, w1)
    be2, t2 = _rigid_beta(pc, o2, u2 - jr2 * qa2, w2)
    x1, x2 = _solve_lossy(m11, m12, m22, r1, r2, be1, be2, u1, u2, jr1, jr2)
    n1 = (1.0 - be1) * (u1 - jr1 * x1)
    n2 = (1.0 - be2) * (u2 - jr2 * x2)
    if not (_same_beta(pc, o1, t1, n1) and _same_beta(pc, o2, t2, n2)):  # (else the pass changes no bit)
        be1, t1 = _rigid_beta(pc, o1, n1, w1)
        be2, t2 = _rigid_beta(pc, o2, n2, w2)
        x1, x2 = _solve_lossy(m11, m12, m22, r1, r2, be1, be2, u1, u2, jr1, jr2)
    f1 = (u1 - jr1 * x1) * t1 < 0.0
    f2 = (u2 - jr2 * x2) * t2 < 0.0
    if f1 or f2:
        # the other gear's loss flipped this one's (near-zero) torque through M12: this gear lossless here
        if f1:
            be1, t1 = 0.0, 0.0
        if f2:
            be2, t2 = 0.0, 0.0
        x1, x2 = _solve_lossy(m11, m12, m22, r1, r2, be1, be2, u1, u2, jr1, jr2)
        if (u1 - jr1 * x1) * t1 < 0.0 or (u2 - jr2 * x2) * t2 < 0.0:
            return qa1, qa2  # never a wrong-signed (energy-injecting) loss: lossless at this stage
    return x1, x2


@numba.njit(cache=True, inline="always")  # inlined in numba IR: ~15 % faster step
def _acc(pc: np.ndarray, q1: float, q2: float, w1: float, w2: float, d1: float, d2: float, dd1: float,
         dd2: float, a1: float, b1: float, j1: float, a2: float, b2: float,
         j2: float) -> tuple[float, float, float, float]:
    """Link accelerations and deflection accelerations of the coupled system."""
    o1, o2 = P_MOT, P_MOT + NMOT
    s1, c1 = math.sin(q1), math.cos(q1)
    s2, c2 = math.sin(q2), math.cos(q2)
    s12 = s1 * c2 + c1 * s2
    c12 = c1 * c2 - s1 * s2
    m11, m12, m22 = k_mass(c2, s2, pc)
    cq1, cq2 = k_coriolis(c2, s2, w1, w2, pc)
    g1, g2 = k_gravity(c1, s1, c12, s12, pc)
    tl1, am1, jr1 = _joint_terms(pc, o1, w1, d1, dd1, a1, b1, j1)
    tl2, am2, jr2 = _joint_terms(pc, o2, w2, d2, dd2, a2, b2, j2)
    m11 += jr1
    m22 += jr2
    r1 = tl1 - cq1 - g1
    r2 = tl2 - cq2 - g2
    inv = 1.0 / (m11 * m22 - m12 * m12)
    qa1 = (m22 * r1 - m12 * r2) * inv
    qa2 = (m11 * r2 - m12 * r1) * inv
    if pc[o1 + G_RL] != 0.0 or pc[o2 + G_RL] != 0.0:
        qa1, qa2 = _rigid_loss_acc(pc, m11, m12, m22, r1, r2, qa1, qa2, w1, w2, a1 - b1 * w1, a2 - b2 * w2,
                                   jr1, jr2)
    # rigid gear: no deflection; compliant: the rotor's acceleration minus the link's
    e1 = 0.0 if pc[o1 + BL_RIGID] != 0.0 else am1 - qa1
    e2 = 0.0 if pc[o2 + BL_RIGID] != 0.0 else am2 - qa2
    return qa1, qa2, e1, e2


@numba.njit(cache=True)
def plant_step(state: np.ndarray, pcoef: np.ndarray, duty1: float, dir1: int, duty2: float, dir2: int,
               drive: int, counts_out: np.ndarray) -> None:
    """Advance the plant by one control period ``dt`` and write both encoder counts.

    Parameters
    ----------
    state : ndarray of float64, shape (NSTATE,)
        True plant state (``S_*`` indices), updated in place.
    pcoef : ndarray of float64
        From :func:`pack`.
    duty1, duty2 : float
        PWM duty in [0, 1] (clipped).
    dir1, dir2 : int
        1 = positive armature voltage, 0 = negative.
    drive : int
        Driver state (:mod:`hardware.driver`): 1 = DRIVE_ON (PWM), 0 = DRIVE_COAST (bridge off),
        2 = DRIVE_BRAKE (armature shorted), see :mod:`plant.drivetrain`; True / False mean 1 / 0.
    counts_out : ndarray of int64, shape (>= 2,)
        Receives the x4 quadrature counts of encoder 1 and encoder 2 (unbounded), each of the angle of
        the shaft it sits on: the link angle since power-up or the rotor angle.
    """
    o1, o2 = P_MOT, P_MOT + NMOT
    h = pcoef[P_H]
    hh = 0.5 * h
    h6 = h / 6.0
    q1, q2, w1, w2 = state[S_Q1], state[S_Q2], state[S_QD1], state[S_QD2]
    d1, d2, v1, v2 = state[S_DEL1], state[S_DEL2], state[S_DELD1], state[S_DELD2]
    i1, i2 = state[S_I1], state[S_I2]
    pk1, pk2 = state[S_IPK1], state[S_IPK2]
    hit1 = False
    hit2 = False
    for _ in range(int(pcoef[P_NSUB])):
        r1, r2 = w1 + v1, w2 + v2  # rotor rates (link side) at the start of the sub-step
        ta1, td1, tj1, va1, open1, lim1 = _motor_torque_coefs(pcoef, o1, i1, r1, duty1, dir1, drive)
        ta2, td2, tj2, va2, open2, lim2 = _motor_torque_coefs(pcoef, o2, i2, r2, duty2, dir2, drive)
        hit1 = hit1 or lim1 != 0.0
        hit2 = hit2 or lim2 != 0.0
        # RK4 stage 1..4 on (q, delta) with rates (w, v) and accelerations (a, e)
        ka1, ka2, ke1, ke2 = _acc(pcoef, q1, q2, w1, w2, d1, d2, v1, v2, ta1, td1, tj1, ta2, td2, tj2)
        w1b, w2b, v1b, v2b = w1 + hh * ka1, w2 + hh * ka2, v1 + hh * ke1, v2 + hh * ke2
        kb1, kb2, kf1, kf2 = _acc(pcoef, q1 + hh * w1, q2 + hh * w2, w1b, w2b, d1 + hh * v1, d2 + hh * v2,
                                  v1b, v2b, ta1, td1, tj1, ta2, td2, tj2)
        w1c, w2c, v1c, v2c = w1 + hh * kb1, w2 + hh * kb2, v1 + hh * kf1, v2 + hh * kf2
        kc1, kc2, kg1, kg2 = _acc(pcoef, q1 + hh * w1b, q2 + hh * w2b, w1c, w2c, d1 + hh * v1b,
                                  d2 + hh * v2b, v1c, v2c, ta1, td1, tj1, ta2, td2, tj2)
        w1d, w2d, v1d, v2d = w1 + h * kc1, w2 + h * kc2, v1 + h * kg1, v2 + h * kg2
        kd1, kd2, kh1, kh2 = _acc(pcoef, q1 + h * w1c, q2 + h * w2c, w1d, w2d, d1 + h * v1c, d2 + h * v2c,
                                  v1d, v2d, ta1, td1, tj1, ta2, td2, tj2)
        dq1 = h6 * (w1 + 2.0 * w1b + 2.0 * w1c + w1d)
        dq2 = h6 * (w2 + 2.0 * w2b + 2.0 * w2c + w2d)
        dd1 = h6 * (v1 + 2.0 * v1b + 2.0 * v1c + v1d)
        dd2 = h6 * (v2 + 2.0 * v2b + 2.0 * v2c + v2d)
        q1 += dq1
        q2 += dq2
        d1 += dd1
        d2 += dd2
        w1 += h6 * (ka1 + 2.0 * kb1 + 2.0 * kc1 + kd1)
        w2 += h6 * (ka2 + 2.0 * kb2 + 2.0 * kc2 + kd2)
        v1 += h6 * (ke1 + 2.0 * kf1 + 2.0 * kg1 + kh1)
        v2 += h6 * (ke2 + 2.0 * kf2 + 2.0 * kg2 + kh2)
        i1 = _current_update(pcoef, o1, i1, va1, r1, w1 + v1, open1, drive == DRIVE_COAST, lim1)
        i2 = _current_update(pcoef, o2, i2, va2, r2, w2 + v2, open2, drive == DRIVE_COAST, lim2)
        pk1 = max(pk1, abs(i1))
        pk2 = max(pk2, abs(i2))
    state[S_Q1], state[S_Q2], state[S_QD1], state[S_QD2] = q1, q2, w1, w2
    state[S_DEL1], state[S_DEL2], state[S_DELD1], state[S_DELD2] = d1, d2, v1, v2
    state[S_I1], state[S_I2] = i1, i2
    n1, n2 = pcoef[o1 + M_N], pcoef[o2 + M_N]
    th1 = n1 * (q1 - state[S_Q01] + d1)
    th2 = n2 * (q2 - state[S_Q02] + d2)
    state[S_TH1], state[S_TH2] = th1, th2
    state[S_WM1], state[S_WM2] = n1 * (w1 + v1), n2 * (w2 + v2)
    state[S_T] += pcoef[P_DT]
    if hit1:
        state[S_ILIM1] += 1.0
    if hit2:
        state[S_ILIM2] += 1.0
    state[S_IPK1], state[S_IPK2] = pk1, pk2
    x1 = q1 - state[S_Q01] if pcoef[o1 + M_ELINK] != 0.0 else th1
    x2 = q2 - state[S_Q02] if pcoef[o2 + M_ELINK] != 0.0 else th2
    counts_out[0] = k_encoder(x1, pcoef[o1 + M_CPR])
    counts_out[1] = k_encoder(x2, pcoef[o2 + M_CPR])


def joint_angles(state: np.ndarray) -> tuple[float, float]:
    """True link angles ``(q1, q2)`` [rad] of a plant state."""
    return float(state[S_Q1]), float(state[S_Q2])


def plant_energy(state: np.ndarray, params: PlantParams) -> float:
    """Stored energy [J]: links + rotors kinetic, gravity, backlash springs and armature inductances."""
    q = state[[S_Q1, S_Q2]]
    qd = state[[S_QD1, S_QD2]]
    m = pack_arm(params.arm)
    m11, m12, m22 = k_mass(math.cos(q[1]), math.sin(q[1]), m)
    e = 0.5 * (m11 * qd[0] ** 2 + 2.0 * m12 * qd[0] * qd[1] + m22 * qd[1] ** 2)
    e += potential_energy(q, params.arm)
    for j, (sd, sv, si) in enumerate(((S_DEL1, S_DELD1, S_I1), (S_DEL2, S_DELD2, S_I2))):
        mot, n, bl = params.motors[j], params.ratios[j], params.backlash[j]
        e += 0.5 * n * n * mot.J_m * (qd[j] + state[sv]) ** 2 + 0.5 * mot.L_a * state[si] ** 2
        pen = abs(state[sd]) - 0.5 * bl.width
        if bl.width > 0.0 and pen > 0.0:
            e += 0.5 * bl.stiffness * pen**2
    return float(e)


class Robot:
    """Convenience wrapper: one plant, ideal voltage commands in, encoder counts out.

    Parameters
    ----------
    params : PlantParams, optional
        Defaults to ``PlantParams.default()``.
    q0 : tuple of float
        Initial link angles [rad].
    """

    def __init__(self, params: PlantParams | None = None, q0: tuple[float, float] = (0.0, 0.0)) -> None:
        self.params = params if params is not None else PlantParams.default()
        self.pcoef = pack(self.params)
        self.state = initial_state(self.params, q0)
        self.counts = np.zeros(2, dtype=np.int64)

    def step(self, voltage_cmd: tuple[float, float] | np.ndarray, drive: int = DRIVE_ON) -> np.ndarray:
        """Apply armature voltages [V] (saturated at +-V_supply) for one period; return the two counts.

        ``drive``: the driver state (:mod:`hardware.driver`; True / False mean drive / coast).
        """
        if int(drive) not in DRIVE_NAMES:
            raise ValueError(f"drive = {drive!r} is outside the allowed set {sorted(DRIVE_NAMES)}")
        v = np.asarray(voltage_cmd, dtype=np.float64)
        if v.shape != (2,) or not np.all(np.isfinite(v)):
            raise ValueError(f"voltage_cmd = {voltage_cmd!r} must be two finite voltages")
        vs = (self.params.motors[0].V_supply, self.params.motors[1].V_supply)
        duty = [min(abs(v[j]), vs[j]) / vs[j] for j in range(2)]
        plant_step(self.state, self.pcoef, duty[0], int(v[0] >= 0.0), duty[1], int(v[1] >= 0.0), int(drive),
                   self.counts)
        return self.counts.copy()

    @property
    def q(self) -> tuple[float, float]:
        """True link angles [rad]."""
        return joint_angles(self.state)
