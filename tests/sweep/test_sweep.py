"""Parameter sweeps (quad_fmu.sweep): spec parsing and refusals, runs in process and on
a dask LocalCluster, resume, failing runs as rows."""
import pytest

from quad_fmu.fmi.master import scenario_controller_parameters, scenario_plant_parameters
from quad_fmu.scenarios import scenario


def test_plant_changes_reach_the_plant_and_its_fmu_parameters():
    sc = scenario("hover").with_overrides(plant_changes={"m": 0.06}, stop=0.5)
    assert sc.plant_params.m == 0.06 and sc.make_plant().params.m == 0.06
    assert scenario_plant_parameters(sc)["m"] == 0.06
    # the controller believes the plant unless told otherwise
    assert scenario_controller_parameters(sc)["m"] == 0.06
    sc = sc.with_overrides(controller_changes={"m": 0.05})
    assert scenario_controller_parameters(sc)["m"] == 0.05
    assert scenario_plant_parameters(sc)["m"] == 0.06


# --- specs -------------------------------------------------------------------------------

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from quad_fmu.sweep import SweepSpecError, load_spec, parse_spec, read_results, run_sweep

TIMING = ("wall_time_s", "load_time_s", "real_time_factor", "run_time_s", "worker")
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _spec(parameters, **sweep):
    return parse_spec({"sweep": {"scenario": "hover", "stop": 0.5, **sweep},
                       "parameters": parameters})


def _rows(table):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in table.to_pylist()]


def test_a_spec_is_parsed_into_grid_and_random_dimensions_with_stable_run_ids():
    params = {"plant": {"m": {"values": [0.9, 1.1], "scale": True}},
              "q": {"start": 0.1, "stop": 10.0, "count": 3, "spacing": "log"},
              "r1": {"distribution": "uniform", "low": 0.5, "high": 2.0}}
    spec = _spec(params, samples=2, seed=4)
    assert [(d.name, d.kind) for d in spec.dimensions] == [
        ("plant.m", "grid"), ("q", "grid"), ("r1", "random")]
    assert spec.dimensions[1].values == pytest.approx((0.1, 1.0, 10.0))
    runs = spec.runs()
    assert len(runs) == 2 * 3 * 2 and len({r.run_id for r in runs}) == len(runs)
    assert [r.run_id for r in _spec(params, samples=2, seed=4).runs()] == \
        [r.run_id for r in runs]
    # common random numbers: the same draws at every grid point
    assert {r.values["r1"] for r in runs} == set(spec.dimensions[2].values)
    sc, kind = spec.scenario_for(runs[-1].values)
    assert kind == "RHC" and sc.plant_params.m == pytest.approx(1.1 * 0.05)
    assert sc.controller_params.m == pytest.approx(0.05)         # belief kept
    assert sc.q[0] == 10.0 and sc.r[0] == runs[-1].values["r1"]


