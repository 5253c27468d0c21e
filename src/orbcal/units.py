"""Unit constants: multiply a value in the named unit to get SI (radians, seconds).

``5 * ARCSEC`` is 5 arcseconds in radians; ``x / DEG_PER_H`` is a rate x (rad/s) in °/h.
"""

import math

DEG = math.pi / 180.0
ARCSEC = DEG / 3600.0
HOUR = 3600.0
DEG_PER_S = DEG
DEG_PER_H = DEG / HOUR
DEG_PER_SQRT_H = DEG / math.sqrt(HOUR)  # angle random walk: °/√h -> rad/√s
DEG_PER_H_PER_SQRT_H = DEG / HOUR / math.sqrt(HOUR)  # rate random walk -> rad/s^1.5
PPM = 1e-6
MU_EARTH = 3.986004418e14  # m^3/s^2
R_EARTH = 6378137.0  # m

__all__ = [
    "DEG", "ARCSEC", "HOUR", "DEG_PER_S", "DEG_PER_H", "DEG_PER_SQRT_H",
    "DEG_PER_H_PER_SQRT_H", "PPM", "MU_EARTH", "R_EARTH",
]
