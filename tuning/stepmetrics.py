"""Figures of a run on a set-point sequence (the computed-torque peer study): the segments of the reference,
the settle time of the sequence, and the joints' torque range.

Settle time of a set-point sequence (:func:`settle_time`), to within a band ``b`` (0.005 rad in the study):

- the reference ``q_d`` is split into *segments* at every tick where any joint's set-point changes
  (:func:`segments`); the first segment starts at tick 0 (the task's first set-point applies from t = 0 on
  an arm that powers up at its home pose), the last ends with the run;
- a segment ``[k0, k1)`` *settles* at the first tick ``s`` from which every joint's error stays within the
  band, ``|q_d - q| <= b`` for every tick ``s .. k1 - 1``; its settle time is ``(s - k0) dt``, and infinite
  when its last tick is outside the band (it never settled before the next set-point);
- the sequence's settle time is the largest over its segments (the slowest move, or inf).

A dwell at the same set-point (the study's 10-12 s) is no new segment: the reference does not change.
"""

from __future__ import annotations

import math

import numpy as np

#: The study's settle band [rad] (its joint-space tolerance).
SETTLE_BAND_RAD = 0.005


def segments(q_des: np.ndarray) -> list[tuple[int, int]]:
    """``[(k0, k1), ...]``: the ticks between the reference's changes (see the module docstring).

    Parameters
    ----------
    q_des : ndarray, shape (N, n)
        The reference per tick.
    """
    q = np.asarray(q_des)
    if q.ndim != 2 or q.shape[0] == 0:
        raise ValueError(f"q_des must have shape (N >= 1, n_joints), got {q.shape}")
    changes = np.flatnonzero(np.any(q[1:] != q[:-1], axis=1)) + 1
    starts = [0, *changes.tolist()]
    return list(zip(starts, [*starts[1:], q.shape[0]], strict=True))


def settle_ticks(q_des: np.ndarray, q: np.ndarray, band: float = SETTLE_BAND_RAD) -> list[float]:
    """Per segment, ticks from its start until every joint stays within ``band`` of the reference to the
    segment's end; ``inf`` for a segment whose last tick is outside the band.

    Raises
    ------
    ValueError
        For arrays of different shapes or a band that is not finite and > 0.
    """
    q_des, q = np.asarray(q_des), np.asarray(q)
    if q_des.shape != q.shape:
        raise ValueError(f"q_des {q_des.shape} and q {q.shape} must have the same shape")
    if not (math.isfinite(band) and band > 0):
        raise ValueError(f"band = {band!r} is outside the allowed range (0, inf) rad")
    inside = np.all(np.abs(q_des - q) <= band, axis=1)
    bounds = segments(q_des)
    starts = np.array([k0 for k0, _ in bounds])
    ends = np.array([k1 for _, k1 in bounds])
    # per segment the last tick outside the band (-1: none), in one pass over the run
    last_out = np.maximum.reduceat(np.where(inside, -1, np.arange(len(inside))), starts)
    ticks = np.where(last_out < 0, 0.0, last_out + 1.0 - starts)
    return [math.inf if lo == k1 - 1 else float(t) for lo, k1, t in zip(last_out, ends, ticks, strict=True)]


def settle_time(q_des: np.ndarray, q: np.ndarray, dt: float, band: float = SETTLE_BAND_RAD) -> float:
    """The sequence's settle time [s]: the largest of :func:`settle_ticks` times ``dt`` (inf: a segment
    never settled)."""
    return max(settle_ticks(q_des, q, band)) * dt


def torque_range(volts: np.ndarray, torque_driven: list[bool]) -> tuple[list[float], list[float]]:
    """Per joint the smallest and largest commanded torque [N m] of a run (the ISR's outputs, after its
    saturation); NaN for a joint driven by a motor (its output is a voltage)."""
    v = np.asarray(volts, dtype=np.float64)
    lo = [float(v[:, j].min()) if t else math.nan for j, t in enumerate(torque_driven)]
    hi = [float(v[:, j].max()) if t else math.nan for j, t in enumerate(torque_driven)]
    return lo, hi