@pytest.mark.parametrize("parameters, sweep, culprit", [
    ({"plant.mass": {"values": [1.0]}}, {}, "plant.mass"),
    ({"plant.m": {"values": []}}, {}, "empty values"),
    ({"q": {"start": 1.0, "stop": 2.0, "count": 0}}, {}, "empty range"),
    ({"q": {"start": 1.0, "stop": 1.0, "count": 3}}, {}, "empty range"),
    ({"q": {"start": 2.0, "stop": 1.0, "count": 3}}, {}, "'q': start 2 > stop 1"),
    ({"q": {"values": [1.0]}}, {"delta": 30.0, "stop": 5.0},
     "delta = 30 s is longer than stop = 5 s"),
    ({"q": {"distribution": "cauchy", "low": 0, "high": 1}}, {"samples": 2}, "cauchy"),
    ({"q": {"distribution": "normal", "mean": 1.0, "std": -1.0}}, {"samples": 2}, "std > 0"),
    ({"q": {"distribution": "uniform", "low": 1.0}}, {"samples": 2}, "high"),
    ({"q": {"distribution": "uniform", "low": 0.0, "high": 1.0}}, {}, "samples"),
    ({"q": {"values": [1.0]}}, {"scenario": "hoover"}, "hoover"),
    ({"q": {"values": [1.0]}}, {"faults": ["wind-storm"]}, "wind-storm"),
    ({"fault": {"values": ["none", "icing"]}}, {}, "icing"),
    ({"q": {"values": [1.0]}}, {"metrics": ["rmse.w"]}, "rmse.w"),
    ({"controller": {"values": ["RHC", "HoverLQR"]}}, {}, "in process only"),
    ({"model": {"values": ["BL3"]}}, {}, "BL3"),
    ({"q": {"values": [1.0], "scale": True}}, {}, "scale"),
    ({"variant": {"values": ["none", "fast"]}}, {}, "fast"),
    ({"variant": {"values": ["none", "tuned"]}, "r2": {"values": [1.0, 10.0]}}, {},
     "'r2': the variant 'tuned' flies its tuned weights"),
    # TOML of the wrong type where a name, a number or a table is expected
    ({"q": {"values": [1.0]}}, {"scenario": ["hover"]}, "unknown scenario"),
    ({"q": {"values": [1.0]}}, {"stop": "long"}, "stop must be a finite number, got 'long'"),
    ({"q": {"values": [1.0]}}, {"delta": True}, "delta must be a finite number"),
    ({"q": {"values": [1.0]}}, {"model": ["BL1"]}, "model must be a name"),
    ({"q": {"values": [1.0]}}, {"faults": [["wind-gust"]]}, "unknown fault"),
    ({"q": {"distribution": ["uniform"], "low": 0, "high": 1}}, {"samples": 2},
     "unknown distribution"),
    ({"q": {"values": [1.0]}}, {"name": "../../etc"}, "name must be a folder name"),
    ({"q": {"values": [1.0]}}, {"name": 5}, "name must be a folder name"),
    ({"plant.m": {"values": [1.0]}, "plant": {"m": {"values": [2.0]}}}, {},
     "'plant.m' is given twice"),
    # sizes refused before anything is listed or drawn
    ({"q": {"start": 1.0, "stop": 2.0, "count": 10 ** 11}}, {},
     "count 100,000,000,000 is more than the 1,000,000 runs"),
    ({"q": {"distribution": "uniform", "low": 0, "high": 1}}, {"samples": 10 ** 11},
     "samples 100,000,000,000 is more than"),
    ({"q": {"start": 1.0, "stop": 2.0, "count": 2000},
      "r1": {"distribution": "uniform", "low": 1.0, "high": 2.0}}, {"samples": 1000},
     "2000 x 1000 = 2,000,000 is more than the 1,000,000 runs"),
])
def test_a_bad_spec_is_refused_naming_the_culprit(parameters, sweep, culprit):
    with pytest.raises(SweepSpecError, match=culprit.replace(">", ".")):
        _spec(parameters, **sweep)


@pytest.mark.parametrize("data, culprit", [
    ({"sweep": 3, "parameters": {"q": {"values": [1.0]}}}, r"\[sweep\] must be a table"),
    ({"sweep": {"scenario": "hover"}, "parameters": [1]}, r"\[parameters\] must be a table"),
])
def test_a_spec_whose_tables_are_not_tables_is_refused(data, culprit):
    with pytest.raises(SweepSpecError, match=culprit):
        parse_spec(data)


def test_a_variant_dimension_flies_each_variant(tmp_path):
    """variant = none / tuned on circle: each row is the in-process run of the paper's
    controller or of the tuned one, and the tuned one tracks better."""
    from quad_fmu.metrics import tracking_metrics
    from quad_fmu.scenarios import with_variant
    spec = parse_spec({"sweep": {"scenario": "circle", "stop": 2.0, "in_process": True,
                                 "metrics": ["rmse"]},
                       "parameters": {"variant": {"values": ["none", "tuned"]}}})
    outcome = run_sweep(spec, tmp_path / "out", workers=0)
    assert outcome.errors == 0
    rows = {r["variant"]: r for r in read_results(tmp_path / "out").to_pylist()}
    for name, sc in (("none", scenario("circle")),
                     ("tuned", with_variant(scenario("circle"), "tuned"))):
        m = tracking_metrics(sc.with_overrides(stop=2.0).simulate(), stop=2.0)
        for out in ("x", "y", "z", "psi"):
            assert rows[name][f"rmse.{out}"] == pytest.approx(m.rmse[out], rel=1e-12)
    assert rows["tuned"]["rmse.x"] < rows["none"]["rmse.x"]


