"""Integration tier: the FMPy master, through the two built FMUs, and the CLI."""
import csv
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bad_signals import steps_with_nan_x_ref
from quad_fmu.cli import main
from quad_fmu.fmi.errors import CosimError
from quad_fmu.fmi.master import CoSimulation, cosimulate
from quad_fmu.metrics import tracking_metrics
from quad_fmu.names import INPUT_NAMES, STATE_NAMES
from quad_fmu.records import RESULT_COLUMNS
from quad_fmu.scenarios import SCENARIOS, scenario

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def cosim(built_fmus):
    with CoSimulation(built_fmus["plant"], built_fmus["controller"]) as cs:
        yield cs


def assert_same_trajectory(a, b, tol=1e-9):
    assert len(a) == len(b)
    np.testing.assert_array_equal(a["time"], b["time"])
    for name in RESULT_COLUMNS[1:]:
        np.testing.assert_allclose(a[name], b[name], rtol=0, atol=tol, err_msg=name)


@pytest.mark.parametrize("name,algorithm", [
    ("vcca2015-fig3", "jacobi"), ("vcca2015-fig3", "gauss-seidel"), ("gust", "jacobi"),
    ("mass-mismatch", "jacobi"), ("rotor-limits", "jacobi"), ("yaw180", "gauss-seidel"),
])
def test_fmu_path_matches_the_in_process_simulator(cosim, name, algorithm):
    sc = scenario(name).with_overrides(algorithm=algorithm)
    run = cosim.run(sc)
    assert set(run.result.dtype.names) == set(RESULT_COLUMNS)
    assert_same_trajectory(run.result, sc.simulate())


def test_the_paper_figure_through_the_fmus(cosim):
    sc = scenario("vcca2015-fig3")
    run = cosim.run(sc)
    m = tracking_metrics(run.result, sc.ref.steps, stop=sc.stop)
    assert not m.diverged
    assert all(ts is not None and ts <= 15.0 for ts in m.settling_time.values()), m
    assert run.steps == 2000 and len(run.result) == 2001
    np.testing.assert_allclose(run.result["time"], 0.01 * np.arange(2001), rtol=0, atol=1e-12)
    # Jacobi: over the first period the plant runs on the controller's initial hover output.
    assert run.result["u1"][0] == pytest.approx(0.05 * 9.81)


def test_records_every_nth_point_and_writes_csv(cosim, tmp_path):
    sc = scenario("hover").with_overrides(stop=1.0)
    path = tmp_path / "r.csv"
    run = cosim.run(sc, record_every=10, csv_path=path)
    assert len(run.result) == 11
    with open(path) as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == run.result.dtype.names
    assert len(rows) == 12
    np.testing.assert_allclose([float(r[rows[0].index("z")]) for r in rows[1:]],
                               run.result["z"], rtol=0, atol=0)


def test_fmu_error_mid_run_names_variable_and_time_and_keeps_rows(cosim, tmp_path):
    sc = scenario("vcca2015-fig3").with_overrides(reference=steps_with_nan_x_ref(0.5),
                                                  stop=2.0)
    path = tmp_path / "partial.csv"
    with pytest.raises(CosimError, match=r"RHCController.*t = 0\.5 s.*x_ref") as info:
        cosim.run(sc, csv_path=path)
    err = info.value
    assert err.time == pytest.approx(0.5)
    assert len(err.result) == 51                 # rows at 0.00 .. 0.50 s
    with open(path) as fh:
        rows = list(csv.reader(fh))
    assert len(rows) == 52 and rows[0][0] == "time"
    # The instances survive: the next run works.
    assert not cosim.run(scenario("hover").with_overrides(stop=0.2)).stopped_early


def test_plant_passed_as_controller_is_refused_by_name(either_fmus):
    with pytest.raises(CosimError, match=r"RHCController\.fmu: variable 'u1' must be an input "
                                         r"of the plant FMU, but it has causality 'output' "
                                         r"\(is this the plant FMU\?\)"):
        CoSimulation(either_fmus["controller"], either_fmus["plant"]).close()


