"""The direct closed loop: firmware ISR and plant step called in one process, single run or batched.

Order of one control period ``k`` (the same order the CAN transport keeps, so both give identical bits)::

    counts(k)  = encoder counts the plant produced at the end of period k-1 (0 at power-up)
    pwm(k)     = firmware ISR(counts(k))            compare value + direction per motor, driver state
    plant step over period k with duty = cmp / TBPRD  -> counts(k+1)

The tracking error of period ``k`` is, as in the study, the desired joint angle the ISR used in period ``k``
against the joint angle the firmware measured from its encoders in that period (the real robot had no other
sensor). The true link angle at the sampling instant (the plant state that produced ``counts(k)``) is
recorded too. A link-side encoder (joint 1 by default, :mod:`hardware`) sees the link itself, so the gear's
backlash and compliance are inside that joint's loop and its measured error differs from the true one only
by quantisation (0.025 deg per count); a motor-side encoder (joint 2) cannot see them, and there the true
error can exceed the measured one. The reports give metrics of both.

The per-tick body is one kernel (:func:`_make_tick`) shared by the recording run and by the batched cost run,
so a batched run over many gain sets gives, for each row, exactly the bits of the single run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache, lru_cache
from typing import Any

import numba
import numpy as np

from firmware import peripherals
from firmware.isr import isr_layout
from firmware.kernel import closure_kernel, kernel
from firmware.layout import Layout
from firmware.registry import Firmware
from firmware.spec import DT_S
from hardware.board import Board
from plant import chain
from plant import rigidbody as rb
from plant.armfile import ArmModel
from plant.robot import (
    S_ILIM1,
    S_ILIM2,
    S_IPK1,
    S_IPK2,
    PlantParams,
    initial_state,
    pack,
    plant_step,
)

#: Cost given to a run stopped early (diverged or saturated for too long), plus the fraction not run.
PENALTY_COST = 1.0e3


def record_layout(n: int) -> Layout:
    """The per-tick record the loop kernels write for ``n`` joints: the ISR's debug outputs
    (:func:`firmware.isr.isr_layout`), the true link angles and the encoder counts the ISR read (float64)."""
    joints = range(1, n + 1)
    names = ("q_des", "q_true", "q_meas", "v")
    return Layout("loop record", tuple(f"{name}{j}" for name in names for j in joints)
                  + ("fault_flags",) + tuple(f"count{j}" for j in joints))


RECORD = record_layout(2)
"""The record of the study's 2-joint arm."""
N_RECORD = len(RECORD)
# Offsets of the record's rows of n values: quantity ``R_X`` of joint j is at ``R_X * n + j``; the fault flags
# at ``4 n``, the counts from ``4 n + 1``.
R_QDES, R_QTRUE, R_QMEAS, R_V = range(4)

#: Tuning costs the loop kernels can accumulate: the study's eq. 28a, 28b and their equal-weight sum
#: (degrees, of the measured joint angles), and ``rmse_xyz``, the sum of the tip's RMSE along x, y and z
#: (metres, of the true link angles: the 3-DOF PID peer study's fitness; needs an arm file's kinematics), and
#: ``mse_xyz``, the mean over the periods of the squared tip distance ``ex^2 + ey^2 + ez^2`` (m^2: the
#: computed-torque peer study's fitness J, its Table III).
COST_KINDS = {"mrse": 0, "mae": 1, "mrse+mae": 2, "rmse_xyz": 3, "mse_xyz": 4}
COST_XYZ = COST_KINDS["rmse_xyz"]
COST_MSE_XYZ = COST_KINDS["mse_xyz"]
#: Costs on the contour error e_c of the position-domain peer study (reference/peer-3r-position-domain.md
#: sections 3.5 and 5): the true tip's signed normal distance to the line, or its radius error on the circle
#: (the task's contour, :func:`firmware.contour.contour_geometry`), sampled every
#: :data:`CONTOUR_SAMPLE_TICKS` periods (100 Hz, the paper's master sampling rate; the firmware runs at
#: 1 kHz), rectangle rule: ``ise = sum e_c^2 dt_s`` (m^2 s), ``iae = sum |e_c| dt_s`` (m s), ``msmae =
#: mean |e_c| + std |e_c| + max |e_c|`` (m, the standard deviation with the N - 1 normaliser).
COST_KINDS.update({"ise": 5, "iae": 6, "msmae": 7})
COST_ISE, COST_IAE, COST_MSMAE = COST_KINDS["ise"], COST_KINDS["iae"], COST_KINDS["msmae"]
CONTOUR_COSTS = (COST_ISE, COST_IAE, COST_MSMAE)
#: Periods between two contour-error samples: 10 ms at the 1 ms control period.
CONTOUR_SAMPLE_TICKS = 10
#: The costs on the tip (they need an arm file's kinematics).
TIP_COSTS = (COST_XYZ, COST_MSE_XYZ, *CONTOUR_COSTS)
#: The unit of each cost.
COST_UNITS = {"mrse": "deg", "mae": "deg", "mrse+mae": "deg", "rmse_xyz": "m", "mse_xyz": "m^2",
              "ise": "m^2 s", "iae": "m s", "msmae": "m"}

