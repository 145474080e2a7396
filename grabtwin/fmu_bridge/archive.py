"""The FMU archive, before any binary is loaded: where it is, whether it is an
FMU at all, its modelDescription, and a binary for this platform.

Version-independent; the FMI 2.0 and 3.0 calls live in fmi2.py and fmi3.py.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import fmpy

from .errors import FmuError, FmuFileError
from .mapping import FmuMapping


def resolve_fmu_path(mapping: FmuMapping, cache_dir: str | Path | None) -> Path:
    """The FMU file the mapping names, or our builtin one built (or found) in the cache.

    A missing file is the mapping's fault (FmuFileError, a ValueError); a
    builtin FMU that cannot be built here (no compiler, no cached build) is
    an FmuError naming what is missing."""
    if mapping.fmu_path is not None:
        if not mapping.fmu_path.is_file():
            raise FmuFileError(
                f"no such FMU file (named by [fmu] path in {mapping.source})", fmu_path=mapping.fmu_path
            )
        return mapping.fmu_path
    try:
        from grabtwin.fmus.build import FmuBuildError, build_fmu
    except ImportError as exc:
        raise FmuError(
            f"builtin FMU {mapping.builtin!r} (named in {mapping.source}) needs grabtwin.fmus.build: {exc}",
            fmu_path=mapping.source,
        ) from exc
    try:
        return Path(build_fmu(mapping.builtin, cache_dir=cache_dir)).absolute()
    except FmuBuildError as exc:
        raise FmuError(
            f"builtin FMU {mapping.builtin!r} (named by [fmu] builtin) is not available: {exc}",
            fmu_path=mapping.source,
        ) from exc


def read_model_description(path: Path):
    """The FMU's modelDescription (fmpy), refusing what is not an FMI 2.0 / 3.0
    co-simulation FMU with an FmuError naming the file."""
    try:
        is_zip = zipfile.is_zipfile(path)
        names = zipfile.ZipFile(path).namelist() if is_zip else []
    except (OSError, zipfile.BadZipFile) as exc:
        raise FmuError(f"cannot open FMU archive: {exc}", fmu_path=path) from exc
    if not is_zip:
        raise FmuError("not an FMU: the file is not a zip archive", fmu_path=path)
    if "modelDescription.xml" not in names:
        raise FmuError("not an FMU: the archive has no modelDescription.xml", fmu_path=path)
    try:
        md = fmpy.read_model_description(str(path), validate=True)
    except Exception as exc:
        raise FmuError(f"invalid modelDescription.xml: {exc}", fmu_path=path) from exc
    major = str(md.fmiVersion).split(".")[0]
    if major not in ("2", "3"):
        raise FmuError(f"FMI version {md.fmiVersion} is not supported (2.0 or 3.0 only)", fmu_path=path)
    if md.coSimulation is None:
        kinds = [k for k, v in (("model exchange", md.modelExchange),
                                ("scheduled execution", getattr(md, "scheduledExecution", None))) if v]
        raise FmuError(
            f"the FMU offers no co-simulation interface (only {', '.join(kinds) or 'nothing'}); "
            "the bridge couples co-simulation FMUs only",
            fmu_path=path,
        )
    return md


def check_binary(path: Path, fmi_major: str, model_identifier: str) -> None:
    """The archive holds a shared library for this platform, where FMI `fmi_major` puts it."""
    platform = fmpy.platform if fmi_major == "2" else fmpy.platform_tuple
    binary = f"binaries/{platform}/{model_identifier}{fmpy.sharedLibraryExtension}"
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
    if binary not in names:
        found = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
        raise FmuError(
            f"no binary for this platform ({binary}); the FMU has: {', '.join(found) or 'no binaries'}",
            fmu_path=path,
        )


def extract(path: Path, directory: Path) -> None:
    fmpy.extract(str(path), str(directory))
