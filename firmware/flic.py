"""FLIC: fuzzy logic controller plus integral (study section 4), one source, two arithmetics.

Per joint, one call = one period ``dt`` (1 ms)::

    e   = q_d - q_m                                              (angle error, Q24)
    d_k = a d_{k-1} + b (e_k - e_{k-1})                          (filtered de/dt, Q20 rad/s, as the PID)
    x   = sat(fK_p e,  -1, +1)                                   (normalised error, Q24)
    y   = sat(fK_d d, -10, +10)                                  (scaled error rate, Q20 rad/s)
    u   = FLC(x, y) + I_{k-1} [+ v_ff]                           (saturating sums, Q20 V)
    v   = sat(u, -24 V, +24 V)
    I_k = sat(I_{k-1} + fK_i dt e_k, -24 V, +24 V)  unless the output is saturated and e drives it further

The law is the study's ``u = FLC(fK_p e, fK_d de) + fK_i integral(e)`` plus, while the option
``feedforward`` is on (default), the same computed-torque feed-forward voltage ``v_ff`` as the PID (the
ISR's ``REF_FF``, eq. 6, 7: the study's block diagram feeds one dynamic-model block into all three
controllers). Off, the fuzzy law and the integral alone hold the arm: gravity and back-EMF voltage are then
built up by the integral. The switch is a 0/1 entry of each joint's gain block (as the PID's). Derivative
filter, conditional-integration anti-windup (on the sum including ``v_ff``) and bumpless reset are those of
:mod:`firmware.pid` (same coefficients :func:`firmware.pid.filter_coefficients`, same state flag).
Inputs beyond the universes are clamped to them (the edge sets NL/PL are then fully active anyway).

Fuzzy inference ``FLC(x, y)``
-----------------------------
- Five Gaussian sets NL NS ZZ PS PL per variable, centres evenly spread: ``e`` universe [-1, 1] (centres
  -1, -0.5, 0, 0.5, 1, width ``sigma = 0.3``), ``de`` universe [-10, 10] rad/s (centres -10 .. 10 by 5,
  ``sigma = 3``), output universe [-24, 24] V (centres -24 .. 24 by 12, ``sigma = 3`` V).
  Width choice: the "crossing at 0.5" width (0.425 x spacing) gives a surface that DEcreases by up to 0.067 V
  in places (min/max inference is not monotone by itself); 0.6 x spacing for the inputs and 0.25 x spacing
  for the output give a strictly increasing surface (slope >= 0.45 V per unit of x, measured on a 2001^2
  grid) that the tests check.
- The study's 5x5 rule table (rows de, columns e), Mamdani: firing strength ``min(mu_de, mu_e)``, each output
  set clipped at the max of its rules' strengths, aggregation by max.
- Centroid over :data:`N_U` = 97 points ``u_n = (n - 48) * 0.5 V`` (0.5 V steps, exact in float32). The sum is
  formed in mirrored pairs, ``num = sum_n u_p (mu_p - mu_n)`` with ``p = 96 - n`` and
  ``den = sum_n (mu_p + mu_n) + mu_48``, so that the float32 result is EXACTLY odd,
  ``FLC(-x, -y) = -FLC(x, y)`` and ``FLC(0, 0) = 0`` (the rule table is antisymmetric and every membership
  value of a mirrored input is bit-identical). The output never reaches +-24 V: the centroid of the
  clipped PL set is at most 21.3 V; the integral supplies the rest.

On a board with another bridge supply ``V_s`` (the factory's ``v_limit``) the output universe is scaled to
it: the surface's value times ``V_s / 24`` (one Q24 multiply in IQ, one float32 multiply in float32; not
applied at 24 V, so the study's bits are unchanged), and the output and the integrator are limited to
``+-V_s``: the same fuzzy law, normalised to the drive's full scale.

float32 arithmetic: :func:`flc_f32` runs this inference each call, ``exp`` by :func:`firmware.f32math.expf`;
the output-set samples are constants (:data:`OUT_MF`, computed with the same ``expf``), as in the C.

Fixed point: the chip does not run 10 ``exp`` and ~1000 min/max per joint in IQ; it interpolates a
precomputed surface. :func:`surface_table` samples :func:`flc_f32` on a 65 x 65 grid (x nodes -1 + i/32,
y nodes -10 + j * 0.3125; 16.9 kB of int32 flash on the F28335) and stores IQ values (Q20 V, ``_IQ``
truncation, so the table is exactly odd too). :func:`surface_iq` interpolates it bilinearly in integer
arithmetic (cell index and Q20 fraction from the inputs, the y position by the exact ratio 16/5 so that
every node, and the origin, is hit exactly; products floored like ``_IQmpy``): floor is
monotone, so the interpolated surface is non-decreasing in x and y wherever the table is. The worst-case
difference to :func:`flc_f32` is :data:`SURFACE_BOUND_V` (measured on a dense grid, asserted by the tests;
the surface has kinks from min/max, so the error falls only linearly with the node spacing: 0.29 V at 33 x 33,
0.15 V at 65 x 65). Interpolation is not exactly odd: ``|FLC(-x,-y) + FLC(x,y)| <= ODD_BOUND_LSB`` LSB.

Formats (see :mod:`firmware.qformats`): ``x`` Q24 (``e Q24 * fK_p Q16 >> 16``), ``y`` Q20 rad/s
(``d Q20 * fK_d Q16 >> 16``), FLC output and integrator Q20 V, ``fK_i dt`` Q24.

State per joint (``cs[j * NPJ + ...]``): ``X_I`` (V, Q20), ``X_EPREV`` (rad, Q24), ``X_D`` (rad/s, Q20),
``X_PRIMED`` (0/1). Gains per joint (``gains[j * NGJ + ...]``): ``G_FKP`` (1/rad, Q16), ``G_FKD`` (1, Q16),
``G_FKIDT`` (V/rad per tick, Q24), ``G_FA`` (Q24), ``G_FB`` (1/s, Q16), ``G_FF`` (feed-forward flag 0/1, Q0).
Options: ``SPEC.options``.
All of it is declared once, in :data:`SPEC` (:mod:`firmware.spec`).
"""