#: Early-stop reasons reported per run.
STOP_NONE, STOP_DIVERGED, STOP_SATURATED = 0, 1, 2
STOP_NAMES = {STOP_NONE: "completed", STOP_DIVERGED: "diverged", STOP_SATURATED: "saturated"}


@dataclass(frozen=True)
class EarlyStop:
    """When a run is hopeless and should stop with a penalty cost instead of burning time.

    Attributes
    ----------
    max_error_rad : float
        Stop when the measured tracking error of either joint exceeds this (rad), on top of the task's
        largest reference step (:attr:`firmware.tasks.Task.step_rad`: a set-point task's jumps).
    max_saturated_s : float
        Stop when either motor voltage has been at the supply limit continuously for this long (s).
    v_limit : float
        The voltage magnitude counted as saturated (V).
    """

    max_error_rad: float = 0.5
    max_saturated_s: float = 2.0
    v_limit: float = 24.0

    def __post_init__(self) -> None:
        for name in ("max_error_rad", "max_saturated_s", "v_limit"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"EarlyStop.{name} = {value!r}: must be finite and > 0")


AFTER_LATCH_S = 1.0
"""Window of :meth:`Trace.after_latch_travel` (s): the first second after a latch, as the fault audit
measured the fall of a coasting arm (172 deg of link 1)."""


@dataclass
class Trace:
    """Everything one direct run records, one row per control period.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Sampling instants (s).
    q_des, q_true, q_meas : ndarray, shape (N, n_joints)
        Desired, true (plant) and measured (eQEP, as the firmware sees it) joint angles (rad).
    volts : ndarray, shape (N, n_joints)
        Voltages commanded by the firmware (V; N m for a torque-driven joint).
    fault : ndarray, shape (N,)
        Firmware fault flags per period.
    counts : ndarray, shape (N, n_joints)
        Encoder counts the ISR read in each period (int64, before the 32-bit eQEP wrap); None if not recorded.
    stop_reason : str
        ``completed``, ``diverged`` or ``saturated``.
    """

    t: np.ndarray
    q_des: np.ndarray
    q_true: np.ndarray
    q_meas: np.ndarray
    volts: np.ndarray
    fault: np.ndarray
    counts: np.ndarray | None = None
    stop_reason: str = "completed"
    meta: dict = field(default_factory=dict)

    @classmethod
    def from_dbg(cls, dbg: np.ndarray, q_true: np.ndarray | None = None, dt: float = 1e-3) -> Trace:
        """The trace of recorded ISR debug outputs (rows of the ISR's ``dbg`` layout,
        :func:`firmware.isr.isr_layout`), e.g. a CAN node's; ``q_true`` (rad, shape (N, n_joints)) when the
        true arm was recorded too, else NaN."""
        d = np.asarray(dbg, np.float64)
        n_joints = (d.shape[1] - 2) // 3
        lay = isr_layout(n_joints).dbg
        n = d.shape[0]
        true = np.full((n, n_joints), np.nan) if q_true is None else np.asarray(q_true, np.float64).copy()
        rows = [lay.columns(d, *(f"{name}{j}" for j in range(1, n_joints + 1)))
                for name in ("q_des", "q_meas", "v")]
        return cls(t=np.arange(n) * dt, q_des=rows[0], q_true=true, q_meas=rows[1], volts=rows[2],
                   fault=d[:, lay.index("fault_flags")].astype(np.int64))

    @property
    def error(self) -> np.ndarray:
        """Tracking error as the firmware measures it, q_des - q_meas (rad), shape (N, 2)."""
        return self.q_des - self.q_meas

    @property
    def true_error(self) -> np.ndarray:
        """Tracking error of the true link angles, q_des - q_true (rad), shape (N, 2)."""
        return self.q_des - self.q_true

    def after_latch_travel(self, seconds: float = AFTER_LATCH_S) -> np.ndarray | None:
        """How far each link moved after the first latched fault: ``max |q_true(t) - q_true(t_latch)|``
        over ``t_latch <= t <= t_latch + seconds`` (rad, shape (2,)), or None when no fault latched.

        ``t_latch`` is the first period whose fault flags are set. The window ends early with the trace;
        absolute excursion rather than path length, since what matters is where the arm went.
        """
        if not (math.isfinite(seconds) and seconds > 0):
            raise ValueError(f"seconds = {seconds!r}: must be a finite number > 0 s")
        latched = np.flatnonzero(self.fault != 0)
        if latched.size == 0:
            return None
        k = int(latched[0])
        dt = float(self.t[1] - self.t[0]) if len(self.t) > 1 else 1e-3
        window = self.q_true[k: k + int(round(seconds / dt)) + 1]
        return np.max(np.abs(window - self.q_true[k]), axis=0)


