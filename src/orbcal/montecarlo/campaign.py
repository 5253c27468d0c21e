"""A Monte Carlo campaign on Dask: submit the missing runs, keep every finished one on disk.

>>> spec = campaign_spec(load_scenario("paper"), seed=1, methods=["batch"])   # doctest: +SKIP
>>> outcome = run_campaign(spec, 100, "out/mc")                                # doctest: +SKIP

The client submits one task a run (:func:`orbcal.montecarlo.runs.run_one`, the campaign's
:class:`~orbcal.montecarlo.runs.CampaignSpec` scattered once to every worker), collects
them with ``as_completed`` and appends each batch of finished runs to ``DIR/runs.parquet``
as one part file (atomically, :mod:`orbcal.montecarlo.store`). Nothing finished is lost:
a run that raises is a row with its reason; a worker that dies has its runs resubmitted by
the scheduler (a run that kills three workers is recorded as failed, ``KilledWorker``);
Ctrl-C writes what has arrived before it stops; ``resume`` submits only the runs with no
row on disk. ``DIR/campaign.json`` records the campaign (resolved scenario, seed, methods,
duration, closed loop, provenance) and a resume must match it.
"""

import json
import logging
import os
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from orbcal.errors import OrbcalInputError
from orbcal.montecarlo.runs import CampaignSpec, failure_reason, run_one, run_seed
from orbcal.montecarlo.store import finished_runs, part_files, read_runs, remove_temporaries, write_part

__all__ = ["CampaignOutcome", "campaign_spec", "check_campaign", "open_client", "run_campaign", "write_results",
           "local_cores"]

CAMPAIGN_FILE = "campaign.json"
RUNS_DIR = "runs.parquet"


@dataclass
class CampaignOutcome:
    """What a call of :func:`run_campaign` did.

    Attributes
    ----------
    out_dir : Path
    runs : int             runs the campaign asks for
    on_disk : int          runs with rows in runs.parquet (of ``range(runs)``)
    new : int              runs finished by this call
    failed : int           runs on disk with a failed row
    interrupted : bool     stopped by Ctrl-C before the end
    summary : dict or None summary.json (None when interrupted)
    compute_s : float      from the first submission to the last result of this call (s)
    """

    out_dir: Path
    runs: int
    on_disk: int
    new: int
    failed: int
    interrupted: bool
    summary: dict | None = None
    compute_s: float = 0.0


def local_cores() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def campaign_spec(scenario, *, seed=None, methods=None, duration=None, closed_loop=False) -> CampaignSpec:
    """The campaign of a validated :class:`~orbcal.scenario.Scenario`; bad settings raise
    :class:`~orbcal.errors.OrbcalInputError` naming the option."""
    from orbcal.calibration.run import available_methods

    avail = available_methods()
    methods = tuple(avail if not methods else methods)
    bad = [m for m in methods if m not in avail]
    if bad:
        raise OrbcalInputError(f"--methods: expected some of {', '.join(avail)}, got {bad[0]!r}")
    if len(set(methods)) != len(methods):
        raise OrbcalInputError("--methods: a method is named twice")
    if duration is not None and not (duration > 0 and duration < float("inf")):
        raise OrbcalInputError(f"--duration: must be a finite number > 0 s, got {duration}")
    seed = scenario.simulation.seed if seed is None else int(seed)
    if seed < 0:
        raise OrbcalInputError(f"--seed: must be >= 0, got {seed}")
    if getattr(scenario.gyro, "axes_B", None) is not None:  # every run would fail (runs.PARAMETERS)
        raise OrbcalInputError(
            f"scenario {scenario.name!r}: a campaign of a unit of single-axis gyros (gyro.axes_B) is not supported: "
            "runs.parquet holds a triad's 12 parameters (b, δK, δΨ); simulate the runs and calibrate them with "
            "`orbcal calibrate DATASET DATASET...`, whose trend has the per-gyro parameters")
    return CampaignSpec(scenario=scenario.model_dump(mode="json"), seed=seed, methods=methods,
                        duration=None if duration is None else float(duration), closed_loop=bool(closed_loop))


def _record(spec: CampaignSpec) -> dict:
    return json.loads(json.dumps({"scenario": spec.scenario, "seed": spec.seed, "methods": list(spec.methods),
                                  "duration_s": spec.duration, "closed_loop": spec.closed_loop}))


