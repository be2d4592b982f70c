"""SMC: sliding-mode control of eqs. (19)-(27) per joint, one source, two arithmetics.

Derivation (checked against the motor model of the study, eq. 2-3, with the armature inductance
neglected as the study's SMC does, ``i_a = (V - K_b theta_m') / R_a``)::

    theta_m'' = mu1 theta_m' + mu2 V - tau_L / (n J_m)
    mu1 = -(B_m / J_m + K_m K_b / (J_m R_a)),   mu2 = K_m / (J_m R_a)

With ``z1 = e = theta_r - theta_m``, ``z2 = e'`` and ``sigma = S1 z1 + z2``::

    sigma' = S1 z2 + theta_r'' - mu1 theta_m' + tau_L / (n J_m) - mu2 V

so ``sigma' = 0`` for ``u_eq = (1 / mu2) [S1 z2 + theta_r'' - mu1 theta_m' + tau_L / (n J_m)]`` and, with
``u = u_eq + u_c``, ``sigma' = -mu2 u_c``: ``u_c = +k sign(sigma)`` gives
``sigma sigma' = -mu2 k |sigma| < 0`` (reaching condition) for ``k > 0``.

Differences to the printed equations (prm2dof.md section 4), all deliberate:

- ``mu1`` contains ``K_m K_b / (J_m R_a)`` (back-EMF torque), the print has ``K_b / (J_m R_a)``.
- The print's ``f2* = theta_r'' + mu1 theta_m' + ...`` with ``(S1 + A22*) z2`` does not cancel the drift:
  written in its symbols (``A22* = -mu1``, ``b2* = -mu2``) the correct law is
  ``u_eq = -(1/b2*) [(S1 - A22*) z2 + f2*]`` with ``f2* = theta_r'' + A22* theta_r' + tau_L / (n J_m)``,
  which is the expression above (substitute ``theta_m' = theta_r' - z2``).
- With ``e = theta_r - theta_m`` and ``b2* < 0`` the switching term is ``u_c = +k sign(sigma)`` (the print's
  ``-k sign(sigma)`` pushes sigma away from 0 for ``k > 0``); the tested property is "sign of u_c follows
  sigma".

Joint side: the controller works on JOINT angles (``theta = n q``; the motor angle would not fit Q24) and
``tau_L`` is the joint load torque of the nominal inverse dynamics on the desired motion (the ISR's
``REF_TAU``). Dividing sigma by ``n`` does not change its sign, so per joint, with ``z2`` the filtered
backward difference of the joint error (the PID's filter)::

    sigma = S1 e + z2                                                        (rad/s, Q20)
    u_eq  = c_acc q_r'' + c_vel q_r' + c_tau tau_L + (c_acc S1 - c_vel) z2   (V, Q20)
    c_acc = n J_m R_a / K_m,  c_vel = n (K_b + R_a B_m / K_m),  c_tau = R_a / (n K_m)
    u_c   = k sign(sigma)   (phi = 0, the default: eq. 26 as printed, sign corrected)
          = k sat(sigma / phi, -1, 1)   (option: boundary layer of width phi > 0)
    v     = sat(u_eq + u_c, -24 V, +24 V)

``c_acc q_r'' + c_vel q_r' + c_tau tau_L`` is the computed-torque feed-forward without the inductance terms.
By default the switching term is the study's discontinuous ``sign`` law: off the surface ``u_c`` is exactly
``+-k`` and it jumps by ``2 k`` whenever sigma changes sign, so the sampled loop chatters (as the real arm's
SMC did). The boundary layer (option ``phi``, e.g. 0.5 rad/s, ``k / phi = 8 V s/rad`` at the default ``k``)
makes ``u_c`` continuous: inside ``|sigma| < phi`` it is a linear feedback of gain ``k / phi``, so the control
changes by at most ``k / phi`` times the change of sigma between periods (the chattering bound the tests
check). ``sign(0) = 0``.

The constants ``c_*`` come from the motors and gears of the firmware's task (its drive block,
:func:`firmware.rnea.drive_coefficients`: the study's nominal model :data:`firmware.model.MODEL` on the
study's task; ``c_tau`` divides by the gear's efficiency, 1 there), computed on the host by
:func:`encode_gains` together with ``c_acc S1 - c_vel`` and ``1 / phi`` (the chip does no division). On
another board the output limit is its bridge supply (the factory's ``v_limit``) and the load torque and
rates come from its task's model (:func:`firmware.tasks.with_model`); a torque-driven joint has no motor for
the law and is refused.

Formats: ``S1`` Q16 (1/s), ``k`` Q20 (V), ``1/phi`` Q16 (s/rad, 0 = sign law), ``c_*`` and
``c_acc S1 - c_vel`` Q24, filter ``a`` Q24, ``b`` Q16 (1/s); sigma, z2 Q20 rad/s; the normalised switching
function Q20; voltages Q20; ``tau_L`` Q20 N m. Products: ``e Q24 * S1 Q16 >> 20``, ``sigma Q20 * (1/phi) Q16
>> 16``, ``k Q20 * r Q20 >> 20``, ``c Q24 * (Q20 signal) >> 24``; every sum saturates.

State per joint (``cs[j * NPJ + ...]``): ``X_EPREV`` (rad, Q24), ``X_D`` (z2, Q20), ``X_PRIMED`` (0/1),
``X_SIG`` (last sigma, Q20), ``X_UC`` (last u_c, Q20 V). Reset state: all zeros (bumpless: the first call
after a reset takes ``e_{k-1} = e_k``). Options: ``SPEC.options`` (no feed-forward
switch: ``u_eq`` is the SMC's own model term, not an add-on).
"""

