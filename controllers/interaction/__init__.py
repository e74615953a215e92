"""The interaction controllers of thesis ch. 5: outer loops around the motion loop.

The outer-loop base and its command filter, impedance control (5.2)-(5.4)
and PI force control (5.5).

Layer: part of controllers; it may import the core, the plant and simulation.
"""
