"""Integration tier: QuadrotorPlant.fmu and RHCController.fmu, each driven through FMPy.

The FMUs are built once per session (``built_fmus`` in conftest.py) into a
temporary folder. Each one is checked against the quad_fmu objects it wraps,
number for number, and for the FMI behaviour a host relies on: a clean
``validate_fmu``, units and names, bad inputs and parameters, reset, FMU state,
independent instances, and running self-contained in a fresh virtual
environment beside other code named quad_fmu and pythonfmu.
"""
import ast
import gc
import json
import math
import os
import re
import shutil
import subprocess
import sys
import textwrap
import zipfile
from contextlib import contextmanager
from ctypes import byref
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

from quad_fmu.fmi.bundle import FMUS
from quad_fmu.fmi.build import fmu_paths, stale
from quad_fmu.fmi.instance import FmuInstance
from quad_fmu.fmi.slaves.variables import TUNING_NAMES
from quad_fmu.controller import RecedingHorizonController, Status
from quad_fmu.dynamics import f, hover_input
from quad_fmu.names import (FORCE_NAMES, FORCE_UNIT, INPUT_NAMES, INPUT_UNITS, OUTPUT_UNITS,
                            REFERENCE_NAMES, ROTOR_NAMES, ROTOR_UNIT, STATE_NAMES, STATE_UNITS,
                            State)
from quad_fmu.params import PARAMETER_UNITS, VCCA2015
from quad_fmu.plant import DEFAULT_MAX_STEP, Actuator, Plant
from quad_fmu.records import CONTROLLER_INPUTS, CONTROLLER_OUTPUTS, PLANT_OUTPUTS
from quad_fmu.scenarios import scenario

pytestmark = pytest.mark.integration

P = VCCA2015
VEHICLE = ("b", "l", "d", "m", "g", "Ix", "Iy", "Iz")
FMI_DISCARD, FMI_ERROR, FMI_FATAL = 2, 3, 4
DELTA = 0.01


# --- driving an FMU ------------------------------------------------------------------------

@pytest.fixture(scope="session")
def fmus(built_fmus, tmp_path_factory):
    """role -> (unzip directory, model description), each FMU extracted once."""
    out = {}
    for role, path in built_fmus.items():
        out[role] = (extract(str(path), str(tmp_path_factory.mktemp(f"unzipped-{role}"))),
                     read_model_description(str(path)))
    return out


def Slave(fmu, name="instance", logging=True) -> FmuInstance:
    """An instance of an FMU extracted once per session, through the project's one helper
    for FMPy instances (its log messages captured as (status, text) pairs)."""
    unzipdir, md = fmu
    return FmuInstance(unzipdir=unzipdir, model_description=md, instance_name=name,
                       logging=logging)


@contextmanager
def running(fmu, name="instance", **parameters):
    s = Slave(fmu, name)
    try:
        s.initialize(0.0, parameters)
        yield s
    finally:
        s.close()


def jacobi(plant, ctrl, ref, n, t0=0.0):
    """n communication steps of the closed loop, both FMUs stepped from the values at t_k.

    Returns (n, 16) rows: x(t_k) and the control the plant gets over [t_k, t_{k+1}).
    """
    rows = []
    for k in range(n):
        t = t0 + k * DELTA
        x = plant.get(STATE_NAMES)
        u = ctrl.get(INPUT_NAMES)
        rows.append(np.concatenate([x, u]))
        plant.set_reals(INPUT_NAMES, u)
        ctrl.set_reals(STATE_NAMES + REFERENCE_NAMES, np.concatenate([x, ref(t)]))
        plant.step(t, DELTA)
        ctrl.step(t, DELTA)
    return np.array(rows)


@pytest.fixture(scope="session")
def fig3():
    """The paper's Fig. 3 scenario and its in-process run (no FMU)."""
    sc = scenario("vcca2015-fig3")
    return sc, sc.simulate()


def columns(rows, names):
    return np.column_stack([rows[n] for n in names])


# --- the model descriptions ----------------------------------------------------------------

@pytest.mark.parametrize("role", ["plant", "controller"])
def test_validate_fmu_finds_no_problems(built_fmus, role):
    assert validate_fmu(str(built_fmus[role])) == []


def by_causality(md, causality):
    return [v.name for v in md.modelVariables if v.causality == causality]


def test_plant_variables_names_units_and_defaults(fmus):
    md = fmus["plant"][1]
    v = {x.name: x for x in md.modelVariables}
    assert md.coSimulation.modelIdentifier == "QuadrotorPlant"
    assert by_causality(md, "input") == list(INPUT_NAMES + FORCE_NAMES)
    assert by_causality(md, "output") == list(PLANT_OUTPUTS) == list(STATE_NAMES + ROTOR_NAMES)
    assert set(by_causality(md, "parameter")) == {
        *VEHICLE, "w_max", "rotor_limits", "tau_motor", "max_step",
        *(f"{n}_start" for n in STATE_NAMES), *(f"rotor_fraction{i}" for i in range(1, 5))}
    assert [v[n].unit for n in INPUT_NAMES] == list(INPUT_UNITS) == ["N", "N.m", "N.m", "N.m"]
    assert [v[n].unit for n in FORCE_NAMES] == [FORCE_UNIT] * 3
    assert [v[n].unit for n in STATE_NAMES] == list(STATE_UNITS)
    assert [v[f"{n}_start"].unit for n in STATE_NAMES] == list(STATE_UNITS)
    assert [v[n].unit for n in ROTOR_NAMES] == [ROTOR_UNIT] * 4 == ["rad/s"] * 4
    assert {n: v[n].unit for n in VEHICLE + ("w_max",)} == PARAMETER_UNITS
    assert v["tau_motor"].unit == "s" and v["max_step"].unit == "s"
    # Defaults: the vcca2015 preset, at rest at the origin, inputs at hover, no wind.
    for n in VEHICLE:
        assert float(v[n].start) == getattr(P, n), n
    assert float(v["w_max"].start) == P.max_rotor_speed          # exactly: the XML round-trips
    assert [float(v[n].start) for n in INPUT_NAMES] == hover_input(P).tolist()
    assert [float(v[n].start) for n in FORCE_NAMES] == [0.0] * 3
    assert all(float(v[f"{n}_start"].start) == 0.0 for n in STATE_NAMES)
    assert v["rotor_limits"].type == "Boolean" and v["rotor_limits"].start == "false"
    assert float(v["tau_motor"].start) == 0.0
    assert float(v["max_step"].start) == DEFAULT_MAX_STEP
    # Physical bounds.
    for n in ("b", "l", "d", "m", "Ix", "Iy", "Iz", "w_max", "tau_motor", "max_step"):
        assert float(v[n].min) == 0.0, n
    assert v["g"].min is None
    assert all(v[n].variability == "fixed" for n in by_causality(md, "parameter"))