from __future__ import annotations

import functools

import numpy as np

from firmware import iqmath
from firmware import qformats as Q
from firmware.arith import Arith
from firmware.ctrlparts import (
    FC_HZ,
    FEEDFORWARD,
    FEEDFORWARD_ENCODED,
    FILTER_ENCODED,
    FILTER_STATE,
    make_clamped_integrator,
    make_error_filter,
    make_feedforward,
    pid_like_tf,
)
from firmware.f32math import expf
from firmware.isr import RQ_FF, RQ_Q
from firmware.kernel import closure_kernel, kernel
from firmware.spec import ControllerSpec, Encoded, Gain, StateVar

GAINS = (
    Gain("fkp", "1/rad", (10.0, 10.0), 0.0, 200.0, "error scaling into the normalised universe [-1, 1]"),
    Gain("fkd", "1", (1.0, 1.0), 0.0, 20.0, "error-rate scaling into the de universe [-10, 10] rad/s"),
    Gain("fki", "V/(rad s)", (300.0, 300.0), 0.0, 20000.0, "integral gain"),
)
# The surface's slopes at the origin are ~20 V per unit of x and ~2 V per rad/s of y, so fkp, fkd act like
# PID gains kp = 20 fkp, kd = 2 fkd: past fkp ~ 160-290 (depending on fkd) the linearised loop is unstable (a
# limit cycle about zero error, tuning/screening.py); the bounds keep the search where the screen passes most.
STATE = (StateVar("I", Q.Q_VOLT, "integrator [V]"), *FILTER_STATE)
ENCODED = (
    Encoded("fkp", "FKP", Q.Q_GAIN, lambda c: c.gains["fkp"], "fK_p [1/rad]"),
    Encoded("fkd", "FKD", Q.Q_GAIN, lambda c: c.gains["fkd"], "fK_d [1]"),
    Encoded("fki_dt", "FKIDT", Q.Q_COEF, lambda c: c.gains["fki"] * c.dt, "fK_i dt [V/rad per tick]"),
    *FILTER_ENCODED,
    FEEDFORWARD_ENCODED,
)
X_I, X_EPREV, X_D, X_PRIMED = range(len(STATE))
G_FKP, G_FKD, G_FKIDT, G_FA, G_FB, G_FF = range(len(ENCODED))
NPJ = len(STATE)
NGJ = len(ENCODED)

