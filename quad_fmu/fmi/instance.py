"""One FMPy instance of an FMU: load, log, parameterize, step, read and free.

:class:`FmuInstance` is the one place that sets up ``fmpy.fmi2.FMU2Slave``: it
reads the model description, checks the variables a role needs, extracts the
archive (or uses a folder already extracted), instantiates with a logger of its
own (FMPy's printf proxy keeps one global target, which would send two FMUs'
messages to the last one loaded), and offers access by variable name: the
checked ``set``/``get`` for set-up and tests, and the ``reader``/``writer``
closures over raw ``fmi2GetReal``/``fmi2SetReal`` for the master's per-step path.
Calls that fail raise FMPy's ``FMICallException``; :meth:`FmuInstance.error`
turns one into a :class:`~quad_fmu.fmi.errors.CosimError` naming the FMU, the call
and the FMU's own log message.
"""
from __future__ import annotations

import ctypes
import math
import shutil
from pathlib import Path

import numpy as np

from .errors import CosimError, require

FMI_OK, FMI_WARNING, FMI_DISCARD, FMI_ERROR, FMI_FATAL, FMI_PENDING = range(6)


def _refused(function: str, status: int) -> Exception:
    """FMPy's exception for a call of ``function`` that returned ``status``."""
    from fmpy.fmi1 import FMICallException
    return FMICallException(function=function, status=status)
_STATUS_LABELS = ("ok", "warning", "discard", "error", "fatal", "pending")
#: Messages kept per instance (the count of all of them is ``logged``).
_KEEP_MESSAGES = 200


def picker(indices: list[int]):
    """A function taking the entries ``indices`` of a list: a slice where they are
    consecutive (the variable table's order), else an index list."""
    first = indices[0] if indices else 0
    if indices == list(range(first, first + len(indices))):
        part = slice(first, first + len(indices))
        return lambda values: values[part]
    return lambda values: [values[i] for i in indices]


