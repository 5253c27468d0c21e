"""Sensor models and their characterisation. The gyro (eqs. 1, 3) and star-tracker
(eqs. 2, 4) sampling runs inside the simulation kernel (:mod:`orbcal.sim.kernel`);
:mod:`orbcal.sensors.allan` characterises noise records."""

from orbcal.sensors.allan import allan_deviation, arw_from_allan, rrw_from_allan

__all__ = ["allan_deviation", "arw_from_allan", "rrw_from_allan"]
