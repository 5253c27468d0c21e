"""Run a scenario: draw the noise, run the closed-loop kernel in chunks, assemble the result.

>>> from orbcal.scenario import load_scenario, build_params
>>> result = simulate(build_params(load_scenario("paper")), seed=1)   # doctest: +SKIP
"""

import math
from dataclasses import dataclass, field

import numpy as np

from orbcal.attitude.quaternion import qmul, quat_exp, sign_continuous
from orbcal.errors import ScenarioError
from orbcal.guidance.segments import SegmentTable, build_segments
from orbcal.scenario.builder import SimParams, manoeuvre_list
from orbcal.sim._kernel_setup import fail_rows, kernel_records
from orbcal.sim.kernel import simulate_kernel
from orbcal.sim.records import (
    KNOWLEDGE_KALMAN,
    KNOWLEDGE_SENSORS,
    KNOWLEDGE_TRUTH,
)
from orbcal.telemetry.dataset import Dataset, GyroStream, SensorSpec, StarStream, Truth

__all__ = ["SimResult", "simulate", "OnboardCorrection", "kernel_records", "fail_rows"]

CHUNK_STEPS = 200_000
BYTES_PER_GYRO_SAMPLE = 600  # outputs and pre-drawn noise, all arrays (measured ~450 B with 4 wheels)
MEMORY_BUDGET_BYTES = 8e9  # a third of the machine's 24 GB: the rest is for writing and the caller


@dataclass(frozen=True)
class OnboardCorrection:
    """What the onboard software applies to the raw gyro: ``ω_S = M⁻¹(ω*_G − b)``, and the
    tuning of its Kalman filter (``knowledge="kalman"``).

    The default (``M = C_GS`` nominal, ``b = 0``) is the raw, uncalibrated gyro. The filter's
    noise defaults to the scenario's sensor specs; ``bias_sigma0`` (rad/s) is its prior on the
    residual bias (and the σ its covariance is opened by when the live gyro channels change),
    ``gate`` its χ²(3) innovation gate (0: none). ``latency_s`` is the star-tracker latency the
    onboard software assumes (default: the one the scenario states, ``star_tracker.latency_stated_s``,
    i.e. the true one unless the scenario says otherwise). ``q_BS_heads`` (n_h, 4) are the head
    mountings it uses (default: the nominal ones; :meth:`heads_aligned` for calibrated ones).
    ``reset_after``: the filter re-acquires the attitude from the star tracker after this many
    star instants in a row whose every fix it gated out (0: never); the default (None) is
    :data:`orbcal.estimation.onboard.RESET_AFTER` for a unit of single-axis gyros or several
    heads, and 0 for a triad with one head, whose numbers stay those it had before the
    re-acquisition existed.
    """

    M: np.ndarray
    b: np.ndarray
    sigma_v: float | None = None
    sigma_u: float | None = None
    bias_sigma0: float = 1e-4
    attitude_sigma0: float = 1e-3
    gate: float = 16.27  # χ²(3) at 0.999
    rate_gain: float = 0.01  # rate filter: weight of the gyro against the torque model (1: gyro only)
    latency_s: float | None = None  # s; None: the scenario's stated tracker latency
    q_BS_heads: np.ndarray | None = None  # (n_h, 4); None: the nominal mountings
    reset_after: int | None = None  # None: RESET_AFTER for a unit or several heads, 0 for a triad with one head

    @classmethod
    def raw(cls, params: SimParams):
        if params.single_axis:
            return cls(params.nominal_M, np.zeros(params.n_ax))
        return cls(params.C_GS, np.zeros(3))

    @staticmethod
    def heads_aligned(params: SimParams, relative_alignment_error) -> np.ndarray:
        """The head mountings (n_h, 4) with each further head's relative alignment applied,
        ``q_BS_k = q_BS_k,nominal ⊗ exp(e_k)`` (the contract's ``e_k = log(conj(q_SSk,nominal) ⊗
        q_SSk)``, rad); ``relative_alignment_error`` maps a head id (int or str) to ``e_k``; the
        reference head and a head without an entry keep their nominal mounting."""
        e = {int(k): np.asarray(v, float) for k, v in relative_alignment_error.items()}
        return np.array([qmul(q, quat_exp(e[h])) if h in e and k > 0 else q
                         for k, (h, q) in enumerate(zip(params.head_ids, params.q_BS_heads, strict=True))])

    @classmethod
    def perfect(cls, params: SimParams, **kw):
        """The onboard software of a perfectly calibrated satellite: the true mean ``M`` and the
        initial bias (``M0``, ``b0``), the heads' true relative alignments, the true latency."""
        from orbcal.calibration.heads import relative_alignment_error

        q0, q0_act = params.q_BS_heads[0], params.q_BS_heads_actual[0]
        e = {h: relative_alignment_error(q0, params.q_BS_heads[k], q0_act, params.q_BS_heads_actual[k])
             for k, h in enumerate(params.head_ids)}
        return cls(M=params.M0, b=params.b0, latency_s=params.latency_s,
                   q_BS_heads=cls.heads_aligned(params, e), **kw)

    @classmethod
    def from_calibration(cls, params: SimParams, calibration, **kw):
        """The onboard software with a calibration applied: its ``M`` and ``b``, the heads'
        relative alignments and the latency when it estimated them."""
        heads = {h: v["relative_alignment_error"] for h, v in (calibration.star_heads or {}).items()
                 if "relative_alignment_error" in v}
        return cls(M=np.asarray(calibration.M, float), b=np.asarray(calibration.bias_G, float),
                   latency_s=calibration.star_latency_s,
                   q_BS_heads=cls.heads_aligned(params, heads) if heads else None, **kw)


