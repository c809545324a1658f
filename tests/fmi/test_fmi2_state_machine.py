"""The native FMUs keep the FMI 2.0 co-simulation state machine and their own clock.

Each case is a fresh instance driven by plain FMI calls (ctypes on the linux64
binary, FMPy's callback structure), with the status the FMI 2.0 standard names for
the call (section 4.2.4, the table of the functions allowed in each state of the
co-simulation state machine; 2.0.x, fmi2DoStep: currentCommunicationPoint is the
FMU's current time; fmi2SetupExperiment: the first step starts at startTime and no
step may pass a defined stopTime; fmi2SetReal: a fixed parameter cannot be set after
initialization). Status codes: 0 OK, 1 Warning, 2 Discard, 3 Error, 4 Fatal.
"""
import ctypes
import zipfile
import xml.etree.ElementTree as ET

import pytest

from quad_fmu.fmi.native import MODEL_IDENTIFIERS

OK, ERROR = 0, 3
D, N, V = ctypes.c_double, ctypes.c_size_t, ctypes.c_void_p


class Raw:
    """One instance of a native FMU, called through its linux64 binary."""

    def __init__(self, lib, guid, role):
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
        self.lib, self.messages = lib, []

        def logger(env, name, status, category, message):
            self.messages.append((status, message.decode()))
        self.cb = fmi2CallbackFunctions()
        self._keep = (fmi2CallbackLoggerTYPE(logger),
                      fmi2CallbackAllocateMemoryTYPE(ctypes.CDLL(None).calloc),
                      fmi2CallbackFreeMemoryTYPE(ctypes.CDLL(None).free))
        self.cb.logger, self.cb.allocateMemory, self.cb.freeMemory = self._keep
        lib.fmi2Instantiate.restype = V
        self.c = V(lib.fmi2Instantiate(role.encode(), 1, guid.encode(), None,
                                       ctypes.byref(self.cb), 0, 0))
        assert self.c.value

    def __call__(self, name, *args) -> int:
        f = getattr(self.lib, "fmi2" + name)
        f.restype = ctypes.c_int
        return f(self.c, *args)

    def setup(self, start=0.0, stop=None):
        return self("SetupExperiment", 0, D(0.0), D(start), int(stop is not None),
                    D(0.0 if stop is None else stop))

    def initialize(self, start=0.0, stop=None):
        assert (self.setup(start, stop), self("EnterInitializationMode"),
                self("ExitInitializationMode")) == (OK, OK, OK), self.messages

    def step(self, t, h=0.01):
        return self("DoStep", D(t), D(h), 1)

    def real(self, vr):
        out = (ctypes.c_double * 1)()
        assert self("GetReal", (ctypes.c_uint * 1)(vr), N(1), out) == OK
        return out[0]

    def set_real(self, vr, value):
        return self("SetReal", (ctypes.c_uint * 1)(vr), N(1), (ctypes.c_double * 1)(value))

    def last_error(self):
        return [m for s, m in self.messages if s == ERROR][-1]

    def free(self):
        self.lib.fmi2FreeInstance(self.c)


@pytest.fixture(scope="module", params=["plant", "controller"])
def fmu(request, native_fmus, tmp_path_factory):
    """(make a fresh instance, value references by name) for each native FMU."""
    role = request.param
    folder = tmp_path_factory.mktemp(role)
    with zipfile.ZipFile(native_fmus[role]) as zf:
        zf.extractall(folder)
    root = ET.parse(folder / "modelDescription.xml").getroot()
    vrs = {v.get("name"): int(v.get("valueReference")) for v in root.iter("ScalarVariable")}
    lib = ctypes.CDLL(str(folder / "binaries" / "linux64" / f"{MODEL_IDENTIFIERS[role]}.so"))
    made = []

    def make():
        made.append(Raw(lib, root.get("guid"), role))
        return made[-1]
    yield make, vrs
    for inst in made:
        inst.free()


