"""The multi-platform FMU (uuv fmu build --platforms): archive layout and checkers, each binary's format
and exports, and the foreign binaries actually run: the win64 DLL under wine, the aarch64 Linux library
under qemu-user, both through the same C harness as the linux64 build, outputs equal to 1e-12.
darwin binaries are checked by their Mach-O headers and symbol tables only (nothing here runs them).

Tests that cross-compile or run foreign binaries are marked slow (`pytest -m "not slow"` skips them):
a cold Zig cache costs about two minutes, wine's first prefix some seconds."""

import os
import shutil
import struct
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from fmu_src import build
from fmu_src.build import PLATFORMS, cached_fmu
from fmu_src.variables import STEP_OUTPUTS
from uuv.cli.main import main as uuv

ALL = tuple(PLATFORMS)
FMI2_FOLDERS = {"linux64": "linux64", "linux-aarch64": "aarch64-linux", "win64": "win64", "darwin64": "darwin64",
                "darwin-aarch64": "aarch64-darwin"}  # FMI 2.0.5: the x86 names, else the FMI 3 tuple
FMI3_FOLDERS = {"linux64": "x86_64-linux", "linux-aarch64": "aarch64-linux", "win64": "x86_64-windows",
                "darwin64": "x86_64-darwin", "darwin-aarch64": "aarch64-darwin"}
# (format, machine) each binary must be, read from its header by _header() below
EXPECTED_HEADER = {"linux64": ("ELF", "x86_64"), "linux-aarch64": ("ELF", "aarch64"), "win64": ("PE", "x86_64"),
                   "darwin64": ("Mach-O dylib", "x86_64"), "darwin-aarch64": ("Mach-O dylib", "aarch64")}


# ---- bad requests: fast, no cross compiler needed ------------------------------------------------------

def test_an_unknown_platform_is_one_line_naming_it_and_the_valid_ones(tmp_path, capsys):
    assert uuv(["fmu", "build", "--platforms", "linux64,amiga", "-o", str(tmp_path / "x.fmu")]) == 2
    err = capsys.readouterr().err
    assert err == ("uuv fmu build: error: unknown platform amiga; valid: all, linux64, linux-aarch64, win64, darwin64, "
                   "darwin-aarch64\n")
    assert not (tmp_path / "x.fmu").exists()


