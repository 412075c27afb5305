"""The `ipmc` command line: its arguments (the work is in controller/cli/commands.py)."""
from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from typing import List, Optional

from ipmc_fmu.controller.cli.commands import (
    cmd_build,
    cmd_control,
    cmd_demo,
    cmd_design,
    cmd_identify,
    cmd_simulate,
    cmd_sweep,
)
from ipmc_fmu.controller.control.mpc import COMMAND_STEPS_LITERATURE, R_DU, R_DU_LITERATURE, MPCConfig
from ipmc_fmu.controller.cosim.master import INTERRUPT
from ipmc_fmu.controller.identification.design import DesignLimits
from ipmc_fmu.controller.identification.fit import MAX_EVALUATIONS
from ipmc_fmu.models.experiments import CLOSED_LOOP, EXPERIMENTS, SINE_AMPLITUDE, SINE_FREQUENCY, STEP_HEIGHT
from ipmc_fmu.models.variants import VARIANT_IDS

PARAMS_HELP = "params.json (from `ipmc identify`): the strip of the plant FMU, the MPC and the EKF (default: Table 1)"
DIST_HELP = "folder of the FMUs (built there when missing or stale)"
SEED_MAX = 2**31 - 1  # the LaserSensor's seed is an FMI Integer (32-bit)


class _Help(argparse.HelpFormatter):
    """--help shows every default (units are in the help texts)."""

    def _get_help_string(self, action) -> str:
        text = action.help or ""
        if "default:" not in text and action.default not in (None, False, argparse.SUPPRESS) \
                and action.option_strings:
            text += " (default: %(default)s)"
        return text


class _Parser(argparse.ArgumentParser):
    """Every usage mistake is one line, `ipmc: error: ...`, with what was meant where it can be guessed (exit 2)."""

    commands: dict = {}  # subcommand name -> its parser, for the options a mistyped one may have meant
    argv: List[str] = []

    def error(self, message: str):  # argparse's own: the usage, then the message
        raise SystemExit(_usage_error(self, message))

    def parse_args(self, args=None, namespace=None):
        _Parser.argv = list(sys.argv[1:] if args is None else args)
        ns, extras = self.parse_known_args(args, namespace)
        if extras:
            target = self.commands.get(getattr(ns, "command", None), self)
            raise SystemExit(_usage_error(target, f"unrecognized arguments: {' '.join(extras)}"))
        return ns


def _options(parser: argparse.ArgumentParser) -> List[str]:
    return [o for a in parser._actions for o in a.option_strings]


def _usage_error(parser: argparse.ArgumentParser, message: str) -> int:
    """Print argparse's complaint as one line with a hint; the exit status of a usage mistake."""
    import difflib
    import re

    hint = ""
    unknown = re.match(r"unrecognized arguments: (.*)", message)
    if message.startswith("the following arguments are required"):  # perhaps because one was mistyped
        typed = [w.split("=")[0] for w in _Parser.argv
                 if w.startswith("--") and w.split("=")[0] not in _options(parser)]
        close = [m for w in typed for m in difflib.get_close_matches(w, _options(parser), n=1, cutoff=0.6)]
        hint = f"; did you mean {' or '.join(close)} (for {' '.join(typed)})?" if close else ""
    if unknown:
        words = [w.split("=")[0] for w in unknown.group(1).split() if w.startswith("-")]
        close = [m for w in words for m in difflib.get_close_matches(w, _options(parser), n=1, cutoff=0.6)]
        hint = f"; did you mean {' or '.join(close)}?" if close else f"; `{parser.prog} --help` lists the options"
    choice = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
    if choice:
        choices = [c.strip(" '") for c in choice.group(2).split(",")]
        close = difflib.get_close_matches(choice.group(1), choices, n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]}?" if close else ""
    number = re.search(r"argument (\S+): invalid (float|int) value: '([^']*)'", message)
    if number:
        hint = _number_hint(number.group(1), number.group(2), number.group(3))
    print(f"ipmc: error: {parser.prog.replace('ipmc ', '') + ': ' if parser.prog != 'ipmc' else ''}{message}{hint}",
          file=sys.stderr)
    return 2


SI_PREFIX = {"": 1.0, "m": 1e-3, "u": 1e-6, "µ": 1e-6, "n": 1e-9, "k": 1e3}


