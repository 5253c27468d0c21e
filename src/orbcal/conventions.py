"""The one set of conventions orbcal uses everywhere (``shared/interface.md``).

- Quaternions are Hamilton, scalar first: ``q = [q0, q1, q2, q3]``.
- ``q_XY`` is the orientation of frame Y in frame X: a vector given in Y is
  ``v_X = q_XY ⊗ [0, v_Y] ⊗ conj(q_XY)``; frames compose as ``q_XZ = q_XY ⊗ q_YZ``.
- ``C_XY`` is the direction-cosine matrix of ``q_XY``: ``v_X = C_XY @ v_Y``.
- Kinematics: ``dq_IB/dt = 0.5 q_IB ⊗ [0, ω_B]`` with ``ω_B`` the angular velocity of B
  relative to I, resolved in B (the seed paper's ``Ȧ = 0.5 A∘ω``).
- Frames: I inertial, B body, G gyro unit, S star tracker (boresight +Z of S),
  O orbital, R reference (commanded).
- A small attitude error of ``q_XB`` against a reference ``q_XR`` is the rotation vector
  ``δθ_R = log(conj(q_XR) ⊗ q_XB)``, resolved in R (≈ B): ``q_XB = q_XR ⊗ exp(δθ)``.
- SI inside: seconds, radians, rad/s; non-SI units only at the boundary, in key names.

The gyro model that is calibrated (the contract): ``ω*_G = M ω_S + b + noise``, with
``M = (I − δK + δΨ) C_GS`` and ``C_GS = C_GB C_BS`` the nominal mounting.

These statements are enforced by ``tests/test_conventions.py``.
"""

FRAMES = {
    "I": "inertial (ICRF/J2000)",
    "B": "spacecraft body",
    "G": "gyro unit (rate-sensor) frame",
    "S": "star-tracker frame, boresight +Z",
    "O": "orbital frame",
    "R": "reference (commanded) frame",
}

SCALAR_FIRST = True
HAMILTON = True

__all__ = ["FRAMES", "SCALAR_FIRST", "HAMILTON"]