@dataclass
class SimResult:
    """Everything one simulation produced (SI). Gyro-rate arrays share ``t_gyro``.

    ``t_star`` are the star-tracker measurement instants (its time tags are ``star_tags``,
    later by the latency); ``q_IS``/``star_valid`` the reference head's, ``q_IS_heads``/
    ``star_valid_heads`` every head's (``params.head_ids`` order)."""

    params: SimParams
    seed: int
    segments: SegmentTable
    t_gyro: np.ndarray
    gyro: np.ndarray  # (n, n_ax) rate (rad/s) or increments (rad); NaN after a gyro's failure
    t_star: np.ndarray
    q_IS: np.ndarray  # (K, 4) measured, reference head
    star_valid: np.ndarray  # (K,) 1/0
    q_IB: np.ndarray  # (n, 4) truth
    omega_B: np.ndarray  # (n, 3) truth
    bias_G: np.ndarray  # (n, n_ax) true bias history
    M_hist: np.ndarray  # (n, 3 n_ax) true gyro matrix history (row-major)
    q_IR: np.ndarray  # (N, 4) commanded
    omega_R_B: np.ndarray  # (N, 3) commanded rate resolved in B
    q_IB_est: np.ndarray  # (N, 4) onboard knowledge
    omega_B_est: np.ndarray  # (N, 3)
    torque_B: np.ndarray  # (N, 3) commanded torque
    h_wheels: np.ndarray  # (N, n_wheels)
    extra: dict = field(default_factory=dict)
    q_IS_heads: np.ndarray | None = None  # (K, n_h, 4) every head
    star_valid_heads: np.ndarray | None = None  # (K, n_h)

    @property
    def increments(self):
        return self.params.increments

    @property
    def star_tags(self):
        """The star tracker's time tags (s): measurement instants + the true latency."""
        return self.t_star + self.params.latency_s

    @property
    def M_mean(self):
        return self.M_hist.mean(axis=0).reshape(self.params.n_ax, 3)

    @property
    def b_mean(self):
        return self.bias_G.mean(axis=0)

    def truth_values(self) -> dict:
        """The contract's ``truth.json`` value keys from the mean ``M`` and ``b``."""
        p = self.params
        if p.single_axis or p.has_heads or p.latency_s or p.latency_stated_s:
            from orbcal.sim import unit_heads

            tv = unit_heads.unit_truth_values(self) if p.single_axis else self._triad_truth_values()
            return unit_heads.add_heads_truth(self, tv)
        return self._triad_truth_values()

    def _triad_truth_values(self) -> dict:
        C_GS = self.params.C_GS
        E = self.M_mean @ C_GS.T - np.eye(3)
        return {
            "gyro_bias": self.b_mean.tolist(),
            "gyro_matrix": self.M_mean.tolist(),
            "scale_factor_error": (-np.diag(E)).tolist(),
            "misalignment": (E - np.diag(np.diag(E))).tolist(),
            "method": "truth",
            "q_BS_actual": self.params.q_BS_actual.tolist(),
            "q_BG": self.params.q_BG.tolist(),
            "q_BG_actual": self.params.q_BG_actual.tolist(),
        }

    def meta(self) -> dict:
        """The ``meta.json`` of this run: nominal mountings and sensor specs, and beyond the
        contract's keys (readers ignore them) the bias-instability model."""
        p = self.params
        m = {
            "q_BG": p.q_BG.tolist(), "q_BS": p.q_BS.tolist(),
            "gyro_arw": p.arw, "gyro_rrw": p.equivalent_rrw, "star_sigma": p.star_sigma.tolist(),
            "star_latency_s": 0.0,
            "gyro_bias_instability": p.bi_sigma, "gyro_bias_instability_tau_s": p.bi_tau,
            "gyro_output": "increment" if p.increments else "rate",
        }
        if p.single_axis or p.has_heads or p.latency_s or p.latency_stated_s:
            from orbcal.sim.unit_heads import unit_meta

            return unit_meta(self, m)
        return m

    def to_dataset(self, *, with_truth=True) -> Dataset:
        """The telemetry a user would bring (valid star samples only), in memory."""
        p = self.params
        if p.single_axis or p.has_heads or p.latency_s or p.latency_stated_s:
            from orbcal.sim import unit_heads

            return unit_heads.to_dataset(self, with_truth=with_truth)
        ok = self.star_valid == 1
        gyro = (GyroStream(t=self.t_gyro, dtheta_G=self.gyro) if self.increments
                else GyroStream(t=self.t_gyro, omega_G=self.gyro))
        tv = self.truth_values()
        C_GS = self.params.C_GS
        E = self.M_mean @ C_GS.T - np.eye(3)
        truth = Truth(gyro_bias=self.b_mean, gyro_matrix=self.M_mean, scale_factor_error=-np.diag(E),
                      misalignment=E - np.diag(np.diag(E)), q_BS_actual=self.params.q_BS_actual,
                      t=self.t_gyro, q_IB=self.q_IB, omega_B=self.omega_B, raw=tv) if with_truth else None
        return Dataset(gyro=gyro, star=StarStream(t=self.t_star[ok], q_IS=sign_continuous(self.q_IS[ok])),
                       q_BG=p.q_BG, q_BS=p.q_BS,
                       spec=SensorSpec(gyro_arw=p.arw, gyro_rrw=p.equivalent_rrw, star_sigma=p.star_sigma.copy()),
                       rejected_star_samples=int((~ok).sum()), truth=truth, source=f"simulate {p.scenario.name}",
                       meta=self.meta())


