"""The control framework of thesis fig. 3.4 around the laws, and the closed loop.

The reference filter (3.1), the differential IK (3.2)-(3.4), the tracking
errors (4.1.1), the thrust allocation (4.3) and spec §9's QP, the actuation
options, the closed loop itself (:class:`~usm_dyn.controllers.loop.closed_loop.ClosedLoop`)
and its linearisation.

Layer: part of controllers; it may import the core, the plant and simulation.
"""
