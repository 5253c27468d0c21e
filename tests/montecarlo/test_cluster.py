"""Campaigns against a running cluster (a scheduler and two workers started here on
127.0.0.1): the same rows as local workers, a worker killed mid-campaign, a client killed
mid-campaign and --resume."""

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

from typer.testing import CliRunner

from orbcal.cli.app import app
from orbcal.montecarlo import read_runs, run_campaign, run_one
from orbcal.montecarlo.store import part_files

from .conftest import DURATION

N = 8
ARGS = ["--runs", str(N), "--seed", "11", "--methods", "batch,ekf", "--duration", str(DURATION), "--no-report"]


def _rows(table):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in table.to_pylist()]


def _equal(a, b):
    assert len(a) == len(b)
    for ra, rb in zip(a, b, strict=True):
        for k in ra:
            assert ra[k] == rb[k] or (isinstance(ra[k], float) and math.isnan(ra[k]) and math.isnan(rb[k])), k


def _reference(spec):
    rows = sorted((r for i in range(N) for r in run_one(spec, i)), key=lambda r: (r["run"], r["method"]))
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def test_a_killed_worker_loses_no_run(cluster, spec, tmp_path):
    """Kill one of the two workers (SIGKILL) once the first run is back: the scheduler
    resubmits what it held and the campaign ends with every run, as computed in-process."""
    from distributed import Client

    victim = cluster.workers[1]
    state = {"killed_at": None, "held": []}
    observer = Client(cluster.address, timeout="30s")
    (addr,) = [a for a, w in observer.scheduler_info(n_workers=-1)["workers"].items() if w["name"] == "w1"]

    def progress(done, failed, total):
        if state["killed_at"] is None:
            state["held"] = list(observer.processing().get(addr, ()))  # the runs w1 is working on
            victim.send_signal(signal.SIGKILL)
            victim.wait(timeout=20)
            state["killed_at"] = done

    out = tmp_path / "killed-worker"
    try:
        outcome = run_campaign(spec, N, out, scheduler=cluster.address, progress=progress, write_report=False)
    finally:
        observer.close()
    assert state["killed_at"] is not None and state["killed_at"] < N
    assert state["held"], "the killed worker held no run: nothing was resubmitted"
    assert outcome.on_disk == N and outcome.failed == 0 and not outcome.interrupted
    _equal(_rows(read_runs(out / "runs.parquet")), _reference(spec))
    assert json.loads((out / "summary.json").read_text())["runs_ok"] == N


def test_a_killed_client_then_resume_on_the_cluster(cluster, spec, scenario_path, tmp_path):
    out = tmp_path / "killed-client"
    cmd = [str(Path(sys.executable).parent / "orbcal"), "montecarlo", str(scenario_path), "--out", str(out),
           "--scheduler", cluster.address, "--part-runs", "1", *ARGS]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    t0 = time.monotonic()
    while not part_files(out / "runs.parquet"):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < 60
        time.sleep(0.02)
    proc.kill()  # no chance to clean up
    proc.communicate(timeout=20)
    n_done = len(set(read_runs(out / "runs.parquet").column("run").to_pylist()))
    assert 0 < n_done < N
    r = CliRunner().invoke(app, ["montecarlo", str(scenario_path), "--out", str(out), "--scheduler",
                                 str(cluster.sched_file), "--resume", *ARGS])  # by its scheduler file
    assert r.exit_code == 0, r.output
    _equal(_rows(read_runs(out / "runs.parquet")), _reference(spec))


def test_a_scheduler_that_does_not_answer_is_bad_input(scenario_path, tmp_path):
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "2s"}):
        r = CliRunner().invoke(app, ["montecarlo", str(scenario_path), "--out", str(tmp_path / "x"), "--scheduler",
                                     "tcp://127.0.0.1:1", *ARGS])
    assert r.exit_code == 2 and "--scheduler tcp://127.0.0.1:1" in r.output


def test_a_local_cluster_starts_quietly_when_port_8787_is_taken():
    # distributed's scheduler serves HTTP (health, metrics) on 8787 by default, and only warns
    # when it is taken (another cluster, a second campaign): the local cluster uses a free port
    import socket
    import warnings

    from orbcal.montecarlo.campaign import _close, open_client

    with socket.socket() as s:
        try:
            s.bind(("0.0.0.0", 8787))
        except OSError:
            pass  # already taken by someone else: the same situation
        s.listen()
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            client, cluster = open_client(workers=1)
        try:
            assert client.submit(sum, [1, 2]).result() == 3
            assert cluster.scheduler.http_server.port != 8787
        finally:
            _close(client, cluster)
