"""The controller FMU's model of the motors (its parameter ``tau_motor``).

The library's controller (quad_fmu.controller.RecedingHorizonController) takes
``tau_motor``: with rotor limits and the observer on, the observer's prediction applies
the mean over the period of what first-order-lagged rotors produce (``_lagged_input``,
the motors' speeds ``w_hat`` starting at hover, moved on by a held step too), not the
command. The controller FMU has it as a parameter (declared after every other
controller variable); the master sets it to the vehicle preset's motor time constant,
as :meth:`Scenario.make_controller` does.

Unit tier: the parameters the master hands the FMU and the pythonfmu slave's
controller built from them; the C twin (fmu_src/native/model.c, through a ctypes
harness like tests/fmi/test_native.py's) against the library step by step along a
crazyflie2 run with held steps (the motors' speeds, the observer's prediction, the
control), its refusals against the library's, and copies of model.c without the lag in
the prediction or in a held step caught by that comparison.

Integration tier: both kinds of FMU fly ``on_vehicle(with_variant(fig3, "tuned"),
preset)`` on every preset within 1e-9 of the in-process run (and not without the lag);
a negative or non-finite tau_motor fails fmi2ExitInitializationMode with a message
naming it; a state saved mid-run with the lag on, restored (and deserialized),
continues bit for bit.
"""
import ctypes
import math
import re

import numpy as np
import pytest

from quad_fmu.controller import RecedingHorizonController, Status
from quad_fmu.errors import ParameterError
from quad_fmu.fmi.master import scenario_controller_parameters, scenario_plant_parameters
from quad_fmu.fmi.slaves import variables as V
from quad_fmu.names import INPUT_NAMES, REFERENCE_NAMES, ROTOR_NAMES, STATE_NAMES
from quad_fmu.params import VEHICLES
from quad_fmu.scenarios import on_vehicle, scenario, with_variant

pytest.importorskip("ziglang")

from test_tuned_weights_fmu import trajectory_gaps  # noqa: E402
from test_native import (SHIM, Additions, CController, Diag, Recording, Vehicle,  # noqa: E402
                         additions)

#: How close a closed loop through the FMUs must be to the library's run.
TRAJECTORY_TOL = 1e-9
#: How close one C step must be to the library's (relative to max(1, |value|)): the
#: motors' speeds and the observer's prediction (the same arithmetic), the control and
#: its rotor speeds (through the Riccati solver: test_native's bound).
STEP_TOL = {"w_hat": 1e-12, "prediction": 1e-12, "u": 1e-9, "w": 1e-9}
#: The held steps of the unit comparison (cond_max 2 there: every F is refused).
HELD_STEPS = range(115, 121)

LAG_SHIM = r"""
EXPORT double *shim_controller_w_hat(qf_controller *c) { return c->w_hat; }
EXPORT const double *shim_controller_prediction(const qf_controller *c)
    { return c->prediction; }
EXPORT int shim_controller_have_prediction(const qf_controller *c)
    { return c->have_prediction; }
EXPORT void shim_controller_set_cond_max(qf_controller *c, double v) { c->cond_max = v; }
EXPORT int shim_parameters_check(const qf_additions *a, double tau, char *msg, size_t size)
    { return qf_parameters_check(a, tau, msg, size); }
"""


def lag_scenario(name: str, stop: float | None = None):
    """fig3 with the tuned variant flown by the preset ``name`` (rotor limits and the
    preset's motor lag on a real vehicle), to ``stop`` s if given."""
    sc = on_vehicle(with_variant(scenario("vcca2015-fig3"), "tuned"), name)
    return sc if stop is None else sc.with_overrides(stop=stop)


