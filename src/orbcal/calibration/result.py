"""The result of one calibration method: ``b``, ``M`` and their covariance, in contract form.

For a unit of N gyros the parameters are ordered ``p = [b_1 … b_N, M_00, M_01, ..., M_(N−1)2]``
(``M`` N×3, row-major: row i is gyro i's sensing axis in S times its scale); ``covariance``
is (4N)×(4N) in that order (12x12 for a triad). ``nominal_M`` (N×3) holds the nominal rows
``h_i = C_SB a_i``; for a triad given by ``q_BG`` it is ``C_GS``.

Derived quantities (``../shared/interface.md``, "The model that is calibrated"):

- an orthogonal triad (N = 3 and ``nominal_M`` orthonormal, whether the data gave it as
  ``wx, wy, wz`` with ``q_BG`` or as ``w1 … w3`` with ``gyro_axes_B``: both give the same
  ``nominal_M = C_GS`` and the same numbers): from ``E = M C_SG − I``, ``δK = −diag(E)``,
  ``δΨ = E − diag(E)`` (zero diagonal), ``scale_factor_error`` and ``misalignment``;
- any other unit (N ≠ 3, or three skewed gyros): per gyro, ``scale_factor_error[i] = 1 −
  |m_i|`` and ``axis_error[i] = [u_i · m̂_i, v_i · m̂_i]`` (:func:`per_gyro_errors`), their σ by
  linear propagation of the covariance; no ``misalignment``.

A method returns one result; a method made of sub-steps (the seed paper's observer,
accumulated error, scale factor, geometric method) keeps them in ``steps``, each a result
of its own. :meth:`CalibrationResult.correct` applies the calibration to measured rates;
:meth:`CalibrationResult.to_dict` is the ``calibration.json`` document of this one method.
With several tracker heads ``star_heads`` holds each further head's relative alignment and
its σ; with an estimated latency ``star_latency_s`` and its σ.
"""

from dataclasses import dataclass, field

import numpy as np

from orbcal.sensors.correction import correct_unit

__all__ = ["CalibrationResult", "error_to_matrix_jacobian", "per_gyro_errors", "is_triad"]


def error_to_matrix_jacobian(C_GS):
    """``d vec(M) / d vec(E)`` for ``M = (I + E) C_GS`` (row-major vec): ``I ⊗ C_GSᵀ``."""
    return np.kron(np.eye(3), np.asarray(C_GS, float).T)


def is_triad(nominal_M, tol=1e-9) -> bool:
    """True for an orthogonal triad: ``nominal_M`` 3x3 with orthonormal rows (a rotation or a
    reflection-free DCM ``C_GS``), whichever way the data declared it."""
    H = np.asarray(nominal_M, float)
    return H.shape == (3, 3) and bool(np.max(np.abs(H @ H.T - np.eye(3))) < tol)


def per_gyro_errors(M, nominal_M, cov_M=None):
    """The contract's per-gyro errors of ``M`` against the nominal rows, with their σ.

    The values are :func:`orbcal.calibration.gyro_unit.per_gyro_errors` (the contract's
    definitions, once); this adds their σ.

    Parameters
    ----------
    M : array_like, shape (N, 3)
        Gyro matrix (row i: gyro i's axis in S times its scale).
    nominal_M : array_like, shape (N, 3)
        Nominal rows ``h_i`` (unit vectors in S).
    cov_M : array_like, shape (3N, 3N), optional
        Covariance of ``vec M`` (row-major).

    Returns
    -------
    scale : ndarray (N,)
        ``1 − |m_i|`` (dimensionless).
    axis : ndarray (N, 2)
        ``[u_i · m̂_i, v_i · m̂_i]`` (rad).
    scale_sigma, axis_sigma : ndarray (N,), (N, 2) or None
        Their 1σ by linear propagation (``d|m|/dm = m̂ᵀ``, ``d(u·m̂)/dm = uᵀ(I − m̂m̂ᵀ)/|m|``);
        None without ``cov_M``.
    """
    from orbcal.calibration.gyro_unit import axis_basis
    from orbcal.calibration.gyro_unit import per_gyro_errors as _values

    M = np.asarray(M, float)
    scale, axis = _values(M, nominal_M)
    U, Vb, _ = axis_basis(nominal_M)
    N = M.shape[0]
    Jac = np.zeros((3 * N, 3 * N))  # d[scale_i, axis_i0, axis_i1] / d m_i, block-diagonal
    for i in range(N):
        m = M[i]
        r = np.linalg.norm(m)
        mh = m / r
        Pm = (np.eye(3) - np.outer(mh, mh)) / r
        Jac[3 * i, 3 * i:3 * i + 3] = -mh
        Jac[3 * i + 1, 3 * i:3 * i + 3] = U[i] @ Pm
        Jac[3 * i + 2, 3 * i:3 * i + 3] = Vb[i] @ Pm
    if cov_M is None:
        return scale, axis, None, None
    s = np.sqrt(np.maximum(np.diag(Jac @ np.asarray(cov_M, float) @ Jac.T), 0.0)).reshape(N, 3)
    return scale, axis, s[:, 0].copy(), s[:, 1:].copy()


