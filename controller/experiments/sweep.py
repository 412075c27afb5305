"""Robustness campaigns: Monte Carlo closed-loop runs over specimen spread, on dask.distributed.

`ipmc sweep --scenario sine --controller mpc --samples 200 --spread r_0=0.2 C_0=0.2 --seed 1 --out DIR`

* Sampling: sample j draws, for every `NAME=REL`, a factor uniform in [1 - REL, 1 + REL] on the
  nominal value of the plant FMU parameter NAME, from numpy's Generator seeded by
  SeedSequence(seed).spawn: sample j's parameters depend on (seed, j) only, not on the order in
  which samples run, so the same seed gives the same table.
* Each sample runs the closed loop exactly as `ipmc control` does (controller.experiments.closed_loop.run),
  inside a dask worker process that loads its own FMU instances.
* Results: DIR/samples/NNNNN.json per finished sample (written atomically), then DIR/results.csv
  (one row per sample), DIR/summary.json (percentiles, failures) and DIR/sweep.png.  Rerunning the
  same command skips the samples already on disk (resume after an interrupt).
* A sample whose run raises is retried once in the task and then recorded as failed; a worker that
  dies has its task rescheduled by dask (retries=1).  Neither stops the campaign.
"""
from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

from ipmc_fmu.controller.reporting.results import project_version, write_csv, write_json
from ipmc_fmu.models.parameters import IPMCParams, check_parameter, parse_assignments
from ipmc_fmu.models.params_file import ParameterSet, parameter_set

METRICS = ("rms_error_m", "max_abs_error_m", "V_peak", "solver_failures")


def parse_spread(items: Sequence[str]) -> Dict[str, float]:
    """'r_0=0.2' -> {'r_0': 0.2} (relative half-width, 0 <= REL < 1)."""
    out = parse_assignments(items, "--spread", "REL")
    for name, r in out.items():
        if not 0.0 <= r < 1.0:
            raise ValueError(f"--spread {name}={r!r}: REL = {r!r} is outside the allowed range [0, 1)")
    if not out:
        raise ValueError("--spread needs at least one NAME=REL")
    return out


def draw(seed: int, n: int, spread: Dict[str, float], nominal: IPMCParams) -> List[Dict[str, float]]:
    """The plant parameters of samples 0..n-1 (independent of evaluation order)."""
    children = np.random.SeedSequence(int(seed)).spawn(n)
    samples = []
    for child in children:
        rng = np.random.Generator(np.random.PCG64(child))
        values = {}
        for name in sorted(spread):
            value = getattr(nominal, name) * rng.uniform(1.0 - spread[name], 1.0 + spread[name])
            check_parameter(name, value)
            values[name] = float(value)
        samples.append(values)
    return samples


@dataclass(frozen=True)
class CampaignSettings:
    """What a campaign runs: the samples drawn and the closed-loop run of each (picklable, sent to workers)."""

    samples: int  # number of parameter draws
    spread: Dict[str, float]  # NAME -> REL: the plant's NAME drawn uniformly within +-REL of nominal
    seed: int = 1  # seeds the draws and, offset by the sample index, each run's sensor noise
    scenario: str = "sine"
    controller: str = "mpc"
    duration: Optional[float] = None  # s per run; None: the scenario's
    realistic: bool = False
    params: Optional[ParameterSet] = None  # the strip the spread is drawn around (and the controller's); Table 1
    amplitude: Optional[float] = None  # m, of the sine (None: the thesis's)
    frequency: Optional[float] = None  # Hz, of the sine
    step_height: Optional[float] = None  # m, of the step
    reference: Optional[tuple] = None  # (times, y_ref) of --reference's file (scenarios.reference_table)

    def strip(self) -> ParameterSet:
        """The campaign's nominal parameter set."""
        return self.params if self.params is not None else parameter_set()

    def __post_init__(self) -> None:
        if not (isinstance(self.samples, int) and 1 <= self.samples <= MAX_SAMPLES):
            raise ValueError(f"--samples = {self.samples!r} is outside the allowed range [1, {MAX_SAMPLES}]")
        if not self.spread:
            raise ValueError("--spread needs at least one NAME=REL")

    def identity(self) -> dict:
        """What makes two campaigns the same one (all but the sample count), with the project version."""
        return {"seed": self.seed, "spread": dict(sorted(self.spread.items())), "scenario": self.scenario,
                "controller": self.controller, "duration": self.duration, "realistic": self.realistic,
                "version": project_version(), "parameters": self.strip().record(), **self.shape()}

    def shape(self) -> dict:
        """The reference's shape as given (a file's table by its SHA-256)."""
        import hashlib

        out = {k: getattr(self, k) for k in ("amplitude", "frequency", "step_height") if getattr(self, k) is not None}
        if self.reference is not None:
            out["reference_sha256"] = hashlib.sha256(repr(self.reference).encode()).hexdigest()
        return out


