"""Batch calibration of a 24-hour dataset: wall time, peak memory, accuracy. Not a test.

    .venv/bin/python bench/bench_batch.py [HOURS] [--rrw] [--nospec]
    .venv/bin/python bench/bench_batch.py --monte-carlo [N]
    .venv/bin/python bench/bench_batch.py --redundant [HOURS]
    .venv/bin/python bench/bench_batch.py --redundant-nees [N]

``--redundant``: the same hours of the built-in ``redundant`` scenario (a four-gyro pyramid,
two heads 90° apart, 50 ms latency, a gyro failing half-way) when the simulator has it, else
a kinematic dataset of that unit on the same sequence, with ``estimate_latency=True``; timed
against two triads of the same length (the requirement, issue 9: at most 1.5x the triad's
time): the ``paper`` scenario (the satellite, sequence and noise models ``redundant`` is made
from, 21 states) and the kinematic triad of the calibration sequence (15 states).

``--monte-carlo``: N seeds (default 50) of the 1.5-hour paper-like sequence: the normalised
estimation error squared of the 12 parameters against its 95 % chi-square interval, the
spread of the errors against the bound, and the paper's methods against the batch.

A 10 Hz gyro (MEMS, ARW 0.15 °/√h) and a 5 Hz star tracker (6″/6″/45″), the calibration
sequence (a hold, ±360° about each body axis at 1 °/s with holds) repeated until the end;
a 45°-tilted star tracker. The requirement (issue 5): under 10 s and 2 GB on one core.
Peak memory is the process's maximum resident set (``ru_maxrss``), measured around the
calibration alone in a child process so that the data generation does not count.
"""

import os
import resource
import sys
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from orbcal.attitude.quaternion import quat_exp  # noqa: E402
from orbcal.calibration.joint.batch import calibrate_batch  # noqa: E402
from orbcal.calibration.joint.crlb import crlb_for_dataset  # noqa: E402
from orbcal.guidance.segments import Manoeuvre, build_segments  # noqa: E402
from orbcal.sim.kinematic import kinematic_dataset  # noqa: E402
from orbcal.units import ARCSEC, DEG, DEG_PER_SQRT_H  # noqa: E402


def calibration_sequence(rate=1.0 * DEG, accel=0.1 * DEG, hold=120.0):
    ms = [Manoeuvre("hold", duration=hold)]
    for axis in ((1, 0, 0), (0, 1, 0), (0, 0, 1)):
        ms += [Manoeuvre("rotate", axis_B=axis, angle=2 * np.pi, rate_max=rate, accel=accel, duration=hold),
               Manoeuvre("rotate", axis_B=axis, angle=-2 * np.pi, rate_max=rate, accel=accel, duration=hold)]
    return ms


def make_dataset(hours, rrw, state_spec, seed=0):
    rng = np.random.default_rng(seed)
    table = build_segments(calibration_sequence(), np.array([1.0, 0, 0, 0]), until=hours * 3600.0)
    E = np.array([[-0.004, 1.2e-3, -2e-3], [1.5e-3, 0.003, 8e-4], [-1e-3, 2e-3, -0.002]])
    q_BS = quat_exp(np.array([np.pi / 4, 0.0, 0.0]))
    q_BS_actual = quat_exp(np.array([np.pi / 4 + 1e-3, -5e-4, 2e-3]))
    from orbcal.attitude.quaternion import dcm_from_quat

    C_GS = dcm_from_quat(q_BS)
    return kinematic_dataset(table, rng=rng, b_G=(1e-4, -2e-4, 1.5e-4), M=(np.eye(3) + E) @ C_GS,
                             q_BS=q_BS, q_BS_actual=q_BS_actual, gyro_hz=10.0, star_hz=5.0,
                             arw=0.15 * DEG_PER_SQRT_H, rrw=rrw, star_sigma=np.array([6.0, 6.0, 45.0]) * ARCSEC,
                             state_spec=state_spec)


