"""Integration tier: the native FMUs (quad_fmu.fmi.native) as a host sees them.

Built once per session into a temporary folder (binaries for linux64, win64 and
darwin64 with zig cc): fmpy's validator, the same variables as the pythonfmu FMUs,
the closed loop through quad_fmu.fmi.master.CoSimulation against the in-process
library run, a C host with no Python (and under valgrind), bad inputs and parameters,
and the FMUs' sources rebuilt with AddressSanitizer and UBSan, flown and driven by random
sequences of FMI calls.
"""
import ctypes
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("ziglang")
pytest.importorskip("fmpy")

from fmpy.validation import validate_fmu  # noqa: E402

from quad_fmu.fmi.instance import FmuInstance  # noqa: E402
from quad_fmu.fmi.master import CoSimulation  # noqa: E402
from quad_fmu.fmi.native import MODEL_IDENTIFIERS, NATIVE_SOURCES, PLATFORMS, compiler  # noqa
from quad_fmu.fmi.slaves.variables import CONTROLLER_VARIABLES, PLANT_VARIABLES  # noqa: E402
from quad_fmu.names import STATE_NAMES  # noqa: E402
from quad_fmu.scenarios import FAULTS, SCENARIOS, scenario, with_fault, with_variant  # noqa

from bench.host import compile_host, host_arguments  # noqa: E402
from binaries import read_macho, read_pe  # noqa: E402
from call_sequences import run_programs  # noqa: E402

pytestmark = pytest.mark.integration

FLIGHTS = Path(__file__).resolve().parents[1] / "helpers" / "native" / "sanitized_flights.py"


def _variables(fmu):
    root = ET.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    out = []
    for sv in root.find("ModelVariables"):
        typed = sv[0]
        out.append((sv.get("name"), sv.get("valueReference"), sv.get("causality"),
                    sv.get("variability"), sv.get("initial"), typed.tag,
                    typed.get("unit"), typed.get("start"), typed.get("min"),
                    typed.get("max")))
    return root, out


@pytest.mark.parametrize("role", ["plant", "controller"])
def test_native_fmu_is_valid_and_complete(native_fmus, role):
    fmu = native_fmus[role]
    assert validate_fmu(str(fmu)) == []
    names = set(zipfile.ZipFile(fmu).namelist())
    model = fmu.stem
    for platform, (_, suffix) in PLATFORMS.items():
        assert f"binaries/{platform}/{model}{suffix}" in names
    root, _ = _variables(fmu)
    cosim = root.find("CoSimulation")
    assert cosim.get("needsExecutionTool") == "false"
    listed = [f.get("name") for f in cosim.find("SourceFiles")]
    assert listed and all(f"sources/{name}" in names for name in listed)
    assert "sources/config.h" in names
    doc = zipfile.ZipFile(fmu).read("documentation/index.html").decode()
    assert "needs no Python" in doc and "embedded Python" not in doc
    assert all(f"<code>{v.name}</code>" in doc
               for v in (PLANT_VARIABLES if role == "plant" else CONTROLLER_VARIABLES))


@pytest.mark.parametrize("role", ["plant", "controller"])
def test_native_fmu_has_the_variables_of_the_pythonfmu_fmu(native_fmus, built_fmus, role):
    _, native = _variables(native_fmus[role])
    _, python = _variables(built_fmus[role])
    assert native == python
    table = PLANT_VARIABLES if role == "plant" else CONTROLLER_VARIABLES
    assert [(v[0], int(v[1])) for v in native] == [(v.name, i) for i, v in enumerate(table)]


def _categories(fmu):
    root = ET.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    return [(c.get("name"), c.get("description")) for c in root.find("LogCategories")]


@pytest.mark.parametrize("role", ["plant", "controller"])
def test_native_fmu_declares_the_log_categories_of_the_pythonfmu_fmu(native_fmus, built_fmus,
                                                                      role):
    from quad_fmu.fmi.slaves.variables import LOG_CATEGORIES
    assert _categories(native_fmus[role]) == _categories(built_fmus[role]) \
        == list(LOG_CATEGORIES.items())


def _logged_kinds(path, logging_on, debug_logging=None):
    """The kinds of message the BL2 controller FMU logs ("debug": its held first step,
    status OK; "warning": none comes after instantiation, so none is expected; "error":
    a parameter set after initialization, and a NaN input),
    created with ``logging_on`` and then, if given, fmi2SetDebugLogging(*debug_logging).
    Also returns what fmi2SetDebugLogging raised, if it did."""
    from fmpy import calloc, extract, free, read_model_description
    from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFunctions,
                           fmi2CallbackFreeMemoryTYPE, fmi2CallbackLoggerTYPE)

    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    logged = []

    def logger(env, name, status, category, message):
        logged.append((status, category.decode(), message.decode()))

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(logger)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="c")
    fmu.instantiate(callbacks=callbacks, loggingOn=logging_on)
    refused = None
    try:
        if debug_logging is not None:
            try:
                fmu.setDebugLogging(*debug_logging)
            except Exception as exc:
                refused = (exc, [m for _, _, m in logged])
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setInteger([vr["linear_model"]], [2])
        fmu.exitInitializationMode()
        fmu.doStep(0.0, 0.01)                         # BL2 at hover: F singular, held
        with pytest.raises(Exception):
            fmu.setReal([vr["m"]], [1.0])              # fixed: fmi2Error
        fmu.setReal([vr["theta"]], [float("nan")])
        with pytest.raises(Exception):
            fmu.doStep(0.01, 0.01)
        fmu.terminate()
    finally:
        fmu.freeInstance()
    kinds = {1: "warning", 3: "error"}
    out = set()
    for status, category, message in logged:
        if status == 0:
            assert category == "logAll" and "the last control held (F singular" in message \
                and "held steps so far: 1" in message, message
            out.add("debug")
        elif status in kinds:
            assert category == ("logStatusWarning" if status == 1 else "logStatusError")
            out.add(kinds[status])
    return out, refused


@pytest.mark.parametrize("logging_on,debug_logging,expected", [
    (False, None, {"error"}),
    (True, None, {"debug", "error"}),
    (False, (True, []), {"debug", "error"}),
    (True, (False, []), {"error"}),
    (True, (True, ["logStatusError"]), {"error"}),
    (True, (True, ["logStatusWarning"]), {"error"}),                 # not debug
    (False, (True, ["logAll"]), {"debug", "error"}),
    (True, (False, ["logAll"]), {"error"}),
    (True, (False, ["logStatusWarning"]), {"debug", "error"}),        # logAll stays on
    (True, (False, ["logStatusWarning", "logAll"]), {"error"}),
])
def test_native_log_categories_filter_the_messages(native_fmus, logging_on, debug_logging,
                                                   expected):
    """fmi2SetDebugLogging: no categories switch every one on or off, a list with
    fmi2True keeps only those, with fmi2False switches those off; errors always come."""
    kinds, refused = _logged_kinds(native_fmus["controller"], logging_on, debug_logging)
    assert refused is None
    assert kinds == expected


