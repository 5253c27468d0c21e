"""Write a simulation as a contract dataset folder (telemetry + truth + provenance)."""

import json
from pathlib import Path

import numpy as np

from orbcal.provenance import provenance
from orbcal.sim.simulator import SimResult
from orbcal.telemetry.writer import write_dataset

__all__ = ["write_simulation"]


def write_simulation(result: SimResult, out_dir, *, fmt="csv") -> Path:
    """Write ``gyro``, ``star``, ``meta.json``, ``truth.json``, ``truth`` and ``run.json``.

    Star samples outside the tracker's limits (Sun/Earth exclusion, rate) are written with
    ``valid = 0`` and NaN quaternions. ``meta.json``'s ``gyro_rrw`` is the rate random walk
    that describes the bias's wander: the configured RRW together with the Gauss-Markov bias
    instability's short-term equivalent ``σ √(2/τ)`` (the model an estimator should assume).
    ``truth.csv`` holds the bias history ``bx, by, bz`` when the bias varies, and
    ``m00 … m22`` when ``M`` varies (thermal term).
    """
    out = Path(out_dir)
    p = result.params
    valid = result.star_valid.astype(np.int8)
    q = result.q_IS.copy()
    q[valid == 0] = np.nan
    meta = result.meta()
    data = {"gyro_samples": int(len(result.t_gyro)), "star_samples": int(valid.sum()),
            "span_s": float(result.t_gyro[-1] - result.t_gyro[0]),
            "rejected_gyro_samples": 0, "rejected_star_samples": int((valid == 0).sum())}
    truth = {**result.truth_values(), "data": data}
    table = {"t": result.t_gyro, "q0": result.q_IB[:, 0], "q1": result.q_IB[:, 1], "q2": result.q_IB[:, 2],
             "q3": result.q_IB[:, 3], "wx": result.omega_B[:, 0], "wy": result.omega_B[:, 1],
             "wz": result.omega_B[:, 2]}
    if np.ptp(result.bias_G, axis=0).max() > 0:
        table.update(bx=result.bias_G[:, 0], by=result.bias_G[:, 1], bz=result.bias_G[:, 2])
    if np.ptp(result.M_hist, axis=0).max() > 0:
        table.update({f"m{i}{j}": result.M_hist[:, 3 * i + j] for i in range(3) for j in range(3)})
    gyro_kw = {"dtheta_G": result.gyro} if result.increments else {"omega_G": result.gyro}
    write_dataset(out, gyro_t=result.t_gyro, star_t=result.t_star, q_IS=q, star_valid=valid,
                  meta=meta, truth=truth, truth_table=table, fmt=fmt, **gyro_kw)
    run = provenance(command="simulate", scenario_name=p.scenario.name, seed=result.seed,
                     duration_s=float(result.t_gyro[-1]), format=fmt)
    (out / "run.json").write_text(json.dumps(run, indent=2))
    (out / "scenario.json").write_text(json.dumps(p.scenario.model_dump(mode="json"), indent=2))
    return out
