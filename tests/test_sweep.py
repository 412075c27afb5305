"""Monte Carlo campaigns on dask: completion, worker death, resume, reproducibility."""
from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

pytest.importorskip("dask.distributed")
pytestmark = [pytest.mark.slow, pytest.mark.cluster]  # each test starts a dask LocalCluster

from ipmc_fmu.controller.experiments.sweep import CampaignSettings, ClusterSettings, draw, parse_spread, sweep  # noqa: E402
from ipmc_fmu.controller.reporting.results import read_csv  # noqa: E402
from ipmc_fmu.models import IPMCParams  # noqa: E402

SPREAD = {"r_0": 0.2, "C_0": 0.2, "k_y": 0.1}
KW = dict(scenario="sine", controller="mpc", duration=1.2)


def campaign(fmu_dir, out, samples, spread, seed, workers=None, scheduler=None, limit=None, **kw):
    """sweep() with the settings objects."""
    return sweep(fmu_dir, out, CampaignSettings(samples, spread, seed, **kw),
                 ClusterSettings(scheduler=scheduler, workers=workers, progress=False, limit=limit))


def test_a_20_sample_campaign_completes_on_a_local_cluster(fmu_dir, tmp_path):
    s = campaign(fmu_dir, tmp_path, 20, SPREAD, seed=3, workers=2, **KW)
    assert s["completed"] == 20 and s["ok"] == 20 and s["failures"] == 0
    cols = read_csv(tmp_path / "results.csv")
    assert len(cols["sample"]) == 20 and np.all(cols["ok"] == 1)
    assert set(SPREAD) <= set(cols) and (tmp_path / "sweep.png").is_file()
    assert s["percentiles"]["rms_error_m"]["p95"] < 100e-6
    nominal = IPMCParams()
    for name, rel in SPREAD.items():
        f = cols[name] / getattr(nominal, name)
        assert np.all((f >= 1 - rel) & (f <= 1 + rel)) and f.std() > rel / 5


def test_same_seed_same_table_and_order_independent_draws(fmu_dir, tmp_path):
    a = campaign(fmu_dir, tmp_path / "a", 6, SPREAD, seed=9, workers=2, **KW)
    b = campaign(fmu_dir, tmp_path / "b", 6, SPREAD, seed=9, workers=1, **KW)
    ca, cb = read_csv(tmp_path / "a" / "results.csv"), read_csv(tmp_path / "b" / "results.csv")
    for k in ca:
        if k != "wall_s":
            assert np.array_equal(ca[k], cb[k], equal_nan=True), k
    assert a["ok"] == b["ok"] == 6
    assert draw(9, 6, SPREAD, IPMCParams())[4] == draw(9, 10, SPREAD, IPMCParams())[4]
    assert draw(9, 6, SPREAD, IPMCParams()) != draw(10, 6, SPREAD, IPMCParams())


def test_rerun_after_interruption_does_only_the_rest(fmu_dir, tmp_path):
    first = campaign(fmu_dir, tmp_path, 12, SPREAD, seed=4, workers=2, limit=5, **KW)  # "interrupted" after 5
    assert first["completed"] == 5 and first["ran_this_call"] == 5
    (tmp_path / "samples" / "00011.json").write_text('{"sample": 11, "half-writt')  # a torn file is rerun
    second = campaign(fmu_dir, tmp_path, 12, SPREAD, seed=4, workers=2, **KW)
    assert second["ran_this_call"] == 7 and second["completed"] == 12 and second["ok"] == 12


def test_a_worker_killed_mid_campaign_loses_no_sample(fmu_dir, tmp_path):
    from dask.distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    result = {}
    try:
        t = threading.Thread(target=lambda: result.update(campaign(fmu_dir, tmp_path, 14, SPREAD, seed=5,
                                                                scheduler=cluster.scheduler_address, **KW)))
        t.start()
        deadline = time.time() + 120
        while len(list((tmp_path / "samples").glob("*.json"))) < 3 and time.time() < deadline:
            time.sleep(0.05)
        with Client(cluster) as c:
            pids = list(c.run(os.getpid).values())
        os.kill(pids[0], signal.SIGKILL)  # a worker dies mid-campaign
        t.join(timeout=300)
        assert not t.is_alive()
    finally:
        cluster.close()
    assert result["completed"] == 14 and result["ok"] == 14
    rows = read_csv(tmp_path / "results.csv")
    assert sorted(rows["sample"].astype(int)) == list(range(14))


