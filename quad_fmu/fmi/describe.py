"""The slave's own account of itself, taken from the bundled code in a fresh interpreter.

:func:`describe` imports the staged slave module the way pythonfmu's runtime
will (and checks it uses nothing of quad_fmu or pythonfmu from outside the
bundle), instantiates the slave once and returns what the model description
and the documentation are made from: pythonfmu's XML (with the value
references), the slave class's description and module text, and its variable
table as data.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from .errors import BuildError

_DESCRIBE = r"""
import dataclasses, importlib, inspect, json, sys
from xml.etree.ElementTree import tostring
resources, module_name, package = sys.argv[1], sys.argv[2], sys.argv[3]
sys.path.insert(0, resources)
module = importlib.import_module(module_name)
classes = [c for c in vars(module).values() if inspect.isclass(c)]
if len(classes) != 1 or not (classes[0].__module__.startswith(package + ".")
                             and hasattr(classes[0], "VARIABLES")):
    sys.exit(f"{module_name} must hold exactly one class, the slave's from {package}, "
             f"found {classes}")
cls = classes[0]
slave = cls(instance_name="modelDescription", resources=resources)
xml = tostring(slave.to_xml(), encoding="unicode")
leaked = sorted(m for m in sys.modules if m.split(".")[0] in ("quad_fmu", "pythonfmu"))
if leaked:
    sys.exit(f"the bundled code imported modules from outside the FMU: {leaked}")
variables = [{**dataclasses.asdict(v), "fmi_variability": v.fmi_variability}
             for v in cls.VARIABLES]
print(json.dumps({"class": cls.__name__, "description": cls.description, "xml": xml,
                  "module_doc": sys.modules[cls.__module__].__doc__ or "",
                  "variables": variables, "log": [m.msg for m in slave.log_queue]}))
"""


def describe(resources: Path, module: str, package: str) -> dict:
    """Describe the slave of ``module`` staged in ``resources`` (see the module doc).

    Returns
    -------
    dict with ``class``, ``description``, ``module_doc``, ``xml`` and
    ``variables`` (one dict a variable, the fields of
    :class:`quad_fmu.fmi.slaves.variables.Var` and its ``fmi_variability``).
    """
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    proc = subprocess.run([sys.executable, "-I", "-c", _DESCRIBE, str(resources), module,
                           package],
                          capture_output=True, text=True, env=env, timeout=300)
    if proc.returncode != 0:
        raise BuildError(f"describing {module} failed:\n{proc.stderr.strip()}")
    info = json.loads(proc.stdout)
    if info["log"]:
        raise BuildError(f"{module} logged while being described: {info['log']}")
    return info
