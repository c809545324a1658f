"""Integration tier: repetition and determinism through the two FMUs, and the
reliability bench run headless.

- loading, running and freeing the FMUs many times in one process leaves no
  extracted folder behind, the host's ``sys.path`` as it was, and no slave
  class or Python heap growth beyond the runtime's few objects per load;
- the same noisy scenario twice gives the same result, bit for bit;
- saving both FMUs' states mid-run and restoring them reproduces the closed
  loop from there, bit for bit.
"""
from __future__ import annotations

import gc
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from quad_fmu.fmi.instance import FmuInstance
from quad_fmu.fmi.master import CoSimulation
from quad_fmu.fmi.master import scenario_controller_parameters as controller_parameters
from quad_fmu.fmi.master import scenario_plant_parameters as plant_parameters
from quad_fmu.names import FORCE_NAMES, INPUT_NAMES, REFERENCE_NAMES, STATE_NAMES
from quad_fmu.scenarios import scenario, with_fault

pytestmark = pytest.mark.integration


def test_load_run_free_cycles_leave_no_folders_and_sys_path_as_it_was(built_fmus, tmp_path,
                                                                        monkeypatch):
    """20 times: load both FMUs, run, reset and run again, free. FMPy extracts into
    the temporary folder; here that is a folder of this test's own."""
    own_tmp = tmp_path / "tmp"
    own_tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(own_tmp))
    sc = scenario("hover").with_overrides(stop=0.2)
    extracted, slave_modules = [], set()

    def cycle():
        with CoSimulation(built_fmus["plant"], built_fmus["controller"]) as cs:
            extracted.extend([str(cs.plant.unzipdir), str(cs.controller.unzipdir)])
            slave_modules.update((Path(d) / "resources" / "slavemodule.txt").read_text().strip()
                                 for d in extracted[-2:])
            first = cs.run(sc)
            again = cs.run(sc)                   # reset and re-initialization
        assert not first.stopped_early and first.result.tobytes() == again.result.tobytes()

    def heap():
        """Python blocks, slave classes alive, references to each slave module's namespace."""
        gc.collect()
        classes = sum(1 for o in gc.get_objects() if isinstance(o, type)
                      and any(b.__name__ == "SlaveBase" for b in o.__mro__[1:]))
        refs = {m: sys.getrefcount(sys.modules[m].__dict__) for m in sorted(slave_modules)}
        return sys.getallocatedblocks(), classes, refs

    path_before = list(sys.path)
    cycle()
    # The first load in a process may import the bundled package and cache a
    # finder for its folder, once; none may be added after that.
    finders = set(sys.path_importer_cache)
    cycle()
    blocks_before, classes_before, refs_before = heap()
    for _ in range(18):
        cycle()
    blocks_after, classes_after, refs_after = heap()
    # pythonfmu's runtime runs the slave module again on every instantiation and
    # keeps the lists of base classes and the strings it inspects; nothing the
    # slave module defines may stay behind with them, and its namespace keeps
    # its reference count.
    assert len(refs_before) == 2 and classes_after == classes_before, \
        (classes_before, classes_after)
    assert refs_after == refs_before
    blocks_per_load = (blocks_after - blocks_before) / 18
    assert blocks_per_load < 200, f"{blocks_per_load:.0f} Python blocks kept per load"
    assert all(d.startswith(str(own_tmp)) for d in extracted), extracted[:2]
    assert len(set(extracted)) == 40
    left = sorted(p.name for p in own_tmp.iterdir())
    assert not left, f"left in the temporary folder: {left}"
    assert sys.path == path_before, \
        f"sys.path changed: {len(sys.path) - len(path_before)} more entries, " \
        f"e.g. {[p for p in sys.path if p not in path_before][:2]}"
    added = sorted(set(sys.path_importer_cache) - finders)
    assert not added, f"import finders cached for the extracted folders: {added[:3]}"


def noisy(base: str = "hover", **overrides):
    """The base scenario with seeded sensor noise and seeded turbulence, made anew."""
    sc = with_fault(with_fault(scenario(base), "sensor-noise"), "wind-turbulence")
    return sc.with_overrides(**overrides)


