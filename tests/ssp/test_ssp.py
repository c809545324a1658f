"""The closed loop as an SSP package, and the N-component master that runs SSPs."""
from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

from quad_fmu.names import STATE_NAMES

pytest.importorskip("fmpy")
pytest.importorskip("lxml")

from quad_fmu.fmi.ssp import (Component, Connection, Connector, SSD_NAME, SystemSpec,  # noqa: E402
                              quadrotor_system, read_ssp, schema_errors, write_quadrotor_ssp,
                              write_ssp)
from quad_fmu.fmi.system import (SystemCheckError, SystemSimulation,  # noqa: E402
                                 gauss_seidel_order)


# --- no FMU needed ---------------------------------------------------------------------------

def test_gauss_seidel_order_is_topological_and_breaks_cycles_by_document_order():
    assert gauss_seidel_order(["a", "b", "c"], {("c", "b"), ("b", "a")}) == ["c", "b", "a"]
    # a cycle a -> b -> a: the first in document order goes first
    assert gauss_seidel_order(["ctrl", "plant"], {("ctrl", "plant"), ("plant", "ctrl")}) \
        == ["ctrl", "plant"]
    assert gauss_seidel_order(["c", "p", "s"], {("c", "p"), ("p", "s"), ("s", "c")}) \
        == ["c", "p", "s"]
    assert gauss_seidel_order(["x", "y"], set()) == ["x", "y"]


# --- with the built FMUs -----------------------------------------------------------------------

@pytest.fixture(scope="module")
def ssp(built_fmus, tmp_path_factory):
    return write_quadrotor_ssp(built_fmus, tmp_path_factory.mktemp("ssp") / "QuadrotorRHC.ssp")


@pytest.fixture(scope="module")
def builtin(built_fmus):
    from quad_fmu.fmi.master import CoSimulation
    with CoSimulation(built_fmus["plant"], built_fmus["controller"]) as cs:
        return {alg: cs.run("vcca2015-fig3", algorithm=alg).result
                for alg in ("jacobi", "gauss-seidel")}


@pytest.mark.integration
def test_ssp_is_valid_against_the_ssp_schemas(ssp):
    with zipfile.ZipFile(ssp) as zf:
        names = zf.namelist()
        assert schema_errors(zf.read(SSD_NAME), "ssd") == []
        ssvs = [n for n in names if n.endswith(".ssv")]
        assert sorted(ssvs) == ["resources/QuadrotorPlant.ssv", "resources/RHCController.ssv"]
        for name in ssvs:
            assert schema_errors(zf.read(name), "ssv") == []
        assert {"resources/QuadrotorPlant.fmu", "resources/RHCController.fmu"} <= set(names)
    # FMPy's reader (which validates too) sees the same structure
    from fmpy.ssp.ssd import read_ssd
    ssd = read_ssd(str(ssp))
    assert [e.name for e in ssd.system.elements] == ["RHCController", "QuadrotorPlant"]
    assert len(ssd.system.connections) == 12 + 4 + 4 + 3


@pytest.mark.integration
def test_ssp_content(ssp, tmp_path):
    spec = read_ssp(ssp, tmp_path, validate=True)
    assert (spec.start_time, spec.stop_time, spec.step_size, spec.algorithm, spec.scenario) \
        == (0.0, 20.0, 0.01, "jacobi", "vcca2015-fig3")
    assert [c.name for c in spec.connectors] == ["x_ref", "y_ref", "z_ref", "psi_ref",
                                                 "Fx_ext", "Fy_ext", "Fz_ext"]
    assert {c.name: c.unit for c in spec.connectors}["psi_ref"] == "rad"
    plant = spec.component("QuadrotorPlant")
    units = {c.name: c.unit for c in plant.connectors}
    assert units["x_dot"] == "m/s" and units["u2"] == "N.m" and units["Fz_ext"] == "N"
    assert spec.units["N"] == {"kg": 1, "m": 1, "s": -2, "factor": 1.0, "offset": 0.0}
    from quad_fmu.fmi.master import scenario_controller_parameters, scenario_plant_parameters
    from quad_fmu.scenarios import scenario
    sc = scenario("vcca2015-fig3")
    assert {p.name: p.value for p in plant.parameters} == scenario_plant_parameters(sc)
    assert {p.name: p.value for p in spec.component("RHCController").parameters} \
        == scenario_controller_parameters(sc)
    ends = {(c.start(), c.end()) for c in spec.connections}
    assert ("QuadrotorPlant.psi_dot", "RHCController.psi_dot") in ends
    assert ("RHCController.u4", "QuadrotorPlant.u4") in ends
    assert ("x_ref", "RHCController.x_ref") in ends and ("Fy_ext", "QuadrotorPlant.Fy_ext") in ends
    assert all(c.fmu is not None and c.fmu.is_file() for c in spec.components)


