"""Generic estimators (numba kernels with the time loop inside): the onboard MEKF and its
closed-form steady state; the paper's observer, recursive least squares and star-tracker
rates live beside them (:mod:`orbcal.estimation.observer`, ``rls``, ``star_rates``)."""

from orbcal.estimation.farrenkopf import farrenkopf_dare, farrenkopf_steady_state
from orbcal.estimation.mekf import make_mekf_work, mekf_propagate, mekf_update, run_mekf

__all__ = ["farrenkopf_dare", "farrenkopf_steady_state", "make_mekf_work", "mekf_propagate",
           "mekf_update", "run_mekf"]
