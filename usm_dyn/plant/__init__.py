"""The plant: the robot and what it touches, as constant models (spec §1-3, §6, §9, §10).

Parameters and their file, the state layout, the URDF generator, the
equations of motion on Pinocchio with per-link hydrodynamics
(:class:`~usm_dyn.plant.model.UsmModel`), the dynamic parameters and
spec §10's model error, the valve and the wall (:mod:`usm_dyn.plant.contact`),
the force/torque sensor, the actuators, and the same robot in MuJoCo.

Layer: the plant may import the core (``usm_dyn.errors``, ``ops``,
``storage``, ``version``) only.
"""
