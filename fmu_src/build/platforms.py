"""The binaries of the native FMUs: this machine's (cc, MinGW-w64) or every platform the Reference FMUs ship (zig).

`binaries(src, work, ident, levels, platforms)` compiles an FMU's C sources into one shared library per platform
and returns {binaries/ folder: file}.  platforms "host": linux64 with `cc` (and win64 with MinGW-w64 where it is
installed), the default of `ipmc build`.  platforms "all" (`ipmc build --platforms all`): cross-compiled with the
zig C compiler of the `ziglang` package for

    linux64        x86_64-linux-gnu, glibc 2.17 or newer (RHEL/Alma 7 and 8, Ubuntu 14.04 on)
    aarch64-linux  aarch64-linux-gnu, glibc 2.17 (the FMI 3.0 name of the platform; FMI 2.0 has none)
    win64          x86_64-windows-gnu (MinGW-w64 where it is installed, else zig)
    darwin64       one universal binary of x86_64-macos and aarch64-macos

Every library exports the fmi2* functions only and needs the C library and libm.
"""
from __future__ import annotations

import importlib.util
import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence, Union

from .object_cache import compile_object

MINGW = "x86_64-w64-mingw32-gcc"
PLATFORM_CHOICES = ("host", "all")
# binaries/ folder -> zig targets (two: one universal Mach-O) and the library's suffix
ZIG_TARGETS: Dict[str, tuple] = {
    "linux64": (("x86_64-linux-gnu.2.17",), ".so"),
    "aarch64-linux": (("aarch64-linux-gnu.2.17",), ".so"),
    "win64": (("x86_64-windows-gnu",), ".dll"),
    "darwin64": (("x86_64-macos", "aarch64-macos"), ".dylib"),
}
Compiler = Union[str, List[str]]


def have_mingw() -> bool:
    """True if the MinGW-w64 cross compiler for win64 is installed."""
    return shutil.which(MINGW) is not None


def zig() -> Optional[List[str]]:
    """The zig C compiler of the ziglang package as a command, or None if it is not installed."""
    if importlib.util.find_spec("ziglang") is None:
        return None
    return [sys.executable, "-m", "ziglang", "cc"]


def object_files(lib: Path, levels: Dict[str, str]) -> List[Path]:
    """The objects `compile_library` leaves beside lib, one per C file of levels (apart for each library)."""
    return [lib.parent / f"{lib.name}_{stem}.o" for stem in levels]


def compile_library(src: Path, out: Path, compiler: Compiler, windows: bool = False,
                    levels: Optional[Dict[str, str]] = None, target: Optional[str] = None) -> None:
    """Compile the C files of src (stem -> optimisation level) into one shared library exporting only fmi2*."""
    cc = [compiler] if isinstance(compiler, str) else list(compiler)
    if target:
        cc += ["-target", target]
    macos = bool(target and "macos" in target)
    # no fused multiply-add: clang (zig) would contract a*b+c on aarch64, and every platform computes the same bits
    flags = ["-std=c99", "-ffp-contract=off", "-Werror=implicit-function-declaration", "-DCASADI_SYMBOL_EXPORT=",
             f"-I{src}"] + (
        [] if windows else ["-fPIC", "-fvisibility=hidden"])
    levels = levels or {}
    objects = [str(obj) for obj in object_files(out, levels)]
    try:
        side_by_side([lambda stem=stem, level=level, obj=obj: compile_object(cc, [level, *flags], src / f"{stem}.c",
                                                                              Path(obj))
                      for (stem, level), obj in zip(levels.items(), objects, strict=True)])
        # MinGW's ld stamps the DLL with the time and bases it on a hash of the output's path: neither, so that
        # the same sources give the same bytes
        libs = (["-static-libgcc", "-Wl,--no-insert-timestamp", "-Wl,--disable-auto-image-base"]
                if windows and not target else ([] if windows or macos else ["-lm"]))
        subprocess.run([*cc, "-shared", "-o", str(out), *objects, *libs], check=True, capture_output=True, text=True)
    except FileNotFoundError:
        raise RuntimeError(f"no C compiler '{cc[0]}' found") from None
    except subprocess.CalledProcessError as err:
        raise RuntimeError(f"compiling {out.name}{f' for {target}' if target else ''} failed:\n"
                           f"{err.stderr[-4000:]}") from None


CPU_TYPES = {0x01000007: "x86_64", 0x0100000C: "arm64"}  # Mach-O cputype of the two Mac architectures


def universal(thin: Sequence[Path], out: Path) -> Path:
    """One universal (fat) Mach-O from thin ones, as `lipo -create` writes it: header, arch table, aligned slices."""
    slices = [p.read_bytes() for p in thin]
    align = 14  # 2^14 = 16 KiB, the page size of arm64 macOS
    offset = 1 << align
    table, body = b"", b""
    for data in slices:
        cputype, cpusubtype = struct.unpack("<ii", data[4:12])
        start = (offset + len(body) + (1 << align) - 1) // (1 << align) * (1 << align)
        body += b"\0" * (start - offset - len(body)) + data
        table += struct.pack(">iiIII", cputype, cpusubtype, start, len(data), align)
    header = struct.pack(">II", 0xCAFEBABE, len(slices)) + table
    out.write_bytes(header + b"\0" * (offset - len(header)) + body)
    return out