def test_same_noisy_scenario_twice_through_the_fmus_is_bit_identical(either_fmus):
    sc = noisy(stop=5.0)
    with CoSimulation(either_fmus["plant"], either_fmus["controller"]) as cs:
        first = cs.run(sc).result
        again = cs.run(sc).result                        # reset between runs
        rebuilt = cs.run(noisy(stop=5.0)).result         # the scenario made anew
        clean = cs.run(scenario("hover").with_overrides(stop=5.0)).result
    with CoSimulation(either_fmus["plant"], either_fmus["controller"]) as cs:
        reloaded = cs.run(sc).result                     # the FMUs loaded anew
    assert len(first) == 501
    for name, other in (("again", again), ("made anew", rebuilt), ("reloaded", reloaded)):
        assert other.tobytes() == first.tobytes(), f"{name}: not bit-identical"
    # Not vacuous: the noise and the wind are there.
    assert np.all(first["Fx_ext"][1:] != 0.0)
    assert np.count_nonzero(first["u2"] != clean["u2"]) > 400


def _instance(path, parameters: dict, name: str) -> FmuInstance:
    """One FMU instance through the project's FMPy helper, initialized at t = 0."""
    instance = FmuInstance(path, instance_name=name)
    instance.initialize(0.0, parameters)
    return instance


def test_rollback_of_both_fmus_mid_run_reproduces_the_noisy_closed_loop(either_fmus):
    """The closed loop of the master (Jacobi, sensor noise, turbulence) run by hand;
    both FMUs' states saved at t_k and restored reproduce every later row."""
    sc = noisy("vcca2015-fig3", stop=6.0)
    n, delta = 600, sc.delta
    # The master side's own state: the measurement noise, drawn in order, one
    # draw per step, so that a replay from t_k uses the same draws.
    measure = sc.sensor.make()
    noise = [measure(k * delta, np.zeros(len(STATE_NAMES))) for k in range(n + 1)]
    plant = _instance(either_fmus["plant"], plant_parameters(sc), "plant")
    ctrl = _instance(either_fmus["controller"], controller_parameters(sc), "controller")
    x_vr, u_vr = plant.vrs(STATE_NAMES), ctrl.vrs(INPUT_NAMES)
    p_in, c_in = plant.vrs(INPUT_NAMES + FORCE_NAMES), ctrl.vrs(STATE_NAMES + REFERENCE_NAMES)
    saved: dict[int, tuple] = {}
    marks = (1, 137, 499)

    def loop(start: int, save: bool) -> np.ndarray:
        rows = []
        for k in range(start, n + 1):
            if save and k in marks:
                saved[k] = (plant.fmu.getFMUstate(), ctrl.fmu.getFMUstate())
            t = k * delta
            x = np.array(plant.fmu.getReal(x_vr))
            u = ctrl.fmu.getReal(u_vr)
            rows.append(np.concatenate([x, u]))
            if k == n:
                break
            plant.fmu.setReal(p_in, list(u) + [float(v) for v in sc.force(t)])
            ctrl.fmu.setReal(c_in, list(x + noise[k]) + [float(v) for v in sc.ref(t)])
            ctrl.fmu.doStep(t, delta)
            plant.fmu.doStep(t, delta)
        return np.array(rows)

    try:
        original = loop(0, save=True)
        for k in marks:
            plant.fmu.setFMUstate(saved[k][0])
            ctrl.fmu.setFMUstate(saved[k][1])
            replay = loop(k, save=False)
            assert np.array_equal(replay, original[k:]), f"rolled back to t = {k * delta:g} s"
        # Through serialized states too.
        blobs = [unit.fmu.serializeFMUstate(state) for unit, state in zip((plant, ctrl),
                                                                           saved[137])]
        restored = [unit.fmu.deSerializeFMUstate(blob) for unit, blob in zip((plant, ctrl),
                                                                              blobs)]
        plant.fmu.setFMUstate(restored[0])
        ctrl.fmu.setFMUstate(restored[1])
        assert np.array_equal(loop(137, save=False), original[137:]), "deserialized at 1.37 s"
        for unit, states in ((plant, [s[0] for s in saved.values()] + [restored[0]]),
                             (ctrl, [s[1] for s in saved.values()] + [restored[1]])):
            for state in states:
                unit.fmu.freeFMUstate(state)
    finally:
        plant.close()
        ctrl.close()
    # The hand-run loop is the master's: the same rows, bit for bit.
    with CoSimulation(either_fmus["plant"], either_fmus["controller"]) as cs:
        master = cs.run(sc).result
    want = np.column_stack([master[c] for c in STATE_NAMES + INPUT_NAMES])
    assert np.array_equal(original, want)
    assert np.abs(original[137:, :3]).max() > 0.5, "the vehicle moved after the rollback point"