def test_native_unknown_log_category_is_refused_and_changes_nothing(native_fmus):
    kinds, refused = _logged_kinds(native_fmus["controller"], True,
                                   (False, ["logAll", "logEverything"]))
    assert refused is not None and refused[0].status == 3          # fmi2Error
    assert any("log category 1 (logEverything) is not one of logStatusWarning, "
               "logStatusDiscard, logStatusError, logStatusFatal, logAll" in m
               for m in refused[1]), refused[1]
    assert kinds == {"debug", "error"}                             # logAll still on


NAMED = list(SCENARIOS)


def _state_error(res, ref) -> float:
    return max(float(np.max(np.abs(res[s] - ref[s]) / np.maximum(1.0, np.abs(ref[s]))))
               for s in STATE_NAMES)


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_native_cosimulation_equals_the_library(native_fmus, algorithm):
    worst = {}
    with CoSimulation(native_fmus["plant"], native_fmus["controller"]) as cs:
        for name in NAMED + ["sdc"]:
            sc = (scenario("vcca2015-fig3").with_overrides(model="SDC") if name == "sdc"
                  else scenario(name)).with_overrides(algorithm=algorithm)
            run = cs.run(sc)
            ref = sc.simulate()
            res = run.result
            assert len(res) == len(ref), name
            err = _state_error(res, ref)
            assert err <= 1e-9, (name, err)
            assert np.array_equal(res["status"], ref["status"]), name
            assert np.array_equal(res["held_steps"], ref["held_steps"]), name
            worst[name] = (err, run.real_time_factor)
    print(f"{algorithm}: " + ", ".join(f"{k} {e:.1e} (rtf {r:.0f})"
                                       for k, (e, r) in worst.items()))


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_native_cosimulation_equals_the_library_under_every_fault(native_fmus, algorithm):
    """Every fault of scenarios.FAULTS on hover, stop = 5 s (the faults act from 2-5 s
    on; 5 s keeps the group to seconds): every state within 1e-9, statuses equal."""
    worst = {}
    with CoSimulation(native_fmus["plant"], native_fmus["controller"]) as cs:
        for fault in FAULTS:
            sc = with_fault(scenario("hover"), fault).with_overrides(algorithm=algorithm,
                                                                     stop=5.0)
            res, ref = cs.run(sc).result, sc.simulate()
            assert len(res) == len(ref), fault
            err = _state_error(res, ref)
            assert err <= 1e-9, (fault, err)
            assert np.array_equal(res["status"], ref["status"]), fault
            assert np.array_equal(res["held_steps"], ref["held_steps"]), fault
            worst[fault] = err
    print(f"{algorithm}: " + ", ".join(f"{k} {e:.1e}" for k, e in worst.items()))


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_native_cosimulation_equals_the_library_tuned(native_fmus, algorithm):
    """The "tuned" variant (scenarios.VARIANTS: tuned weights, feedforward, observer,
    thrust floor, limiter, governor) of every named scenario, stop = 5 s (the first
    steps and the transients; the full 20 s only add time): every state within 1e-9
    and every status equal. Under rotor limits the governor puts commands on the
    envelope, where the last bit would decide OK against SATURATED; the tolerance of
    the status (rotor_map.ENVELOPE_TOLERANCE, QF_ENVELOPE_TOLERANCE) keeps the two
    equal."""
    worst = {}
    with CoSimulation(native_fmus["plant"], native_fmus["controller"]) as cs:
        for name in NAMED:
            sc = with_variant(scenario(name), "tuned").with_overrides(algorithm=algorithm,
                                                                      stop=5.0)
            res, ref = cs.run(sc).result, sc.simulate()
            assert len(res) == len(ref), name
            err = _state_error(res, ref)
            assert err <= 1e-9, (name, err)
            assert np.array_equal(res["status"], ref["status"]), name
            worst[name] = err
    print(f"{algorithm}: " + ", ".join(f"{k} {e:.1e}" for k, e in worst.items()))


@pytest.mark.parametrize("kind", ["native", "python"])
def test_a_held_measurement_through_the_fmus_is_the_library_run(native_fmus, built_fmus,
                                                                 kind):
    """vcca2015-fig3, tuned, with the measurement held from 3 s to 3.5 s (fault
    sensor-dropout): the controller FMU of either kind takes the repeated inputs as a
    held measurement and steps from its prediction, as the library does (every state
    within 1e-9, statuses equal); without that the run is lost (test_control_quality)."""
    fmus = native_fmus if kind == "native" else built_fmus
    sc = with_fault(with_variant(scenario("vcca2015-fig3"), "tuned"),
                    "sensor-dropout").with_overrides(stop=5.0)
    with CoSimulation(fmus["plant"], fmus["controller"]) as cs:
        res = cs.run(sc).result
    ref = sc.simulate()
    assert len(res) == len(ref)
    assert _state_error(res, ref) <= 1e-9
    assert np.array_equal(res["status"], ref["status"])


def test_native_controller_state_restored_mid_run_reproduces_it(native_fmus):
    """The controller FMU with the "tuned" variant, fed the measurements of an
    in-process run: a state saved (and serialized) at 2 s and restored gives the
    following 2 s of outputs bit for bit (differentiator history, observer estimate
    and prediction, governor reference, the step shaper's chains with the x step under
    way, Riccati warm start are all in the state)."""
    from quad_fmu.fmi.master import scenario_controller_parameters
    from quad_fmu.names import INPUT_NAMES, REFERENCE_NAMES, ROTOR_NAMES

    sc = with_variant(scenario("vcca2015-fig3"), "tuned").with_overrides(stop=4.0)
    ref = sc.simulate()
    outputs = list(INPUT_NAMES) + list(ROTOR_NAMES)
    h = sc.delta

    def run(fmu, k0, k1):
        out = []
        for k in range(k0, k1):
            fmu.set(**{n: float(ref[n][k]) for n in STATE_NAMES},
                    **{n: float(ref[n][k]) for n in REFERENCE_NAMES})
            fmu.step(k * h, h)
            out.append(fmu.get(outputs))
        return np.array(out)

    with FmuInstance(native_fmus["controller"], role="controller") as fmu:
        fmu.initialize(0.0, scenario_controller_parameters(sc))
        run(fmu, 0, 200)
        state = fmu.fmu.getFMUstate()
        blob = fmu.fmu.serializeFMUstate(state)
        first = run(fmu, 200, 400)
        fmu.fmu.setFMUstate(state)
        again = run(fmu, 200, 400)
        fmu.fmu.setFMUstate(fmu.fmu.deSerializeFMUstate(blob))
        third = run(fmu, 200, 400)
        fmu.fmu.freeFMUstate(state)
    assert np.array_equal(first, again)
    assert np.array_equal(first, third)
    assert np.ptp(first[:, 0]) > 0          # the run does something


