"""Build the FMUs of this project into dist/: python build_fmu.py [--params params.json] [--dest DIR] [--platforms].

IPMC.fmu (pythonfmu), IPMC_native.fmu (C generated from models/), IPMC3.fmu (its FMI 3.0 twin), VoltageDriver.fmu,
LaserSensor.fmu and their
native twins, IPMC_MPC.fmu and ipmc_controller/, the open-loop and closed-loop SSPs.  The work is done by
`fmu_src.build`; `ipmc build` calls the same.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Optional

from ipmc_fmu.fmu_src.build import (
    build_all,
    build_driver,
    build_fmi3,
    build_ipmc,
    build_native,
    build_sensor,
    default_dist,
)

__all__ = ["build_all", "build_driver", "build_fmi3", "build_ipmc", "build_native", "build_sensor", "main"]


def main(argv: Optional[list] = None) -> int:
    """Command line: python build_fmu.py [--params params.json] [--dest DIR]."""
    ap = argparse.ArgumentParser(description="Build the ipmc-fmu FMUs into dist/")
    ap.add_argument("--params", type=Path, help="params.json whose values become IPMC.fmu's defaults")
    ap.add_argument("--dest", type=Path, default=None, help="output directory (default ./dist)")
    ap.add_argument("--platforms", choices=["host", "all"], default="host",
                    help="native binaries for this machine, or for every platform (zig; fmu_src/build/platforms.py)")
    args = ap.parse_args(argv)
    try:
        from ipmc_fmu.controller.experiments.closed_loop import controller_sources  # composition: the controller's C

        for path in build_all(args.dest or default_dist(), args.params, controller=controller_sources,
                              platforms=args.platforms):
            print(f"built {path}")
    except (ValueError, RuntimeError) as err:
        print(f"build_fmu: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
