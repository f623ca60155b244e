"""Build UUVPlant.fmu from `fmu_src/` (FMI 2.0 or 3.0, host or several platforms), and cache it.

The host binary (linux64) is always compiled by the system C compiler with `CFLAGS`, the build
whose trajectories the project checks bit for bit. Other platforms are cross-compiled with Zig's C
compiler (the `ziglang` package, extra `[cross]`) with `-ffp-contract=off`, so no compiler fuses a
multiply-add that the host build does not.

The cache is keyed by a hash of the sources, compilers, flags, FMI version and platforms, so an
edited source rebuilds on next use (which a build-backend hook would not do in an editable
install). Builds happen in a private temporary folder that is renamed into place, so concurrent
first uses are safe: one rename wins, the others discard their identical copy.
"""

import hashlib
import importlib.util
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

from uuv.core.cache import cache_root
from uuv.core.errors import UserError

from .variables import MODEL_IDENTIFIER

# `generate` is imported where it is used: a process that never builds or loads the FMU (the
# controller, `uuv report`) need not load it.

# -O3, not -O2: the FMU's 10-ms step (10 RK4 sub-steps) 4.4-5.1 -> 3.3-3.8 us (`_fmu_step_us`, `uuv bench batch`'s
# floor; each build 3 times, alternated, twice; -fno-math-errno measured no gain). It changes no value (no
# fast-math, no contraction): the paper's runs stay bit for bit (tests/test_paper_bits.py).
CFLAGS = ("-std=c99", "-O3", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra", "-Werror",
          "-static-libgcc")
# Cross targets: the same language, warnings and optimisation; no FP contraction; -fPIC only where it
# means something (clang rejects it, under -Werror, for Windows).
CROSS_CFLAGS = ("-std=c99", "-O3", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra", "-Werror",
                "-ffp-contract=off")
CROSS_EXTRA = "uuv-cosim[cross]"


class FmuBuildError(UserError, RuntimeError):
    """The C compiler failed or is missing, or the request names something not built here; the message
    says which and what to do."""


@dataclass(frozen=True)
class Platform:
    name: str  # as `uuv fmu build --platforms` takes it
    fmi2: str  # binaries/ folder in FMI 2 (2.0.5: the x86 names; any other platform uses the FMI 3 tuple)
    fmi3: str  # FMI 3 platform tuple
    zig_target: str | None  # None: the host compiler
    suffix: str

    def folder(self, fmi: int) -> str:
        return self.fmi3 if fmi == 3 else self.fmi2


PLATFORMS = {p.name: p for p in (
    Platform("linux64", "linux64", "x86_64-linux", None, ".so"),
    Platform("linux-aarch64", "aarch64-linux", "aarch64-linux", "aarch64-linux-gnu.2.17", ".so"),
    Platform("win64", "win64", "x86_64-windows", "x86_64-windows-gnu", ".dll"),
    Platform("darwin64", "darwin64", "x86_64-darwin", "x86_64-macos", ".dylib"),
    Platform("darwin-aarch64", "aarch64-darwin", "aarch64-darwin", "aarch64-macos", ".dylib"),
)}
HOST = "linux64"


@dataclass(frozen=True)
class BuiltFmu:
    fmu: Path  # the .fmu archive
    unzipped: Path  # the same tree, extracted (what fmpy loads)
    guid: str  # FMI 3: the instantiationToken
    fmi: int = 2
    platforms: tuple[str, ...] = (HOST,)

    def binary(self, platform_name: str = HOST) -> Path:
        p = PLATFORMS[platform_name]
        return self.unzipped / "binaries" / p.folder(self.fmi) / f"{MODEL_IDENTIFIER}{p.suffix}"


def parse_platforms(text: str | None) -> tuple[str, ...]:
    """`all`, or a comma list of names from PLATFORMS, in PLATFORMS order; None means the host only."""
    if text is None:
        return (HOST,)
    names = list(PLATFORMS) if text.strip() == "all" else [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in PLATFORMS]
    if unknown or not names:
        raise FmuBuildError(f"unknown platform {unknown[0] if unknown else repr(text)}; "
                            f"valid: all, {', '.join(PLATFORMS)}")
    return tuple(n for n in PLATFORMS if n in names)


def fmi_platform() -> str:
    """The FMI 2.0 binaries folder for this machine."""
    if sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64"):
        return "linux64"
    raise FmuBuildError(f"building the FMU is supported on linux x86_64 only, not {sys.platform} "
                        f"{platform.machine()}; its sources/ folder lets `fmpy compile` build it elsewhere")


def _compiler() -> str:
    return os.environ.get("CC", "cc")


def zig_cc() -> list[str]:
    """The command that runs Zig's C compiler, or a FmuBuildError naming the package that provides it."""
    if importlib.util.find_spec("ziglang") is None:
        raise FmuBuildError(f"cross-compiling needs Zig's C compiler, which is not installed: "
                            f"pip install '{CROSS_EXTRA}' (or pip install ziglang)")
    return [sys.executable, "-m", "ziglang", "cc"]


def _zig_version() -> str:
    from importlib.metadata import version
    return version("ziglang")


