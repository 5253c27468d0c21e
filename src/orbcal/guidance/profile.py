"""Rest-to-rest single-axis angle profiles: trapezoidal rate (bang-coast-bang acceleration).

A rotation of angle ``Φ`` with rate limit ``ω_max`` and acceleration ``α``: accelerate for
``t_a = ω_p/α``, coast at ``ω_p``, decelerate; when ``Φ < ω_max²/α`` the profile is
triangular with peak ``ω_p = sqrt(Φ α)``. ``θ(t)``, ``θ̇(t)``, ``θ̈(t)`` are exact.
"""

import math

import numpy as np

from orbcal._jit import jit

__all__ = ["trapezoid_timing", "trapezoid_eval", "trapezoid_eval_array"]


@jit
def trapezoid_timing(angle, rate_max, accel):
    """``(t_a, t_c, peak)`` for a profile of ``angle`` (rad, >= 0): ramp time, coast time, peak rate."""
    if angle <= 0.0:
        return 0.0, 0.0, 0.0
    if angle * accel <= rate_max * rate_max:
        t_a = math.sqrt(angle / accel)
        return t_a, 0.0, accel * t_a
    t_a = rate_max / accel
    return t_a, angle / rate_max - t_a, rate_max


@jit
def trapezoid_eval(t, angle, rate_max, accel):
    """``(θ, θ̇, θ̈)`` at time ``t`` since the start of the profile (held at the ends)."""
    t_a, t_c, w = trapezoid_timing(angle, rate_max, accel)
    if angle <= 0.0 or t <= 0.0:
        return 0.0, 0.0, 0.0
    a = w / t_a
    if t < t_a:
        return 0.5 * a * t * t, a * t, a
    th_a = 0.5 * a * t_a * t_a
    if t < t_a + t_c:
        return th_a + w * (t - t_a), w, 0.0
    t_end = 2.0 * t_a + t_c
    if t < t_end:
        r = t_end - t
        return angle - 0.5 * a * r * r, a * r, -a
    return angle, 0.0, 0.0


def trapezoid_eval_array(t, angle, rate_max, accel):
    """Vectorised :func:`trapezoid_eval` over an array of times; returns three arrays."""
    t = np.asarray(t, float)
    out = np.empty((3, t.size))
    for k, tk in enumerate(t.ravel()):
        out[:, k] = trapezoid_eval(tk, angle, rate_max, accel)
    return out[0].reshape(t.shape), out[1].reshape(t.shape), out[2].reshape(t.shape)