@dataclass(frozen=True)
class ClusterSettings:
    """Where a campaign runs: an existing dask scheduler, or a LocalCluster of `workers` processes."""

    scheduler: Optional[str] = None
    workers: Optional[int] = None  # LocalCluster size; None: one per core
    progress: bool = True
    limit: Optional[int] = None  # stop after this many new samples (tests of resuming)
    restart: bool = False  # discard what an earlier campaign left in the out folder
    connect_timeout: float = 5.0  # s to reach an existing scheduler

    def __post_init__(self) -> None:
        if self.workers is not None and not (isinstance(self.workers, int) and 1 <= self.workers <= 256):
            raise ValueError(f"--workers = {self.workers!r} is outside the allowed range [1, 256]")


MAX_SAMPLES = 100_000
CAMPAIGN_FILE = "campaign.json"
SWEEP_FILES = (CAMPAIGN_FILE, "results.csv", "summary.json", "sweep.png")


def fmu_bundle(fmu_dir: Path) -> Dict[str, bytes]:
    """The FMUs of a folder as bytes, to send to workers that do not see the client's files."""
    return {p.name: p.read_bytes() for p in sorted(Path(fmu_dir).glob("*.fmu"))}


def worker_fmu_dir(bundle: Dict[str, bytes]) -> Path:
    """A folder holding the bundle's FMUs on this worker, cached by content hash (written once per worker)."""
    import hashlib
    import tempfile

    digest = hashlib.sha256()
    for name in sorted(bundle):
        digest.update(name.encode() + b"\0" + hashlib.sha256(bundle[name]).digest())
    folder = Path(tempfile.gettempdir()) / "ipmc-fmu-cache" / digest.hexdigest()[:16]
    if not all((folder / n).is_file() for n in bundle):
        folder.mkdir(parents=True, exist_ok=True)
        for name, data in bundle.items():
            part = folder / f"{name}.{os.getpid()}.partial"
            part.write_bytes(data)
            os.replace(part, folder / name)  # concurrent workers on one machine write the same bytes
    return folder


def run_sample(index: int, params: Dict[str, float], fmus, campaign: CampaignSettings) -> dict:
    """One closed-loop run in a worker; never raises (a failure becomes a row with status 'failed').

    fmus: the FMU folder (a path this worker can see) or a bundle of FMU bytes (fmu_bundle)."""
    from ipmc_fmu.controller.experiments.closed_loop import run

    t0 = time.perf_counter()
    fmu_dir = worker_fmu_dir(fmus) if isinstance(fmus, dict) else Path(fmus)
    error = None
    for attempt in (1, 2):  # a failing sample is retried once
        try:
            r = run(fmu_dir, scenario=campaign.scenario, controller=campaign.controller,
                    duration=campaign.duration, realistic=campaign.realistic, mismatch=params,
                    seed=campaign.seed + index, params=campaign.strip(), amplitude=campaign.amplitude,
                    frequency=campaign.frequency, step_height=campaign.step_height,
                    reference_file=campaign.reference)
            s = r.summary
            status = "ok" if s["completed"] else "failed"
            row = {"sample": index, **params, **{m: s.get(m) for m in METRICS}, "wall_s": time.perf_counter() - t0,
                   "status": status, "attempts": attempt, "error": s.get("error"), "pid": os.getpid()}
            if status == "ok":
                return row
            error = s.get("error")
        except Exception as err:  # noqa: BLE001 - recorded, never fatal to the campaign
            error = f"{type(err).__name__}: {err}"
    return _failed_row(index, params, error, time.perf_counter() - t0, os.getpid())


def _failed_row(index: int, params: Dict[str, float], error: str, wall, pid) -> dict:
    return {"sample": index, **params, **{m: None for m in METRICS}, "wall_s": wall, "status": "failed",
            "attempts": 2, "error": error, "pid": pid}


def _sample_path(out: Path, index: int) -> Path:
    return out / "samples" / f"{index:05d}.json"


