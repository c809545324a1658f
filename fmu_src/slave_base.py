"""The generic FMI slave: the variable table and the FMI plumbing around the library.

Each slave (``quadrotor_plant.py``, ``rhc_controller.py``) takes its variables
from :mod:`.variables` and says how to build its library object from the
parameter values (:meth:`SlaveBase.build`), how to advance it
(:meth:`SlaveBase.step`) and what its outputs are (:meth:`SlaveBase.outputs`).
:class:`SlaveBase` registers the variables in one loop and does the rest:

- values live in one dict keyed by variable name; parameters are applied when
  initialization ends, and are fixed after it;
- ``exit_initialization_mode`` builds the library object and fails, naming the
  parameter, if a value breaks its rule (the library's ``ParameterError``);
- ``do_step`` checks every Real input is finite and the step size is finite and
  >= 0; it never raises: a bad input or step size is logged (status error,
  naming the variable) and the step is refused (the pythonfmu runtime then
  returns fmi2Discard), leaving the state as it was;
- FMU state get/set/serialize covers the values and the complete internal
  state of the library object, so a restored run continues bit for bit; a
  serialized state is a pickle behind a checksum: bytes changed after
  serialization are refused before they are unpickled, and a state that does
  not restore leaves the instance as it was (a pickle runs code when loaded:
  deserialize only states this FMU wrote).

What works around pythonfmu's runtime is in :mod:`.pythonfmu_workarounds`.
The build (``quad_fmu.fmi.bundle``) bundles this module into each FMU under the
FMU's own package name and rewrites its ``pythonfmu`` and ``quad_fmu`` imports
to the bundled copies.
"""
from __future__ import annotations

import copy
import functools
import hashlib
import math
import pickle
from typing import Any, Callable

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

from quad_fmu.errors import ParameterError, QuadFmuError

from .pythonfmu_workarounds import forget_resources_path, pin, release_runtime_at_exit
from .variables import LOG_CATEGORIES, Var

_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean}
_CAST: dict[str, Callable[[Any], Any]] = {"Real": float, "Integer": int, "Boolean": bool}


def _raises_to_runtime(method):
    """Wrap an FMI entry point whose exceptions reach the runtime: log, pin, re-raise."""

    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except Exception as exc:
            self._log_error(f"{method.__name__}: {exc}" if not isinstance(exc, QuadFmuError)
                            else str(exc))
            pin(self)
            raise

    return wrapper


#: The head of a serialized state: the format, then the checksum of the pickle behind it
#: (bytes damaged on their way back, a file cut short or a flipped bit, are refused
#: before they are unpickled).
_SERIAL_MAGIC = b"quad-fmu state 4\n"
_CHECKSUM_SIZE = 16


def _checksum(payload: bytes) -> bytes:
    return hashlib.blake2b(payload, digest_size=_CHECKSUM_SIZE).digest()


class _InvalidState:
    """What deserialization returns for bytes it cannot read."""

    def __init__(self, reason: str) -> None:
        self.reason = reason