def compile_lag_lib(tmp, model_c):
    """linalg.c, ``model_c`` and the shims, as a ctypes library set up for CController."""
    from quad_fmu.fmi.native import NATIVE_SOURCES, compile_shared

    shim = tmp / "shim.c"
    shim.write_text(SHIM + LAG_SHIM)
    lib = ctypes.CDLL(str(compile_shared(tmp / "liblag.so",
                                         [NATIVE_SOURCES / "linalg.c", model_c, shim],
                                         hidden=False)))
    lib.shim_sizeof_controller.restype = ctypes.c_size_t
    for name in ("shim_controller_u", "shim_controller_w", "shim_controller_w_hat",
                 "shim_controller_prediction"):
        getattr(lib, name).restype = ctypes.POINTER(ctypes.c_double)
    lib.shim_controller_diag.restype = ctypes.POINTER(Diag)
    lib.shim_controller_kappa.restype = ctypes.c_double
    lib.shim_controller_set_cond_max.argtypes = [ctypes.c_void_p, ctypes.c_double]
    lib.qf_controller_set_tau_motor.argtypes = [ctypes.c_void_p, ctypes.c_double]
    lib.shim_parameters_check.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_char_p,
                                          ctypes.c_size_t]
    D = ctypes.POINTER(ctypes.c_double)
    lib.qf_controller_init_full.argtypes = [ctypes.c_void_p, ctypes.POINTER(Vehicle),
                                            ctypes.c_int, D, D, ctypes.c_int, D, ctypes.c_int,
                                            ctypes.c_double, ctypes.c_int,
                                            ctypes.POINTER(Additions)]
    return lib


@pytest.fixture(scope="module")
def lag_lib(tmp_path_factory):
    from quad_fmu.fmi.native import NATIVE_SOURCES

    return compile_lag_lib(tmp_path_factory.mktemp("lag"), NATIVE_SOURCES / "model.c")


# --- the FMU's parameters and the pythonfmu slave's controller ----------------------------------

@pytest.mark.parametrize("name", list(VEHICLES))
def test_the_master_hands_the_controller_the_presets_motor_lag(name):
    """scenario_controller_parameters sets tau_motor to the preset's (what
    Scenario.make_controller gives the library's controller), and build_controller (the
    pythonfmu slave's) passes it on: the same controller, step for step bit for bit
    (the observer's prediction and the motors' speeds included)."""
    sc = lag_scenario(name)
    values = scenario_controller_parameters(sc)
    assert values["tau_motor"] == sc.controller_tau_motor == VEHICLES[name].tau_motor
    a, b = V.build_controller(values), sc.make_controller()
    assert a.tau_motor == b.tau_motor and a.lags == b.lags == (VEHICLES[name].tau_motor > 0)
    rec = Recording(b)
    sc.with_overrides(stop=1.3).simulate(rec)           # the x step at 1 s
    for x, y_ref, u, w, status, _ in rec.calls:
        step = a.step(x, y_ref)
        assert np.array_equal(step.u, u) and np.array_equal(step.w, w) and step.status == status
    np.testing.assert_array_equal(a.w_hat, b.w_hat)
    hover = sc.make_controller().w_hat
    assert (not np.array_equal(b.w_hat, hover)) == b.lags, "the motors' speeds move"
    np.testing.assert_array_equal(a.get_state()["motors"], b.get_state()["motors"])


def test_controller_parameters_take_tau_motor():
    assert V.controller_parameters()["tau_motor"] == 0.0
    assert V.controller_parameters(tau_motor=0.072)["tau_motor"] == 0.072
    assert V.build_controller(V.controller_parameters(tau_motor=0.02)).tau_motor == 0.02
    values = V.controller_parameters()
    del values["tau_motor"]                 # a value dict from before tau_motor: none
    assert V.build_controller(values).tau_motor == 0.0
    var = {v.name: v for v in V.CONTROLLER_VARIABLES}["tau_motor"]
    assert (var.causality, var.type, var.unit, var.start, var.min) == (
        "parameter", "Real", "s", 0.0, 0.0)
    assert V.CONTROLLER_VARIABLES[-1] is var, "declared after every other variable"


@pytest.mark.parametrize("value", [-0.01, -math.inf, math.inf, math.nan])
def test_the_slaves_controller_refuses_a_bad_tau_motor_as_the_library(value):
    with pytest.raises(ParameterError) as info:
        RecedingHorizonController(tau_motor=value)
    assert str(info.value).startswith("tau_motor must be finite and >= 0")
    with pytest.raises(ParameterError, match=f"^{re.escape(str(info.value))}$"):
        V.build_controller(V.controller_parameters(tau_motor=value))


# --- the C twin against the library -------------------------------------------------------------