def test_native_instances_in_one_process_are_independent(native_fmus):
    """Two plants (other torques, motor lag, rotor limits) and two controllers (BL1
    tuned, SDC with the paper's weights) of the same binaries, stepped in turn in one
    process: each gives the bits it gives when it is the only instance, and its
    library twin's values within 1e-9."""
    from quad_fmu.fmi.master import scenario_controller_parameters
    from quad_fmu.names import INPUT_NAMES, REFERENCE_NAMES
    from quad_fmu.params import VCCA2015
    from quad_fmu.plant import Actuator, Plant

    sc = scenario("vcca2015-fig3").with_overrides(stop=3.0)
    ref = sc.simulate()
    X = np.column_stack([ref[n] for n in STATE_NAMES])
    Y = np.column_stack([ref[n] for n in REFERENCE_NAMES])
    hover = VCCA2015.m * VCCA2015.g
    plants = [({"rotor_limits": True, "tau_motor": 0.02}, [hover * 1.1, 1e-3, 0.0, 0.0]),
              ({}, [hover, 0.0, -2e-3, 1e-4])]
    controllers = [scenario_controller_parameters(with_variant(sc, "tuned")),
                   {**scenario_controller_parameters(sc), "linear_model": 3}]
    library_controllers = [with_variant(sc, "tuned").make_controller(),
                           sc.with_overrides(model="SDC").make_controller()]
    n, h = 150, sc.delta

    def step_plant(fmu, u, k):
        fmu.set(**dict(zip(INPUT_NAMES, u)))
        fmu.step(k * h, h)
        return fmu.get(STATE_NAMES)

    def step_controller(fmu, k):
        fmu.set(**dict(zip(STATE_NAMES, X[k].tolist())),
                **dict(zip(REFERENCE_NAMES, Y[k].tolist())))
        fmu.step(k * h, h)
        return fmu.get(INPUT_NAMES)

    def alone():
        out = []
        for parameters, u in plants:
            with FmuInstance(native_fmus["plant"], role="plant") as fmu:
                fmu.initialize(0.0, parameters)
                out.append(np.array([step_plant(fmu, u, k) for k in range(n)]))
        for parameters in controllers:
            with FmuInstance(native_fmus["controller"], role="controller") as fmu:
                fmu.initialize(0.0, parameters)
                out.append(np.array([step_controller(fmu, k) for k in range(n)]))
        return out

    solo = alone()
    fmus = [FmuInstance(native_fmus["plant"], role="plant", instance_name=f"p{i}")
            for i in range(2)]
    fmus += [FmuInstance(native_fmus["controller"], role="controller", instance_name=f"c{i}")
             for i in range(2)]
    try:
        for fmu, parameters in zip(fmus, [p for p, _ in plants] + controllers):
            fmu.initialize(0.0, parameters)
        together = [[] for _ in fmus]
        for k in range(n):                   # one step of each, in turn
            for i, (_, u) in enumerate(plants):
                together[i].append(step_plant(fmus[i], u, k))
            for i in (2, 3):
                together[i].append(step_controller(fmus[i], k))
    finally:
        for fmu in fmus:
            fmu.close()
    for i, (a, b) in enumerate(zip(solo, together)):
        assert np.array_equal(a, np.array(b)), f"instance {i} changed by the others"
    # Each is its own model, not a copy of another instance's results.
    assert not np.array_equal(solo[0], solo[1]) and not np.array_equal(solo[2], solo[3])
    for (parameters, u), got in zip(plants, solo[:2]):
        plant = Plant(VCCA2015, Actuator(VCCA2015,
                                         rotor_limits=parameters.get("rotor_limits", False),
                                         tau_motor=parameters.get("tau_motor", 0.0)))
        want = []
        for k in range(n):
            plant.set_input(np.array(u), np.zeros(3))
            want.append(plant.advance(h).copy())
        np.testing.assert_allclose(got, np.array(want), rtol=0, atol=1e-9)
    for controller, got in zip(library_controllers, solo[2:]):
        want = np.array([controller.step(X[k], Y[k]).u for k in range(n)])
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


NULL_CALLS = r"""
import ctypes, json, os, sys
from fmpy import extract, read_model_description
path = sys.argv[1]
md = read_model_description(path)
lib = ctypes.CDLL(os.path.join(extract(path), "binaries", "linux64",
                               md.coSimulation.modelIdentifier + ".so"))
D, N, V = ctypes.c_double, ctypes.c_size_t, ctypes.c_void_p
statuses = {}
def call(name, *args):
    f = getattr(lib, name)
    f.restype = ctypes.c_int
    statuses.setdefault(name, []).append(f(*args))
for name, args in [("fmi2Terminate", (None,)), ("fmi2Reset", (None,)),
                   ("fmi2SetupExperiment", (None, 0, D(0), D(0), 0, D(0))),
                   ("fmi2EnterInitializationMode", (None,)),
                   ("fmi2ExitInitializationMode", (None,)),
                   ("fmi2DoStep", (None, D(0), D(0.01), 1)),
                   ("fmi2GetReal", (None, None, N(1), None)),
                   ("fmi2SetReal", (None, None, N(1), None)),
                   ("fmi2GetFMUstate", (None, None)), ("fmi2SetFMUstate", (None, None)),
                   ("fmi2FreeFMUstate", (None, None)),
                   ("fmi2SerializedFMUstateSize", (None, None, None)),
                   ("fmi2SetDebugLogging", (None, 1, N(0), None))]:
    call(name, *args)
lib.fmi2FreeInstance(None)
lib.fmi2Instantiate.restype = V
assert lib.fmi2Instantiate(None, 1, None, None, None, 0, 0) is None
c = V(lib.fmi2Instantiate(b"i", 1, md.guid.encode(), None, None, 0, 0))  # no callbacks
assert c.value
call("fmi2SetupExperiment", c, 0, D(0), D(0), 0, D(0))
call("fmi2EnterInitializationMode", c)
call("fmi2ExitInitializationMode", c)
vr = (ctypes.c_uint * 1)(0)
for args in ((None, N(3), None), (vr, N(1), None)):
    call("fmi2GetReal", c, *args)
    call("fmi2SetReal", c, *args)
    call("fmi2GetInteger", c, *args)
    call("fmi2GetBoolean", c, *args)
call("fmi2SetDebugLogging", c, 1, N(2), None)
call("fmi2GetFMUstate", c, None)
call("fmi2SerializeFMUstate", c, None, None, N(0))
call("fmi2DeSerializeFMUstate", c, None, N(10), None)
call("fmi2GetStatus", c, 0, None)
call("fmi2DoStep", c, D(0), D(0.01), 1)          # still usable
call("fmi2Terminate", c)
lib.fmi2FreeInstance(c)
print(json.dumps(statuses))
"""