Q_X = 24  # normalised error x in [-1, 1]
SH_X = Q.Q_ERR + Q.Q_GAIN - Q_X
SH_Y = Q.Q_RATE + Q.Q_GAIN - Q.Q_RATE

# ---------------------------------------------------------------------------------------- fuzzy sets
E_RANGE = 1.0
DE_RANGE = 10.0
U_RANGE = Q.V_LIMIT
WIDTH_IN = 0.6  # sigma / centre spacing of the input sets
WIDTH_OUT = 0.25  # sigma / centre spacing of the output sets
N_U = 97  # centroid points over [-24, 24] V
HALF_U = (N_U - 1) // 2
U_STEP = 2.0 * U_RANGE / (N_U - 1)
#: The study's rule table, rows de (NL..PL), columns e (NL..PL); 0..4 = NL NS ZZ PS PL.
RULES = np.array([[0, 0, 0, 1, 2],
                  [0, 0, 1, 2, 3],
                  [0, 1, 2, 3, 4],
                  [1, 2, 3, 4, 4],
                  [2, 3, 4, 4, 4]], dtype=np.int64)


def _sets(span: float, width: float) -> tuple[np.ndarray, np.float32]:
    """Five evenly spread centres over ``[-span, span]`` and ``1 / (2 sigma^2)``, float32."""
    centres = np.linspace(-span, span, 5)
    sigma = width * (centres[1] - centres[0])
    return centres.astype(np.float32), np.float32(1.0 / (2.0 * sigma * sigma))


CE, KE = _sets(E_RANGE, WIDTH_IN)
CD, KD = _sets(DE_RANGE, WIDTH_IN)
CU, KU = _sets(U_RANGE, WIDTH_OUT)
U = ((np.arange(N_U) - HALF_U) * U_STEP).astype(np.float32)
F0 = np.float32(0.0)


@kernel
def gauss(x, c, k):
    """Gaussian membership ``exp(-(x - c)^2 k)`` in float32, ``k = 1 / (2 sigma^2)``."""
    d = x - c
    return expf(-(d * d * k))


def _out_mf() -> np.ndarray:
    mf = np.zeros((5, N_U), dtype=np.float32)
    for s in range(5):
        for n in range(N_U):
            mf[s, n] = gauss(U[n], CU[s], KU)
    return mf


#: Output-set membership samples ``OUT_MF[set, n]`` at ``U[n]`` (float32 constants, flash on the chip).
OUT_MF = _out_mf()
for _a in (CE, CD, CU, U, OUT_MF, RULES):
    _a.setflags(write=False)


@kernel
def _memberships(x, c, k):
    return (gauss(x, c[0], k), gauss(x, c[1], k), gauss(x, c[2], k), gauss(x, c[3], k), gauss(x, c[4], k))


@kernel
def _clipped(a, n):
    """Aggregated output membership at point ``n``: ``max_s min(a_s, OUT_MF[s, n])``."""
    m = F0
    for s in range(5):
        t = a[s] if a[s] < OUT_MF[s, n] else OUT_MF[s, n]
        if t > m:
            m = t
    return m