class LagRecording(Recording):
    """Recording, with every step's cond_max (2 at HELD_STEPS: the steps hold), the
    motors' speeds before and after it and the observer's prediction after it."""

    def __init__(self, ctrl):
        super().__init__(ctrl)
        self.lag = []

    def step(self, x, y_ref):
        k = len(self.calls)
        self.ctrl.cond_max = 2.0 if k in HELD_STEPS else 1e12
        before = self.ctrl.w_hat.copy()
        step = super().step(x, y_ref)
        pred = self.ctrl._prediction
        self.lag.append((self.ctrl.cond_max, before, self.ctrl.w_hat.copy(),
                         None if pred is None else pred.copy()))
        return step


def lag_gaps(lib, name: str = "crazyflie2") -> dict:
    """The C controller step by step against the library's along a closed-loop run of
    ``lag_scenario(name)`` (1.6 s: the x step at 1 s, holds at HELD_STEPS): each C step
    starts from the library's state before it (as test_native's comparisons, the motors'
    speeds too), and its motors' speeds, observer prediction and control after it are
    compared, each relative to max(1, |value|). Returns the largest gaps, the statuses
    and how far the motors' speeds moved over the run."""
    sc = lag_scenario(name, stop=1.6)
    rec = LagRecording(sc.make_controller())
    sc.simulate(rec)
    c = CController(lib, sc.make_controller())
    lib.qf_controller_set_tau_motor(c.buf, sc.controller_tau_motor)
    w_hat = np.ctypeslib.as_array(lib.shim_controller_w_hat(c.buf), (4,))
    gaps = {"w_hat": 0.0, "prediction": 0.0, "u": 0.0, "w": 0.0}
    statuses = []

    def gap(a, b):
        return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))

    for k, ((x, y_ref, u, w, status, _), (cond_max, before, after, pred)) in enumerate(
            zip(rec.calls, rec.lag)):
        c.sync(rec.states[k])
        w_hat[:] = before
        lib.shim_controller_set_cond_max(c.buf, cond_max)
        statuses.append(Status(c.step(x, y_ref)))
        assert statuses[-1] == status, (k, statuses[-1], status)
        gaps["w_hat"] = max(gaps["w_hat"], gap(w_hat, after))
        gaps["u"] = max(gaps["u"], gap(c.u, u))
        gaps["w"] = max(gaps["w"], gap(c.w, w))
        assert bool(lib.shim_controller_have_prediction(c.buf)) == (pred is not None), k
        if pred is not None:
            got = np.ctypeslib.as_array(lib.shim_controller_prediction(c.buf), (12,))
            gaps["prediction"] = max(gaps["prediction"], gap(got, pred))
    return {"gaps": gaps, "statuses": statuses,
            "moved": float(np.max(np.abs(rec.lag[-1][2] - rec.lag[0][1])))}


@pytest.mark.parametrize("name", [n for n, v in VEHICLES.items() if v.tau_motor > 0])
def test_native_motor_lag_steps_as_the_library_through_held_steps(lag_lib, name):
    out = lag_gaps(lag_lib, name)
    held = [k for k, s in enumerate(out["statuses"]) if s is Status.SINGULAR_F_HELD]
    assert held == list(HELD_STEPS), held
    assert out["moved"] > 1.0, "the motors' speeds move"
    print(f"{name}: {out['gaps']}")
    assert all(g <= STEP_TOL[k] for k, g in out["gaps"].items()), out["gaps"]


#: model.c copies without a part of the motor model, each one replacement.
MUTANTS = {
    "no lag in the prediction": (
        "if (lags(c)) {      /* the mean input of the rotors lagging toward the applied w */",
        "if (0) {"),
    "no lag in a held step": (
        "if (lags(c)) {                      /* the motors move on over the held period */",
        "if (0) {"),
    "the new rotor speeds in the prediction": (
        "lagged_input(c, a->computation_delay ? c->w : w, u_lagged)",
        "lagged_input(c, w, u_lagged)"),
    "the rotors' squares at the period's end": (
        "mean_square[i] = w_cmd[i] * w_cmd[i] + 2.0 * c1 * w_cmd[i] * D + c2 * D * D;",
        "mean_square[i] = (w_cmd[i] + a * D) * (w_cmd[i] + a * D) + 0.0 * (c1 + c2);"),
}


