"""Results of a run as files a person can read: metrics JSON, trace CSV and PNG plots.

Every result directory is written atomically: the files go into a temporary sibling directory which is
renamed onto the target only when all of them are complete, so a failed run leaves no half-written results.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from hil.files import atomic_dir
from hil.loop import Trace
from plant import rigidbody
from plant.arm import ArmParams, forward_kinematics
from plant.armfile import ArmModel
from plant.robot import PlantParams
from tuning.metrics import TrackingMetrics, compute_metrics


def end_effector(q: np.ndarray, arm: ArmParams | ArmModel) -> np.ndarray:
    """Tip positions (m) of joint angle rows ``q`` (rad): shape (N, 2) in the plane of the 2-DOF arm
    (:class:`ArmParams`), shape (N, 3) in the base frame of an N-joint arm (:class:`ArmModel`)."""
    rows = np.asarray(q, dtype=np.float64)
    if isinstance(arm, ArmModel):
        chain = rigidbody.pack_chain(arm)
        return np.array([rigidbody.forward_kinematics(row, chain)[0][-1] for row in rows]).reshape(-1, 3)
    return np.array([forward_kinematics(row, arm) for row in rows]).reshape(-1, 2)


def arm_of(plant_params: PlantParams | ArmModel) -> ArmParams | ArmModel:
    """The arm :func:`end_effector` takes: the 2-DOF plant's :class:`ArmParams`, or the N-joint arm itself."""
    return plant_params if isinstance(plant_params, ArmModel) else plant_params.arm


def _v_limit(plant_params: PlantParams | ArmModel) -> float:
    """The full scale of joint 1's drive: its bridge supply [V] (a torque-driven joint's effort, N m)."""
    if isinstance(plant_params, ArmModel):
        j = plant_params.joints[0]
        return j.motor.V_supply if j.motor is not None else j.limits.effort
    return plant_params.motors[0].V_supply


def trace_metrics(trace: Trace, plant_params: PlantParams | ArmModel, truth: bool = False,
                  voltages: bool = True) -> TrackingMetrics:
    """All tracking metrics of a recorded run.

    Parameters
    ----------
    trace : Trace
        The run.
    plant_params : PlantParams
        Its plant (arm geometry for the end-effector errors).
    truth : bool
        False (default, the study's definition): joint errors against the angles the firmware measured from
        its encoders. True: against the true link angles, which also see the backlash and compliance of a
        gear whose encoder sits on the motor shaft.
    voltages : bool
        Also the voltage figures (peak, saturation, chattering); False for a trace without voltages (a
        plant node's: the plant cannot see the ISR's outputs).
    """
    arm = arm_of(plant_params)
    q_act = trace.q_true if truth else trace.q_meas
    return compute_metrics(
        trace.q_des, q_act, float(trace.meta.get("dt", plant_params.dt)),
        p_des=end_effector(trace.q_des, arm), p_act=end_effector(q_act, arm),
        voltage=trace.volts if voltages else None, v_limit=_v_limit(plant_params),
    )


def true_link_summary(trace: Trace, plant_params: PlantParams | ArmModel) -> dict[str, Any]:
    """The main figures against the true link angles (what the encoders cannot see); the trace's voltages
    are not used (a plant node's trace has none)."""
    m = trace_metrics(trace, plant_params, truth=True, voltages=False)
    return {"mrse_deg": m.mrse_deg, "mae_deg": m.mae_deg, "max_abs_err_deg": m.max_abs_err_deg,
            "rmse_ee_mm": m.rmse_ee_mm, "max_ee_err_mm": m.max_ee_err_mm}