@pytest.mark.parametrize("role", ["plant", "controller"])
def test_native_null_pointers_and_no_callbacks_never_crash(native_fmus, tmp_path, role):
    """A NULL instance, NULL arrays with a non-zero length, no callback functions:
    every call returns fmi2Error (the instance's own calls still work), nothing
    crashes. In a process of its own, so that a crash fails the test."""
    script = tmp_path / "null_calls.py"
    script.write_text(NULL_CALLS)
    proc = subprocess.run([sys.executable, str(script), str(native_fmus[role])],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    statuses = json.loads(proc.stdout.strip().splitlines()[-1])
    ok = {"fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode",
          "fmi2DoStep", "fmi2Terminate"}
    for name, got in statuses.items():
        if name in ok:
            assert got == [3, 0], (name, got)       # NULL instance, then the real one
        else:
            assert set(got) == {3}, (name, got)


@pytest.mark.parametrize("role,name", [("plant", "u1"), ("plant", "Fy_ext"),
                                       ("controller", "theta"), ("controller", "z_ref")])
def test_native_non_finite_input_refuses_the_step(native_fmus, role, name):
    with FmuInstance(native_fmus[role], role=role) as fmu:
        fmu.initialize(0.0, {})
        before = fmu.get(fmu.outputs[:4])
        fmu.set(**{name: float("nan")})
        mark = fmu.logged
        with pytest.raises(Exception):
            fmu.step(0.0, 0.01)
        assert f"input {name} must be finite" in fmu.messages_since(mark)
        assert np.array_equal(fmu.get(fmu.outputs[:4]), before)
        fmu.set(**{name: 0.0})
        fmu.step(0.0, 0.01)              # usable again


def test_native_fmu_state_round_trip(native_fmus):
    with FmuInstance(native_fmus["plant"], role="plant") as fmu:
        fmu.initialize(0.0, {"tau_motor": 0.02, "rotor_limits": True})
        fmu.set(u1=0.6)
        fmu.step(0.0, 0.01)
        state = fmu.fmu.getFMUstate()
        blob = fmu.fmu.serializeFMUstate(state)
        fmu.step(0.01, 0.01)
        a = fmu.get(STATE_NAMES)
        fmu.fmu.setFMUstate(fmu.fmu.deSerializeFMUstate(blob))
        fmu.step(0.01, 0.01)
        assert np.array_equal(fmu.get(STATE_NAMES), a)
        fmu.fmu.freeFMUstate(state)


@pytest.mark.parametrize("role,parameters,message", [
    ("controller", {"linear_model": 4}, "linear_model must be one of"),
    ("controller", {"q3": 0.0}, "q3 must be positive"),
    ("controller", {"literal": True, "linear_model": 3}, "literal applies to model BL1 only"),
    ("controller", {"m": float("nan")}, "m must be finite"),
    ("plant", {"w_max": 10.0}, "w_max must exceed the hover rotor speed"),
    ("plant", {"rotor_fraction2": 1.5}, "rotor_fraction2 must be in (0, 1]"),
    ("plant", {"tau_motor": -1.0}, "tau_motor must be finite and >= 0"),
    ("plant", {"max_step": 0.0}, "max_step must be positive"),
    ("plant", {"Ix": -1.0}, "Ix must be positive"),
])
def test_native_invalid_parameter_fails_initialization(native_fmus, role, parameters,
                                                       message):
    fmu = FmuInstance(native_fmus[role], role=role)
    try:
        mark = fmu.logged
        with pytest.raises(Exception):
            fmu.initialize(0.0, parameters)
        assert message in fmu.messages_since(mark)
        fmu.initialize(0.0, {})          # reset, then the defaults initialize again
        fmu.step(0.0, 0.01)
    finally:
        fmu.close()


def _host(native_fmus, tmp_path, platform="linux64"):
    """The command running the C host (bench/host.c), compiled for ``platform``, on the
    native FMUs' binaries of that platform."""
    try:
        exe = compile_host(tmp_path, platform)
    except RuntimeError as exc:
        pytest.fail(str(exc))
    return [str(exe), *host_arguments(native_fmus, tmp_path, platform)]


def _wine():
    for name in ("wine64", "wine"):
        if shutil.which(name):
            return shutil.which(name)
    return "/usr/lib/wine/wine64" if Path("/usr/lib/wine/wine64").is_file() else None


#: FMI 2.0 functions for model exchange only; a co-simulation FMU need not export them.
ME_ONLY = {"fmi2EnterEventMode", "fmi2NewDiscreteStates", "fmi2EnterContinuousTimeMode",
           "fmi2CompletedIntegratorStep", "fmi2SetTime", "fmi2SetContinuousStates",
           "fmi2GetDerivatives", "fmi2GetEventIndicators", "fmi2GetContinuousStates",
           "fmi2GetNominalsOfContinuousStates"}


def _cosimulation_functions(fmu) -> set[str]:
    """The functions the standard's header (the FMU's sources/fmi2Functions.h) declares
    for export, but those of model exchange only."""
    header = zipfile.ZipFile(fmu).read("sources/fmi2Functions.h").decode()
    declared = set(re.findall(r"FMI2_Export\s+fmi2\w+TYPE\s+(fmi2\w+)\s*;", header))
    assert len(declared) == 44, sorted(declared)        # FMI 2.0.x declares 44
    return declared - ME_ONLY


@pytest.mark.parametrize("role", ["plant", "controller"])
def test_darwin64_and_win64_binaries_export_fmi2_and_need_only_the_system(native_fmus, role,
                                                                          tmp_path):
    """The binaries no test here can load, read from the files (tests/helpers/binaries.py):
    x86_64 Mach-O dylib and PE32+ DLL; each exports every FMI 2.0 co-simulation
    function and no other fmi2 symbol; the dylib needs only libSystem, the DLL only
    KERNEL32 and the Universal C runtime (api-ms-win-crt-*), both part of the OS; the
    dylib declares macOS 10.13 as its minimum.
    The linux64 binary, which the C host runs, gives the same functions to dlsym."""
    fmu = native_fmus[role]
    wanted = _cosimulation_functions(fmu)
    with zipfile.ZipFile(fmu) as zf:
        mac = read_macho(zf.read(f"binaries/darwin64/{fmu.stem}.dylib"))
        win = read_pe(zf.read(f"binaries/win64/{fmu.stem}.dll"))
        linux = zf.extract(f"binaries/linux64/{fmu.stem}.so", tmp_path)
    assert (mac.format, mac.machine, mac.kind) == ("Mach-O", "x86_64", "dylib")
    assert {n for n in mac.exports if n.startswith("fmi2")} == wanted
    assert mac.needs == ["/usr/lib/libSystem.B.dylib"]
    # Loads on macOS 10.13 and newer: every Intel Mac of the last decade (a bare
    # x86_64-macos target gives zig's default, the newest macOS: 15.0 with zig 0.17).
    assert mac.min_os == (10, 13)
    assert (win.format, win.machine, win.kind) == ("PE", "x86_64", "dll")
    assert {n for n in win.exports if n.startswith("fmi2")} == wanted
    assert all(n.lower() == "kernel32.dll" or n.lower().startswith("api-ms-win-crt-")
               for n in win.needs), win.needs
    lib = ctypes.CDLL(linux)
    assert all(hasattr(lib, name) for name in wanted)


def _zip_folder(folder: Path, fmu: Path) -> Path:
    """``folder`` (an extracted FMU) zipped into ``fmu``."""
    with zipfile.ZipFile(fmu, "w") as zf:
        for f in sorted(folder.rglob("*")):
            if f.is_file():
                zf.write(f, f.relative_to(folder).as_posix())
    return fmu


def _zig_wrapper(path: Path, tool: str) -> str:
    """An executable that runs ``python -m ziglang <tool>``: the compiler CMake is given."""
    path.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m ziglang {tool} "$@"\n')
    path.chmod(0o755)
    return str(path)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="builds the linux64 binary")