def _number_hint(option: str, kind: str, text: str) -> str:
    """What to write instead of a number with a unit (10ms, 3 mm): the value in the option's SI unit."""
    import re

    unit = {"--duration": "s", "--sample-time": "s"}.get(option, "")
    m = re.fullmatch(r"\s*([-+]?[0-9.]+(?:[eE][-+]?[0-9]+)?)\s*(k|m|u|µ|n)?(s|m|V|Hz)?\s*", text)
    if kind == "float" and m and (m.group(2) or m.group(3)):
        try:
            value = float(m.group(1)) * SI_PREFIX[m.group(2) or ""]
        except ValueError:
            value = None
        si = m.group(3) or unit
        if value is not None:
            return f"; values are plain numbers in {si or 'SI units'}: {option} {value:g}"
    return f"; give a plain {'number' if kind == 'float' else 'whole number'}{f' in {unit}' if unit else ''}"


def _sub(sub, name: str, helptext: str) -> argparse.ArgumentParser:
    """A subcommand that also takes the global --dist (before or after its name)."""
    p = sub.add_parser(name, help=helptext, description=helptext, formatter_class=_Help)
    _Parser.commands[name] = p
    p.add_argument("--dist", default=argparse.SUPPRESS, help=DIST_HELP + " (default: ./dist)")
    return p


def parser() -> argparse.ArgumentParser:
    """The argument parser of `ipmc`."""
    from ipmc_fmu.controller.reporting.results import project_version

    ap = _Parser(prog="ipmc", description="IPMC actuator FMUs and model-predictive control", formatter_class=_Help)
    ap.add_argument("--version", action="version", version=f"ipmc {project_version()}")
    ap.add_argument("--dist", default="dist", help=DIST_HELP)
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)

    _build_and_bench(sub)
    _identify(sub)
    _design(sub)
    _sweep(sub)
    _control(sub)
    return ap


def _run_options(c: argparse.ArgumentParser, out: str, choose: bool = True) -> None:
    """The options every closed-loop command shares, with the same defaults (choose: scenario and controller)."""
    if choose:
        _choices(c)
    c.add_argument("--params", type=Path, help=PARAMS_HELP)
    c.add_argument("--duration", type=float, default=None,
                   help=f"run length in s (default: the scenario's, {CLOSED_LOOP['sine']['stop_time']:g} s sine, "
                        f"{CLOSED_LOOP['step']['stop_time']:g} s step, a reference file's last time)")
    c.add_argument("--realistic", action="store_true",
                   help="the bench's real instruments: sensor lag 2 ms, 10 um resolution, 5 um noise (seeded), "
                        "16-bit DAC")
    c.add_argument("--seed", type=int, default=1, help=f"seed of the sensor noise, 0 .. {SEED_MAX}")
    c.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    c.add_argument("--out", default=out, help="output folder")


def _choices(c: argparse.ArgumentParser) -> None:
    c.add_argument("--scenario", choices=["step", "sine", "file"], default=None,
                   help="reference to track: the 4.5 mm step, the 3 mm / 0.6 Hz sine, or --reference's file "
                        "(default: sine)")
    c.add_argument("--reference", type=Path,
                   help="CSV with columns time (s), y_ref (m): the reference instead of --scenario")
    c.add_argument("--amplitude", type=float, default=None,
                   help=f"the sine's amplitude in m (default: {SINE_AMPLITUDE:g})")
    c.add_argument("--frequency", type=float, default=None,
                   help=f"the sine's frequency in Hz, below half the sample rate (default: {SINE_FREQUENCY:g})")
    c.add_argument("--step-height", dest="step_height", type=float, default=None,
                   help=f"the step's height in m (default: {STEP_HEIGHT:g})")
    c.add_argument("--controller", choices=["mpc", "pid", "open-loop"], default=None,
                   help="controller (default: mpc)")


