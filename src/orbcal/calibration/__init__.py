"""Calibration procedures built on :mod:`orbcal.estimation`: the paper's and the joint one."""

from orbcal.calibration.result import CalibrationResult

__all__ = ["CalibrationResult"]