def test_missing_and_unreadable_files(built_fmus, tmp_path):
    with pytest.raises(CosimError, match="no such FMU file"):
        CoSimulation(tmp_path / "none.fmu", built_fmus["controller"])
    junk = tmp_path / "junk.fmu"
    junk.write_text("not a zip")
    with pytest.raises(CosimError, match="junk.fmu: not a readable FMU"):
        CoSimulation(built_fmus["plant"], junk)


def test_bad_parameter_fails_initialization_by_name(cosim):
    with pytest.raises(CosimError, match=r"QuadrotorPlant.*initialization failed.*\bm\b"):
        cosim.run(scenario("hover"), plant_parameters_extra={"m": -1.0})
    assert not cosim.run(scenario("hover").with_overrides(stop=0.1)).stopped_early


def test_extracted_folders_are_removed(built_fmus):
    cs = CoSimulation(built_fmus["plant"], built_fmus["controller"])
    dirs = [cs.plant.unzipdir, cs.controller.unzipdir]
    assert all(os.path.isdir(d) for d in dirs)
    cs.run(scenario("hover").with_overrides(stop=0.1))
    cs.close()
    assert not any(os.path.exists(d) for d in dirs)


def test_cosimulate_one_shot(built_fmus):
    start = time.perf_counter()
    run = cosimulate("hover", built_fmus["plant"], built_fmus["controller"])
    elapsed = time.perf_counter() - start
    # hover: stop 10 s, delta 0.01 s -> 1000 steps, 1001 rows, the in-process run.
    assert run.steps == 1000 and not run.stopped_early
    assert_same_trajectory(run.result, scenario("hover").simulate())
    assert run.result["z"][-1] == pytest.approx(1.0, abs=0.02)
    # Loading and stepping are disjoint parts of the call, timed from outside.
    assert 0 < run.load_time and 0 < run.wall_time and run.load_time + run.wall_time <= elapsed
    assert run.real_time_factor == pytest.approx(10.0 / run.wall_time, rel=1e-12)


# --- CLI --------------------------------------------------------------------------------

def fmu_dir(built_fmus) -> str:
    return str(Path(built_fmus["plant"]).parent)


