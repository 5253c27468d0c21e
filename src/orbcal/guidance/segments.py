"""Manoeuvre sequences as a table of eigen-axis segments, and the reference they command.

Every segment is a rotation ``q_IR(t) = q_IR0 ⊗ exp(e θ(t))`` about a unit axis ``e``
(fixed in R and in I for the segment) with a trapezoidal profile ``θ(t)``
(:mod:`orbcal.guidance.profile`); a hold is a segment of zero angle. The commanded rate is
``ω_R = e θ̇`` and its derivative ``e θ̈``, both resolved in R.
"""

from dataclasses import dataclass

import numpy as np

from orbcal._jit import jit
from orbcal.attitude.quaternion import qconj, qmul, qnormalize, quat_exp, quat_log
from orbcal.guidance.profile import trapezoid_eval, trapezoid_timing

__all__ = ["Manoeuvre", "SegmentTable", "build_segments", "reference_eval", "reference_series"]


@dataclass(frozen=True)
class Manoeuvre:
    """One step of a sequence (SI).

    kind : ``"hold"``, ``"rotate"`` (by ``angle`` about ``axis_B``, the body axis at the start)
        or ``"slew"`` (eigen-axis, to the absolute attitude ``q_IB_target``).
    duration : for a hold (s); for rotate/slew, extra time held at the end (s).
    """

    kind: str
    duration: float = 0.0
    axis_B: tuple = (1.0, 0.0, 0.0)
    angle: float = 0.0
    rate_max: float = 0.0
    accel: float = 0.0
    q_IB_target: tuple | None = None
    label: str = ""


@dataclass(frozen=True)
class SegmentTable:
    """Arrays of the segments, in time order (all SI). ``kinds``/``labels`` for reports."""

    t0: np.ndarray  # (n,) start time
    T: np.ndarray  # (n,) duration
    q0: np.ndarray  # (n, 4) q_IR at the start
    axis: np.ndarray  # (n, 3) unit axis in R
    angle: np.ndarray  # (n,)
    rate_max: np.ndarray  # (n,)
    accel: np.ndarray  # (n,)
    kinds: tuple
    labels: tuple

    @property
    def t_end(self) -> float:
        return float(self.t0[-1] + self.T[-1]) if len(self.t0) else 0.0

    def __len__(self):
        return len(self.t0)


def _profile_duration(angle, rate_max, accel):
    t_a, t_c, _ = trapezoid_timing(angle, rate_max, accel)
    return 2.0 * t_a + t_c


