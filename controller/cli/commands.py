"""What each `ipmc` subcommand does: the composition root, the one place that calls the build and the runs."""
from __future__ import annotations

import math
import sys
from pathlib import Path

from ipmc_fmu.fmu_src.build.ssp import SSP_FILES
from ipmc_fmu.models.parameters import IPMCParams

HORIZON_NOTE = 40  # longer horizons are said to cost more (controller.control.mpc.SYMBOLIC_QP_MAX)
RUN_FILES = ("results.csv", "summary.json", "control.png")  # what a closed-loop run writes
COMPARED = ("mpc", "pid", "open-loop")
COMPARE_FILES = ("comparison.md", "compare.png")


def fmus_for(args, params, needs=None) -> Path:
    """The folder of FMUs built for params (dist, or beside it), building what of `needs` (default: every file) is
    missing or stale."""
    from ipmc_fmu.controller.experiments.closed_loop import controller_sources
    from ipmc_fmu.fmu_src.build import ensure_built

    return ensure_built(Path(args.dist), params, log=lambda m: print(m, file=sys.stderr), controller=controller_sources,
                        needs=needs)


def run_needs(settings) -> list:
    """The project's FMUs a closed-loop run loads from --dist: the bench's, or those a system description names."""
    from ipmc_fmu.controller.experiments.closed_loop import bench_system
    from ipmc_fmu.fmu_src.build.dist import ALL_FILES, CONTROLLER_FILES

    system = settings.system or bench_system(settings.realistic, settings.seed, settings.plant, settings.coupling)
    return [c["fmu"] for c in system.components if c["fmu"] in ALL_FILES + CONTROLLER_FILES]


def strip_of(args):
    """The parameter set a command runs with: --params, or Table 1."""
    from ipmc_fmu.models.params_file import parameter_set

    return parameter_set(getattr(args, "params", None))


def cmd_build(args) -> int:
    """ipmc build [--params params.json]."""
    from ipmc_fmu.controller.experiments.closed_loop import controller_sources
    from ipmc_fmu.fmu_src.build import build_all, replaced_parameters
    from ipmc_fmu.fmu_src.build.dist import files_to_build, stale

    params = strip_of(args)
    dist = Path(args.dist)
    other = replaced_parameters(dist, params)
    if other:
        print(f"ipmc: replacing the FMUs of {other} in {dist} with those of {params.label()}", file=sys.stderr)
    names = files_to_build(controller_sources)
    todo = None if args.force else stale(dist, params, names, args.platforms)
    if todo == []:
        print(f"ipmc: the {len(names)} files in {dist} are up to date for {params.label()} (--force builds them again)")
        return 0
    for path in build_all(dist, params, controller=controller_sources, platforms=args.platforms, only=todo):
        print(f"built {path}")
    return 0


def cmd_simulate(args) -> int:
    """ipmc simulate --bench step|sine --out DIR."""
    from ipmc_fmu.controller.experiments.closed_loop import MAX_DURATION
    from ipmc_fmu.controller.experiments.open_loop import run_bench
    from ipmc_fmu.controller.reporting.results import check_output_dir

    d = args.duration
    if d is not None and not (math.isfinite(d) and 0 < d <= MAX_DURATION):
        raise ValueError(f"--duration = {d!r} s is outside the allowed range (0, {MAX_DURATION:g}] s")
    check_output_dir(Path(args.out), ("results.csv", "summary.json", "bench.png"))
    params = strip_of(args)
    folder = fmus_for(args, params, [SSP_FILES[args.bench]])
    for path in run_bench(folder / SSP_FILES[args.bench], args.bench, Path(args.out), args.duration,
                          params.record()).values():
        print(f"wrote {path}")
    return 0