@pytest.mark.integration
@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_ssp_round_trip_equals_the_builtin_master_bit_for_bit(ssp, builtin, algorithm):
    with SystemSimulation(ssp, validate=True) as sim:
        run = sim.run(algorithm=algorithm)
    assert run.quadrotor and run.order == ["RHCController", "QuadrotorPlant"]
    ref = builtin[algorithm]
    assert run.result.dtype == ref.dtype
    assert run.result.tobytes() == ref.tobytes()


@pytest.mark.integration
def test_an_ssp_with_reference_derivatives_drives_them_as_system_inputs(native_fmus, tmp_path):
    """A scenario with reference_derivatives exports the derivatives x_ref_dot ..
    psi_ref_ddot as schema-valid system inputs connected to the controller; the
    SSP master drives them from the scenario's reference and flies the in-process
    run given the same derivatives."""
    from quad_fmu.scenarios import SCENARIOS, with_variant
    sc = with_variant(SCENARIOS["circle"], "tuned").with_overrides(
        stop=2.0, reference_derivatives=True)
    path = write_quadrotor_ssp(native_fmus, tmp_path / "rates.ssp", scenario=sc)
    derivatives = [f"{n}_ref_{d}" for d in ("dot", "ddot") for n in ("x", "y", "z", "psi")]
    with zipfile.ZipFile(path) as zf:
        assert schema_errors(zf.read(SSD_NAME), "ssd") == []
    spec = read_ssp(path, tmp_path / "x", validate=True)
    assert [c.name for c in spec.connectors] == ["x_ref", "y_ref", "z_ref", "psi_ref",
                                                 *derivatives, "Fx_ext", "Fy_ext", "Fz_ext"]
    ends = {(c.start(), c.end()) for c in spec.connections}
    assert {(n, f"RHCController.{n}") for n in derivatives} <= ends
    ref = sc.simulate()
    with SystemSimulation(path) as sim:
        run = sim.run(scenario=sc)
    assert run.quadrotor
    for col in ("x", "y", "z", "psi", "u1", "u2", "u3", "u4"):
        np.testing.assert_allclose(run.result[col], ref[col], rtol=0, atol=1e-9, err_msg=col)


