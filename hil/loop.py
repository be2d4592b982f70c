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

import numba
import numpy as np

from firmware import peripherals
from firmware.isr import (
    DBG,
    DBG_FAULT,
    DBG_Q_DES1,
    DBG_Q_DES2,
    DBG_Q_MEAS1,
    DBG_Q_MEAS2,
    DBG_V1,
    DBG_V2,
    N_DBG,
    N_PWM,
    PWM_CMP1,
    PWM_CMP2,
    PWM_DIR1,
    PWM_DIR2,
    PWM_DRIVE,
)
from firmware.kernel import closure_kernel
from firmware.layout import Layout
from firmware.registry import Firmware
from firmware.spec import DT_S
from plant.robot import (
    S_ILIM1,
    S_ILIM2,
    S_IPK1,
    S_IPK2,
    S_Q1,
    S_Q2,
    PlantParams,
    initial_state,
    pack,
    plant_step,
)

#: Cost given to a run stopped early (diverged or saturated for too long), plus the fraction not run.
PENALTY_COST = 1.0e3

RECORD = Layout("loop record", ("q_des1", "q_des2", "q_true1", "q_true2", "q_meas1", "q_meas2", "v1", "v2",
                                "fault_flags", "count1", "count2"))
"""The per-tick record the loop kernels write: the ISR's debug outputs (:data:`firmware.isr.DBG`), the true
link angles and the encoder counts the ISR read (float64)."""
N_RECORD = len(RECORD)
(R_QD1, R_QD2, R_Q1, R_Q2, R_QM1, R_QM2, R_V1, R_V2, R_FAULT, R_C1, R_C2) = (
    RECORD.index(f) for f in RECORD.fields)

#: Tuning costs the loop kernels can accumulate (study eq. 28a, 28b and their equal-weight sum), degrees.
COST_KINDS = {"mrse": 0, "mae": 1, "mrse+mae": 2}

#: Early-stop reasons reported per run.
STOP_NONE, STOP_DIVERGED, STOP_SATURATED = 0, 1, 2
STOP_NAMES = {STOP_NONE: "completed", STOP_DIVERGED: "diverged", STOP_SATURATED: "saturated"}


