"""Integration tier: bad input at the FMI boundary, and what the master makes of it.

Each FMU, pythonfmu and native, is driven through ``fmpy.fmi2.FMU2Slave`` in a
subprocess of its own
(this file run as a script, :func:`main`), so that a crash or a hang fails the
test instead of taking pytest down:

- a sweep: every input and every parameter on its own, set to each of the
  special values (NaN, +-inf, +-1e300, the largest double, 0, -1, the
  smallest denormal, ...), then initialization, steps and reads; for the
  controller again with every addition on and a reference to move to, for the
  plant again with rotor limits, a motor lag and a weak rotor under a climb
  command; and every special step size on an instance with the default
  parameters;
- hypothesis: random values in random sets of inputs and parameters, random
  step sizes (zero, negative, huge, NaN, +-inf among them) over a few steps,
  and sometimes a reset and a fresh initialization at the end.
- and, straight through ctypes rather than FMPy, random programs of FMI calls
  in any order on the pythonfmu FMUs (tests/helpers/call_sequences.py, with the rules
  it states; test_native_fmus.py runs it on the native FMUs under the
  sanitizers).

Every call must either succeed or raise ``FMICallException`` with status
discard, error or fatal, having logged in that call a message that names, as a
whole word, the culprit: the variable that call set, or one of those set on the
instance before it (or the step size, for a step size outside (0, 1] s); an
instance must still terminate and free after any of it. A native FMU refuses
with fmi2Error only (pythonfmu's runtime turns a refused step into fmi2Discard).
A call that runs
longer than :data:`CALL_TIMEOUT` counts as hung: a watchdog prints the call
and the stacks and ends the process.
"""
from __future__ import annotations

import csv
import json
import math
import os
import re
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

pytestmark = pytest.mark.integration

FMI_OK, FMI_WARNING, FMI_DISCARD, FMI_ERROR, FMI_FATAL = range(5)
STATUS_NAMES = {FMI_DISCARD: "discard", FMI_ERROR: "error", FMI_FATAL: "fatal"}

#: A single FMI call taking longer than this [s] counts as hung (a normal one takes
#: milliseconds); the watchdog then ends the subprocess.
CALL_TIMEOUT = 60.0
#: The whole subprocess, as a backstop [s].
PROCESS_TIMEOUT = 600.0
#: Random examples per FMU.
MAX_EXAMPLES = 60

SPECIAL_REALS = (math.nan, math.inf, -math.inf, 1e300, -1e300, sys.float_info.max,
                 -sys.float_info.max, 0.0, -0.0, -1.0, 5e-324, 1.0)
SPECIAL_INTEGERS = (0, -1, 4, 2 ** 31 - 1, -2 ** 31)
SPECIAL_STEPS = (0.0, -0.0, -0.01, -1e300, 1e300, math.nan, math.inf, -math.inf, 5e-324,
                 0.01)


# --- the driver (runs in the subprocess) ------------------------------------------------------

class BoundaryViolation(AssertionError):
    """A call broke the rule: no status, or an error without a message naming a variable."""


class Watchdog:
    """Ends the process, printing the call and every stack, if a call hangs."""

    def __init__(self, timeout: float) -> None:
        self.timeout = timeout
        self.current: tuple[str, float] | None = None
        threading.Thread(target=self._watch, daemon=True).start()

    def _watch(self) -> None:
        while True:
            time.sleep(0.5)
            current = self.current
            if current is not None and time.monotonic() - current[1] > self.timeout:
                import faulthandler
                print(f"HUNG for more than {self.timeout:g} s in: {current[0]}",
                      file=sys.stderr, flush=True)
                faulthandler.dump_traceback(all_threads=True)
                os._exit(3)