@pytest.mark.integration
def test_fmpy_simulate_ssp_flies_the_ssp_as_the_library_does(either_fmus, tmp_path):
    """FMPy's own SSP runner (``fmpy.ssp.simulation.simulate_ssp``), a master outside
    this project, flies the SSP of vcca2015-fig3 (native FMUs, then pythonfmu ones;
    the native SSP is the one to hand over) with the references given as
    its ``input`` functions. Its conventions differ from the built-in master's:
    every connector starts at 0 (the plant gets u = 0 over the first period, not the
    controller's hover output); values cross the connections after every component
    has stepped, so the references reach the controller one period late; the .ssv
    parameter sets are not read (the FMUs' defaults are this scenario's values).
    The library stepped with the same conventions gives the same flight within 1e-9."""
    from fmpy.ssp.simulation import simulate_ssp

    from quad_fmu.names import INPUT_NAMES, REFERENCE_NAMES
    from quad_fmu.scenarios import scenario

    sc = scenario("vcca2015-fig3")
    path = write_quadrotor_ssp(either_fmus, tmp_path / "fig3.ssp", scenario=sc)
    inputs = {name: (lambda t, i=i: float(sc.ref(t)[i])) for i, name in enumerate(REFERENCE_NAMES)}
    run = simulate_ssp(str(path), stop_time=sc.stop, step_size=sc.delta, input=inputs)
    got = np.column_stack([run["time"]] + [run[f"QuadrotorPlant.{n}"] for n in STATE_NAMES]
                          + [run[f"RHCController.{n}"] for n in INPUT_NAMES])
    # The library under FMPy's conventions (its time is a running sum of the steps).
    plant, controller = sc.make_plant(), sc.make_controller()
    t, x, u_prev, ref_prev, rows = 0.0, plant.x.copy(), np.zeros(4), np.zeros(4), []
    while t < sc.stop:
        u = controller.step(x, ref_prev).u
        ref_prev = sc.ref(t)
        plant.set_input(u_prev, np.zeros(3))
        x = plant.advance(sc.delta).copy()
        rows.append(np.concatenate([[t], x, u]))      # a row: the values after the step
        u_prev = u
        t += sc.delta
    want = np.array(rows)
    assert got.shape == want.shape == (2000, 17)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    # Not vacuous: the vehicle flies the steps (1 m in x, y and z).
    assert min(np.ptp(got[:, 1]), np.ptp(got[:, 3]), np.ptp(got[:, 5])) > 0.99


@pytest.mark.integration
def test_replacing_the_plant_by_role_and_by_name(ssp, built_fmus, builtin, tmp_path):
    other = tmp_path / "MyPlant.fmu"
    other.write_bytes(Path(built_fmus["plant"]).read_bytes())
    for key in ("plant", "QuadrotorPlant"):
        with SystemSimulation(ssp, replace={key: other}) as sim:
            assert sim.units[1].fmu.path == other
            run = sim.run(stop=1.0)
        assert run.result.tobytes() == builtin["jacobi"][:101].tobytes()


@pytest.mark.integration
def test_an_ssp_run_refuses_a_start_time_that_leaves_no_room_for_the_period(ssp):
    from quad_fmu.errors import ParameterError
    with SystemSimulation(ssp) as sim:
        with pytest.raises(ParameterError, match=r"t0 = 1e\+300 s .* too large for a "
                                                 r"period of 0.01 s"):
            sim.run(t0=1e300, stop=1e300 + 1.0)
        with pytest.raises(ParameterError, match="abort_distance must be > 0"):
            sim.run(stop=0.05, abort_distance=-1.0)
        assert len(sim.run(stop=0.05).result) == 6


@pytest.mark.integration
def test_replacing_the_plant_by_a_mismatched_fmu_names_every_connection(ssp, tmp_path):
    sensor = _sensor_fmu(tmp_path)
    with pytest.raises(SystemCheckError) as info:
        SystemSimulation(ssp, replace={"plant": sensor})
    problems = info.value.problems
    text = str(info.value)
    assert len(problems) == 7           # u1 .. u4, Fx_ext .. Fz_ext; the outputs x .. exist
    for name in ("u1", "u4", "Fx_ext", "Fz_ext"):
        assert f"connector QuadrotorPlant.{name}: FMU Sensor.fmu has no variable" in text


# --- a third FMU in the loop -----------------------------------------------------------------

_SENSOR = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real

NAMES = {names!r}