def monte_carlo(n_seeds):
    from scipy.stats import chi2

    try:
        from orbcal.calibration.paper.pipeline import calibrate_paper
    except ImportError:  # pragma: no cover
        calibrate_paper = None
    ms = [Manoeuvre("hold", duration=600.0)]
    for axis in ((1, 0, 0), (0, 1, 0), (0, 0, 1)):
        ms += [Manoeuvre("rotate", axis_B=axis, angle=2 * np.pi, rate_max=DEG, accel=0.1 * DEG, duration=300.0),
               Manoeuvre("rotate", axis_B=axis, angle=-2 * np.pi, rate_max=DEG, accel=0.1 * DEG, duration=300.0)]
    E = np.array([[0.005, 2.5e-3, -3e-3], [-2.5e-3, 0.002, -2e-3], [3e-3, 2e-3, 0.004]])  # the paper's
    seeds = np.random.SeedSequence(2024).spawn(n_seeds)
    nees, err_b, err_p, bound = [], [], [], None
    t0 = time.perf_counter()
    for ss in seeds:
        ds = kinematic_dataset(ms, rng=np.random.default_rng(ss), b_G=(1e-4, 2e-4, -1.5e-4), M=np.eye(3) + E,
                               arw=0.15 * DEG_PER_SQRT_H, star_sigma=np.array([5.0, 5.0, 40.0]) * ARCSEC)
        T = ds.truth
        res = calibrate_batch(ds)
        e = np.concatenate([res.bias_G - T.gyro_bias, (res.M - T.gyro_matrix).ravel()])
        nees.append(e @ np.linalg.solve(res.covariance, e))
        err_b.append(e)
        if bound is None:
            cb, cM, _ = crlb_for_dataset(ds, T)
            bound = np.concatenate([cb, cM.ravel()])
        if calibrate_paper is not None:
            try:
                pr = calibrate_paper(ds)
            except Exception as exc:  # the paper's pipeline is someone else's work in progress
                print(f"  (the paper's methods failed: {type(exc).__name__}: {exc}; compared no further)")
                calibrate_paper, err_p = None, []
            else:
                err_p.append(np.concatenate([pr.bias_G - T.gyro_bias, (pr.M - T.gyro_matrix).ravel()]))
    wall = time.perf_counter() - t0
    nees = np.array(nees)
    lo, hi = chi2.ppf([0.025, 0.975], 12 * n_seeds)
    spread = np.sqrt(np.mean(np.array(err_b) ** 2, axis=0))
    print(f"Monte Carlo, {n_seeds} seeds of {ds.span_s:.0f} s ({wall:.1f} s in all)")
    print(f"  NEES summed {nees.sum():.1f} (95 % chi-square interval {lo:.1f}..{hi:.1f}); mean {nees.mean():.2f} (12)")
    print(f"  RMS error / bound: b {np.array2string(spread[:3] / bound[:3], precision=3)}, "
          f"M [{(spread[3:] / bound[3:]).min():.3f}, {(spread[3:] / bound[3:]).max():.3f}]")
    if err_p:
        ratio = np.sqrt(np.mean(np.array(err_p) ** 2, axis=0)) / spread
        print(f"  paper's RMS error / batch's: b {np.array2string(ratio[:3], precision=2)}, "
              f"M {np.array2string(ratio[3:].reshape(3, 3), precision=2)}")


def redundant_dataset(hours, seed=0):
    """``(dataset, source)``: the built-in ``redundant`` scenario for ``hours``, or a kinematic
    pyramid with two heads, 50 ms latency and a gyro failing half-way on the calibration sequence."""
    try:
        import orbcal

        return orbcal.simulate(orbcal.load_scenario("redundant"), seed=seed, duration=hours * 3600.0), "redundant"
    except Exception as exc:  # the scenario is someone else's work in progress
        note = f"kinematic pyramid (the redundant scenario: {type(exc).__name__}: {exc})"
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "calibration"))
    from _unit_data import cone, perturb, unit_dataset

    from orbcal.attitude.quaternion import quat_exp as qe

    H = cone(4)
    rng = np.random.default_rng(seed)
    M, b = perturb(H, rng), rng.normal(0, 1e-4, 4)
    ms = calibration_sequence()
    table_end = hours * 3600.0
    ds = unit_dataset(seed, H, M, b, manoeuvres=ms, until=table_end, arw=0.15 * DEG_PER_SQRT_H,
                      star_sigma=np.array([6.0, 6.0, 45.0]) * ARCSEC,
                      heads={1: (qe(np.array([np.pi / 2, 0, 0])), np.array([2e-4, -3e-4, 1e-4]),
                                 np.array([6.0, 6.0, 45.0]) * ARCSEC)},
                      tau=0.05, fail=(2, table_end / 2))
    return ds, note


def _timed(ds, **kw):
    """``(wall s, CPU s, result)`` of one batch calibration."""
    t0, c0 = time.perf_counter(), time.process_time()
    res = calibrate_batch(ds, **kw)
    return time.perf_counter() - t0, time.process_time() - c0, res