def build_segments(manoeuvres, q_IB0, *, t_start=0.0, until=None) -> SegmentTable:
    """Lay out ``manoeuvres`` from ``q_IB0`` at ``t_start``; with ``until`` (s), repeat the
    sequence (from wherever it ended) until that time, truncating the last segment.

    A rotate/slew with ``duration > 0`` becomes the rotation followed by a hold.
    """
    manoeuvres = list(manoeuvres)
    if not manoeuvres:
        manoeuvres = [Manoeuvre("hold", duration=until - t_start if until else 0.0)]
    rows = []
    t = float(t_start)
    q = qnormalize(np.asarray(q_IB0, float))
    while True:
        for m in manoeuvres:
            if m.kind == "hold":
                rows.append((t, m.duration, q, np.array([1.0, 0, 0]), 0.0, 0.0, 0.0, "hold", m.label))
                t += m.duration
            else:
                if m.kind == "rotate":
                    axis = np.asarray(m.axis_B, float)
                    axis = axis / np.linalg.norm(axis)
                    angle = float(m.angle)
                    if angle < 0:
                        axis, angle = -axis, -angle
                elif m.kind == "slew":
                    phi = quat_log(qmul(qconj(q), np.asarray(m.q_IB_target, float)))
                    angle = float(np.linalg.norm(phi))
                    axis = phi / angle if angle > 0 else np.array([1.0, 0, 0])
                else:
                    raise ValueError(f"unknown manoeuvre kind {m.kind!r}")
                T = _profile_duration(angle, m.rate_max, m.accel)
                rows.append((t, T, q, axis, angle, m.rate_max, m.accel, m.kind, m.label))
                t += T
                q = qnormalize(qmul(q, quat_exp(axis * angle)))
                if m.kind == "slew":
                    q = qnormalize(np.asarray(m.q_IB_target, float)) * np.sign(np.dot(q, m.q_IB_target) or 1)
                if m.duration > 0:
                    rows.append((t, m.duration, q, np.array([1.0, 0, 0]), 0.0, 0.0, 0.0, "hold", m.label))
                    t += m.duration
            if until is not None and t >= until:
                break
        if until is None or t >= until or t <= t_start:
            break
    if until is not None:
        rows = [r for r in rows if r[0] < until]
        last = rows[-1]
        if last[0] + last[1] > until:  # the simulation ends inside the last segment
            rows[-1] = (last[0], until - last[0]) + tuple(last[2:])
        elif last[0] + last[1] < until:  # pad with a hold to reach `until`
            rows.append((last[0] + last[1], until - last[0] - last[1], q, np.array([1.0, 0, 0]),
                         0.0, 0.0, 0.0, "hold", "pad"))
    cols = list(zip(*rows, strict=True))
    return SegmentTable(
        t0=np.array(cols[0], float), T=np.array(cols[1], float), q0=np.array(cols[2], float),
        axis=np.array(cols[3], float), angle=np.array(cols[4], float),
        rate_max=np.array(cols[5], float), accel=np.array(cols[6], float),
        kinds=tuple(cols[7]), labels=tuple(cols[8]),
    )


@jit
def reference_eval(t, k, t0, T, q0, axis, angle, rate_max, accel, q_IR, omega_R, domega_R):
    """Commanded ``q_IR``, ``ω_R``, ``ω̇_R`` at time ``t`` (written into the out arrays).

    ``k`` is a hint: the segment of the previous call (times increase); returns the segment
    used. Before the first segment the first is used, after the last the last is held.
    """
    n = t0.shape[0]
    while k + 1 < n and t >= t0[k + 1]:
        k += 1
    while k > 0 and t < t0[k]:
        k -= 1
    tau = t - t0[k]
    if tau > T[k]:
        tau = T[k]
    th, thd, thdd = trapezoid_eval(tau, angle[k], rate_max[k], accel[k])
    # q_IR = q0 ⊗ exp(e θ)
    h = 0.5 * th
    c, s = np.cos(h), np.sin(h)
    e0, e1, e2, e3 = c, s * axis[k, 0], s * axis[k, 1], s * axis[k, 2]
    a0, a1, a2, a3 = q0[k, 0], q0[k, 1], q0[k, 2], q0[k, 3]
    q_IR[0] = a0 * e0 - a1 * e1 - a2 * e2 - a3 * e3
    q_IR[1] = a0 * e1 + a1 * e0 + a2 * e3 - a3 * e2
    q_IR[2] = a0 * e2 - a1 * e3 + a2 * e0 + a3 * e1
    q_IR[3] = a0 * e3 + a1 * e2 - a2 * e1 + a3 * e0
    for i in range(3):
        omega_R[i] = axis[k, i] * thd
        domega_R[i] = axis[k, i] * thdd
    return k


def reference_series(table: SegmentTable, t):
    """Vectorised reference: ``q_IR`` (N, 4), ``ω_R`` (N, 3), ``ω̇_R`` (N, 3) at times ``t``."""
    t = np.asarray(t, float)
    q = np.empty((t.size, 4))
    w = np.empty((t.size, 3))
    wd = np.empty((t.size, 3))
    _reference_loop(t, table.t0, table.T, table.q0, table.axis, table.angle, table.rate_max,
                    table.accel, q, w, wd)
    return q, w, wd


@jit
def _reference_loop(t, t0, T, q0, axis, angle, rate_max, accel, q, w, wd):
    k = 0
    for i in range(t.shape[0]):
        k = reference_eval(t[i], k, t0, T, q0, axis, angle, rate_max, accel, q[i], w[i], wd[i])