@dataclass(frozen=True)
class EarlyStop:
    """When a run is hopeless and should stop with a penalty cost instead of burning time.

    Attributes
    ----------
    max_error_rad : float
        Stop when the measured tracking error of either joint exceeds this (rad).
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
    q_des, q_true, q_meas : ndarray, shape (N, 2)
        Desired, true (plant) and measured (eQEP, as the firmware sees it) joint angles (rad).
    volts : ndarray, shape (N, 2)
        Voltages commanded by the firmware (V).
    fault : ndarray, shape (N,)
        Firmware fault flags per period.
    counts : ndarray, shape (N, 2)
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
        """The trace of recorded ISR debug outputs (rows of :data:`firmware.isr.DBG`), e.g. a CAN node's;
        ``q_true`` (rad, shape (N, 2)) when the true arm was recorded too, else NaN."""
        d = np.asarray(dbg, np.float64)
        n = d.shape[0]
        col = DBG.columns
        true = np.full((n, 2), np.nan) if q_true is None else np.asarray(q_true, np.float64).copy()
        return cls(t=np.arange(n) * dt, q_des=col(d, "q_des1", "q_des2"), q_true=true,
                   q_meas=col(d, "q_meas1", "q_meas2"), volts=col(d, "v1", "v2"),
                   fault=d[:, DBG.index("fault_flags")].astype(np.int64))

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


@cache
def _make_tick(isr, step):
    """Build the kernel of one control period for one firmware ISR and one plant step."""

    def tick(sys_state, ctrl_state, gains, pstate, pcoef, counts, pwm, dbg, inv_tbprd, rec):
        # Sample the true state first: it is the state that produced counts(k).
        rec[R_Q1] = pstate[S_Q1]
        rec[R_Q2] = pstate[S_Q2]
        rec[R_C1] = counts[0]
        rec[R_C2] = counts[1]
        # eQEP position counters are 32-bit and wrap.
        isr(sys_state, ctrl_state, gains, counts[0] & 0xFFFFFFFF, counts[1] & 0xFFFFFFFF, True, pwm, dbg)
        # The ISR's driver-state lines (the CAN PWM frame's Drive signal): drive, or the latched safe state.
        step(pstate, pcoef, pwm[PWM_CMP1] * inv_tbprd, pwm[PWM_DIR1], pwm[PWM_CMP2] * inv_tbprd,
             pwm[PWM_DIR2], pwm[PWM_DRIVE], counts)
        rec[R_QD1] = dbg[DBG_Q_DES1]
        rec[R_QD2] = dbg[DBG_Q_DES2]
        rec[R_QM1] = dbg[DBG_Q_MEAS1]
        rec[R_QM2] = dbg[DBG_Q_MEAS2]
        rec[R_V1] = dbg[DBG_V1]
        rec[R_V2] = dbg[DBG_V2]
        rec[R_FAULT] = dbg[DBG_FAULT]

    return closure_kernel(tick)


@cache
def _make_run(isr, step):
    """Build the single-run kernel (records every period) and the batched cost kernel."""
    tick = _make_tick(isr, step)

    def run_one(sys_state, ctrl_state, gains, pstate, pcoef, n_ticks, inv_tbprd, record, limits, cost_out):
        """Run up to n_ticks periods; returns (ticks run, stop reason).

        cost_out[0] = the cost named by ``limits[3]`` (a :data:`COST_KINDS` value), degrees; when
        ``cost_out`` has three entries, [1] and [2] receive MRSE and MAE.
        """
        counts = np.zeros(2, np.int64)
        pwm = np.zeros(N_PWM, np.int64)
        dbg = np.zeros(N_DBG, np.float32)
        rec = np.zeros(N_RECORD, np.float64)
        max_err, max_sat_ticks, v_lim, kind = limits[0], limits[1], limits[2], limits[3]
        sat1 = 0
        sat2 = 0
        acc = 0.0
        acc_abs = 0.0
        reason = STOP_NONE
        k = 0
        while k < n_ticks:
            tick(sys_state, ctrl_state, gains, pstate, pcoef, counts, pwm, dbg, inv_tbprd, rec)
            if record.shape[0] > 0:
                record[k, :] = rec
            e1 = rec[R_QD1] - rec[R_QM1]
            e2 = rec[R_QD2] - rec[R_QM2]
            acc += math.sqrt(e1 * e1 + e2 * e2)
            acc_abs += abs(e1) + abs(e2)
            k += 1
            sat1 = sat1 + 1 if abs(rec[R_V1]) >= v_lim else 0
            sat2 = sat2 + 1 if abs(rec[R_V2]) >= v_lim else 0
            if not (abs(e1) <= max_err and abs(e2) <= max_err):  # also catches NaN
                reason = STOP_DIVERGED
                break
            if sat1 >= max_sat_ticks or sat2 >= max_sat_ticks:
                reason = STOP_SATURATED
                break
        mrse_deg = acc / k * (180.0 / math.pi)
        mae_deg = acc_abs / k * (180.0 / math.pi)
        if cost_out.shape[0] >= 3:
            cost_out[1] = mrse_deg
            cost_out[2] = mae_deg
        if reason == STOP_NONE:
            cost_out[0] = mrse_deg if kind == 0 else (mae_deg if kind == 1 else mrse_deg + mae_deg)
        else:
            cost_out[0] = PENALTY_COST * (1.0 + (n_ticks - k) / n_ticks)
        return k, reason

    run_one_jit = closure_kernel(run_one)

    def run_batch(sys_states, ctrl_states, gains, pstates, pcoef, n_ticks, inv_tbprd, limits, costs, ticks,
                  reasons):
        empty = np.zeros((0, N_RECORD), np.float64)
        for p in numba.prange(gains.shape[0]):
            k, reason = run_one_jit(sys_states[p], ctrl_states[p], gains[p], pstates[p], pcoef, n_ticks,
                                    inv_tbprd, empty, limits, costs[p:p + 1])
            ticks[p] = k
            reasons[p] = reason

    return run_one_jit, closure_kernel(run_batch, parallel=True)


@lru_cache(maxsize=32)
def _packed(plant_params: PlantParams) -> np.ndarray:
    """``pack(plant_params)``, computed once per plant (python-control's ZOH costs milliseconds)."""
    check_board(plant_params)
    return pack(plant_params)


def check_board(plant_params: PlantParams) -> None:
    """ValueError unless the plant's encoders and control period are the ones the firmware was built for.

    The firmware's eQEP constants come from the hardware file (:mod:`hardware`); a plant whose encoders sit
    elsewhere or have other line counts is another board, and running this firmware on it would be
    flashing the wrong image.
    """
    board = peripherals.ENCODERS
    plant = plant_params.encoders.specs
    if tuple(plant) != tuple(board):
        raise ValueError(f"PlantParams.encoders = {list(plant)} differ from the encoders the firmware is "
                         f"built for ({list(board)}, hardware/prm2dof.toml)")
    if plant_params.dt != DT_S:  # the ISR's period: its filters, integrators and trajectory assume it
        raise ValueError(f"PlantParams.dt = {plant_params.dt} s differs from the firmware's control period "
                         f"{DT_S} s (the ISR runs every 1 ms); set [plant] dt = {DT_S} in the arm file")


def cost_kind(cost: str) -> int:
    """The kernel code of a cost name; ValueError naming the allowed ones."""
    if cost not in COST_KINDS:
        raise ValueError(f"cost = {cost!r} is not one of {list(COST_KINDS)}")
    return COST_KINDS[cost]


def _limits(early_stop: EarlyStop, dt: float, cost: str = "mrse") -> np.ndarray:
    sat_ticks = round(early_stop.max_saturated_s / dt)
    if sat_ticks < 1:
        raise ValueError(f"EarlyStop.max_saturated_s = {early_stop.max_saturated_s!r} s: must be at least "
                         f"one control period ({dt} s)")
    return np.array([early_stop.max_error_rad, sat_ticks, early_stop.v_limit, cost_kind(cost)])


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


def simulate(fw: Firmware, gains: np.ndarray | None = None, plant_params: PlantParams | None = None,
             seconds: float = 28.0, early_stop: EarlyStop | None = None) -> Trace:
    """Run the closed loop once, in process, recording every control period.

    Parameters
    ----------
    fw : Firmware
        The firmware build (controller + arithmetic), from :func:`firmware.make_firmware`.
    gains : array_like of float, optional
        Tunable gains in SI units (order ``fw.gain_names``); default ``fw.default_gains``.
    plant_params : PlantParams, optional
        The plant; default :meth:`PlantParams.default` (no payload).
    seconds : float
        Simulated time (s), 28 s is the study's task.
    early_stop : EarlyStop, optional
        Stop criteria; default :class:`EarlyStop` ().

    Returns
    -------
    Trace
        The recorded run (shorter than ``seconds`` when it stopped early).
    """
    plant_params = plant_params or PlantParams.default()
    early_stop = early_stop or EarlyStop()
    dt = plant_params.dt
    n_ticks = n_ticks_of(seconds, dt)
    gains_si = fw.default_gains if gains is None else np.asarray(gains, dtype=np.float64)
    encoded = fw.encode_gains(gains_si)
    sys_state, ctrl_state = fw.new_state()
    pstate = initial_state(plant_params)
    pcoef = _packed(plant_params)
    record = np.zeros((n_ticks, N_RECORD), np.float64)
    cost = np.zeros(3)
    run_one, _ = _make_run(fw.isr, plant_step)
    k, reason = run_one(sys_state, ctrl_state, encoded, pstate, pcoef, n_ticks, 1.0 / fw.tbprd, record,
                        _limits(early_stop, dt), cost)
    record = record[:k]
    col = RECORD.columns
    return Trace(
        t=np.arange(k) * dt,
        q_des=col(record, "q_des1", "q_des2"),
        q_true=col(record, "q_true1", "q_true2"),
        q_meas=col(record, "q_meas1", "q_meas2"),
        volts=col(record, "v1", "v2"),
        fault=record[:, R_FAULT].astype(np.int64),
        counts=col(record, "count1", "count2").astype(np.int64),
        stop_reason=STOP_NAMES[int(reason)],
        meta={"controller": fw.controller, "arith": fw.arith, "cost_loop": float(cost[0]),
              "mrse_deg_loop": float(cost[1]),
              "mae_deg_loop": float(cost[2]),
              "current_limit": current_limit_summary(pstate, plant_params),
              "dt": dt, "payload_kg": plant_params.arm.payload},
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


def simulate_batch(fw: Firmware, gains: np.ndarray, plant_params: PlantParams | None = None,
                   seconds: float = 28.0, early_stop: EarlyStop | None = None,
                   cost: str = "mrse") -> BatchResult:
    """Run the closed loop for many gain sets at once (numba ``prange`` over the sets).

    Parameters
    ----------
    fw : Firmware
        The firmware build.
    gains : ndarray, shape (P, n_gains)
        One row of SI gains per run.
    plant_params : PlantParams, optional
        The plant shared by all runs.
    seconds : float
        Simulated time per run (s).
    early_stop : EarlyStop, optional
        Stop criteria.
    cost : {"mrse", "mae", "mrse+mae"}
        The cost per run: MRSE (eq. 28a), MAE (eq. 28b) or their sum, degrees, of the measured joint
        angles (as the study).

    Returns
    -------
    BatchResult
        ``costs`` = the chosen cost in degrees per run, or the penalty
        ``PENALTY_COST * (1 + fraction not run)`` for
        runs stopped early.
    """
    plant_params = plant_params or PlantParams.default()
    early_stop = early_stop or EarlyStop()
    gains = np.atleast_2d(np.asarray(gains, dtype=np.float64))
    if gains.shape[1] != len(fw.gain_names):
        raise ValueError(f"gains has {gains.shape[1]} columns: expected {len(fw.gain_names)} "
                         f"({', '.join(fw.gain_names)})")
    n_ticks = n_ticks_of(seconds, plant_params.dt)
    n = gains.shape[0]
    encoded = np.stack([fw.encode_gains(row) for row in gains])
    states = [fw.new_state() for _ in range(n)]
    sys_states = np.stack([s[0] for s in states])
    ctrl_states = np.stack([s[1] for s in states])
    pstates = np.stack([initial_state(plant_params) for _ in range(n)])
    costs = np.zeros(n)
    ticks = np.zeros(n, np.int64)
    reasons = np.zeros(n, np.int64)
    _, run_batch = _make_run(fw.isr, plant_step)
    run_batch(sys_states, ctrl_states, encoded, pstates, _packed(plant_params), n_ticks, 1.0 / fw.tbprd,
              _limits(early_stop, plant_params.dt, cost), costs, ticks, reasons)
    return BatchResult(costs=costs, ticks=ticks, stop_reasons=[STOP_NAMES[int(r)] for r in reasons])
