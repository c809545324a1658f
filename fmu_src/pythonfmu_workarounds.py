"""Workarounds for defects of pythonfmu 0.7.0's runtime, each with the defect it covers.

They are valid for pythonfmu 0.7.0 exactly (the version pyproject.toml pins for
the ``fmi`` extra): the runtime binaries and the Python runtime bundled into the
FMUs come from that release. Each function below names the defect, observed in
the runtime's C++ slave wrapper (``pythonfmu-export``), and what it does about it.

1. **Reference counts on exceptions.** When a Python method called by the
   runtime raises, the runtime turns the exception into ``fmi2Fatal`` and, in
   doing so, releases its references to the slave instance, its class and its
   log queue once more than it took; a later ``fmi2Reset`` or
   ``fmi2FreeInstance`` releases them again. :func:`pin` keeps extra
   references first, so those releases never free a live object and the host
   can still terminate, reset and free the instance.
2. **Interpreter guard freed twice at exit** (pythonfmu issue 229). On Linux the
   runtime library's destructor runs after the static destructor of its
   interpreter guard, which can abort a Python host when the process exits.
   :func:`release_runtime_at_exit` has the runtime release the guard from
   Python's ``atexit``, before the C exit handlers run.
3. **sys.path grows.** The runtime inserts the FMU's resources folder at the
   front of ``sys.path`` on every instantiation and never removes it.
   :func:`forget_resources_path` takes the entry out once the bundled modules
   are imported.
4. **The slave module is executed again on every instantiation.** To find the
   slave class the runtime executes the source of the module named in
   ``resources/slavemodule.txt`` again, with the module's namespace as globals,
   looks for a subclass of ``Fmi2Slave`` among the new locals, never releases
   the lists and strings it inspects, and releases the module's namespace once
   more than it took (the class lookup of pythonfmu issue 228 is the same code).
   :data:`SLAVE_MODULE` is what the build writes as that module: an import of
   the class from the bundled package (so executing it again defines nothing
   new), and one more reference to its namespace each time it runs, which
   covers the extra release.
"""
from __future__ import annotations

import atexit
import ctypes
import os
import sys
import threading
from pathlib import Path

#: The module pythonfmu's runtime loads (``slavemodule.txt``): see defect 4.
SLAVE_MODULE = '''"""The slave class of {model}.fmu, for pythonfmu's runtime (quad_fmu.fmi.bundle)."""
from {package}.{slave} import {model}
_NAMESPACE_REFS = globals().setdefault("_NAMESPACE_REFS", [])
_NAMESPACE_REFS.append(globals())
'''

#: Objects kept alive for the runtime after an exception (defect 1).
_PINNED: list = []
_RELEASE_AT_EXIT: set[str] = set()


def pin(slave) -> None:
    """Keep references the runtime is about to release once too often (defect 1).

    On an exception it releases the instance, the class and the log queue once
    more than it took; fmi2Reset or fmi2FreeInstance may release the instance and
    the queue once more. Two extra references each cover both.
    """
    _PINNED.extend((slave, slave, slave.log_queue, slave.log_queue, type(slave)))


def release_runtime_at_exit(resources: str | None, model_identifier: str) -> None:
    """Have this FMU's runtime library release its interpreter guard at Python's exit
    (defect 2).

    Only in a Python host on Linux (the thread calling the FMU is the interpreter's
    main thread); where the runtime started Python itself it finalizes it alone.
    """
    if not (sys.platform.startswith("linux") and resources
            and threading.current_thread() is threading.main_thread()):
        return
    library = Path(resources).parent / "binaries" / "linux64" / f"{model_identifier}.so"
    path = str(library)
    if path in _RELEASE_AT_EXIT or not library.is_file():
        return
    _RELEASE_AT_EXIT.add(path)
    atexit.register(_release_runtime, path)


def _release_runtime(path: str) -> None:
    try:
        # RTLD_NOLOAD: only a library that is still loaded, never load it again.
        ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_LAZY).finalizePythonInterpreter()
    except Exception:
        pass


def forget_resources_path(resources: str | None) -> None:
    """Take out of ``sys.path`` the entry the runtime put first for this instance
    (defect 3).

    The runtime inserts the resources folder at ``sys.path[0]`` on every
    instantiation, imports the slave module and calls the constructor. The
    bundled modules are imported by then (and import one another through their
    package), so the entry is dropped here, with the import system's cached
    finder for it. On a reset the runtime constructs the instance again without
    inserting anything, and nothing is dropped.
    """
    if resources and sys.path and sys.path[0] == resources:
        del sys.path[0]
        if resources not in sys.path:
            sys.path_importer_cache.pop(resources, None)
