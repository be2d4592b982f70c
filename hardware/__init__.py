"""Hardware facts that both the chip and the physics obey, stated once (the bottom of the house).

The firmware is built for a board (which encoder, how many lines, on which shaft) and the plant is that
board's physics; neither may import the other, so the facts both must agree on live here: the encoders as
data in ``hardware/prm2dof.toml``, the driver's states in :mod:`hardware.driver`.
This package imports no room of the house; every room may import it.
"""

from hardware.driver import (
    DEFAULT_SAFE_STATE,
    DRIVE_BRAKE,
    DRIVE_COAST,
    DRIVE_NAMES,
    DRIVE_ON,
    SAFE_STATES,
    safe_drive,
)
from hardware.encoders import ENCODER_PLACES, EncoderSpec, default_encoders, load_encoders

__all__ = ["DEFAULT_SAFE_STATE", "DRIVE_BRAKE", "DRIVE_COAST", "DRIVE_NAMES", "DRIVE_ON", "ENCODER_PLACES",
           "SAFE_STATES", "EncoderSpec", "default_encoders", "load_encoders", "safe_drive"]