def test_sources_alone_build_with_fmpy_and_fly_the_shipped_trajectory(native_fmus, tmp_path,
                                                                      monkeypatch):
    """What a host does on a platform without a shipped binary: the FMU's sources/ folder,
    listed in the model description, compiled by FMPy's own CMake project
    (fmpy.build.build_platform_binary) with the binaries removed first. The FMUs
    rebuilt so fly the shipped ones' trajectories (the paper's steps, and the tuned
    variant on circle) to 1e-9 with the same statuses."""
    build = pytest.importorskip("fmpy.build")
    monkeypatch.setenv("CC", _zig_wrapper(tmp_path / "cc", "cc"))
    monkeypatch.setenv("CXX", _zig_wrapper(tmp_path / "cxx", "c++"))
    monkeypatch.setenv("PATH", f"{Path(sys.executable).parent}{os.pathsep}"
                       f"{os.environ.get('PATH', '')}")     # FMPy's cmake
    rebuilt = {}
    for role, fmu in native_fmus.items():
        unzipdir = tmp_path / role
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(unzipdir)
        shutil.rmtree(unzipdir / "binaries")
        (tmp_path / f"cmake-{role}").mkdir()
        build.build_platform_binary(unzipdir, tmp_path / f"cmake-{role}")
        assert (unzipdir / "binaries" / "linux64" / f"{fmu.stem}.so").is_file()
        rebuilt[role] = _zip_folder(unzipdir, tmp_path / fmu.name)
    with CoSimulation(rebuilt["plant"], rebuilt["controller"]) as ours, \
            CoSimulation(native_fmus["plant"], native_fmus["controller"]) as shipped:
        for sc in (scenario("vcca2015-fig3"),
                   with_variant(scenario("circle"), "tuned").with_overrides(stop=5.0)):
            res, ref = ours.run(sc).result, shipped.run(sc).result
            assert len(res) == len(ref), sc.name
            err = _state_error(res, ref)
            assert err <= 1e-9, (sc.name, err)
            assert np.array_equal(res["status"], ref["status"]), sc.name
            print(f"{sc.name}: {err:.1e}")


def test_c_host_runs_the_closed_loop_without_python(native_fmus, tmp_path):
    # the value references the host uses are those of the table
    names = [v.name for v in CONTROLLER_VARIABLES]
    assert (names.index("x"), names.index("x_ref"), names.index("u1"),
            names.index("status"), names.index("linear_model")) == (0, 12, 16, 24, 26)
    assert [v.name for v in PLANT_VARIABLES].index("x") == 7
    cmd = _host(native_fmus, tmp_path)
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    print(proc.stdout)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "all checks passed" in proc.stdout


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")
def test_c_host_is_clean_under_valgrind(native_fmus, tmp_path):
    cmd = _host(native_fmus, tmp_path)
    proc = subprocess.run(["valgrind", "--error-exitcode=3", "--leak-check=full",
                           "--errors-for-leak-kinds=definite", *cmd],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "ERROR SUMMARY: 0 errors" in proc.stderr
    assert "definitely lost: 0 bytes" in proc.stderr or "no leaks are possible" in proc.stderr


@pytest.mark.skipif(os.environ.get("QUAD_FMU_WINE") != "1" or _wine() is None,
                    reason="a local check: set QUAD_FMU_WINE=1 with Wine installed")
def test_c_host_runs_the_win64_binaries_under_wine(native_fmus, tmp_path):
    # The same host and checks, compiled for win64, on the FMUs' win64 DLLs.
    cmd = _host(native_fmus, tmp_path, "win64")
    proc = subprocess.run([_wine(), *cmd], capture_output=True, text=True, timeout=600,
                          env={**os.environ, "WINEDEBUG": "-all"})
    print(proc.stdout)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-4000:]
    assert "all checks passed" in proc.stdout