def _star_noise(params: SimParams, sigma, n_star: int, rng_noise, rng_outlier):
    star_noise = rng_noise.standard_normal((n_star, 3)) * sigma
    if params.outlier_p > 0:
        hit = rng_outlier.random(n_star) < params.outlier_p
        d = rng_outlier.standard_normal((n_star, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        ang = rng_outlier.uniform(*params.outlier_range, n_star)
        star_noise[hit] = d[hit] * ang[hit, None]
    return star_noise


def _noise(params: SimParams, seed: int, n_gyro: int, n_star: int):
    """All random inputs, from independent streams of one seed (``SeedSequence.spawn``):
    0 gyro white noise, 1 bias, 2 and 3 the reference head's noise and outliers, 4 spare,
    5, 6, ... each further head's noise and outliers. The star noise is (n_star, n_h, 3)."""
    n_h = len(params.head_ids)
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4 + n_h)]
    dt_g = params.n_g * params.dt
    n_ax = params.n_ax
    s_white = params.arw * (math.sqrt(dt_g) if params.increments else 1.0 / math.sqrt(dt_g))
    gyro_noise = streams[0].standard_normal((n_gyro, n_ax)) * s_white
    rw_steps = streams[1].standard_normal((n_gyro, n_ax)) * params.rrw * math.sqrt(dt_g)
    gm_phi = math.exp(-dt_g / params.bi_tau)
    gm_noise = streams[1].standard_normal((n_gyro, n_ax)) * params.bi_sigma * math.sqrt(1 - gm_phi**2)
    gm0 = streams[1].standard_normal(n_ax) * params.bi_sigma
    star_noise = np.empty((n_star, n_h, 3))
    star_noise[:, 0] = _star_noise(params, params.star_sigma_heads[0], n_star, streams[2], streams[3])
    for h in range(1, n_h):
        star_noise[:, h] = _star_noise(params, params.star_sigma_heads[h], n_star, streams[4 + h], streams[4 + h])
    return gyro_noise, rw_steps, gm_phi, gm_noise, gm0, star_noise