def done_samples(out: Path) -> Dict[int, dict]:
    """Rows already on disk (a half-written file is ignored and rerun)."""
    rows = {}
    for f in sorted((out / "samples").glob("*.json")):
        try:
            row = json.loads(f.read_text())
            rows[int(row["sample"])] = row
        except (ValueError, KeyError):
            continue
    return rows


class _Bar:
    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.enabled, self.t0 = total, enabled, time.perf_counter()

    def update(self, done: int) -> None:
        if not self.enabled:
            return
        frac = done / max(self.total, 1)
        rate = done / max(time.perf_counter() - self.t0, 1e-9)
        sys.stderr.write(f"\rsweep [{'#' * int(30 * frac):<30s}] {done}/{self.total} ({rate:.2f} samples/s)")
        if done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def sweep(fmu_dir: Path, out: Path, campaign: CampaignSettings, cluster: ClusterSettings = ClusterSettings(),
          log=lambda message: print(message, file=sys.stderr)) -> dict:
    """Run (or resume) a campaign; return the summary."""
    out = Path(out)
    done = _resume(out, campaign, fmu_hashes(fmu_dir), cluster.restart, log)
    params = draw(campaign.seed, campaign.samples, campaign.spread, campaign.strip().params())
    todo = [j for j in range(campaign.samples) if j not in done]
    if cluster.limit is not None:
        todo = todo[:cluster.limit]
    t0 = time.perf_counter()
    if todo:
        t0 = _run_on_cluster(fmu_dir, out, campaign, cluster, params, todo, done)
    wall = time.perf_counter() - t0
    return finish(out, done, campaign, len(todo), wall)


def fmu_hashes(fmu_dir: Path) -> Dict[str, dict]:
    """SHA-256 and GUID of every FMU of the folder: a campaign resumes only on the very FMUs it ran on."""
    from ipmc_fmu.controller.reporting.provenance import fmu_record

    return {name: fmu_record(data) for name, data in fmu_bundle(fmu_dir).items()}


def _resume(out: Path, campaign: CampaignSettings, fmus: Dict[str, dict], restart: bool, log) -> Dict[int, dict]:
    """The samples already done by this same campaign on the same FMUs; refuse anything else unless restart."""
    import shutil

    from ipmc_fmu.controller.reporting.results import check_output_dir

    check_output_dir(out, SWEEP_FILES)
    stored_file = out / CAMPAIGN_FILE
    has_samples = any((out / "samples").glob("*.json"))
    stored = json.loads(stored_file.read_text()) if stored_file.is_file() and has_samples else None
    if stored is None and has_samples:
        stored = {"unknown": "an earlier version's campaign"}  # (a campaign.json without samples holds nothing)
    identity = {**campaign.identity(), "fmus": fmus}
    if stored is not None and stored != identity:
        if not restart:
            diff = sorted(k for k in set(stored) | set(identity) if stored.get(k) != identity.get(k))
            raise ValueError(f"{out} holds another campaign (different {', '.join(diff)}: stored "
                             f"{ {k: _brief(k, stored.get(k)) for k in diff} }, now "
                             f"{ {k: _brief(k, identity.get(k)) for k in diff} }); use another --out, or --restart "
                             f"to discard it")
        log(f"ipmc: --restart: discarding the earlier campaign in {out}")
        shutil.rmtree(out / "samples", ignore_errors=True)
    (out / "samples").mkdir(parents=True, exist_ok=True)
    write_json(stored_file, identity)
    done = done_samples(out)
    beyond = sorted(j for j in done if j >= campaign.samples)
    if beyond:
        log(f"ipmc: {len(beyond)} samples already done beyond --samples {campaign.samples} are kept on disk but "
            f"not reported; raise --samples to include them")
        done = {j: r for j, r in done.items() if j < campaign.samples}
    return done


def _brief(key: str, value):
    """A campaign setting as an error message shows it: parameter sets and FMUs by their hashes' first digits."""
    if key == "parameters" and isinstance(value, dict):
        return f"{value.get('source')} ({str(value.get('sha256'))[:12]})"
    if key == "fmus" and isinstance(value, dict):
        return {name: str(h.get("sha256") if isinstance(h, dict) else h)[:12] for name, h in value.items()}
    return value


