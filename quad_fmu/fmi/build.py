"""Build QuadrotorPlant.fmu and RHCController.fmu, and tell whether built ones are stale.

Two kinds of each FMU, with the same variables: ``"native"`` (self-contained C99,
:mod:`quad_fmu.fmi.native`, in ``DIR/native/``; the default everywhere, since a
host needs nothing installed) and ``"python"`` (pythonfmu, in ``DIR/``).
:func:`ensure_fmus` builds a kind where it is missing or stale and returns its paths.

:func:`build_fmus` makes both FMI 2.0 co-simulation FMUs with pythonfmu's
runtime: for each, :func:`quad_fmu.fmi.bundle.plan` decides what code goes in,
:func:`~quad_fmu.fmi.bundle.stage` writes it, :func:`quad_fmu.fmi.describe.describe`
takes the slave's own account of itself, :mod:`quad_fmu.fmi.model_description`
and :mod:`quad_fmu.fmi.documentation` write the model description and the
documentation, and this module zips the archive (written to a temporary name
and renamed, so a failed build never leaves a half-written FMU).
"""
from __future__ import annotations

import hashlib
import os
import tempfile
import zipfile
from pathlib import Path

from .bundle import FMUS, LIBRARY, SLAVES, FmuSpec, plan, stage
from .describe import describe
from .documentation import documentation
from .model_description import fig3_experiment, model_description

PLANT_FILE = "QuadrotorPlant.fmu"
CONTROLLER_FILE = "RHCController.fmu"
#: The kinds of FMU, the default first.
FMU_KINDS = ("native", "python")
DEFAULT_FMU_KIND = "native"
#: The FMI layer's own code, part of every FMU's GUID.
_FMI_LAYER = Path(__file__).resolve().parent


def _fmi_layer_digest() -> str:
    h = hashlib.sha256()
    for path in sorted(_FMI_LAYER.glob("*.py")):
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:12]


def build_fmu(spec: FmuSpec, out_dir: str | os.PathLike = "build") -> Path:
    """Build one FMU into ``out_dir`` (created if needed); returns its path."""
    bundle = plan(spec)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    target = out / f"{spec.model_identifier}.fmu"
    with tempfile.TemporaryDirectory(prefix=f"quadfmu_{spec.tag}_") as tmp:
        resources = Path(tmp) / "resources"
        stage(bundle, resources)
        info = describe(resources, bundle.slave_module, bundle.package)
        xml = model_description(info, bundle, fig3_experiment(), _fmi_layer_digest())
        html = documentation(info, bundle, xml)
        partial = out / f".{target.name}.{os.getpid()}.partial"
        try:
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
                zf.writestr("modelDescription.xml", xml)
                zf.writestr("documentation/index.html", html)
                for path in sorted(resources.rglob("*")):
                    if path.is_file() and "__pycache__" not in path.parts:
                        zf.write(path, (Path("resources") / path.relative_to(resources))
                                 .as_posix())
                binaries = bundle.pythonfmu_dir / "resources" / "binaries"
                for path in bundle.binaries:
                    rel = path.relative_to(binaries)
                    zf.write(path, f"binaries/{rel.parent.as_posix()}/"
                                   f"{spec.model_identifier}{path.suffix}")
            os.replace(partial, target)
        finally:
            partial.unlink(missing_ok=True)
    return target


def build_fmus(out_dir: str | os.PathLike = "build") -> dict[str, Path]:
    """Build QuadrotorPlant.fmu and RHCController.fmu into ``out_dir``.

    Returns
    -------
    dict
        ``{"plant": .../QuadrotorPlant.fmu, "controller": .../RHCController.fmu}``.

    Raises
    ------
    BuildError
        If a slave source cannot be bundled or described.
    """
    return {spec.role: build_fmu(spec, out_dir) for spec in FMUS}


def source_files() -> list[Path]:
    """The files the FMUs are built from: the slave sources and the quad_fmu package."""
    return sorted(SLAVES.glob("*.py")) + sorted(LIBRARY.rglob("*.py"))


def fmus_stale(out_dir: str | os.PathLike = "build") -> bool:
    """True if an FMU in ``out_dir`` is missing or older than a file it is built from."""
    targets = [Path(out_dir) / f"{spec.model_identifier}.fmu" for spec in FMUS]
    if not all(t.is_file() for t in targets):
        return True
    newest = max(p.stat().st_mtime for p in source_files())
    return min(t.stat().st_mtime for t in targets) < newest


def fmu_folder(build_dir: str | os.PathLike = "build", kind: str = DEFAULT_FMU_KIND) -> Path:
    """Where ``quad-fmu build --out build_dir`` puts the FMUs of a kind."""
    if kind not in FMU_KINDS:
        from .errors import BuildError
        raise BuildError(f"FMU kind must be one of {', '.join(FMU_KINDS)}, got {kind!r}")
    return Path(build_dir) / "native" if kind == "native" else Path(build_dir)


def native_source_files() -> list[Path]:
    """The files the native FMUs are built from: the C sources, the variable table and
    the Python modules that generate their header and model description."""
    from .native import NATIVE_SOURCES
    return (sorted(p for p in NATIVE_SOURCES.rglob("*") if p.is_file())
            + [SLAVES / "variables.py"] + sorted(_FMI_LAYER.glob("*.py"))
            + sorted(LIBRARY.glob("*.py")))


def stale(build_dir: str | os.PathLike = "build", kind: str = DEFAULT_FMU_KIND) -> bool:
    """True if an FMU of the kind is missing or older than a file it is built from."""
    if kind == "python":
        return fmus_stale(build_dir)
    folder = fmu_folder(build_dir, kind)
    targets = [folder / PLANT_FILE, folder / CONTROLLER_FILE]
    if not all(t.is_file() for t in targets):
        return True
    newest = max(p.stat().st_mtime for p in native_source_files())
    return min(t.stat().st_mtime for t in targets) < newest


def build_kind(build_dir: str | os.PathLike = "build",
               kind: str = DEFAULT_FMU_KIND) -> dict[str, Path]:
    """Build the FMUs of one kind under ``build_dir`` (see :func:`fmu_folder`)."""
    fmu_folder(build_dir, kind)                     # checks the kind
    if kind == "native":
        from .native import build_native_fmus
        return build_native_fmus(build_dir)
    return build_fmus(build_dir)


def ensure_fmus(build_dir: str | os.PathLike = "build", kind: str = DEFAULT_FMU_KIND,
                log=None) -> tuple[Path, Path]:
    """(plant, controller) FMU paths of a kind, built first if missing or stale
    (``log`` gets one line before a build). Building needs the kind's tool: pythonfmu
    for ``"python"``, ziglang for ``"native"`` (MissingDependency naming the extra)."""
    if stale(build_dir, kind):
        from .errors import require
        require("pythonfmu" if kind == "python" else "ziglang", "fmi",
                f"building the {kind} FMUs")
        if log is not None:
            log(f"building the {kind} FMUs into {fmu_folder(build_dir, kind)}/ ...")
        build_kind(build_dir, kind)
    folder = fmu_folder(build_dir, kind)
    return folder / PLANT_FILE, folder / CONTROLLER_FILE
