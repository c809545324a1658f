"""The master's per-period path (quad_fmu.fmi.lean) against the generic closed loop over
the same FMUs as units (quad_fmu.closed_loop.run_closed_loop): the same rows to the bit,
on both FMU kinds and both algorithms, with every signal the loop carries (reference,
force, sensor, the reference's derivatives), sparse recording, an early stop and a
refused call."""
import csv
from dataclasses import replace

import numpy as np
import pytest

from bad_signals import steps_with_nan_x_ref
from quad_fmu.fmi.errors import CosimError
from quad_fmu.fmi.lean import period_library
from quad_fmu.fmi.master import CoSimulation
from quad_fmu.scenarios import COMBINED_FAULTS, scenario, with_faults, with_variant

pytestmark = pytest.mark.integration


def _cases():
    tuned = with_variant(scenario("figure8"), "tuned")
    return {
        "fig3": scenario("vcca2015-fig3"),
        "gust (force)": scenario("gust"),
        "rotor limits": scenario("rotor-limits"),
        "combined faults (sensor, wind, mass, motor lag)":
            with_faults(with_variant(scenario("circle"), "tuned"), COMBINED_FAULTS),
        "reference derivatives": replace(tuned, reference_derivatives=True),
    }


def _same_rows(a, b) -> bool:
    return (a.dtype == b.dtype and len(a) == len(b)
            and all(np.array_equal(a[n], b[n], equal_nan=True) for n in a.dtype.names))


@pytest.fixture(scope="module", params=["pythonfmu", "native"])
def master(request, built_fmus, native_fmus):
    fmus = built_fmus if request.param == "pythonfmu" else native_fmus
    with CoSimulation(fmus["plant"], fmus["controller"]) as cs:
        yield request.param, cs


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
@pytest.mark.parametrize("record_every", [1, 7])
@pytest.mark.parametrize("case", list(_cases()))
def test_lean_path_equals_the_generic_loop_to_the_bit(master, case, algorithm, record_every):
    kind, cs = master
    sc = _cases()[case]
    sc = replace(sc, stop=min(sc.stop, 2.0 if kind == "pythonfmu" else 6.0))
    lean = cs.run(sc, algorithm=algorithm, record_every=record_every)
    generic = cs.run(sc, algorithm=algorithm, record_every=record_every, lean=False)
    assert lean.steps == generic.steps == round(sc.stop / sc.delta)
    assert _same_rows(lean.result, generic.result), case
    # the rows are the ones asked for: every record_every-th point and the last
    n = lean.steps
    expected = sorted({*range(0, n + 1, record_every), n})
    np.testing.assert_allclose(lean.result["time"], sc.delta * np.array(expected), rtol=0,
                               atol=1e-12)


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_lean_path_stops_where_the_generic_loop_stops(master, algorithm):
    """A vehicle farther than abort_distance from the reference ends both runs at the
    same point, with the same last row."""
    _, cs = master
    sc = replace(scenario("vcca2015-fig3"), stop=3.0)
    lean = cs.run(sc, algorithm=algorithm, record_every=10, abort_distance=0.5)
    generic = cs.run(sc, algorithm=algorithm, record_every=10, abort_distance=0.5, lean=False)
    assert lean.stopped_early and generic.stopped_early
    assert lean.steps == generic.steps < 300
    assert _same_rows(lean.result, generic.result)
    last = lean.result[-1]
    assert np.hypot(last["x"] - last["x_ref"], last["y"] - last["y_ref"]) > 0.5


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
@pytest.mark.parametrize("lean", [True, False])
def test_a_refused_step_names_the_fmu_and_keeps_the_rows(master, lean, algorithm):
    """A reference that turns NaN at 0.5 s makes the controller FMU refuse its step:
    the run fails naming the FMU, the variable and the time, and keeps the rows
    recorded before, the same on both paths; the instances fly the next run."""
    _, cs = master
    sc = scenario("vcca2015-fig3").with_overrides(reference=steps_with_nan_x_ref(0.5),
                                                  stop=1.0)
    with pytest.raises(CosimError, match=r"RHCController.*t = 0\.5 s.*x_ref") as info:
        cs.run(sc, algorithm=algorithm, lean=lean)
    assert info.value.time == pytest.approx(0.5)
    # rows at 0.00 .. 0.50 s (under Gauss-Seidel the row at 0.5 s waits for the step)
    assert len(info.value.result) == (51 if algorithm == "jacobi" else 50)
    assert not cs.run(scenario("hover").with_overrides(stop=0.2), lean=lean).stopped_early


def test_the_csv_holds_every_row_to_the_bit(master, tmp_path):
    """The CSV written as the run goes holds the recorded rows: the header, then each
    value as the shortest text that reads back as the same double (integers as
    integers)."""
    _, cs = master
    path = tmp_path / "run.csv"
    run = cs.run(replace(scenario("gust"), stop=0.5), csv_path=path, record_every=3)
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == run.result.dtype.names
    assert len(rows) == len(run.result) + 1
    for text, row in zip(rows[1:], run.result):
        for name, value in zip(run.result.dtype.names, text):
            kind = run.result.dtype[name].kind
            if kind == "f":
                assert float(value) == row[name] and repr(float(value)) == value, name
            else:
                assert int(value) == row[name], name


def test_the_period_library_compiles_and_is_cached(tmp_path, monkeypatch):
    """period.c compiles with the project's compiler into the cache (named by its
    source's digest) and loads; the comparisons above then run the C period."""
    assert period_library() is not None
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    period_library.cache_clear()
    try:
        lib = period_library()
        assert lib is not None
        built = list((tmp_path / "quad-fmu").glob("period-*"))
        assert len(built) == 1 and not list((tmp_path / "quad-fmu").glob(".period-*"))
        assert hasattr(lib, "qf_loop_advance") and hasattr(lib, "qf_loop_read")
    finally:
        period_library.cache_clear()


def test_without_the_period_library_the_generic_loop_runs(master, monkeypatch):
    """A machine where period.c does not compile runs the generic loop: the same rows."""
    _, cs = master
    sc = replace(scenario("gust"), stop=1.0)
    lean = cs.run(sc)
    monkeypatch.setattr("quad_fmu.fmi.master.period_library", lambda: None)
    assert _same_rows(cs.run(sc).result, lean.result)


def test_the_bench_flies_the_master_beside_the_c_host(native_fmus, tmp_path, monkeypatch):
    """Bench part 7 (bench.speed.master_floor): the C host and the master's four
    settings each fly the loop, and the report gives each ratio with its target."""
    from bench.report import _master_rows
    from bench.speed import master_floor

    monkeypatch.chdir(tmp_path)
    (tmp_path / "out").mkdir()
    m = master_floor((native_fmus["plant"], native_fmus["controller"]), repeats=1,
                     out_dir="out")                      # a relative folder, as the CLI's
    assert set(m["us"]) == {"C host", "lean", "generic", "lean, a row every period",
                            "lean, a CSV row every period"}
    assert all(s["n"] == 1 and s["median"] > 0 for s in m["us"].values())
    rows = _master_rows({"master": m})
    assert len(rows) == 5 and [r[4] for r in rows[1:]] == ["<= 1.3x", "report", "report",
                                                             "<= 2x"]