def _run_on_cluster(fmu_dir, out: Path, campaign: CampaignSettings, cluster: ClusterSettings, params, todo,
                    done) -> float:
    """Submit the samples still to do; write each row as it arrives; return the campaign's start time."""
    from dask.distributed import Client, LocalCluster, as_completed

    local = None
    if cluster.scheduler:
        try:
            client = Client(cluster.scheduler, timeout=cluster.connect_timeout)
        except (OSError, TimeoutError) as err:
            raise ValueError(f"--scheduler {cluster.scheduler}: no dask scheduler reachable within "
                             f"{cluster.connect_timeout:g} s ({type(err).__name__})") from None
    else:
        import logging

        # the workers' own logs stay quiet (a Ctrl-C would print their shutdown tracebacks): every failure of a
        # sample is recorded in its row, a lost worker's tasks are rerun
        local = LocalCluster(n_workers=cluster.workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                             dashboard_address=None, silence_logs=logging.CRITICAL)
        client = Client(local)
    t0 = time.perf_counter()  # the campaign's rate, not the cluster's start-up
    try:
        # the FMUs travel to the workers as bytes, once (a worker may not see the client's files)
        fmus = client.scatter(fmu_bundle(fmu_dir), broadcast=True) if cluster.scheduler else str(fmu_dir)
        futures = [client.submit(run_sample, j, params[j], fmus, campaign,
                                 key=f"ipmc-sample-{campaign.seed}-{j}-{time.time_ns()}", retries=1, pure=False)
                   for j in todo]
        index_of = {f.key: j for f, j in zip(futures, todo, strict=True)}
        bar = _Bar(campaign.samples, cluster.progress)
        bar.update(len(done))
        for fut in as_completed(futures):
            try:
                row = fut.result()
            except Exception as err:  # noqa: BLE001 - the worker died twice: record and go on
                j = index_of[fut.key]
                row = _failed_row(j, params[j], f"worker lost: {err}", None, None)
            write_json(_sample_path(out, row["sample"]), row)
            done[row["sample"]] = row
            bar.update(len(done))
    finally:
        client.close()
        if local is not None:
            local.close()
    return t0


def finish(out: Path, done: Dict[int, dict], campaign: CampaignSettings, ran: int, wall: float) -> dict:
    """results.csv, summary.json and sweep.png from the rows on disk."""
    rows = [done[j] for j in sorted(done)]
    names = sorted(campaign.spread)
    cols = {"sample": [r["sample"] for r in rows]}
    for n in names:
        cols[n] = [r[n] for r in rows]
    for m in METRICS + ("wall_s",):
        cols[m] = [np.nan if r.get(m) is None else r[m] for r in rows]
    cols["ok"] = [1.0 if r["status"] == "ok" else 0.0 for r in rows]
    cols["status"] = [r["status"] for r in rows]
    cols["error"] = [r.get("error") or "" for r in rows]
    write_csv(out / "results.csv", cols)
    ok = [r for r in rows if r["status"] == "ok"]
    pct = {}
    for m in METRICS:
        vals = np.array([r[m] for r in ok if r[m] is not None], dtype=float)
        pct[m] = ({f"p{q}": float(np.percentile(vals, q)) for q in (5, 50, 95, 99)} | {"max": float(vals.max())}
                  if vals.size else {})
    stored = json.loads((out / CAMPAIGN_FILE).read_text())
    summary = {"parameters": stored["parameters"], "fmus": stored["fmus"],
               "samples": campaign.samples, "completed": len(rows), "ok": len(ok), "failures": len(rows) - len(ok),
               "seed": campaign.seed, "spread": dict(campaign.spread),
               "distribution": "uniform factor in [1 - REL, 1 + REL] on the nominal",
               "ran_this_call": ran, "wall_s_this_call": wall,
               "samples_per_s_this_call": ran / wall if wall > 0 and ran else None, "percentiles": pct,
               "failed": [{"sample": r["sample"], "error": r["error"]} for r in rows if r["status"] != "ok"]}
    write_json(out / "summary.json", summary)
    if ok:
        _plot(out / "sweep.png", ok, names)
    return summary


def _plot(path: Path, ok: List[dict], names: List[str]) -> Path:
    import matplotlib

    from ipmc_fmu.controller.reporting.plots import save_figure

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 1 + len(names), figsize=(4 * (1 + len(names)), 3.2), squeeze=False)
    rms = np.array([r["rms_error_m"] for r in ok]) * 1e6
    axes[0, 0].hist(rms, bins=max(5, int(math.sqrt(len(rms)))))
    axes[0, 0].set_xlabel("RMS tracking error [um]")
    axes[0, 0].set_ylabel("samples")
    for k, n in enumerate(names, start=1):
        axes[0, k].plot([r[n] for r in ok], rms, ".")
        axes[0, k].set_xlabel(n)
        axes[0, k].set_ylabel("RMS error [um]")
    return save_figure(plt, fig, path)