@kernel
def _robot_step(pstate, pcoef, pwork, pdir, pwm, inv_tbprd, counts):
    """The 2-DOF plant step (:mod:`plant.robot`) on the ISR's ``pwm_out`` (the driver-state lines last)."""
    plant_step(pstate, pcoef, pwm[0] * inv_tbprd, pwm[1], pwm[2] * inv_tbprd, pwm[3], pwm[4], counts)


@kernel
def _chain_step(pstate, pcoef, pwork, pdir, pwm, inv_tbprd, counts):
    """The N-joint plant step (:mod:`plant.chain`): duties in ``pwork[:n]``, its work array after them."""
    n = counts.shape[0]
    for j in range(n):
        pwork[j] = pwm[2 * j] * inv_tbprd
        pdir[j] = pwm[2 * j + 1]
    chain.chain_step(pstate, pcoef, pwork[:n], pdir, pwm[2 * n], counts, pwork[n:])


@cache
def _make_tick(isr, step, n):
    """Build the kernel of one control period for one firmware ISR, one plant step and ``n`` joints."""
    o_fault, o_counts = 4 * n, 4 * n + 1
    o_qm, o_v, o_dbg_fault = n, 2 * n, 3 * n

    def tick(sys_state, ctrl_state, gains, pstate, pcoef, pwork, pdir, counts, pwm, dbg, inv_tbprd, rec):
        # Sample the true state first: it is the state that produced counts(k). Both plants keep the link
        # angles first; the eQEP counters are 32-bit and wrap (the ISR takes the low 32 bits).
        for j in range(n):
            rec[R_QTRUE * n + j] = pstate[j]
            rec[o_counts + j] = counts[j]
        isr(sys_state, ctrl_state, gains, counts, True, pwm, dbg)
        step(pstate, pcoef, pwork, pdir, pwm, inv_tbprd, counts)
        for j in range(n):
            rec[R_QDES * n + j] = dbg[j]
            rec[R_QMEAS * n + j] = dbg[o_qm + j]
            rec[R_V * n + j] = dbg[o_v + j]
        rec[o_fault] = dbg[o_dbg_fault]

    return closure_kernel(tick)


