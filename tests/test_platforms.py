"""The native FMUs built for every platform (`ipmc build --platforms all`, zig): glibc 2.17, aarch64 under qemu-user
with the same numbers, Windows under Wine, macOS universal binaries exporting the FMI functions."""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_build
from hosts import HOST_C, describe, describe3, host_rows, run_c_host, unpack, unpack3

from ipmc_fmu.fmu_src.build.platforms import ZIG_TARGETS, mach_o_architectures, mach_o_exports, zig

NATIVE = {"IPMC_native": ("V", 0.1714, ["i", "y_tip", "v_shunt"]), "IPMC_MPC": ("y_meas", 1e-3, ["V_cmd", "t_sample"]),
          "VoltageDriver_native": ("V_cmd", 1.234, ["V"]), "LaserSensor_native": ("y", 2e-3, ["y_meas", "v_out"])}
FMI2_CS = ["fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate", "fmi2FreeInstance",
           "fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
           "fmi2Reset", "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal",
           "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate",
           "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
           "fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives",
           "fmi2DoStep", "fmi2CancelStep", "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus",
           "fmi2GetBooleanStatus", "fmi2GetStringStatus"]


@pytest.fixture(scope="module")
def every_platform(fmu_dir, tmp_path_factory) -> Path:
    """The four native FMUs with the binaries of every platform (what `ipmc build --platforms all` writes)."""
    if zig() is None:
        pytest.skip("the ziglang package is not installed (pip install ziglang): no cross-compiler")
    from ipmc_fmu.controller.experiments.closed_loop import controller_sources
    from ipmc_fmu.fmu_src.build import dist as build
    from ipmc_fmu.fmu_src.build.instruments_native import build_driver_native, build_sensor_native

    def make(out: Path) -> None:
        build.build_native(out, fmu_dir / "IPMC.fmu", platforms="all")
        build.build_fmi3(out, fmu_dir / "IPMC.fmu", platforms="all")
        build.build_controller(out, controller_sources(build.as_parameter_set(None)), platforms="all")
        build_driver_native(out, platforms="all")
        build_sensor_native(out, platforms="all")
        # extracted once here: tests on other workers run these binaries while one would extract them again
        for ident in NATIVE:
            unpack(out / f"{ident}.fmu", out / ident)
        unpack3(out / "IPMC3.fmu", out / "IPMC3")

    return shared_build(tmp_path_factory, "every_platform", make)  # once for every worker of the run


@pytest.mark.slow
def test_every_native_fmu_carries_the_five_platforms_and_linux_needs_glibc_2_17_at_most(every_platform):
    for ident in NATIVE:
        folder = every_platform / ident
        found = sorted(p.relative_to(folder / "binaries").as_posix() for p in (folder / "binaries").rglob("*.*"))
        assert found == sorted(f"{f}/{ident}{suffix}" for f, (_, suffix) in ZIG_TARGETS.items()), (ident, found)
        for platform in ("linux64", "aarch64-linux"):
            symbols = subprocess.run(["objdump", "-T", str(folder / "binaries" / platform / f"{ident}.so")],
                                     capture_output=True, text=True, check=True).stdout
            versions = {tuple(int(x) for x in v.split(".")) for v in re.findall(r"GLIBC_([0-9.]+)", symbols)}
            assert versions and max(versions) <= (2, 17), (ident, platform, sorted(versions))
            exported = {ln.split()[-1] for ln in symbols.splitlines() if " DF .text" in ln}
            assert set(FMI2_CS) <= exported and all(s.startswith("fmi2") for s in exported), (ident, platform)


@pytest.mark.slow
def test_the_macos_binary_is_universal_and_exports_the_fmi_functions_only(every_platform):
    for ident in NATIVE:
        data = (every_platform / ident / "binaries" / "darwin64" / f"{ident}.dylib").read_bytes()
        assert mach_o_architectures(data) == ["x86_64", "arm64"], ident
        for arch, names in mach_o_exports(data).items():
            assert set(FMI2_CS) <= set(names), (ident, arch)
            assert {n for n in names if not n.startswith("fmi2")} <= {"_mh_dylib_header", "__dso_handle"}, (ident, arch)


FMI3_TUPLES = {"x86_64-linux": ".so", "aarch64-linux": ".so", "x86_64-windows": ".dll", "x86_64-darwin": ".dylib",
               "aarch64-darwin": ".dylib"}


