"""Build the two FMUs of a kind, tell whether built ones are stale, build where needed.

Two kinds of each FMU, with the same variables: ``"native"`` (self-contained C99,
:mod:`quad_fmu.fmi.native`, in ``DIR/native/``; the default everywhere, since a
host needs nothing installed) and ``"python"`` (pythonfmu, in ``DIR/``). One API for
both: :func:`build` builds a kind, :func:`stale` tells whether its FMUs are missing or
older than a file they are built from, :func:`ensure` builds where stale and returns
the paths, :func:`fmu_paths` names them. The FMUs' identities are
:data:`~quad_fmu.fmi.slaves.variables.MODEL_IDENTIFIERS`.

A pythonfmu FMU is made with pythonfmu's runtime: :func:`quad_fmu.fmi.bundle.plan`
decides what code goes in, :func:`~quad_fmu.fmi.bundle.stage` writes it,
:func:`quad_fmu.fmi.describe.describe` takes the slave's own account of itself,
:mod:`quad_fmu.fmi.model_description` and :mod:`quad_fmu.fmi.documentation` write the
model description and the documentation, and :func:`quad_fmu.fmi.archive.atomic_zip`
writes the archive whole or not at all.
"""
from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

from .archive import atomic_zip
from .bundle import FMUS, LIBRARY, SLAVES, FmuSpec, plan, stage
from .describe import describe
from .documentation import documentation
from .errors import BuildError
from .model_description import fig3_experiment, model_description
from .slaves.variables import MODEL_IDENTIFIERS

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


def _build_python_fmu(spec: FmuSpec, out_dir: str | os.PathLike) -> Path:
    """One pythonfmu FMU into ``out_dir``; its path."""
    bundle = plan(spec)
    target = Path(out_dir) / f"{spec.model_identifier}.fmu"
    with tempfile.TemporaryDirectory(prefix=f"quadfmu_{spec.tag}_") as tmp:
        resources = Path(tmp) / "resources"
        stage(bundle, resources)
        info = describe(resources, bundle.slave_module, bundle.package)
        xml = model_description(info, bundle, fig3_experiment(), _fmi_layer_digest())
        html = documentation(info, bundle, xml)
        with atomic_zip(target) as zf:
            zf.writestr("modelDescription.xml", xml)
            zf.writestr("documentation/index.html", html)
            for path in sorted(resources.rglob("*")):
                if path.is_file() and "__pycache__" not in path.parts:
                    zf.write(path, (Path("resources") / path.relative_to(resources)).as_posix())
            binaries = bundle.pythonfmu_dir / "resources" / "binaries"
            for path in bundle.binaries:
                rel = path.relative_to(binaries)
                zf.write(path, f"binaries/{rel.parent.as_posix()}/"
                               f"{spec.model_identifier}{path.suffix}")
    return target


def fmu_folder(build_dir: str | os.PathLike = "build", kind: str = DEFAULT_FMU_KIND) -> Path:
    """Where ``quad-fmu build --out build_dir`` puts the FMUs of a kind."""
    if kind not in FMU_KINDS:
        raise BuildError(f"FMU kind must be one of {', '.join(FMU_KINDS)}, got {kind!r}")
    return Path(build_dir) / "native" if kind == "native" else Path(build_dir)


def fmu_paths(build_dir: str | os.PathLike = "build",
              kind: str = DEFAULT_FMU_KIND) -> dict[str, Path]:
    """The FMU files of a kind by role, built or not: ``{"plant": .../QuadrotorPlant.fmu,
    "controller": .../RHCController.fmu}``."""
    folder = fmu_folder(build_dir, kind)
    return {role: folder / f"{identifier}.fmu" for role, identifier in MODEL_IDENTIFIERS.items()}


def source_files(kind: str = DEFAULT_FMU_KIND) -> list[Path]:
    """The files the FMUs of a kind are built from: for ``"python"`` the slave sources
    and the quad_fmu package; for ``"native"`` the C sources, the variable table, the
    FMI layer that generates the header and model description, and the library's
    modules the variable table takes its defaults from."""
    fmu_folder(".", kind)                           # checks the kind
    if kind == "python":
        return sorted(SLAVES.glob("*.py")) + sorted(LIBRARY.rglob("*.py"))
    from .native import NATIVE_SOURCES
    return (sorted(p for p in NATIVE_SOURCES.rglob("*") if p.is_file())
            + [SLAVES / "variables.py"] + sorted(_FMI_LAYER.glob("*.py"))
            + sorted(LIBRARY.glob("*.py")))


def stale(build_dir: str | os.PathLike = "build", kind: str = DEFAULT_FMU_KIND) -> bool:
    """True if an FMU of the kind is missing or older than a file it is built from."""
    targets = list(fmu_paths(build_dir, kind).values())
    if not all(t.is_file() for t in targets):
        return True
    newest = max(p.stat().st_mtime for p in source_files(kind))
    return min(t.stat().st_mtime for t in targets) < newest


def build(build_dir: str | os.PathLike = "build",
          kind: str = DEFAULT_FMU_KIND) -> dict[str, Path]:
    """Build the two FMUs of a kind under ``build_dir`` (in :func:`fmu_folder`); their
    paths by role, as :func:`fmu_paths`.

    Raises
    ------
    BuildError
        A bad kind, a slave that cannot be bundled or described, a failed compilation.
    MissingDependency
        The kind's tool is not installed (pythonfmu, ziglang), naming the extra.
    """
    from .errors import require
    fmu_folder(build_dir, kind)                     # checks the kind
    require("pythonfmu" if kind == "python" else "ziglang", "fmi", f"building the {kind} FMUs")
    if kind == "native":
        from .native import build_native_fmus
        return build_native_fmus(build_dir)
    return {spec.role: _build_python_fmu(spec, fmu_folder(build_dir, kind)) for spec in FMUS}


def ensure(build_dir: str | os.PathLike = "build", kind: str = DEFAULT_FMU_KIND,
           log=None) -> tuple[Path, Path]:
    """(plant, controller) FMU paths of a kind, built first if missing or stale
    (``log`` gets one line before a build)."""
    if stale(build_dir, kind):
        if log is not None:
            log(f"building the {kind} FMUs into {fmu_folder(build_dir, kind)}/ ...")
        build(build_dir, kind)
    paths = fmu_paths(build_dir, kind)
    return paths["plant"], paths["controller"]