def test_a_vehicle_dimension_flies_each_preset_as_on_vehicle(tmp_path):
    """vehicle = vcca2015 / crazyflie2 with the tuned variant and two controllers: each
    row is the in-process run of on_vehicle(...) (the Crazyflie under its rotor limits
    and motor lag, the baseline with its own gains), and [sweep] vehicle does the same."""
    from quad_fmu.metrics import tracking_metrics
    from quad_fmu.scenarios import on_vehicle, with_variant
    spec = parse_spec({"sweep": {"scenario": "hover", "stop": 1.0, "in_process": True,
                                 "metrics": ["rmse"]},
                       "parameters": {"vehicle": {"values": ["vcca2015", "crazyflie2"]},
                                      "variant": {"values": ["tuned"]},
                                      "controller": {"values": ["RHC", "SE3"]}}})
    outcome = run_sweep(spec, tmp_path / "out", workers=0)
    assert outcome.errors == 0
    rows = {(r["vehicle"], r["controller"]): r
            for r in read_results(tmp_path / "out").to_pylist()}
    assert len(rows) == 4
    for name in ("vcca2015", "crazyflie2"):
        sc = on_vehicle(with_variant(scenario("hover"), "tuned"), name).with_overrides(stop=1.0)
        assert sc.rotor_limits == (name == "crazyflie2")
        for kind, controller in (("RHC", None), ("SE3", sc.make_baseline("SE3"))):
            m = tracking_metrics(sc.simulate(controller=controller), stop=1.0)
            assert rows[name, kind]["rmse.z"] == pytest.approx(m.rmse["z"], rel=1e-12)
    fixed = parse_spec({"sweep": {"scenario": "hover", "stop": 1.0, "vehicle": "crazyflie2"},
                        "parameters": {"delta": {"values": [0.01]}}})
    sc, _ = fixed.scenario_for(fixed.runs()[0].values)
    assert sc.preset == "crazyflie2" and sc.rotor_limits and sc.tau_motor == 0.072
    with pytest.raises(SweepSpecError, match="unknown vehicle 'bebop'"):
        _spec({"q": {"values": [1.0]}}, vehicle="bebop")


def test_a_weightless_plant_row_names_g(tmp_path):
    """plant.g = 0 in a sweep: that row is an error naming g (the default rotor limit is
    a multiple of the hover speed, which g = 0 does not have); the other row runs."""
    spec = parse_spec({"sweep": {"scenario": "hover", "stop": 0.1, "in_process": True,
                                 "metrics": ["rmse"]},
                       "parameters": {"plant.g": {"values": [0.0, 9.81]}}})
    outcome = run_sweep(spec, tmp_path / "out", workers=0)
    rows = {r["plant.g"]: r for r in read_results(tmp_path / "out").to_pylist()}
    assert outcome.errors == 1 and rows[9.81]["status"] == "ok"
    assert rows[0.0]["status"] == "error" and "g must be positive" in rows[0.0]["error"]


def test_a_refused_spec_starts_no_run(tmp_path, capsys):
    from quad_fmu.cli import main
    spec = tmp_path / "bad.toml"
    spec.write_text('[sweep]\nscenario = "hover"\n[parameters]\n"plant.m" = '
                    '{ values = [1.0] }\n"plant.zz" = { values = [1.0] }\n')
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out"), "--workers", "0"]) == 2
    assert "plant.zz" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_the_example_specs_parse():
    mass = load_spec(EXAMPLES / "sweep-mass-inertia.toml")
    assert mass.in_process and len(mass.runs()) == 7 * 7 * 3
    qr = load_spec(EXAMPLES / "sweep-qr-tuning.toml")
    assert not qr.in_process and len(qr.runs()) == qr.samples


# --- runs --------------------------------------------------------------------------------

SMALL = {"plant.m": {"values": [0.9, 1.2], "scale": True},
         "controller": {"values": ["RHC", "HoverLQR"]},
         "r1": {"distribution": "lognormal", "mean": 0.0, "sigma": 0.3}}


def _small(**sweep):
    return _spec(SMALL, **{"samples": 2, "seed": 1, "in_process": True,
                           "metrics": ["rmse", "max_position_error", "diverged"], **sweep})


def test_a_sweep_in_process_and_on_a_two_worker_local_cluster_give_the_same_table(tmp_path):
    spec = _small(samples=10)                     # 4 grid points x 10 draws
    serial = run_sweep(spec, tmp_path / "serial", workers=0)
    assert (serial.ran, serial.errors) == (40, 0)
    dask = run_sweep(spec, tmp_path / "dask", workers=2)
    assert dask.workers == 2 and dask.ran == 40
    a, b = read_results(tmp_path / "serial"), read_results(tmp_path / "dask")
    assert a.column_names == b.column_names
    assert _rows(a) == _rows(b)
    assert len({r["worker"] for r in b.to_pylist()}) >= 1
    assert [r["index"] for r in a.to_pylist()] == list(range(40))
    csv_rows = (tmp_path / "dask" / "results.csv").read_text().splitlines()
    assert len(csv_rows) == 41
    # 8 tasks a worker: in this process 8 tasks of 5 runs; on two workers tasks of 3
    # runs, the last ones smaller (16 tasks, not 14)
    assert (serial.batch_size, serial.tasks) == (5, 8)
    assert (dask.batch_size, dask.tasks) == (3, 16)


