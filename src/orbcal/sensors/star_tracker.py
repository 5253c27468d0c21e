"""The star tracker (paper eqs. 2, 4) as numba functions the simulation kernel calls.

``q_IS = q_IB ⊗ q_BS' ⊗ exp(δξ)`` (``q_BS'`` the actual mounting, ``δξ`` the random error in
S); no fix when the boresight (+Z of S) is within the Sun exclusion angle, within the
Earth's limb plus a margin, or the body rate exceeds the tracker's limit.
"""

import math

from orbcal._jit import jit
from orbcal.attitude.kernels import qmul_into, qpropagate_inplace

__all__ = ["star_sample_into", "star_fix_valid"]


@jit
def star_sample_into(q_IB, q_BS_act, noise_S, out):
    """``out = q_IB ⊗ q_BS' ⊗ exp(δξ)`` (4,)."""
    qmul_into(q_IB, q_BS_act, out)
    qpropagate_inplace(out, noise_S)


@jit
def star_fix_valid(q_IS, omega_B, sun_I, r_I, cos_sun_excl, cos_earth_excl, max_rate):
    """Whether the tracker has a fix: boresight clear of the Sun and the Earth, rate in range.

    ``r_I`` is the unit position (the Earth's centre is at ``−r_I``); the cosines are of the
    exclusion half-angles (> 1 disables the check).
    """
    bx = 2.0 * (q_IS[1] * q_IS[3] + q_IS[0] * q_IS[2])  # C_IS e_z
    by = 2.0 * (q_IS[2] * q_IS[3] - q_IS[0] * q_IS[1])
    bz = 1.0 - 2.0 * (q_IS[1] * q_IS[1] + q_IS[2] * q_IS[2])
    if bx * sun_I[0] + by * sun_I[1] + bz * sun_I[2] > cos_sun_excl:
        return False
    if -(bx * r_I[0] + by * r_I[1] + bz * r_I[2]) > cos_earth_excl:
        return False
    return math.sqrt(omega_B[0] ** 2 + omega_B[1] ** 2 + omega_B[2] ** 2) <= max_rate
