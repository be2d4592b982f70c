"""Named fields of a flat record that crosses a room: one object says where each value sits.

The ISR's outputs (``pwm_out``, ``dbg``) and the loop's per-period record are plain arrays, as on the chip
and in the numba kernels; a :class:`Layout` names their entries once. Producers and consumers index them
through it (the kernels through module constants taken from it, since numba needs plain integers), the C
headers' index macros are checked against the same constants, and a reader asks for a field by name.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Layout:
    """The fields of one flat record, in order.

    Parameters
    ----------
    name : str
        What the record is (for messages).
    fields : tuple of str
        Field names, unique, in array order.
    """

    name: str
    fields: tuple[str, ...]

    def __post_init__(self) -> None:
        if not self.fields or len(set(self.fields)) != len(self.fields):
            raise ValueError(f"layout {self.name!r}: fields {self.fields!r} must be unique and not empty")

    def __len__(self) -> int:
        return len(self.fields)

    def index(self, field: str) -> int:
        """Position of ``field`` (ValueError naming the allowed fields for another name)."""
        try:
            return self.fields.index(field)
        except ValueError:
            raise ValueError(f"layout {self.name!r} has no field {field!r}; fields: "
                             f"{list(self.fields)}") from None

    def columns(self, rows: np.ndarray, *fields: str) -> np.ndarray:
        """The columns ``fields`` of ``rows`` (shape (N, len(self))): a new array, shape (N, len(fields))."""
        rows = np.asarray(rows)
        if rows.ndim != 2 or rows.shape[1] != len(self):
            raise ValueError(f"layout {self.name!r}: rows of shape {rows.shape} are not (N, {len(self)})")
        return rows[:, [self.index(f) for f in fields]]
