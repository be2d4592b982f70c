"""The physical world: DC motors (ZOH-discretised), gears, friction, backlash, the 2-DOF arm, encoders.

This package never imports :mod:`firmware`: the physics does not know the code that drives it.
"""