def _build_and_bench(sub) -> None:
    b = _sub(sub, "build", "build the FMUs (Python and native), IPMC_MPC.fmu, the controller's C and the bench SSPs")
    b.add_argument("--params", type=Path, help="params.json (e.g. from `ipmc identify`): the FMUs' defaults "
                                               "(default: Table 1)")
    b.add_argument("--platforms", choices=["host", "all"], default="host",
                   help="binaries of the native FMUs: host = this machine (and win64 with MinGW-w64), all = Linux "
                        "x86-64 and aarch64 (glibc >= 2.17), Windows x64, macOS x86-64 + arm64, cross-compiled with "
                        "zig (pip install ziglang; about 4 minutes)")
    b.add_argument("--force", action="store_true",
                   help="build every file again (by default only what is missing, changed or built from other "
                        "source, parameters or platforms)")
    b.set_defaults(func=cmd_build)

    s = _sub(sub, "simulate", "run a thesis open-loop experiment on the bench SSP (fmpy)")
    s.add_argument("--bench", choices=["step", "sine"], required=True,
                   help="the 171.4 mV step (Fig. 25) or the 150 mV / 0.6 Hz sine (Figs. 26-27)")
    s.add_argument("--params", type=Path, help="params.json (from `ipmc identify`): the strip of the bench's plant "
                                               "FMU (default: Table 1)")
    s.add_argument("--duration", type=float, default=None,
                   help=f"stop time in s (default: the experiment's, {EXPERIMENTS['step']['stop_time']:g} s step, "
                        f"{EXPERIMENTS['sine']['stop_time']:g} s sine)")
    s.add_argument("--out", default="out/simulate", help="output folder for results.csv, summary.json, bench.png")
    s.set_defaults(func=cmd_simulate)


def _identify(sub) -> None:
    i = _sub(sub, "identify", "fit the model to lab records (CSV: time (s), V (V), i (A)[, y_tip (m)])")
    i.add_argument("data", nargs="+", type=Path,
                   help="one CSV per experiment, fitted jointly; separate experiments (each starting from rest) go in "
                        "separate files, not joined end to end in one")
    i.add_argument("--out", default="params.json", help="params.json to write (FMU parameter names)")
    i.add_argument("--plot", help="PNG of data, fitted model and residuals")
    i.add_argument("--guess", type=Path, help="params.json with initial guesses (default: Table 1)")
    i.add_argument("--max-evaluations", type=int, default=MAX_EVALUATIONS,
                   help="model evaluations per stage of the fit, 1 .. 100000")
    i.add_argument("--keep-partial", action="store_true",
                   help="write the best point reached even if the fit did not converge (exit status 0)")
    i.add_argument("--fit-offsets", action="store_true",
                   help="also fit a constant offset of each record's current and deflection readings (a sensor's "
                        "zero, an amplifier's offset), reported with 95 %% intervals")
    i.add_argument("--fit-delay", action="store_true",
                   help="also fit a delay of the deflection channel behind the current (a sensor's lag, up to "
                        "50 ms), reported with its 95 %% interval")
    i.add_argument("--columns", help="the file's names of the columns, e.g. time=t,V=u_cmd,i=I_shunt,y_tip=laser "
                                     "(default: time, V, i, y_tip, or t, u, current, y)")
    i.add_argument("--units", help="units of the columns, e.g. time=ms,i=mA,y_tip=um (time: s ms us; V: V mV; i: "
                                   "A mA uA; y_tip: m mm um; default: SI, or the unit in the header, e.g. time_ms, "
                                   "i [mA])")
    i.add_argument("--decimate", type=int, default=1,
                   help="keep every N-th sample (i and y_tip there, V the mean over each new step), 1 .. 1000: a "
                        "10 kHz record fitted at 1 kHz with 10; 1 fits every sample")
    i.add_argument("--initial-state", dest="initial_state", choices=["rest", "fit"], default="rest",
                   help="rest: every record starts from rest (one that does not is refused); fit: each record's "
                        "initial state is estimated, as its first voltage held from rest for a fitted time (a "
                        "record whose first seconds were cut off)")
    i.set_defaults(func=cmd_identify)


def _design(sub) -> None:
    d = _sub(sub, "design", "write a voltage record for the lab that pins the strip's parameters down (D-optimal) "
                            "and print each parameter's predicted 95 % interval beside a plain step's")
    lim = DesignLimits()
    d.add_argument("--duration", type=float, default=lim.duration, help="record length in s, 1 .. 3600")
    d.add_argument("--rate", type=float, default=lim.rate, help="sample rate in Hz, 10 .. 100000")
    d.add_argument("--V-max", dest="V_max", type=float, default=lim.V_max,
                   help="largest |V| in V, up to the strip's V_max")
    d.add_argument("--slew", type=float, default=lim.slew,
                   help="largest rate of change of V in V/s (the MPC's 0.5 V per 10 ms)")
    d.add_argument("--y-max", dest="y_max", type=float, default=lim.y_max,
                   help="largest predicted |y_tip| in m (the laser sensor's half range)")
    d.add_argument("--noise-i", dest="noise_i", type=float, default=lim.noise_i,
                   help="white noise of the current reading assumed, in A")
    d.add_argument("--noise-y", dest="noise_y", type=float, default=lim.noise_y,
                   help="white noise of the deflection reading assumed, in m")
    d.add_argument("--params", type=Path, help="params.json (e.g. from `ipmc identify`): the strip the record is "
                                               "designed for (default: Table 1)")
    d.add_argument("--seed", type=int, default=1, help=f"seed of the search, 0 .. {SEED_MAX}")
    d.add_argument("--out", default="experiment.csv", help="CSV to write: columns time (s), V (V)")
    d.set_defaults(func=cmd_design)


