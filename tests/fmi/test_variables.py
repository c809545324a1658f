"""Unit tier: the one table of FMU variables, and what is derived from it.

The table (``quad_fmu.fmi.slaves.variables``) imports only the library, so it is
tested here without FMI; the build checks that the bundled slaves declare
exactly it (``quad_fmu.fmi.model_description``), the integration tier that the
built FMUs carry it.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from quad_fmu.errors import ParameterError
from quad_fmu.fmi.slaves import variables as V
from quad_fmu.names import FORCE_NAMES, INPUT_NAMES, REFERENCE_NAMES, ROTOR_NAMES, STATE_NAMES
from quad_fmu.scenarios import scenario, with_fault

VARIABLES_DOC = (Path(__file__).resolve().parents[2] / "docs"
                 / "fmu-variables.md").read_text()


#: Modelica's reserved words (Modelica 3.6, section 2.3.3), and ``time``, which a
#: Modelica tool's FMU import declares beside the FMU's variables.
MODELICA_RESERVED = set("""
algorithm and annotation block break class connect connector constant constrainedby der
discrete each else elseif elsewhen encapsulated end enumeration equation expandable extends
external false final flow for function if import impure in initial inner input loop model
not operator or outer output package parameter partial protected public pure record
redeclare replaceable return stream then true type when while within time""".split())


@pytest.mark.parametrize("role", ["plant", "controller"])
def test_variable_names_are_identifiers_a_modelica_or_c_import_can_declare(role):
    """A Modelica tool's FMU import declares each variable under its own name (and
    Simulink and C wrappers do likewise), so no name may be a reserved word there."""
    names = [v.name for v in V.VARIABLES[role]]
    assert all(re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", n) for n in names), names
    assert not MODELICA_RESERVED & set(names), MODELICA_RESERVED & set(names)
    c_reserved = {"auto", "break", "case", "char", "const", "continue", "default", "do",
                  "double", "else", "enum", "extern", "float", "for", "goto", "if", "inline",
                  "int", "long", "register", "restrict", "return", "short", "signed",
                  "sizeof", "static", "struct", "switch", "typedef", "union", "unsigned",
                  "void", "volatile", "while"}
    assert not c_reserved & set(names)


@pytest.mark.parametrize("role", ["plant", "controller"])
def test_readme_variable_tables_are_the_table(role):
    found = re.search(rf"<!-- variables:{role} -->\n(.*?)<!-- /variables:{role} -->",
                      VARIABLES_DOC, re.S)
    assert found, f"docs/fmu-variables.md has no generated {role} table"
    assert found.group(1) == V.markdown_table(V.VARIABLES[role]), (
        f"docs/fmu-variables.md's {role} table is stale: replace it with "
        f"`quad-fmu variables {role}`")


def test_connections_are_by_the_names_of_the_library():
    assert V.names(V.PLANT_VARIABLES, "input") == INPUT_NAMES + FORCE_NAMES
    assert V.names(V.PLANT_VARIABLES, "output") == STATE_NAMES + ROTOR_NAMES
    derivatives = ("x_ref_dot", "y_ref_dot", "z_ref_dot", "psi_ref_dot",
                   "x_ref_ddot", "y_ref_ddot", "z_ref_ddot", "psi_ref_ddot")
    assert V.names(V.CONTROLLER_VARIABLES, "input") == (STATE_NAMES + REFERENCE_NAMES
                                                        + derivatives)
    # Declared last, in the order they came (the reference's derivatives, then the tuned
    # weights' switch and design, then the controller's motor lag): every variable before
    # them keeps its value reference.
    tail = ["reference_derivatives", *derivatives, "tuned_weights", *V.TUNING_NAMES,
            "tau_motor"]
    assert [v.name for v in V.CONTROLLER_VARIABLES[-len(tail):]] == tail
    units = {v.name: v.unit for v in V.CONTROLLER_VARIABLES}
    assert units["tau_motor"] == "s"
    assert [units[n] for n in derivatives] == ["m/s"] * 3 + ["rad/s"] + ["m/s2"] * 3 + [
        "rad/s2"]
    assert V.names(V.CONTROLLER_VARIABLES, "output") == INPUT_NAMES + ROTOR_NAMES + (
        "status", "held_steps")


@pytest.mark.parametrize("role", ["plant", "controller"])
def test_every_variable_is_described_and_every_real_has_a_unit(role):
    names = [v.name for v in V.VARIABLES[role]]
    assert len(names) == len(set(names)), "duplicate names"
    for v in V.VARIABLES[role]:
        assert v.description, v.name
        assert v.type != "Real" or v.unit, v.name
        assert (v.start is None) == (v.causality == "output"), v.name


def test_defaults_are_the_papers_vehicle_at_hover():
    starts = {v.name: v.start for v in V.PLANT_VARIABLES}
    # vcca2015: m g = 0.05 * 9.81 = 0.4905 N; w_max = 2 sqrt(m g / (4 b)) = 405.7 rad/s.
    assert starts["u1"] == pytest.approx(0.4905, rel=1e-12)
    assert starts["w_max"] == pytest.approx(2 * (0.4905 / (4 * 2.98e-6)) ** 0.5, rel=1e-12)
    assert (starts["m"], starts["Ix"], starts["Iz"]) == (0.05, 0.1, 0.02)
    assert {v.name: v.start for v in V.CONTROLLER_VARIABLES}["linear_model"] == 1   # BL1


def _trajectory(plant, u, n=50, h=0.01):
    plant.set_input(u)
    return np.array([plant.advance(h).copy() for _ in range(n)])


@pytest.mark.parametrize("fault", [None, "weak-rotor", "motor-lag"])
def test_plant_built_from_the_parameters_flies_as_the_scenario_plant(fault):
    sc = scenario("hover") if fault is None else with_fault(scenario("hover"), fault)
    sc = sc.with_overrides(x0=(0.1, 0.0, 0.2, 0.0, 0.3, 0.0, 0.05, 0.0, -0.05, 0.0, 0.2, 0.1))
    values = {v.name: v.start for v in V.PLANT_VARIABLES if v.causality == "parameter"}
    values.update(V.plant_parameters(sc.plant_params, rotor_limits=sc.rotor_limits,
                                     tau_motor=sc.tau_motor, rotor_fraction=sc.rotor_fraction,
                                     x0=sc.x0))
    u = np.array((0.6, 1e-3, -2e-3, 5e-4))
    np.testing.assert_array_equal(_trajectory(V.build_plant(values), u),
                                  _trajectory(sc.make_plant(), u))


@pytest.mark.parametrize("name", ["vcca2015-fig3", "mass-mismatch", "rotor-limits-tuned"])
def test_controller_built_from_the_parameters_steps_as_the_scenario_controller(name):
    sc = scenario(name)
    values = V.controller_parameters(sc.controller_params, model=sc.model, q=sc.q, r=sc.r,
                                     rotor_limits=sc.rotor_limits, literal=sc.literal)
    a, b = V.build_controller(values), sc.make_controller()
    x = np.zeros(12)
    x[[0, 4, 6]] = (0.2, -0.1, 0.05)
    for y_ref in ((1.0, 0.0, 0.0, 0.0), (1.0, 1.0, 1.0, 0.8)):
        np.testing.assert_array_equal(a.step(x, y_ref).u, b.step(x, y_ref).u)
    assert V.controller_outputs(a)["held_steps"] == 0


def test_bad_parameter_values_are_refused_by_name():
    values = V.controller_parameters()
    with pytest.raises(ParameterError, match="linear_model must be one of 1 = BL1, 2 = BL2, 3 = SDC"):
        V.build_controller({**values, "linear_model": 7})
    with pytest.raises(ParameterError, match="r3 must be positive"):
        V.build_controller({**values, "r3": 0.0})
    with pytest.raises(ParameterError, match="model must be one of BL1, BL2, SDC"):
        V.controller_parameters(model="LQR")
    plant = {v.name: v.start for v in V.PLANT_VARIABLES if v.causality == "parameter"}
    with pytest.raises(ParameterError, match=r"rotor_fraction2 must be in \(0, 1\]"):
        V.build_plant({**plant, "rotor_fraction2": 1.5})
