"""Random sequences of FMI 2.0 calls, in any order, on the two FMUs of one kind loaded in
one process (tests/fmi/test_native_fmus.py runs this on native binaries built with
AddressSanitizer and UBSan, their runtime preloaded: a report aborts the process with a
non-zero status; tests/fmi/test_fmi_boundary.py on the pythonfmu FMUs).

    python call_sequences.py PLANT.fmu CONTROLLER.fmu SEED PROGRAMS [native|pythonfmu]

Each program drives two instances of each FMU through calls drawn at random from the
whole co-simulation interface: set-up, initialization, terminate, reset, steps of any
size, gets and sets of any value reference (other types, outputs, references that do
not exist, special values), FMU states (got, set, overwritten, freed, serialized,
deserialized from good, damaged, cut and foreign bytes, and handed to the other FMU),
debug logging with known and unknown categories, the status calls, and instances freed
and instantiated again with other resource URIs. A host may make any of these calls in
any order; the FMU must answer each with a status, never crash or hang, and keep to
these rules, checked call by call:

- every status is one of fmi2OK .. fmi2Fatal, and a refusal (fmi2Error) logs a message;
- fmi2DoStep refuses (fmi2Error) on an instance that is not initialized (after
  fmi2Instantiate, fmi2Reset or a refused fmi2ExitInitializationMode in initialization
  mode; fmi2SetFMUstate brings the initialization of the state it sets) and for a step
  size that is not finite or is negative;
- a state of the other FMU is refused (fmi2Error) by fmi2SetFMUstate, fmi2FreeFMUstate,
  fmi2SerializeFMUstate and by fmi2GetFMUstate asked to overwrite it;
- bytes changed after fmi2SerializeFMUstate wrote them, or cut short, are refused;
- after any program every instance is freed (fmi2Terminate asked first, refused where
  the instance is not in the state StepComplete), and every state is freed.

The pythonfmu FMUs (``pythonfmu``) get the calls a host may make of pythonfmu 0.7.0's
runtime, and these rules: no crash, no hang, every status an fmi2Status; no step of an
instance that is not initialized, nor of a step size that is not finite or is negative;
no state made from changed, cut or foreign bytes that fmi2SetFMUstate takes (the runtime
deserializes any bytes; the FMUs refuse them when they are set). Left out, as
docs/using-the-fmus.md says: resource URIs other than ``file:///`` and a NULL category
(the runtime crashes or aborts on them), another FMU's state (the runtime takes any
pointer for one of its own Python objects), the rule that a refusal logs a message (the runtime passes none unless
logging is on), that fmi2FreeFMUstate sets the pointer to NULL and that
fmi2SerializeFMUstate refuses a buffer smaller than fmi2SerializedFMUstateSize (it fills
the buffer with the start of the state, which deserialization then refuses).

A call that takes longer than CALL_TIMEOUT seconds ends the process (faulthandler) as
hung. Prints one JSON line: the calls made by function and status, and the violations.
"""
from __future__ import annotations

import ctypes
import faulthandler
import json
import math
import os
import random
import shutil
import sys
import zipfile
from collections import Counter
from pathlib import Path
from tempfile import mkdtemp

from fmpy import read_model_description

CALL_TIMEOUT = 60.0
CALLS_PER_PROGRAM = 40
OK, WARNING, DISCARD, ERROR, FATAL = range(5)

SPECIAL_REALS = (math.nan, math.inf, -math.inf, 1e300, -1e300, sys.float_info.max, 0.0,
                 -0.0, -1.0, 5e-324, 1.0, 0.01, 1e-9, 2.0, 100.0)
SPECIAL_INTEGERS = (0, 1, 2, 3, -1, 4, 10000, 2 ** 31 - 1, -2 ** 31)
STEP_SIZES = (0.01, 0.01, 0.01, 0.005, 0.02, 0.0, -0.0, -0.01, math.nan, math.inf,
              -math.inf, 1e300, 5e-324, 1.0)
CATEGORIES = (b"logStatusWarning", b"logStatusDiscard", b"logStatusError", b"logStatusFatal",
              b"logAll", b"logEvents", b"", None)

LOGGER = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int,
                          ctypes.c_char_p, ctypes.c_char_p)