def run_settings(args):
    """The RunSettings of an `ipmc control` / `ipmc demo` command line."""
    from ipmc_fmu.controller.control.mpc import MPCConfig
    from ipmc_fmu.controller.cosim.master import SystemDescription
    from ipmc_fmu.controller.experiments.closed_loop import RunSettings, parse_mismatch

    strip = strip_of(args)
    Ts = MPCConfig.Ts if args.sample_time is None else args.sample_time
    given = {k: getattr(args, k) for k in ("du_max", "q", "q_v", "r_u", "r_du", "command_steps")
             if getattr(args, k) is not None}
    cfg = MPCConfig(N=args.horizon, Ts=Ts, V_max=strip.params().V_max if args.V_max is None else args.V_max, **given)
    shape = {k: getattr(args, k, None) for k in ("amplitude", "frequency", "step_height")}
    return RunSettings(**shape, warn=lambda text: print(f"ipmc: warning: {text}", file=sys.stderr),
                       learn=args.learn == "on",
                       scenario=args.scenario, controller=args.controller, duration=args.duration,
                       realistic=args.realistic, mismatch=parse_mismatch(args.mismatch, strip.params()), mpc=cfg,
                       reference_file=getattr(args, "reference", None),
                       system=SystemDescription.load(args.system) if args.system else None, seed=args.seed,
                       progress=not args.no_progress, prediction_model=args.prediction_model, plant=args.plant,
                       params=strip, coupling=args.coupling)


def _um(v) -> str:
    return "n/a" if v is None else f"{v * 1e6:.2f}"


def cmd_control(args) -> int:
    """ipmc control ... (closed loop through the FMUs)."""
    from ipmc_fmu.controller.cosim.master import RunInterrupted
    from ipmc_fmu.controller.experiments.closed_loop import check_settings, compare, run, write_run
    from ipmc_fmu.controller.reporting.results import check_output_dir

    settings = run_settings(args)
    check_settings(settings)  # every mistake is reported before the build and the run
    out = Path(args.out)
    if getattr(args, "compare", False):
        check_output_dir(out, COMPARE_FILES)
        for kind in COMPARED:
            check_output_dir(out / kind, RUN_FILES)
    else:
        check_output_dir(out, RUN_FILES)
    if settings.controller == "mpc" and settings.mpc.N > HORIZON_NOTE:
        N = settings.mpc.N
        print(f"ipmc: note: --horizon {N}: each MPC sample solves a {N} x {N} QP in numpy (milliseconds; the "
              f"default horizon of 20 takes about 0.05 ms) and the first use compiles a longer prediction",
              file=sys.stderr)
    fmu_dir = fmus_for(args, settings.params, None if args.command == "demo" else run_needs(settings))
    if getattr(args, "compare", False):
        table = compare(fmu_dir, Path(args.out), settings)
        print(table.read_text())
        print(f"wrote {table}")
        return 0
    try:
        r = run(fmu_dir, settings)
    except RunInterrupted as stop:  # what ran is kept, marked as the part it is
        paths = write_run(stop.partial, out)
        print(f"ipmc: interrupted: {stop.partial.summary['error']}; {', '.join(p.name for p in paths.values() if p)} "
              f"in {out} hold the part that ran (summary.json: completed false, interrupted true)", file=sys.stderr)
        return 130
    paths = write_run(r, out)
    s = r.summary
    print(f"{args.controller} on {args.scenario}: rms error {_um(s['rms_error_m'])} um, "
          f"max {_um(s['max_abs_error_m'])} um, V_peak {s['V_peak']:.3f} V, "
          f"solve median {s['solve_ms_median']:.3f} ms, x{s['realtime_factor']:.1f} real time")
    per = s.get("rms_error_per_period_m") or []
    if per:  # a sine's: does the error settle (the learning layer converge), or grow?
        last = per[-5:]
        print(f"error per period: {_um(per[0])} um in the first, {_um(per[-1])} um in the last of {len(per)}; "
              f"{_um(math.sqrt(sum(v * v for v in last) / len(last)))} um over the last {len(last)}")
    for p in paths.values():
        if p:
            print(f"wrote {p}")
    if s.get("reachable") is False:
        print(f"ipmc: warning: {out_of_reach(s, settings)}; summary.json records reachable: false", file=sys.stderr)
    if s["error"]:
        print(f"ipmc: run stopped early: {s['error']}", file=sys.stderr)
        return 1
    return 0


