"""Quaternion algebra and kinematics in the contract's convention (Hamilton, scalar first).

``quaternion`` holds the vectorised functions on ``(..., 4)`` arrays; ``kernels`` the
scalar numba kernels that the time loops call.
"""

from orbcal.attitude.quaternion import (
    attitude_error,
    dcm_from_quat,
    qconj,
    qmul,
    qnormalize,
    quat_exp,
    quat_from_dcm,
    quat_log,
    rotate,
    sign_continuous,
    slerp,
    slerp_series,
)

__all__ = [
    "attitude_error", "dcm_from_quat", "quat_exp", "quat_from_dcm", "quat_log", "qconj",
    "qmul", "qnormalize", "rotate", "sign_continuous", "slerp", "slerp_series",
]
