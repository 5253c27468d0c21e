"""Paper-like kinematic datasets for the tests of the paper's methods (open loop, exact truth).

The values are the seed paper's (``shared/paper.md``): MEMS gyro ARW 0.15 °/√h at 10 Hz,
star tracker 5″ cross / 40″ boresight at 5 Hz, b = (1e-4, 2e-4, −1.5e-4) rad/s,
δK = diag(−0.005, −0.002, −0.004), δΨ the paper's matrix; a hold, then +360° and −360°
about x, y and z at 1 °/s with holds: 1.5 h.
"""

import numpy as np

from orbcal.guidance.segments import Manoeuvre
from orbcal.sim.kinematic import kinematic_dataset
from orbcal.units import ARCSEC, DEG, DEG_PER_SQRT_H

B_G = np.array([1e-4, 2e-4, -1.5e-4])
DK = np.array([-0.005, -0.002, -0.004])
DPSI = np.array([[0, 2.5e-3, -3e-3], [-2.5e-3, 0, -2e-3], [3e-3, 2e-3, 0]])
ARW = 0.15 * DEG_PER_SQRT_H
STAR_SIGMA = np.array([5.0, 5.0, 40.0]) * ARCSEC


def paper_manoeuvres(rate=1.0 * DEG, accel=0.1 * DEG, hold=300.0, first_hold=600.0, last_hold=None,
                     axes=((1, 0, 0), (0, 1, 0), (0, 0, 1)), both_ways=True):
    """Hold, then per axis +360° (and −360°) with holds after each turn."""
    man = [Manoeuvre("hold", duration=first_hold)]
    for ax in axes:
        for sgn in ((1, -1) if both_ways else (1,)):
            man.append(Manoeuvre("rotate", axis_B=tuple(ax), angle=sgn * 2 * np.pi, rate_max=rate,
                                 accel=accel, duration=hold))
    if last_hold:
        man.append(Manoeuvre("hold", duration=last_hold))
    return man


def error_matrix(dK=DK, dPsi=DPSI):
    """``E = −δK + δΨ``."""
    return -np.diag(dK) + np.asarray(dPsi, float)


def paper_dataset(seed, *, noise=True, q_BG=(1.0, 0, 0, 0), q_BS=(1.0, 0, 0, 0), q_BS_actual=None,
                  output="rate", manoeuvres=None, state_spec=True, E=None, b_G=B_G, **kw):
    """A paper-like :class:`~orbcal.telemetry.dataset.Dataset` with ``M = (I + E) C_GS``."""
    from orbcal.attitude.quaternion import dcm_from_quat

    C_GS = dcm_from_quat(np.asarray(q_BG, float)).T @ dcm_from_quat(np.asarray(q_BS, float))
    E = error_matrix() if E is None else np.asarray(E, float)
    M = (np.eye(3) + E) @ C_GS
    man = paper_manoeuvres(last_hold=720.0) if manoeuvres is None else manoeuvres
    return kinematic_dataset(man, rng=np.random.default_rng(seed), b_G=b_G, M=M, q_BG=q_BG, q_BS=q_BS,
                             q_BS_actual=q_BS_actual, gyro_hz=kw.pop("gyro_hz", 10.0),
                             star_hz=kw.pop("star_hz", 5.0), arw=ARW if noise else 0.0,
                             star_sigma=STAR_SIGMA if noise else (0, 0, 0), output=output,
                             state_spec=state_spec, **kw)
