"""What the TMS320F28335 runs: IQ fixed-point and float32 controllers, trajectory, ISR, peripherals.

This package never imports :mod:`plant`, :mod:`hil` or :mod:`tuning`: the chip cannot see the physics.
"""

from firmware.registry import make_firmware

__all__ = ["make_firmware"]