def test_controller_variables_names_units_and_defaults(fmus):
    md = fmus["controller"][1]
    v = {x.name: x for x in md.modelVariables}
    assert md.coSimulation.modelIdentifier == "RHCController"
    derivatives = [f"{n}_ref_{d}" for d in ("dot", "ddot") for n in ("x", "y", "z", "psi")]
    assert by_causality(md, "input") == list(CONTROLLER_INPUTS) + derivatives == list(
        STATE_NAMES + REFERENCE_NAMES) + derivatives
    assert [v[n].unit for n in derivatives] == ["m/s", "m/s", "m/s", "rad/s",
                                                "m/s2", "m/s2", "m/s2", "rad/s2"]
    assert v["reference_derivatives"].start == "false"
    assert all(float(v[n].start) == 0.0 for n in derivatives)
    assert by_causality(md, "output") == list(CONTROLLER_OUTPUTS)
    q = [f"q{i}" for i in range(1, 13)]
    r = [f"r{i}" for i in range(1, 5)]
    additions = ["delta", "feedforward", "step_threshold", "observer_gain", "integral_gain",
                 "computation_delay", "thrust_floor", "limiter", "governor",
                 "governor_horizon", "governor_points", "step_rate_x", "step_rate_y",
                 "step_rate_z", "step_rate_psi"]
    assert set(by_causality(md, "parameter")) == {"linear_model", *q, *r, "rotor_limits", "w_max",
                                                  "literal", *VEHICLE, *additions,
                                                  "reference_derivatives", "tuned_weights",
                                                  *TUNING_NAMES, "tau_motor"}
    # The additions beyond the paper start off (docs section 12).
    assert [v[n].start for n in ("feedforward", "limiter", "governor")] == ["false"] * 3
    assert [float(v[n].start) for n in ("observer_gain", "integral_gain", "thrust_floor")] \
        == [0.0] * 3
    rates = ["step_rate_x", "step_rate_y", "step_rate_z", "step_rate_psi"]
    assert [(float(v[n].start), v[n].unit, float(v[n].min)) for n in rates] == \
        [(0.0, "1/s", 0.0)] * 4
    assert [v[n].unit for n in STATE_NAMES] == list(STATE_UNITS)
    assert [v[n].unit for n in REFERENCE_NAMES] == list(OUTPUT_UNITS) == ["m", "m", "m", "rad"]
    assert [v[n].unit for n in INPUT_NAMES] == list(INPUT_UNITS)
    assert [v[n].unit for n in ROTOR_NAMES] == ["rad/s"] * 4
    assert v["status"].type == v["held_steps"].type == "Integer"
    assert v["linear_model"].type == "Integer" and v["linear_model"].start == "1"
    assert (int(v["linear_model"].min), int(v["linear_model"].max)) == (1, 3)
    assert all(float(v[n].start) == 1.0 and v[n].unit == "1" for n in q + r)
    assert v["literal"].type == "Boolean" and v["literal"].start == "false"
    assert v["rotor_limits"].start == "false" and float(v["w_max"].start) == P.max_rotor_speed
    for n in VEHICLE:
        assert float(v[n].start) == getattr(P, n), n
        assert v[n].unit == PARAMETER_UNITS[n]
    assert all(s.name.lower() in v["status"].description.lower() for s in Status)


@pytest.mark.parametrize("role", ["plant", "controller"])
def test_model_description_is_complete(fmus, role):
    md = fmus[role][1]
    units = {u.name for u in md.unitDefinitions}
    assert md.description and len(md.description) > 40
    for var in md.modelVariables:
        assert var.description, f"{var.name} has no description"
        if var.type == "Real":
            assert var.unit in units, f"{var.name} has unit {var.unit!r}, not defined"
    de = md.defaultExperiment
    assert (float(de.startTime), float(de.stopTime), float(de.stepSize)) == (0.0, 20.0, 0.01)
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    assert [u.variable for u in md.outputs] == outputs
    assert all(u.dependencies == [] for u in md.outputs), "outputs have no direct feedthrough"
    assert [u.variable for u in md.initialUnknowns] == outputs
    cs = md.coSimulation
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert cs.canHandleVariableCommunicationStepSize and cs.needsExecutionTool
    assert not cs.canBeInstantiatedOnlyOncePerProcess


@pytest.mark.parametrize("role", ["plant", "controller"])
def test_documentation_describes_the_fmu_and_what_a_host_needs(built_fmus, fmus, role):
    with zipfile.ZipFile(built_fmus[role]) as zf:
        doc = zf.read("documentation/index.html").decode()
    equation = {"plant": "theta_ddot = (Iz - Ix)/Iy phi_dot   psi_dot + u3/Iy",
                "controller": "u = u_s - R^-1 B&#x27; L (x_k - x_s)"}[role]
    for needed in ("LD_PRELOAD", "numpy", "scipy", "Python 3", "What it computes", equation,
                   fmus[role][1].coSimulation.modelIdentifier):
        assert needed in doc, needed
    for var in fmus[role][1].modelVariables:
        assert f"<code>{var.name}</code>" in doc, var.name
        if var.unit:
            assert var.unit in doc


def test_bundles_are_self_contained_and_named_apart(built_fmus):
    packages = {}
    for role, path in built_fmus.items():
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
            slave = zf.read("resources/slavemodule.txt").decode().strip()
            slave_module = ast.parse(zf.read(f"resources/{slave}.py").decode())
        # The runtime executes this module again on every instantiation: it only
        # imports the slave class, and defines no class or function of its own.
        assert not [n for n in ast.walk(slave_module)
                    if isinstance(n, (ast.ClassDef, ast.FunctionDef, ast.Lambda))]
        tops = {n.split("/")[1] for n in names if n.startswith("resources/") and n.count("/") > 1}
        assert len(tops) == 1, tops       # one package of its own, no shared 'pythonfmu'
        (pkg,) = tops
        assert pkg.startswith("_quadfmu_") and pkg.endswith(slave.rsplit("_", 1)[1])
        modules = {Path(n).stem for n in names if n.startswith(f"resources/{pkg}/")
                   and n.count("/") == 2}
        assert {"plant" if role == "plant" else "controller", "slave_base",
                slave.rsplit("_", 1)[0]} <= modules
        assert not modules & {"cosim", "cli", "build", "plots", "scenarios"}, modules
        assert f"resources/{pkg}/_pythonfmu/fmi2slave.py" in names
        assert any(n.startswith("binaries/linux64/") for n in names)
        packages[role] = pkg
    assert packages["plant"] != packages["controller"]