class Sensor(Fmi2Slave):
    """A sensor: its outputs are its inputs (sampled at the end of a step) when T = 0,
    a first-order filter y' = (u - y) / T otherwise (exact over a held step)."""

    description = "pass-through or first-order filter, for the SSP tests"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.T = 0.0
        self.register_variable(Real("T", causality=Fmi2Causality.parameter,
                                    variability=__import__("pythonfmu").Fmi2Variability.tunable))
        for n in NAMES:
            setattr(self, n + "_in", 0.0)
            setattr(self, n, 0.0)
            self.register_variable(Real(n + "_in", causality=Fmi2Causality.input, start=0.0))
            self.register_variable(Real(n, causality=Fmi2Causality.output))

    def do_step(self, t, h):
        import math
        a = 1.0 if self.T == 0.0 else 1.0 - math.exp(-h / self.T)
        for n in NAMES:
            u = getattr(self, n + "_in")
            setattr(self, n, u if a == 1.0 else getattr(self, n) + a * (u - getattr(self, n)))
        return True
'''


def _sensor_fmu(folder: Path) -> Path:
    pytest.importorskip("pythonfmu")
    from pythonfmu.builder import FmuBuilder
    script = folder / "sensor_src" / "sensor.py"
    script.parent.mkdir(parents=True, exist_ok=True)
    script.write_text(_SENSOR.format(names=STATE_NAMES))
    return Path(FmuBuilder.build_FMU(script, dest=folder))


def _with_sensor(built_fmus, sensor: Path, T: float = 0.0) -> SystemSpec:
    """The quadrotor loop with the sensor between the plant's outputs and the controller."""
    from quad_fmu.fmi.ssp import Parameter
    spec = quadrotor_system(built_fmus)
    units = {c.name: c.unit for c in spec.component("QuadrotorPlant").connectors}
    spec.connections = [c for c in spec.connections if c.start_element != "QuadrotorPlant"]
    spec.connections += [Connection("QuadrotorPlant", n, "Sensor", n + "_in")
                         for n in STATE_NAMES]
    spec.connections += [Connection("Sensor", n, "RHCController", n) for n in STATE_NAMES]
    spec.components.append(Component(
        "Sensor", "resources/Sensor.fmu",
        [Connector(n + "_in", "input", "Real", units[n]) for n in STATE_NAMES]
        + [Connector(n, "output", "Real", units[n]) for n in STATE_NAMES],
        [Parameter("T", "Real", T)], fmu=sensor))
    return spec


@pytest.mark.integration
def test_a_third_fmu_in_the_loop(built_fmus, builtin, tmp_path):
    sensor = _sensor_fmu(tmp_path)
    path = write_ssp(_with_sensor(built_fmus, sensor), tmp_path / "with_sensor.ssp")
    with zipfile.ZipFile(path) as zf:
        assert schema_errors(zf.read(SSD_NAME)) == []
    with SystemSimulation(path) as sim:
        assert not sim.quadrotor
        assert sim.order == ["RHCController", "QuadrotorPlant", "Sensor"]
        gs = sim.run(algorithm="gauss-seidel").result
        jac = sim.run(algorithm="jacobi").result
    assert gs.dtype.names[:3] == ("time", "RHCController.u1", "RHCController.u2")
    assert "QuadrotorPlant.psi_dot" in gs.dtype.names and "Sensor.x" in gs.dtype.names
    # Gauss-Seidel through a pass-through sensor: the controller still sees x(t_k), so the
    # loop is the built-in Gauss-Seidel bit for bit; the sensor holds x(t_k) in row k.
    ref = builtin["gauss-seidel"]
    assert np.array_equal(gs["time"], ref["time"])
    for n in STATE_NAMES:
        assert gs[f"Sensor.{n}"].tobytes() == ref[n].tobytes()
    for n in ("u1", "u2", "u3", "u4"):
        assert gs[f"RHCController.{n}"].tobytes() == ref[n].tobytes()
    # Jacobi: the sensor is one more period of delay, and the loop still tracks.
    assert np.array_equal(jac["Sensor.x"][1:], jac["QuadrotorPlant.x"][:-1])
    assert abs(jac["QuadrotorPlant.x"][-1] - 1.0) < 0.05
    assert abs(jac["QuadrotorPlant.psi"][-1] - 0.8) < 0.05


# --- bad SSPs ----------------------------------------------------------------------------------

def _edit(ssp: Path, out: Path, replace=(), drop=()) -> Path:
    """A copy of ``ssp`` with text replacements in the SSD and members dropped."""
    with zipfile.ZipFile(ssp) as src, zipfile.ZipFile(out, "w") as dst:
        for name in src.namelist():
            if name in drop:
                continue
            data = src.read(name)
            if name == SSD_NAME:
                text = data.decode()
                for old, new in replace:
                    assert old in text, old
                    text = text.replace(old, new, 1)
                data = text.encode()
            dst.writestr(name, data)
    return out


_LAST_CONNECTION = ('<ssd:Connection startConnector="Fz_ext" endElement="QuadrotorPlant" '
                    'endConnector="Fz_ext" />')


@pytest.mark.integration
@pytest.mark.parametrize("case, edit, expected", [
    ("missing FMU", {"drop": ["resources/QuadrotorPlant.fmu"]},
     ["component QuadrotorPlant: FMU 'resources/QuadrotorPlant.fmu' is missing from the SSP"]),
    ("dangling connection", {"replace": [(_LAST_CONNECTION, _LAST_CONNECTION +
        '<ssd:Connection startElement="QuadrotorPlant" startConnector="x" '
        'endElement="Nowhere" endConnector="x" />'
        '<ssd:Connection startElement="QuadrotorPlant" startConnector="x" '
        'endElement="RHCController" endConnector="no_such_input" />')]},
     ["connection QuadrotorPlant.x -> Nowhere.x: no element 'Nowhere' (end)",
      "connection QuadrotorPlant.x -> RHCController.no_such_input: component RHCController "
      "has no connector 'no_such_input' (end)"]),
    ("unit mismatch", {"replace": [('<ssd:Connector name="x_ref" kind="input">\n'
                                    '        <ssc:Real unit="m" />',
                                    '<ssd:Connector name="x_ref" kind="input">\n'
                                    '        <ssc:Real unit="rad" />')]},
     ["connection x_ref -> RHCController.x_ref: unit rad -> m"]),
    ("duplicate component", {"replace": [('<ssd:Component name="QuadrotorPlant"',
                                          '<ssd:Component name="RHCController"')]},
     ["duplicate component name 'RHCController'"]),
    ("input connected twice", {"replace": [(_LAST_CONNECTION, _LAST_CONNECTION +
        '<ssd:Connection startElement="RHCController" startConnector="u1" '
        'endElement="QuadrotorPlant" endConnector="u2" />')]},
     ["input QuadrotorPlant.u2 is connected 2 times: RHCController.u2 -> QuadrotorPlant.u2, "
      "RHCController.u1 -> QuadrotorPlant.u2"]),
    ("wrong causality", {"replace": [('startElement="QuadrotorPlant" startConnector="x" '
                                      'endElement="RHCController" endConnector="x"',
                                      'startElement="RHCController" startConnector="x" '
                                      'endElement="QuadrotorPlant" endConnector="x"')]},
     ["connection RHCController.x -> QuadrotorPlant.x: starts at RHCController.x of kind "
      "'input'", "ends at QuadrotorPlant.x of kind 'output'"]),
])
def test_a_bad_ssp_is_refused_before_any_step_naming_the_element(ssp, tmp_path, case, edit,
                                                                   expected):
    bad = _edit(ssp, tmp_path / "bad.ssp", **edit)
    with pytest.raises(SystemCheckError) as info:
        SystemSimulation(bad)
    for text in expected:
        assert text in str(info.value), (case, str(info.value))


@pytest.mark.integration
@pytest.mark.parametrize("member", [SSD_NAME, "resources/RHCController.ssv"])
@pytest.mark.parametrize("validate", [False, True])
def test_a_truncated_ssd_or_ssv_is_refused_naming_the_file(ssp, tmp_path, member, validate):
    from quad_fmu.fmi.errors import CosimError
    bad = tmp_path / "bad.ssp"
    with zipfile.ZipFile(ssp) as src, zipfile.ZipFile(bad, "w") as dst:
        for name in src.namelist():
            data = src.read(name)
            dst.writestr(name, data[:len(data) // 2] if name == member else data)
    with pytest.raises(CosimError) as info:
        read_ssp(bad, tmp_path / "x", validate=validate)
    assert "bad.ssp: " in str(info.value) and member in str(info.value)


@pytest.mark.integration
def test_an_input_without_a_signal_or_start_value_is_refused(ssp, tmp_path):
    # a system input nothing drives: no scenario annotated, none given
    bad = _edit(ssp, tmp_path / "bad.ssp", replace=[(' scenario="vcca2015-fig3"', "")])
    with SystemSimulation(bad) as sim:
        with pytest.raises(SystemCheckError) as info:
            sim.run()
        assert "system input x_ref has no signal" in str(info.value)
        assert "system input Fz_ext has no signal" in str(info.value)
        assert all(not u.fmu.initialized for u in sim.units)
        run = sim.run(scenario="hover", stop=0.5)          # a scenario drives them
        from quad_fmu.scenarios import scenario
        hover = scenario("hover")
        assert [r["z_ref"] for r in run.result] == [hover.ref(t)[2] for t in run.result["time"]]
    # an FMU input without a start value (left unconnected): FMPy refuses the FMU
    sensor = _sensor_fmu(tmp_path)
    nostart = tmp_path / "NoStart.fmu"
    with zipfile.ZipFile(sensor) as src, zipfile.ZipFile(nostart, "w") as dst:
        for name in src.namelist():
            data = src.read(name)
            if name == "modelDescription.xml":
                text = data.decode()
                i = text.index('name="x_in"')
                j = text.index('<Real start="0"/>', i)
                data = (text[:j] + "<Real/>" + text[j + len('<Real start="0"/>'):]).encode()
            dst.writestr(name, data)
    spec = _with_sensor_unconnected(nostart)
    with pytest.raises(SystemCheckError) as info:
        SystemSimulation(spec)
    assert "component Sensor" in str(info.value) and '"x_in"' in str(info.value)
    assert "no start value" in str(info.value)


def _with_sensor_unconnected(fmu: Path) -> SystemSpec:
    return SystemSpec("alone", [Component("Sensor", "resources/Sensor.fmu", [], fmu=fmu)],
                      step_size=0.1, stop_time=1.0)


@pytest.mark.integration
def test_the_ssp_cli(built_fmus, tmp_path, builtin, capsys):
    from quad_fmu.cli import main
    out = tmp_path / "pkg.ssp"
    assert main(["export-ssp", "--scenario", "hover", "--out", str(out),
                 "--fmu-dir", str(Path(built_fmus["plant"]).parent), "--fmus", "python"]) == 0
    spec = read_ssp(out, tmp_path / "x")
    assert spec.scenario == "hover" and spec.stop_time == 10.0
    fig3 = write_quadrotor_ssp(built_fmus, tmp_path / "fig3.ssp")
    assert main(["simulate", "--ssp", str(fig3), "--stop", "2", "--no-plots",
                 "--out", str(tmp_path / "run")]) == 0
    rows = np.genfromtxt(tmp_path / "run" / "results.csv", delimiter=",", names=True)
    assert len(rows) == 201
    assert np.array_equal(rows["x"], builtin["jacobi"]["x"][:201])
    assert (tmp_path / "run" / "metrics.json").is_file()
    assert main(["simulate", "--ssp", str(fig3), "--replace", "nosuch=x.fmu", "--no-plots",
                 "--out", str(tmp_path / "run2")]) == 2
    assert "--replace nosuch: no component or role named 'nosuch'" in capsys.readouterr().err
    assert main(["build", "--out", str(tmp_path / "b")]) == 0
    for folder in ("b", "b/native"):
        spec = read_ssp(tmp_path / folder / "QuadrotorRHC.ssp", tmp_path / "y", validate=True)
        assert spec.scenario == "vcca2015-fig3" and spec.step_size == 0.01