#: AddressSanitizer and UndefinedBehaviorSanitizer (with the float-to-integer overflow
#: check, which -fsanitize=undefined leaves out), every report fatal.
SANITIZE = ["-fsanitize=address,undefined,float-cast-overflow", "-fno-sanitize-recover=all",
            "-fno-omit-frame-pointer", "-g", "-O1"]
SANITIZER_OPTIONS = {"ASAN_OPTIONS": "detect_leaks=0:halt_on_error=1",
                     "UBSAN_OPTIONS": "halt_on_error=1:print_stacktrace=1"}


def _sanitizing_compiler(tmp_path: Path) -> str:
    """gcc with the sanitizer runtimes, checked to catch a float-to-int overflow (skips
    the test where there is none: the runtimes ship with gcc, not with zig)."""
    cc = shutil.which("gcc")
    if cc is None:
        pytest.skip("gcc is not installed")
    probe = tmp_path / "probe.c"
    probe.write_text("int main(int argc, char **argv) {\n"
                     "    (void)argv; volatile double d = 1e300 * argc; return (int)d;\n}\n")
    built = subprocess.run([cc, *SANITIZE, str(probe), "-o", str(tmp_path / "probe")],
                           capture_output=True, text=True)
    if built.returncode != 0:
        pytest.skip(f"gcc has no sanitizer runtimes: {built.stderr.strip()[:200]}")
    caught = subprocess.run([str(tmp_path / "probe")], capture_output=True, text=True,
                            env={**os.environ, **SANITIZER_OPTIONS})
    assert caught.returncode != 0 and "runtime error" in caught.stderr, caught.stderr
    return cc


def _sanitized_fmus(cc: str, native_fmus, tmp_path: Path) -> dict:
    """The native FMUs with their linux64 binary rebuilt, under the sanitizers, from the
    sources their model description lists."""
    out = {}
    for role, fmu in native_fmus.items():
        unzipdir = tmp_path / role
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(unzipdir)
        md = ET.fromstring((unzipdir / "modelDescription.xml").read_bytes())
        sources = [str(unzipdir / "sources" / f.get("name")) for f in md.iter("File")]
        binary = unzipdir / "binaries" / "linux64" / f"{fmu.stem}.so"
        built = subprocess.run([cc, "-std=c99", "-shared", "-fPIC", "-ffp-contract=off",
                                *SANITIZE, f"-I{unzipdir / 'sources'}", "-o", str(binary),
                                *sources, "-lm"], capture_output=True, text=True)
        assert built.returncode == 0, built.stderr
        out[role] = _zip_folder(unzipdir, tmp_path / fmu.name)
    return out


@pytest.fixture(scope="module")
def sanitized(native_fmus, tmp_path_factory):
    """(cc, fmus, env): the sanitizing compiler, the native FMUs rebuilt with it, and the
    environment of a Python process that loads them (the runtimes preloaded)."""
    if not sys.platform.startswith("linux"):
        pytest.skip("builds the linux64 binary")
    tmp = tmp_path_factory.mktemp("sanitized")
    cc = _sanitizing_compiler(tmp)
    fmus = _sanitized_fmus(cc, native_fmus, tmp / "fmus")
    runtimes = [subprocess.run([cc, f"-print-file-name={name}"], capture_output=True,
                               text=True).stdout.strip()
                for name in ("libasan.so", "libstdc++.so.6")]
    env = {**os.environ, **SANITIZER_OPTIONS, "LD_PRELOAD": " ".join(runtimes),
           "OPENBLAS_NUM_THREADS": "1"}
    return cc, fmus, env


def test_native_fmus_fly_clean_under_address_and_undefined_behaviour_sanitizers(sanitized,
                                                                                 tmp_path):
    """The FMUs' C, built with AddressSanitizer and UBSan, any report fatal: the flights
    of tests/helpers/native/sanitized_flights.py (every scenario, paper and tuned, every fault,
    the settings that once overflowed) through FMPy with the runtimes preloaded, and
    the C host's closed loop and bad inputs, the host built with the same checks.
    valgrind (above) sees invalid memory use; these also see an out-of-bounds access
    inside a stack array and undefined arithmetic, such as a float cast to int that
    does not fit."""
    cc, fmus, env = sanitized
    proc = subprocess.run([sys.executable, str(FLIGHTS), str(fmus["plant"]),
                           str(fmus["controller"])], capture_output=True, text=True,
                          timeout=600, env=env)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-6000:]
    spec = importlib.util.spec_from_file_location("sanitized_flights", FLIGHTS)
    flights = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(flights)
    assert proc.stdout.strip().splitlines()[-1] == f"flights: {len(list(flights.flights()))}"

    try:
        host = compile_host(tmp_path, cc=[cc], flags=SANITIZE)
    except RuntimeError as exc:
        pytest.fail(str(exc))
    proc = subprocess.run([str(host), *host_arguments(fmus, tmp_path / "host-run")],
                          capture_output=True, text=True, timeout=600,
                          env={**os.environ, **SANITIZER_OPTIONS})
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-6000:]
    assert "all checks passed" in proc.stdout


#: Programs of random FMI calls and the seed of the first (each program has its own).
CALL_PROGRAMS, CALL_SEED = 2000, 2015


def test_any_sequence_of_fmi_calls_is_answered_under_the_sanitizers(sanitized):
    """tests/helpers/call_sequences.py: random programs of FMI calls in any order on two
    instances of each sanitized native FMU in one process (set-up, initialization,
    terminate and reset anywhere, steps of any size, gets and sets of any value
    reference, states got, set, freed, serialized and deserialized from good, damaged
    and foreign bytes, and handed to the other FMU, instances freed and made again):
    every call answers with a status, no sanitizer report, no hang, and the rules of
    that script hold call by call (an uninitialized instance does not step, the other
    FMU's state and changed bytes are refused)."""
    _, fmus, env = sanitized
    calls = run_programs(fmus["plant"], fmus["controller"], CALL_SEED, CALL_PROGRAMS,
                         "native", env)
    # Not vacuous: steps taken and refused, states restored from memory and from bytes,
    # and refusals of the other FMU's states and of changed bytes among the calls.
    for name in ("fmi2DoStep", "fmi2SetFMUstate", "fmi2DeSerializeFMUstate",
                 "fmi2FreeFMUstate", "fmi2SerializeFMUstate", "fmi2ExitInitializationMode"):
        assert calls.get(f"{name} 0", 0) >= 20, (name, calls)
        assert calls.get(f"{name} 3", 0) >= 5, (name, calls)