def simulate(params: SimParams, *, seed: int | None = None, duration: float | None = None,
             knowledge: str | None = None, correction: OnboardCorrection | None = None,
             progress=None) -> SimResult:
    """Simulate the scenario of ``params``.

    Parameters
    ----------
    seed : the noise seed (default: the scenario's ``simulation.seed``).
    duration : s; repeat the manoeuvre sequence until this time (default: the scenario's
        ``simulation.duration_s`` or the end of the sequence).
    knowledge : ``"truth"``, ``"sensors"`` or ``"kalman"`` (default: the scenario's
        ``control.knowledge``).
    correction : the onboard gyro correction and filter tuning for ``"sensors"`` and
        ``"kalman"`` (default: the raw gyro).
    progress : callable ``(done_steps, total_steps)`` called between chunks.
    """
    sc = params.scenario
    seed = sc.simulation.seed if seed is None else int(seed)
    until = duration if duration is not None else sc.simulation.duration_s
    if until is not None and not (np.isfinite(until) and until > 0):
        raise ScenarioError(f"scenario {sc.name!r}: the duration must be a finite number > 0 s, got {until}")
    if until is not None:
        n_est = until / (params.n_g * params.dt)
        if n_est * BYTES_PER_GYRO_SAMPLE > MEMORY_BUDGET_BYTES:
            raise ScenarioError(
                f"scenario {sc.name!r}: a duration of {until:g} s needs about "
                f"{n_est * BYTES_PER_GYRO_SAMPLE / 1e9:.0f} GB in memory; at most "
                f"{MEMORY_BUDGET_BYTES / BYTES_PER_GYRO_SAMPLE * params.n_g * params.dt:.0f} s at this gyro rate "
                "(split a longer campaign into runs)")
    segs = build_segments(manoeuvre_list(sc), params.q_IB0, until=until)
    T = segs.t_end if until is None else float(until)
    if T <= 0:
        raise ScenarioError(f"scenario {sc.name!r}: nothing to simulate: no manoeuvres and no "
                            "simulation.duration_s")
    dt = params.dt
    n_steps = int(round(T / dt))
    n_gyro = n_steps // params.n_g + 1
    n_star = n_steps // params.n_s + 1
    mode = {"truth": KNOWLEDGE_TRUTH, "sensors": KNOWLEDGE_SENSORS,
            "kalman": KNOWLEDGE_KALMAN}[knowledge or sc.control.knowledge]
    corr = correction or OnboardCorrection.raw(params)
    st, parts, out = kernel_records(params, segs, corr, mode, _noise(params, seed, n_gyro, n_star))
    k = 0
    while k <= n_steps:
        k_end = min(k + CHUNK_STEPS, n_steps + 1)
        simulate_kernel(dt, k, k_end, n_steps, st, *parts, out)
        k = k_end
        if progress is not None:
            progress(min(k, n_steps), n_steps)
    p = params
    ob = parts[3]
    t_gyro = np.arange(n_gyro) * (p.n_g * dt)
    t_star = np.arange(n_star) * (p.n_s * dt)
    gyro = out.gyro  # a failed gyro's channel reads NaN (written so by the kernel: the onboard loop sees it)
    return SimResult(
        params=p, seed=seed, segments=segs, t_gyro=t_gyro, gyro=gyro, t_star=t_star,
        q_IS=out.star_q[:, 0], star_valid=out.star_valid[:, 0], q_IB=out.q_IB, omega_B=out.omega_B,
        bias_G=out.bias, M_hist=out.M, q_IR=out.q_IR, omega_R_B=out.omega_R_B,
        q_IB_est=out.q_IB_est, omega_B_est=out.omega_B_est, torque_B=out.torque_B, h_wheels=out.h_wheels,
        extra={"filter_nis": out.filter_nis[:, 0], "filter_nis_heads": out.filter_nis, "filter_P": ob.P,
               "filter_b": ob.b_B} if mode == KNOWLEDGE_KALMAN else {},
        q_IS_heads=out.star_q, star_valid_heads=out.star_valid,
    )
