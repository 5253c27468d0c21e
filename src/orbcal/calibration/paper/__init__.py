"""The seed paper's calibration methods (``shared/paper.md``), in its order.

- :func:`zero_drift_observer`: zero drift by the observer of eq. (6), averaged over its
  steady state;
- :func:`zero_drift_accumulated`: zero drift from the attitude error the gyro accumulates
  alone;
- :func:`scale_factor_manoeuvres`: scale-factor errors from the 360° (or any single-axis)
  turns;
- :func:`misalignment_geometric`: misalignment by the geometric method (rates from the star
  tracker against the compensated gyro, recursive least squares);
- :func:`calibrate_paper`: all of them, combined into one result.

Each returns a :class:`~orbcal.calibration.result.CalibrationResult`; see
``docs/paper_methods.md`` for the rules, frames and noise accounting.
"""

from orbcal.calibration.paper.accumulated import zero_drift_accumulated
from orbcal.calibration.paper.geometric import misalignment_geometric
from orbcal.calibration.paper.pipeline import calibrate_paper
from orbcal.calibration.paper.prepare import Prepared, prepare
from orbcal.calibration.paper.scale_factor import scale_factor_manoeuvres
from orbcal.calibration.paper.zero_drift import zero_drift_observer

__all__ = [
    "calibrate_paper", "zero_drift_observer", "zero_drift_accumulated", "scale_factor_manoeuvres",
    "misalignment_geometric", "prepare", "Prepared",
]