def _cache_key(sources: dict[str, str], fmi: int, platforms: tuple[str, ...]) -> str:
    digest = hashlib.sha256()
    for name in sorted(sources):
        digest.update(name.encode() + b"\0" + sources[name].encode() + b"\0")
    digest.update(" ".join((_compiler(), *CFLAGS, fmi_platform())).encode())
    digest.update(Path(__file__).read_bytes())  # how the tree is laid out is part of what is cached
    digest.update(f"fmi{fmi} {','.join(platforms)}".encode())
    if platforms != (HOST,):
        digest.update(" ".join((*CROSS_CFLAGS, _zig_version())).encode())
    return digest.hexdigest()[:16]


def _guid(sources: dict[str, str]) -> str:
    line = next(line for line in sources["variables.h"].splitlines() if line.startswith("#define MODEL_GUID"))
    return line.split('"')[1]


def _build_tree(sources: dict[str, str], tree: Path, fmi: int, platforms: tuple[str, ...]) -> None:
    """Lay out the FMU tree: modelDescription.xml, sources/ (with the FMI headers), binaries/."""
    from . import generate
    source_dir = tree / "sources"
    source_dir.mkdir(parents=True)
    for name, text in sources.items():
        (tree if name == "modelDescription.xml" else source_dir).joinpath(name).write_text(text)
    for header in (generate.SOURCE_DIR / f"fmi{fmi}").glob("*.h"):
        shutil.copy(header, source_dir / header.name)
    for name in platforms:
        p = PLATFORMS[name]
        binary_dir = tree / "binaries" / p.folder(fmi)
        binary_dir.mkdir(parents=True)
        output = binary_dir / f"{MODEL_IDENTIFIER}{p.suffix}"
        if p.zig_target is None:
            fmi_platform()  # the host compiler builds linux64 only on a linux64 machine
            compile_library(source_dir, output, fmi=fmi)
        else:
            cross_compile(source_dir, output, p, fmi=fmi)


def _run(command: list[str], what: str) -> None:
    try:
        result = subprocess.run(command, capture_output=True, text=True)
    except FileNotFoundError as e:
        raise FmuBuildError(f"no C compiler: {e.filename} not found (set CC, or install gcc)") from e
    if result.returncode != 0:
        raise FmuBuildError(f"compiling {what} failed:\n$ {' '.join(command)}\n{result.stdout}{result.stderr}")


def compile_library(source_dir: Path, output: Path, extra_sources=(), extra_flags=(), fmi: int = 2) -> None:
    """Compile the FMU's C sources in `source_dir` into the shared library `output` with the host compiler;
    `extra_sources`/`extra_flags` let a test link in instrumentation without a second copy of the command."""
    from . import generate
    _run([_compiler(), *CFLAGS, *extra_flags, f"-I{source_dir}",
          *(str(source_dir / c) for c in generate.c_sources(fmi)), *map(str, extra_sources),
          "-o", str(output), "-lm"], "the FMU")


def cross_cflags(p: Platform) -> list[str]:
    return ["-target", p.zig_target, *CROSS_CFLAGS, *([] if p.suffix == ".dll" else ["-fPIC"])]


def cross_compile(source_dir: Path, output: Path, p: Platform, fmi: int = 2) -> None:
    """Compile the FMU's C sources for `p` with Zig's C compiler."""
    from . import generate
    _run([*zig_cc(), *cross_cflags(p), f"-I{source_dir}", *(str(source_dir / c) for c in generate.c_sources(fmi)),
          "-o", str(output), *([] if p.suffix == ".dll" else ["-lm"])], f"the FMU for {p.name}")
    for leftover in output.parent.iterdir():  # for a DLL zig also writes an import library (fmi2.lib)
        if leftover != output:
            leftover.unlink()


def _zip(tree: Path, archive: Path) -> None:
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as z:
        for path in sorted(tree.rglob("*")):
            if path.is_file():
                z.write(path, path.relative_to(tree).as_posix())


def cached_fmu(fmi: int = 2, platforms: tuple[str, ...] = (HOST,)) -> BuiltFmu:
    """The FMU (FMI `fmi`, binaries for `platforms`) of the current sources, built on first use."""
    from . import generate
    sources = generate.generate(fmi)
    platforms = parse_platforms(",".join(platforms))
    final = cache_root() / f"fmu-{_cache_key(sources, fmi, platforms)}"
    built = BuiltFmu(final / f"{MODEL_IDENTIFIER}.fmu", final / MODEL_IDENTIFIER, _guid(sources), fmi, platforms)
    if built.fmu.exists():
        return built
    final.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=".build-", dir=final.parent))
    try:
        _build_tree(sources, work / MODEL_IDENTIFIER, fmi, platforms)
        _zip(work / MODEL_IDENTIFIER, work / built.fmu.name)
        try:
            os.rename(work, final)
        except OSError:
            if not built.fmu.exists():  # not a lost race: a real failure
                raise
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return built


def build_fmu(path: str | os.PathLike, fmi: int = 2, platforms: str | None = None) -> Path:
    """Write UUVPlant.fmu to `path` (a file name, or an existing folder): FMI `fmi`, binaries for
    `platforms` (`all` or a comma list of PLATFORMS names; default the host only)."""
    from . import generate
    if fmi not in generate.FMI_VERSIONS:
        raise FmuBuildError(f"FMI version {fmi} is not built here; valid: {', '.join(map(str, generate.FMI_VERSIONS))}")
    built = cached_fmu(fmi, parse_platforms(platforms))
    target = Path(path)
    if target.is_dir():
        target = target / f"{MODEL_IDENTIFIER}.fmu"
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(built.fmu, target)
    return target
