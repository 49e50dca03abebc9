"""Gravity: the simulated world's, and the unit g. Two numbers with two meanings, each named once.

``GRAVITY_M_S2`` is the gravity of the world both processes simulate: the plant's model
(``sitl_plant.model``, the paper's 9.81 m/s^2) and every firmware model of that world (the hover
thrust m g, the position controller's specific force, the estimator's gravity). They must agree,
or the estimator sees a bias the world does not have.

``STANDARD_GRAVITY_M_S2`` is the unit g (standard gravity, 9.80665 m/s^2 by definition): MAVLink's
fields in mG, the ISA atmosphere's g0, a sensor's range stated in g. It is not a model of the world.
"""
from __future__ import annotations

GRAVITY_M_S2 = 9.81
STANDARD_GRAVITY_M_S2 = 9.80665