def test_reliability_bench_runs_headless(built_fmus, tmp_path):
    from bench import reliability, report

    table = reliability.run_reliability(stop=1.5, plant_fmu=built_fmus["plant"],
                                        controller_fmu=built_fmus["controller"],
                                        fmu_faults=("sensor-noise", "weak-rotor"), plot=True,
                                        out_dir=tmp_path)
    hover, steps = table["bases"]["hover"]["faults"], table["bases"]["vcca2015-fig3"]["faults"]
    assert set(hover) == {"none", *reliability.FAULTS}
    assert set(steps) == {"none", *reliability.FAULTS} - set(reliability.ACTUATOR_FAULTS)
    for base in table["bases"].values():
        for name, row in base["faults"].items():
            assert row["exception"] is None and row["non_finite"] == [], (name, row)
            assert row["steps"] == 150 and 0 < row["worst_riccati_residual"] < 1e-8, (name, row)
    summary = table["summary"]
    # 15 faults: on hover each and none (16), on the steps all but the 3 actuator
    # faults and none (13).
    assert len(reliability.FAULTS) == 15 and len(reliability.ACTUATOR_FAULTS) == 3
    assert summary["runs"] == 29 and summary["exceptions"] == 0, summary
    assert summary["runs_with_non_finite_values"] == 0, summary
    assert hover["weak-rotor"]["saturated"] > 0 and hover["none"]["saturated"] == 0
    # The FMU cells against runs made here: each fault on hover (1.5 s) through the
    # FMUs and in process, compared column by column.
    assert set(table["fmu"]["faults"]) == {"sensor-noise", "weak-rotor"}
    with CoSimulation(built_fmus["plant"], built_fmus["controller"]) as cs:
        for name, cell in table["fmu"]["faults"].items():
            sc = with_fault(scenario("hover").with_overrides(stop=1.5), name)
            fmu, ref = cs.run(sc).result, sc.simulate()
            assert len(fmu) == len(ref) == 151, name
            for c in ref.dtype.names:
                assert np.array_equal(fmu[c], ref[c]), (name, c)
            assert cell["error"] is None and cell["steps"] == 150, (name, cell)
            assert cell["max_difference_to_in_process"] == 0.0, (name, cell)
            assert cell["identical_to_in_process"] is True, (name, cell)
    assert all((tmp_path / f"reliability_{b}.png").stat().st_size > 10_000
               for b in ("hover", "vcca2015-fig3"))
    text = "\n".join(report.reliability_tables(table))
    assert "`low-rotor-limit`" in text and "**bit for bit**" in text


def test_long_flight_bench_reads_memory_along_the_run(built_fmus):
    from bench import memory

    out = memory.long_run_bench(built_fmus["plant"], built_fmus["controller"], stop=20.0,
                                record_every=100)
    assert out["steps"] == 2000 and out["rows"] == 21 and out["csv_rows"] == 21
    assert not out["stopped_early"]
    assert [s["fraction"] for s in out["samples"]] == [0.1, 0.25, 0.5, 0.75, 1.0]
    assert [s["step"] for s in out["samples"]] == [200, 500, 1000, 1500, 2000]
    assert out["peak_rss_kb"] >= max(s["rss_kb"] for s in out["samples"])
    assert set(out["disturbances"]) == {"Turbulence (wind-turbulence)",
                                        "SensorModel noise (sensor-noise)"}
