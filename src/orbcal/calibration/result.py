"""The result of one calibration method: ``b``, ``M`` and their covariance, in contract form.

The 12 parameters are ordered ``p = [b_x, b_y, b_z, M_00, M_01, ..., M_22]`` (``M``
row-major); ``covariance`` is 12x12 in that order. The contract's derived quantities
follow from ``E = M C_SG − I``: ``δK = −diag(E)``, ``δΨ = E − diag(E)`` (zero diagonal).
"""

from dataclasses import dataclass, field

import numpy as np

__all__ = ["CalibrationResult", "error_to_matrix_jacobian"]


def error_to_matrix_jacobian(C_GS):
    """``d vec(M) / d vec(E)`` for ``M = (I + E) C_GS`` (row-major vec): ``I ⊗ C_GSᵀ``."""
    return np.kron(np.eye(3), np.asarray(C_GS, float).T)


@dataclass
class CalibrationResult:
    """One method's estimate.

    Attributes
    ----------
    method : str
        ``"paper"``, ``"batch"``, ``"ekf"``, or a sub-method name (``"observer"``, ...).
    bias_G : ndarray, shape (3,)
        Zero drift ``b`` (rad/s) in G.
    M : ndarray, shape (3, 3)
        The gyro matrix, ``ω*_G = M ω_S + b``.
    covariance : ndarray, shape (12, 12)
        Of ``[b, vec(M)]``; large (not infinite) where the data cannot tell.
    C_GS : ndarray, shape (3, 3)
        The nominal mounting the derived quantities refer to.
    warnings : list of str
        What the user must know (unobservable parameters, rejected samples, ...).
    diagnostics : dict
        Method-specific histories for the report (not part of the contract).
    """

    method: str
    bias_G: np.ndarray
    M: np.ndarray
    covariance: np.ndarray
    C_GS: np.ndarray
    warnings: list = field(default_factory=list)
    diagnostics: dict = field(default_factory=dict)

    @classmethod
    def from_error_matrix(cls, method, bias_G, E, cov_bE, C_GS, **kw):
        """Build from ``b`` and ``E = M C_SG − I`` with the covariance of ``[b, vec(E)]``."""
        C_GS = np.asarray(C_GS, float)
        J = np.eye(12)
        J[3:, 3:] = error_to_matrix_jacobian(C_GS)
        M = (np.eye(3) + np.asarray(E, float)) @ C_GS
        return cls(method, np.asarray(bias_G, float), M, J @ cov_bE @ J.T, C_GS, **kw)

    # derived quantities -------------------------------------------------------------
    @property
    def E(self):
        """``E = M C_SG − I`` (3x3): ``−δK`` on the diagonal, ``δΨ`` off it."""
        return self.M @ self.C_GS.T - np.eye(3)

    def _cov_bE(self):
        J = np.eye(12)
        J[3:, 3:] = np.linalg.inv(error_to_matrix_jacobian(self.C_GS))
        return J @ self.covariance @ J.T

    @property
    def bias_sigma(self):
        return np.sqrt(np.diag(self.covariance)[:3])

    @property
    def M_sigma(self):
        return np.sqrt(np.diag(self.covariance)[3:]).reshape(3, 3)

    @property
    def scale_factor_error(self):
        return -np.diag(self.E)

    @property
    def misalignment(self):
        E = self.E
        return E - np.diag(np.diag(E))

    @property
    def E_sigma(self):
        return np.sqrt(np.diag(self._cov_bE())[3:]).reshape(3, 3)

    @property
    def scale_factor_error_sigma(self):
        return np.diag(self.E_sigma).copy()

    @property
    def misalignment_sigma(self):
        s = self.E_sigma
        return s - np.diag(np.diag(s))

    def to_contract(self) -> dict:
        """The value keys of ``calibration.json`` (without ``method``/``per_method``/``data``)."""
        return {
            "gyro_bias": self.bias_G.tolist(),
            "gyro_bias_sigma": self.bias_sigma.tolist(),
            "gyro_matrix": self.M.tolist(),
            "gyro_matrix_sigma": self.M_sigma.tolist(),
            "scale_factor_error": self.scale_factor_error.tolist(),
            "scale_factor_error_sigma": self.scale_factor_error_sigma.tolist(),
            "misalignment": self.misalignment.tolist(),
            "misalignment_sigma": self.misalignment_sigma.tolist(),
        }
