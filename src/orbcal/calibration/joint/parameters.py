"""The 12 gyro parameters ``p = [b (3), vec M (9, row-major)]`` of the joint estimators:
their names, the documented prior, and the one rule that marks a parameter undetermined.

The rule (``docs/batch.md``, "What the data can determine"). With the prior
``b ~ N(0, PRIOR_SIGMA_B²)``, ``M ~ N(C_GS, PRIOR_SIGMA_M²)`` per element (σ₀, 12 values), a
parameter is **undetermined** when its posterior σ (data and prior) is above
``PRIOR_LIMITED`` (0.1) of its prior σ: the data shrink its uncertainty by less than a factor
of ten. For an estimator the posterior σ is its own (its covariance holds the prior); for
the Cramér-Rao bound, whose information ``J`` holds no prior, it is the σ of
``(J + diag σ₀⁻²)⁻¹``, computed prior-whitened as ``σ₀ (I + σ₀ J σ₀)⁻¹ σ₀``
(:func:`posterior_sigma`).

Why this rule and not "zero information": whether a direction of ``J`` is *exactly* zero
depends on rounding (a rotation about x carries a few 1e-9 of the prior's information about
the y column, or none, as the BLAS and the CPU round it). The rule's ratio ``σ/σ₀`` is a
continuous function of ``J`` that rounding moves by about 1e-9; what the data determine sits
at ratios below 1e-2, what they do not near 1, orders of magnitude either side of 0.1.

Between the Gauss-Newton passes of the unit batch an undetermined parameter's linearisation
point is held at its prior mean (:func:`hold_undetermined`); its last step is still added to
the reported value. Left to move, it drifted by a fifth of its prior σ in a pass far from the
solution (the failed gyro's ``M[1,2]`` on ``redundant``: 0.2 in the first pass), and through
the least-squares gain it moves the gain every determined parameter is seen through; the
passes then contracted by only 0.1-0.5 each (``docs/batch.md``).
"""

import numpy as np

__all__ = ["PARAMETER_NAMES", "PRIOR_SIGMA_B", "PRIOR_SIGMA_M", "PRIOR_LIMITED", "prior_sigma", "undetermined",
           "posterior_sigma", "hold_undetermined"]

PRIOR_SIGMA_B = 1e-2  # rad/s (≈ 2000 °/h): the bias prior, centred on 0
PRIOR_SIGMA_M = 0.05  # per element of M, centred on the nominal C_GS
PRIOR_LIMITED = 0.1  # posterior σ / prior σ above this: the data do not determine the parameter
PARAMETER_NAMES = tuple(["b_x", "b_y", "b_z"] + [f"M[{i},{j}]" for i in range(3) for j in range(3)])


def prior_sigma(sigma_b=PRIOR_SIGMA_B, sigma_M=PRIOR_SIGMA_M):
    """The prior σ (12,) of ``[b, vec M]``: ``sigma_b`` (rad/s) three times, ``sigma_M`` nine."""
    return np.array([float(sigma_b)] * 3 + [float(sigma_M)] * 9)


def undetermined(sigma, sigma_prior, limit=PRIOR_LIMITED):
    """Mark the parameters the data do not determine (the module's rule).

    Parameters
    ----------
    sigma : array_like, shape (12,)
        Posterior σ of ``[b, vec M]`` (rad/s for ``b``), the prior included.
    sigma_prior : array_like, shape (12,)
        The prior σ that posterior holds (:func:`prior_sigma`).
    limit : float
        The threshold on ``sigma / sigma_prior`` (``PRIOR_LIMITED``).

    Returns
    -------
    ndarray of bool, shape (12,)
        True where ``sigma > limit · sigma_prior`` (or ``sigma`` is not a number).
    """
    sigma = np.asarray(sigma, float)
    return ~(sigma <= limit * np.asarray(sigma_prior, float))


def posterior_sigma(J, sigma_prior):
    """σ (12,) of ``(J + diag σ₀⁻²)⁻¹``: the posterior of the information ``J`` (12x12, in the
    units of ``[b, vec M]``) with the prior ``σ₀ = sigma_prior``, computed prior-whitened
    (``σ₀ (I + σ₀ J σ₀)⁻¹ σ₀``: well conditioned whatever ``J`` is)."""
    d = np.asarray(sigma_prior, float)
    Jw = np.asarray(J, float) * np.outer(d, d)
    Cw = np.linalg.inv(np.eye(d.size) + 0.5 * (Jw + Jw.T))
    return d * np.sqrt(np.maximum(np.diag(Cw), 0.0))


def hold_undetermined(p, p_prior, sigma, sigma_prior):
    """The next pass's linearisation point: ``p`` with every parameter the rule marks
    undetermined (:func:`undetermined` of ``sigma``) set back to its prior mean ``p_prior``
    (all arrays of one shape, in the same units)."""
    p = np.array(p, float)
    weak = undetermined(sigma, sigma_prior)
    p[weak] = np.asarray(p_prior, float)[weak]
    return p