@cache
def _make_run(isr, step, n):
    """Build the single-run kernel (records every period) and the batched cost kernel for ``n`` joints."""
    tick = _make_tick(isr, step, n)
    n_rec = len(record_layout(n))
    n_pwm, n_dbg = len(isr_layout(n).pwm), len(isr_layout(n).dbg)

    def run_one(sys_state, ctrl_state, gains, pstate, pcoef, pwork, n_ticks, inv_tbprd, record, limits,
                v_lim, fk_chain, contour, cost_out):
        """Run up to n_ticks periods; returns (ticks run, stop reason).

        cost_out[0] = the cost named by ``limits[2]`` (a :data:`COST_KINDS` value, in its unit); when
        ``cost_out`` has three entries, [1] and [2] receive MRSE and MAE. ``v_lim[j]``: the output magnitude
        counted as saturated on joint j. ``fk_chain``: the packed kinematics (:mod:`plant.rigidbody`) the
        Cartesian cost needs (empty otherwise). ``contour``: the contour geometry the contour costs need
        (:func:`firmware.contour.contour_geometry`; empty otherwise).
        """
        counts = np.zeros(n, np.int64)
        pdir = np.zeros(n, np.int64)
        pwm = np.zeros(n_pwm, np.int64)
        dbg = np.zeros(n_dbg, np.float32)
        rec = np.zeros(n_rec, np.float64)
        sat = np.zeros(n, np.int64)
        max_err, max_sat_ticks, kind = limits[0], limits[1], limits[2]
        on_contour = kind == COST_ISE or kind == COST_IAE or kind == COST_MSMAE
        xyz = kind == COST_XYZ or kind == COST_MSE_XYZ
        n_fk = n if xyz or on_contour else 0
        fk_work = np.zeros(n_fk * rb.NWORK + n_fk * n_fk + 4 * n_fk)
        pos_des = np.zeros((n_fk + 1, 3))
        pos_act = np.zeros((n_fk + 1, 3))
        fk_rot = np.zeros((n_fk + 1, 3, 3))
        q_des = np.zeros(n_fk)
        q_act = np.zeros(n_fk)
        acc_xyz = np.zeros(3)
        n_c = 0  # contour-error samples: count, sums of |e_c| and e_c^2, max, Welford's mean and M2 of |e_c|
        c_abs = 0.0
        c_sq = 0.0
        c_max = 0.0
        c_mean = 0.0
        c_m2 = 0.0
        acc = 0.0
        acc_abs = 0.0
        reason = STOP_NONE
        k = 0
        while k < n_ticks:
            tick(sys_state, ctrl_state, gains, pstate, pcoef, pwork, pdir, counts, pwm, dbg, inv_tbprd, rec)
            if record.shape[0] > 0:
                record[k, :] = rec
            sq = 0.0
            ab = 0.0
            diverged = False
            saturated = False
            for j in range(n):
                e = rec[R_QDES * n + j] - rec[R_QMEAS * n + j]
                sq += e * e
                ab += abs(e)
                if not abs(e) <= max_err:  # also catches NaN
                    diverged = True
                sat[j] = sat[j] + 1 if abs(rec[R_V * n + j]) >= v_lim[j] else 0
                if sat[j] >= max_sat_ticks:
                    saturated = True
            acc += math.sqrt(sq)
            acc_abs += ab
            if xyz:  # the tip on the desired against the true link angles
                for j in range(n):
                    q_des[j] = rec[R_QDES * n + j]
                    q_act[j] = rec[R_QTRUE * n + j]
                rb.k_kinematics(fk_chain, q_des, fk_work, pos_des, fk_rot)
                rb.k_kinematics(fk_chain, q_act, fk_work, pos_act, fk_rot)
                for r in range(3):
                    d = pos_des[n, r] - pos_act[n, r]
                    acc_xyz[r] += d * d
            if on_contour and k % CONTOUR_SAMPLE_TICKS == 0:  # the true tip against the task's contour
                for j in range(n):
                    q_act[j] = rec[R_QTRUE * n + j]
                rb.k_kinematics(fk_chain, q_act, fk_work, pos_act, fk_rot)
                ec = abs(contour_error(contour, pos_act[n, 0], pos_act[n, 1]))
                n_c += 1
                c_abs += ec
                c_sq += ec * ec
                c_max = max(c_max, ec)
                delta = ec - c_mean
                c_mean += delta / n_c
                c_m2 += delta * (ec - c_mean)
            k += 1
            if diverged:
                reason = STOP_DIVERGED
                break
            if saturated:
                reason = STOP_SATURATED
                break
        mrse_deg = acc / k * (180.0 / math.pi)
        mae_deg = acc_abs / k * (180.0 / math.pi)
        if cost_out.shape[0] >= 3:
            cost_out[1] = mrse_deg
            cost_out[2] = mae_deg
        if reason == STOP_NONE:
            if kind == COST_XYZ:
                cost_out[0] = (math.sqrt(acc_xyz[0] / k) + math.sqrt(acc_xyz[1] / k)
                               + math.sqrt(acc_xyz[2] / k))
            elif kind == COST_MSE_XYZ:
                cost_out[0] = (acc_xyz[0] + acc_xyz[1] + acc_xyz[2]) / k
            elif kind == COST_ISE:
                cost_out[0] = c_sq * (CONTOUR_SAMPLE_TICKS * DT_S)
            elif kind == COST_IAE:
                cost_out[0] = c_abs * (CONTOUR_SAMPLE_TICKS * DT_S)
            elif kind == COST_MSMAE:
                std = math.sqrt(c_m2 / (n_c - 1)) if n_c > 1 else 0.0
                cost_out[0] = c_mean + std + c_max
            else:
                cost_out[0] = mrse_deg if kind == 0 else (mae_deg if kind == 1 else mrse_deg + mae_deg)
        else:
            cost_out[0] = PENALTY_COST * (1.0 + (n_ticks - k) / n_ticks)
        return k, reason

    run_one_jit = closure_kernel(run_one)

    def run_batch(sys_states, ctrl_states, gains, pstates, pcoef, pworks, n_ticks, inv_tbprd, limits, v_lim,
                  fk_chain, contour, costs, ticks, reasons):
        empty = np.zeros((0, n_rec), np.float64)
        for p in numba.prange(gains.shape[0]):
            k, reason = run_one_jit(sys_states[p], ctrl_states[p], gains[p], pstates[p], pcoef, pworks[p],
                                    n_ticks, inv_tbprd, empty, limits, v_lim, fk_chain, contour,
                                    costs[p:p + 1])
            ticks[p] = k
            reasons[p] = reason

    return run_one_jit, closure_kernel(run_batch, parallel=True)


