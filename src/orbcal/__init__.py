"""orbcal: in-flight calibration of a satellite's gyro unit against its star tracker.

The public API is small; see ``docs/`` for the conventions (``orbcal.conventions``)
and the scenario format.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