def test_bench_replays_fly_the_recorded_run(native_fmus):
    # The bench splits a native period into the controller's and the plant's setReal +
    # doStep, each timed on a replay of the same run. The plant's replay must be that
    # run: row k's command held over [t_k, t_k+1) gives the next recorded state.
    from bench.speed import controller_fmu_step, plant_fmu_step

    plant = plant_fmu_step(native_fmus["plant"], "vcca2015-fig3", steps=400, repeats=1)
    assert plant["steps"] == 400
    assert plant["states"] <= 1e-12
    assert plant["us"]["median"] > 0.0
    ctrl = controller_fmu_step(native_fmus["controller"], "vcca2015-fig3", steps=50, repeats=1)
    assert ctrl["steps"] == 50 and ctrl["us"]["median"] > 0.0
    # The tuned step is timed on a replay of the native FMUs' own tuned loop, which the
    # replayed controller flies again: its commands are the loop's, to the bit.
    sc = with_variant(scenario("vcca2015-fig3"), "tuned").with_overrides(stop=1.0)
    with CoSimulation(native_fmus["plant"], native_fmus["controller"]) as cs:
        loop = cs.run(sc).result
    tuned = controller_fmu_step(native_fmus["controller"], "vcca2015-fig3", repeats=1,
                                variant="tuned", loop=loop)
    assert tuned["steps"] == 100 and tuned["controls"] == 0.0