@pytest.mark.parametrize("mutant", list(MUTANTS))
def test_the_step_comparison_catches_a_motor_model_left_out(tmp_path, mutant):
    from quad_fmu.fmi.native import NATIVE_SOURCES

    old, new = MUTANTS[mutant]
    source = (NATIVE_SOURCES / "model.c").read_text()
    assert source.count(old) == 1, "the text to mutate is not in model.c as expected"
    (tmp_path / "model.c").write_text(source.replace(old, new))
    out = lag_gaps(compile_lag_lib(tmp_path, tmp_path / "model.c"))
    assert any(g > 1e3 * STEP_TOL[k] for k, g in out["gaps"].items()), (mutant, out["gaps"])
    print(f"{mutant}: {out['gaps']}")


@pytest.mark.parametrize("value", [-0.01, -math.inf, math.inf, math.nan])
def test_native_parameters_check_refuses_a_bad_tau_motor_as_the_library(lag_lib, value):
    """qf_parameters_check's rule and message, where __post_init__ checks it: after
    integral_gain, before thrust_floor (with two values broken, the first is named)."""
    def c_check(tau, **broken):
        a = additions(RecedingHorizonController())
        for field, v in broken.items():
            setattr(a, field, v)
        msg = ctypes.create_string_buffer(512)
        rc = lag_lib.shim_parameters_check(ctypes.byref(a), tau, msg, len(msg))
        return rc, msg.value.decode()

    def shape(message):
        return re.sub(r"-?(?:nan|inf|\d[\d.]*(?:e[+-]?\d+)?)", "#", message)

    assert c_check(0.072) == (0, "")
    for broken in ({}, {"integral_gain": -1.0}, {"thrust_floor": 2.0}):
        with pytest.raises(ParameterError) as info:
            RecedingHorizonController(**broken, tau_motor=value)
        assert ("tau_motor" in str(info.value)) == ("integral_gain" not in broken)
        rc, msg = c_check(value, **broken)
        assert rc == -1 and shape(msg) == shape(str(info.value)), (broken, msg, info.value)


# --- through the FMUs ---------------------------------------------------------------------------

@pytest.mark.integration
@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
def test_controller_fmu_with_the_motor_lag_flies_the_library_run_on_every_preset(request,
                                                                                 kind):
    """on_vehicle(fig3 tuned, preset), 2.5 s: the master gives the controller FMU the
    preset's tau_motor; every state within 1e-9 of the in-process run, the controls
    likewise (relative to their size), the statuses equal. The same FMU told tau_motor
    = 0 on a real vehicle is far off the library's run (so the lag is what agrees)."""
    from quad_fmu.fmi.master import CoSimulation

    fmus = request.getfixturevalue("built_fmus" if kind == "pythonfmu" else "native_fmus")
    gaps, unlagged = {}, {}
    with CoSimulation(fmus["plant"], fmus["controller"]) as cs:
        for name in VEHICLES:
            sc = lag_scenario(name, stop=2.5)
            res, ref = cs.run(sc).result, sc.simulate()
            assert len(res) == len(ref), name
            assert np.array_equal(res["status"], ref["status"]), name
            assert np.ptp(ref["x"]) > 0.3, name                   # the step is flown
            gaps[name] = trajectory_gaps(res, ref)
            if VEHICLES[name].tau_motor > 0:
                off = cs.run(sc, controller_parameters_extra={"tau_motor": 0.0}).result
                unlagged[name] = trajectory_gaps(off, ref)[0]
    print(f"{kind}: " + ", ".join(f"{n} states {s:.1e} controls {u:.1e}"
                                  for n, (s, u) in gaps.items())
          + "; without the lag: " + ", ".join(f"{n} {g:.1e}" for n, g in unlagged.items()))
    assert all(max(g) <= TRAJECTORY_TOL for g in gaps.values()), gaps
    assert all(g > 1e-4 for g in unlagged.values()), unlagged