from __future__ import annotations

import numpy as np

from firmware import qformats as Q
from firmware.arith import Arith
from firmware.ctrlparts import FC_HZ, FILTER_ENCODED, FILTER_STATE, make_error_filter, pid_like_tf
from firmware.isr import RQ_Q, RQ_QD, RQ_QDD, RQ_TAU
from firmware.rnea import N_DRIVE, STUDY_DRIVES, drive_coefficients
from firmware.spec import ControllerSpec, Encoded, Gain, Option, StateVar

DEFAULT_PHI = 0.0  # rad/s: the sign law of eq. 26
PHI_MIN = 1e-3
PHI_MAX = 100.0
#: Boundary-layer width on sigma [rad/s]; 0 selects the sign law.
PHI = Option("phi", DEFAULT_PHI, "boundary-layer width on sigma [rad/s], 0 = sign(sigma) (eq. 26)",
             f"0 or [{PHI_MIN}, {PHI_MAX}]", lambda x: x == 0.0 or PHI_MIN <= x <= PHI_MAX)

Q_R = 20  # normalised switching function sat(sigma / phi) in [-1, 1]


def model_coefficients(drives: np.ndarray = STUDY_DRIVES) -> np.ndarray:
    """``[[c_acc, c_vel, c_tau]] per joint`` (float64, from a float32 drive block; see the docstring)."""
    return np.array([drive_coefficients(drives, j) for j in range(len(drives) // N_DRIVE)])


def _coef(c, i: int) -> float:
    try:
        return drive_coefficients(c.drives, c.joint)[i]
    except ValueError as exc:
        raise ValueError(f"controller 'smc': {exc}; the law needs a motor on every joint") from None


GAINS = (
    Gain("s", "1/s", (20.0, 20.0), 0.0, 500.0, "sliding-surface slope S1 (sigma = S1 e + de/dt)"),
    Gain("k", "V", (4.0, 4.0), 0.0, 24.0, "switching gain"),
)
STATE = (
    *FILTER_STATE,  # D is z2
    StateVar("SIG", Q.Q_RATE, "last sigma [rad/s]"),
    StateVar("UC", Q.Q_VOLT, "last switching term u_c [V]"),
)
ENCODED = (
    Encoded("s", "S1", Q.Q_GAIN, lambda c: c.gains["s"], "S1 [1/s]"),
    Encoded("k", "K", Q.Q_VOLT, lambda c: c.gains["k"], "k [V]"),
    Encoded("inv_phi", "INVPHI", Q.Q_GAIN,
            lambda c: 0.0 if c.options["phi"] == 0.0 else 1.0 / c.options["phi"],
            "1/phi [s/rad], 0 = sign(sigma) (the default option phi = 0)"),
    Encoded("k_z2", "KZ", Q.Q_COEF, lambda c: _coef(c, 0) * c.gains["s"] - _coef(c, 1),
            "c_acc S1 - c_vel [V s/rad]"),
    Encoded("c_acc", "CACC", Q.Q_COEF, lambda c: _coef(c, 0), "c_acc = n J_m R_a / K_m [V s^2/rad]"),
    Encoded("c_vel", "CVEL", Q.Q_COEF, lambda c: _coef(c, 1), "c_vel = n (K_b + R_a B_m / K_m) [V s/rad]"),
    Encoded("c_tau", "CTAU", Q.Q_COEF, lambda c: _coef(c, 2), "c_tau = R_a / (n K_m) [V/(N m)]"),
    *FILTER_ENCODED,
)
X_EPREV, X_D, X_PRIMED, X_SIG, X_UC = range(len(STATE))
G_S1, G_K, G_INVPHI, G_KZ, G_CACC, G_CVEL, G_CTAU, G_FA, G_FB = range(len(ENCODED))
NPJ = len(STATE)
NGJ = len(ENCODED)

SH_S = Q.Q_ERR + Q.Q_GAIN - Q.Q_RATE  # e * S1 -> rad/s
SH_PHI = Q.Q_RATE + Q.Q_GAIN - Q_R  # sigma * (1/phi) -> 1
SH_K = Q.Q_VOLT + Q_R - Q.Q_VOLT  # k * r -> V
SH_C = Q.Q_COEF + Q.Q_RATE - Q.Q_VOLT  # c (Q24) * rate/accel (Q20) -> V
SH_T = Q.Q_COEF + Q.Q_TORQUE - Q.Q_VOLT  # c_tau (Q24) * tau (Q20) -> V


def make_smc_step(A: Arith, v_limit: float = Q.V_LIMIT):
    """SMC step in arithmetic ``A`` (step signature of :mod:`firmware.isr`), its output limited to
    +-``v_limit`` (the board's bridge supply, V)."""
    load, store = A.load, A.store
    adds, subs, rsmpy, sat, neg = A.adds, A.subs, A.rsmpy, A.sat, A.neg
    vmax = A.const(v_limit, Q.Q_VOLT)
    vmin = A.const(-v_limit, Q.Q_VOLT)
    rmax = A.const(1.0, Q_R)
    rmin = A.const(-1.0, Q_R)
    zero = A.const(0.0, 0)
    filt = make_error_filter(A, X_EPREV, X_D, X_PRIMED, G_FA, G_FB)

    def step(cs, gains, ref, qm, out):
        n = qm.shape[0]
        for j in range(n):
            xo = j * NPJ
            g = j * NGJ
            e = subs(load(ref, RQ_Q * n + j), load(qm, j))
            z2, _ = filt(cs, xo, gains, g, e)
            sigma = adds(rsmpy(e, load(gains, g + G_S1), SH_S), z2)
            k = load(gains, g + G_K)
            inv_phi = load(gains, g + G_INVPHI)
            if inv_phi == zero:
                if sigma > zero:
                    uc = k
                elif sigma < zero:
                    uc = neg(k)
                else:
                    uc = zero
            else:
                uc = rsmpy(k, sat(rsmpy(sigma, inv_phi, SH_PHI), rmin, rmax), SH_K)
            ueq = adds(rsmpy(load(gains, g + G_CACC), load(ref, RQ_QDD * n + j), SH_C),
                       rsmpy(load(gains, g + G_CVEL), load(ref, RQ_QD * n + j), SH_C))
            ueq = adds(ueq, rsmpy(load(gains, g + G_CTAU), load(ref, RQ_TAU * n + j), SH_T))
            ueq = adds(ueq, rsmpy(load(gains, g + G_KZ), z2, SH_C))
            store(cs, xo + X_SIG, sigma)
            store(cs, xo + X_UC, uc)
            store(out, j, sat(adds(ueq, uc), vmin, vmax))

    return step


def _linearise(g, options, joint, dt):
    """Inside its boundary layer ``u_c = (k / phi) sigma`` is linear: the error feedback is then
    ``(k/phi) S1 e + ((c_acc S1 - c_vel) + k/phi) z2`` with ``z2`` the filtered derivative, a PD law. With
    ``phi = 0`` (the sign law, the default) the law has no linearisation: None (not screened)."""
    phi = options["phi"]
    if phi == 0.0:
        return None
    s1, k = g["s"], g["k"]
    c_acc, c_vel, _ = model_coefficients()[joint]
    return pid_like_tf(k / phi * s1, 0.0, c_acc * s1 - c_vel + k / phi, options["fc_hz"], dt)


SPEC = ControllerSpec(
    name="smc", summary="sliding-mode control of eqs. (19)-(27), signs derived from the motor model",
    gains=GAINS, encoded=ENCODED, state=STATE, options=(FC_HZ, PHI), make_step=make_smc_step,
    linearise=_linearise, c_constants=(("Q_R", Q_R),),
    uses_model=lambda options: True)  # its equivalent control reads the load torque and the reference rates
#: The encoder of the gain array (:meth:`firmware.spec.ControllerSpec.encode_gains`).
encode_gains = SPEC.encode_gains