def check_campaign(spec: CampaignSpec, out: Path):
    """Raise :class:`~orbcal.errors.OrbcalInputError` unless ``out/campaign.json`` records this
    campaign (scenario, seed, methods, duration, closed loop), naming what differs."""
    path = Path(out) / CAMPAIGN_FILE
    try:
        old = json.loads(path.read_text())["campaign"]
    except (OSError, ValueError, KeyError, TypeError):
        raise OrbcalInputError(f"{path}: missing or unreadable; cannot continue this folder's campaign") from None
    new = _record(spec)
    for key in new:
        if old.get(key) != new[key]:
            raise OrbcalInputError(f"{out} holds a campaign with another {key} ({CAMPAIGN_FILE}); give the same "
                                   "scenario and options, or another --out")


def _check_folder(spec: CampaignSpec, out: Path, resume: bool):
    """Refuse to mix campaigns in one folder."""
    if (out / CAMPAIGN_FILE).exists() or part_files(out / RUNS_DIR):
        if not resume:
            raise OrbcalInputError(f"{out}: holds a campaign already: --resume to complete it, or another --out")
        check_campaign(spec, out)


def _write_record(spec: CampaignSpec, out: Path, runs: int):
    """``campaign.json``: the campaign, its size and provenance (atomically)."""
    from orbcal.provenance import provenance

    path = out / CAMPAIGN_FILE
    out.mkdir(parents=True, exist_ok=True)
    doc = {"campaign": _record(spec), "runs": int(runs),
           "provenance": provenance(command="montecarlo", scenario=spec.scenario.get("name"))}
    tmp = out / f".{CAMPAIGN_FILE}.tmp"
    tmp.write_text(json.dumps(doc, indent=2))
    os.replace(tmp, path)