@dataclass
class CalibrationResult:
    """One method's estimate.

    Attributes
    ----------
    method : str
        ``"paper"``, ``"batch"``, ``"ekf"``, or a sub-method name (``"observer"``, ...).
    bias_G : ndarray, shape (N,)
        Zero drift ``b`` (rad/s), one value a gyro channel (G x, y, z for a triad).
    M : ndarray, shape (N, 3)
        The gyro matrix, ``ω*_G = M ω_S + b``.
    covariance : ndarray, shape (4N, 4N)
        Of ``[b, vec(M)]`` (12x12 for a triad); large (not infinite) where the data cannot tell.
    C_GS : ndarray, shape (3, 3), or None
        The nominal mounting the derived quantities refer to (a triad); None for a unit that
        is no triad (then ``nominal_M``).
    warnings : list of str
        What the user must know (unobservable parameters, rejected samples, ...).
    diagnostics : dict
        Method-specific histories for the report (not part of the contract).
    steps : dict of str to CalibrationResult
        The method's sub-steps by name, in the order they ran (empty for a one-step
        method); the paper's are ``observer``, ``accumulated``, ``scale_factor``,
        ``geometric``.
    data : dict or None
        The contract's ``data`` block of the dataset this result came from (sample counts,
        span in s, rejected samples), set by :func:`orbcal.calibrate`; None if unknown.
    nominal_M : ndarray, shape (N, 3), or None
        Nominal rows ``h_i`` in S; None: ``C_GS`` (a triad).
    star_heads : dict
        ``{"<id>": {"relative_alignment_error": [3] rad, "relative_alignment_error_sigma":
        [3], "star_samples": n}}`` for each further head (the contract's block); the
        reference head may appear with its ``star_samples`` only.
    star_latency_s, star_latency_s_sigma : float or None
        The estimated tracker latency τ (s) and its 1σ, when estimated.
    """

    method: str
    bias_G: np.ndarray
    M: np.ndarray
    covariance: np.ndarray
    C_GS: np.ndarray | None
    warnings: list = field(default_factory=list)
    diagnostics: dict = field(default_factory=dict)
    steps: dict = field(default_factory=dict)
    data: dict | None = None
    nominal_M: np.ndarray | None = None
    star_heads: dict = field(default_factory=dict)
    star_latency_s: float | None = None
    star_latency_s_sigma: float | None = None

    def __post_init__(self):
        if self.nominal_M is None and self.C_GS is not None:
            self.nominal_M = np.asarray(self.C_GS, float)
        if self.C_GS is None and self.nominal_M is not None and is_triad(self.nominal_M):
            self.C_GS = np.asarray(self.nominal_M, float)

    @classmethod
    def from_error_matrix(cls, method, bias_G, E, cov_bE, C_GS, **kw):
        """Build from ``b`` and ``E = M C_SG − I`` with the covariance of ``[b, vec(E)]``."""
        C_GS = np.asarray(C_GS, float)
        J = np.eye(12)
        J[3:, 3:] = error_to_matrix_jacobian(C_GS)
        M = (np.eye(3) + np.asarray(E, float)) @ C_GS
        return cls(method, np.asarray(bias_G, float), M, J @ cov_bE @ J.T, C_GS, **kw)

    # the unit ------------------------------------------------------------------------
    @property
    def n_gyros(self) -> int:
        """N, the number of gyro channels (rows of ``M``)."""
        return int(np.asarray(self.M).shape[0])

    @property
    def triad(self) -> bool:
        """True when the derived quantities are the triad's (``δK``, ``δΨ`` from ``E``):
        N = 3 and an orthonormal nominal (:func:`is_triad`)."""
        return self.nominal_M is not None and is_triad(self.nominal_M)

    # derived quantities -------------------------------------------------------------
    @property
    def E(self):
        """``E = M C_SG − I`` (3x3): ``−δK`` on the diagonal, ``δΨ`` off it (a triad only)."""
        self._need_triad("E")
        return self.M @ self.C_GS.T - np.eye(3)

    def _need_triad(self, name):
        if not self.triad:
            raise AttributeError(f"{name}: defined for an orthogonal triad only; this unit has "
                                 f"{self.n_gyros} gyros (use scale_factor_error and axis_error)")

    def _cov_bE(self):
        J = np.eye(12)
        J[3:, 3:] = np.linalg.inv(error_to_matrix_jacobian(self.C_GS))
        return J @ self.covariance @ J.T

    def _per_gyro(self):
        N = self.n_gyros
        return per_gyro_errors(self.M, self.nominal_M, np.asarray(self.covariance, float)[N:, N:])

    @property
    def bias_sigma(self):
        """1σ of ``bias_G``, ndarray (N,), rad/s."""
        return np.sqrt(np.diag(self.covariance)[:self.n_gyros])

    @property
    def M_sigma(self):
        """1σ of each element of ``M``, ndarray (N, 3), dimensionless."""
        return np.sqrt(np.diag(self.covariance)[self.n_gyros:]).reshape(self.n_gyros, 3)

    @property
    def scale_factor_error(self):
        """Triad: ``δK = −diag(E)``, ndarray (3,); other units: ``1 − |m_i|``, ndarray (N,)."""
        if not self.triad:
            return self._per_gyro()[0]
        return -np.diag(self.E)

    @property
    def axis_error(self):
        """Per gyro ``[u_i · m̂_i, v_i · m̂_i]`` (rad), ndarray (N, 2) (:func:`per_gyro_errors`);
        defined for every unit (a triad reports ``misalignment`` instead in the file)."""
        return self._per_gyro()[1]

    @property
    def axis_error_sigma(self):
        """1σ of ``axis_error``, ndarray (N, 2), rad."""
        return self._per_gyro()[3]

    @property
    def misalignment(self):
        """``δΨ``: the off-diagonal of ``E`` (zero diagonal), ndarray (3, 3), rad (a triad only)."""
        E = self.E
        return E - np.diag(np.diag(E))

    @property
    def E_sigma(self):
        """1σ of each element of ``E``, ndarray (3, 3) (a triad only)."""
        self._need_triad("E_sigma")
        return np.sqrt(np.diag(self._cov_bE())[3:]).reshape(3, 3)

    @property
    def scale_factor_error_sigma(self):
        """1σ of ``scale_factor_error``, ndarray (3,) or (N,)."""
        if not self.triad:
            return self._per_gyro()[2]
        return np.diag(self.E_sigma).copy()

    @property
    def misalignment_sigma(self):
        """1σ of ``misalignment``, ndarray (3, 3), rad (zero diagonal; a triad only)."""
        s = self.E_sigma
        return s - np.diag(np.diag(s))

    # applying and exporting ----------------------------------------------------------
    def correct(self, omega_G):
        """The calibration applied to measured rates: ``ω_S = M⁺ (ω*_G − b)``.

        For a triad this is :func:`orbcal.sensors.correction.correct_rates` with ``M⁻¹``.
        ``M⁺`` is the least-squares inverse (``M⁻¹`` for a triad; for a unit of N > 3 gyros
        the unweighted least-squares rate from every channel). In a row where some
        channels are NaN (missing), the rate is the least-squares fit of the others; it is
        NaN when those cannot determine the three rate components.

        Parameters
        ----------
        omega_G : array_like, shape (n, N) or (N,)
            Measured rates, rad/s, one column a gyro channel (for a triad, G x, y, z); N is
            the number of rows of ``M``.

        Returns
        -------
        ndarray, shape (n, 3) or (3,)
            The angular velocity ``ω_S`` resolved in the star-tracker frame S, rad/s.

        Raises
        ------
        ValueError
            If ``omega_G`` is not of shape (n, N) or (N,).
        """
        M = np.asarray(self.M, float)
        n_ch = M.shape[0]
        w = np.asarray(omega_G, dtype=float)
        if w.ndim not in (1, 2) or w.shape[-1] != n_ch:
            raise ValueError(f"Expected omega_G to have shape (n, {n_ch}) or ({n_ch},), got {w.shape}")
        return correct_unit(w, self.bias_G, M)

    def to_dict(self) -> dict:
        """The ``calibration.json`` document of this one method (JSON-ready).

        The value keys (``gyro_bias`` rad/s in G, ``gyro_matrix``, ``scale_factor_error``,
        ``misalignment`` rad, each with its ``*_sigma``), ``method``, ``per_method`` with
        this method alone (its steps nested under ``steps``), ``data`` (when known), and
        ``C_GS``, ``warnings`` (:func:`orbcal.calibration.io.calibration_document`).
        """
        from orbcal.calibration.io import calibration_document

        return calibration_document({self.method: self}, self.method, self.data)

    def to_contract(self) -> dict:
        """The value keys of ``calibration.json`` (without ``method``/``per_method``/``data``):
        a triad's as always; another unit's per-gyro keys (``axis_error``, no
        ``misalignment``); ``star_heads`` and ``star_latency_s`` when there are."""
        out = {
            "gyro_bias": np.asarray(self.bias_G, float).tolist(),
            "gyro_bias_sigma": self.bias_sigma.tolist(),
            "gyro_matrix": np.asarray(self.M, float).tolist(),
            "gyro_matrix_sigma": self.M_sigma.tolist(),
        }
        if self.triad:
            out.update({
                "scale_factor_error": self.scale_factor_error.tolist(),
                "scale_factor_error_sigma": self.scale_factor_error_sigma.tolist(),
                "misalignment": self.misalignment.tolist(),
                "misalignment_sigma": self.misalignment_sigma.tolist(),
            })
        else:
            sk, ax, sks, axs = self._per_gyro()
            out.update({"scale_factor_error": sk.tolist(), "scale_factor_error_sigma": sks.tolist(),
                        "axis_error": ax.tolist(), "axis_error_sigma": axs.tolist()})
        if self.star_heads:
            out["star_heads"] = {str(k): dict(v) for k, v in self.star_heads.items()}
        if self.star_latency_s is not None:
            out["star_latency_s"] = float(self.star_latency_s)
            out["star_latency_s_sigma"] = (None if self.star_latency_s_sigma is None
                                           else float(self.star_latency_s_sigma))
        return out