def test_fmus_stale(built_fmus, tmp_path):
    assert stale(tmp_path, "python")
    for path in built_fmus.values():
        shutil.copy(path, tmp_path)
    future = 4102444800  # 2100-01-01
    for path in tmp_path.glob("*.fmu"):
        os.utime(path, (future, future))
    assert not stale(tmp_path, "python")
    os.utime(tmp_path / "RHCController.fmu", (0, 0))
    assert stale(tmp_path, "python")
    (tmp_path / "RHCController.fmu").unlink()
    assert stale(tmp_path, "python")
    assert [s.model_identifier for s in FMUS] == ["QuadrotorPlant", "RHCController"]


def test_the_fmus_identities_are_defined_once(tmp_path):
    """The model identifiers name the pythonfmu slave classes, the archives of both
    kinds and the SSP's components."""
    from quad_fmu.fmi.slaves.quadrotor_plant import QuadrotorPlant
    from quad_fmu.fmi.slaves.rhc_controller import RHCController
    from quad_fmu.fmi.slaves.variables import MODEL_IDENTIFIERS
    from quad_fmu.fmi.ssp import QUADROTOR_COMPONENTS
    assert MODEL_IDENTIFIERS == {"plant": QuadrotorPlant.__name__,
                                 "controller": RHCController.__name__}
    assert QUADROTOR_COMPONENTS == MODEL_IDENTIFIERS
    assert fmu_paths(tmp_path, "python") == {"plant": tmp_path / "QuadrotorPlant.fmu",
                                             "controller": tmp_path / "RHCController.fmu"}
    assert fmu_paths(tmp_path, "native")["controller"] == (tmp_path / "native"
                                                           / "RHCController.fmu")


# --- the plant -----------------------------------------------------------------------------

def test_plant_hover_stays_at_hover(fmus):
    with running(fmus["plant"]) as p:
        assert np.array_equal(p.get(INPUT_NAMES), hover_input(P)), "default inputs: hover"
        np.testing.assert_allclose(p.get(ROTOR_NAMES), P.hover_speed, rtol=1e-14)
        for k in range(200):
            p.step(k * DELTA, DELTA)
        x = p.get(STATE_NAMES)
        assert np.max(np.abs(x)) < 1e-12, f"drifted from hover: {x}"
        np.testing.assert_allclose(p.get(ROTOR_NAMES), P.hover_speed, rtol=1e-14)


def test_plant_u2_step_moves_the_vehicle_as_quad_fmu_says(fmus):
    plant = Plant(P)
    u = hover_input(P) + np.array([0.0, 1e-3, 0.0, 0.0])
    with running(fmus["plant"]) as p:
        p.set(u2=1e-3)
        for k in range(100):
            p.step(k * DELTA, DELTA)
            plant.set_input(u, np.zeros(3))
            plant.advance(DELTA)
            assert np.array_equal(p.get(STATE_NAMES), plant.x), f"step {k}"
            assert np.array_equal(p.get(ROTOR_NAMES), plant.rotor_speeds), f"step {k}"
        x = p.get(STATE_NAMES)
        w = p.get(ROTOR_NAMES)
    # A positive roll torque rolls the vehicle right and pushes it towards -y.
    assert x[State.phi_dot] == pytest.approx(1e-3 / P.Ix * 1.0, rel=1e-12)
    assert x[State.phi] == pytest.approx(0.5 * 1e-3 / P.Ix, rel=1e-9)
    assert x[State.y] < -1e-3 and x[State.y_dot] < 0.0
    assert x[State.x] == x[State.theta] == x[State.psi] == 0.0
    assert w[1] < P.hover_speed < w[3], "u2 = b l (w4^2 - w2^2)"


@pytest.mark.parametrize("h", [0.0, 1e-4, 0.0137, 0.25, 1.0])
def test_plant_accepts_any_step_size(fmus, h):
    u = hover_input(P) + np.array([0.01, 1e-4, -2e-4, 1e-5])
    plant = Plant(P)
    with running(fmus["plant"]) as p:
        p.set_reals(INPUT_NAMES, u)
        for k in range(3):
            p.step(k * h, h)
            plant.set_input(u, np.zeros(3))
            plant.advance(h)
        assert np.array_equal(p.get(STATE_NAMES), plant.x)
        if h == 0.0:
            assert np.array_equal(p.get(STATE_NAMES), np.zeros(12))


@pytest.mark.parametrize("h", [-0.01, math.nan, math.inf])
def test_plant_refuses_a_bad_step_size(fmus, h):
    with running(fmus["plant"]) as p:
        with pytest.raises(FMICallException) as info:
            p.step(0.0, h)
        assert info.value.status == FMI_DISCARD
        assert any("step size must be finite and >= 0" in m for m in p.errors()), p.messages
        p.step(0.0, DELTA)                  # the instance goes on


def test_plant_rotor_limits_clip(fmus):
    u = np.array([10 * P.hover_thrust, 0.0, 0.0, 0.0])
    with running(fmus["plant"], rotor_limits=True) as p:
        p.set_reals(INPUT_NAMES, u)
        p.step(0.0, DELTA)
        np.testing.assert_allclose(p.get(ROTOR_NAMES), P.max_rotor_speed, rtol=1e-15)
        # The airframe feels what rotors at w_max give, not the 10 m g commanded.
        plant = Plant(P, Actuator(P, rotor_limits=True))
        plant.set_input(u, np.zeros(3))
        plant.advance(DELTA)
        assert np.array_equal(p.get(STATE_NAMES), plant.x)
        z_ddot = 4 * P.b * P.max_rotor_speed ** 2 / P.m - P.g
        assert p.get(["z_dot"])[0] == pytest.approx(z_ddot * DELTA, rel=1e-9)
        # A yaw torque beyond what the rotors give: negative squares clip to 0.
        u1, u4 = P.hover_thrust, -0.02
        p.set_reals(INPUT_NAMES, [u1, 0.0, 0.0, u4])
        p.step(DELTA, DELTA)
        w = p.get(ROTOR_NAMES)
        assert w[0] == 0.0 and w[2] == 0.0, w
        assert w[1] == w[3] == pytest.approx(math.sqrt((u1 / P.b - u4 / P.d) / 4), rel=1e-12)
    with running(fmus["plant"]) as p:          # ideal actuator: no clipping
        p.set_reals(INPUT_NAMES, u)
        p.step(0.0, DELTA)
        assert np.all(p.get(ROTOR_NAMES) > P.max_rotor_speed)