@pytest.mark.slow
def test_ipmc3_carries_the_five_fmi3_platform_tuples_exporting_fmi3_only(every_platform):
    folder = every_platform / "IPMC3"
    found = sorted(p.relative_to(folder / "binaries").as_posix() for p in (folder / "binaries").rglob("*.*"))
    assert found == sorted(f"{t}/IPMC3{suffix}" for t, suffix in FMI3_TUPLES.items()), found
    for t in ("x86_64-linux", "aarch64-linux"):
        symbols = subprocess.run(["objdump", "-T", str(folder / "binaries" / t / "IPMC3.so")], capture_output=True,
                                 text=True, check=True).stdout
        versions = {tuple(int(x) for x in v.split(".")) for v in re.findall(r"GLIBC_([0-9.]+)", symbols)}
        assert versions and max(versions) <= (2, 17), (t, sorted(versions))
        exported = {ln.split()[-1] for ln in symbols.splitlines() if " DF .text" in ln}
        assert len(exported) == 75 and all(s.startswith("fmi3") for s in exported), (t, sorted(exported)[:5])
    for t, arch in (("x86_64-darwin", "x86_64"), ("aarch64-darwin", "arm64")):
        data = (folder / "binaries" / t / "IPMC3.dylib").read_bytes()
        assert mach_o_architectures(data) == [arch], t
        names = mach_o_exports(data)[arch]
        assert {"fmi3DoStep", "fmi3InstantiateCoSimulation", "fmi3GetFloat64"} <= set(names), t
        assert {n for n in names if not n.startswith("fmi3")} <= {"_mh_dylib_header", "__dso_handle"}, t


def _aarch64_host(tmp: Path) -> Path:
    exe = tmp / "host-aarch64"
    subprocess.run([*zig(), "-target", "aarch64-linux-gnu.2.17", "-O2", '-DPLATFORM="aarch64-linux"', "-o", str(exe),
                    str(HOST_C), "-ldl"], check=True, capture_output=True)
    return exe


@pytest.mark.slow
def test_the_aarch64_binaries_give_the_x86_64_numbers_under_qemu(every_platform, tmp_path):
    qemu, sysroot = shutil.which("qemu-aarch64"), Path("/usr/aarch64-linux-gnu")
    if qemu is None or not (sysroot / "lib" / "ld-linux-aarch64.so.1").exists():
        pytest.skip("qemu-user or libc6-arm64-cross is not installed (apt-get install qemu-user libc6-arm64-cross)")
    arm = _aarch64_host(tmp_path)
    x86 = tmp_path / "host-x86_64"
    subprocess.run(["cc", "-O2", "-o", str(x86), str(HOST_C), "-ldl"], check=True)
    for ident, (inp, value, outs) in NATIVE.items():
        folder = every_platform / ident
        guid, vrs = describe(every_platform / f"{ident}.fmu")
        args = [str(folder), ident, guid, vrs[inp], str(value), "1e-3", "2000", *[vrs[o] for o in outs]]
        want = run_c_host(x86, folder, ident, guid, vrs[inp], value, 1e-3, 2000, [vrs[o] for o in outs])
        r = subprocess.run([qemu, "-L", str(sysroot), str(arm), *args], capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, (ident, r.stderr[-2000:])
        got = host_rows(r.stdout)
        # the same C, no fused multiply-add (-ffp-contract=off), the same glibc maths: the same bits
        assert got.shape == want.shape and np.array_equal(got, want), (ident, got - want)
        assert np.any(got[:, 1:] != 0.0), ident  # the FMU computed something


@pytest.mark.slow
def test_ipmc3s_aarch64_binary_gives_ipmc_natives_numbers_under_qemu(every_platform, tmp_path):
    """FMI 3.0 C host (tests/c_host/host3.c) on x86-64 and, under qemu-user, on aarch64: IPMC_native's numbers."""
    qemu, sysroot = shutil.which("qemu-aarch64"), Path("/usr/aarch64-linux-gnu")
    if qemu is None or not (sysroot / "lib" / "ld-linux-aarch64.so.1").exists():
        pytest.skip("qemu-user or libc6-arm64-cross is not installed (apt-get install qemu-user libc6-arm64-cross)")
    host3 = HOST_C.parent / "host3.c"
    arm, x86 = tmp_path / "host3-aarch64", tmp_path / "host3-x86_64"
    subprocess.run([*zig(), "-target", "aarch64-linux-gnu.2.17", "-O2", '-DPLATFORM="aarch64-linux"', "-o", str(arm),
                    str(host3), "-ldl"], check=True, capture_output=True)
    subprocess.run(["cc", "-O2", "-o", str(x86), str(host3), "-ldl"], check=True)
    folder = every_platform / "IPMC3"
    token, vrs = describe3(every_platform / "IPMC3.fmu")
    outs = [vrs[o] for o in ("i", "y_tip", "v_shunt")]
    args = [str(folder), "IPMC3", token, vrs["V"], "0.1714", "1e-3", "2000", *outs]
    want = run_c_host(x86, folder, "IPMC3", token, vrs["V"], 0.1714, 1e-3, 2000, outs)
    r = subprocess.run([qemu, "-L", str(sysroot), str(arm), *args], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    got = host_rows(r.stdout)
    assert got.shape == want.shape and np.array_equal(got, want), got - want
    native = every_platform / "IPMC_native"
    guid, nvrs = describe(every_platform / "IPMC_native.fmu")
    x86_2 = tmp_path / "host-x86_64"
    subprocess.run(["cc", "-O2", "-o", str(x86_2), str(HOST_C), "-ldl"], check=True)
    ref = run_c_host(x86_2, native, "IPMC_native", guid, nvrs["V"], 0.1714, 1e-3, 2000,
                     [nvrs[o] for o in ("i", "y_tip", "v_shunt")])
    assert np.array_equal(want, ref)  # the FMI 3.0 front adds nothing to the numbers
    assert np.any(got[:, 1:] != 0.0)