class Callbacks(ctypes.Structure):
    _fields_ = [("logger", LOGGER), ("allocateMemory", ctypes.c_void_p),
                ("freeMemory", ctypes.c_void_p), ("stepFinished", ctypes.c_void_p),
                ("componentEnvironment", ctypes.c_void_p)]


class Fmu:
    """One FMU, extracted into ``folder``: its library, variables, live instances and
    live states."""

    def __init__(self, path: Path, role: str, messages: list, folder: Path,
                 native: bool = True) -> None:
        self.role, self.native = role, native
        with zipfile.ZipFile(path) as zf:
            zf.extractall(folder)
        md = read_model_description(str(path))
        self.guid = md.guid.encode()
        self.uris = [(folder / "resources").as_uri().encode()]
        if native:
            self.uris += [b"file:" + str(folder / "resources").encode(),
                          b"http://example.org/", b"file:///does/not/exist", b"", None]
        self.lib = ctypes.CDLL(str(folder / "binaries" / "linux64"
                                   / f"{md.coSimulation.modelIdentifier}.so"))
        self.types = {v.valueReference: v.type for v in md.modelVariables}
        self.vrs = {t: [vr for vr, k in self.types.items() if k == t]
                    for t in ("Real", "Integer", "Boolean")}
        self.n_variables = len(self.types)
        self.messages = messages
        self.logger = LOGGER(lambda env, name, status, category, text:
                             messages.append((status, text)))
        self.callbacks = Callbacks(self.logger, None, None, None, None)
        self.instances: list[dict] = []
        self.states: list[dict] = []       # {"ptr", "initialized", "damaged"}
        self.blobs: list[tuple[bytes, bool]] = []   # serialized bytes, initialized
        V, D, N, I = ctypes.c_void_p, ctypes.c_double, ctypes.c_size_t, ctypes.c_int
        sig = {
            "fmi2Instantiate": (V, [ctypes.c_char_p, I, ctypes.c_char_p, ctypes.c_char_p,
                                    ctypes.POINTER(Callbacks), I, I]),
            "fmi2FreeInstance": (None, [V]),
            "fmi2SetupExperiment": (I, [V, I, D, D, I, D]),
            "fmi2EnterInitializationMode": (I, [V]), "fmi2ExitInitializationMode": (I, [V]),
            "fmi2Terminate": (I, [V]), "fmi2Reset": (I, [V]),
            "fmi2DoStep": (I, [V, D, D, I]), "fmi2CancelStep": (I, [V]),
            "fmi2SetDebugLogging": (I, [V, I, N, ctypes.POINTER(ctypes.c_char_p)]),
            "fmi2GetFMUstate": (I, [V, ctypes.POINTER(V)]), "fmi2SetFMUstate": (I, [V, V]),
            "fmi2FreeFMUstate": (I, [V, ctypes.POINTER(V)]),
            "fmi2SerializedFMUstateSize": (I, [V, V, ctypes.POINTER(N)]),
            "fmi2SerializeFMUstate": (I, [V, V, ctypes.c_char_p, N]),
            "fmi2DeSerializeFMUstate": (I, [V, ctypes.c_char_p, N, ctypes.POINTER(V)]),
            "fmi2GetStatus": (I, [V, I, ctypes.POINTER(I)]),
            "fmi2GetRealStatus": (I, [V, I, ctypes.POINTER(D)]),
            "fmi2GetDirectionalDerivative": (I, [V, V, N, V, N, V, V]),
            "fmi2SetRealInputDerivatives": (I, [V, V, N, V, V]),
            "fmi2GetString": (I, [V, V, N, V]), "fmi2SetString": (I, [V, V, N, V]),
        }
        for kind, ctype in (("Real", D), ("Integer", I), ("Boolean", I)):
            sig[f"fmi2Get{kind}"] = (I, [V, ctypes.POINTER(ctypes.c_uint), N,
                                         ctypes.POINTER(ctype)])
            sig[f"fmi2Set{kind}"] = (I, [V, ctypes.POINTER(ctypes.c_uint), N,
                                         ctypes.POINTER(ctype)])
        for name, (restype, argtypes) in sig.items():
            f = getattr(self.lib, name)
            f.restype, f.argtypes = restype, argtypes

    def instantiate(self, rng: random.Random):
        c = self.lib.fmi2Instantiate(f"{self.role}{rng.randrange(100)}".encode(), 1,
                                     self.guid, rng.choice(self.uris),
                                     ctypes.byref(self.callbacks), 0, rng.random() < 0.5)
        if c:
            self.instances.append({"c": c, "initialized": False})
        return c