def test_plant_motor_lag(fmus):
    u = np.array([2 * P.hover_thrust, 0.0, 0.0, 0.0])
    plant = Plant(P, Actuator(P, rotor_limits=True, tau_motor=0.05))
    with running(fmus["plant"], rotor_limits=True, tau_motor=0.05) as p:
        p.set_reals(INPUT_NAMES, u)
        for k in range(20):
            p.step(k * DELTA, DELTA)
            plant.set_input(u, np.zeros(3))
            plant.advance(DELTA)
            assert np.array_equal(p.get(STATE_NAMES + ROTOR_NAMES),
                                  np.concatenate([plant.x, plant.rotor_speeds]))
        w = p.get(ROTOR_NAMES)
    target = math.sqrt(2) * P.hover_speed
    assert P.hover_speed < w[0] < target
    assert w[0] == pytest.approx(target + (P.hover_speed - target) * math.exp(-0.2 / 0.05))


def test_plant_external_force_and_initial_state(fmus):
    x0 = np.linspace(-0.3, 0.3, 12)
    starts = {f"{n}_start": float(v) for n, v in zip(STATE_NAMES, x0)}
    plant = Plant(P, x0=x0)
    with running(fmus["plant"], **starts) as p:
        assert np.array_equal(p.get(STATE_NAMES), x0), "outputs before the first step: x0"
        p.set(Fx_ext=0.1, Fz_ext=-0.05)
        for k in range(10):
            p.step(k * DELTA, DELTA)
            plant.set_input(hover_input(P), np.array([0.1, 0.0, -0.05]))
            plant.advance(DELTA)
        assert np.array_equal(p.get(STATE_NAMES), plant.x)


def test_plant_accuracy_against_dop853_over_the_fig3_inputs(fmus, fig3):
    """The input sequence of the closed-loop Fig. 3 run, replayed through the plant FMU,
    against scipy's DOP853 (rtol 1e-10) over each held period: within 1e-6 m / rad."""
    sc, rows = fig3
    U = columns(rows, INPUT_NAMES)
    n = len(rows) - 1
    assert n == 2000
    x_ref = np.zeros(12)
    worst = 0.0
    with running(fmus["plant"]) as p:
        for k in range(n):
            u = U[k]
            p.set_reals(INPUT_NAMES, u)
            p.step(k * DELTA, DELTA)
            sol = solve_ivp(lambda t, y: f(y, u, P), (0.0, DELTA), x_ref, method="DOP853",
                            rtol=1e-10, atol=1e-12)
            x_ref = sol.y[:, -1]
            err = np.abs(p.get(STATE_NAMES) - x_ref)
            worst = max(worst, float(err[[State.x, State.y, State.z, State.phi, State.theta,
                                          State.psi]].max()))
    assert np.abs(x_ref[[State.x, State.y, State.z]]).max() > 0.5, "the run moved"
    assert worst <= 1e-6, f"max position/angle error {worst:.3g} with max_step " \
                          f"{DEFAULT_MAX_STEP}"


# --- the controller ------------------------------------------------------------------------

def test_controller_outputs_the_hover_input_before_the_first_step_and_at_hover(fmus):
    with running(fmus["controller"]) as c:
        assert np.array_equal(c.get(INPUT_NAMES), hover_input(P))
        np.testing.assert_allclose(c.get(ROTOR_NAMES), P.hover_speed, rtol=1e-14)
        assert c.get_int(["status", "held_steps"]) == [0, 0]
        for k in range(5):
            c.step(k * DELTA, DELTA)
        np.testing.assert_allclose(c.get(INPUT_NAMES), hover_input(P), rtol=0, atol=1e-12)
        assert c.get_int(["status", "held_steps"]) == [Status.OK, 0]
    with running(fmus["controller"], m=0.06) as c:
        assert c.get(["u1"])[0] == 0.06 * P.g


@pytest.mark.parametrize("model,n", [(1, 500), (3, 200)])
def test_controller_matches_quad_fmu_step_for_step(fmus, fig3, model, n):
    sc, rows = fig3
    X = columns(rows, STATE_NAMES)
    R = columns(rows, REFERENCE_NAMES)
    name = {1: "BL1", 3: "SDC"}[model]
    ref = RecedingHorizonController(P, name, np.ones(12), np.ones(4))
    with running(fmus["controller"], linear_model=model) as c:
        for k in range(n):
            c.set_reals(STATE_NAMES + REFERENCE_NAMES, np.concatenate([X[k], R[k]]))
            c.step(k * DELTA, DELTA)
            step = ref.step(X[k], R[k])
            assert np.array_equal(c.get(INPUT_NAMES), step.u), f"{name} step {k}"
            assert np.array_equal(c.get(ROTOR_NAMES), step.w), f"{name} step {k}"
            assert c.get_int(["status", "held_steps"]) == [int(step.status),
                                                          ref.diagnostics.held]


def test_controller_bl2_holds_and_counts_held_steps(fmus):
    with running(fmus["controller"], linear_model=2) as c:
        c.set(x_ref=1.0)
        for k in range(10):
            c.step(k * DELTA, DELTA)
            assert c.get_int(["status", "held_steps"]) == [Status.SINGULAR_F_HELD, k + 1]
        assert np.array_equal(c.get(INPUT_NAMES), hover_input(P))


def test_closed_loop_through_both_fmus_reproduces_quad_fmu(fmus, fig3):
    sc, rows = fig3
    n = 300
    with running(fmus["plant"], "plant") as p, running(fmus["controller"], "ctrl") as c:
        got = jacobi(p, c, sc.ref, n)
    want = np.column_stack([columns(rows, STATE_NAMES), columns(rows, INPUT_NAMES)])[:n]
    assert np.array_equal(got, want)


# --- bad input -----------------------------------------------------------------------------