def open_client(scheduler=None, workers=None):
    """``(client, cluster)``: a running cluster by address (``tcp://HOST:PORT``) or scheduler
    file, else a new LocalCluster of ``workers`` processes (default: this machine's cores),
    one thread each (cluster None when the cluster is not ours to close)."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        s = str(scheduler)
        timeout = dask.config.get("distributed.comm.timeouts.connect")
        try:
            if "://" not in s and Path(s).is_file():
                return Client(scheduler_file=s, timeout=timeout), None
            return Client(s, timeout=timeout), None
        except (OSError, TimeoutError, ValueError) as e:
            raise OrbcalInputError(f"--scheduler {s}: no Dask scheduler answers there ({e})") from None
    n = local_cores() if workers is None else int(workers)
    if n < 1:
        raise OrbcalInputError(f"--workers: must be >= 1, got {n}")
    # no dashboard, and the scheduler's HTTP server (health, metrics) on a free port: its default
    # 8787 may be taken (another cluster, a second campaign), which distributed only warns about
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                           scheduler_kwargs={"dashboard_address": ":0"}, silence_logs=logging.ERROR)
    return Client(cluster), cluster


def _close(client, cluster):
    for thing in (client, cluster):
        if thing is not None:
            try:
                thing.close()
            except Exception:  # noqa: BLE001 - closing is best effort; the results are on disk
                pass


def run_campaign(spec: CampaignSpec, runs: int, out_dir, *, scheduler=None, workers=None, resume=False,
                 progress=None, log=None, batch_runs=64, flush_s=2.0, write_report=True) -> CampaignOutcome:
    """Run the campaign's missing runs of ``range(runs)`` and write the results into ``out_dir``.

    Parameters
    ----------
    spec : CampaignSpec
        From :func:`campaign_spec`.
    runs : int
        N, the campaign's size; run ``i`` is ``SeedSequence(spec.seed).spawn(N)[i]``.
    out_dir : str or Path
        ``runs.parquet/``, ``campaign.json``, ``summary.json``, ``report.html``.
    scheduler : str, optional
        A running Dask scheduler (``tcp://HOST:PORT`` or a scheduler file); default: a
        LocalCluster of ``workers`` processes (default: the machine's cores).
    resume : bool
        Continue the campaign in ``out_dir`` (same scenario and options): run only the
        runs with no row on disk. Without it a folder holding a campaign is refused.
    progress : callable ``(done, failed, total)``, optional
        After every finished run of this call (``total``: the runs submitted).
    log : callable ``(str)``, optional
    batch_runs, flush_s : int, float
        A part file is written once ``batch_runs`` runs or ``flush_s`` seconds have gathered.
    """
    log = log or (lambda msg: None)
    if runs < 1:
        raise OrbcalInputError(f"--runs: must be >= 1, got {runs}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise OrbcalInputError(f"--out {out}: is a file, not a folder")
    _check_folder(spec, out, resume)
    runs_dir = out / RUNS_DIR
    remove_temporaries(runs_dir)
    done_before = finished_runs(runs_dir)
    todo = [i for i in range(runs) if i not in done_before]
    if done_before:
        log(f"{len(done_before & set(range(runs)))} of {runs} runs on disk; {len(todo)} to run")
    if scheduler and workers is not None:
        log("--workers is for local workers; the cluster at --scheduler has its own")
    new = failed_new = 0
    interrupted = False
    compute_s = 0.0
    if todo:
        client = cluster = None
        buffer, t_first = [], None
        futures = []
        try:
            client, cluster = open_client(scheduler, workers)
            _write_record(spec, out, runs)
            n_workers = len(client.scheduler_info(n_workers=-1)["workers"]) if scheduler else workers or local_cores()
            log(f"{len(todo)} runs on {n_workers} Dask worker(s) at {client.scheduler.address}")
            from distributed import as_completed

            t_submit = time.perf_counter()
            spec_f = client.scatter(spec, broadcast=True, hash=False)
            token = uuid.uuid4().hex[:8]
            futures = [client.submit(run_one, spec_f, i, key=f"orbcal-run-{i}-{token}", pure=False) for i in todo]
            index = {f.key: i for f, i in zip(futures, todo, strict=True)}
            ac = as_completed(futures)
            while not ac.is_empty():
                ready = ac.next_batch(block=False) if ac.has_ready() else []
                for f in ready:
                    i = index[f.key]
                    try:
                        rows = f.result()
                    except Exception as exc:  # noqa: BLE001 - KilledWorker, a lost scheduler: that run's reason
                        seed = run_seed(spec.seed, i)
                        rows = [{"run": i, "seed": seed, "method": m, "status": failure_reason(exc), "wall_s": 0.0}
                                for m in spec.methods]
                    f.release()
                    buffer.extend(rows)
                    t_first = t_first or time.monotonic()
                    new += 1
                    failed_new += any(r["status"] != "ok" for r in rows)
                    compute_s = time.perf_counter() - t_submit
                    if progress:
                        progress(new, failed_new, len(todo))
                n_buf = len({r["run"] for r in buffer})
                if buffer and (n_buf >= batch_runs or time.monotonic() - t_first >= flush_s):
                    write_part(runs_dir, _complete(buffer, spec), spec.closed_loop)
                    buffer, t_first = [], None
                if not ready:
                    time.sleep(0.02)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            write_part(runs_dir, _complete(buffer, spec), spec.closed_loop)  # before anything can fail
            for f in futures:
                if not f.done():
                    f.cancel()
            _close(client, cluster)
    else:
        _write_record(spec, out, runs)
    on_disk = finished_runs(runs_dir) & set(range(runs))
    table = read_runs(runs_dir, spec.closed_loop)
    failed = _failed_runs(table, runs)
    if interrupted:
        log(f"interrupted: {len(on_disk)} of {runs} runs on disk in {runs_dir}; --resume to complete")
        return CampaignOutcome(out, runs, len(on_disk), new, failed, True, compute_s=compute_s)
    summary = write_results(out, spec, runs, table=table, report=write_report)
    return CampaignOutcome(out, runs, len(on_disk), new, failed, False, summary, compute_s)


def _complete(rows, spec):
    """Rows with every column (a failed future's rows carry only the keys it knows)."""
    cols = spec.columns
    return [{c: r.get(c, float("nan")) for c in cols} for r in rows]


def _failed_runs(table, runs) -> int:
    run = table.column("run").to_pylist()
    status = table.column("status").to_pylist()
    return len({r for r, s in zip(run, status, strict=True) if s != "ok" and r < runs})


def write_results(out_dir, spec: CampaignSpec, runs: int, *, table=None, report=True) -> dict:
    """``summary.json`` (and ``report.html``) from the rows on disk of ``range(runs)``."""
    from orbcal.montecarlo.summary import summarise, write_summary

    out = Path(out_dir)
    table = read_runs(out / RUNS_DIR, spec.closed_loop) if table is None else table
    summary = summarise(table, spec, runs)
    write_summary(out / "summary.json", summary)
    if report:
        from orbcal.montecarlo.report import write_campaign_report

        write_campaign_report(out, table, summary, spec, runs)
    return summary
