"""Khepera IV numbers the controller side needs (sources in models/khepera4/README.md).

The MuJoCo model carries the same numbers; ``tests/test_physics.py`` checks that they agree.
"""

from __future__ import annotations

WHEEL_BASE_M = 0.1054
"""Axle track d_w [m]: libkhepera ``KH4_WHEELS_DISTANCE 105.4`` (the seed paper: 10.54 cm)."""

WHEEL_RADIUS_M = 0.021
"""Wheel radius [m]: Webots Khepera4.proto, ARGoS kheperaiv_measures.cpp."""

BODY_RADIUS_M = 0.07
"""Body radius [m]: 140 mm diameter, K-Team specification."""

SPEED_UNIT_MPS = 0.0006781
"""One Khepera speed unit [m/s]: 1 encoder pulse per 10 ms, libkhepera ``KH4_SPEED_TO_MM_S``."""

MAX_SPEED_UNITS = 1200
"""Largest wheel command used in the lab [speed units] (seed paper: 0.814 m/s)."""

MAX_WHEEL_SPEED_MPS = MAX_SPEED_UNITS * SPEED_UNIT_MPS
"""Rim speed limit [m/s]: 1200 x 0.6781 mm/s = 0.81372 m/s."""