def test_the_last_tasks_of_a_sweep_on_several_workers_are_smaller():
    """Guided self-scheduling: every run once, in order; no task holds more than a
    quarter (two workers) of the runs not planned before it, so the sweep ends on
    one-run tasks; one worker, or a batch size the spec fixes: equal tasks."""
    from quad_fmu.sweep.runner import plan_batches
    runs = list(range(200))
    tasks = plan_batches(runs, 10, 2)
    assert [r for t in tasks for r in t] == runs
    planned = 0
    for t in tasks:
        assert 1 <= len(t) <= min(10, max(1, -(-(200 - planned) // 4)))
        planned += len(t)
    sizes = [len(t) for t in tasks]
    assert sizes[:17] == [10] * 17 and sizes[-4:] == [1, 1, 1, 1]
    assert sizes == sorted(sizes, reverse=True)
    for fixed in (plan_batches(runs, 10, 1), plan_batches(runs, 10, 2, taper=False)):
        assert [len(t) for t in fixed] == [10] * 20
    assert [len(t) for t in plan_batches(runs[:7], 3, 1)] == [3, 3, 1]


def test_resume_runs_only_the_missing_runs_and_gives_the_uninterrupted_table(tmp_path):
    spec = _small(batch_size=2)
    part = run_sweep(spec, tmp_path / "r", workers=0, limit=3)
    assert part.interrupted and part.ran == 3
    first = {r["run_id"]: r["run_time_s"] for r in read_results(tmp_path / "r").to_pylist()}
    with pytest.raises(SweepSpecError, match="--resume"):
        run_sweep(spec, tmp_path / "r", workers=0)
    rest = run_sweep(spec, tmp_path / "r", workers=0, resume=True)
    assert (rest.skipped, rest.ran, rest.interrupted) == (3, 5, False)
    final = read_results(tmp_path / "r")
    for r in final.to_pylist():          # the first three were not run again
        if r["run_id"] in first:
            assert r["run_time_s"] == first[r["run_id"]]
    run_sweep(spec, tmp_path / "whole", workers=0)
    assert _rows(final) == _rows(read_results(tmp_path / "whole"))


def test_resume_after_the_sweep_process_is_killed(tmp_path):
    spec_path = tmp_path / "s.toml"
    spec_path.write_text('[sweep]\nscenario = "hover"\nstop = 0.5\nin_process = true\n'
                         'batch_size = 1\nmetrics = ["rmse"]\n[parameters]\n'
                         'q = { start = 0.5, stop = 2.0, count = 10 }\n')
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "quad_fmu.cli", "sweep", str(spec_path),
                             "--workers", "0", "--out", str(out), "--no-plots"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while len(list((out / "parts").glob("part-*.parquet"))) < 3 \
            and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    kept = len(list((out / "parts").glob("part-*.parquet")))
    assert 3 <= kept
    spec = load_spec(spec_path)
    rest = run_sweep(spec, out, workers=0, resume=True)
    assert rest.skipped == kept and rest.ran == 10 - kept
    run_sweep(spec, tmp_path / "whole", workers=0)
    assert _rows(read_results(out)) == _rows(read_results(tmp_path / "whole"))


def test_a_failing_run_becomes_a_row_and_the_sweep_goes_on(tmp_path):
    spec = _spec({"plant.m": {"values": [1.0, -1.0, 1.1], "scale": True}}, in_process=True,
                 metrics=["rmse.z"])
    out = run_sweep(spec, tmp_path / "f", workers=0)
    assert (out.ran, out.errors) == (3, 1)
    rows = read_results(tmp_path / "f").to_pylist()
    assert [r["status"] for r in rows] == ["ok", "error", "ok"]
    assert "m must be positive" in rows[1]["error"] and rows[1]["rmse.z"] is None
    assert rows[0]["rmse.z"] is not None and rows[0]["lost"] is False


def test_plots_of_a_grid_and_of_random_parameters(tmp_path):
    from quad_fmu.sweep import plot_sweep
    spec = _small()
    run_sweep(spec, tmp_path / "p", workers=0)
    paths = plot_sweep(read_results(tmp_path / "p"), spec, tmp_path / "p")
    assert {p.name for p in paths} == {"heatmap.png", "boxplots.png"}
    assert all(p.stat().st_size > 0 for p in paths)


@pytest.mark.integration
@pytest.mark.parametrize("kind", ["native", "python"])
def test_an_fmu_sweep_on_two_workers_matches_the_in_process_one(tmp_path, build_dir, built_fmus,
                                                                native_fmus, kind):
    params = {"plant.m": {"values": [0.9, 1.2], "scale": True}, "q": {"values": [1.0, 5.0]}}
    fmu = _spec(params, metrics=["rmse", "max_position_error", "diverged", "load_time_s"],
                batch_size=1, fmus=kind)
    out = run_sweep(fmu, tmp_path / "fmu", workers=2, fmu_dir=build_dir)
    assert (out.ran, out.errors) == (4, 0)
    # each worker loaded the FMUs once: one load time a worker, whatever its runs
    rows = read_results(tmp_path / "fmu").to_pylist()
    by_worker = {}
    for r in rows:
        by_worker.setdefault(r["worker"], set()).add(r["load_time_s"])
    assert all(len(v) == 1 for v in by_worker.values())
    assert len({r["worker"] for r in rows}) <= 2
    ip = _spec(params, metrics=["rmse", "max_position_error", "diverged"], in_process=True)
    run_sweep(ip, tmp_path / "ip", workers=0)
    a, b = read_results(tmp_path / "fmu").to_pylist(), read_results(tmp_path / "ip").to_pylist()
    for ra, rb in zip(a, b):
        assert ra["status"] == "ok" and ra["index"] == rb["index"]
        for k in ("rmse.x", "rmse.z", "max_position_error"):
            assert ra[k] == pytest.approx(rb[k], abs=1e-9)
        assert ra["diverged"] == rb["diverged"]


def test_the_sweep_bench_runs_headless():
    from bench.sweep import markdown, sweep_bench
    data = sweep_bench(runs=4, stop=0.5, repeats=1, in_process=True, plot=False)
    assert set(data["by_workers"]) == {1, 2} and data["speedup_2_over_1"] > 0
    for d in data["by_workers"].values():
        assert d["runs_per_s"]["median"] > 0 and d["rss_mb"]
    assert "speed-up" in markdown(data)


def test_the_cli_runs_on_an_existing_scheduler(tmp_path, capsys):
    from quad_fmu.cli import main
    from quad_fmu.sweep.runner import local_cluster
    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\nscenario = "hover"\nstop = 0.5\nmetrics = ["rmse.z"]\n'
                    '[parameters]\nq = { values = [1.0, 2.0] }\n')
    with local_cluster(1) as cluster:
        assert main(["sweep", str(spec), "--scheduler", cluster.scheduler_address,
                     "--in-process", "--out", str(tmp_path / "o"), "--no-plots"]) == 0
    assert "2 runs" in capsys.readouterr().out
    assert read_results(tmp_path / "o").num_rows == 2


def test_a_task_whose_worker_dies_becomes_error_rows(tmp_path, monkeypatch):
    """A crash that takes the worker down (a native FMU's segfault) ends no sweep."""
    from distributed import Client

    from quad_fmu.sweep import runner
    from quad_fmu.sweep.runner import local_cluster
    spec = _spec({"q": {"values": [1.0, 2.0]}}, in_process=True, metrics=["rmse.z"],
                 batch_size=1)
    with local_cluster(1) as cluster, Client(cluster) as client:
        def crash_on_q2(spec, runs, fmus):
            if runs[0].values["q"] == 2.0:
                os._exit(1)
            return runner.run_batch(spec, runs, fmus)
        monkeypatch.setattr(runner, "run_batch", crash_on_q2)
        out = run_sweep(spec, tmp_path / "c", client=client)
    rows = read_results(tmp_path / "c").to_pylist()
    # the sweep ends with both rows; the crashing run is an error row (a run queued on
    # the dying worker may be one too: dask counts it against that worker)
    assert out.ran == 2 and len(rows) == 2 and rows[1]["status"] == "error"
    assert "KilledWorker" in rows[1]["error"]


def test_a_run_whose_state_overflows_is_an_error_row_counted_lost(tmp_path):
    spec = _spec({"plant.inertia": {"values": [1.0, 0.05]}}, in_process=True,
                 metrics=["rmse.z"], stop=3.0, scenario="vcca2015-fig3")
    run_sweep(spec, tmp_path / "o", workers=0)
    ok, blown = read_results(tmp_path / "o").to_pylist()
    assert ok["status"] == "ok" and ok["lost"] is False
    assert blown["status"] == "error" and "overflowed" in blown["error"]
    assert blown["lost"] is True