def paper_dataset(hours, seed=0):
    """The built-in ``paper`` scenario for ``hours``: the satellite, sequence and noise models
    (Gauss-Markov bias, RRW) that ``redundant`` is built from, with a triad and one head."""
    import orbcal

    return orbcal.simulate(orbcal.load_scenario("paper"), seed=seed, duration=hours * 3600.0)


def _states(res):
    """The filter's state count of a batch result (the parameters, θ, and the bias-process states)."""
    names = res.diagnostics.get("parameter_names")
    n_par = len(names) if names else 12
    noise = res.diagnostics.get("noise", {})
    n_b = res.bias_G.size
    walk = np.any(np.asarray(noise.get("gyro_rrw", 0.0)) > 0) or "gyro_bias_instability" in noise
    return 3 + n_par + (n_b if walk else 0) + (n_b if "gyro_bias_instability" in noise else 0)


def redundant(hours, repeats=3):
    """The unit's batch against two triads, alternated ``repeats`` times (the machine is shared:
    the best of each, wall and CPU, and the load average before and after): the ``paper``
    scenario (the same satellite, sequence and noise models with a triad and one head: the like
    for like) and the kinematic triad of the calibration sequence (15 states, as before)."""
    tri = make_dataset(hours, 0.0, True)
    pap = paper_dataset(hours)
    red, source = redundant_dataset(hours)
    calibrate_batch(make_dataset(0.2, 0.0, True))  # compile outside the timing
    calibrate_batch(paper_dataset(0.2))
    calibrate_batch(redundant_dataset(0.2)[0], estimate_latency=True)
    load0 = os.getloadavg()
    runs = {"triad": (tri, {}), "paper": (pap, {}), "unit": (red, {"estimate_latency": True})}
    times = {k: [] for k in runs}
    out = {}
    for _ in range(repeats):
        for k, (ds, kw) in runs.items():
            w, c, out[k] = _timed(ds, **kw)
            times[k].append((w, c))
    best = {k: np.min(v, axis=0) for k, v in times.items()}
    print(f"load average {load0[0]:.2f} before, {os.getloadavg()[0]:.2f} after (2 cores); best of {repeats}")
    wr, cr = best["unit"]
    res = out["unit"]
    for k, label in (("paper", "paper scenario (triad, one head)"), ("triad", "kinematic triad")):
        ds, (w, c) = runs[k][0], best[k]
        print(f"{hours:g} h {label}: {ds.gyro.t.size} gyro / {ds.star.t.size} star samples, {_states(out[k])} "
              f"states: {w:.2f} s wall, {c:.2f} s CPU ({out[k].diagnostics['iterations']} passes); "
              f"the unit is {wr / w:.2f} x (wall), {cr / c:.2f} x (CPU) this")
    print(f"  {source}: {red.gyro.t.size} gyro rows x {red.n_gyros} channels, {red.star.t.size} star samples "
          f"({len(red.star.heads)} heads), {_states(res)} states: {wr:.2f} s wall, {cr:.2f} s CPU "
          f"({res.diagnostics['iterations']} passes, "
          f"steps {np.array2string(np.array(res.diagnostics['steps_sigma']), precision=3)} σ)")
    print(f"  latency {res.star_latency_s * 1e3:.2f} ms ± {res.star_latency_s_sigma * 1e3:.3f} ms; warnings: "
          + "; ".join(res.warnings))