def test_calls_out_of_their_state_are_errors(fmu):
    make, vrs = fmu
    a = make()
    assert a("ExitInitializationMode") == ERROR                    # no Enter before
    assert "not allowed in the state Instantiated" in a.last_error()
    assert a("Terminate") == ERROR                                 # Instantiated
    out = (ctypes.c_double * 1)()
    assert a("GetReal", (ctypes.c_uint * 1)(vrs["x"]), N(1), out) == ERROR
    a.initialize()
    assert a.setup() == ERROR                                      # after initialization
    assert a("EnterInitializationMode") == ERROR
    assert "not allowed in the state StepComplete" in a.last_error()
    assert a.step(0.0) == OK
    assert a("Terminate") == OK
    assert a.step(0.01) == ERROR                                   # Terminated
    assert "fmi2DoStep is not allowed in the state Terminated" in a.last_error()
    assert a("Terminate") == ERROR
    an_input = "x_ref" if "x_ref" in vrs else "u1"
    assert a.set_real(vrs[an_input], 0.0) == ERROR                 # no input to set
    a.real(vrs["x"])                                               # readable when terminated
    assert a("Reset") == OK and a.setup() == OK                    # Instantiated again
    assert a("EnterInitializationMode") == OK and a("ExitInitializationMode") == OK
    assert a.step(0.0) == OK


def test_the_fmu_keeps_its_own_clock(fmu):
    make, vrs = fmu
    a = make()
    a.initialize()
    assert a.step(0.0) == OK
    assert a.step(0.05) == ERROR                                   # a gap of 0.04 s
    assert "currentCommunicationPoint 0.05" in a.last_error()
    assert "FMU's time 0.01" in a.last_error()
    assert a.step(0.0) == ERROR                                    # back, no SetFMUstate
    assert a.step(0.01) == OK and a.step(0.02) == OK
    # The master's t0 + k h and the FMU's sum of its steps differ by rounding only.
    k = 1000
    for i in range(3, k):
        assert a.step(i * 0.01) == OK, (i, a.last_error())
    # SetFMUstate takes the FMU back to the time of the state it sets.
    state = V()
    assert a("GetFMUstate", ctypes.byref(state)) == OK
    assert a.step(k * 0.01) == OK
    assert a("SetFMUstate", state) == OK
    assert a.step((k + 1) * 0.01) == ERROR and a.step(k * 0.01) == OK
    assert a("FreeFMUstate", ctypes.byref(state)) == OK
    # Within a millionth of the step the time is the FMU's (a master's step sizes may be
    # off by rounding); 5 millionths is a gap.
    t = (k + 1) * 0.01
    assert a.step(t + 5e-9) == OK
    assert a.step(t + 0.01 + 5e-9 + 5e-8) == ERROR
    assert a.step(t + 0.01 + 5e-9) == OK


def test_the_first_step_starts_at_start_time_and_none_passes_stop_time(fmu):
    make, _ = fmu
    a = make()
    a.initialize(start=5.0)
    assert a.step(0.0) == ERROR and a.step(5.0) == OK
    b = make()
    b.initialize(stop=0.05)
    assert [b.step(k * 0.01) for k in range(5)] == [OK] * 5        # ends at 0.05 exactly
    assert b.step(0.05) == ERROR
    assert "past the stopTime 0.05" in b.last_error()
    big = make()                                   # the clock stays finite
    big.initialize(start=1.7e308)
    assert big.step(1.7e308, 1e308) == ERROR and "not finite" in big.last_error()
    c = make()
    assert c.setup(start=1.0, stop=0.5) == ERROR                   # stop before start
    assert c.setup(start=float("nan")) == ERROR
    assert c.setup(start=1.0, stop=2.0) == OK


def test_a_fixed_parameter_is_settable_until_initialization_ends(fmu):
    make, vrs = fmu
    a = make()
    name = "m"
    assert a.set_real(vrs[name], 0.5) == OK                         # Instantiated
    assert a.setup() == OK and a("EnterInitializationMode") == OK
    assert a.set_real(vrs[name], 0.06) == OK                        # InitializationMode
    assert a("ExitInitializationMode") == OK
    assert a.real(vrs[name]) == 0.06
    assert a.set_real(vrs[name], 1.0) == ERROR                      # StepComplete: fixed
    assert "parameter m is fixed after initialization" in a.last_error()
    assert a.real(vrs[name]) == 0.06


def test_a_refused_initialization_can_be_fixed_in_initialization_mode(fmu):
    make, vrs = fmu
    a = make()
    assert a.setup() == OK and a("EnterInitializationMode") == OK
    assert a.set_real(vrs["m"], -1.0) == OK
    assert a("ExitInitializationMode") == ERROR and "m" in a.last_error()
    assert a.step(0.0) == ERROR
    assert a.set_real(vrs["m"], 0.05) == OK
    assert a("ExitInitializationMode") == OK and a.step(0.0) == OK