def mach_o_architectures(data: bytes) -> List[str]:
    """The architectures of a (universal or thin) Mach-O file."""
    if data[:4] == b"\xca\xfe\xba\xbe":
        n = struct.unpack(">I", data[4:8])[0]
        return [CPU_TYPES.get(struct.unpack(">i", data[8 + 20 * k:12 + 20 * k])[0], "?") for k in range(n)]
    return [CPU_TYPES.get(struct.unpack("<i", data[4:8])[0], "?")] if data[:4] == b"\xcf\xfa\xed\xfe" else []


def mach_o_exports(data: bytes) -> Dict[str, List[str]]:
    """Per architecture of a (universal or thin) Mach-O library: the external symbols it defines."""
    if data[:4] == b"\xca\xfe\xba\xbe":
        n = struct.unpack(">I", data[4:8])[0]
        slices = [struct.unpack(">iiIII", data[8 + 20 * k:28 + 20 * k]) for k in range(n)]
        return {CPU_TYPES.get(c, "?"): mach_o_exports(data[off:off + size])[CPU_TYPES.get(c, "?")]
                for c, _, off, size, _ in slices}
    cputype, _, _, ncmds = struct.unpack("<iiiI", data[4:20])
    out, at = [], 32
    for _ in range(ncmds):
        cmd, size = struct.unpack("<II", data[at:at + 8])
        if cmd == 0x2:  # LC_SYMTAB
            symoff, nsyms, stroff, _ = struct.unpack("<IIII", data[at + 8:at + 24])
            for k in range(nsyms):
                strx, ntype = struct.unpack("<IB", data[symoff + 16 * k:symoff + 16 * k + 5])
                if ntype & 0x01 and ntype & 0x0E == 0x0E:  # N_EXT, defined in a section
                    name = data[stroff + strx:data.index(b"\0", stroff + strx)].decode()
                    out.append(name[1:] if name.startswith("_") else name)
        at += size
    return {CPU_TYPES.get(cputype, "?"): out}


def side_by_side(jobs: Sequence[Callable[[], object]]) -> list:
    """Run independent jobs on every core; their results in order, the first failure raised."""
    if len(jobs) < 2:
        return [job() for job in jobs]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=max(1, min(len(jobs), os.cpu_count() or 1))) as pool:
        return [done.result() for done in [pool.submit(job) for job in jobs]]


def require(platforms: str) -> None:
    """ValueError for an unknown choice, RuntimeError naming the fix when "all" lacks zig: before any work."""
    if platforms not in PLATFORM_CHOICES:
        raise ValueError(f"platforms {platforms!r} is unknown; choose one of {', '.join(PLATFORM_CHOICES)}")
    if platforms == "all" and zig() is None:
        raise RuntimeError("--platforms all cross-compiles with zig: install it with `pip install ziglang` "
                           "(or `pip install ipmc-fmu[platforms]`)")


def binaries(src: Path, work: Path, ident: str, levels: Dict[str, str], platforms: str = "host",
             log=print) -> Dict[str, Path]:
    """Compile src for platforms ("host" or "all"): {binaries/ folder: shared library}."""
    require(platforms)
    out: Dict[str, Path] = {}
    if platforms == "host":
        out["linux64"] = work / f"{ident}.so"
        jobs = [lambda: compile_library(src, out["linux64"], os.environ.get("CC", "cc"), False, levels)]
        if have_mingw():
            out["win64"] = work / f"{ident}.dll"
            jobs.append(lambda: compile_library(src, out["win64"], MINGW, True, levels))
        else:
            log(f"note: {MINGW} not found (Debian package gcc-mingw-w64-x86-64): {ident}.fmu has no win64 binary")
        side_by_side(jobs)
        return out
    cc = zig()
    jobs = []  # (library, compiler, windows, target): independent, so they run side by side
    for folder, (targets, suffix) in ZIG_TARGETS.items():
        (work / folder).mkdir(parents=True, exist_ok=True)
        out[folder] = work / folder / f"{ident}{suffix}"
        if folder == "win64" and have_mingw():
            jobs.append((out[folder], MINGW, True, None))
        elif len(targets) == 1:
            jobs.append((out[folder], cc, folder == "win64", targets[0]))
        else:
            jobs += [(work / folder / f"{ident}-{t}{suffix}", cc, False, t) for t in targets]
    side_by_side([lambda lib=lib, comp=comp, win=win, t=t: compile_library(src, lib, comp, win, levels, t)
                  for lib, comp, win, t in jobs])
    targets, suffix = ZIG_TARGETS["darwin64"]
    universal([work / "darwin64" / f"{ident}-{t}{suffix}" for t in targets], out["darwin64"])
    return out