@kernel
def flc_f32(x, y):
    """Mamdani inference + centroid in float32: ``x`` in [-1, 1], ``y`` in [-10, 10] rad/s -> volts.

    Inputs are expected inside their universes (the controller clamps them); finite inputs give a finite
    output (the max activation is >= exp(-0.25^2 / 0.18) > 0.7, so the denominator is never 0).
    """
    me = _memberships(x, CE, KE)
    md = _memberships(y, CD, KD)
    a0 = F0
    a1 = F0
    a2 = F0
    a3 = F0
    a4 = F0
    for i in range(5):
        for j in range(5):
            w = md[i] if md[i] < me[j] else me[j]
            s = RULES[i, j]
            if s == 0:
                if w > a0:
                    a0 = w
            elif s == 1:
                if w > a1:
                    a1 = w
            elif s == 2:
                if w > a2:
                    a2 = w
            elif s == 3:
                if w > a3:
                    a3 = w
            elif w > a4:
                a4 = w
    a = (a0, a1, a2, a3, a4)
    num = F0
    den = F0
    for n in range(HALF_U):
        p = N_U - 1 - n
        mp = _clipped(a, p)
        mn = _clipped(a, n)
        num = num + U[p] * (mp - mn)
        den = den + (mp + mn)
    den = den + _clipped(a, HALF_U)
    return num / den


# ------------------------------------------------------------------------------------ fixed-point table
N_T = 65  # table nodes per axis
CELL_BITS = 5  # x: 2 / 2**5 per cell
Q_F = 20  # cell fraction format
Y_CELL_NUM, Y_CELL_DEN = 16, 5  # 3.2 = (N_T - 1) / (2 DE_RANGE) cells per rad/s, as an exact ratio
ONE_X = np.int64(1 << Q_X)
TEN_Y = np.int64(iqmath.iq(DE_RANGE, Q.Q_RATE))
ONE_F = np.int64(1 << Q_F)
LAST_CELL = np.int64(N_T - 2)

#: Worst case |surface_iq - flc_f32| [V] on the same inputs (measured on a dense grid, see the tests).
SURFACE_BOUND_V = 0.16
#: Bound on |surface_iq(-x, -y) + surface_iq(x, y)| in Q20 LSB: each side is within (-2, 0] LSB of the exact
#: bilinear value (three floored products), plus <= 1 LSB of y position asymmetry; measured max 3.
ODD_BOUND_LSB = 5


def _table_nodes() -> tuple[np.ndarray, np.ndarray]:
    """float32 node coordinates (exact): x_i = -1 + i/32, y_j = -10 + j * 0.3125."""
    i = np.arange(N_T, dtype=np.float64)
    xs = -E_RANGE + i * (2.0 * E_RANGE / (N_T - 1))
    ys = -DE_RANGE + i * (2.0 * DE_RANGE / (N_T - 1))
    return xs.astype(np.float32), ys.astype(np.float32)


@functools.cache
def surface_table() -> np.ndarray:
    """The IQ surface table (int32, Q20 V), ``T[j * N_T + i] = _IQ20(flc_f32(x_i, y_j))`` (rows y)."""
    xs, ys = _table_nodes()
    vals = np.array([[flc_f32(xi, yj) for xi in xs] for yj in ys], dtype=np.float32)
    t = iqmath.iq(vals.astype(np.float64), Q.Q_VOLT).reshape(-1).astype(np.int32)
    t.setflags(write=False)
    return t