class Driver:
    """One FMU through FMU2Slave: instances with a logger each, and the rule for every call."""

    def __init__(self, path: str, watchdog: Watchdog) -> None:
        from fmpy import extract, read_model_description

        self.md = read_model_description(path)
        self.unzipdir = extract(path)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.parameters = [v.name for v in self.md.modelVariables if v.causality == "parameter"]
        self.inputs = [v.name for v in self.md.modelVariables if v.causality == "input"]
        self.watchdog = watchdog
        self.stats = {"calls": 0, "ok": 0, "discard": 0, "error": 0, "fatal": 0,
                      "ok_steps": 0, "refused_steps": 0, "ok_steps_with_non_finite_outputs": 0,
                      "set": {}, "instances": 0}

    @staticmethod
    def names(message: str, culprit: str) -> bool:
        """True if the message names the culprit: the step size, or the variable as a
        whole word (``m`` in "m must be positive", not the m of "must" or "m/s")."""
        if culprit == "step size":
            return "step size" in message
        return re.search(rf"(?<![\w.]){re.escape(culprit)}(?![\w/.])", message) is not None

    # -- one instance ----------------------------------------------------------------------
    def instantiate(self):
        """A raw FMU2Slave (the driver makes every call itself), set up by the project's
        FMPy helper with a logger of its own that keeps every message."""
        from quad_fmu.fmi.instance import FmuInstance

        instance = FmuInstance(unzipdir=self.unzipdir, model_description=self.md,
                               instance_name=f"i{self.stats['instances']}", keep_messages=None)
        self.stats["instances"] += 1
        fmu = instance.fmu
        fmu._boundary = (instance, instance.messages)  # keep the logger alive with it
        fmu._culprits = []                       # the variables set on it so far
        return fmu

    def call(self, fmu, what: str, fn, *args, culprits=(), allow_unnamed: str | None = None):
        """Call; return True if it succeeded. Raise BoundaryViolation if it broke the rule:
        a refusal must log a message naming one of ``culprits``, the variables (or the
        step size) this call or the calls before it on the instance set to a bad value."""
        from fmpy.fmi1 import FMICallException

        messages = fmu._boundary[1]
        mark = len(messages)
        self.stats["calls"] += 1
        self.watchdog.current = (what, time.monotonic())
        try:
            fn(*args)
            ok = True
        except FMICallException as exc:
            ok = False
            status = exc.status
        except Exception as exc:
            raise BoundaryViolation(f"{what}: raised {type(exc).__name__}: {exc} "
                                    "instead of returning a status") from exc
        finally:
            self.watchdog.current = None
        if ok:
            self.stats["ok"] += 1
            return True
        if status not in STATUS_NAMES:
            raise BoundaryViolation(f"{what}: returned status {status}")
        self.stats[STATUS_NAMES[status]] += 1
        logged = [m for s, m in messages[mark:] if s >= FMI_WARNING]
        named = [m for m in logged if any(self.names(m, c) for c in culprits)]
        if not named and not (allow_unnamed and any(allow_unnamed in m for m in logged)):
            raise BoundaryViolation(f"{what}: returned {STATUS_NAMES[status]} and logged "
                                    f"{logged or 'nothing'}: no message names "
                                    f"{' or '.join(map(repr, culprits)) or 'a culprit'}")
        return False

    def set(self, fmu, name: str, value) -> bool:
        v = self.vars[name]
        setter = {"Real": fmu.setReal, "Integer": fmu.setInteger,
                  "Boolean": fmu.setBoolean}[v.type]
        self.stats["set"].setdefault(name, 0)
        self.stats["set"][name] += 1
        ok = self.call(fmu, f"set {name} = {value!r}", setter, [v.valueReference], [value],
                       culprits=(name,))
        if ok and name not in fmu._culprits:
            fmu._culprits.append(name)
        return ok

    def read_all(self, fmu) -> None:
        reals = [v for v in self.md.modelVariables if v.type == "Real"]
        ints = [v for v in self.md.modelVariables if v.type == "Integer"]
        bools = [v for v in self.md.modelVariables if v.type == "Boolean"]
        culprits = tuple(fmu._culprits)
        self.call(fmu, "getReal(all)", fmu.getReal, [v.valueReference for v in reals],
                  culprits=culprits)
        if ints:
            self.call(fmu, "getInteger(all)", fmu.getInteger, [v.valueReference for v in ints],
                      culprits=culprits)
        if bools:
            self.call(fmu, "getBoolean(all)", fmu.getBoolean, [v.valueReference for v in bools],
                      culprits=culprits)

    def step(self, fmu, t: float, h: float, initialized: bool) -> bool:
        # The step size is a culprit unless it is a plain one in (0, 1] s; the time is
        # one once it is not finite (a native FMU's clock, past an overflow, refuses it).
        bad_h = () if math.isfinite(h) and 0.0 < h <= 1.0 else ("step size",)
        bad_h += () if math.isfinite(t) else ("currentCommunicationPoint",)
        ok = self.call(fmu, f"doStep(t = {t!r}, h = {h!r})", fmu.doStep, t, h,
                       culprits=tuple(fmu._culprits) + bad_h,
                       allow_unnamed=None if initialized else "before a successful "
                                                              "initialization")
        if not ok:
            self.stats["refused_steps"] += 1
        if ok:
            self.stats["ok_steps"] += 1
            outs = [v.valueReference for v in self.md.modelVariables
                    if v.causality == "output" and v.type == "Real"]
            if not all(math.isfinite(x) for x in fmu.getReal(outs)):
                self.stats["ok_steps_with_non_finite_outputs"] += 1
        return ok

    def close(self, fmu, initialized: bool = True) -> None:
        """terminate and free, which must work whatever happened before: terminate of an
        initialized instance must succeed; of one that is not (a refused
        initialization), the FMI 2.0 state machine refuses it (native; the message
        names the state) and freeInstance is allowed in every state."""
        try:
            if not self.call(fmu, "terminate", fmu.terminate, culprits=tuple(fmu._culprits),
                             allow_unnamed=None if initialized else "not allowed in the "
                                                                    "state") \
                    and initialized:
                raise BoundaryViolation("terminate failed")
        finally:
            self.watchdog.current = ("freeInstance", time.monotonic())
            fmu.freeInstance()
            self.watchdog.current = None

    # -- a whole program on one instance -----------------------------------------------------
    def program(self, parameters: dict, init_inputs: dict, steps: list, start_time: float,
                reset_after: bool) -> None:
        fmu = self.instantiate()
        initialized = False
        try:
            # A start time that is not finite is refused by the native FMUs (their clock
            # then starts at 0); pythonfmu's runtime takes it.
            set_up = self.call(fmu, f"setupExperiment(startTime = {start_time!r})",
                               fmu.setupExperiment, None, start_time, culprits=("startTime",))
            self.call(fmu, "enterInitializationMode", fmu.enterInitializationMode)
            for name, value in {**parameters, **init_inputs}.items():
                self.set(fmu, name, value)
            initialized = self.call(fmu, f"exitInitializationMode after {parameters}",
                                    fmu.exitInitializationMode,
                                    culprits=tuple(fmu._culprits))
            self.read_all(fmu)
            t = start_time if set_up else 0.0
            for inputs, h in steps:
                for name, value in inputs.items():
                    self.set(fmu, name, value)
                if self.step(fmu, t, h, initialized):
                    t += h                  # where the FMU's clock is now
                self.read_all(fmu)
            if reset_after:
                # After whatever went wrong: reset, and the defaults work again.
                self.call(fmu, "reset", fmu.reset, culprits=tuple(fmu._culprits))
                fmu._culprits.clear()
                self.call(fmu, "setupExperiment(0)", fmu.setupExperiment, None, 0.0)
                self.call(fmu, "enterInitializationMode", fmu.enterInitializationMode)
                if not self.call(fmu, "exitInitializationMode (defaults)",
                                 fmu.exitInitializationMode):
                    raise BoundaryViolation("the defaults fail after a reset")
                initialized = True
                if not self.step(fmu, 0.0, 0.01, True):
                    raise BoundaryViolation("a step with the defaults fails after a reset")
        finally:
            self.close(fmu, initialized)

    def sweep(self) -> list[str]:
        """Every input and every parameter alone at each special value; every special step.
        Again from a base where the FMU's optional models act: the controller with every
        addition on (:func:`additions_on`) and a reference to move to, the plant with
        rotor limits, a motor lag and a weak rotor under a climb command.

        Returns the violations, each also printed as it is found.
        """
        programs = []
        # (parameters, inputs) to start from: the defaults, then the bases above (the
        # controller's reference 1 m away, so that the governor predicts: at its
        # reference it has nothing to do)
        bases = [({}, {})] + ([(additions_on(), {"x_ref": 1.0, "z_ref": 1.0})]
                              if "governor" in self.parameters else []) + (
            [({"rotor_limits": True, "tau_motor": 0.02, "rotor_fraction2": 0.8}, {"u1": 0.6})]
            if "rotor_fraction2" in self.parameters else [])
        for base, base_inputs in bases:
            for name in self.parameters + self.inputs:
                kind = self.vars[name].type
                values = {"Real": SPECIAL_REALS, "Integer": SPECIAL_INTEGERS,
                          "Boolean": (True, False)}[kind]
                for value in values:
                    if name in self.parameters:
                        programs.append(({**base, name: value}, dict(base_inputs),
                                         [({}, 0.01), ({}, 0.01)]))
                    else:
                        inputs = {**base_inputs, name: value}
                        programs.append((dict(base), inputs,
                                         [({name: value}, 0.01), ({}, 0.01)]))
        programs += [({}, {}, [({}, h), ({}, 0.01)]) for h in SPECIAL_STEPS]
        violations = []
        for parameters, init_inputs, steps in programs:
            try:
                self.program(parameters, init_inputs, steps, 0.0, False)
            except BoundaryViolation as exc:
                violations.append(f"{exc} (set {parameters or init_inputs or 'nothing'}, "
                                  f"steps {[h for _, h in steps]})")
                print(f"VIOLATION {violations[-1]}", flush=True)
        return violations


