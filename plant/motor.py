"""Permanent-magnet DC motor: parameters as data and the zero-order-hold discretisation of its linear blocks.

The study's motor (its eq. 2, 3) is two first-order blocks in a loop::

    V_a - K_b * Omega_m -> G1(s) = 1/(L_a s + R_a) -> i_a -> K_m -> (+ tau_m, - tau_l/n)
                        -> G2(s) = 1/(J_m s + B_m) -> Omega_m

:func:`zoh_tf` discretises both blocks with python-control (``control.c2d(..., method='zoh')``); the study's
closed forms (eq. 4g) are the test oracle::

    G_i(z) = (1/k_i) (1 - e^{-alpha_i T}) / (z - e^{-alpha_i T}),  k_1 = R_a, alpha_1 = R_a/L_a,
                                                                    k_2 = B_m, alpha_2 = B_m/J_m.

The driver's current limit (``I_limit``) is a property of the drive, kept here beside the bus voltage
``V_supply`` because both are per-motor driver settings; :mod:`plant.robot` implements it.

The mechanical pole is very slow (alpha_2 T ~ 2e-4 at T = 1 ms), so ``1 - e^{-alpha T}`` must be evaluated
as ``-expm1(-alpha T)``: the naive form loses about four significant digits to cancellation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import control

__all__ = ["MotorParams", "zoh_tf", "zoh_coefficients", "zoh_closed_form"]


def _check_positive(obj: object, names: tuple[str, ...], allow_zero: tuple[str, ...] = ()) -> None:
    """Raise ValueError naming the first field that is not a finite positive (or allowed zero) number."""
    for name in names:
        value = getattr(obj, name)
        ok = isinstance(value, int | float) and math.isfinite(value)
        lo_ok = ok and (value >= 0.0 if name in allow_zero else value > 0.0)
        if not lo_ok:
            rng = "[0, inf)" if name in allow_zero else "(0, inf)"
            raise ValueError(f"{type(obj).__name__}.{name} = {value!r} is outside the allowed range {rng}")


@dataclass(frozen=True)
class MotorParams:
    """DC motor parameters (SI units), rotor side of the gear.

    Parameters
    ----------
    R_a : float
        Armature resistance [ohm].
    L_a : float
        Armature inductance [H].
    K_m : float
        Torque constant [N m / A].
    K_b : float
        Back-emf constant [V s / rad].
    J_m : float
        Rotor inertia [kg m^2].
    B_m : float
        Rotor viscous friction [N m s / rad]; 0 is allowed (frictionless tests).
    V_supply : float
        Supply (H-bridge bus) voltage [V]; the armature voltage saturates at +-V_supply.
    I_limit : float
        Driver current limit [A] (a chopper / cycle-by-cycle limit in the H-bridge); 0 or inf = none.
        While the bridge drives it holds the average armature voltage within ``E +- R_a I_limit``
        (E the back-emf), so the current settles at most at ``I_limit`` (see :mod:`plant.robot`).
    """

    R_a: float
    L_a: float
    K_m: float
    K_b: float
    J_m: float
    B_m: float
    V_supply: float = 24.0
    I_limit: float = 0.0

    def __post_init__(self) -> None:
        _check_positive(self, tuple(f.name for f in fields(self) if f.name != "I_limit"), allow_zero=("B_m",))
        v = self.I_limit
        if not (isinstance(v, int | float) and not math.isnan(v) and v >= 0.0):
            raise ValueError(f"MotorParams.I_limit = {v!r} is outside the allowed range [0, inf] A "
                             "(0 or inf = no limit)")

    @property
    def current_limit(self) -> float:
        """The driver current limit [A], ``inf`` when there is none."""
        return self.I_limit if 0.0 < self.I_limit < math.inf else math.inf

    @classmethod
    def joint1(cls) -> MotorParams:
        """Joint-1 motor (Faulhaber) of the study, Table 3, on a driver limited to 2.2 A.

        The limit keeps the 86:1 gearmotor within the study's "maximum torque about 5 N m":
        ``I = tau_max / (n K_m eta) = 5 / (86 * 0.0377 * 0.70) = 2.2 A`` (eta: the three-stage planetary
        head's data-sheet efficiency, :class:`plant.drivetrain.GearParams`). Unlimited, the 24 V stall
        current would be 14.7 A, about 33 N m at the link.
        """
        return cls(R_a=1.63, L_a=0.270e-3, K_m=0.0377, K_b=0.0377, J_m=4.1e-6, B_m=0.756e-6, V_supply=24.0,
                   I_limit=2.2)

    @classmethod
    def joint2(cls) -> MotorParams:
        """Joint-2 motor (Maxon) of the study, Table 3, on a driver limited to 1.7 A.

        The study gives no torque rating for joint 2; the limit protects its 86:1 three-stage planetary head
        at that head's rated continuous output torque of 4.5 N m (maxon GP 32 A catalogue class, our
        reading): ``4.5 / (86 * 0.044 * 0.70) = 1.7 A`` (the 24 V stall current is 3.3 A).
        """
        return cls(R_a=7.31, L_a=0.832e-3, K_m=0.044, K_b=0.044, J_m=1.05e-6, B_m=1.2e-6, V_supply=24.0,
                   I_limit=1.7)

    @property
    def free_speed_per_volt(self) -> float:
        """Unloaded steady rotor speed per armature volt, K_m / (R_a B_m + K_m K_b) [rad/s/V]."""
        return self.K_m / (self.R_a * self.B_m + self.K_m * self.K_b)


def _check_T(T: float) -> None:
    if not (isinstance(T, int | float) and math.isfinite(T) and T > 0.0):
        raise ValueError(f"sampling time T = {T!r} is outside the allowed range (0, inf) s")


def zoh_tf(params: MotorParams, T: float) -> tuple[control.TransferFunction, control.TransferFunction]:
    """ZOH-discretise the motor's electrical and mechanical blocks with python-control.

    Parameters
    ----------
    params : MotorParams
        The motor.
    T : float
        Sampling time [s].

    Returns
    -------
    G1d, G2d : control.TransferFunction
        Discrete transfer functions (time base ``T``) of G1(s) = 1/(L_a s + R_a) (volts -> amperes) and
        G2(s) = 1/(J_m s + B_m) (N m -> rad/s). If ``B_m == 0`` G2 is the pure integrator 1/(J_m s).
    """
    _check_T(T)
    g1 = control.tf([1.0], [params.L_a, params.R_a])
    g2 = control.tf([1.0], [params.J_m, params.B_m])
    return control.c2d(g1, T, method="zoh"), control.c2d(g2, T, method="zoh")


def zoh_coefficients(params: MotorParams, T: float) -> tuple[float, float, float, float]:
    """First-order ZOH coefficients ``(a1, b1, a2, b2)`` read from :func:`zoh_tf`.

    ``G_i(z) = b_i / (z - a_i)``, i.e. ``y[k+1] = a_i y[k] + b_i u[k]``.
    """
    out: list[float] = []
    for g in zoh_tf(params, T):
        num = [float(c) for c in g.num[0][0]]
        den = [float(c) for c in g.den[0][0]]
        # python-control returns monic-or-not first-order polynomials; normalise to z - a.
        while len(num) > 1 and num[0] == 0.0:
            num = num[1:]
        if len(den) != 2 or len(num) != 1:
            raise ValueError(f"unexpected ZOH transfer-function shape num={num} den={den}")
        out += [-den[1] / den[0], num[0] / den[0]]
    return out[0], out[1], out[2], out[3]


def zoh_closed_form(params: MotorParams, T: float) -> tuple[float, float, float, float]:
    """The study's eq. (4g) as ``(a1, b1, a2, b2)``, with ``1 - e^{-alpha T}`` computed by expm1.

    For ``B_m == 0`` the mechanical limit ``b2 = T / J_m`` (pure integrator) is returned.
    """
    _check_T(T)
    al1 = params.R_a / params.L_a
    a1, b1 = math.exp(-al1 * T), -math.expm1(-al1 * T) / params.R_a
    if params.B_m == 0.0:
        return a1, b1, 1.0, T / params.J_m
    al2 = params.B_m / params.J_m
    return a1, b1, math.exp(-al2 * T), -math.expm1(-al2 * T) / params.B_m