@dataclass(frozen=True)
class LoopPlant:
    """One plant as the loop kernels take it: its step, coefficients and power-up state.

    Attributes
    ----------
    step : kernel
        ``step(pstate, coef, pwork, pdir, pwm, inv_tbprd, counts)``: one control period on the ISR's
        ``pwm_out`` (compare values, direction pins, driver state last), writing every encoder's counts.
    coef : ndarray
        The packed plant.
    state0, work0 : ndarray
        The plant's state at power-up (at rest at the board's home pose) and a fresh work array; copy them.
    dt, payload : float
        Control period [s] and tip payload [kg].
    params : PlantParams or ArmModel
        What it was built from.
    """

    step: object
    coef: np.ndarray
    state0: np.ndarray
    work0: np.ndarray
    dt: float
    payload: float
    params: PlantParams | ArmModel

    @property
    def n_joints(self) -> int:
        """Joints of the plant."""
        return self.params.n_joints if isinstance(self.params, ArmModel) else 2

    @property
    def kinematics(self) -> np.ndarray:
        """The arm's packed kinematics (:func:`plant.rigidbody.pack_chain`; empty for the 2-DOF plant)."""
        return _packed_kinematics(self.params) if isinstance(self.params, ArmModel) else np.zeros(0)

    def kinematics_for(self, cost: str) -> np.ndarray:
        """:attr:`kinematics`, checked present when ``cost`` needs them (ValueError otherwise)."""
        if cost_kind(cost) in TIP_COSTS and not isinstance(self.params, ArmModel):
            raise ValueError(f"cost = {cost!r} needs the kinematics of an arm file (--plant FILE); the "
                             "study's 2-DOF plant is tuned on joint errors (mrse, mae, mrse+mae)")
        return self.kinematics

    def summary(self, pstate: np.ndarray) -> dict[str, list[float]]:
        """How often each driver's current limit acted and the peak currents (from a final plant state)."""
        p = self.params
        if isinstance(p, PlantParams):
            return {"limit_a": [m.I_limit for m in p.motors],
                    "periods_at_limit": [int(pstate[S_ILIM1]), int(pstate[S_ILIM2])],
                    "peak_current_a": [float(pstate[S_IPK1]), float(pstate[S_IPK2])]}
        n = p.n_joints
        return {"limit_a": [j.motor.I_limit if j.motor else math.nan for j in p.joints],
                "periods_at_limit": [int(v) for v in pstate[chain.J_ILIM * n:chain.J_ILIM * n + n]],
                "peak_current_a": [float(v) for v in pstate[chain.J_IPK * n:chain.J_IPK * n + n]]}