@pytest.mark.slow
def test_a_missing_cross_compiler_names_the_package_and_the_host_build_needs_none(tmp_path, monkeypatch, capsys):
    real_find_spec = build.importlib.util.find_spec
    monkeypatch.setattr(build.importlib.util, "find_spec",
                        lambda name, *a: None if name == "ziglang" else real_find_spec(name, *a))
    monkeypatch.setenv("UUV_COSIM_CACHE", str(tmp_path / "cache"))  # nothing cached: it must really build
    assert uuv(["fmu", "build", "--platforms", "linux64,win64", "-o", str(tmp_path / "x.fmu")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'uuv-cosim[cross]'" in err and "Zig" in err, err
    assert uuv(["fmu", "build", "-o", str(tmp_path / "host.fmu")]) == 0  # plain build: host compiler only
    names = zipfile.ZipFile(tmp_path / "host.fmu").namelist()
    assert [n for n in names if n.startswith("binaries/")] == ["binaries/linux64/UUVPlant.so"]


# ---- the archives ---------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def multi(cross_built):
    return cached_fmu(2, ALL)


@pytest.fixture(scope="module")
def multi3(cross_built):
    return cached_fmu(3, ALL)


@pytest.mark.slow
def test_the_multi_platform_fmu_from_the_command_line_passes_fmpy_and_fmutool(multi, tmp_path):
    path = tmp_path / "UUVPlant.fmu"
    assert uuv(["fmu", "build", "--platforms", "all", "-o", str(path)]) == 0
    names = zipfile.ZipFile(path).namelist()
    assert sorted(n for n in names if n.startswith("binaries/")) == sorted(
        f"binaries/{FMI2_FOLDERS[p]}/UUVPlant{PLATFORMS[p].suffix}" for p in ALL)  # nothing else (no .lib, .pdb)
    assert "sources/fmi2.c" in names
    assert validate_fmu(str(path)) == []
    assert subprocess.run([sys.executable, "-m", "fmpy.cli", "validate", str(path)]).returncode == 0
    result = subprocess.run(["fmutool", "-input", str(path), "-check"], capture_output=True, text=True)
    output = result.stdout + result.stderr
    assert "No semantic error against the FMI-2 standard" in output, output
    assert [line for line in output.splitlines() if line.split("|")[0].strip() in ("ERROR", "WARNING")] == []


@pytest.mark.slow
def test_the_multi_platform_fmi3_fmu_passes_fmpy_validate(multi3, tmp_path):
    path = tmp_path / "UUVPlant3.fmu"
    assert uuv(["fmu", "build", "--fmi", "3", "--platforms", "all", "-o", str(path)]) == 0
    names = zipfile.ZipFile(path).namelist()
    assert sorted(n for n in names if n.startswith("binaries/")) == sorted(
        f"binaries/{FMI3_FOLDERS[p]}/UUVPlant{PLATFORMS[p].suffix}" for p in ALL)
    assert validate_fmu(str(path)) == []


@pytest.mark.slow
def test_the_linux64_binary_of_a_multi_platform_build_is_the_host_build(multi, built_fmu):
    """--platforms adds binaries; the one the project's trajectories come from is the same bytes."""
    assert multi.binary("linux64").read_bytes() == built_fmu.binary("linux64").read_bytes()


# ---- formats and symbol tables ----------------------------------------------------------------------------

def _header(path: Path) -> tuple[str, str]:
    """(format, machine) from the file's own header bytes: ELF e_machine, PE COFF Machine, Mach-O cputype."""
    data = path.read_bytes()
    if data[:4] == b"\x7fELF":
        return "ELF", {62: "x86_64", 183: "aarch64"}.get(struct.unpack_from("<H", data, 18)[0], "?")
    if data[:2] == b"MZ":
        pe = struct.unpack_from("<I", data, 0x3C)[0]
        assert data[pe:pe + 4] == b"PE\0\0"
        machine, = struct.unpack_from("<H", data, pe + 4)
        characteristics, = struct.unpack_from("<H", data, pe + 22)
        assert characteristics & 0x2000, "not a DLL (IMAGE_FILE_DLL)"
        return "PE", {0x8664: "x86_64", 0xAA64: "aarch64"}.get(machine, "?")
    magic, cputype, _, filetype = struct.unpack_from("<IiII", data, 0)
    if magic == 0xFEEDFACF:
        kind = "Mach-O dylib" if filetype == 6 else f"Mach-O filetype {filetype}"
        return kind, {0x01000007: "x86_64", 0x0100000C: "aarch64"}.get(cputype, "?")
    return "unknown", "?"


def _llvm(tool: str) -> str:
    found = shutil.which(f"llvm-{tool}")
    if not found:
        pytest.skip(f"llvm-{tool} not found (Debian package llvm; .ci/run installs it)")
    return found


def _exports(path: Path) -> set[str]:
    """The functions a binary exports, read by LLVM's tools for its format."""
    kind, _ = _header(path)
    if kind == "PE":
        text = subprocess.run([_llvm("objdump"), "-p", str(path)], capture_output=True, text=True, check=True).stdout
        table = text.split("Export Table:")[1].split("\n\n")[0]
        return {line.split()[-1] for line in table.splitlines() if line.strip()[:1].isdigit()}
    args = ["-D"] if kind == "ELF" else ["-g"]
    text = subprocess.run([_llvm("nm"), *args, "--defined-only", str(path)], capture_output=True, text=True,
                          check=True).stdout
    names = {line.split()[-1] for line in text.splitlines() if line.split()[1] == "T"}
    return {n[1:] for n in names} if kind.startswith("Mach-O") else names  # Mach-O prefixes C names with _


def _standard_functions(fmi: int) -> set[str]:
    import re

    from fmu_src.generate import SOURCE_DIR
    header = (SOURCE_DIR / f"fmi{fmi}" / f"fmi{fmi}Functions.h").read_text()
    return set(re.findall(rf"FMI{fmi}_Export\s+fmi{fmi}\w+TYPE\s+(fmi{fmi}\w+);", header))


@pytest.mark.slow
@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("platform", ALL)
def test_every_binary_has_its_platforms_header_and_exports_exactly_the_fmi_functions(multi, multi3, fmi, platform):
    built = multi if fmi == 2 else multi3
    binary = built.binary(platform)
    assert binary.parent.name == (FMI2_FOLDERS if fmi == 2 else FMI3_FOLDERS)[platform]
    assert _header(binary) == EXPECTED_HEADER[platform]
    expected = _standard_functions(fmi)
    assert len(expected) == (44 if fmi == 2 else 75)
    assert _exports(binary) == expected


# ---- running the foreign binaries ------------------------------------------------------------------------

HARNESS = r"""
/* Steps UUVPlant (FMI 2 co-simulation) through its C API: 60 s of a seeded random wrench with current,
 * printing every 10th step's outputs with %.17g, so builds for different platforms can be compared. */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2FunctionTypes.h"
#include "variables.h"

#ifdef _WIN32
#include <windows.h>
typedef HMODULE Library;
static Library open_library(const char *path) { return LoadLibraryA(path); }
static void *symbol(Library lib, const char *name) { return (void *)GetProcAddress(lib, name); }
#else
#include <dlfcn.h>
typedef void *Library;
static Library open_library(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void *symbol(Library lib, const char *name) { return dlsym(lib, name); }
#endif

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env; (void)category;
    va_list ap;
    va_start(ap, message);
    fprintf(stderr, "[%s %d] ", name, (int)status);
    vfprintf(stderr, message, ap);
    fputc('\n', stderr);
    va_end(ap);
}

static unsigned long long rng = 0x9E3779B97F4A7C15ULL;
static double uniform(void) { /* xorshift64*, in [-1, 1) */
    rng ^= rng >> 12; rng ^= rng << 25; rng ^= rng >> 27;
    return (double)((rng * 2685821657736338717ULL) >> 11) * 0x1.0p-52 - 1.0;
}

static int fail(const char *what) { fprintf(stderr, "harness: %s failed\n", what); return 1; }
#define LOAD(name) name##TYPE *name = (name##TYPE *)symbol(lib, #name); if (!name) return fail(#name)

int main(int argc, char **argv) {
    if (argc != 3) { fprintf(stderr, "usage: harness LIBRARY GUID\n"); return 2; }
    Library lib = open_library(argv[1]);
    if (!lib) return fail("loading the library");
    LOAD(fmi2Instantiate); LOAD(fmi2SetupExperiment); LOAD(fmi2EnterInitializationMode);
    LOAD(fmi2ExitInitializationMode); LOAD(fmi2SetReal); LOAD(fmi2GetReal); LOAD(fmi2DoStep); LOAD(fmi2FreeInstance);
    const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("harness", fmi2CoSimulation, argv[2], "", &callbacks, fmi2False, fmi2False);
    if (!c) return fail("fmi2Instantiate");
    const fmi2ValueReference start_vr[] = {vr_current_N, vr_current_E, vr_current_D, vr_u, vr_W_minus_B, vr_W, vr_z_GB};
    const fmi2Real start[] = {0.3, -0.2, 0.05, 0.5, 2.0, 400.0, 0.01};
    if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK) return fail("fmi2SetupExperiment");
    if (fmi2SetReal(c, start_vr, 7, start) != fmi2OK) return fail("fmi2SetReal (start)");
    if (fmi2EnterInitializationMode(c) != fmi2OK || fmi2ExitInitializationMode(c) != fmi2OK) return fail("initialisation");
    const double scale[N_DOF] = {300, 150, 150, 20, 40, 40};
    fmi2ValueReference tau_vr[N_DOF], out_vr[vr_r_dot + 1];
    for (int i = 0; i < N_DOF; i++) tau_vr[i] = vr_tau_X + i;
    for (int i = 0; i <= vr_r_dot; i++) out_vr[i] = i;
    fmi2Real tau[N_DOF], out[vr_r_dot + 1];
    for (long k = 0; k < 6000; k++) {
        if (k % 50 == 0) {
            for (int i = 0; i < N_DOF; i++) tau[i] = uniform() * scale[i];
            if (fmi2SetReal(c, tau_vr, N_DOF, tau) != fmi2OK) return fail("fmi2SetReal (wrench)");
        }
        if (fmi2DoStep(c, k * 0.01, 0.01, fmi2True) != fmi2OK) return fail("fmi2DoStep");
        if ((k + 1) % 10 == 0) {
            if (fmi2GetReal(c, out_vr, vr_r_dot + 1, out) != fmi2OK) return fail("fmi2GetReal");
            printf("%.17g", (k + 1) * 0.01);
            for (int i = 0; i <= vr_r_dot; i++) printf(" %.17g", out[i]);
            putchar('\n');
        }
    }
    fmi2FreeInstance(c);
    return 0;
}
"""
HARNESS_FLAGS = ["-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror"]


def _harness(multi, tmp_path, zig_target=None) -> Path:
    """The harness compiled against the FMU's own headers, for the host or a zig target."""
    source = tmp_path / "harness.c"
    source.write_text(HARNESS)
    compiler = [os.environ.get("CC", "cc")] if zig_target is None else [*build.zig_cc(), "-target", zig_target]
    exe = tmp_path / ("harness.exe" if zig_target and "windows" in zig_target else f"harness-{zig_target or 'host'}")
    subprocess.run([*compiler, *HARNESS_FLAGS, f"-I{multi.unzipped / 'sources'}", str(source), "-o", str(exe),
                    *([] if zig_target and "windows" in zig_target else ["-ldl"])], check=True)
    return exe


def _table(stdout: str) -> np.ndarray:
    rows = np.array([[float(x) for x in line.split()] for line in stdout.splitlines()])
    assert rows.shape == (600, 1 + STEP_OUTPUTS)  # t + the step outputs, every 10th of 6000 steps
    return rows


def _assert_same_numbers(rows, linux64):
    assert np.max(np.abs(rows - linux64)) <= 1e-12
    # The states need only IEEE-exact operations (+ - * /, sqrt, fabs, fmin, ceil), so without FP
    # contraction they agree bit for bit; measured: aarch64 with -ffp-contract=fast differs by 1e-14.
    # (The Euler angles go through each platform's atan2/asin: the UCRT's differ in the last bit.)
    assert np.array_equal(rows[:, 1:14], linux64[:, 1:14])


@pytest.fixture(scope="module")
def linux64_run(multi, tmp_path_factory):
    exe = _harness(multi, tmp_path_factory.mktemp("harness-linux64"))
    run = subprocess.run([str(exe), str(multi.binary("linux64")), multi.guid], capture_output=True, text=True,
                         check=True)
    rows = _table(run.stdout)
    assert np.ptp(rows[:, 1]) > 1.0 and np.all(np.isfinite(rows))  # it moved: pos_N spans over a metre
    return rows


@pytest.fixture(scope="session")
def wine(tmp_path_factory):
    """wine64 with a private prefix for this session (its first run creates it: a few seconds)."""
    found = shutil.which("wine64") or shutil.which("wine") or next(
        (p for p in ("/usr/lib/wine/wine64",) if os.path.exists(p)), None)
    if not found:
        pytest.skip("wine is not installed (Debian: apt-get install wine64; .ci/run installs it)")
    return found, dict(os.environ, WINEDEBUG="-all", WINEPREFIX=str(tmp_path_factory.mktemp("wineprefix")))


@pytest.mark.slow
def test_the_win64_dll_under_wine_computes_what_linux64_computes(multi, linux64_run, wine, tmp_path):
    program, env = wine
    exe = _harness(multi, tmp_path, "x86_64-windows-gnu")
    shutil.copy(multi.binary("win64"), tmp_path / "UUVPlant.dll")
    run = subprocess.run([program, exe.name, "UUVPlant.dll", multi.guid], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    _assert_same_numbers(_table(run.stdout), linux64_run)


@pytest.mark.slow
def test_the_aarch64_linux_library_under_qemu_computes_what_linux64_computes(multi, linux64_run, tmp_path):
    qemu = shutil.which("qemu-aarch64") or shutil.which("qemu-aarch64-static")
    sysroot = Path("/usr/aarch64-linux-gnu")
    if not qemu:
        pytest.skip("qemu-aarch64 is not installed (Debian: apt-get install qemu-user; .ci/run installs it)")
    if not (sysroot / "lib" / "ld-linux-aarch64.so.1").exists():
        pytest.skip("no aarch64 glibc to load the library with (Debian: apt-get install libc6-arm64-cross)")
    exe = _harness(multi, tmp_path, "aarch64-linux-gnu.2.17")
    run = subprocess.run([qemu, "-L", str(sysroot), str(exe), str(multi.binary("linux-aarch64")), multi.guid],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    _assert_same_numbers(_table(run.stdout), linux64_run)
