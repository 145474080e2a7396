"""Builds the grabtwin drive FMUs from their C sources into an explicit cache.

An FMU is compiled with gcc on first use and stored as
``<cache_dir>/fmus/<name>-<source key>-<compiler key>.fmu``. The source key
is a hash of everything the binary is built from but the compiler (model
sources, shared headers, modelDescription.xml, the FMI headers fmpy ships,
the flags, the platform); the compiler key a hash of the compiler's
``--version``. With a compiler, a cached FMU is reused exactly when a
rebuild would produce the same thing, and a changed source can never be
served a stale binary. Without one (a machine that only runs the twin), the
cache entry built for these sources by whichever compiler is used as it is:
no compiler is needed once the cache is built. The archive is written to a
temporary file and renamed into place, so a file under a cache name is
always complete, and an interrupted build leaves no corrupt FMU behind.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import warnings
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path

FMU_NAMES: tuple[str, ...] = ("slew_drive", "luff_drive")

MODEL_IDENTIFIERS: dict[str, str] = {
    "slew_drive": "grabtwin_slew_drive",
    "luff_drive": "grabtwin_luff_drive",
}

COMPILER = "gcc"
# -fvisibility=hidden keeps everything but the FMI entry points (marked
# visible by fmi2Functions.h) private, so two FMUs in one process cannot
# interpose each other's symbols.
CFLAGS: tuple[str, ...] = (
    "-std=c99",
    "-O2",
    "-fPIC",
    "-shared",
    "-fvisibility=hidden",
    "-Wall",
    "-Wextra",
)
LIBS: tuple[str, ...] = ("-lm",)

# Bump when the layout of the archive written here changes, so that caches
# built by an older layout are not reused.
_ARCHIVE_LAYOUT_VERSION = "1"

_FMI2_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
_PACKAGE_DIR = Path(__file__).resolve().parent


class FmuBuildError(RuntimeError):
    """An FMU could not be built: missing compiler, compile error, bad sources."""


@dataclass(frozen=True)
class FmuSources:
    """Files one FMU is built from."""

    name: str
    model_identifier: str
    guid: str
    model_source: Path
    model_description: Path
    headers: tuple[Path, ...]


def default_cache_dir() -> Path:
    """$GRABTWIN_CACHE_DIR if set, else ~/.cache/grabtwin."""
    env = os.environ.get("GRABTWIN_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    return Path.home() / ".cache" / "grabtwin"


def fmi2_header_dir() -> Path:
    """Directory of the FMI 2.0 headers shipped with the installed fmpy."""
    import fmpy

    directory = Path(fmpy.__file__).resolve().parent / "c-code"
    missing = [h for h in _FMI2_HEADERS if not (directory / h).is_file()]
    if missing:
        raise FmuBuildError(
            f"FMI 2.0 headers {', '.join(missing)} not found in {directory} "
            "(expected in the installed fmpy package)"
        )
    return directory


def _platform_tag() -> str:
    if sys.platform.startswith("linux") and sys.maxsize > 2**32:
        return "linux64"
    raise FmuBuildError(
        f"building the grabtwin FMUs is supported on 64-bit Linux only, not on {sys.platform!r}"
    )


def fmu_sources(name: str, source_root: Path | None = None) -> FmuSources:
    """Locates and checks the sources of FMU `name` under `source_root`
    (default: this package's directory, laid out as <name>/ and common/)."""
    if name not in MODEL_IDENTIFIERS:
        raise FmuBuildError(f"unknown FMU {name!r}; expected one of {', '.join(FMU_NAMES)}")
    root = Path(source_root) if source_root is not None else _PACKAGE_DIR
    model_source = root / name / f"{name}.c"
    model_description = root / name / "modelDescription.xml"
    for path in (model_source, model_description):
        if not path.is_file():
            raise FmuBuildError(f"{path}: FMU source file missing")
    headers = tuple(sorted((root / "common").glob("*.h")))

    try:
        xml_root = ET.parse(model_description).getroot()
    except ET.ParseError as e:
        raise FmuBuildError(f"{model_description}: not well-formed XML: {e}") from e
    guid = xml_root.get("guid", "")
    cs = xml_root.find("CoSimulation")
    identifier = cs.get("modelIdentifier") if cs is not None else None
    expected = MODEL_IDENTIFIERS[name]
    if identifier != expected:
        raise FmuBuildError(
            f"{model_description}: CoSimulation modelIdentifier is {identifier!r}, expected {expected!r}"
        )
    # fmi2Instantiate compares the GUID the master read from the XML with the
    # one compiled in; catch a mismatch here rather than at run time.
    if f'#define MODEL_GUID "{guid}"' not in model_source.read_text(encoding="utf-8"):
        raise FmuBuildError(
            f"{model_source}: MODEL_GUID does not match guid {guid!r} of {model_description}"
        )
    return FmuSources(name, identifier, guid, model_source, model_description, headers)


def compiler_version(compiler: str = COMPILER) -> str:
    """Full `--version` text of the compiler; raises FmuBuildError if absent."""
    exe = shutil.which(compiler)
    if exe is None:
        raise FmuBuildError(
            f"C compiler {compiler!r} not found on PATH: the grabtwin FMUs are compiled from "
            "source on first use; install gcc (e.g. `apt-get install gcc`)"
        )
    result = subprocess.run([exe, "--version"], capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise FmuBuildError(f"`{exe} --version` failed: {result.stderr.strip()}")
    return result.stdout.strip()


def fmu_key(name: str, source_root: Path | None = None) -> str:
    """Cache key of FMU `name` with this compiler: ``<source key>-<compiler key>``
    (FmuBuildError if the compiler is missing)."""
    return f"{source_key(name, source_root)}-{compiler_key()}"


def compiler_key(compiler: str = COMPILER) -> str:
    """A hash of the compiler's identity (FmuBuildError if it is missing)."""
    return hashlib.sha256(compiler_version(compiler).encode()).hexdigest()[:12]


def find_cached(directory: Path, prefix: str, suffix: str) -> Path | None:
    """The most recent cache entry ``<prefix>*<suffix>`` in `directory`, or None.

    Entries are renamed into place once written, so any file under such a
    name is complete (temporary files start with a dot)."""
    try:
        candidates = [p for p in Path(directory).glob(f"{prefix}*{suffix}") if p.is_file()]
        return max(candidates, key=lambda p: p.stat().st_mtime_ns, default=None)
    except OSError:
        return None


def source_key(name: str, source_root: Path | None = None) -> str:
    """The part of FMU `name`'s cache key that needs no compiler: a hash of
    its sources, headers, modelDescription, FMI headers, flags and platform."""
    src = fmu_sources(name, source_root)
    header_dir = fmi2_header_dir()
    digest = hashlib.sha256()

    def add(label: str, data: bytes) -> None:
        # Length-prefixed, so that no two different inputs hash alike.
        digest.update(f"{label}:{len(data)}:".encode())
        digest.update(data)

    add("layout", _ARCHIVE_LAYOUT_VERSION.encode())
    add("name", name.encode())
    add("platform", _platform_tag().encode())
    add("flags", " ".join(CFLAGS + LIBS).encode())
    add(src.model_source.name, src.model_source.read_bytes())
    add("modelDescription.xml", src.model_description.read_bytes())
    for h in src.headers:
        add(f"common/{h.name}", h.read_bytes())
    for h in _FMI2_HEADERS:
        add(f"fmi2/{h}", (header_dir / h).read_bytes())
    return digest.hexdigest()[:20]


def compile_shared_library(
    name: str,
    output: Path,
    *,
    source_root: Path | None = None,
    extra_flags: tuple[str, ...] = (),
) -> str:
    """Compiles FMU `name` into the shared library `output`; returns the
    compiler's diagnostics (empty when clean). Raises FmuBuildError on failure."""
    src = fmu_sources(name, source_root)
    compiler_version()  # clear error if gcc is missing
    cmd = [
        COMPILER,
        *CFLAGS,
        *extra_flags,
        f"-I{src.model_source.parent.parent / 'common'}",
        f"-I{fmi2_header_dir()}",
        str(src.model_source),
        "-o",
        str(output),
        *LIBS,
    ]
    result = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise FmuBuildError(
            f"compiling {src.model_source} failed (exit {result.returncode}):\n"
            f"  {' '.join(cmd)}\n{result.stderr}"
        )
    return result.stderr


def _write_archive(src: FmuSources, library: Path, platform: str, target: Path) -> None:
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as f:
            with zipfile.ZipFile(f, "w", compression=zipfile.ZIP_DEFLATED) as zf:
                zf.write(src.model_description, "modelDescription.xml")
                zf.write(library, f"binaries/{platform}/{src.model_identifier}.so")
                zf.write(src.model_source, f"sources/{src.model_source.name}")
                for h in src.headers:
                    zf.write(h, f"sources/{h.name}")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def build_fmu(name: str, cache_dir: Path | None = None, *, source_root: Path | None = None) -> Path:
    """Path of FMU `name` ("slew_drive" or "luff_drive") in the cache,
    compiling it first if the cache holds no build of the current sources.

    `source_root` replaces this package's source tree (for tests and for
    building a modified model)."""
    cache = (Path(cache_dir) if cache_dir is not None else default_cache_dir()).absolute()
    src = fmu_sources(name, source_root)
    platform = _platform_tag()
    sources = source_key(name, source_root)
    try:
        compiler = compiler_key()
    except FmuBuildError as exc:
        # No (working) compiler: a complete build of these very sources, by
        # whichever compiler, is what a rebuild would give; use it.
        cached = find_cached(cache / "fmus", f"{name}-{sources}-", ".fmu")
        if cached is not None:
            return cached
        raise FmuBuildError(
            f"no build of FMU {name!r} for these sources in {cache / 'fmus'}, and none can be made: {exc}; "
            "or set GRABTWIN_CACHE_DIR to a cache that holds one"
        ) from None
    target = cache / "fmus" / f"{name}-{sources}-{compiler}.fmu"
    if target.is_file():
        return target

    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"grabtwin-build-{name}-") as tmp:
        library = Path(tmp) / f"{src.model_identifier}.so"
        diagnostics = _compile(name, library, source_root)
        if diagnostics.strip():
            warnings.warn(f"compiler diagnostics for {src.model_source}:\n{diagnostics}", stacklevel=2)
        _write_archive(src, library, platform, target)
    return target


def _compile(name: str, library: Path, source_root: Path | None) -> str:
    # Seam for the tests that prove a cache hit compiles nothing.
    return compile_shared_library(name, library, source_root=source_root)