@pytest.mark.parametrize("role,name,value", [
    ("plant", "u2", math.nan), ("plant", "Fy_ext", math.inf), ("plant", "u1", -math.inf),
    ("controller", "theta", math.nan), ("controller", "z_ref", math.inf),
])
def test_non_finite_input_refuses_the_step_naming_it(fmus, role, name, value):
    with running(fmus[role]) as s:
        s.step(0.0, DELTA)
        before = s.get(s.real_outputs)
        s.set(**{name: value})
        with pytest.raises(FMICallException) as info:
            s.step(DELTA, DELTA)
        # pythonfmu's runtime reports a refused step as fmi2Discard.
        assert info.value.function == "fmi2DoStep" and info.value.status == FMI_DISCARD
        assert any(m.startswith(f"input {name} must be finite") for m in s.errors()), \
            s.messages
        assert np.array_equal(s.get(s.real_outputs), before), "a refused step changes nothing"
        s.set(**{name: 0.0})
        s.step(DELTA, DELTA)                       # and the instance goes on


@pytest.mark.parametrize("role,parameters,message", [
    ("plant", {"m": -1.0}, "m must be positive, got -1.0"),
    ("plant", {"m": 0.0}, "m must be positive, got 0.0"),
    ("plant", {"Iz": math.nan}, "Iz must be finite"),
    ("plant", {"w_max": 100.0}, "w_max must exceed the hover rotor speed"),
    ("plant", {"tau_motor": -0.1}, "tau_motor must be finite and >= 0"),
    ("plant", {"max_step": 0.0}, "max_step must be positive"),
    ("plant", {"z_start": math.nan}, "z_start must be finite"),
    ("controller", {"m": -1.0}, "m must be positive, got -1.0"),
    ("controller", {"linear_model": 7}, "linear_model must be"),
    ("controller", {"q3": 0.0}, "q3 must be positive"),
    ("controller", {"r2": -1.0}, "r2 must be positive"),
    ("controller", {"linear_model": 3, "literal": True}, "literal applies to model BL1 only"),
    # 2**31 - 1 points: a step of minutes (a stalled host), refused
    ("controller", {"governor": True, "governor_points": 2 ** 31 - 1},
     "governor_points must be"),
])
def test_invalid_parameter_fails_initialization_naming_it(fmus, role, parameters, message):
    s = Slave(fmus[role], "bad")
    s.fmu.setupExperiment(startTime=0.0)
    s.fmu.enterInitializationMode()
    s.set(**parameters)
    with pytest.raises(FMICallException) as info:
        s.fmu.exitInitializationMode()
    assert info.value.status >= FMI_ERROR
    assert any(message in m for m in s.errors()), s.messages
    with pytest.raises(FMICallException):           # no step without an initialization
        s.step(0.0, DELTA)
    assert any("before a successful initialization" in m for m in s.errors())
    s.close()                                       # terminate and free still work
    gc.collect()
    with running(fmus[role]) as ok:                 # and the process is sound
        ok.step(0.0, DELTA)
        assert np.all(np.isfinite(ok.get(ok.real_outputs)))


STRESS = textwrap.dedent('''
    """Failed calls, then terminate, reset and free, many times, under Python's debug allocator."""
    import gc, sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    path = sys.argv[1]
    md = read_model_description(path)
    unzipdir = extract(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    for i in range(20):
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=f"i{i}")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal([vr["m"]], [-1.0])
        for call in (fmu.exitInitializationMode, lambda: fmu.getReal([vr["rotor_limits"]])):
            try:
                call()
                sys.exit("a failing call succeeded")
            except Exception:
                pass
        fmu.terminate()
        if i % 2:
            fmu.reset()
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            fmu.doStep(0.0, 0.01)
        fmu.freeInstance()
        gc.collect()
    print("sound")
''')