def additions_on() -> dict:
    """The controller FMU's parameters for rotor-limits with the tuned variant (every
    addition on, rotor limits on) and integral action on too: those that differ from
    the FMU's start values."""
    from quad_fmu.fmi.master import scenario_controller_parameters
    from quad_fmu.fmi.slaves.variables import VARIABLES
    from quad_fmu.scenarios import scenario, with_variant
    start = {v.name: v.start for v in VARIABLES["controller"]}
    tuned = {**scenario_controller_parameters(with_variant(scenario("rotor-limits"), "tuned")),
             "integral_gain": 0.5}
    return {k: v for k, v in tuned.items() if v != start[k]}


def _strategies(driver: Driver):
    from hypothesis import strategies as st

    reals = st.one_of(st.sampled_from(SPECIAL_REALS),
                      st.floats(allow_nan=True, allow_infinity=True),
                      st.floats(min_value=-1e3, max_value=1e3))
    ints = st.one_of(st.sampled_from(SPECIAL_INTEGERS),
                     st.integers(min_value=-2 ** 31, max_value=2 ** 31 - 1))
    by_type = {"Real": reals, "Integer": ints, "Boolean": st.booleans()}

    def values(names, max_size):
        return st.lists(st.sampled_from(names), max_size=max_size, unique=True).flatmap(
            lambda chosen: st.fixed_dictionaries(
                {n: by_type[driver.vars[n].type] for n in chosen}))

    steps = st.one_of(st.sampled_from(SPECIAL_STEPS), st.floats(min_value=-1.0, max_value=1.0),
                      st.floats(min_value=0.0, max_value=0.05))
    return {
        "parameters": values(driver.parameters, 4),
        "init_inputs": values(driver.inputs, 3),
        "steps": st.lists(st.tuples(values(driver.inputs, 3), steps), min_size=1, max_size=4),
        "start_time": st.one_of(st.sampled_from((0.0, -1.0, 1e300, math.nan)),
                                st.floats(min_value=-10, max_value=10)),
        "reset_after": st.booleans(),
    }


