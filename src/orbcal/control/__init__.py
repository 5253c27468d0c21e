"""The attitude controller the simulator flies (:mod:`orbcal.control.pd`)."""

from orbcal.control.pd import pd_gains, pd_torque_into

__all__ = ["pd_gains", "pd_torque_into"]