def loop_plant(plant: PlantParams | ArmModel | None, board: Board | None = None) -> LoopPlant:
    """The plant a firmware built for ``board`` (default the study's) runs on, checked against the board.

    Parameters
    ----------
    plant : PlantParams or ArmModel or None
        The 2-DOF plant (default :meth:`PlantParams.default`) or an N-joint arm (:mod:`plant.chain`, powered
        up at rest at the board's home pose).
    board : Board, optional
        What the firmware is built for (``fw.io.board``).

    Raises
    ------
    ValueError
        When the plant's joints, encoders or control period are not the board's.
    """
    board = board or peripherals.DEFAULT_IO.board
    if plant is None:
        plant = PlantParams.default()
    if isinstance(plant, PlantParams):
        check_board(plant, board)
        return LoopPlant(_robot_step, _packed(plant), initial_state(plant), np.zeros(0), plant.dt,
                         plant.arm.payload, plant)
    where = plant.source or plant.name
    if plant.n_joints != board.n_joints or tuple(j.encoder for j in plant.joints) != board.encoders:
        raise ValueError(f"{where}: the arm's {plant.n_joints} joints and encoders differ from the board "
                         f"{board.name!r} the firmware is built for ({board.n_joints} joints)")
    if plant.dt != DT_S:
        raise ValueError(f"{where}: plant.dt = {plant.dt} s differs from the firmware's control period "
                         f"{DT_S} s")
    cc = _packed_chain(plant)
    work = np.concatenate([np.zeros(plant.n_joints), chain.work_array(cc)])
    return LoopPlant(_chain_step, cc, chain.initial_state(cc, list(board.home)), work, plant.dt,
                     plant.payload, plant)


@lru_cache(maxsize=32)
def _packed_kinematics(arm: ArmModel) -> np.ndarray:
    """``rigidbody.pack_chain(arm)``, computed once per arm."""
    return rb.pack_chain(arm)


@lru_cache(maxsize=32)
def _packed_chain(arm: ArmModel) -> np.ndarray:
    """``chain.pack_plant(arm)``, computed once per arm."""
    return chain.pack_plant(arm)


@lru_cache(maxsize=32)
def _packed(plant_params: PlantParams) -> np.ndarray:
    """``pack(plant_params)``, computed once per plant (python-control's ZOH costs milliseconds)."""
    check_board(plant_params)
    return pack(plant_params)


def check_board(plant_params: PlantParams, board: Board | None = None) -> None:
    """ValueError unless the plant's encoders and control period are the ones the firmware was built for.

    The firmware's eQEP constants come from its board (:mod:`hardware.board`; the study's by default); a
    plant whose encoders sit elsewhere or have other line counts is another board, and running this firmware
    on it would be flashing the wrong image.
    """
    board = (board or peripherals.DEFAULT_IO.board).encoders
    plant = plant_params.encoders.specs
    if tuple(plant) != tuple(board):
        raise ValueError(f"PlantParams.encoders = {list(plant)} differ from the encoders the firmware is "
                         f"built for ({list(board)}, hardware/prm2dof.toml)")
    if plant_params.dt != DT_S:  # the ISR's period: its filters, integrators and trajectory assume it
        raise ValueError(f"PlantParams.dt = {plant_params.dt} s differs from the firmware's control period "
                         f"{DT_S} s (the ISR runs every 1 ms); set [plant] dt = {DT_S} in the arm file")


@kernel
def contour_error(contour, x, y):
    """The contour error e_c [m] of tip ``(x, y)`` (reference section 3.5): the signed normal distance to the
    line through ``(x0, y0)`` along ``(dx, dy)`` (positive to its right: ``(x - y) / sqrt 2`` on the
    study's line), or the distance to the circle's centre minus its radius; ``contour`` is
    ``[shape (0 line, 1 circle), x0, y0, dx, dy, xc, yc, radius]``."""
    if contour[0] == 0.0:
        return ((x - contour[1]) * contour[4] - (y - contour[2]) * contour[3]) / math.hypot(contour[3],
                                                                                              contour[4])
    return math.hypot(x - contour[5], y - contour[6]) - contour[7]


def contour_for(fw: Firmware, cost: str) -> np.ndarray:
    """The contour geometry of ``fw``'s task when ``cost`` is a contour cost (ValueError for a task without
    a contour), else empty."""
    if cost_kind(cost) not in CONTOUR_COSTS:
        return np.zeros(0)
    from firmware.contour import contour_geometry

    return contour_geometry(fw.task)


