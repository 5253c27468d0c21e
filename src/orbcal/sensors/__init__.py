"""Sensor models and their characterisation: the gyro (eqs. 1, 3, :mod:`orbcal.sensors.gyro`)
and the star tracker (eqs. 2, 4, :mod:`orbcal.sensors.star_tracker`) as numba functions the
simulation kernel calls; :mod:`orbcal.sensors.allan` characterises noise records."""

from orbcal.sensors.allan import allan_deviation, arw_from_allan, rrw_from_allan

__all__ = ["allan_deviation", "arw_from_allan", "rrw_from_allan"]
