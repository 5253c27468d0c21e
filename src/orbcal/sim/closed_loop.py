"""The paper's closed-loop experiment: slew and hold, without and with compensation.

Flown twice on the same scenario and noise seed:

- ``uncompensated``: the controller uses the raw gyro rate and the star-tracker attitude,
  propagated with the raw gyro between star-tracker samples;
- ``compensated``: the controller uses the onboard Kalman filter (MEKF, attitude and residual
  bias, with a torque-model rate filter) fed with the calibrated gyro ``M⁻¹(ω* − b)``, the
  calibration coming from a preceding calibration run (not from the truth); with several
  tracker heads it also applies their estimated relative alignments, and an estimated
  latency replaces the stated one.

Metrics over the hold after the slew, truth against command. The pointing error is that of
the body frame as the star tracker realises it (``q_IS,true ⊗ conj(q_BS nominal)``): the
star tracker's own mounting error is invisible to any gyro-versus-star-tracker calibration,
so it is left out of both runs alike (``pointing_error_abs_*`` keeps it in, for reference).
Settling time: from the start of the hold until the pointing error's running RMS over the
trailing ``settle_window_s`` (5 s) stays within the pointing tolerance ``settle_band_arcsec``
(60″, a typical Earth-observation requirement; scenario ``[closed_loop]``); a run that is
still outside at the end of the hold reports the whole hold and ``"settled": false``.
"""

import numpy as np

from orbcal.attitude.quaternion import attitude_error, qconj, qmul
from orbcal.calibration.result import CalibrationResult
from orbcal.scenario.builder import SimParams, build_params
from orbcal.sim.simulator import OnboardCorrection, SimResult, simulate
from orbcal.units import ARCSEC

__all__ = ["experiment_params", "run_closed_loop", "hold_metrics", "error_series"]



def experiment_params(params: SimParams) -> SimParams:
    """The scenario's satellite flying its ``closed_loop`` slew-and-hold sequence."""
    sc = params.scenario
    cl = sc.closed_loop
    seq = [
        {"type": "hold", "duration_s": cl.hold_before_s, "label": "hold before the slew"},
        {"type": "slew", "axis_B": cl.axis_B, "angle_deg": cl.angle_deg, "rate_deg_s": cl.rate_deg_s,
         "accel_deg_s2": cl.accel_deg_s2, "hold_after_s": cl.hold_s, "label": "slew and hold"},
    ]
    from orbcal.scenario.schema import Scenario

    data = sc.model_dump()
    data["manoeuvres"] = seq
    data["simulation"]["duration_s"] = None
    return build_params(Scenario.model_validate(data))


def error_series(r: SimResult) -> dict:
    """The error histories of a run (N,) at its gyro times: ``pointing_error_rad`` (the body
    frame as the star tracker realises it, ``q_IB ⊗ q_BS,actual ⊗ conj(q_BS)``, against the
    command), ``pointing_error_abs_rad`` (the true body frame against the command),
    ``knowledge_error_rad`` (the onboard estimate against the star tracker's body frame),
    ``rate_error_rad_s`` (true minus commanded body rate)."""
    p = r.params
    q_IB_st = qmul(r.q_IB, qmul(p.q_BS_actual, qconj(p.q_BS)))
    return {
        "pointing_error_rad": np.linalg.norm(attitude_error(r.q_IR, q_IB_st), axis=1),
        "pointing_error_abs_rad": np.linalg.norm(attitude_error(r.q_IR, r.q_IB), axis=1),
        "knowledge_error_rad": np.linalg.norm(attitude_error(q_IB_st, r.q_IB_est), axis=1),
        "rate_error_rad_s": np.linalg.norm(r.omega_B - r.omega_R_B, axis=1),
    }


def hold_metrics(r: SimResult) -> dict:
    """The contract's metrics over the final hold of a slew-and-hold run."""
    p = r.params
    t_hold = float(r.segments.t0[-1])
    hold = r.t_gyro >= t_hold
    errs = error_series(r)
    e = errs["pointing_error_rad"][hold]
    e_abs = errs["pointing_error_abs_rad"][hold]
    we = errs["rate_error_rad_s"][hold]
    t = r.t_gyro[hold]
    cl = p.scenario.closed_loop
    band = cl.settle_band_arcsec * ARCSEC
    n_win = max(1, int(round(cl.settle_window_s * p.gyro_hz)))
    # the running RMS over the trailing window, reaching back into the slew
    e_all = errs["pointing_error_rad"]
    c = np.concatenate([[0.0], np.cumsum(e_all**2)])
    k = np.arange(e_all.size)
    lo = np.maximum(0, k - n_win + 1)
    run_rms = np.sqrt((c[k + 1] - c[lo]) / (k + 1 - lo))[hold]
    outside = np.nonzero(run_rms > band)[0]
    settled = not (outside.size and outside[-1] == run_rms.size - 1)
    if not outside.size:
        settle = 0.0
    elif settled:
        settle = float(t[outside[-1] + 1] - t_hold)
    else:
        settle = float(t[-1] - t_hold)  # never within the band: the whole hold
    return {
        "pointing_error_rms_rad": float(np.sqrt(np.mean(e**2))),
        "pointing_error_max_rad": float(e.max()),
        "rate_error_rms_rad_s": float(np.sqrt(np.mean(we**2))),
        "settling_time_s": settle,
        "settled": bool(settled),
        "settling_band_rad": float(band),
        "pointing_error_abs_rms_rad": float(np.sqrt(np.mean(e_abs**2))),
    }


def run_closed_loop(params: SimParams, calibration: CalibrationResult, *, seed: int | None = None):
    """Fly the experiment both ways; returns ``(closed_loop_dict, {"uncompensated": SimResult,
    "compensated": SimResult})``. ``params`` is the calibration scenario's (its satellite)."""
    exp = experiment_params(params)
    raw = simulate(exp, seed=seed, knowledge="sensors", correction=OnboardCorrection.raw(exp))
    corr = OnboardCorrection.from_calibration(exp, calibration)
    comp = simulate(exp, seed=seed, knowledge="kalman", correction=corr)
    mu, mc = hold_metrics(raw), hold_metrics(comp)
    def ratio(a, b):  # None (JSON null) where undefined: a perfect compensated run
        return a / b if b > 0 else None

    result = {
        "uncompensated": mu,
        "compensated": mc,
        "improvement": {
            "pointing": ratio(mu["pointing_error_rms_rad"], mc["pointing_error_rms_rad"]),
            "rate": ratio(mu["rate_error_rms_rad_s"], mc["rate_error_rms_rad_s"]),
        },
        "calibration_method": calibration.method,
        "seed": raw.seed,
        "experiment": exp.scenario.closed_loop.model_dump(),
    }
    return result, {"uncompensated": raw, "compensated": comp}