@pytest.mark.parametrize("kind", [None, "native", "python"])
def test_cli_simulate_writes_results_metrics_and_figures(built_fmus, native_fmus, tmp_path,
                                                         capsys, kind):
    """The default (kind None) is the native FMUs; both kinds fly the in-process run."""
    out = tmp_path / "run"
    rc = main(["simulate", "--scenario", "vcca2015-fig3", "--stop", "2", "--out", str(out),
               "--fmu-dir", fmu_dir(built_fmus)] + ([] if kind is None else ["--fmus", kind]))
    assert rc == 0
    for name in ("outputs.png", "inputs.png", "path3d.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    # --stop 2 at delta 0.01: 200 steps, rows at 0.00 .. 2.00 s, the in-process run.
    sc = scenario("vcca2015-fig3").with_overrides(stop=2.0)
    expected = sc.simulate()
    with open(out / "results.csv") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == RESULT_COLUMNS and len(rows) == 1 + 201
    for j, name in enumerate(RESULT_COLUMNS):
        np.testing.assert_allclose([float(r[j]) for r in rows[1:]], expected[name],
                                   rtol=0, atol=1e-9, err_msg=name)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["steps"] == 200 and metrics["stop"] == 2.0 and metrics["delta"] == 0.01
    assert metrics["real_time_factor"] == pytest.approx(2.0 / metrics["wall_time_s"], rel=1e-12)
    m = tracking_metrics(expected, sc.ref.steps, stop=2.0)
    for key in ("rmse", "max_error"):
        assert metrics[key].keys() == {"x", "y", "z", "psi"}
        for name, value in getattr(m, key).items():
            assert metrics[key][name] == pytest.approx(value, rel=1e-9, abs=1e-12), (key, name)
    assert (f"real-time factor {metrics['real_time_factor']:.1f}"
            in capsys.readouterr().out)
    assert metrics["fmus"] == (kind or "native")


def test_cli_user_errors_are_one_line(built_fmus, tmp_path, capsys):
    assert main(["simulate", "--scenario", "nope", "--fmu-dir", fmu_dir(built_fmus),
                 "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown scenario 'nope'" in err
    assert main(["info", str(tmp_path / "missing.fmu")]) == 2
    assert "missing.fmu: no such FMU file" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["simulate", "--delta", "zero"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--delta" in err
    # more periods than a float holds: one line, before any FMU is loaded
    assert main(["simulate", "--scenario", "hover", "--stop", "1e300", "--delta", "1e-300",
                 "--no-plots", "--fmu-dir", fmu_dir(built_fmus), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "stop / delta must be a finite number of periods" in err
    # files and folders that cannot be read or made: one line naming the path
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    for argv, path in ((["simulate", "--scenario", "hover", "--stop", "0.1", "--no-plots",
                         "--fmu-dir", fmu_dir(built_fmus), "--out", str(a_file / "out")],
                        a_file / "out"),
                       (["build", "--out", str(a_file / "b")], a_file / "b"),
                       (["sweep", str(tmp_path)], tmp_path)):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"{path}" in err and "Traceback" not in err, err


def test_cli_variant_and_reference_derivatives(built_fmus, native_fmus, tmp_path, capsys):
    """--variant tuned --reference-derivatives flies the in-process run of that scenario
    (tuned controller, closed-form reference derivatives into x_ref_dot .. psi_ref_ddot);
    --reference-derivatives without a feedforward is refused in one line."""
    from quad_fmu.scenarios import with_variant
    out = tmp_path / "tuned"
    assert main(["simulate", "--scenario", "circle", "--variant", "tuned",
                 "--reference-derivatives", "--stop", "1", "--no-plots", "--out", str(out),
                 "--fmu-dir", fmu_dir(built_fmus)]) == 0
    expected = with_variant(scenario("circle"), "tuned").with_overrides(
        stop=1.0, reference_derivatives=True).simulate()
    differenced = with_variant(scenario("circle"), "tuned").with_overrides(stop=1.0).simulate()
    with open(out / "results.csv") as fh:
        rows = list(csv.reader(fh))
    # The states and the control (the rotor speeds are square roots: near 0 they turn
    # rounding into 1e-6).
    for name in STATE_NAMES + INPUT_NAMES:
        j = RESULT_COLUMNS.index(name)
        np.testing.assert_allclose([float(r[j]) for r in rows[1:]], expected[name],
                                   rtol=0, atol=1e-9, err_msg=name)
    # the derivatives arrive: the take-off differs from the differenced one (2.8 mm in x)
    assert np.max(np.abs(expected["x"] - differenced["x"])) > 1e-3
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["variant"] == "tuned" and metrics["reference_derivatives"] is True
    ssp = tmp_path / "tuned.ssp"
    assert main(["export-ssp", "--scenario", "circle", "--variant", "tuned",
                 "--reference-derivatives", "--out", str(ssp),
                 "--fmu-dir", fmu_dir(built_fmus)]) == 0
    import zipfile
    with zipfile.ZipFile(ssp) as zf:
        ssd = zf.read("SystemStructure.ssd").decode()
        ssv = " ".join(zf.read("resources/RHCController.ssv").decode().split())
    assert 'name="psi_ref_ddot" kind="input"' in ssd
    for name in ("feedforward", "governor", "reference_derivatives"):
        assert f'<ssv:Parameter name="{name}"> <ssv:Boolean value="true" />' in ssv, name
    capsys.readouterr()
    assert main(["simulate", "--scenario", "circle", "--reference-derivatives", "--no-plots",
                 "--out", str(tmp_path / "no"), "--fmu-dir", fmu_dir(built_fmus)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--reference-derivatives" in err and "--variant" in err


def test_cli_info_lists_variables_with_units(built_fmus, capsys):
    assert main(["info", str(built_fmus["plant"])]) == 0
    lines = capsys.readouterr().out.splitlines()

    def row(name):
        found = [ln for ln in lines if ln.split(" ", 1)[0] == name]
        assert len(found) == 1, (name, found)
        return found[0]

    assert re.fullmatch(r"name\s+causality\s+type\s+unit\s+start\s+description", row("name"))
    # name, causality, type, unit, start (m g = 0.05 * 9.81 for u1), description
    m = re.fullmatch(r"u1\s+input\s+Real\s+N\s+(\S+)\s+commanded total thrust "
                     r"\(held over the step\)", row("u1"))
    assert m and float(m[1]) == pytest.approx(0.05 * 9.81, rel=1e-15)
    assert re.fullmatch(r"u4\s+input\s+Real\s+N\.m\s+0\.0\s+commanded yaw torque "
                        r"\(held over the step\)", row("u4"))
    assert re.fullmatch(r"Fx_ext\s+input\s+Real\s+N\s+0\.0\s+external force along the "
                        r"inertial x axis \(wind, gust\)", row("Fx_ext"))
    assert re.fullmatch(r"theta_dot\s+output\s+Real\s+rad/s\s+pitch Euler-angle rate",
                        row("theta_dot"))
    assert re.fullmatch(r"tau_motor\s+parameter\s+Real\s+s\s+0\.0\s+motor time constant .*",
                        row("tau_motor"))
    # w_max defaults to twice the hover speed sqrt(m g / (4 b)).
    m = re.fullmatch(r"w_max\s+parameter\s+Real\s+rad/s\s+(\S+)\s+largest rotor speed.*",
                     row("w_max"))
    assert m and float(m[1]) == pytest.approx(2 * math.sqrt(0.05 * 9.81 / (4 * 2.98e-6)))


def test_cli_list_names_every_scenario(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in SCENARIOS:
        assert name in out
    from quad_fmu.scenarios import VARIANTS
    for name in VARIANTS:
        assert f"\n{name} " in out
    from quad_fmu.params import VEHICLES
    for name, v in VEHICLES.items():
        assert re.search(rf"\n{name} +{v.params.m:g} ", out)


@pytest.mark.parametrize("kind", ["python", "native"])
def test_ctrl_c_keeps_a_readable_csv_and_says_where(built_fmus, native_fmus, tmp_path, kind):
    out = tmp_path / "long"
    proc = subprocess.Popen(
        [sys.executable, "-m", "quad_fmu.cli", "simulate", "--scenario", "hover", "--stop",
         "3600", "--no-plots", "--out", str(out), "--fmu-dir", fmu_dir(built_fmus),
         "--fmus", kind],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    csv_path = out / "results.csv"
    deadline = time.time() + 60
    while time.time() < deadline and not (csv_path.exists() and csv_path.stat().st_size > 20000):
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted at t = " in err and "rows kept" in err
    with open(csv_path) as fh:
        rows = list(csv.reader(fh))
    assert rows[0][0] == "time" and len(rows) > 10
    assert all(len(r) == len(rows[0]) for r in rows)
    times = [float(r[0]) for r in rows[1:]]
    assert times == sorted(times)
    for r in rows[1:]:
        [float(v) for v in r]


@pytest.mark.parametrize("fault", ["weak-rotor", "motor-lag", "sensor-noise", "wind-turbulence",
                                   "roll60"])
def test_faults_through_the_fmus_match_the_in_process_simulator(cosim, fault):
    from quad_fmu.scenarios import with_fault
    sc = with_fault(scenario("hover"), fault).with_overrides(stop=4.0)
    assert_same_trajectory(cosim.run(sc).result, sc.simulate())


def test_weak_rotor_parameter_is_checked(cosim):
    with pytest.raises(CosimError, match=r"rotor_fraction2 must be in \(0, 1\], got 1.5"):
        cosim.run(scenario("hover"), plant_parameters_extra={"rotor_fraction2": 1.5})


def test_a_planned_step_count_reads_in_full_or_in_scientific_notation():
    from quad_fmu.fmi.master import _count
    assert _count(360000) == "360000"
    assert _count(10 ** 300) == "1e+300"        # stop / delta of an absurd run: not 301 digits


def test_run_settings_are_refused_by_name_before_the_fmus_are_called(cosim):
    from quad_fmu.errors import ParameterError
    sc = scenario("hover").with_overrides(stop=0.05)
    for settings, match in (({"t0": float("nan")}, "t0 must be finite"),
                            ({"t0": 1e300}, "the times t0 \\+ k delta would repeat"),
                            ({"abort_distance": float("nan")}, "abort_distance must be > 0"),
                            ({"record_every": 2.5}, "record_every must be an integer")):
        with pytest.raises(ParameterError, match=match):
            cosim.run(sc, **settings)
    assert cosim.run(sc).steps == 5        # the FMUs were left as they were