def out_of_reach(s: dict, settings) -> str:
    """Why a finished run's reference was more than the strip could follow, and what it can follow."""
    sat = (f"the command was at +-{settings.mpc.V_max:g} V in {100 * s['saturated_fraction']:.0f} % of the "
           f"samples (the limit for a reachable reference: {100 * s['saturation_limit']:.0f} %; "
           f"{s.get('solver_failures', 0)} solver failures)")
    from ipmc_fmu.controller.experiments.closed_loop import sine_advice

    ref = s["reference"]
    if ref["kind"] == "sine":
        return (f"the reference is out of reach: {sat}; "
                f"{sine_advice(ref['amplitude_m'], ref['frequency_Hz'], s['follow_amplitude_m'])}")
    return (f"the reference is out of reach: it asks for more than {s['reach_m'] * 1e3:.3g} mm (the settled tip at "
            f"V_max = {settings.mpc.V_max:g} V, within the sensor range +-{settings.mpc.y_max * 1e3:g} mm) or for "
            f"faster moves than the command gives: {sat}")


def cmd_demo(args) -> int:
    """The README's main job: build the FMUs (what is missing or stale), run the MPC on the sine scenario."""
    args.scenario, args.controller, args.compare, args.reference = "sine", "mpc", False, None
    args.amplitude = args.frequency = args.step_height = None
    return cmd_control(args)


def cmd_identify(args) -> int:
    """ipmc identify DATA.csv ... --out params.json [--plot fit.png]."""
    from ipmc_fmu.controller.identification.fit import fit, load_record, plot_fit
    from ipmc_fmu.controller.reporting.results import check_output_file, write_json
    from ipmc_fmu.models.params_file import read_params

    check_output_file(Path(args.out))
    if args.plot:
        check_output_file(Path(args.plot))
    if not 1 <= args.max_evaluations <= 100000:
        raise ValueError(f"--max-evaluations = {args.max_evaluations!r} is outside the allowed range [1, 100000]")
    guess = IPMCParams().replace(**read_params(args.guess)) if args.guess else None
    from ipmc_fmu.controller.identification.lab_records import QUANTITIES, UNITS, parse_assignments

    columns = parse_assignments(args.columns, "--columns", dict.fromkeys(QUANTITIES))
    units = parse_assignments(args.units, "--units", UNITS)
    if not 1 <= args.decimate <= 1000:
        raise ValueError(f"--decimate = {args.decimate!r} is outside the allowed range [1, 1000]")
    records = [load_record(p, columns, units, args.decimate, args.initial_state) for p in args.data]
    for r in records:
        for note in r.notes:
            print(f"identify: {note}", file=sys.stderr)
    print(f"identify: fitting {sum(len(r.i) for r in records)} samples of {len(records)} record(s)", file=sys.stderr)
    result = fit(records, guess, max_evaluations=args.max_evaluations, log=lambda m: print(m, file=sys.stderr),
                 fit_offsets=args.fit_offsets, fit_delay=args.fit_delay, initial_state=args.initial_state)
    for name, e in result.estimates.items():
        print(f"{name:8s} {e.value:12.6g}   95 % [{e.ci95[0]:.6g}, {e.ci95[1]:.6g}]")
    if result.delay is not None:
        e = result.delay
        print(f"delay of y_tip behind i: {e.value:.4g} s   95 % [{e.ci95[0]:.4g}, {e.ci95[1]:.4g}]")
    for name, (volts, e) in result.initial_state.items():
        print(f"initial state of {name}: as after {volts:.4g} V held from rest for {e.value:.4g} s   95 % "
              f"[{e.ci95[0]:.4g}, {e.ci95[1]:.4g}]")
    for name, chans in result.offsets.items():
        for k, e in chans.items():
            print(f"offset {name} {k}: {e.value:.4g}   95 % [{e.ci95[0]:.4g}, {e.ci95[1]:.4g}]")
    for k, v in result.residual_rms.items():
        print(f"residual RMS {k}: {v:.4g}")
    for w in result.model_check:
        print(f"model check {w.record} {w.channel}: Ljung-Box Q = {w.Q:.4g} over {w.lags} lags, p = "
              f"{w.p_value:.2g}: {'white' if w.white else 'NOT white'}")
    for w in result.warnings:
        print(f"warning: {w}")
    if not result.converged and not args.keep_partial:
        print(f"ipmc: error: the fit did not converge within {args.max_evaluations} model evaluations per stage; "
              f"nothing written (raise --max-evaluations, or --keep-partial to write the best point reached)",
              file=sys.stderr)
        return 1
    write_json(Path(args.out), result.to_json(args.data))
    print(f"fitted in {result.evaluations} model evaluations ({result.seconds:.2f} s); wrote {args.out}")
    if args.plot:
        print(f"wrote {plot_fit(records, result, Path(args.plot))}")
    return 0