def _sweep(sub) -> None:
    w = _sub(sub, "sweep", "Monte Carlo closed-loop runs over parameter spread (dask)")
    _run_options(w, "out/sweep")
    w.add_argument("--samples", type=int, required=True, help="parameter draws, 1 .. 100000")
    w.add_argument("--spread", nargs="+", action="extend", required=True, metavar="NAME=REL",
                   help="plant parameter NAME drawn uniformly within +-REL of the strip's value (0 <= REL < 1)")
    w.add_argument("--scheduler", help="address of an existing dask scheduler (default: a LocalCluster)")
    w.add_argument("--workers", type=int, help="LocalCluster workers, 1 .. 256 (default: one per core)")
    w.add_argument("--restart", action="store_true", help="discard an earlier, different campaign in --out")
    w.set_defaults(func=cmd_sweep)


def _control(sub) -> None:
    for name, helptext in (("control", "closed-loop control of the FMUs"),
                           ("demo", "build the FMUs (what is missing) and run the MPC on the sine scenario")):
        c = _sub(sub, name, helptext)
        if name == "control":
            _run_options(c, "out/control")
            c.add_argument("--compare", action="store_true",
                           help="run mpc, pid and open-loop; write comparison.md (um) and compare.png")
        else:
            _run_options(c, "out/demo", choose=False)  # the sine under MPC
        c.add_argument("--mismatch", nargs="+", action="extend", default=None, metavar="NAME=FACTOR",
                       help="scale the bench plant's parameters from the strip's; the controller keeps the strip's "
                            "model")
        c.add_argument("--horizon", type=int, default=None,
                       help=f"MPC horizon in samples, 1 .. 200 (default: {MPCConfig.N})")
        c.add_argument("--sample-time", type=float, default=None,
                       help=f"controller sample time in s, a multiple of 1 ms up to 1 s (default: {MPCConfig.Ts:g})")
        cfg = MPCConfig()
        for option, dest, value, what in (("--V-max", "V_max", None, "the command's limit in V, up to the strip's "
                                                                       "V_max (default: the strip's V_max)"),
                                          ("--du-max", "du_max", cfg.du_max, "the command's largest change per "
                                                                             "sample in V"),
                                          ("--q", "q", cfg.q, "MPC weight per mm^2 of tracking error"),
                                          ("--q-v", "q_v", cfg.q_v, "MPC weight per mm^2 of change of the tracking "
                                                                    "error between samples"),
                                          ("--r-u", "r_u", cfg.r_u, "MPC weight per V^2 of command"),
                                          ("--r-du", "r_du", None, f"MPC weight per V^2 of change per sample "
                                                                   f"(default: {R_DU:g}; {R_DU_LITERATURE:g} with a "
                                                                   "literature prediction model)")):
            c.add_argument(option, dest=dest, type=float, default=None,
                           help=what if value is None else f"{what} (default: {value:g})")
        c.add_argument("--command-steps", dest="command_steps", type=int, default=None,
                       help="how the command moves over a sample: 1 held, S from the last command to the new one in "
                            "S equal steps, S dividing the sample's communication steps; docs/model.md C17 "
                            f"(default: 1; {COMMAND_STEPS_LITERATURE} with a literature prediction model)")
        c.add_argument("--learn", choices=["off", "on"], default="off",
                       help="on: the MPC learns a periodic reference's repeating error in its odd harmonics up to "
                            "the 13th, from each half period, through the loop's response it measures, and moves the "
                            "reference it tracks by it (docs/model.md C5, C8, C9, C18; the tip's error, the bench "
                            "sensor's lag taken out; realistic sine, last five periods: the same strip 3.7 -> 1.9 "
                            "um, a prediction model that is wrong, e.g. xiao: 294 -> 11.8 um); idle for references "
                            "with no period")
        c.add_argument("--prediction-model", default=None, choices=list(VARIANT_IDS),
                       help="the MPC's prediction model (the plant stays the physics FMU; default: physics); "
                            "docs/models.md")
        c.add_argument("--system", type=Path, help="system description JSON of your own FMUs (default: the bench)")
        c.add_argument("--plant", choices=["python", "native"], default=None,
                       help="plant FMU of the bench: IPMC.fmu (python) or IPMC_native.fmu (native C) "
                            "(default: python)")
        c.add_argument("--coupling", choices=["gauss-seidel", "jacobi"], default=None,
                       help="how the master steps the bench: gauss-seidel (no delay inside the loop, default) or "
                            "jacobi (one communication step per connection, as the SSP hosts step; the MPC predicts "
                            "over those "
                            "delays, as IPMC_MPC.fmu does in the closed-loop SSPs)")
        c.set_defaults(func=cmd_control if name == "control" else cmd_demo)


