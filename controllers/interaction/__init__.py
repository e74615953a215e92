"""The interaction controllers of thesis ch. 5: outer loops around the motion loop.

The outer-loop base and its command filter, impedance control (5.2)-(5.4),
PI force control (5.5), and the supervisor that lets them lose a grasp and take it
up again (spec §12).

Layer: part of controllers; it may import the core, the plant and simulation.
"""
