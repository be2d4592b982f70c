"""Plant-step time: the 2-DOF kernel (plant.robot) against the N-joint kernel (plant.chain), one process.

``NUMBA_NUM_THREADS=1 python benchmarks/bench_plant_step.py [--steps N] [--repeats R]`` prints nanoseconds per
control period (1 ms, the arm file's sub-steps) for

- the 2-DOF kernel on the default plant (backlash on) and on the same plant with rigid gears,
- the N-joint kernel on the 2-DOF arm with rigid gears (the same physics as the row above),
- the N-joint kernel on the shipped 3-joint arms it can run (a motor and an encoder on every joint),

single-threaded, best of ``R`` (default 7) repeats of process CPU time, and the ratios to the 2-DOF kernel's
rigid-gear time measured in the same process. Both kernels are driven by the same varying duty sequence.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numba
import numpy as np

from plant import chain
from plant.armfile import DEFAULT_ARM, ArmModel, load_arm, shipped_arms
from plant.bench import ns_per_step
from plant.drivetrain import BacklashParams


@numba.njit  # not cached: a cached caller keeps a stale copy of chain_step when plant/chain.py changes
def _drive_chain(state: np.ndarray, cc: np.ndarray, steps: int, counts: np.ndarray, work: np.ndarray,
                 duty: np.ndarray, direction: np.ndarray) -> None:
    for k in range(steps):
        duty[0] = 0.5 + 0.4 * np.sin(1e-3 * k)  # as plant.bench drives the 2-DOF kernel
        direction[0] = k & 1
        for j in range(1, duty.size):
            duty[j] = 0.3
            direction[j] = 1
        chain.chain_step(state, cc, duty, direction, 1, counts, work)


def chain_ns_per_step(arm: ArmModel, steps: int, repeats: int = 5) -> float:
    """Best-of-``repeats`` CPU time per N-joint plant step [ns]."""
    cc = chain.pack_plant(arm)
    n = arm.n_joints
    counts, work = np.zeros(n, np.int64), chain.work_array(cc)
    duty, direction = np.zeros(n), np.zeros(n, np.int64)
    _drive_chain(chain.initial_state(cc), cc, 10, counts, work, duty, direction)  # compile
    best = float("inf")
    for _ in range(repeats):
        s = chain.initial_state(cc)
        t0 = time.process_time()
        _drive_chain(s, cc, steps, counts, work, duty, direction)
        best = min(best, time.process_time() - t0)
    return best / steps * 1e9


def rigid(arm: ArmModel) -> ArmModel:
    """``arm`` with every gear's backlash removed."""
    return dataclasses.replace(arm, joints=tuple(
        dataclasses.replace(j, gear=dataclasses.replace(j.gear, backlash_width=0.0, backlash_stiffness=0.0,
                                                        backlash_damping=0.0)) for j in arm.joints))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    numba.set_num_threads(1)
    prm = load_arm(DEFAULT_ARM)
    p = prm.to_plant_params()
    steps, reps = args.steps, args.repeats
    base = ns_per_step(p.replace(backlash=(BacklashParams.rigid(), BacklashParams.rigid())), steps, reps)
    rows = [("2-DOF kernel, prm2dof, backlash (default)", ns_per_step(p, steps, reps)),
            ("2-DOF kernel, prm2dof, rigid gears", base),
            ("N-joint kernel, prm2dof, rigid gears", chain_ns_per_step(rigid(prm), steps, reps))]
    for name, path in shipped_arms().items():
        arm = load_arm(path)
        if arm.n_joints == 2:
            continue
        try:
            ns = chain_ns_per_step(arm, steps, reps)
            rows.append((f"N-joint kernel, {name} ({arm.n_joints} joints)", ns))
        except ValueError as exc:
            print(f"{name}: not run ({exc})")
    print(f"{numba.get_num_threads()} thread, best of {reps} x {steps} steps, CPU time")
    for label, ns in rows:
        print(f"{label:44s} {ns:8.0f} ns/step  {ns / base:5.2f} x the 2-DOF rigid kernel")


if __name__ == "__main__":
    main()