def redundant_nees(n_seeds):
    """NEES of the 20 parameters (16 gyro, 3 alignment, τ) over ``n_seeds`` runs of the
    ``redundant`` scenario against its 95 % χ² interval."""
    from scipy.stats import chi2

    import orbcal

    sc = orbcal.load_scenario("redundant")
    nees, zmax, zs, t0, cpu = [], [], [], time.perf_counter(), 0.0
    for seed in range(n_seeds):
        ds = orbcal.simulate(sc, seed=seed)
        c0 = time.process_time()
        r = calibrate_batch(ds, estimate_latency=True)
        cpu += time.process_time() - c0
        T = ds.truth
        est = np.concatenate([r.bias_G, r.M.ravel(), r.star_heads["2"]["relative_alignment_error"], [r.star_latency_s]])
        true = np.concatenate([T.gyro_bias, T.gyro_matrix.ravel(), T.star_heads[2]["relative_alignment_error"],
                               [T.star_latency_s]])
        C = np.asarray(r.diagnostics["parameter_covariance"])  # gyro, alignment and τ together
        keep = np.array([n not in r.diagnostics["undetermined"] for n in r.diagnostics["parameter_names"]])
        e = (est - true)[keep]
        Ck = C[np.ix_(keep, keep)]
        nees.append(float(e @ np.linalg.solve(Ck, e)))
        zmax.append(float(np.max(np.abs(e) / np.sqrt(np.diag(Ck)))))
        zs.append(e / np.sqrt(np.diag(Ck)))
        dof_each = int(keep.sum())
    lo, hi = chi2.ppf([0.025, 0.975], dof_each * n_seeds)
    print(f"redundant, {n_seeds} seeds ({time.perf_counter() - t0:.0f} s): NEES summed {np.sum(nees):.1f} "
          f"(95 % interval {lo:.1f}..{hi:.1f}, {dof_each} parameters a run); max |z| per run "
          f"{np.array2string(np.array(zmax), precision=2)}")
    names = [n for n in r.diagnostics["parameter_names"] if n not in r.diagnostics["undetermined"]]
    rms = np.sqrt(np.mean(np.array(zs) ** 2, axis=0))
    print(f"  Gauss-Markov bias modelled: {'gyro_bias_instability' in r.diagnostics['noise']['source']}; "
          f"calibration CPU {cpu / n_seeds:.2f} s a run; RMS z per parameter: "
          + ", ".join(f"{n} {z:.2f}" for n, z in zip(names, rms, strict=True)))


def main():
    if "--redundant-nees" in sys.argv:
        rest = [a for a in sys.argv[1:] if not a.startswith("--")]
        redundant_nees(int(rest[0]) if rest else 20)
        return
    if "--redundant" in sys.argv:
        rest = [a for a in sys.argv[1:] if not a.startswith("--")]
        redundant(float(rest[0]) if rest else 24.0)
        return
    if "--monte-carlo" in sys.argv:
        rest = [a for a in sys.argv[1:] if not a.startswith("--")]
        monte_carlo(int(rest[0]) if rest else 50)
        return
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    hours = float(args[0]) if args else 24.0
    rrw = 1e-8 if "--rrw" in sys.argv else 0.0
    ds = make_dataset(hours, rrw, "--nospec" not in sys.argv)
    if "--nospec" in sys.argv:
        print("(no noise specs: estimated from the data)")
    calibrate_batch(make_dataset(0.2, rrw, True))  # compile (cached) outside the timing
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child: the calibration alone
        os.close(r)
        base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        t0, c0 = time.perf_counter(), time.process_time()
        res = calibrate_batch(ds)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        with os.fdopen(w, "wb") as f:
            f.write(np.concatenate([[wall, cpu, base, peak], res.bias_G, res.M.ravel(),
                                    res.bias_sigma, res.M_sigma.ravel(),
                                    [res.diagnostics["iterations"]]]).astype(float).tobytes())
        os._exit(0)
    os.close(w)
    with os.fdopen(r, "rb") as f:
        out = np.frombuffer(f.read(), float)
    os.waitpid(pid, 0)
    wall, cpu, base, peak = out[:4]
    b, M, sb, sM, iters = out[4:7], out[7:16].reshape(3, 3), out[16:19], out[19:28].reshape(3, 3), int(out[28])
    T = ds.truth
    zb = (b - T.gyro_bias) / sb
    zM = (M - T.gyro_matrix) / sM
    noise = {"gyro_arw": 0.15 * DEG_PER_SQRT_H, "gyro_rrw": rrw, "star_sigma": np.array([6.0, 6.0, 45.0]) * ARCSEC}
    cb, cM, _ = crlb_for_dataset(ds, T, noise=noise)
    print(f"batch calibration, {hours:g} h: {ds.gyro.t.size} gyro samples, {ds.star.t.size} star samples"
          f"{f', RRW {rrw:.0e}' if rrw else ''}")
    print(f"  wall time {wall:.2f} s, CPU {cpu:.2f} s ({iters} passes), peak RSS {peak / 1024:.0f} MB "
          f"(the process before: {base / 1024:.0f} MB)")
    print(f"  bias error / sigma: {np.array2string(zb, precision=2)}; sigma {np.array2string(sb, precision=2)} rad/s")
    print(f"  M error / sigma: max |z| {np.abs(zM).max():.2f}, RMS {np.sqrt(np.mean(zM**2)):.2f}")
    print(f"  sigma / bound: b {np.array2string(sb / cb, precision=4)}, M [{(sM / cM).min():.4f}, "
          f"{(sM / cM).max():.4f}]")


if __name__ == "__main__":
    main()