def cmd_design(args) -> int:
    """ipmc design --duration 60 --V-max 0.3 --rate 1000 --out exp.csv [--params params.json]."""
    from ipmc_fmu.controller.identification.design import PARAMETERS, DesignLimits, design, write_design
    from ipmc_fmu.controller.reporting.results import check_output_file
    from ipmc_fmu.models.params_file import read_params

    check_output_file(Path(args.out))
    strip = IPMCParams().replace(**read_params(args.params)) if args.params else IPMCParams()
    limits = DesignLimits(args.duration, args.rate, args.V_max, args.slew, args.y_max, args.noise_i, args.noise_y)
    d = design(strip, limits, args.seed)
    print(f"design: {limits.duration:g} s at {limits.rate:g} Hz within +-{limits.V_max:g} V and {limits.slew:g} V/s, "
          f"predicted |y_tip| <= {limits.y_max * 1e3:g} mm, white noise of {limits.noise_i:g} A and "
          f"{limits.noise_y:g} m assumed, for {args.params or 'Table 1'}; {d.evaluations} model evaluations")
    kinds = list(d.half_widths)
    print("predicted 95 % half-width, % of the value")
    print(f"{'parameter':10s}" + "".join(f"{k:>14s}" for k in kinds))
    for name in PARAMETERS:
        print(f"{name:10s}" + "".join(f"{_percent(d.half_widths[k][name]):>14s}" for k in kinds))
    print(f"{'peak y_tip':10s}" + "".join(f"{d.peak_deflection[k] * 1e3:>11.3g} mm" for k in kinds))
    write_design(Path(args.out), d)
    print(f"wrote {args.out} ({len(d.V)} samples): drive the strip with it, record time, V, i, y_tip and fit them "
          f"with `ipmc identify`")
    return 0


def _percent(rel: float) -> str:
    return "not determined" if not rel < 10.0 else f"{100 * rel:.3g}"


def cmd_sweep(args) -> int:
    """ipmc sweep ... (Monte Carlo closed-loop campaign on dask)."""
    from ipmc_fmu.controller.control.scenarios import reference_table
    from ipmc_fmu.controller.experiments.closed_loop import RunSettings, check_settings
    from ipmc_fmu.controller.experiments.sweep import CampaignSettings, ClusterSettings, parse_spread, sweep

    strip = strip_of(args)
    shape = {k: getattr(args, k) for k in ("amplitude", "frequency", "step_height")}
    table = reference_table(args.reference) if args.reference is not None else None
    campaign = CampaignSettings(samples=args.samples, spread=parse_spread(args.spread), seed=args.seed,
                                scenario=args.scenario, controller=args.controller, duration=args.duration,
                                realistic=args.realistic, params=strip, reference=table, **shape)
    check_settings(RunSettings(scenario=campaign.scenario, controller=campaign.controller, duration=campaign.duration,
                               reference_file=table, params=strip, **shape))
    cluster = ClusterSettings(scheduler=args.scheduler, workers=args.workers, progress=not args.no_progress,
                              restart=args.restart)
    from ipmc_fmu.controller.experiments.sweep import SWEEP_FILES
    from ipmc_fmu.controller.reporting.results import check_output_dir

    check_output_dir(Path(args.out), SWEEP_FILES)
    summary = sweep(fmus_for(args, strip, run_needs(RunSettings(realistic=args.realistic, seed=args.seed))),
                    Path(args.out), campaign, cluster)
    p = summary["percentiles"].get("rms_error_m", {})
    print(f"{summary['ok']}/{summary['samples']} samples ok, {summary['failures']} failed; RMS error p50 "
          f"{p.get('p50', float('nan')) * 1e6:.2f} um, p95 {p.get('p95', float('nan')) * 1e6:.2f} um")
    print(f"wrote {Path(args.out) / 'results.csv'}, summary.json, sweep.png")
    return 0
