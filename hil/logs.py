"""Frame logs: written with python-can's writers (format by file suffix), read back and decoded with cantools.

``.blf`` (Vector binary), ``.asc`` (Vector ASCII) and ``.log`` (candump) are the formats of the HIL runs
(:func:`hil.canrun.run_can` ``log=``); python-can's ``can.Logger`` / ``can.LogReader`` pick the writer and
reader by suffix. :func:`trajectory` rebuilds the joint trajectories from the ENCODER frames of a log.
"""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np

from hil.protocol import ENCODER_ID, PWM_ID, Receiver, load_database, unwrap_s24
from plant.robot import PlantParams

SUFFIXES = (".blf", ".asc", ".log")


def _check(path: str | Path) -> Path:
    p = Path(path)
    if p.suffix.lower() not in SUFFIXES:
        raise ValueError(f"log file {str(p)!r}: suffix {p.suffix!r} not one of {SUFFIXES}")
    return p


class FrameLog(can.Listener):
    """A frame log that never replaces a file and is complete under its name only when the run completed.

    Frames go to ``.<stem>.tmp<suffix>`` beside ``path`` (the folder is created); :meth:`close` renames it
    to ``path`` after a complete run, or to ``<stem>.partial<suffix>`` after a failed or interrupted one
    (kept: the frames up to a failure are what one debugs it with, and the name says they are not a whole
    run).

    Raises
    ------
    ValueError
        For a suffix python-can cannot write, or when ``path`` (or its ``.partial`` twin) already exists.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = _check(path)
        self.partial = self.path.with_name(f"{self.path.stem}.partial{self.path.suffix}")
        for p in (self.path, self.partial):
            if p.exists():
                raise ValueError(f"--log {p}: exists; choose another file name (nothing was written)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = self.path.with_name(f".{self.path.stem}.tmp{self.path.suffix}")
        self.writer: can.Listener | None = can.Logger(str(self.tmp))

    def on_message_received(self, msg: can.Message) -> None:
        """Write one frame."""
        assert self.writer is not None, "the log is closed"
        self.writer(msg)

    def close(self, complete: bool) -> Path | None:
        """Finish the file: ``path`` when ``complete``, else the ``.partial`` name. Idempotent."""
        if self.writer is None:
            return None
        self.writer.stop()
        self.writer = None
        target = self.path if complete else self.partial
        self.tmp.replace(target)
        return target


def read_frames(path: str | Path) -> list[can.Message]:
    """Every frame of a log file, in file order.

    Parameters
    ----------
    path : str or Path
        A ``.blf``, ``.asc`` or ``.log`` file.
    """
    with can.LogReader(str(_check(path))) as reader:
        return list(reader)


def decode_frames(path: str | Path) -> list[tuple[float, str, dict[str, int]]]:
    """``(timestamp, message name, raw signals)`` of every valid frame of the DBC in a log.

    Frames that fail validation (unknown ID, DLC, checksum) are skipped; counters are not judged here (the
    log holds both directions and retransmissions as they were on the bus).
    """
    db = load_database()
    out = []
    rx = Receiver(db, accept=[m.name for m in db.messages], resync_after=0)  # 0: no counter rules
    for msg in read_frames(path):
        values = rx.check(msg)
        if values is not None:
            out.append((msg.timestamp, db.get_message_by_frame_id(msg.arbitration_id).name, values))
    return out


def trajectory(path: str | Path, params: PlantParams | None = None) -> dict[str, np.ndarray]:
    """Rebuild the measured joint trajectories from the ENCODER frames (and the PWM commands) of a log.

    Parameters
    ----------
    path : str or Path
        The log.
    params : PlantParams, optional
        Encoder lines, placement and gear ratios (default ``PlantParams.default()``).

    Returns
    -------
    dict
        ``t_enc`` (s), ``counts`` (N, 2) int64 (24-bit values extended), ``q`` (N, 2) joint angles seen
        through the encoders (rad), ``t_pwm`` and ``pwm`` (M, 5): Cmp1, Dir1, Cmp2, Dir2, Drive.
    """
    params = params or PlantParams.default()
    scale = [1.0 / c for c in params.encoders.counts_per_link_rad(params.ratios)]
    t_enc, counts, t_pwm, pwm = [], [], [], []
    c1 = c2 = 0
    for t, name, v in decode_frames(path):
        if name == "ENCODER":
            c1, c2 = unwrap_s24(c1, v["Count1"]), unwrap_s24(c2, v["Count2"])
            t_enc.append(t)
            counts.append((c1, c2))
        elif name == "PWM":
            t_pwm.append(t)
            pwm.append((v["Cmp1"], v["Dir1"], v["Cmp2"], v["Dir2"], v["Drive"]))
    counts_a = np.array(counts, np.int64).reshape(-1, 2)
    return {"t_enc": np.array(t_enc), "counts": counts_a, "q": counts_a * np.array(scale),
            "t_pwm": np.array(t_pwm), "pwm": np.array(pwm, np.int64).reshape(-1, 5)}


__all__ = ["ENCODER_ID", "PWM_ID", "SUFFIXES", "decode_frames", "read_frames", "trajectory"]
