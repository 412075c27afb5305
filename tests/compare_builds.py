"""Compare two builds of dist/ (FMUs and SSPs): their files, model descriptions and numbers, bit for bit.

    python tests/compare_builds.py BEFORE_DIST AFTER_DIST [--rename OLD=NEW ...]

Every FMU (and every FMU inside an SSP) is compared member by member: modelDescription.xml with the guid and
the generation date masked, binaries with the FMU's guid masked, everything else byte for byte; `--rename`
maps member paths, and text inside the members, of both builds to one form (a moved file); a binary
that differs by its GUID differs by its GNU build-id (ELF) or checksum (PE) too, which are masked with it.  Then each
FMU runs its default
experiment in fmpy (the plants under the 171.4 mV step, the instruments under their own waveforms) and each
SSP its own in fmpy.ssp, and the two builds' outputs must be the same bits.  Exit status 1 on any difference.
"""
from __future__ import annotations

import argparse
import io
import re
import sys
import tempfile
import zipfile
from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np

GUID = re.compile(rb'(?:guid|instantiationToken)="([^"]*)"')  # noqa: Q000
DATE = re.compile(rb'generationDateAndTime="[^"]*"')
# each FMU's run: start values and a stop time (fmpy's default experiment otherwise)
RUNS = {"IPMC": {"V": 0.1714}, "IPMC_native": {"V": 0.1714}, "IPMC3": {"V": 0.1714},
        "VoltageDriver": {"mode": 2}, "VoltageDriver_native": {"mode": 2},
        "LaserSensor": {"y": 1e-3}, "LaserSensor_native": {"y": 1e-3},
        "IPMC_MPC": {"y_meas": 1e-3, "scenario": 2}}


def _guid(xml: bytes) -> bytes:
    m = GUID.search(xml)
    return m.group(1) if m else b""


def _build_id(data: bytes) -> bytes:
    """The GNU build-id of an ELF library (a hash of its contents: it changes with the GUID), or b""."""
    import subprocess

    with tempfile.NamedTemporaryFile(suffix=".so") as f:
        f.write(data)
        f.flush()
        out = subprocess.run(["readelf", "-n", f.name], capture_output=True, text=True).stdout
    m = re.search(r"Build ID:\s*([0-9a-f]+)", out)
    return bytes.fromhex(m.group(1)) if m else b""


def _masked(name: str, data: bytes, guid: bytes) -> bytes:
    if data[:4] == b"\x7fELF" and guid and guid in data:
        build_id = _build_id(data)
        if build_id:
            data = data.replace(build_id, b"*" * len(build_id))
    if data[:2] == b"MZ" and guid and guid in data:  # a PE's checksum covers the GUID
        import struct

        at = struct.unpack_from("<I", data, 0x3C)[0] + 88
        data = data[:at] + b"****" + data[at + 4:]
    if name.endswith(".xml") or name.endswith(".ssd"):
        data = DATE.sub(b'generationDateAndTime="*"', GUID.sub(lambda m: m.group(0).replace(m.group(1), b"*"), data))
    if guid:
        data = data.replace(guid, b"*" * len(guid))
    return data


def _rename(name: str, renames: List[Tuple[str, str]]) -> str:
    for old, new in renames:
        name = re.sub(old, new, name)
    return name


def compare_archives(a: bytes, b: bytes, label: str, renames: List[Tuple[str, str]]) -> List[str]:
    """The differences of two FMU or SSP archives, member by member (nested FMUs of an SSP recursively)."""
    za, zb = zipfile.ZipFile(io.BytesIO(a)), zipfile.ZipFile(io.BytesIO(b))
    ga = _guid(za.read("modelDescription.xml")) if "modelDescription.xml" in za.namelist() else b""
    gb = _guid(zb.read("modelDescription.xml")) if "modelDescription.xml" in zb.namelist() else b""
    names_a = {_rename(n, renames): n for n in za.namelist()}
    names_b = {_rename(n, renames): n for n in zb.namelist()}
    out = [f"{label}: only in the first: {n}" for n in sorted(set(names_a) - set(names_b))]
    out += [f"{label}: only in the second: {n}" for n in sorted(set(names_b) - set(names_a))]
    for name in sorted(set(names_a) & set(names_b)):
        da, db = za.read(names_a[name]), zb.read(names_b[name])
        if name.endswith(".fmu"):
            out += compare_archives(da, db, f"{label}/{name}", renames)
            continue
        if _rename(_masked(name, da, ga).decode("latin-1"), renames) != \
                _rename(_masked(name, db, gb).decode("latin-1"), renames):
            out.append(f"{label}: {name} differs")
    return out