def json_ready(obj: Any, keep_nonfinite: bool = False) -> Any:
    """Convert numpy scalars/arrays into plain JSON values; non-finite floats become strings (strict JSON)
    unless ``keep_nonfinite`` (Python's json then writes NaN / Infinity, which it also reads back)."""
    if isinstance(obj, dict):
        return {str(k): json_ready(v, keep_nonfinite) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_ready(v, keep_nonfinite) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_ready(obj.tolist(), keep_nonfinite)
    if isinstance(obj, np.generic):
        return json_ready(obj.item(), keep_nonfinite)
    if isinstance(obj, float) and not math.isfinite(obj) and not keep_nonfinite:
        return str(obj)
    return obj


def write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON (file assumed to sit in a directory being written atomically)."""
    path.write_text(json.dumps(json_ready(obj), indent=2, sort_keys=False) + "\n", encoding="utf-8")


def write_trace_csv(path: Path, trace: Trace, p_des: np.ndarray, p_act: np.ndarray) -> None:
    """The per-period trace as CSV (SI units; angles in rad, positions in m, voltages in V).

    ``q*`` are the true link angles, ``qm*`` the angles the firmware measured; ``x_true, y_true`` is the true
    tip position (from ``q``).
    """
    cols = np.column_stack([trace.t, trace.q_des, trace.q_true, trace.q_meas, trace.volts, p_des, p_act,
                            trace.fault])
    header = ("t_s,qd1_rad,qd2_rad,q1_rad,q2_rad,qm1_rad,qm2_rad,v1_V,v2_V,xd_m,yd_m,x_true_m,y_true_m,"
              "fault_flags")
    np.savetxt(path, cols, delimiter=",", header=header, comments="", fmt="%.9g")


def plot_trace(out_dir: Path, trace: Trace, p_des: np.ndarray, p_act: np.ndarray,
               p_meas: np.ndarray | None = None, v_limit: float = 24.0) -> list[Path]:
    """PNG plots of one run: ``path.png`` (desired, true and, given ``p_meas``, measured tip),
    ``angles.png`` (desired, measured and true joint angles), ``errors.png`` (measured and true joint errors)
    and ``voltages.png`` (commanded voltages with the +-``v_limit`` rails)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    title = f"{trace.meta.get('controller', '?')} ({trace.meta.get('arith', '?')})"
    paths = []

    def save(fig: Any, name: str) -> None:
        paths.append(out_dir / name)
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(p_des[:, 0] * 1e3, p_des[:, 1] * 1e3, "k--", lw=1, label="desired")
    ax.plot(p_act[:, 0] * 1e3, p_act[:, 1] * 1e3, "C0", lw=1, label="true tip")
    if p_meas is not None:
        ax.plot(p_meas[:, 0] * 1e3, p_meas[:, 1] * 1e3, "C1", lw=0.8, alpha=0.8, label="measured (encoders)")
    ax.set(xlabel="x [mm]", ylabel="y [mm]", title=f"End-effector path, {title}", aspect="equal")
    ax.legend()
    save(fig, "path.png")

    fig, axs = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for j, (des, meas, true) in enumerate(zip(np.degrees(trace.q_des).T, np.degrees(trace.q_meas).T,
                                              np.degrees(trace.q_true).T, strict=True)):
        axs[j].plot(trace.t, des, "k--", lw=1, label="desired")
        axs[j].plot(trace.t, meas, lw=0.8, label="measured (encoder)")
        axs[j].plot(trace.t, true, lw=0.8, alpha=0.7, label="true link")
        axs[j].set(ylabel=f"q{j + 1} [deg]")
        axs[j].grid(alpha=0.3)
    axs[0].legend(fontsize=8)
    axs[0].set_title(f"Joint angles, {title}")
    axs[1].set_xlabel("t [s]")
    save(fig, "angles.png")

    err, true_err = np.degrees(trace.error), np.degrees(trace.true_error)
    fig, axs = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for j in range(2):
        axs[j].plot(trace.t, err[:, j], lw=0.8, label="measured (encoder)")
        axs[j].plot(trace.t, true_err[:, j], lw=0.8, alpha=0.7, label="true link")
        axs[j].set(ylabel=f"e{j + 1} [deg]")
        axs[j].grid(alpha=0.3)
    axs[0].legend(fontsize=8)
    axs[0].set_title(f"Joint errors (desired - actual), {title}")
    axs[1].set_xlabel("t [s]")
    save(fig, "errors.png")

    fig, axs = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for j in range(2):
        axs[j].plot(trace.t, trace.volts[:, j], lw=0.6, label="commanded")
        for rail in (-v_limit, v_limit):
            axs[j].axhline(rail, color="r", lw=0.8, ls=":",
                           label=f"+-{v_limit:g} V supply" if rail > 0 else None)
        axs[j].set(ylabel=f"V{j + 1} [V]", ylim=(-1.1 * v_limit, 1.1 * v_limit))
        axs[j].grid(alpha=0.3)
    axs[0].legend(fontsize=8, loc="upper right")
    axs[0].set_title(f"Motor voltages, {title}")
    axs[1].set_xlabel("t [s]")
    save(fig, "voltages.png")
    return paths


def summary(trace: Trace, plant_params: PlantParams | ArmModel,
            extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The JSON summary of a run: metrics (measured angles), true-link metrics under ``true_link``."""
    out: dict[str, Any] = {
        "controller": trace.meta.get("controller"),
        "arith": trace.meta.get("arith"),
        "payload_kg": trace.meta.get("payload_kg"),
        "seconds": float(len(trace.t) * trace.meta.get("dt", 1e-3)),
        "stop_reason": trace.stop_reason,
    }
    out.update(trace_metrics(trace, plant_params).to_dict())
    out["true_link"] = true_link_summary(trace, plant_params)
    if "current_limit" in trace.meta:
        out["current_limit"] = trace.meta["current_limit"]
    if extra:
        out.update(extra)
    return json_ready(out)


def write_run(out_dir: str | os.PathLike[str], trace: Trace, plant_params: PlantParams | ArmModel,
              extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Write trace CSV, summary JSON and plots of one run into ``out_dir`` atomically; return the summary."""
    arm = arm_of(plant_params)
    p_des, p_act = end_effector(trace.q_des, arm), end_effector(trace.q_true, arm)
    result = summary(trace, plant_params, extra)
    with atomic_dir(out_dir, "simulate") as tmp:
        write_trace_csv(tmp / "trace.csv", trace, p_des, p_act)
        write_json(tmp / "summary.json", result)
        plot_trace(tmp, trace, p_des, p_act, end_effector(trace.q_meas, arm),
                   v_limit=_v_limit(plant_params))
    return result
