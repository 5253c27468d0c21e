"""What became of each star-tracker sample in a joint estimator, and the gate that decides it.

One enumeration for the batch filter, the calibration EKF and their kernels. The kernels are
numba functions, which take plain integers: they use the module constants (``ACCEPTED``, ...),
which are the enumeration's values; Python code compares with :class:`StarStatus`.
:func:`gate_outcome`: the two calibration EKFs' bookkeeping of a gated sample.
"""

from enum import IntEnum

from orbcal._jit import jit

__all__ = ["StarStatus", "UNUSED", "ACCEPTED", "REJECTED", "INIT", "SCREENED", "GATE_NIS", "gate_outcome"]

GATE_NIS = 30.0  # chi-square, 3 dof: false-alarm probability 1.4e-6 per sample


class StarStatus(IntEnum):
    """Status of one star sample (stored as int8 in the estimators' ``status`` arrays)."""

    UNUSED = 0  #: outside the gyro coverage (or after the last gyro sample)
    ACCEPTED = 1  #: passed the gate and updated the state
    REJECTED = 2  #: failed the chi-square gate (the batch: also a sample skipped by its pre-screen)
    INIT = 3  #: the attitude was (re)started from this sample
    SCREENED = 4  #: removed by the EKF's pre-screen before the filter


UNUSED = int(StarStatus.UNUSED)
ACCEPTED = int(StarStatus.ACCEPTED)
REJECTED = int(StarStatus.REJECTED)
INIT = int(StarStatus.INIT)
SCREENED = int(StarStatus.SCREENED)


@jit
def gate_outcome(status, nis_out, j, nis, j_init, n_acc, n_rej, n_reinit):
    """Record star sample ``j``'s gate outcome in a calibration EKF's time loop.

    ``nis``: the sample's NIS, negative (−NIS, or −inf) when it failed the gate; ``status`` (Ns,)
    and ``nis_out`` (Ns,) get ``j``'s status and NIS (> 0). ``n_acc`` samples were accepted since
    the attitude was (re)started at ``j_init``, the last ``n_rej`` were rejected in a row. After 5
    rejections in a row with nothing accepted since the start (the start is marked rejected too)
    or 50 after some, the attitude is lost: ``status[j] = INIT`` and the caller restarts there,
    from the prior when fewer than 100 samples were accepted since the last start. Returns
    ``(n_acc, n_rej, n_reinit, to_prior)``: the counters after ``j`` (``n_reinit`` counts the
    restarts after an accepted sample) and whether the restart goes back to the prior.
    """
    if nis < 0.0:
        status[j] = REJECTED
        nis_out[j] = -nis
        n_rej += 1
        if n_rej < (5 if n_acc == 0 else 50):
            return n_acc, n_rej, n_reinit, False
        if n_acc == 0:
            status[j_init] = REJECTED
        else:
            n_reinit += 1
        status[j] = INIT
        return 0, 0, n_reinit, n_acc < 100
    status[j] = ACCEPTED
    nis_out[j] = nis
    return n_acc + 1, 0, n_reinit, False