def test_spread_arguments_are_checked():
    assert parse_spread(["r_0=0.2"]) == {"r_0": 0.2}
    with pytest.raises(ValueError, match="outside the allowed range"):
        parse_spread(["r_0=1.5"])
    with pytest.raises(ValueError, match="NAME=REL"):
        parse_spread(["bogus=0.1"])


def test_a_failing_sample_is_retried_once_and_recorded(fmu_dir, tmp_path):
    s = campaign(fmu_dir, tmp_path, 3, SPREAD, seed=2, workers=1, scenario="sine",
                 controller="no-such-controller", duration=0.5)
    assert s["completed"] == 3 and s["ok"] == 0 and s["failures"] == 3
    assert all("no-such-controller" in f["error"] for f in s["failed"])
    text = (tmp_path / "results.csv").read_text().splitlines()
    assert text[0].endswith(",ok,status,error") and all('"failed"' in line for line in text[1:])
    import json

    row = json.loads((tmp_path / "samples" / "00000.json").read_text())
    assert row["status"] == "failed" and row["attempts"] == 2


def test_a_resume_with_other_settings_is_refused_unless_restart(fmu_dir, tmp_path):
    campaign(fmu_dir, tmp_path, 3, SPREAD, seed=4, workers=1, **KW)
    with pytest.raises(ValueError, match=r"holds another campaign \(different seed"):
        campaign(fmu_dir, tmp_path, 3, SPREAD, seed=5, workers=1, **KW)
    with pytest.raises(ValueError, match="different duration, spread"):
        campaign(fmu_dir, tmp_path, 3, {"r_0": 0.3}, seed=4, workers=1, scenario="sine", controller="mpc", duration=1.0)
    logged = []
    s = sweep(fmu_dir, tmp_path, CampaignSettings(2, SPREAD, 4, **KW), ClusterSettings(workers=1, progress=False),
              log=logged.append)  # fewer samples than done: kept on disk, said, not reported
    assert s["completed"] == 2 and any("beyond --samples 2" in m for m in logged)
    s = sweep(fmu_dir, tmp_path, CampaignSettings(2, SPREAD, 6, **KW),
              ClusterSettings(workers=1, progress=False, restart=True), log=logged.append)
    assert s["seed"] == 6 and s["completed"] == 2 and any("--restart" in m for m in logged)


def test_a_worker_that_cannot_see_the_clients_dist_completes_a_campaign(fmu_dir, tmp_path):
    """The worker runs in its own mount namespace with the FMU folder hidden by an empty tmpfs."""
    import shutil
    import subprocess
    import sys

    if shutil.which("unshare") is None or os.geteuid() != 0:
        print("SKIP reason: needs root and unshare (util-linux) for a private mount namespace")
        pytest.skip("needs root and unshare for a private mount namespace")
    dist = tmp_path / "dist"
    shutil.copytree(fmu_dir, dist)
    sched_file = tmp_path / "scheduler.json"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    sched = subprocess.Popen(dask + ["--scheduler-file", str(sched_file), "--port", "0", "--host", "127.0.0.1",
                                     "--dashboard-address", ":0"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = None
    try:
        deadline = time.time() + 60
        while not sched_file.exists() and time.time() < deadline:
            time.sleep(0.2)
        import json

        address = json.loads(sched_file.read_text())["address"]
        script = (f"mount -t tmpfs tmpfs {dist} && test -z \"$(ls -A {dist})\" && exec {sys.executable} -m "
                  f"distributed.cli.dask_worker {address} --nworkers 1 --nthreads 1 --no-dashboard")
        worker = subprocess.Popen(["unshare", "--mount", "--propagation", "private", "sh", "-c", script],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        from dask.distributed import Client

        with Client(address, timeout=30) as c:
            c.wait_for_workers(1, timeout=60)
            assert c.run(lambda: os.path.isfile(str(dist / "IPMC.fmu"))) == {next(iter(c.scheduler_info()["workers"])):
                                                                             False}  # the worker sees no FMUs
        s = campaign(dist, tmp_path / "out", 3, SPREAD, seed=8, scheduler=address, **KW)
        assert s["completed"] == 3 and s["ok"] == 3, s["failed"]
    finally:
        for p in (worker, sched):
            if p is not None:
                p.terminate()
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()


def test_short_runs_give_metrics_and_a_plot(fmu_dir, tmp_path):
    s = campaign(fmu_dir, tmp_path, 2, SPREAD, seed=1, workers=1, scenario="sine", controller="pid", duration=0.5)
    assert s["ok"] == 2 and s["percentiles"]["rms_error_m"]["p50"] > 0  # over the run's second half
    assert (tmp_path / "sweep.png").is_file()