def main(path: str, max_examples: int) -> int:
    from hypothesis import HealthCheck, given, settings

    driver = Driver(path, Watchdog(CALL_TIMEOUT))
    violations = driver.sweep()

    @settings(max_examples=max_examples, deadline=None, database=None, print_blob=True,
              suppress_health_check=list(HealthCheck))
    @given(**_strategies(driver))
    def random_programs(parameters, init_inputs, steps, start_time, reset_after):
        driver.program(parameters, init_inputs, steps, start_time, reset_after)

    try:
        random_programs()
    except BoundaryViolation as exc:        # hypothesis re-raises the shrunk example's
        notes = " ".join(getattr(exc, "__notes__", []))
        violations.append(f"random program: {exc} [{notes}]")
        print(f"VIOLATION {violations[-1]}", flush=True)
    print(json.dumps({"parameters": driver.parameters, "inputs": driver.inputs,
                      "violations": violations, **driver.stats}))
    return 1 if violations else 0


# --- the tests ----------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
@pytest.mark.parametrize("role", ["plant", "controller"])
def test_every_call_returns_a_status_and_the_process_survives(request, role, kind):
    fmus = request.getfixturevalue("built_fmus" if kind == "pythonfmu" else "native_fmus")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONWARNINGS="ignore")
    try:
        proc = subprocess.run([sys.executable, __file__, str(fmus[role]),
                               str(MAX_EXAMPLES)], capture_output=True, text=True,
                              timeout=PROCESS_TIMEOUT, env=env)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"the {role} FMU hung: no end after {PROCESS_TIMEOUT:g} s\n"
                    f"{(exc.stderr or b'')[-3000:]}")
    lines = proc.stdout.strip().splitlines()
    out = json.loads(lines[-1]) if lines and lines[-1].startswith("{") else None
    if out is None:                       # crashed or hung before the summary
        pytest.fail(f"the {role} FMU's process ended with {proc.returncode} before the end:"
                    f"\n{proc.stdout[-3000:]}\n{proc.stderr[-4000:]}")
    assert not out["violations"], (f"{len(out['violations'])} calls of the {role} FMU broke "
                                   "the rule:\n" + "\n".join(out["violations"]))
    assert proc.returncode == 0, proc.stderr[-4000:]
    missing = set(out["parameters"] + out["inputs"]) - set(out["set"])
    assert not missing, f"never set: {sorted(missing)}"
    # Not a vacuous run: steps succeeded, and bad values were refused by steps and
    # by other calls (initialization).
    assert out["ok_steps"] > 0 and out["refused_steps"] > 0, out
    assert out["error"] + out["fatal"] + out["discard"] > out["refused_steps"], out
    if kind == "pythonfmu":
        assert out["discard"] > 0 and out["error"] + out["fatal"] > 0, out
    else:                                   # every refusal is fmi2Error
        assert out["discard"] == 0 and out["fatal"] == 0 and out["error"] > 0, out