class Program:
    """Random calls on the instances of both FMUs; violations of the rules collected."""

    def __init__(self, fmus: list[Fmu], rng: random.Random, messages: list) -> None:
        self.fmus, self.rng, self.messages = fmus, rng, messages
        self.calls: Counter = Counter()
        self.violations: list[str] = []

    def call(self, fmu: Fmu, name: str, *args) -> int:
        mark = len(self.messages)
        status = getattr(fmu.lib, name)(*args)
        self.calls[f"{name} {status}"] += 1
        if status not in (OK, WARNING, DISCARD, ERROR, FATAL):
            self.violate(fmu, name, f"returned {status}, not an fmi2Status")
        elif status >= ERROR and fmu.native and \
                not any(s >= ERROR for s, _ in self.messages[mark:]):
            self.violate(fmu, name, f"returned {status} and logged no error")
        return status

    def violate(self, fmu: Fmu, name: str, what: str) -> None:
        self.violations.append(f"{fmu.role} {name}: {what}")

    # -- arguments --------------------------------------------------------------------------

    def value_references(self, fmu: Fmu, kind: str) -> list[int]:
        rng = self.rng
        out = []
        for _ in range(rng.choice((0, 1, 1, 2, 4, 16))):
            r = rng.random()
            if r < 0.8 and fmu.vrs[kind]:
                out.append(rng.choice(fmu.vrs[kind]))
            elif r < 0.9:
                out.append(rng.randrange(fmu.n_variables))       # any type
            else:
                out.append(rng.choice((fmu.n_variables, 10 ** 6, 2 ** 32 - 1)))
        return out

    def value(self, kind: str):
        rng = self.rng
        if kind == "Real":
            return rng.choice(SPECIAL_REALS) if rng.random() < 0.5 else rng.uniform(-2, 2)
        if kind == "Integer":
            return rng.choice(SPECIAL_INTEGERS)
        return rng.choice((0, 1, 1, 2, -1))

    def pick_state(self, fmu: Fmu, other: Fmu, p_own: float):
        """(own, state): one of this FMU's states with probability p_own, else one of the
        other FMU's (native FMUs only: pythonfmu's runtime takes any pointer for its own
        object); state is None where the pool is empty."""
        own = bool(fmu.states) and (self.rng.random() < p_own or not fmu.native)
        pool = fmu.states if own else other.states if fmu.native else []
        return own, (self.rng.choice(pool) if pool else None)

    # -- one random call --------------------------------------------------------------------

    def step(self) -> None:
        rng = self.rng
        fmu = rng.choice(self.fmus)
        if not fmu.instances or rng.random() < 0.03:
            fmu.instantiate(rng)
            return
        inst = rng.choice(fmu.instances)
        c = inst["c"]
        other = self.fmus[1 - self.fmus.index(fmu)]
        r = rng.random()
        V, D, N = ctypes.c_void_p, ctypes.c_double, ctypes.c_size_t
        if r < 0.04:
            start = rng.choice((0.0, -1.0, math.nan, 1e300))
            status = self.call(fmu, "fmi2SetupExperiment", c, rng.choice((0, 1)), D(1e-6),
                               D(start), rng.choice((0, 1)),
                               D(rng.choice((20.0, -1.0, math.nan))))
            if status <= WARNING:
                inst["start"] = start
        elif r < 0.09:
            self.call(fmu, "fmi2EnterInitializationMode", c)
        elif r < 0.17:
            status = self.call(fmu, "fmi2ExitInitializationMode", c)
            if status <= WARNING:
                inst["initialized"] = True
                inst["time"] = inst.get("start", 0.0)
            elif not fmu.native:
                # pythonfmu: a failed initialization leaves the instance uninitialized;
                # native: a refused call leaves it in its state (FMI 2.0 state machine:
                # not in InitializationMode, or its parameters refused there)
                inst["initialized"] = False
        elif r < 0.19:
            self.call(fmu, "fmi2Terminate", c)
        elif r < 0.23:
            status = self.call(fmu, "fmi2Reset", c)
            if status <= WARNING:
                inst["initialized"] = False
                inst["start"] = 0.0
        elif r < 0.40:
            h = rng.choice(STEP_SIZES)
            # Mostly the FMU's own time (a step the clock allows), else any time.
            t = inst.get("time", 0.0) if rng.random() < 0.7 else \
                rng.choice((0.0, 1.0, -5.0, math.nan))
            status = self.call(fmu, "fmi2DoStep", c, D(t), D(h), rng.choice((0, 1)))
            if status <= WARNING:
                inst["time"] = t + h
            if status <= WARNING and not inst["initialized"]:
                self.violate(fmu, "fmi2DoStep", "stepped an instance that is not initialized")
            if status <= WARNING and not (math.isfinite(h) and h >= 0.0):
                self.violate(fmu, "fmi2DoStep", f"took the step size {h!r}")
        elif r < 0.58:
            kind = rng.choice(("Real", "Real", "Integer", "Boolean"))
            vrs = self.value_references(fmu, kind)
            ctype = ctypes.c_double if kind == "Real" else ctypes.c_int
            vr = (ctypes.c_uint * max(1, len(vrs)))(*vrs)
            if rng.random() < 0.5:
                values = (ctype * max(1, len(vrs)))(*[self.value(kind) for _ in vrs])
                self.call(fmu, f"fmi2Set{kind}", c, vr, N(len(vrs)), values)
            else:
                values = (ctype * max(1, len(vrs)))()
                self.call(fmu, f"fmi2Get{kind}", c, vr, N(len(vrs)), values)
        elif r < 0.64:
            state = V()
            foreign = None
            if fmu.states and rng.random() < 0.4:
                state = V(rng.choice(fmu.states)["ptr"])
            elif other.states and fmu.native and rng.random() < 0.2:
                foreign = rng.choice(other.states)
                state = V(foreign["ptr"])
            before = state.value
            status = self.call(fmu, "fmi2GetFMUstate", c, ctypes.byref(state))
            if foreign is not None:
                if status <= WARNING:
                    self.violate(fmu, "fmi2GetFMUstate", "overwrote the other FMU's state")
            elif status <= WARNING:
                got = {"ptr": state.value, "initialized": inst["initialized"],
                       "damaged": False, "time": inst.get("time", 0.0)}
                if before is None:
                    fmu.states.append(got)
                else:                       # the same state, possibly moved
                    next(s for s in fmu.states if s["ptr"] == before).update(got)
        elif r < 0.70:
            own, state = self.pick_state(fmu, other, 0.8)
            if state is None:
                return
            status = self.call(fmu, "fmi2SetFMUstate", c, V(state["ptr"]))
            if not own and status <= WARNING:
                self.violate(fmu, "fmi2SetFMUstate", "set the other FMU's state")
            if own and state["damaged"] and status <= WARNING:
                self.violate(fmu, "fmi2SetFMUstate", "set a state deserialized from "
                             f"{state['damaged']} bytes")
            if own and status <= WARNING:
                inst["initialized"] = state["initialized"]
                inst["time"] = state.get("time", 0.0)
        elif r < 0.74:
            own, state = self.pick_state(fmu, other, 0.8)
            if state is None:
                self.call(fmu, "fmi2FreeFMUstate", c, ctypes.byref(V()))
                return
            pool = fmu.states if own else other.states
            ptr = V(state["ptr"])
            status = self.call(fmu, "fmi2FreeFMUstate", c, ctypes.byref(ptr))
            if own and status <= WARNING:
                pool.remove(state)
                if ptr.value is not None and fmu.native:
                    self.violate(fmu, "fmi2FreeFMUstate", "left the freed state's pointer set")
            if not own and status <= WARNING:
                pool.remove(state)          # freed with the wrong allocator: noted below
                self.violate(fmu, "fmi2FreeFMUstate", "freed the other FMU's state")
        elif r < 0.82:
            self.serialize(fmu, other, c)
        elif r < 0.88:
            self.deserialize(fmu, other, c)
        elif r < 0.92:
            n = rng.choice((0, 1, 2, 3))
            names = [rng.choice(CATEGORIES if fmu.native else CATEGORIES[:-1])
                     for _ in range(n)]
            array = (ctypes.c_char_p * max(1, n))(*names)
            self.call(fmu, "fmi2SetDebugLogging", c, rng.choice((0, 1)), N(n), array)
        elif r < 0.96:
            which = rng.randrange(6)
            if which == 0:
                self.call(fmu, "fmi2GetStatus", c, 0, ctypes.byref(ctypes.c_int()))
            elif which == 1:
                self.call(fmu, "fmi2GetRealStatus", c, 2, ctypes.byref(ctypes.c_double()))
            elif which == 2:
                self.call(fmu, "fmi2CancelStep", c)
            elif which == 3:
                buf = (ctypes.c_double * 4)()
                vr = (ctypes.c_uint * 4)(0, 1, 2, 3)
                self.call(fmu, "fmi2GetDirectionalDerivative", c, vr, N(1), vr, N(1), buf, buf)
            elif which == 4:
                vr, order = (ctypes.c_uint * 1)(0), (ctypes.c_int * 1)(1)
                self.call(fmu, "fmi2SetRealInputDerivatives", c, vr, N(1), order,
                          (ctypes.c_double * 1)(1.0))
            else:
                vr, out = (ctypes.c_uint * 1)(0), (ctypes.c_char_p * 1)()
                self.call(fmu, rng.choice(("fmi2GetString", "fmi2SetString")), c, vr,
                          N(rng.choice((0, 1))), out)
        else:
            self.free_instance(fmu, inst)

    def serialize(self, fmu: Fmu, other: Fmu, c) -> None:
        rng = self.rng
        own, state = self.pick_state(fmu, other, 0.85)
        if state is None:
            return
        size = ctypes.c_size_t()
        status = self.call(fmu, "fmi2SerializedFMUstateSize", c, ctypes.c_void_p(state["ptr"]),
                           ctypes.byref(size))
        if status > WARNING:
            return
        n = size.value - (rng.random() < 0.1)            # sometimes a byte too few
        buf = ctypes.create_string_buffer(max(1, n))
        status = self.call(fmu, "fmi2SerializeFMUstate", c, ctypes.c_void_p(state["ptr"]),
                           buf, ctypes.c_size_t(n))
        if not own and status <= WARNING:
            self.violate(fmu, "fmi2SerializeFMUstate", "serialized the other FMU's state")
        if n < size.value and status <= WARNING and fmu.native:
            self.violate(fmu, "fmi2SerializeFMUstate", f"wrote into {n} of {size.value} bytes")
        if own and n == size.value and status <= WARNING and not state["damaged"]:
            fmu.blobs.append((buf.raw[:n], state["initialized"]))
            del fmu.blobs[:-8]

    def deserialize(self, fmu: Fmu, other: Fmu, c) -> None:
        rng = self.rng
        pool = fmu.blobs if fmu.blobs and rng.random() < 0.8 else other.blobs
        if not pool:
            return
        data, initialized = rng.choice(pool)
        damage = rng.choice(("none", "none", "flip", "cut", "foreign"))
        if pool is other.blobs:
            damage = "foreign"
        elif damage == "flip":
            k = rng.randrange(len(data))
            data = data[:k] + bytes([data[k] ^ (1 << rng.randrange(8))]) + data[k + 1:]
        elif damage == "cut":
            data = data[:rng.randrange(len(data))]
        elif damage == "foreign":
            damage = "none"                     # own bytes after all
        into = fmu.states and rng.random() < 0.3
        target = rng.choice(fmu.states) if into else None
        state = ctypes.c_void_p(target["ptr"] if into else None)
        status = self.call(fmu, "fmi2DeSerializeFMUstate", c, data, ctypes.c_size_t(len(data)),
                           ctypes.byref(state))
        if damage != "none" and status <= WARNING and fmu.native:
            self.violate(fmu, "fmi2DeSerializeFMUstate", f"restored {damage} bytes")
        if damage == "none" and status > WARNING:
            self.violate(fmu, "fmi2DeSerializeFMUstate", "refused bytes it wrote itself")
        if status <= WARNING:
            got = {"ptr": state.value, "initialized": initialized,
                   "damaged": damage if damage != "none" else False}
            if into:
                target.update(got)
            else:
                fmu.states.append(got)

    def initialize(self, fmu: Fmu, inst: dict) -> None:
        """The usual start: set-up, initialization mode in and out, the default parameters."""
        D = ctypes.c_double
        self.call(fmu, "fmi2SetupExperiment", inst["c"], 0, D(0.0), D(0.0), 0, D(0.0))
        self.call(fmu, "fmi2EnterInitializationMode", inst["c"])
        status = self.call(fmu, "fmi2ExitInitializationMode", inst["c"])
        if status > WARNING:
            self.violate(fmu, "fmi2ExitInitializationMode", "refused the default parameters")
        inst["initialized"] = status <= WARNING

    def free_instance(self, fmu: Fmu, inst: dict) -> None:
        # fmi2Terminate is allowed only in the state StepComplete (FMI 2.0 4.2.4): the
        # random calls may have left the instance in any state, so its status is
        # only checked to be one (in call); fmi2FreeInstance is allowed in all.
        self.call(fmu, "fmi2Terminate", inst["c"])
        fmu.lib.fmi2FreeInstance(inst["c"])
        fmu.instances.remove(inst)

    def finish(self) -> None:
        """Free every state (through a live instance, or one made for it) and instance."""
        for fmu in self.fmus:
            holder = fmu.instances[0]["c"] if fmu.instances else fmu.instantiate(self.rng)
            for state in list(fmu.states):
                ptr = ctypes.c_void_p(state["ptr"])
                if self.call(fmu, "fmi2FreeFMUstate", holder, ctypes.byref(ptr)) > WARNING:
                    self.violate(fmu, "fmi2FreeFMUstate", "refused to free its own state")
                fmu.states.remove(state)
            for inst in list(fmu.instances):
                self.free_instance(fmu, inst)