@kernel
def surface_iq(table, x, y):
    """Bilinear interpolation of the surface table: ``x`` Q24 in [-1, 1], ``y`` Q20 in [-10, 10] -> Q20 V.

    All intermediates are bounded int64 registers: positions < 2**27, differences < 2**26, products < 2**47.
    """
    px = (x + ONE_X) * 2  # cells * 2**20: (x + 1) * 32 cells, x in Q24 -> exact
    py = (y + TEN_Y) * Y_CELL_NUM // Y_CELL_DEN  # (y + 10) * 3.2 cells, Q20: exact on the nodes, >= 0
    ix = px >> Q_F
    fx = px - (ix << Q_F)
    if ix > LAST_CELL:
        ix = LAST_CELL
        fx = ONE_F
    iy = py >> Q_F
    fy = py - (iy << Q_F)
    if iy > LAST_CELL:
        iy = LAST_CELL
        fy = ONE_F
    r0 = iy * N_T + ix
    r1 = r0 + N_T
    v00 = np.int64(table[r0])
    v01 = np.int64(table[r0 + 1])
    v10 = np.int64(table[r1])
    v11 = np.int64(table[r1 + 1])
    top = v00 + iqmath.iqmpy(v01 - v00, fx, Q_F)
    bot = v10 + iqmath.iqmpy(v11 - v10, fx, Q_F)
    return top + iqmath.iqmpy(bot - top, fy, Q_F)


def _surface_kernel(A: Arith):
    """``surf(x, y)`` of the arithmetic: float32 inference or the interpolated IQ table."""
    if not A.fixed:
        return flc_f32
    table = surface_table()

    def surf(x, y):
        return surface_iq(table, x, y)

    return closure_kernel(surf)


# ------------------------------------------------------------------------------------------ controller
Q_SCALE = 24  # the output universe's scale V_s / 24, Q24


def make_flic_step(A: Arith, v_limit: float = Q.V_LIMIT):
    """FLIC step in arithmetic ``A`` (step signature of :mod:`firmware.isr`), its output universe scaled to
    and its output and integrator limited to +-``v_limit`` (the board's bridge supply, V)."""
    load, store = A.load, A.store
    adds, subs, rsmpy, sat = A.adds, A.subs, A.rsmpy, A.sat
    surf = _surface_kernel(A)
    filt = make_error_filter(A, X_EPREV, X_D, X_PRIMED, G_FA, G_FB)
    integ_load, integ_update = make_clamped_integrator(A, X_I, G_FKIDT, v_limit)
    add_ff = make_feedforward(A, G_FF)
    vmax = A.const(v_limit, Q.Q_VOLT)
    vmin = A.const(-v_limit, Q.Q_VOLT)
    scaled = v_limit != Q.V_LIMIT
    k_scale = A.const(v_limit / Q.V_LIMIT, Q_SCALE)
    xmax = A.const(E_RANGE, Q_X)
    xmin = A.const(-E_RANGE, Q_X)
    ymax = A.const(DE_RANGE, Q.Q_RATE)
    ymin = A.const(-DE_RANGE, Q.Q_RATE)

    def step(cs, gains, ref, qm, out):
        n = qm.shape[0]
        for j in range(n):
            xo = j * NPJ
            g = j * NGJ
            e = subs(load(ref, RQ_Q * n + j), load(qm, j))
            d, primed = filt(cs, xo, gains, g, e)
            integ = integ_load(cs, xo, primed)
            x = sat(rsmpy(e, load(gains, g + G_FKP), SH_X), xmin, xmax)
            y = sat(rsmpy(d, load(gains, g + G_FKD), SH_Y), ymin, ymax)
            fuzzy = surf(x, y)
            if scaled:
                fuzzy = rsmpy(fuzzy, k_scale, Q_SCALE)
            u = add_ff(gains, g, ref, RQ_FF * n + j, adds(fuzzy, integ))
            integ_update(cs, xo, gains, g, integ, e, u)
            store(out, j, sat(u, vmin, vmax))

    return step


@functools.cache
def flc_slopes() -> tuple[float, float]:
    """Slopes (V per unit input) of the float32 fuzzy surface at the origin, by central differences."""
    h, zero = np.float32(1e-3), np.float32(0.0)
    sx = (float(flc_f32(h, zero)) - float(flc_f32(-h, zero))) / (2 * float(h))
    sy = (float(flc_f32(zero, h)) - float(flc_f32(zero, -h))) / (2 * float(h))
    return sx, sy


