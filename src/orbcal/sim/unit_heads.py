"""What a simulation of N single-axis gyros, several tracker heads or a tracker latency
writes: ``truth.json`` and ``meta.json`` keys, the star rows of every head, and the dataset
in memory (contract v2, "Gyro units of N single-axis gyros, and several star-tracker heads").

A triad with one head and no latency never comes here (:class:`orbcal.sim.simulator.SimResult`
keeps its own, unchanged, numbers).
"""

import numpy as np

from orbcal.attitude.quaternion import sign_continuous
from orbcal.calibration.gyro_unit import per_gyro_errors
from orbcal.calibration.heads import relative_alignment_error
from orbcal.telemetry._columns import numbered_columns
from orbcal.telemetry._streams import array_table, gyro_stream
from orbcal.telemetry.dataset import Dataset, GyroStream, SensorSpec, StarHead, StarStream, Truth

__all__ = ["unit_truth_values", "add_heads_truth", "unit_meta", "star_rows", "to_dataset"]


def _plain(x):
    return np.asarray(x).tolist() if isinstance(x, np.ndarray | np.generic) else x


def unit_truth_values(result) -> dict:
    """``truth.json`` value keys of N single-axis gyros: ``gyro_bias`` N, ``gyro_matrix`` N×3,
    ``scale_factor_error`` N and ``axis_error`` N×2 (from the mean ``M`` and the nominal
    rows ``h_i = C_SB a_i``, :func:`~orbcal.calibration.gyro_unit.per_gyro_errors`), no
    ``misalignment``; beyond the contract the nominal and actual axes in B and the failure
    times (``gyro_failure_time_s``: gyro number 1 … N → s)."""
    p = result.params
    M, b = result.M_mean, result.b_mean
    dk, ae = per_gyro_errors(M, p.nominal_M)
    tv = {"gyro_bias": b.tolist(), "gyro_matrix": M.tolist(), "scale_factor_error": dk.tolist(),
          "axis_error": ae.tolist(), "method": "truth", "q_BS_actual": p.q_BS_actual.tolist(),
          "gyro_axes_B": p.axes_B.tolist(), "gyro_axes_B_actual": p.axes_B_actual.tolist()}
    failed = {str(i + 1): float(t) for i, t in enumerate(p.failure_time) if np.isfinite(t)}
    if failed:
        tv["gyro_failure_time_s"] = failed
    return tv


def add_heads_truth(result, tv: dict) -> dict:
    """Adds ``star_heads."<id>".q_BS_actual`` and ``relative_alignment_error`` (every head; the
    reference head's is zero) and the true ``star_latency_s``."""
    p = result.params
    if p.has_heads:
        q0, q0_act = p.q_BS_heads[0], p.q_BS_heads_actual[0]
        tv["star_heads"] = {
            str(h): {"q_BS_actual": p.q_BS_heads_actual[k].tolist(),
                     "relative_alignment_error": relative_alignment_error(q0, p.q_BS_heads[k], q0_act,
                                                                          p.q_BS_heads_actual[k]).tolist()}
            for k, h in enumerate(p.head_ids)}
    if p.latency_s or p.latency_stated_s:
        tv["star_latency_s"] = float(p.latency_s)
    return tv


def unit_meta(result, meta: dict) -> dict:
    """The ``meta.json`` of a run, from the triad's: ``gyro_axes_B`` instead of ``q_BG`` for N
    gyros (noise one value or N), the stated latency, ``star_heads`` for several heads; a
    star σ of 0 (a noise-free tracker) is not stated."""
    p = result.params
    if p.single_axis:
        meta = {"gyro_axes_B": p.axes_B.tolist(), **{k: _plain(v) for k, v in meta.items() if k != "q_BG"}}
    meta["star_latency_s"] = float(p.latency_stated_s)
    if not np.all(np.asarray(meta.get("star_sigma", 1.0)) > 0):
        del meta["star_sigma"]  # a noise-free tracker: no σ to state (meta.json needs σ > 0)
    if p.has_heads:
        meta["star_heads"] = {str(h): {"q_BS": p.q_BS_heads[k].tolist()} for k, h in enumerate(p.head_ids)}
        for k, h in enumerate(p.head_ids):
            if np.all(p.star_sigma_heads[k] > 0):
                meta["star_heads"][str(h)]["star_sigma"] = p.star_sigma_heads[k].tolist()
    return meta