def check_arguments(args) -> None:
    """Options that do not apply to the chosen mode, and values out of range: ValueError before any work."""
    for option in ("dist", "out"):
        if getattr(args, option, None) is not None and str(getattr(args, option)).strip() == "":
            raise ValueError(f"--{option} is empty; give a folder (e.g. --{option} {option})")
    seed = getattr(args, "seed", None)
    if seed is not None and not 0 <= seed <= SEED_MAX:
        raise ValueError(f"--seed = {seed} is outside the allowed range [0, {SEED_MAX}]")
    if getattr(args, "reference", None) is not None:
        if args.scenario not in (None, "file"):
            raise ValueError(f"--reference {args.reference} replaces --scenario {args.scenario}; give one of them")
        args.scenario = "file"
    if hasattr(args, "scenario"):
        args.scenario = args.scenario or "sine"
    if getattr(args, "compare", False) and args.controller is not None:
        raise ValueError(f"--compare runs mpc, pid and open-loop; --controller {args.controller} does not apply")
    if hasattr(args, "controller"):
        args.controller = args.controller or "mpc"
    if args.command not in ("control", "demo"):
        return
    mpc_only = {"--horizon": args.horizon, "--prediction-model": args.prediction_model, "--du-max": args.du_max,
                "--learn": "on" if args.learn == "on" else None,
                "--q": args.q, "--q-v": args.q_v, "--r-u": args.r_u, "--r-du": args.r_du,
                "--command-steps": args.command_steps}
    if getattr(args, "controller", "mpc") != "mpc":
        given = [k for k, v in mpc_only.items() if v is not None]
        if given:
            raise ValueError(f"{', '.join(given)} applies to --controller mpc only, not {args.controller}")
    if args.system is not None:
        given = [k for k, v in (("--plant", args.plant), ("--mismatch", args.mismatch or None),
                                ("--realistic", args.realistic or None), ("--coupling", args.coupling))
                 if v is not None]
        if given:
            raise ValueError(f"{', '.join(given)} apply to the built-in bench only; with --system {args.system} "
                             f"set the plant and its start values in the system description")
    args.mismatch = args.mismatch or []
    args.horizon = MPCConfig.N if args.horizon is None else args.horizon
    args.sample_time = MPCConfig.Ts if args.sample_time is None else args.sample_time
    args.prediction_model = args.prediction_model or "physics"
    args.plant = args.plant or "python"
    args.coupling = args.coupling or "gauss-seidel"


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of the `ipmc` console script."""
    import asyncio

    previous = signal.signal(signal.SIGINT, _on_interrupt)
    try:
        args = parser().parse_args(argv)
        check_arguments(args)
        return args.func(args)
    except (KeyboardInterrupt, asyncio.CancelledError):  # dask's client cancels with the latter
        print("ipmc: interrupted", file=sys.stderr)
        return 130
    except (ValueError, KeyError) as err:
        print(f"ipmc: error: {err.args[0] if isinstance(err, KeyError) and err.args else err}", file=sys.stderr)
        return 2
    except OSError as err:  # a file that cannot be read or written: name it
        text = f"{err.filename}: {err.strerror}" if getattr(err, "filename", None) and err.strerror else str(err)
        print(f"ipmc: error: {text}", file=sys.stderr)
        return 2
    except RuntimeError as err:  # a tool the build needs is missing or failed (a compiler, zig): what and how to fix
        print(f"ipmc: error: {err}", file=sys.stderr)
        return 1
    finally:
        signal.signal(signal.SIGINT, previous)


def _on_interrupt(signum, frame) -> None:
    INTERRUPT.set()  # seen by the master after the step in progress, even if an in-process FMU swallowed it
    raise KeyboardInterrupt


if __name__ == "__main__":
    raise SystemExit(main())
