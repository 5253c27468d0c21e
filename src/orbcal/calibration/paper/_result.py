"""Helpers that turn a method's partial estimate into a contract :class:`CalibrationResult`.

Whatever a method does not estimate, or the data cannot determine, is reported at its
nominal value (zero error) with a large variance, ``(1e-2 rad/s)²`` for a bias and
``(1e-1)²`` for an element of ``E``, and a warning: never a made-up value.
"""

import numpy as np

from orbcal.calibration.result import CalibrationResult

__all__ = ["LARGE_B_VAR", "LARGE_E_VAR", "OFF_DIAGONAL", "DIAGONAL", "build_result"]

LARGE_B_VAR = 1e-2**2
LARGE_E_VAR = 1e-1**2
DIAGONAL = np.array([0, 4, 8])  # vec(E) indices of δK (row-major)
OFF_DIAGONAL = np.array([1, 2, 3, 5, 6, 7])


def build_result(method, C_GS, *, b_G=None, cov_b=None, E=None, cov_E=None, cov_bE=None, warnings=(),
                 diagnostics=None):
    """Assemble ``[b, vec(E)]`` and its 12x12 covariance; missing parts get large variances.

    ``cov_E`` is 9x9 over ``vec(E)`` (row-major); entries whose variance is NaN are treated
    as not estimated (value 0, large variance). ``cov_bE`` (3x9) is the cross-covariance.
    """
    warnings = list(warnings)
    cov = np.zeros((12, 12))
    if b_G is None:
        b_G = np.zeros(3)
        cov[:3, :3] = np.eye(3) * LARGE_B_VAR
    else:
        cov[:3, :3] = cov_b
    if E is None:
        E = np.zeros((3, 3))
        cov[3:, 3:] = np.eye(9) * LARGE_E_VAR
    else:
        E = np.array(E, float)
        cE = np.array(cov_E, float)
        missing = ~np.isfinite(np.diag(cE))
        cE[missing, :] = 0.0
        cE[:, missing] = 0.0
        cE[missing, missing] = LARGE_E_VAR
        E.reshape(-1)[missing] = 0.0
        cov[3:, 3:] = cE
        if cov_bE is not None:
            cbe = np.array(cov_bE, float)
            cbe[:, missing] = 0.0
            cov[:3, 3:] = cbe
            cov[3:, :3] = cbe.T
    cov = 0.5 * (cov + cov.T)
    return CalibrationResult.from_error_matrix(method, np.asarray(b_G, float), E, cov, C_GS,
                                               warnings=warnings, diagnostics=dict(diagnostics or {}))
