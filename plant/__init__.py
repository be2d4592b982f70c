"""The physical world: DC motors (ZOH-discretised), gears, friction, backlash, the 2-DOF arm, encoders.

This package never imports :mod:`firmware`: the physics does not know the code that drives it.

Modules
-------
``plant.motor``       ``MotorParams`` (study Table 3), ``zoh_tf`` (python-control ZOH of G1, G2; eq. 4g)
``plant.arm``         ``ArmParams`` (Table 2 + tip payload), M(q), C(q, qd) qd, G(q), dynamics, kinematics
``plant.drivetrain``  gears and their mesh losses, PWM H-bridge, eq. 16 friction, backlash dead band,
                      x4 quadrature encoders on the link or the motor (placement from :mod:`hardware`)
``plant.robot``       ``PlantParams`` (also from an arm file), ``pack``, ``initial_state``, the
                      numba kernel ``plant_step`` (one control period, batchable; driver current limit),
                      ``Robot``
``plant.perturb``     ``draw_plants``: plants with their uncertain parameters drawn within the ranges of
                      ``arms/prm2dof.toml``; ``perturbation_ranges``
``plant.armfile``     arms as data: ``load_arm`` (N-joint ``ArmModel``), ``plant_params_from_file``,
                      ``shipped_arms`` (the files in ``arms/``)
``plant.rigidbody``   generic serial-chain dynamics (RNEA, CRBA, forward dynamics, kinematics, energy)
``plant.chain``       the N-joint plant step (motors through rigid gears on any arm file's chain)
``plant.bench``       ``python -m plant.bench``: ns per ``plant_step``
"""