def star_rows(result):
    """Every head's star rows in time order (at one instant, heads in ascending id):
    ``(tags (m,), q_IS (m, 4), valid (m,) int8, head (m,) int64 or None)``; tags are the
    measurement instants plus the true latency."""
    p = result.params
    tags = result.star_tags if p.latency_s else result.t_star
    if not p.has_heads:
        return tags, result.q_IS, result.star_valid, None
    n_h = len(p.head_ids)
    return (np.repeat(tags, n_h), result.q_IS_heads.reshape(-1, 4), result.star_valid_heads.reshape(-1),
            np.tile(np.asarray(p.head_ids, np.int64), len(tags)))


def _gyro_stream(result) -> tuple[GyroStream, int]:
    """The gyro stream by the reader's own rules (:func:`orbcal.telemetry._streams.gyro_stream`
    on the ``w1 … wN`` / ``dth1 … dthN`` columns): a failed channel 0.0 and masked, a row with
    no usable channel dropped; and the number of rows dropped."""
    p = result.params
    x = result.gyro
    cols = numbered_columns("dth" if p.increments else "w", x.shape[1])
    tab = array_table("gyro", {"t": result.t_gyro, **{c: x[:, i] for i, c in enumerate(cols)}})
    gyro, dropped, _ = gyro_stream(tab)
    return gyro, dropped


def _truth(result, tv: dict) -> Truth:
    p = result.params
    M, b = result.M_mean, result.b_mean
    if p.single_axis:
        dk, ae = (np.asarray(tv[k]) for k in ("scale_factor_error", "axis_error"))
        mis = None
    else:
        E = M @ p.C_GS.T - np.eye(3)
        dk, ae, mis = -np.diag(E), None, E - np.diag(np.diag(E))
    heads = {int(h): {k: np.asarray(v) for k, v in e.items()} for h, e in tv.get("star_heads", {}).items()}
    return Truth(gyro_bias=b, gyro_matrix=M, scale_factor_error=dk, misalignment=mis, q_BS_actual=p.q_BS_actual,
                 t=result.t_gyro, q_IB=result.q_IB, omega_B=result.omega_B, raw=tv, axis_error=ae,
                 star_heads=heads, star_latency_s=tv.get("star_latency_s"))


def to_dataset(result, *, with_truth: bool = True) -> Dataset:
    """The dataset in memory, with the numbers :func:`orbcal.read_dataset` gives for the
    folder that :func:`orbcal.sim.output.write_simulation` writes (valid star samples only;
    star ``t`` = tag − stated latency)."""
    p = result.params
    gyro, dropped = _gyro_stream(result)
    tags, q, valid, head = star_rows(result)
    ok = valid == 1
    t = tags[ok] - p.latency_stated_s
    q = q[ok]
    if head is None:
        star = StarStream(t=t, q_IS=sign_continuous(q))
        heads = {}
    else:
        head = head[ok]
        q_IS = q.copy()
        for h in np.unique(head):
            q_IS[head == h] = sign_continuous(q[head == h])
        star = StarStream(t=t, q_IS=q_IS, head=head)
        present = set(np.unique(head).tolist())
        heads = {h: StarHead(q_BS=p.q_BS_heads[k], star_sigma=p.star_sigma_heads[k])
                 for k, h in enumerate(p.head_ids) if h in present}
    tv = result.truth_values()
    ref = min(heads) if heads else None
    q_BS = heads[ref].q_BS if heads else p.q_BS
    sigma = heads[ref].star_sigma if heads else p.star_sigma
    return Dataset(gyro=gyro, star=star, q_BG=p.q_BG, q_BS=q_BS,
                   spec=SensorSpec(gyro_arw=p.arw, gyro_rrw=p.equivalent_rrw, star_sigma=np.array(sigma)),
                   star_latency_s=float(p.latency_stated_s), rejected_gyro_samples=dropped,
                   rejected_star_samples=int((~ok).sum()), truth=_truth(result, tv) if with_truth else None,
                   source=f"simulate {p.scenario.name}", meta=result.meta(), gyro_axes_B=p.axes_B, star_heads=heads)