def cost_kind(cost: str) -> int:
    """The kernel code of a cost name; ValueError naming the allowed ones."""
    if cost not in COST_KINDS:
        raise ValueError(f"cost = {cost!r} is not one of {list(COST_KINDS)}")
    return COST_KINDS[cost]


def _limits(early_stop: EarlyStop, dt: float, cost: str = "mrse", task_step: float = 0.0) -> np.ndarray:
    sat_ticks = round(early_stop.max_saturated_s / dt)
    if sat_ticks < 1:
        raise ValueError(f"EarlyStop.max_saturated_s = {early_stop.max_saturated_s!r} s: must be at least "
                         f"one control period ({dt} s)")
    return np.array([early_stop.max_error_rad + task_step, sat_ticks, cost_kind(cost)])


def _v_lim(early_stop: EarlyStop, fw: Firmware) -> np.ndarray:
    """Per joint, the output magnitude counted as saturated: ``early_stop.v_limit`` scaled to the joint's
    full scale (the 24 V of the study's bridges is the reference)."""
    return np.array([early_stop.v_limit * (v / 24.0) for v in fw.io.v_limit])  # v / 24 is 1.0 on 24 V


def n_ticks_of(seconds: float, dt: float) -> int:
    """Control periods in ``seconds`` of simulated time; ValueError unless in [one period, 3600 s].

    Parameters
    ----------
    seconds : float
        Simulated time (s).
    dt : float
        Control period (s).

    Returns
    -------
    int
        ``round(seconds / dt)``, at least 1.
    """
    if not (math.isfinite(seconds) and 0 < seconds <= 3600 and round(seconds / dt) >= 1):
        raise ValueError(f"seconds = {seconds!r}: must be in [{dt}, 3600] (at least one control period)")
    return int(round(seconds / dt))


def simulate(fw: Firmware, gains: np.ndarray | None = None,
             plant_params: PlantParams | ArmModel | None = None, seconds: float = 28.0,
             early_stop: EarlyStop | None = None) -> Trace:
    """Run the closed loop once, in process, recording every control period.

    Parameters
    ----------
    fw : Firmware
        The firmware build (controller + arithmetic, task and board), from :func:`firmware.make_firmware`
        or :meth:`hil.system.System.firmware`.
    gains : array_like of float, optional
        Tunable gains in SI units (order ``fw.gain_names``); default ``fw.default_gains``.
    plant_params : PlantParams or ArmModel, optional
        The plant: the 2-DOF plant's parameters, or an N-joint arm (run by :mod:`plant.chain`, starting at
        rest at the board's home pose); default :meth:`PlantParams.default` (no payload).
    seconds : float
        Simulated time (s), 28 s is the study's task.
    early_stop : EarlyStop, optional
        Stop criteria; default :class:`EarlyStop` ().

    Returns
    -------
    Trace
        The recorded run (shorter than ``seconds`` when it stopped early).
    """
    plant = loop_plant(plant_params, fw.io.board)
    early_stop = early_stop or EarlyStop()
    dt = plant.dt
    n_ticks = n_ticks_of(seconds, dt)
    gains_si = fw.default_gains if gains is None else np.asarray(gains, dtype=np.float64)
    encoded = fw.encode_gains(gains_si)
    sys_state, ctrl_state = fw.new_state()
    pstate = plant.state0.copy()
    n = fw.n_joints
    lay = record_layout(n)
    record = np.zeros((n_ticks, len(lay)), np.float64)
    cost = np.zeros(3)
    run_one, _ = _make_run(fw.isr, plant.step, n)
    k, reason = run_one(sys_state, ctrl_state, encoded, pstate, plant.coef, plant.work0.copy(), n_ticks,
                        1.0 / fw.tbprd, record, _limits(early_stop, dt, task_step=fw.task.step_rad),
                        _v_lim(early_stop, fw), plant.kinematics, np.zeros(0), cost)
    record = record[:k]

    def rows(name: str) -> np.ndarray:
        return lay.columns(record, *(f"{name}{j}" for j in range(1, n + 1)))

    return Trace(
        t=np.arange(k) * dt, q_des=rows("q_des"), q_true=rows("q_true"), q_meas=rows("q_meas"),
        volts=rows("v"), fault=record[:, lay.index("fault_flags")].astype(np.int64),
        counts=rows("count").astype(np.int64), stop_reason=STOP_NAMES[int(reason)],
        meta={"controller": fw.controller, "arith": fw.arith, "cost_loop": float(cost[0]),
              "mrse_deg_loop": float(cost[1]),
              "mae_deg_loop": float(cost[2]),
              "current_limit": plant.summary(pstate),
              "dt": dt, "payload_kg": plant.payload, "task": fw.task.name, "board": fw.io.board.name},
    )


