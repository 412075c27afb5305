"""The `ipmc` command line: its arguments (the work is in controller/cli/commands.py)."""
from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from typing import List, Optional

from models.variants import VARIANT_IDS

from controller.identification.fit import MAX_EVALUATIONS

from controller.cosim.master import INTERRUPT
from controller.cli.commands import cmd_build, cmd_control, cmd_demo, cmd_identify, cmd_simulate, cmd_sweep


PARAMS_HELP = "params.json (from `ipmc identify`): the strip of the plant FMU, the MPC and the EKF (default: Table 1)"


def parser() -> argparse.ArgumentParser:
    """The argument parser of `ipmc`."""
    ap = argparse.ArgumentParser(prog="ipmc", description="IPMC actuator FMUs and model-predictive control")
    ap.add_argument("--dist", default="dist", help="where the FMUs are (default: ./dist of the working directory)")
    sub = ap.add_subparsers(dest="command", required=True)

    _build_and_bench(sub)
    _identify(sub)
    _sweep(sub)
    _control(sub)
    return ap


def _build_and_bench(sub) -> None:
    b = sub.add_parser("build", help="build IPMC.fmu, IPMC_native.fmu, VoltageDriver.fmu, LaserSensor.fmu and the bench SSPs")
    b.add_argument("--params", type=Path, help="params.json (e.g. from `ipmc identify`) as IPMC.fmu defaults")
    b.set_defaults(func=cmd_build)

    s = sub.add_parser("simulate", help="run a thesis open-loop experiment on the bench SSP (fmpy)")
    s.add_argument("--bench", choices=["step", "sine"], required=True)
    s.add_argument("--out", required=True, help="output directory for results.csv and bench.png")
    s.add_argument("--duration", type=float, default=None, help="stop time in s (default: the thesis's)")
    s.add_argument("--params", type=Path, help="params.json (from `ipmc identify`): the strip of the bench's plant "
                                               "FMU (default: Table 1)")
    s.set_defaults(func=cmd_simulate)


def _identify(sub) -> None:
    i = sub.add_parser("identify", help="fit the model to lab records (CSV: time, V, i[, y_tip])")
    i.add_argument("data", nargs="+", type=Path,
                   help="one CSV per experiment, fitted jointly; separate experiments (each starting from rest) go in "
                        "separate files, not joined end to end in one")
    i.add_argument("--out", required=True, help="params.json to write (FMU parameter names)")
    i.add_argument("--plot", help="PNG of data, fitted model and residuals")
    i.add_argument("--guess", type=Path, help="params.json with initial guesses (default: Table 1)")
    i.add_argument("--max-evaluations", type=int, default=MAX_EVALUATIONS,
                   help="model evaluations per stage of the fit (default: %(default)s)")
    i.add_argument("--keep-partial", action="store_true",
                   help="write the best point reached even if the fit did not converge (exit status 0)")
    i.set_defaults(func=cmd_identify)


def _sweep(sub) -> None:
    w = sub.add_parser("sweep", help="Monte Carlo closed-loop runs over parameter spread (dask)")
    w.add_argument("--scenario", choices=["step", "sine"], default="sine")
    w.add_argument("--controller", choices=["mpc", "pid", "open-loop"], default="mpc")
    w.add_argument("--samples", type=int, required=True)
    w.add_argument("--spread", nargs="+", action="extend", required=True, metavar="NAME=REL",
                   help="plant parameter NAME drawn uniformly within +-REL of nominal")
    w.add_argument("--seed", type=int, default=1)
    w.add_argument("--params", type=Path, help="params.json (from `ipmc identify`): the strip, nominal for the MPC and "
                                               "the EKF, and the centre of --spread (default: Table 1)")
    w.add_argument("--duration", type=float, default=None, help="run length per sample in s")
    w.add_argument("--realistic", action="store_true")
    w.add_argument("--scheduler", help="address of an existing dask scheduler (default: a LocalCluster)")
    w.add_argument("--workers", type=int, help="LocalCluster workers (default: one per core)")
    w.add_argument("--no-progress", action="store_true")
    w.add_argument("--restart", action="store_true", help="discard an earlier, different campaign in --out")
    w.add_argument("--out", required=True)
    w.set_defaults(func=cmd_sweep)


def _control(sub) -> None:
    for name, helptext in (("control", "closed-loop control of the FMUs"),
                           ("demo", "build the FMUs and run the MPC on the sine scenario")):
        c = sub.add_parser(name, help=helptext)
        if name == "control":
            c.add_argument("--scenario", choices=["step", "sine", "file"], default="sine")
            c.add_argument("--controller", choices=["mpc", "pid", "open-loop"], default="mpc")
            c.add_argument("--reference", type=Path, help="CSV with columns time, y_ref (m) for --scenario file")
            c.add_argument("--compare", action="store_true", help="run mpc, pid and open-loop; write a table")
        c.add_argument("--realistic", action="store_true", help="sensor lag, quantisation and noise (5 um, seeded)")
        c.add_argument("--params", type=Path, help=PARAMS_HELP)
        c.add_argument("--mismatch", nargs="+", action="extend", default=[], metavar="NAME=FACTOR",
                       help="scale plant FMU parameters of the strip; the controller keeps the strip's model")
        c.add_argument("--duration", type=float, default=None, help="run length in s")
        c.add_argument("--horizon", type=int, default=20, help="MPC horizon (samples)")
        c.add_argument("--sample-time", type=float, default=None, help="controller sample time in s")
        c.add_argument("--prediction-model", default="physics",
                       choices=list(VARIANT_IDS),
                       help="the MPC's prediction model (the plant stays the physics FMU); docs/models.md")
        c.add_argument("--system", type=Path, help="system description JSON (default: the bench)")
        c.add_argument("--plant", choices=["python", "native"], default="python",
                       help="plant FMU of the bench: IPMC.fmu (python) or IPMC_native.fmu (native C)")
        c.add_argument("--seed", type=int, default=1)
        c.add_argument("--no-progress", action="store_true")
        c.add_argument("--out", default="out/demo" if name == "demo" else None, required=name == "control")
        c.set_defaults(func=cmd_control if name == "control" else cmd_demo)


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of the `ipmc` console script."""
    args = parser().parse_args(argv)
    previous = signal.signal(signal.SIGINT, _on_interrupt)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("ipmc: interrupted", file=sys.stderr)
        return 130
    except (ValueError, KeyError) as err:
        print(f"ipmc: error: {err.args[0] if isinstance(err, KeyError) and err.args else err}", file=sys.stderr)
        return 2
    except OSError as err:  # a file that cannot be read or written: name it
        text = f"{err.filename}: {err.strerror}" if getattr(err, "filename", None) and err.strerror else str(err)
        print(f"ipmc: error: {text}", file=sys.stderr)
        return 2
    finally:
        signal.signal(signal.SIGINT, previous)


def _on_interrupt(signum, frame) -> None:
    INTERRUPT.set()  # seen by the master after the step in progress, even if an in-process FMU swallowed it
    raise KeyboardInterrupt


if __name__ == "__main__":
    raise SystemExit(main())
