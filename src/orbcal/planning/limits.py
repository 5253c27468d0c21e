"""What the spacecraft allows a calibration turn: rotation axes, rate and acceleration limits.

Wheel envelope. The simulator allocates a body torque to the wheels by the minimum-norm
solution ``τ = −W⁺ T`` (:mod:`orbcal.dynamics.wheels`). With zero total angular momentum
the wheels hold ``h = −W⁺ I_B ω_B`` (the body's momentum ``I_B ω_B`` is handed to them) and
the torque a turn needs is ``I_B ω̇_B`` (the gyroscopic terms cancel: ``ω × (I ω + W h) = 0``).
For a turn at rate ``ω`` about the unit axis ``e`` each wheel therefore carries
``|(W⁺ I_B e)_j| ω`` and, while accelerating at ``α``, ``|(W⁺ I_B e)_j| α``. With
``κ(e) = max_j |(W⁺ I_B e)_j|`` (m²·kg):

    ω_max(e) = margin · h_avail / κ(e),     α_max(e) = margin · τ_max / κ(e)

``h_avail`` is ``h_max`` less what the initial wheel momentum can occupy (the stored
momentum rotates in B during the turn: its worst case ``max_j ‖W⁺_j‖ ‖W h₀‖`` plus the
null-space part). The margin (default 0.8) leaves room for the attitude controller's
feedback, the flexible modes and the gravity-gradient torque.

Sensor limits. The rate is also capped at ``star_margin`` (default 0.9) of the star
tracker's ``max_rate`` (above it the tracker gives no fix) and of the gyro's saturation.
"""

import math
from dataclasses import dataclass

import numpy as np

from orbcal.attitude.quaternion import dcm_from_quat
from orbcal.errors import OrbcalInputError

__all__ = ["WHEEL_MARGIN", "STAR_MARGIN", "AxisLimits", "axis_limits", "boresight_B", "calibration_axes", "wheel_lever"]

WHEEL_MARGIN = 0.8
STAR_MARGIN = 0.9


@dataclass(frozen=True)
class AxisLimits:
    """The admissible turn about one body axis (SI) and what limits it.

    Attributes
    ----------
    axis_B : ndarray, shape (3,)
        Unit rotation axis in B.
    rate_max : float
        Largest admissible rate (rad/s).
    accel_max : float
        Largest admissible angular acceleration (rad/s²).
    rate_wheels, rate_star, rate_gyro : float
        The separate caps (rad/s; ``inf`` when absent).
    limited_by : str
        ``"wheels"``, ``"star tracker"``, ``"gyro saturation"`` or ``"user"``.
    """

    axis_B: np.ndarray
    rate_max: float
    accel_max: float
    rate_wheels: float
    rate_star: float
    rate_gyro: float
    limited_by: str


def _available_momentum(params):
    """``h_max`` less the worst-case share of the initial wheel momentum (N·m·s)."""
    h0 = np.asarray(params.h0, float)
    if not np.any(h0):
        return float(params.h_max)
    W, Wp = params.W, params.Wpinv
    H0 = np.linalg.norm(W @ h0)
    null = h0 - Wp @ (W @ h0)
    return float(params.h_max - np.max(np.linalg.norm(Wp, axis=1)) * H0 - np.max(np.abs(null)))


def wheel_lever(params, axis_B):
    """``κ(e) = max_j |(W⁺ I_B e)_j|`` (kg·m²): wheel momentum per unit rate about ``e``."""
    e = np.asarray(axis_B, float)
    e = e / np.linalg.norm(e)
    return float(np.max(np.abs(params.Wpinv @ (params.I_B @ e))))


def axis_limits(params, axis_B, *, rate_cap=None, accel_cap=None, margin=WHEEL_MARGIN,
                star_margin=STAR_MARGIN) -> AxisLimits:
    """Largest rate and acceleration of a turn about ``axis_B`` (module docstring).

    Parameters
    ----------
    params : SimParams
        The spacecraft (``I_B``, ``W``, ``Wpinv``, ``h_max``, ``tau_max``, ``h0``) and sensors
        (``max_rate``, ``sat``).
    axis_B : array_like, shape (3,)
        Rotation axis in B (normalised here).
    rate_cap, accel_cap : float, optional
        User caps (rad/s, rad/s²).
    margin, star_margin : float
        Fractions of the wheel envelope and of the sensor rate limits that may be used.
    """
    e = np.asarray(axis_B, float)
    e = e / np.linalg.norm(e)
    kappa = wheel_lever(params, e)
    h_avail = _available_momentum(params)
    if h_avail <= 0:
        raise OrbcalInputError("wheels.initial_momentum_N_m_s: the stored momentum leaves no room for a turn")
    caps = {
        "wheels": margin * h_avail / kappa,
        "star tracker": star_margin * params.max_rate if params.max_rate < 1e6 else math.inf,
        "gyro saturation": star_margin * params.sat if params.sat > 0 else math.inf,
        "user": rate_cap if rate_cap is not None else math.inf,
    }
    limited_by = min(caps, key=caps.get)
    accel = margin * params.tau_max / kappa
    if accel_cap is not None:
        accel = min(accel, accel_cap)
    return AxisLimits(e, caps[limited_by], accel, caps["wheels"], caps["star tracker"], caps["gyro saturation"],
                      limited_by)


def boresight_B(params, boresight=None):
    """The star-tracker boresight in B: ``C_BS e_z`` (nominal ``q_BS``), or ``boresight``
    (normalised) when given; shape (3,)."""
    if boresight is not None:
        b = np.asarray(boresight, float)
        if b.shape != (3,) or not np.all(np.isfinite(b)) or np.linalg.norm(b) < 1e-12:
            raise OrbcalInputError(f"--boresight-B: expected three numbers x,y,z not all zero, got {boresight!r}")
        return b / np.linalg.norm(b)
    return dcm_from_quat(params.q_BS)[:, 2].copy()


def calibration_axes(b_B):
    """Three rotation axes in B, shape (3, 3) rows: two orthogonal to the boresight, then it.

    The first is the body axis least aligned with the boresight, with its boresight part
    removed; the second ``b × a₁``. For ``b = +z`` they are ``x, y, z``.
    """
    b = np.asarray(b_B, float)
    b = b / np.linalg.norm(b)
    k = int(np.argmin(np.abs(b)))
    a1 = np.eye(3)[k] - b[k] * b
    a1 /= np.linalg.norm(a1)
    a2 = np.cross(b, a1)
    # clean round-off so that body axes stay exact in the written plan
    axes = np.array([a1, a2 / np.linalg.norm(a2), b])
    axes[np.abs(axes) < 1e-15] = 0.0
    return axes
