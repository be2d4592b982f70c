"""The motor driver's input lines: what the board can ask of an H-bridge, besides the PWM duty and direction.

A sign-magnitude H-bridge has three useful states, set by the DSP's gate-enable GPIOs:

- ``DRIVE_ON``: PWM drive, ``V_a = +-duty * V_supply``;
- ``DRIVE_COAST``: bridge off, every switch open; only the free-wheel diodes conduct, so the motor neither
  drives nor brakes (a vertical arm falls under gravity);
- ``DRIVE_BRAKE``: both low-side switches on: the armature is shorted (``V_a = 0``), its back-emf drives a
  current ``-K_b omega / R_a`` that brakes the motor with a torque proportional to its speed (dynamic
  braking; the slow-decay phase of the same bridge).

The firmware's latched safe state and the driver's own command timeout put the bridge in one of the
:data:`SAFE_STATES`; ``brake`` is the default because the arm moves in the vertical plane.
"""

from __future__ import annotations

DRIVE_COAST = 0
DRIVE_ON = 1
DRIVE_BRAKE = 2
#: Names of the driver states, by value (the CAN PWM frame's ``Drive`` signal carries the value).
DRIVE_NAMES = {DRIVE_COAST: "coast", DRIVE_ON: "drive", DRIVE_BRAKE: "brake"}
#: The states a safe state may choose, by name.
SAFE_STATES = {"brake": DRIVE_BRAKE, "coast": DRIVE_COAST}
DEFAULT_SAFE_STATE = "brake"


def safe_drive(name: str) -> int:
    """The driver state value of safe state ``name`` (``"brake"`` or ``"coast"``).

    Raises
    ------
    ValueError
        For any other name.
    """
    if name not in SAFE_STATES:
        raise ValueError(f"safe_state = {name!r} is not one of {list(SAFE_STATES)}")
    return SAFE_STATES[name]