def test_any_sequence_of_fmi_calls_is_answered_by_the_pythonfmu_fmus(built_fmus):
    """400 random programs of FMI calls in any order on two instances of each pythonfmu
    FMU in one process, with what pythonfmu 0.7.0's runtime can be given (see that
    script; the native FMUs get more, under the sanitizers, in test_native_fmus.py):
    no crash, no hang, every status an fmi2Status, no step of an instance that is not
    initialized or of a bad step size, and no state from changed or foreign bytes set."""
    from call_sequences import run_programs

    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONWARNINGS="ignore")
    calls = run_programs(built_fmus["plant"], built_fmus["controller"], 2015, 400,
                         "pythonfmu", env, PROCESS_TIMEOUT)
    # Not vacuous: steps taken and refused (fmi2Discard), states set and refused
    # (fmi2Fatal: the damaged ones among them), states restored from bytes.
    for name, refused in (("fmi2DoStep", FMI_DISCARD), ("fmi2SetFMUstate", FMI_FATAL)):
        assert calls.get(f"{name} 0", 0) >= 50, (name, calls)
        assert calls.get(f"{name} {refused}", 0) >= 20, (name, calls)
    assert calls.get("fmi2DeSerializeFMUstate 0", 0) >= 50, calls


def test_nan_force_is_one_error_naming_the_plant_the_input_and_the_time(either_fmus, tmp_path):
    """A force that turns NaN at 0.3 s reaches the plant's Fx_ext: the master stops
    with one message naming the FMU, the variable and the time, and the CSV holds
    every row up to then."""
    from quad_fmu.fmi.errors import CosimError
    from quad_fmu.fmi.master import CoSimulation
    from quad_fmu.records import RESULT_COLUMNS
    from quad_fmu.scenarios import scenario

    def force(t):
        return np.array([math.nan if t >= 0.3 - 1e-9 else 0.01, 0.0, 0.0])

    sc = scenario("hover").with_overrides(force=force, stop=2.0)
    with CoSimulation(either_fmus["plant"], either_fmus["controller"]) as cs:
        for algorithm in ("jacobi", "gauss-seidel"):
            path = tmp_path / f"{algorithm}.csv"
            with pytest.raises(CosimError) as info:
                cs.run(sc, algorithm=algorithm, csv_path=path)
            err = info.value
            message = str(err)
            assert "\n" not in message, message
            assert message.startswith("QuadrotorPlant.fmu: "), message
            assert "at t = 0.3 s" in message and "input Fx_ext must be finite" in message, \
                message
            assert err.time == pytest.approx(0.3)
            assert len(err.result) == 31 and err.result["time"][-1] == pytest.approx(0.3)
            with open(path) as fh:
                rows = list(csv.reader(fh))
            assert tuple(rows[0]) == RESULT_COLUMNS
            assert len(rows) == 32 and all(len(r) == len(rows[0]) for r in rows)
            table = np.array([[float(v) for v in r] for r in rows[1:]])
            np.testing.assert_array_equal(table[:, 0], err.result["time"])
            fx = rows[0].index("Fx_ext")
            assert math.isnan(table[-1, fx]) and np.all(table[:-1, fx] == 0.01)
        # The instances survive the error: the next run works.
        assert not cs.run(scenario("hover").with_overrides(stop=0.2)).stopped_early


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], int(sys.argv[2])))