def current_limit_summary(pstate: np.ndarray, plant_params: PlantParams) -> dict[str, list[float]]:
    """How often each motor's driver current limit acted in a run, and the peak currents (plant state)."""
    return {"limit_a": [m.I_limit for m in plant_params.motors],
            "periods_at_limit": [int(pstate[S_ILIM1]), int(pstate[S_ILIM2])],
            "peak_current_a": [float(pstate[S_IPK1]), float(pstate[S_IPK2])]}


@dataclass
class BatchResult:
    """Outcome of a batched run: one entry per gain set."""

    costs: np.ndarray
    ticks: np.ndarray
    stop_reasons: list[str]


def simulate_batch(fw: Firmware, gains: np.ndarray,
                   plant_params: PlantParams | ArmModel | None = None,
                   seconds: float = 28.0, early_stop: EarlyStop | None = None,
                   cost: str = "mrse") -> BatchResult:
    """Run the closed loop for many gain sets at once (numba ``prange`` over the sets).

    Parameters
    ----------
    fw : Firmware
        The firmware build.
    gains : ndarray, shape (P, n_gains)
        One row of SI gains per run.
    plant_params : PlantParams or ArmModel, optional
        The plant shared by all runs (as :func:`simulate` takes it).
    seconds : float
        Simulated time per run (s).
    early_stop : EarlyStop, optional
        Stop criteria.
    cost : str
        The cost per run, a :data:`COST_KINDS` name (unit: :data:`COST_UNITS`): MRSE (eq. 28a), MAE (eq.
        28b) or their sum, degrees, of the measured joint angles (as the study); the tip costs ``rmse_xyz``
        and ``mse_xyz`` (an arm file's kinematics); the contour costs ``ise``, ``iae``, ``msmae`` (a contour
        task).

    Returns
    -------
    BatchResult
        ``costs`` = the chosen cost per run, or the penalty
        ``PENALTY_COST * (1 + fraction not run)`` for
        runs stopped early.
    """
    plant = loop_plant(plant_params, fw.io.board)
    early_stop = early_stop or EarlyStop()
    gains = np.atleast_2d(np.asarray(gains, dtype=np.float64))
    if gains.shape[1] != len(fw.gain_names):
        raise ValueError(f"gains has {gains.shape[1]} columns: expected {len(fw.gain_names)} "
                         f"({', '.join(fw.gain_names)})")
    n_ticks = n_ticks_of(seconds, plant.dt)
    n = gains.shape[0]
    encoded = np.stack([fw.encode_gains(row) for row in gains])
    states = [fw.new_state() for _ in range(n)]
    sys_states = np.stack([s[0] for s in states])
    ctrl_states = np.stack([s[1] for s in states])
    pstates = np.stack([plant.state0.copy() for _ in range(n)])
    pworks = np.stack([plant.work0.copy() for _ in range(n)])
    costs = np.zeros(n)
    ticks = np.zeros(n, np.int64)
    reasons = np.zeros(n, np.int64)
    _, run_batch = _make_run(fw.isr, plant.step, fw.n_joints)
    run_batch(sys_states, ctrl_states, encoded, pstates, plant.coef, pworks, n_ticks, 1.0 / fw.tbprd,
              _limits(early_stop, plant.dt, cost, fw.task.step_rad), _v_lim(early_stop, fw),
              plant.kinematics_for(cost), contour_for(fw, cost), costs, ticks, reasons)
    return BatchResult(costs=costs, ticks=ticks, stop_reasons=[STOP_NAMES[int(r)] for r in reasons])


def loop_kernels(fw: Firmware, plant_params: PlantParams | ArmModel | None = None) -> tuple[Any, Any]:
    """The compiled ``(single-run, batched)`` loop kernels of ``fw`` on a plant (compiling them if needed:
    what a worker calls once to warm its on-disk cache)."""
    plant = loop_plant(plant_params, fw.io.board)
    return _make_run(fw.isr, plant.step, fw.n_joints)