@pytest.mark.parametrize("role", ["plant", "controller"])
def test_failed_calls_leave_the_process_sound(built_fmus, tmp_path, role):
    """pythonfmu's runtime releases Python objects once too often when a call fails;
    the slaves make up for it, so terminate, reset and free after a failure are safe."""
    script = tmp_path / "stress.py"
    script.write_text(STRESS)
    proc = subprocess.run([sys.executable, "-X", "dev", str(script), str(built_fmus[role])],
                          capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONMALLOC": "debug"})
    assert proc.returncode == 0 and proc.stdout.strip() == "sound", proc.stderr[-2000:]


EXIT = textwrap.dedent('''
    """Use both FMUs and exit normally."""
    import sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    for path in sys.argv[1:]:
        md = read_model_description(path)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="i")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.doStep(0.0, 0.01)
        fmu.terminate()
        fmu.freeInstance()
    print("done")
''')


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="needs valgrind")
def test_process_exit_after_using_the_fmus_is_clean(built_fmus, tmp_path):
    """pythonfmu 0.7.0's runtime reads freed memory in its library destructor at exit
    (pythonfmu issue 229) unless the slaves release it from Python's atexit first."""
    script = tmp_path / "exit.py"
    script.write_text(EXIT)
    log = tmp_path / "valgrind.log"
    proc = subprocess.run(["valgrind", f"--log-file={log}", sys.executable, str(script),
                           str(built_fmus["plant"]), str(built_fmus["controller"])],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0 and proc.stdout.strip() == "done", proc.stderr[-2000:]
    text = "\n".join(log.read_text().splitlines())
    errors = [b for b in re.split(r"\n==\d+== \n", text) if "/binaries/linux64/" in b
              and ("Invalid" in b or "uninitialised" in b)]
    assert not errors, errors[0]


@pytest.mark.parametrize("role", ["plant", "controller"])
def test_a_bad_value_reference_type_or_causality_is_refused_naming_it(either_fmus, role):
    """Both kinds: a value reference no variable has, a variable read as another type,
    an output set: the call fails (fmi2Error native, fmi2Fatal from pythonfmu's
    runtime) with a message naming the reference or the variable."""
    with FmuInstance(either_fmus[role], instance_name="i", keep_messages=None) as fmu:
        fmu.initialize(0.0, {})
        real_output = next(n for n in fmu.outputs if fmu.vars[n].type == "Real")
        real_vr = fmu.vars[real_output].valueReference
        cases = [(fmu.fmu.setReal, ([99999], [1.0]), "no variable has value reference 99999"),
                 (fmu.fmu.getReal, ([99999],), "no variable has value reference 99999"),
                 (fmu.fmu.getInteger, ([real_vr],),
                  f"variable {real_output} (value reference {real_vr}) is Real, not Integer"),
                 (fmu.fmu.setBoolean, ([real_vr], [True]),
                  f"variable {real_output} (value reference {real_vr}) is Real, not Boolean"),
                 (fmu.fmu.setReal, ([real_vr], [1.0]),
                  f"{real_output} is an output and cannot be set")]
        for call, args, text in cases:
            mark = fmu.logged
            with pytest.raises(FMICallException) as info:
                call(*args)
            assert info.value.status >= 3, (call.__name__, info.value.status)
            assert text in fmu.messages_since(mark), (call.__name__, fmu.messages_since(mark))


def test_a_state_of_the_other_fmu_is_refused(either_fmus):
    """fmi2SetFMUstate (and, native, fmi2SerializeFMUstate, fmi2FreeFMUstate, and
    fmi2GetFMUstate and fmi2DeSerializeFMUstate asked to overwrite it) with a state the
    other FMU made: refused with a message saying so, not read, written or freed as
    this FMU's memory. Native, both instances then go on with their own states."""
    native = "native" in str(either_fmus["plant"])
    with FmuInstance(either_fmus["plant"], instance_name="p", keep_messages=None) as p, \
            FmuInstance(either_fmus["controller"], instance_name="c", keep_messages=None) as c:
        p.initialize(0.0, {})
        c.initialize(0.0, {})
        states = {"plant": p.fmu.getFMUstate(), "controller": c.fmu.getFMUstate()}
        blobs = {"plant": p.fmu.serializeFMUstate(states["plant"]),
                 "controller": c.fmu.serializeFMUstate(states["controller"])}
        for target, other, model in ((c, "plant", "RHCController"),
                                     (p, "controller", "QuadrotorPlant")):
            mark = target.logged
            with pytest.raises(FMICallException) as info:
                target.fmu.setFMUstate(states[other])
            assert info.value.status >= 3
            assert f"not a state of {model}" in target.messages_since(mark)
            with pytest.raises(FMICallException):     # from the other's serialized bytes
                target.fmu.setFMUstate(target.fmu.deSerializeFMUstate(blobs[other]))
            if native:
                with pytest.raises(FMICallException):
                    target.fmu.serializeFMUstate(states[other])
                # The other's state to overwrite (smaller for the plant's): refused, and
                # left as it was (its own FMU restores it below).
                mine = target.fmu.getFMUstate()
                own = target.fmu.serializeFMUstate(mine)
                target.fmu.freeFMUstate(mine)
                mark = target.logged
                with pytest.raises(FMICallException):
                    target.fmu.fmi2GetFMUstate(target.fmu.component, byref(states[other]))
                with pytest.raises(FMICallException):
                    target.fmu.deSerializeFMUstate(own, state=states[other])
                with pytest.raises(FMICallException):
                    target.fmu.freeFMUstate(states[other])
                text = target.messages_since(mark)
                assert text.count(f"the state to overwrite is not a state of {model}") == 2
                assert f"the state to free is not a state of {model}" in text
        if native:
            c.fmu.setFMUstate(states["controller"])
            p.fmu.setFMUstate(states["plant"])
            p.set(u2=1e-3)
            p.step(0.0, 0.01)
            assert p.get(["phi_dot"])[0] == pytest.approx(1e-3 / P.Ix * 0.01, rel=1e-12)
        p.fmu.freeFMUstate(states["plant"])
        c.fmu.freeFMUstate(states["controller"])


def test_a_damaged_serialized_state_is_refused_and_changes_nothing(either_fmus):
    """A serialized state (plant with lag and limits; controller with every addition)
    with any one byte flipped, cut short, one byte long, or random bytes of its length:
    each is refused by fmi2DeSerializeFMUstate or fmi2SetFMUstate with a message, none
    is restored (a native state is those bytes as memory: a changed array size once
    crashed the host), and the instance then restores the undamaged bytes and continues
    bit for bit. Bytes that match their checksum are refused too where their state is
    unsound (native: a Riccati solver of another order; pythonfmu: a mass of -1, which
    leaves the instance's values as they were). A native held-steps count past
    2^31 - 1 reads as 2^31 - 1 (the cast would be undefined). In a process of its own
    (tests/helpers/native/damaged_states.py)."""
    script = Path(__file__).resolve().parents[1] / "helpers" / "native" / "damaged_states.py"
    proc = subprocess.run([sys.executable, str(script), str(either_fmus["plant"]),
                           str(either_fmus["controller"])],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    for role, got in out.items():
        assert got["restored"] == 0, (role, got["restored"], got["bytes"])
        assert got["undamaged_refused"] is None, (role, got["undamaged_refused"])
        assert got["continues"], role
        assert got["mass_kept"], role
        if got["native"] and role == "controller":      # an int past 2^31 - 1, saturated
            assert got["held_steps_3e9_reads"] == 2 ** 31 - 1
        kinds = got["messages"]
        forged = set() if got["native"] and role == "plant" else {"forged"}
        assert set(kinds) == {"flipped byte", "one byte short", "half", "empty",
                              "one byte too many", "random"} | forged, (role, kinds)
        if forged:          # the checksum matches: the state's own check refuses it
            assert ("Riccati solver has n = 100000" if got["native"]
                    else "cannot restore the FMU state: m must be positive") \
                in kinds["forged"][0], kinds["forged"]
        for kind, messages in kinds.items():
            if kind != "forged":
                assert all("serialized state" in m for m in messages), (role, kind, messages)
        # A flipped byte past the header is caught by the checksum, and said so.
        assert any("checksum does not match" in m for m in kinds["flipped byte"]), \
            (role, kinds["flipped byte"])


def test_libcosim_flies_the_fmus_as_the_library_does(either_fmus):
    """libcosim, the Open Simulation Platform's C++ co-simulation library (through
    libcosimpy), a master outside this project: both FMUs as its slaves, the loop's
    connections made with its API, the references set before each 10 ms step by its
    override manipulator. The vcca2015-fig3 flight equals the library's within 1e-9
    (libcosim passes the controller's initial output to the plant before the first
    step, as the built-in master does)."""
    pytest.importorskip("libcosimpy")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    sc = scenario("vcca2015-fig3")
    execution = CosimExecution.from_step_size(step_size=round(sc.delta * 1e9))   # ns
    plant = execution.add_local_slave(CosimLocalSlave(fmu_path=str(either_fmus["plant"]),
                                                      instance_name="plant"))
    ctrl = execution.add_local_slave(CosimLocalSlave(fmu_path=str(either_fmus["controller"]),
                                                     instance_name="controller"))
    refs = {i: {v.name.decode(): v.reference for v in execution.slave_variables(i)}
            for i in (plant, ctrl)}
    for name in STATE_NAMES:
        assert execution.connect_real_variables(plant, refs[plant][name],
                                                ctrl, refs[ctrl][name]) == 0
    for name in INPUT_NAMES:
        assert execution.connect_real_variables(ctrl, refs[ctrl][name],
                                                plant, refs[plant][name]) == 0
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    override = CosimManipulator.create_override()
    execution.add_manipulator(override)
    rows = []
    for k in range(round(sc.stop / sc.delta)):
        override.slave_real_values(ctrl, [refs[ctrl][n] for n in REFERENCE_NAMES],
                                   [float(v) for v in sc.ref(k * sc.delta)])
        assert execution.step(1)
        rows.append(observer.last_real_values(plant, [refs[plant][n] for n in STATE_NAMES])
                    + observer.last_real_values(ctrl, [refs[ctrl][n] for n in INPUT_NAMES]))
    got = np.array(rows)
    lib = sc.simulate()
    want = np.column_stack([lib[n] for n in STATE_NAMES + INPUT_NAMES])[1:]
    assert got.shape == want.shape == (2000, 16)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    assert min(np.ptp(got[:, 0]), np.ptp(got[:, 2]), np.ptp(got[:, 4])) > 0.99


def test_parameters_are_fixed_after_initialization(fmus):
    with running(fmus["plant"]) as p:
        p.set(m=1.0)
        assert any("m is fixed after initialization" in m for s, m in p.messages)
        assert p.get(["m"])[0] == P.m
        for k in range(50):
            p.step(k * DELTA, DELTA)
        assert np.max(np.abs(p.get(STATE_NAMES))) < 1e-12, "still the 0.05 kg vehicle"


# --- reset, state, instances ---------------------------------------------------------------

def test_reset_returns_to_the_initial_state(fmus, fig3):
    sc, rows = fig3
    X, R = columns(rows, STATE_NAMES), columns(rows, REFERENCE_NAMES)
    with running(fmus["plant"]) as p, running(fmus["controller"]) as c:
        initial = p.get(p.real_outputs), c.get(c.real_outputs)

        def run():
            out = []
            for k in range(60):
                p.set(u2=1e-3)
                c.set_reals(STATE_NAMES + REFERENCE_NAMES, np.concatenate([X[k], R[k]]))
                p.step(k * DELTA, DELTA)
                c.step(k * DELTA, DELTA)
                out.append(np.concatenate([p.get(p.real_outputs), c.get(c.real_outputs)]))
            return np.array(out)

        first = run()
        p.fmu.reset()
        c.fmu.reset()
        assert p.get(["m"])[0] == P.m and p.get(["u2"])[0] == 0.0, "back to the defaults"
        p.initialize()
        c.initialize()
        assert np.array_equal(p.get(p.real_outputs), initial[0])
        assert np.array_equal(c.get(c.real_outputs), initial[1])
        assert c.get_int(["status", "held_steps"]) == [0, 0]
        assert np.array_equal(run(), first)


def test_fmu_state_restored_at_5_s_continues_bit_for_bit(fmus, fig3):
    sc, rows = fig3
    with running(fmus["plant"], "plant") as p, running(fmus["controller"], "ctrl") as c:
        head = jacobi(p, c, sc.ref, 500)
        states = p.fmu.getFMUstate(), c.fmu.getFMUstate()
        serialized = [p.fmu.serializeFMUstate(states[0]), c.fmu.serializeFMUstate(states[1])]
        tail = jacobi(p, c, sc.ref, 500, t0=5.0)
        p.fmu.setFMUstate(states[0])
        c.fmu.setFMUstate(states[1])
        again = jacobi(p, c, sc.ref, 500, t0=5.0)
        assert np.array_equal(again, tail), "restored at 5 s"
        restored = p.fmu.deSerializeFMUstate(serialized[0]), \
            c.fmu.deSerializeFMUstate(serialized[1])
        p.fmu.setFMUstate(restored[0])
        c.fmu.setFMUstate(restored[1])
        assert np.array_equal(jacobi(p, c, sc.ref, 500, t0=5.0), tail), "deserialized"
        for fmu, state in zip((p.fmu, c.fmu), states + restored):
            fmu.freeFMUstate(state)
    want = np.column_stack([columns(rows, STATE_NAMES), columns(rows, INPUT_NAMES)])
    assert np.array_equal(np.vstack([head, tail]), want[:1000])
    assert np.abs(tail[:, [State.x, State.y, State.z]]).max() > 0.5, "the vehicle moved"


def test_two_instances_are_independent(fmus, fig3):
    plants = [Plant(P), Plant(P)]
    torques = [1e-3, -2e-3]
    sc, rows = fig3
    X, R = columns(rows, STATE_NAMES), columns(rows, REFERENCE_NAMES)
    refs = [RecedingHorizonController(P, "BL1", 1.0, 1.0),
            RecedingHorizonController(P, "SDC", 1.0, 1.0)]
    with running(fmus["plant"], "a") as a, running(fmus["plant"], "b") as b, \
            running(fmus["controller"], "c1", linear_model=1) as c1, \
            running(fmus["controller"], "c3", linear_model=3) as c3:
        for s, torque in zip((a, b), torques):
            s.set(u2=torque)
        for k in range(50):
            for s, plant, torque in zip((a, b), plants, torques):
                s.step(k * DELTA, DELTA)
                plant.set_input(hover_input(P) + [0.0, torque, 0.0, 0.0], np.zeros(3))
                plant.advance(DELTA)
            j = 300 + k                        # where the vehicle is on its way
            for c, ref in zip((c1, c3), refs):
                c.set_reals(STATE_NAMES + REFERENCE_NAMES, np.concatenate([X[j], R[j]]))
                c.step(k * DELTA, DELTA)
                assert np.array_equal(c.get(INPUT_NAMES), ref.step(X[j], R[j]).u)
        assert np.array_equal(a.get(STATE_NAMES), plants[0].x)
        assert np.array_equal(b.get(STATE_NAMES), plants[1].x)
        assert not np.array_equal(c1.get(INPUT_NAMES), c3.get(INPUT_NAMES))


def test_each_fmu_runs_its_bundled_code_beside_the_host_quad_fmu(fmus, fig3, monkeypatch):
    """This process imports quad_fmu; both FMUs loaded in it run their own copies."""
    import quad_fmu
    import quad_fmu.controller
    import quad_fmu.dynamics
    import quad_fmu.plant

    sc, rows = fig3

    def broken(*args, **kwargs):
        raise RuntimeError("the host's quad_fmu was used")

    monkeypatch.setattr(quad_fmu.dynamics, "f", broken)
    monkeypatch.setattr(quad_fmu.dynamics, "rates", broken)
    monkeypatch.setattr(quad_fmu.plant, "rates", broken)
    monkeypatch.setattr(quad_fmu.controller.RecedingHorizonController, "step", broken)
    with running(fmus["plant"], "plant") as p, running(fmus["controller"], "ctrl") as c:
        got = jacobi(p, c, sc.ref, 100)
        for s, library in ((p, "plant"), (c, "controller")):
            # The slave module and its package are named after the build: another
            # extraction of the same FMU file may have imported them first.
            slave = (Path(s.unzipdir) / "resources" / "slavemodule.txt").read_text().strip()
            cls = getattr(sys.modules[slave], s.md.coSimulation.modelIdentifier)
            package = cls.__module__.split(".", 1)[0]
            assert cls.__module__ == f"{package}.{slave.rsplit('_', 1)[0]}"
            bundled = sys.modules[f"{package}.{library}"]
            assert Path(bundled.__file__).parts[-3:] == ("resources", package, f"{library}.py")
            assert bundled is not getattr(quad_fmu, library)
    want = np.column_stack([columns(rows, STATE_NAMES), columns(rows, INPUT_NAMES)])[:100]
    assert np.array_equal(got, want)


# --- self-contained: a fresh virtual environment --------------------------------------------

RUNNER = textwrap.dedent('''
    """Load both FMUs with FMPy and run the closed loop (Jacobi) on given references."""
    import importlib, importlib.util, json, sys

    args = json.load(open(sys.argv[1]))
    if args["fake"]:
        sys.path.insert(0, args["fake"])
        for name in args["fake_modules"]:
            importlib.import_module(name)
    else:
        for name in ("quad_fmu", "pythonfmu"):
            assert importlib.util.find_spec(name) is None, f"{name} is importable"

    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    def load(path, name):
        md = read_model_description(path)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        fmu.instantiate(loggingOn=True)
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        return fmu, {v.name: v.valueReference for v in md.modelVariables}

    plant, pv = load(args["plant"], "plant")
    ctrl, cv = load(args["controller"], "ctrl")
    states, inputs = args["states"], args["inputs"]
    x_vr, u_vr = [pv[n] for n in states], [cv[n] for n in inputs]
    rows = []
    for k, ref in enumerate(args["refs"]):
        t = k * args["delta"]
        x, u = plant.getReal(x_vr), ctrl.getReal(u_vr)
        rows.append(x + u)
        plant.setReal([pv[n] for n in inputs], u)
        ctrl.setReal([cv[n] for n in states + args["references"]], x + ref)
        plant.doStep(t, args["delta"])
        ctrl.doStep(t, args["delta"])
    for fmu in (plant, ctrl):
        fmu.terminate()
        fmu.freeInstance()
    fake = sys.modules.get("quad_fmu")
    print(json.dumps({"rows": rows, "fake_version": getattr(fake, "__version__", None),
                      "bundled": sorted(n for n in sys.modules if n.startswith("_quadfmu_"))}))
''')

FAKE_MODULES = ("quad_fmu", "quad_fmu.plant", "quad_fmu.controller", "quad_fmu.dynamics",
                "quad_fmu.names", "quad_fmu.params", "quad_fmu.errors", "quad_fmu.checks",
                "quad_fmu.linear_models", "quad_fmu.riccati", "pythonfmu", "pythonfmu.enums",
                "pythonfmu.fmi2slave", "pythonfmu.variables", "slave_base")


@pytest.fixture(scope="module")
def fresh_python(tmp_path_factory):
    """A new virtual environment with numpy, scipy and fmpy only."""
    venv = tmp_path_factory.mktemp("fresh-venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install",
                    "--quiet", "--disable-pip-version-check", "numpy", "scipy", "fmpy"],
                   check=True, capture_output=True)
    return python


def run_fresh(python, built_fmus, fig3, tmp_path, n, fake=None):
    sc, rows = fig3
    args = {"plant": str(built_fmus["plant"]), "controller": str(built_fmus["controller"]),
            "states": list(STATE_NAMES), "inputs": list(INPUT_NAMES),
            "references": list(REFERENCE_NAMES), "delta": DELTA,
            "refs": columns(rows, REFERENCE_NAMES)[:n].tolist(),
            "fake": str(fake) if fake else None, "fake_modules": list(FAKE_MODULES)}
    (tmp_path / "args.json").write_text(json.dumps(args))
    (tmp_path / "runner.py").write_text(RUNNER)
    proc = subprocess.run([str(python), "-I", str(tmp_path / "runner.py"),
                           str(tmp_path / "args.json")],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    want = np.column_stack([columns(rows, STATE_NAMES), columns(rows, INPUT_NAMES)])[:n]
    assert np.array_equal(np.array(out["rows"]), want), "the fresh run differs from quad_fmu"
    return out


def test_fmus_run_in_a_fresh_venv_without_quad_fmu_or_pythonfmu(fresh_python, built_fmus,
                                                                 fig3, tmp_path):
    out = run_fresh(fresh_python, built_fmus, fig3, tmp_path, 200)
    assert any(n.startswith("_quadfmu_plant_") for n in out["bundled"])
    assert any(n.startswith("_quadfmu_rhc_") for n in out["bundled"])


def test_fmus_run_their_own_code_beside_another_quad_fmu_and_pythonfmu(fresh_python,
                                                                       built_fmus, fig3,
                                                                       tmp_path):
    fake = tmp_path / "fake"
    poison = ('__version__ = "0.0.0+other"\n'
              'def __getattr__(name):\n'
              '    raise RuntimeError(f"{__name__}.{name} of the host was used")\n')
    for name in FAKE_MODULES:
        parts = name.split(".")
        if len(parts) == 1 and name != "slave_base":
            path = fake / name / "__init__.py"
        else:
            path = fake.joinpath(*parts).with_suffix(".py")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(poison)
    out = run_fresh(fresh_python, built_fmus, fig3, tmp_path, 100, fake=fake)
    assert out["fake_version"] == "0.0.0+other"