def fmu_outputs(path: Path) -> Dict[str, np.ndarray]:
    """Every output of the FMU's run (RUNS), as fmpy records it."""
    from fmpy import read_model_description, simulate_fmu

    md = read_model_description(str(path))
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    ident = path.stem
    stop = 2.0 if ident != "IPMC_MPC" else 0.5
    r = simulate_fmu(str(path), start_values=RUNS.get(ident, {}), stop_time=stop, step_size=1e-3,
                     output=outputs, output_interval=1e-3)
    return {n: np.asarray(r[n]) for n in r.dtype.names}


def ssp_outputs(path: Path) -> Dict[str, np.ndarray]:
    """Every recorded value of the SSP's own experiment in fmpy.ssp."""
    from fmpy.ssp.simulation import simulate_ssp

    r = simulate_ssp(str(path), step_size=1e-3)
    return {n: np.asarray(r[n]) for n in r.dtype.names}


def _outputs_in_child(path: Path) -> Dict[str, np.ndarray]:
    """The run of one FMU or SSP in a fresh interpreter: Python FMUs of two builds must not share a process."""
    import subprocess

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.npz"
        subprocess.run([sys.executable, __file__, "--outputs", str(path), str(out)], check=True)
        with np.load(out) as data:
            return dict(data)


def compare_numbers(a: Path, b: Path) -> List[str]:
    """The differences of two FMUs' or SSPs' runs, value by value."""
    ra, rb = _outputs_in_child(a), _outputs_in_child(b)
    if set(ra) != set(rb):
        return [f"{a.name}: recorded other variables: {sorted(set(ra) ^ set(rb))}"]
    bad = [n for n in ra if ra[n].shape != rb[n].shape or ra[n].tobytes() != rb[n].tobytes()]
    print(f"{a.name}: {len(ra)} variables x {len(next(iter(ra.values())))} points, "
          f"{'the same bits' if not bad else 'DIFFERENT: ' + ', '.join(bad)}")
    return [f"{a.name}: {n} differs" for n in bad]


def main(argv=None) -> int:
    """Compare the builds in two folders; print every difference."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before", type=Path, nargs="?")
    ap.add_argument("after", type=Path, nargs="?")
    ap.add_argument("--rename", action="append", default=[], help="OLD=NEW (a regular expression of member paths)")
    ap.add_argument("--no-run", action="store_true", help="compare the files only")
    ap.add_argument("--outputs", nargs=2, type=Path, metavar=("FMU", "NPZ"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.outputs:  # a host without the project: each FMU runs on the code it carries
        sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in repr(f).lower()]
        sys.path[:] = [p for p in sys.path if "__editable__" not in p]
        fmu, npz = args.outputs
        np.savez(npz, **(ssp_outputs if fmu.suffix == ".ssp" else fmu_outputs)(fmu))
        return 0
    renames = [tuple(r.split("=", 1)) for r in args.rename]
    files = sorted(p.name for p in args.before.iterdir() if p.suffix in (".fmu", ".ssp"))
    missing = sorted({p.name for p in args.after.iterdir() if p.suffix in (".fmu", ".ssp")} ^ set(files))
    problems = [f"not in both: {m}" for m in missing]
    for name in files:
        if name in missing:
            continue
        diff = compare_archives((args.before / name).read_bytes(), (args.after / name).read_bytes(), name, renames)
        print(f"{name}: {'files the same' if not diff else f'{len(diff)} files differ'}")
        problems += diff
        if not args.no_run:
            problems += compare_numbers(args.before / name, args.after / name)
    for p in problems:
        print("DIFF", p)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
