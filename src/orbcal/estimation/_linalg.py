"""Small dense algebra the filters share (numba): the 3x3 innovation covariance."""

from orbcal._jit import jit

__all__ = ["sym3_inverse", "sym3_quadratic"]


@jit
def sym3_inverse(s00, s11, s22, s01, s02, s12):
    """Inverse of the symmetric 3x3 ``S`` by cofactors.

    Returns ``(ok, i00, i01, i02, i11, i12, i22)``; ``ok`` is False (and the rest zeros)
    unless ``S`` is positive definite enough to invert (``det > 0`` and ``s00 > 0``).
    """
    c00 = s11 * s22 - s12 * s12
    c01 = s02 * s12 - s01 * s22
    c02 = s01 * s12 - s02 * s11
    det = s00 * c00 + s01 * c01 + s02 * c02
    if not (det > 0.0 and s00 > 0.0):
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    return (True, c00 / det, c01 / det, c02 / det, (s00 * s22 - s02 * s02) / det,
            (s01 * s02 - s00 * s12) / det, (s00 * s11 - s01 * s01) / det)


@jit
def sym3_quadratic(i00, i01, i02, i11, i12, i22, v):
    """``vᵀ S⁻¹ v`` for the symmetric ``S⁻¹`` given by its upper triangle (the NIS)."""
    return (v[0] * (i00 * v[0] + i01 * v[1] + i02 * v[2])
            + v[1] * (i01 * v[0] + i11 * v[1] + i12 * v[2])
            + v[2] * (i02 * v[0] + i12 * v[1] + i22 * v[2]))