def _linearise(g, options, joint, dt):
    """Linearised at zero error, ``FLC(fkp e, fkd de) ~ sx fkp e + sy fkd de`` (:func:`flc_slopes`); its
    integral and derivative filter are the PID's, so the linear law is a PID with ``kp = sx fkp,
    kd = sy fkd, ki = fki``."""
    sx, sy = flc_slopes()
    return pid_like_tf(sx * g["fkp"], g["fki"], sy * g["fkd"], options["fc_hz"], dt)


SPEC = ControllerSpec(
    name="flic", summary="fuzzy logic (Mamdani, centroid) plus integral + computed-torque feed-forward",
    gains=GAINS, encoded=ENCODED, state=STATE, options=(FC_HZ, FEEDFORWARD), make_step=make_flic_step,
    linearise=_linearise, c_constants=(("Q_X", Q_X), ("Q_SCALE", Q_SCALE)), own_c_source=True)
#: The encoder of the gain array (:meth:`firmware.spec.ControllerSpec.encode_gains`).
encode_gains = SPEC.encode_gains


# ------------------------------------------------------------------------------------ C table header
def _hexf(x: np.float32) -> str:
    """Exact C99 hex-float literal of a float32, e.g. ``0x1.638e38p+2f``."""
    mant, exp = float(x).hex().split("p")
    return f"{mant.rstrip('0').rstrip('.')}p{exp}f"


def table_header() -> str:
    """Text of ``firmware/c/flic_table.h``: the float32 constants and the IQ surface table, generated."""
    t = surface_table()
    lines = [
        "/* GENERATED by `python -m firmware.generated`: do not edit. float32 constants of the FLIC",
        " * inference (hex literals, bit-exact with firmware/flic.py) and the IQ surface table (Q20 V). */",
        "#ifndef DSPTWIN_FLIC_TABLE_H", "#define DSPTWIN_FLIC_TABLE_H", "", "#include <stdint.h>", "",
        f"#define FLIC_N_U {N_U}", f"#define FLIC_HALF_U {HALF_U}", f"#define FLIC_N_T {N_T}",
        f"#define FLIC_KE {_hexf(KE)}", f"#define FLIC_KD {_hexf(KD)}",
        f"#define FLIC_Y_NUM {Y_CELL_NUM}", f"#define FLIC_Y_DEN {Y_CELL_DEN}",
        f"#define FLIC_TEN_Y {int(TEN_Y)}", "",
    ]
    fl = {"FLIC_CE": CE, "FLIC_CD": CD, "FLIC_U": U}
    for name, arr in fl.items():
        lines.append(f"static const float {name}[{arr.size}] = {{")
        lines += ["    " + ", ".join(_hexf(v) for v in arr[i:i + 6]) + "," for i in range(0, arr.size, 6)]
        lines.append("};")
    lines.append(f"static const float FLIC_OUT_MF[5][{N_U}] = {{")
    for s in range(5):
        lines.append("    {")
        lines += ["        " + ", ".join(_hexf(v) for v in OUT_MF[s, i:i + 5]) + ","
                  for i in range(0, N_U, 5)]
        lines.append("    },")
    lines.append("};")
    lines.append("static const uint8_t FLIC_RULES[5][5] = {")
    lines += ["    {" + ", ".join(str(int(v)) for v in row) + "}," for row in RULES]
    lines.append("};")
    lines.append(f"static const int32_t FLIC_SURF[{N_T * N_T}] = {{")
    lines += ["    " + ", ".join(str(int(v)) for v in t[i:i + 8]) + "," for i in range(0, t.size, 8)]
    lines += ["};", "", "#endif", ""]
    return "\n".join(lines)