@pytest.mark.integration
@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
@pytest.mark.parametrize("value", [-0.01, math.inf])
def test_a_bad_tau_motor_fails_initialization_naming_it(request, kind, value):
    """fmi2ExitInitializationMode refuses (native: fmi2Error; pythonfmu 0.7.0's runtime
    turns every refused initialization into fmi2Fatal) with a message naming tau_motor;
    the instance then initializes with a good value and steps."""
    from fmpy.fmi1 import FMICallException

    from quad_fmu.fmi.instance import FmuInstance

    fmus = request.getfixturevalue("built_fmus" if kind == "pythonfmu" else "native_fmus")
    with FmuInstance(fmus["controller"], role="controller", keep_messages=None) as fmu:
        mark = fmu.logged
        with pytest.raises(FMICallException) as info:
            fmu.initialize(0.0, {"tau_motor": value, "rotor_limits": True,
                                 "observer_gain": 0.15})
        assert info.value.function == "fmi2ExitInitializationMode"
        assert info.value.status == (3 if kind == "native" else 4)
        logged = fmu.messages_since(mark)
        assert re.search(r"\btau_motor must be finite", logged), logged
        fmu.initialize(0.0, {"tau_motor": 0.072, "rotor_limits": True,
                             "observer_gain": 0.15})
        fmu.step(0.0, 0.01)


def _jacobi(plant, ctrl, sc, k0: int, k1: int) -> np.ndarray:
    """Steps k0 .. k1 - 1 of the closed loop (the master's jacobi): rows of x(t_k), the
    control the plant gets over [t_k, t_(k+1)) and the controller's rotor speeds."""
    rows = []
    for k in range(k0, k1):
        t = k * sc.delta
        x, u = plant.get(STATE_NAMES), ctrl.get(INPUT_NAMES)
        rows.append(np.concatenate([x, u, ctrl.get(ROTOR_NAMES)]))
        plant.set_reals(INPUT_NAMES, u)
        ctrl.set_reals(STATE_NAMES + REFERENCE_NAMES, np.concatenate([x, sc.ref(t)]))
        plant.step(t, sc.delta)
        ctrl.step(t, sc.delta)
    return np.array(rows)


@pytest.mark.integration
@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
def test_fmu_state_with_the_motor_lag_restored_mid_run_continues_bit_for_bit(request,
                                                                               kind):
    """crazyflie2 (72 ms motors), both FMUs: states saved at 1 s, the run to 2 s, the
    states restored (and deserialized) and the run again: the same bits (the
    controller's motor speeds w_hat are in its state: left at their 2 s values, the
    predictions and so the controls would differ); the whole run the library's within
    1e-9."""
    from quad_fmu.fmi.instance import FmuInstance

    fmus = request.getfixturevalue("built_fmus" if kind == "pythonfmu" else "native_fmus")
    sc = lag_scenario("crazyflie2", stop=2.0)
    ref = sc.simulate()
    with FmuInstance(fmus["plant"], role="plant") as p, \
            FmuInstance(fmus["controller"], role="controller") as c:
        p.initialize(0.0, scenario_plant_parameters(sc))
        c.initialize(0.0, scenario_controller_parameters(sc))
        head = _jacobi(p, c, sc, 0, 100)
        states = p.fmu.getFMUstate(), c.fmu.getFMUstate()
        blobs = [p.fmu.serializeFMUstate(states[0]), c.fmu.serializeFMUstate(states[1])]
        tail = _jacobi(p, c, sc, 100, 200)
        p.fmu.setFMUstate(states[0])
        c.fmu.setFMUstate(states[1])
        again = _jacobi(p, c, sc, 100, 200)
        restored = p.fmu.deSerializeFMUstate(blobs[0]), c.fmu.deSerializeFMUstate(blobs[1])
        p.fmu.setFMUstate(restored[0])
        c.fmu.setFMUstate(restored[1])
        third = _jacobi(p, c, sc, 100, 200)
        for fmu, state in zip((p.fmu, c.fmu, p.fmu, c.fmu), states + restored):
            fmu.freeFMUstate(state)
    assert np.array_equal(again, tail), "restored at 1 s"
    assert np.array_equal(third, tail), "deserialized"
    run = np.vstack([head, tail])
    want = np.column_stack([np.asarray(ref[n])[:200] for n in STATE_NAMES + INPUT_NAMES])
    gap = np.max(np.abs(run[:, :16] - want) / np.maximum(1.0, np.abs(want)))
    assert gap <= TRAJECTORY_TOL, gap
    assert np.ptp(run[:, 0]) > 0.1, "the step is under way"
