"""Numba kernels for the unit batch's work around its filter kernel (:mod:`~orbcal.calibration.joint.unit`,
:mod:`~orbcal.calibration.joint.unit_batch`).

Each is the arithmetic of the vectorised numpy code it replaces, in the same order, so that the
numbers are the same bit for bit: the star samples taken to the reference head's frame with
continuous signs (``sign_continuous(qmul(q_meas, qconj(q_SS[head])))``), the pre-screen's
star-against-gyro rotations (chains of ``qmul``/``qconj``) and the channel-pattern code of
:func:`~orbcal.calibration.joint.unit.unique_rows`.
"""

import numpy as np

from orbcal._jit import jit
from orbcal.attitude.kernels import qconj_into, qmul_into

__all__ = ["head_measurements", "star_against_gyro", "unique_rows", "head_measurements_into", "star_against_gyro_into",
           "row_codes"]


@jit
def head_measurements_into(q_meas, head, q_SS, out):
    """``out = sign_continuous(q_meas ⊗ conj(q_SS[head]))``: each star sample (Ns, 4) of its head
    taken to the reference head's frame S (``q_SS`` (K, 4)), signs flipped so that consecutive
    rows have a dot product >= 0 (the sign test on the unflipped products, as ``sign_continuous``)."""
    K = q_SS.shape[0]
    conj = np.empty((K, 4))
    for k in range(K):
        qconj_into(q_SS[k], conj[k])
    u = np.empty(4)
    prev = np.empty(4)
    s = 1.0
    for i in range(q_meas.shape[0]):
        qmul_into(q_meas[i], conj[head[i]], u)
        if i > 0:
            d = u[0] * prev[0] + u[1] * prev[1] + u[2] * prev[2] + u[3] * prev[3]
            if d < 0.0:
                s = -s
        for c in range(4):
            prev[c] = u[c]
            out[i, c] = u[c] * s


@jit
def star_against_gyro_into(Pi, qm, ia, ib, ja, jb, out):
    """``out[t] = conj(conj(Π[ia]) ⊗ Π[ib]) ⊗ (conj(q_m[ja]) ⊗ q_m[jb])`` (n, 4): the star-to-star
    rotation between two samples against the gyro's (``Π`` the gyro-only chain, ``q_m`` the stars)."""
    c = np.empty(4)
    D = np.empty(4)
    E = np.empty(4)
    for t in range(ia.shape[0]):
        qconj_into(Pi[ia[t]], c)
        qmul_into(c, Pi[ib[t]], D)
        qconj_into(qm[ja[t]], c)
        qmul_into(c, qm[jb[t]], E)
        qconj_into(D, c)
        qmul_into(c, E, out[t])


@jit
def row_codes(ok, code):
    """``code[i] = Σ_c ok[i, c] 2^c`` (the bit code of each row of the bool array ``ok`` (n, N))."""
    for i in range(ok.shape[0]):
        v = 0
        for c in range(ok.shape[1]):
            if ok[i, c]:
                v += 1 << c
        code[i] = v


def head_measurements(um, q_SS):
    """The star samples in the reference head's frame S, signs continuous (Ns, 4):
    ``sign_continuous(qmul(um.q_meas, qconj(q_SS[um.head])))`` in one loop, the same numbers."""
    out = np.empty((um.t_s.size, 4))
    head_measurements_into(np.ascontiguousarray(um.q_meas, float), np.ascontiguousarray(um.head, np.int64),
                           np.ascontiguousarray(q_SS, float), out)
    return out


def star_against_gyro(Pi, qm, ia, ib, ja, jb):
    """``qmul(qconj(qmul(qconj(Π[ia]), Π[ib])), qmul(qconj(q_m[ja]), q_m[jb]))`` (n, 4) in one loop,
    the same numbers (:func:`star_against_gyro_into`)."""
    out = np.empty((len(ia), 4))
    star_against_gyro_into(np.ascontiguousarray(Pi, float), np.ascontiguousarray(qm, float),
                           *(np.ascontiguousarray(i, np.int64) for i in (ia, ib, ja, jb)), out)
    return out


_TABLE_BITS = 16  # up to this many channels unique_rows looks the codes up in a table


def unique_rows(ok):
    """``(patterns, index)``: the distinct rows of the bool array ``ok`` (n, N) and each row's
    pattern (n,) (a bit code per row: ``np.unique(axis=0)`` sorts whole rows, 20x slower)."""
    ok = np.asarray(ok, bool)
    code = np.empty(ok.shape[0], np.int64)
    row_codes(np.ascontiguousarray(ok), code)
    if code.size and np.all(code == code[0]):
        return ok[:1].copy(), np.zeros(code.size, np.int64)
    if ok.shape[1] <= _TABLE_BITS:  # np.unique's sorted values and inverse from a table of the 2^N codes, no sort
        seen = np.zeros(1 << ok.shape[1], bool)
        seen[code] = True
        vals = np.flatnonzero(seen)
        lut = np.zeros(seen.size, np.int64)
        lut[vals] = np.arange(vals.size)
        inv = lut[code]
    else:
        vals, inv = np.unique(code, return_inverse=True)
    patterns = ((vals[:, None] >> np.arange(ok.shape[1])) & 1).astype(bool)
    return patterns, inv.ravel().astype(np.int64)