@pytest.mark.parametrize("kind", ["native", "python"])
@pytest.mark.parametrize("parameters,users", [
    ({"observer_gain": 0.1}, "observer_gain"),
    ({"feedforward": True}, "feedforward"),
    ({"integral_gain": 0.5, "observer_gain": 0.1}, "observer_gain, integral_gain"),
    ({"step_rate_x": 6.0, "step_rate_psi": 3.0}, "step_rate_x, step_rate_psi"),
])
def test_a_step_size_other_than_delta_is_refused_where_an_addition_assumes_it(
        native_fmus, built_fmus, kind, parameters, users):
    path = (native_fmus if kind == "native" else built_fmus)["controller"]
    x = [0.1, 0.0, -0.2, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    with FmuInstance(path, role="controller") as fmu, \
            FmuInstance(path, role="controller", instance_name="untouched") as twin:
        for unit in (fmu, twin):
            unit.initialize(0.0, parameters)
            unit.set_reals(STATE_NAMES, x)
            unit.set(z_ref=1.0)
            unit.step(0.0, 0.01)
        before = fmu.get(["u1", "u2", "u3", "u4"])
        for h in (0.001, 0.02, 0.01 * (1 + 1e-5)):
            mark = fmu.logged
            with pytest.raises(Exception):
                fmu.step(0.01, h)
            message = fmu.messages_since(mark)
            assert "differs from delta = 0.01 s" in message and f"that {users} assume" \
                in message, message
            assert np.array_equal(fmu.get(["u1", "u2", "u3", "u4"]), before)
        for unit in (fmu, twin):          # a step of delta (to rounding) goes on
            unit.step(0.01, 0.01 * (1 + 1e-9))
            unit.step(0.02, 0.01)
        # The refused calls changed nothing: the same control as an instance without them.
        assert np.array_equal(fmu.get(["u1", "u2", "u3", "u4"]),
                              twin.get(["u1", "u2", "u3", "u4"]))


@pytest.mark.parametrize("kind", ["native", "python"])
@pytest.mark.parametrize("parameters,h", [
    ({}, 0.001), ({}, 0.0137),                                   # the paper's: any h
    ({"observer_gain": 0.1, "delta": 0.001}, 0.001),            # delta set to the step
    ({"feedforward": True, "reference_derivatives": True}, 0.02),   # no differences
    ({"governor": True, "thrust_floor": 0.2}, 0.005),           # not period dependent
    ({"step_rate_x": 6.0, "rotor_limits": True}, 0.005),        # the shaper rests
])
def test_steps_that_suit_the_additions_are_taken(native_fmus, built_fmus, kind, parameters,
                                                  h):
    path = (native_fmus if kind == "native" else built_fmus)["controller"]
    with FmuInstance(path, role="controller") as fmu:
        fmu.initialize(0.0, parameters)
        fmu.set(z_ref=1.0)
        for k in range(3):
            fmu.step(k * h, h)
        assert fmu.get(["u1"])[0] > 0.0 and not fmu.errors()


_LAYOUT_PROBE = r"""
#include "fmi2Functions.c"
#include <stdio.h>
#ifdef STATE_SIZE
_Static_assert(sizeof(qf_state) == STATE_SIZE, "the FMU state has another size here");
_Static_assert(sizeof(qf_serial_header) == HEADER_SIZE, "the header has another size here");
_Static_assert(offsetof(qf_state, core) == CORE_OFFSET, "the core is elsewhere here");
#endif
int main(void)
{
    printf("%u %u %u\n", (unsigned)sizeof(qf_state), (unsigned)sizeof(qf_serial_header),
           (unsigned)offsetof(qf_state, core));
    return 0;
}
"""


@pytest.mark.parametrize("role", ["plant", "controller"])
def test_a_serialized_state_has_one_layout_on_every_platform(role, tmp_path):
    """fmi2SerializeFMUstate writes the state struct as it is in memory: a state
    serialized by one platform's binary deserializes in another's only if the struct
    has the same size and layout there. A probe compiled with the FMU's own sources
    prints the sizes on linux64 and asserts them (at compile time) for win64 (where a
    C ``long`` is 4 bytes, not 8), darwin64 and aarch64 Linux."""
    from quad_fmu.fmi.native import CFLAGS, config_header

    (tmp_path / "config.h").write_text(config_header(role))
    probe = tmp_path / "probe.c"
    probe.write_text(_LAYOUT_PROBE)
    include = [f"-I{d}" for d in (tmp_path, NATIVE_SOURCES, NATIVE_SOURCES / "fmi2")]
    exe = tmp_path / "probe"
    build = subprocess.run([*compiler(), *CFLAGS, *include, str(probe),
                            str(NATIVE_SOURCES / "model.c"), str(NATIVE_SOURCES / "linalg.c"),
                            "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    state, header, core = subprocess.run([str(exe)], capture_output=True, text=True,
                                         check=True).stdout.split()
    sizes = [f"-DSTATE_SIZE={state}", f"-DHEADER_SIZE={header}", f"-DCORE_OFFSET={core}"]
    for target in [PLATFORMS["win64"][0], PLATFORMS["darwin64"][0], "aarch64-linux-gnu"]:
        check = subprocess.run([*compiler(), *CFLAGS, "-target", target, "-c", *include,
                                *sizes, str(probe), "-o", str(tmp_path / f"{target}.o")],
                               capture_output=True, text=True)
        assert check.returncode == 0, f"{target}:\n{check.stderr}"


_TWO_SOURCE_FMUS = r"""
/* Both FMUs' sources linked into this one program, each with its FMI2_FUNCTION_PREFIX:
 * the paper's Fig. 3 loop (Jacobi, 2000 steps of 0.01 s), the final state printed. */
#include <stdio.h>
#include <stdlib.h>
#include "fmi2Functions.h"

#define DECLARE(P) \
    fmi2Component P##fmi2Instantiate(fmi2String, fmi2Type, fmi2String, fmi2String, \
                                     const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean); \
    fmi2Status P##fmi2SetupExperiment(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, \
                                      fmi2Boolean, fmi2Real); \
    fmi2Status P##fmi2EnterInitializationMode(fmi2Component); \
    fmi2Status P##fmi2ExitInitializationMode(fmi2Component); \
    fmi2Status P##fmi2GetReal(fmi2Component, const fmi2ValueReference[], size_t, fmi2Real[]); \
    fmi2Status P##fmi2SetReal(fmi2Component, const fmi2ValueReference[], size_t, \
                              const fmi2Real[]); \
    fmi2Status P##fmi2DoStep(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean); \
    void P##fmi2FreeInstance(fmi2Component);
DECLARE(QuadrotorPlant_)
DECLARE(RHCController_)

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c,
                   fmi2String m, ...)
{ (void)e; (void)c; fprintf(stderr, "[%s %d] %s\n", n, (int)s, m); }

int main(int argc, char **argv)
{
    const fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component p, c;
    (void)argc;
    p = QuadrotorPlant_fmi2Instantiate("plant", fmi2CoSimulation, argv[1], NULL, &cb, 0, 0);
    c = RHCController_fmi2Instantiate("controller", fmi2CoSimulation, argv[2], NULL, &cb, 0, 0);
    if (!p || !c) return 2;
    QuadrotorPlant_fmi2SetupExperiment(p, 0, 0.0, 0.0, 0, 0.0);
    RHCController_fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0);
    QuadrotorPlant_fmi2EnterInitializationMode(p);
    RHCController_fmi2EnterInitializationMode(c);
    if (QuadrotorPlant_fmi2ExitInitializationMode(p) || RHCController_fmi2ExitInitializationMode(c))
        return 3;
    fmi2ValueReference p_u[4] = {0, 1, 2, 3}, p_x[12], c_x[16], c_u[4] = {16, 17, 18, 19};
    for (int i = 0; i < 12; ++i) p_x[i] = 7 + i;
    for (int i = 0; i < 16; ++i) c_x[i] = i;
    double x[16], u[4];
    for (int k = 0; k < 2000; ++k) {
        double t = k * 0.01;
        QuadrotorPlant_fmi2GetReal(p, p_x, 12, x);
        RHCController_fmi2GetReal(c, c_u, 4, u);
        x[12] = t >= 1.0; x[13] = t >= 2.0; x[14] = t >= 3.0; x[15] = t >= 4.0 ? 0.8 : 0.0;
        if (QuadrotorPlant_fmi2SetReal(p, p_u, 4, u) || RHCController_fmi2SetReal(c, c_x, 16, x)
            || RHCController_fmi2DoStep(c, t, 0.01, 1) || QuadrotorPlant_fmi2DoStep(p, t, 0.01, 1))
            return 4;
    }
    QuadrotorPlant_fmi2GetReal(p, p_x, 12, x);
    for (int i = 0; i < 12; ++i) printf("%.17g\n", x[i]);
    QuadrotorPlant_fmi2FreeInstance(p);
    RHCController_fmi2FreeInstance(c);
    return 0;
}
"""


def test_both_source_fmus_link_into_one_program_with_their_prefixes(native_fmus, tmp_path):
    """A tool importing source FMUs may compile several into one program, each with
    FMI2_FUNCTION_PREFIX set to its model identifier (FMI 2.0, section 2.1.1). Both
    FMUs' sources/ folders, compiled so (each with its own config.h) and linked with a
    host that calls QuadrotorPlant_fmi2DoStep and RHCController_fmi2DoStep, make one
    program without a clash of names, and it flies the paper's Fig. 3 loop to the
    final state of the shipped binaries flown by the master (same compiler flags:
    the same to the bit). The sources compile with ``-std=c99 -pedantic -Wall -Wextra``
    without a warning, with clang and with gcc."""
    from quad_fmu.fmi.native import CFLAGS

    objects, guids = [], []
    for role in ("plant", "controller"):
        folder = tmp_path / role
        with zipfile.ZipFile(native_fmus[role]) as zf:
            zf.extractall(folder)
            guids.append(ET.fromstring(zf.read("modelDescription.xml")).get("guid"))
        for source in ("linalg.c", "model.c", "fmi2Functions.c"):
            obj = tmp_path / f"{role}_{source}.o"
            flags = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O2",
                     "-ffp-contract=off", "-fno-math-errno", "-c", "-fno-common",
                     f"-DFMI2_FUNCTION_PREFIX={MODEL_IDENTIFIERS[role]}_",
                     f"-I{folder / 'sources'}", str(folder / "sources" / source)]
            # clang (zig's) makes the objects linked; gcc, where installed, must take the
            # sources without a warning too.
            for cc, out in [(compiler(), obj)] + ([(["gcc"], tmp_path / "gcc.o")]
                                                  if shutil.which("gcc") else []):
                proc = subprocess.run([*cc, *flags, "-o", str(out)], capture_output=True,
                                      text=True)
                assert proc.returncode == 0, f"{cc[-1]} {source}:\n{proc.stderr}"
            objects.append(str(obj))
    main = tmp_path / "main.c"
    main.write_text(_TWO_SOURCE_FMUS)
    exe = tmp_path / "both"
    link = subprocess.run([*compiler(), *CFLAGS, f"-I{NATIVE_SOURCES / 'fmi2'}", str(main),
                           *objects, "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert link.returncode == 0, link.stderr
    run = subprocess.run([str(exe), *guids], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    final = np.array([float(v) for v in run.stdout.split()])
    with CoSimulation(native_fmus["plant"], native_fmus["controller"]) as cs:
        res = cs.run("vcca2015-fig3", algorithm="jacobi", record_every=100, progress=False)
    want = np.array([res.result[n][-1] for n in STATE_NAMES])
    assert np.array_equal(final, want), np.abs(final - want).max()
