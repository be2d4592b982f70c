"""Frame logs: written with python-can's writers (format by file suffix), read back and decoded with cantools.

``.blf`` (Vector binary), ``.asc`` (Vector ASCII) and ``.log`` (candump) are the formats of the HIL runs
(:func:`hil.canrun.run_can` ``log=``); python-can's ``can.Logger`` / ``can.LogReader`` pick the writer and
reader by suffix. :func:`trajectory` rebuilds the joint trajectories from the ENCODER frames of a log, for
the protocol of any joint count (:func:`hil.protocol.protocol_database`: 2 joints in one ENCODER and one PWM
frame, more in ENCODER2, PWM2 ...).
"""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np

from hardware.board import Board
from hil.protocol import ENCODER_ID, PWM_ID, Receiver, family_ids, joint_frames, protocol_database, unwrap_s24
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


def decode_frames(path: str | Path, n_joints: int = 2) -> list[tuple[float, str, dict[str, int]]]:
    """``(timestamp, message name, raw signals)`` of every valid frame of the protocol in a log.

    Parameters
    ----------
    path : str or Path
        The log.
    n_joints : int
        The arm's joints: which protocol the log speaks (1 .. 6).

    Frames that fail validation (unknown ID, DLC, checksum) are skipped; counters are not judged here (the
    log holds both directions and retransmissions as they were on the bus).
    """
    return _decoded(read_frames(path), protocol_database(n_joints))


def _decoded(frames: list[can.Message], db) -> list[tuple[float, str, dict[str, int]]]:
    """:func:`decode_frames` of frames already read, in the protocol ``db``."""
    out = []
    rx = Receiver(db, accept=[m.name for m in db.messages], resync_after=0)  # 0: no counter rules
    for msg in frames:
        values = rx.check(msg)
        if values is not None:
            out.append((msg.timestamp, db.get_message_by_frame_id(msg.arbitration_id).name, values))
    return out


def trajectory(path: str | Path, board: Board | PlantParams | None = None) -> dict[str, np.ndarray]:
    """Rebuild the measured joint trajectories from the ENCODER frames (and the PWM commands) of a log.

    Parameters
    ----------
    path : str or Path
        The log.
    board : Board or PlantParams, optional
        The board the firmware was built for (:func:`hil.system.load_system` ``(FILE).board``: per joint
        its encoder, gear ratio and power-up pose, so angles are the firmware's), or the 2-DOF plant's
        parameters (angles from 0); default the study's 2-DOF arm.

    Returns
    -------
    dict
        ``t_enc`` (s), ``counts`` (N, n) int64 (24-bit values extended), ``q`` (N, n) joint angles seen
        through the encoders (rad), ``t_pwm`` and ``pwm`` (M, 2 n + 1): Cmp1, Dir1, ..., Cmpn, Dirn, Drive.
        With several ENCODER (PWM) frames per period (more than 2 joints), a row is the period's last
        frame (the highest identifier) with every joint's latest value: a joint whose frame was lost keeps
        its previous value, as the firmware's eQEP would.

    Raises
    ------
    ValueError
        When the log holds ENCODER or PWM frames of an arm with more joints than ``board``.
    """
    if isinstance(board, Board):
        scale = [1.0 / j.encoder.counts_per_link_rad(j.gear_ratio) for j in board.joints]
        home = list(board.home)
    else:
        params = board or PlantParams.default()
        scale = [1.0 / c for c in params.encoders.counts_per_link_rad(params.ratios)]
        home = [0.0] * len(scale)
    n = len(scale)
    db = protocol_database(n)
    enc = joint_frames(db, "ENCODER")
    pwm_f = joint_frames(db, "PWM")
    frames = read_frames(path)
    logged = {m.arbitration_id for m in frames}
    families = family_ids("ENCODER") | family_ids("PWM")
    other = sorted(logged & families - {f.frame_id for f in (*enc, *pwm_f)})
    if other:
        name = getattr(board, "name", "the study's 2-DOF arm")
        raise ValueError(f"log {str(path)!r}: ENCODER/PWM frames {[hex(i) for i in other]} belong to an arm "
                         f"with more joints than the {n} of board {name!r}; give the board of the arm that "
                         "ran (hil.system.load_system(FILE).board)")
    enc_frames = {f.name: f.joints for f in enc}
    pwm_frames = {f.name: f.joints for f in pwm_f}
    last_enc, last_pwm = list(enc_frames)[-1], list(pwm_frames)[-1]  # by identifier: the period's last
    t_enc, counts, t_pwm, pwm = [], [], [], []
    count = [0] * n
    cmd = [0] * (2 * n + 1)
    for t, name, v in _decoded(frames, db):
        if name in enc_frames:
            for j in enc_frames[name]:
                count[j] = unwrap_s24(count[j], v[f"Count{j + 1}"])
            if name == last_enc:
                t_enc.append(t)
                counts.append(tuple(count))
        elif name in pwm_frames:
            for j in pwm_frames[name]:
                cmd[2 * j], cmd[2 * j + 1] = v[f"Cmp{j + 1}"], v[f"Dir{j + 1}"]
            cmd[2 * n] = v["Drive"]
            if name == last_pwm:
                t_pwm.append(t)
                pwm.append(tuple(cmd))
    counts_a = np.array(counts, np.int64).reshape(-1, n)
    return {"t_enc": np.array(t_enc), "counts": counts_a, "q": counts_a * np.array(scale) + np.array(home),
            "t_pwm": np.array(t_pwm), "pwm": np.array(pwm, np.int64).reshape(-1, 2 * n + 1)}


__all__ = ["ENCODER_ID", "PWM_ID", "SUFFIXES", "decode_frames", "read_frames", "trajectory"]