class FmuInstance:
    """One instance of an FMI 2.0 co-simulation FMU through FMPy.

    Parameters
    ----------
    path : path, optional
        The .fmu file (read and extracted here; the folder is removed on close).
    unzipdir, model_description : optional
        A folder the FMU is already extracted to and its model description
        (``fmpy.read_model_description``), instead of ``path``; the folder is
        left in place on close.
    role : str, optional
        What the FMU is for ("plant", "controller"), for messages.
    expect : dict, optional
        causality -> variable names the FMU must have with that causality;
        CosimError naming the first that is missing or has another causality.
    instance_name : str
    logging : bool
        ``loggingOn`` of the instance.
    keep_messages : int or None
        Log messages kept in :attr:`messages` (the last ones; None: all).

    Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, path=None, *, unzipdir=None, model_description=None,
                 role: str = "FMU", expect: dict | None = None,
                 instance_name: str = "instance", logging: bool = True,
                 keep_messages: int | None = _KEEP_MESSAGES) -> None:
        fmpy = require("fmpy", "fmi", "running an FMU")
        from fmpy.fmi2 import FMU2Slave

        self.role = role
        self.messages: list[tuple[int, str]] = []
        self.logged = 0
        self._keep = keep_messages
        self.fmu = None
        self.unzipdir: str | None = None
        self._owns_unzipdir = False
        self._instantiated = False
        self.initialized = False
        if unzipdir is not None:
            self.path = Path(path) if path is not None else Path(unzipdir)
            md = model_description or fmpy.read_model_description(str(unzipdir))
        else:
            self.path = Path(path)
            if not self.path.is_file():
                raise CosimError(f"{self.path}: no such FMU file ({role})")
            try:
                md = fmpy.read_model_description(str(self.path))
            except Exception as exc:       # fmpy raises zipfile, lxml and its own errors
                raise CosimError(f"{self.path}: not a readable FMU ({role}): {exc}") from None
        if md.fmiVersion != "2.0" or md.coSimulation is None:
            raise CosimError(f"{self.path}: not an FMI 2.0 co-simulation FMU ({role})")
        self.md = md
        self.vars = {v.name: v for v in md.modelVariables}
        for causality, names in (expect or {}).items():
            for name in names:
                v = self.vars.get(name)
                if v is None or v.causality != causality:
                    found = "is missing" if v is None else f"has causality {v.causality!r}"
                    raise CosimError(
                        f"{self.path}: variable {name!r} must be an {causality} of the {role} "
                        f"FMU, but it {found} (is this the {role} FMU?)")
        self.outputs = [v.name for v in md.modelVariables if v.causality == "output"]
        self.real_outputs = [n for n in self.outputs if self.vars[n].type == "Real"]
        if unzipdir is None:
            self.unzipdir = fmpy.extract(str(self.path))
            self._owns_unzipdir = True
        else:
            self.unzipdir = str(unzipdir)
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName=instance_name)
        self._callbacks = self._make_callbacks()
        try:
            self.fmu.instantiate(callbacks=self._callbacks, loggingOn=logging)
        except Exception as exc:
            text = self.messages_since(0)
            self.close()
            raise CosimError(f"{self.path}: could not instantiate: {exc}; {text}") from None
        self._instantiated = True
        # The same loaded library, through entries without FMPy's argument types (raw).
        self._untyped = ctypes.CDLL(self.fmu.dll._name, handle=self.fmu.dll._handle)
        self._do_step = getattr(self._untyped, "fmi2DoStep")
        self._component = self.component
        self._h = ctypes.c_double(math.nan)     # the last step size, as a ctypes argument

    def _make_callbacks(self):
        from fmpy import calloc, free
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

        def logger(env, instance, status, category, message):
            # The message is a printf format; these FMUs log no arguments, only "%%".
            text = message.decode("utf-8", "replace").replace("%%", "%") if message else ""
            self.messages.append((status, text))
            self.logged += 1
            if self._keep is not None:
                del self.messages[:-self._keep]

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._logger = cb.logger                   # keep the callback alive
        return cb

    def __enter__(self) -> "FmuInstance":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- messages ------------------------------------------------------------------------
    def errors(self) -> list[str]:
        """The messages logged with status error."""
        return [m for s, m in self.messages if s == FMI_ERROR]

    def messages_since(self, mark: int) -> str:
        """The messages logged since ``logged`` was ``mark``, joined."""
        kept = min(self.logged - mark, len(self.messages))
        new = [m.strip().replace("\n", " ") for _, m in self.messages[len(self.messages) - kept:]]
        # pythonfmu's runtime echoes every Python exception with a generic line;
        # the slave's own message before it is the one that names the culprit.
        own = [m for m in new if not m.startswith("Fatal py exception")]
        return "; ".join(own or new) or "no log message"

    def error(self, exc: Exception, mark: int, t: float | None = None) -> CosimError:
        """A CosimError for a failed call: FMU, call, status, time and log messages (a
        CosimError already made, as :meth:`reader` and :meth:`writer` raise, as it is)."""
        if isinstance(exc, CosimError):
            return exc
        what = str(exc).rstrip(".")
        if hasattr(exc, "function") and hasattr(exc, "status"):
            label = _STATUS_LABELS[exc.status] if 0 <= exc.status < 6 else exc.status
            what = f"{exc.function} returned {label}"
        at = "" if t is None else f" at t = {t:.6g} s"
        return CosimError(f"{self.path.name}: {what}{at}: {self.messages_since(mark)}", None, t)

    # -- values by name --------------------------------------------------------------------
    def vrs(self, names) -> list[int]:
        return [self.vars[n].valueReference for n in names]

    def set(self, **values) -> None:
        """Set variables by name, each through the setter of its type."""
        self.set_values(values)

    def set_values(self, values: dict) -> None:
        for name, value in values.items():
            v = self.vars.get(name)
            if v is None or v.causality not in ("parameter", "input"):
                raise CosimError(f"{self.path}: has no parameter or input {name!r}")
            vr = [v.valueReference]
            if v.type == "Real":
                self.fmu.setReal(vr, [float(value)])
            elif v.type == "Boolean":
                self.fmu.setBoolean(vr, [bool(value)])
            elif v.type in ("Integer", "Enumeration"):
                self.fmu.setInteger(vr, [int(value)])
            else:
                raise CosimError(f"{self.path}: variable {name!r} has type {v.type}")

    def set_reals(self, names, values) -> None:
        self.fmu.setReal(self.vrs(names), [float(v) for v in values])

    def get(self, names) -> np.ndarray:
        """Real variables by name."""
        return np.array(self.fmu.getReal(self.vrs(names)))

    def get_int(self, names) -> list[int]:
        return self.fmu.getInteger(self.vrs(names))

    def raw(self, function: str):
        """A call of the FMI function ``function`` straight through the loaded library,
        for the per-step path; the status is checked and a refusal raises FMPy's
        ``FMICallException``.

        The entry has no ctypes argument types (FMPy's entries do): the caller passes
        ctypes objects it built once (the instance as ``ctypes.c_void_p``, counts as
        ``ctypes.c_size_t``, reals as ``ctypes.c_double``, value references and values
        as ctypes arrays; fmi2Boolean as a Python int), which saves the argument
        conversion that is most of a call's cost next to a native FMU's work."""
        call = getattr(self._untyped, function)

        def checked(*args) -> None:
            status = call(*args)
            if status > FMI_WARNING:
                raise _refused(function, status)
        return checked

    @property
    def component(self) -> ctypes.c_void_p:
        """The instance pointer, as the argument of a :meth:`raw` call."""
        return ctypes.c_void_p(self.fmu.component)

    def reader(self, names, kind: str = "Real"):
        """A function returning the current values of ``names`` (Real or Integer) as a list,
        for the per-step path; a refusal raises the CosimError of :meth:`error`."""
        vr = (ctypes.c_uint * len(names))(*self.vrs(names))
        function = "fmi2GetReal" if kind == "Real" else "fmi2GetInteger"
        buf = (ctypes.c_double if kind == "Real" else ctypes.c_int) * len(names)
        buf = buf()
        # The values as a list through a memoryview in the native format: a quarter
        # less time than slicing the ctypes array.
        view = memoryview(buf).cast("B").cast("d" if kind == "Real" else "i")
        call = getattr(self._untyped, function)      # the untyped entry, as in raw
        component, n = self._component, ctypes.c_size_t(len(names))

        def read() -> list:
            if n.value:
                mark = self.logged
                status = call(component, vr, n, buf)
                if status > FMI_WARNING:
                    raise self.error(_refused(function, status), mark)
            return view.tolist()
        return read

    def writer(self, names):
        """A function ``write(values, t=None)`` setting the Real variables ``names`` from a
        sequence of values, for the per-step path; a value that is not a number or a
        refusal raises the CosimError of :meth:`error` (at t, if given)."""
        vr = (ctypes.c_uint * len(names))(*self.vrs(names))
        buf = (ctypes.c_double * len(names))()
        call, component = getattr(self._untyped, "fmi2SetReal"), self._component
        n = ctypes.c_size_t(len(names))

        def write(values, t: float | None = None) -> None:
            mark = self.logged
            try:
                buf[:] = values
            except Exception as exc:
                raise self.error(exc, mark, t) from None
            status = call(component, vr, n, buf)
            if status > FMI_WARNING:
                raise self.error(_refused("fmi2SetReal", status), mark, t)
        return write

    # -- life cycle ------------------------------------------------------------------------
    def initialize(self, t0: float = 0.0, parameters: dict | None = None) -> None:
        """(Reset if initialized,) set up the experiment at t0, set the parameters by
        name in initialization mode, and leave it."""
        if self.initialized:
            self.fmu.reset()
            self.initialized = False
        self.fmu.setupExperiment(startTime=t0)
        self.fmu.enterInitializationMode()
        self.initialized = True
        self.set_values(parameters or {})
        self.fmu.exitInitializationMode()

    def step(self, t: float, h: float) -> None:
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def checked_step(self, t: float, h: float) -> None:
        """``fmi2DoStep(t, h)`` through the raw call; a refusal raises the CosimError of
        :meth:`error` (the master's per-step path)."""
        mark = self.logged
        try:
            if h != self._h.value:
                self._h = ctypes.c_double(h)
            status = self._do_step(self._component, ctypes.c_double(t), self._h, 1)
            if status > FMI_WARNING:
                raise _refused("fmi2DoStep", status)
        except Exception as exc:
            raise self.error(exc, mark, t) from None

    def close(self) -> None:
        """Terminate and free the instance (errors ignored), remove an owned folder."""
        if self.fmu is not None:
            try:
                if self.initialized:
                    self.fmu.terminate()
            except Exception:
                pass
            try:
                if self._instantiated:
                    self.fmu.freeInstance()
                else:
                    self.fmu.freeLibrary()
            except Exception:
                pass
            self.fmu = None
        if self.unzipdir is not None and self._owns_unzipdir:
            shutil.rmtree(self.unzipdir, ignore_errors=True)
        self.unzipdir = None