def run_programs(plant, controller, seed: int, programs: int, kind: str = "native",
                 env: dict | None = None, timeout: float = 900.0) -> dict:
    """This script in a process of its own (so that a crash is a failure, not the end of
    the caller): the calls made, ``{"<function> <status>": count}``.

    Raises AssertionError, with the process's last output, if it crashed, hung or found
    a violation of the rules."""
    import subprocess
    try:
        proc = subprocess.run([sys.executable, __file__, str(plant), str(controller),
                               str(seed), str(programs), kind], capture_output=True,
                              text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(f"no end after {timeout:g} s:\n"
                             f"{(exc.stderr or b'')[-4000:]}") from None
    lines = proc.stdout.strip().splitlines()
    if not lines or not lines[-1].startswith("{"):
        raise AssertionError(f"the host ended with {proc.returncode} before the end:\n"
                             f"{proc.stderr[-6000:]}")
    out = json.loads(lines[-1])
    assert not out["violations"], "\n".join(out["violations"][:20])
    assert proc.returncode == 0, proc.stderr[-4000:]
    return out["calls"]


def main(plant: str, controller: str, seed: int, programs: int, kind: str = "native") -> int:
    faulthandler.enable()
    messages: list = []
    native = {"native": True, "pythonfmu": False}[kind]
    folder = Path(mkdtemp(prefix="call-sequences-"))
    fmus = [Fmu(Path(plant), "plant", messages, folder / "plant", native),
            Fmu(Path(controller), "controller", messages, folder / "controller", native)]
    calls: Counter = Counter()
    violations: list[str] = []
    for k in range(programs):
        rng = random.Random(seed * 100003 + k)
        program = Program(fmus, rng, messages)
        for fmu in fmus:                  # most programs start from initialized instances
            for _ in range(2):
                c = fmu.instantiate(rng)
                if c and rng.random() < 0.7:
                    program.initialize(fmu, fmu.instances[-1])
        for _ in range(CALLS_PER_PROGRAM):
            faulthandler.dump_traceback_later(CALL_TIMEOUT, exit=True)
            program.step()
        program.finish()
        faulthandler.cancel_dump_traceback_later()
        calls.update(program.calls)
        violations += [f"program {k} (seed {seed}): {v}" for v in program.violations]
        del messages[:]
    print(json.dumps({"calls": dict(sorted(calls.items())), "violations": violations}))
    shutil.rmtree(folder, ignore_errors=True)     # the libraries stay loaded
    return 1 if violations else 0


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    sys.exit(main(sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]),
                  *sys.argv[5:6]))