class SlaveBase(Fmi2Slave):
    """Base of the quad-fmu FMI 2.0 co-simulation slaves (see module doc).

    Subclasses set ``VARIABLES`` (from :mod:`.variables`) and ``description`` and implement
    :meth:`build`, :meth:`step` and :meth:`outputs`.
    """

    VARIABLES: tuple[Var, ...] = ()
    description = ""
    log_categories = dict(LOG_CATEGORIES)

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self._values: dict[str, Any] = {}
        self._specs: dict[str, Var] = {}
        for var in self.VARIABLES:
            self._specs[var.name] = var
            self._values[var.name] = _CAST[var.type](var.start) if var.start is not None \
                else _CAST[var.type](0)
            self.register_variable(_TYPES[var.type](
                var.name,
                causality=Fmi2Causality[var.causality],
                variability=Fmi2Variability[var.fmi_variability],
                description=var.description,
                getter=functools.partial(self._values.__getitem__, var.name),
                setter=functools.partial(self._set, var.name),
            ))
        self._real_inputs = tuple(v.name for v in self.VARIABLES
                                  if v.causality == "input" and v.type == "Real")
        # Value reference -> name, for the per-step get/set fast paths below.
        by_name = {var.name: vr for vr, var in self.vars.items()}
        self._real_vrs = {by_name[v.name]: v.name for v in self.VARIABLES if v.type == "Real"}
        self._input_vrs = {by_name[v.name]: v.name for v in self.VARIABLES
                           if v.causality == "input" and v.type == "Real"}
        self._initialized = False
        self._core = None
        forget_resources_path(self.resources)
        release_runtime_at_exit(self.resources, type(self).__name__)
        try:
            # The defaults are valid: the outputs before initialization are theirs.
            self._core = self.build(self._values)
            self._publish()
        except Exception as exc:  # never raise from the constructor
            self._log_error(f"default parameters rejected: {exc}")

    # -- what a slave provides -------------------------------------------------------

    def build(self, values: dict[str, Any]):
        """The library object for these parameter values (raises ParameterError)."""
        raise NotImplementedError

    def step(self, core, values: dict[str, Any], t: float, h: float) -> None:
        """Advance ``core`` from t to t + h with the inputs in ``values``."""
        raise NotImplementedError

    def outputs(self, core) -> dict[str, Any]:
        """Output values by name."""
        raise NotImplementedError

    # -- values ------------------------------------------------------------------------

    def _check_references(self, vrs, kind: str, call: str) -> None:
        """Raise, naming the value reference or the variable, unless every vr is a
        variable of type ``kind`` (the native FMUs' messages)."""
        for vr in vrs:
            var = self.vars.get(vr)
            if var is None:
                raise QuadFmuError(f"{call}: no variable has value reference {vr}")
            if type(var).__name__ != kind:
                raise QuadFmuError(f"{call}: variable {var.name} (value reference {vr}) is "
                                   f"{type(var).__name__}, not {kind}")

    def _get_real(self, vrs):
        # The per-step path: one dict look-up a value; anything unusual (a value
        # reference that is not a Real) goes to the checked path.
        names, values = self._real_vrs, self._values
        try:
            return [values[names[vr]] for vr in vrs]
        except KeyError:
            self._check_references(vrs, "Real", "fmi2GetReal")
            return Fmi2Slave.get_real(self, vrs)

    def _set_real(self, vrs, values):
        inputs, store = self._input_vrs, self._values
        try:                            # the per-step path: Real inputs only
            store.update(zip(map(inputs.__getitem__, vrs), map(float, values)))
            return
        except KeyError:
            pass
        for vr, value in zip(vrs, values):
            name = inputs.get(vr)
            if name is None:            # parameters and errors: the checked path
                self._check_references([vr], "Real", "fmi2SetReal")
                Fmi2Slave.set_real(self, [vr], [value])
            else:
                store[name] = float(value)

    def _checked(kind: str, call: str, method):
        """pythonfmu's get/set of another type; where it fails, the message names the
        value reference or the variable that made it fail (nothing added to a call that
        works: the master reads the Integer outputs on every recorded row)."""
        def checked(self, vrs, *values):
            try:
                return method(self, vrs, *values)
            except Exception:
                self._check_references(vrs, kind, call)
                raise
        checked.__name__ = method.__name__
        return checked

    def _set(self, name: str, value) -> None:
        spec = self._specs[name]
        if spec.causality == "output":
            raise QuadFmuError(f"{name} is an output and cannot be set")
        if spec.causality == "parameter" and self._initialized:
            self.log(f"parameter {name} is fixed after initialization; "
                     f"the value {value!r} is ignored", Fmi2Status.warning)
            return
        self._values[name] = _CAST[spec.type](value)

    def _publish(self) -> None:
        self._values.update(self.outputs(self._core))

    def _numeric_parameters(self):
        return ((v, self._values[v.name]) for v in self.VARIABLES
                if v.causality == "parameter" and v.type != "Boolean")

    def _check_finite(self) -> None:
        for var, value in self._numeric_parameters():
            if not math.isfinite(value):
                raise ParameterError(f"{var.name} must be finite, got {value!r}")

    def _check_bounds(self) -> None:
        for var, value in self._numeric_parameters():
            if var.min is not None and value < var.min:
                raise ParameterError(f"{var.name} must be >= {var.min!r}, got {value!r}")
            if var.max is not None and value > var.max:
                raise ParameterError(f"{var.name} must be <= {var.max!r}, got {value!r}")

    # -- logging -----------------------------------------------------------------------

    def log(self, msg: str, status: Fmi2Status = Fmi2Status.ok, category: str | None = None,
            debug=None) -> None:
        # The host's logger takes the message as a printf format.
        super().log(msg.replace("%", "%%"), status, category)

    def _log_error(self, msg: str) -> None:
        self.log(msg, Fmi2Status.error)

    # -- FMI entry points --------------------------------------------------------------

    @_raises_to_runtime
    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        pass

    @_raises_to_runtime
    def enter_initialization_mode(self) -> None:
        pass

    @_raises_to_runtime
    def exit_initialization_mode(self) -> None:
        self._core = None
        self._check_finite()
        core = self.build(self._values)     # quad_fmu's rules, with its messages
        self._check_bounds()                # the declared min/max, for what it leaves
        self._core = core
        self._publish()
        self._initialized = True

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            if not self._initialized:
                self._log_error("doStep before a successful initialization: "
                                "call fmi2ExitInitializationMode first (and fix the "
                                "parameters it reported)")
                return False
            if not (math.isfinite(step_size) and step_size >= 0.0):
                self._log_error(f"communication step size must be finite and >= 0, "
                                f"got {step_size!r}")
                return False
            values = self._values
            # The sum is finite if every input is (it overflows only with inputs
            # near 1e308, which the loop then passes).
            if not math.isfinite(sum(map(values.__getitem__, self._real_inputs))):
                for name in self._real_inputs:
                    if not math.isfinite(values[name]):
                        self._log_error(f"input {name} must be finite, got {values[name]!r}; "
                                        f"step from t = {current_time!r} refused")
                        return False
            self.step(self._core, values, current_time, step_size)
            self._publish()
            return True
        except QuadFmuError as exc:
            self._log_error(f"{exc}; step from t = {current_time!r} refused")
            return False
        except Exception as exc:  # never let the host see an exception from a step
            self._log_error(f"step from t = {current_time!r} failed: "
                            f"{type(exc).__name__}: {exc}")
            return False

    @_raises_to_runtime
    def terminate(self) -> None:
        pass

    get_real = _raises_to_runtime(_get_real)
    get_integer = _raises_to_runtime(_checked("Integer", "fmi2GetInteger", Fmi2Slave.get_integer))
    get_boolean = _raises_to_runtime(_checked("Boolean", "fmi2GetBoolean", Fmi2Slave.get_boolean))
    get_string = _raises_to_runtime(_checked("String", "fmi2GetString", Fmi2Slave.get_string))
    set_real = _raises_to_runtime(_set_real)
    set_integer = _raises_to_runtime(_checked("Integer", "fmi2SetInteger", Fmi2Slave.set_integer))
    set_boolean = _raises_to_runtime(_checked("Boolean", "fmi2SetBoolean", Fmi2Slave.set_boolean))
    set_string = _raises_to_runtime(_checked("String", "fmi2SetString", Fmi2Slave.set_string))
    del _checked

    # -- FMU state ---------------------------------------------------------------------

    @_raises_to_runtime
    def _get_fmu_state(self) -> dict:
        core = copy.deepcopy(self._core.get_state()) if self._initialized else None
        return {"slave": type(self).__name__, "values": dict(self._values),
                "initialized": self._initialized, "core": core}

    @_raises_to_runtime
    def _set_fmu_state(self, state) -> None:
        if isinstance(state, _InvalidState):
            raise QuadFmuError(f"cannot restore the FMU state: {state.reason}")
        if not isinstance(state, dict) or state.get("slave") != type(self).__name__:
            raise QuadFmuError(f"not a state of {type(self).__name__}")
        # Built aside and committed whole: a state that does not restore changes nothing.
        values = {**self._values, **state["values"]}
        core = None
        if state["initialized"]:
            try:
                core = self.build(values)
            except QuadFmuError as exc:
                raise QuadFmuError(f"cannot restore the FMU state: {exc}; the instance "
                                   "is unchanged") from None
            core.set_state(copy.deepcopy(state["core"]))
        self._values.update(values)
        if core is not None:
            self._core = core
        self._initialized = state["initialized"]

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        try:
            payload = pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:
            return b""
        return _SERIAL_MAGIC + _checksum(payload) + payload

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        state = bytes(state)
        head = len(_SERIAL_MAGIC) + _CHECKSUM_SIZE
        if len(state) <= head or not state.startswith(_SERIAL_MAGIC):
            return _InvalidState(f"{len(state)} bytes are not a serialized state of this FMU")
        if _checksum(state[head:]) != state[len(_SERIAL_MAGIC):head]:
            return _InvalidState("the serialized state was changed after "
                                 "fmi2SerializeFMUstate wrote it (its checksum does not "
                                 "match); nothing restored")
        try:
            return pickle.loads(state[head:])
        except Exception as exc:
            return _InvalidState(f"unreadable serialized state ({type(exc).__name__})")

