"""The plain C FMI host (``bench/host.c``): the floor a master's per-period cost is
measured against, and the tests' host that flies the native FMUs without Python.

The host loads the two native FMUs' binaries with dlopen (LoadLibrary on win64), flies
the paper's Fig. 3 loop (Jacobi, delta = 0.01 s, 2000 periods) with the seven FMI calls
a period a master makes (the plant's outputs, the controller's command, the plant's and
the controller's inputs, both steps, the controller's status), prints the loop's wall
time, then checks the FMUs' error paths and states.
"""
from __future__ import annotations

import re
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from quad_fmu.fmi.native import MODEL_IDENTIFIERS, NATIVE_SOURCES, PLATFORMS, compiler

#: The host's source.
HOST = Path(__file__).resolve().parent / "host.c"
#: The periods of the host's loop, and its period [s].
HOST_STEPS, HOST_DELTA = 2000, 0.01
#: The compiler flags of every host build (the sanitizer builds add their own).
HOST_FLAGS = ("-std=c99", "-D_POSIX_C_SOURCE=199309L", f"-I{NATIVE_SOURCES / 'fmi2'}")


def compile_host(out_dir: Path, platform: str = "linux64", *, cc=None,
                 flags=("-Wall", "-Wextra", "-Werror", "-O2")) -> Path:
    """The host built for ``platform`` (``linux64``, or ``win64`` to run under Wine) into
    ``out_dir``, with the project's compiler (or ``cc``, a command list); RuntimeError
    with the compiler's output if it fails."""
    out_dir = Path(out_dir)
    if platform == "linux64":
        exe, extra = out_dir / "host", ["-mcpu=baseline", "-ldl", "-lm"] if cc is None \
            else ["-ldl", "-lm"]
    else:
        exe, extra = out_dir / "host.exe", ["-target", PLATFORMS[platform][0]]
    proc = subprocess.run([*(compiler() if cc is None else cc), *HOST_FLAGS, *flags,
                           str(HOST), "-o", str(exe), *extra], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"the C host did not compile: {proc.stderr}")
    return exe


def host_arguments(native_fmus: dict, out_dir: Path, platform: str = "linux64") -> list[str]:
    """The host's arguments for the FMUs (``{"plant": path, "controller": path}``,
    extracted under ``out_dir``): their binaries of ``platform``, their GUIDs and the
    plant's resource URI."""
    dirs = {}
    for role, fmu in native_fmus.items():
        dirs[role] = Path(out_dir) / role
        zipfile.ZipFile(fmu).extractall(dirs[role])
    guids = [ET.fromstring((dirs[r] / "modelDescription.xml").read_bytes()).get("guid")
             for r in ("plant", "controller")]
    suffix = PLATFORMS[platform][1]
    binary = {r: dirs[r] / "binaries" / platform / (MODEL_IDENTIFIERS[r] + suffix)
              for r in ("plant", "controller")}
    uri = (dirs["plant"] / "resources").as_uri()
    if platform == "win64":     # Wine maps the Linux root to drive Z:
        binary = {r: "Z:" + str(b).replace("/", "\\") for r, b in binary.items()}
        uri = "file:///Z:" + str(dirs["plant"] / "resources")
    return [str(binary["plant"]), str(binary["controller"]), *guids, uri]


def host_period_us(command: list[str]) -> float:
    """One run of the host: its closed loop's wall time per period [us]; RuntimeError
    with its output if it fails."""
    proc = subprocess.run(command, capture_output=True, text=True, timeout=600)
    found = re.search(r"closed loop: \d+ steps, .* wall ([0-9.eE+-]+) s", proc.stdout)
    if proc.returncode != 0 or found is None:
        raise RuntimeError(f"the C host failed: {proc.stdout[-2000:]} {proc.stderr[-2000:]}")
    return float(found.group(1)) / HOST_STEPS * 1e6
