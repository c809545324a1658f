"""Peak resident memory of the closed loop, its growth over many runs in one process,
and a long flight at constant memory.

Each is measured in a fresh subprocess (``python -m bench.memory ...``), so
that what the rest of the bench allocated does not count.

:func:`memory_bench`: after the imports, ``runs`` times "load the two FMUs
(``CoSimulation``: extract, instantiate), run ``vcca2015-fig3``, close and
free", reading the resident set size (``VmRSS``) after each, and the peak
(``VmHWM``). Then the same number of runs with the FMUs loaded once and reset
between runs, and as many in-process runs, as controls. The growth is the RSS
after the last run minus the RSS after the warm-up runs, and the
least-squares slope per run after the warm-up. Beside the RSS, the Python
heap's block count (``sys.getallocatedblocks``) per run, and how many slave
classes are alive at the end (one per FMU when nothing is left over):
pythonfmu 0.7.0's runtime executes the slave module's source again on every
instantiation (to find the slave class) and keeps the lists and strings it
inspected; the FMUs keep that module to an import of the class
(``quad_fmu.fmi.bundle``), so running it again defines no new class.

:func:`long_run_bench`: one flight of ``stop`` seconds through the FMUs with
decimated recording (``record_every``, rows also written to a CSV as the run
goes), the RSS read at fractions of the run (10 %, 25 %, 50 %, 75 %, 100 %)
and the peak. Constant memory: from 10 % to the end the RSS grows by no more
than the decimated record itself plus noise. :func:`disturbance_memory`: the
memory the stateful disturbances of the master side keep per simulated hour.
"""
from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

#: Growth extrapolated to 100 runs (the fitted slope after the warm-up times
#: 100) below this counts as noise [kB]. The controls (in-process runs, and
#: runs of FMUs loaded once) move by well under 1 kB a run; a slope-based
#: verdict does not depend on how many runs quick mode does.
GROWTH_NOISE_KB = 1024.0


def _status_kb(key: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return float(line.split()[1])
    return float("nan")


def _growth(rss: list[float], warmup: int) -> dict:
    tail = np.asarray(rss[warmup:], dtype=float)
    slope = float(np.polyfit(np.arange(len(tail)), tail, 1)[0]) if len(tail) >= 2 else 0.0
    return {"growth_kb": float(tail[-1] - tail[0]) if len(tail) else 0.0,
            "slope_kb_per_run": slope, "rss_kb_min": float(tail.min()),
            "rss_kb_max": float(tail.max())}


def measure(plant_fmu, controller_fmu, runs: int, reset_runs: int | None = None,
            scenario: str = "vcca2015-fig3") -> dict:
    """Runs in *this* process; see the module docstring. Returns the figures."""
    reset_runs = min(runs, 50) if reset_runs is None else reset_runs
    from quad_fmu.fmi.master import CoSimulation
    from quad_fmu.scenarios import SCENARIOS
    from bench.timing import limit_blas_threads
    limit_blas_threads(1)
    sc = SCENARIOS[scenario]
    gc.collect()
    base = _status_kb("VmRSS")
    path_before = len(sys.path)
    fmu_rss, fmu_blocks, peak_first = [], [], None
    for i in range(runs):
        with CoSimulation(plant_fmu, controller_fmu) as cs:
            run = cs.run(sc)
            steps = run.steps
        del cs, run
        gc.collect()
        fmu_rss.append(_status_kb("VmRSS"))
        fmu_blocks.append(sys.getallocatedblocks())
        if i == 0:
            peak_first = _status_kb("VmHWM")
    peak_fmu = _status_kb("VmHWM")
    path_growth = len(sys.path) - path_before
    slave_classes = _slave_classes()
    # The same runs with the FMUs loaded once and reset between runs: tells a
    # leak per load (instantiate/free) from one per run.
    reset_rss = []
    with CoSimulation(plant_fmu, controller_fmu) as cs:
        for _ in range(reset_runs):
            cs.run(sc)
            gc.collect()
            reset_rss.append(_status_kb("VmRSS"))
    inproc_rss = []
    for _ in range(runs):
        result = sc.simulate()
        del result
        gc.collect()
        inproc_rss.append(_status_kb("VmRSS"))
    warmup = min(5, max(runs // 5, 1))
    return {
        "scenario": scenario, "runs": runs, "steps_per_run": steps, "warmup_runs": warmup,
        "rss_after_imports_kb": base,
        "peak_rss_first_run_kb": peak_first,
        "peak_rss_first_run_above_imports_kb": peak_first - base,
        "peak_rss_kb": peak_fmu,
        "fmu": {"rss_kb": fmu_rss, **_growth(fmu_rss, warmup),
                "python_blocks_per_run": _growth(fmu_blocks, warmup)["slope_kb_per_run"]},
        "sys_path_growth": path_growth,
        "slave_classes_alive": slave_classes,
        "fmu_loaded_once": {"runs": reset_runs, "rss_kb": reset_rss,
                            **_growth(reset_rss, min(warmup, max(reset_runs - 2, 0)))},
        "in_process": {"rss_kb": inproc_rss, **_growth(inproc_rss, warmup)},
        "noise_kb": GROWTH_NOISE_KB,
    }


def _slave_classes() -> int:
    """Classes alive in this process that derive from a bundled ``SlaveBase``."""
    gc.collect()
    return sum(1 for o in gc.get_objects() if isinstance(o, type) and len(o.__mro__) > 1
               and o.__mro__[1].__name__ == "SlaveBase")


#: Fractions of a long flight at which its RSS is read.
LONG_RUN_FRACTIONS = (0.1, 0.25, 0.5, 0.75)


class _RssProbe:
    """Stands in for the master's progress bar: reads the RSS as the steps go by."""

    def __init__(self, total: int, fractions=LONG_RUN_FRACTIONS) -> None:
        self.total, self.done = total, 0
        self.marks = [(f, int(round(f * total))) for f in fractions]
        self.samples: list[dict] = []
        self.start = time.perf_counter()

    def _sample(self, fraction: float) -> None:
        self.samples.append({"fraction": fraction, "step": self.done,
                             "rss_kb": _status_kb("VmRSS"), "peak_kb": _status_kb("VmHWM"),
                             "wall_s": time.perf_counter() - self.start})

    def update(self, n: int) -> None:
        self.done += n
        while self.marks and self.done >= self.marks[0][1]:
            self._sample(self.marks.pop(0)[0])

    def close(self) -> None:
        self._sample(1.0)


def long_run(plant_fmu, controller_fmu, stop: float = 3600.0, record_every: int = 100,
             scenario: str = "circle") -> dict:
    """One long flight through the FMUs in *this* process; see the module docstring."""
    from quad_fmu.fmi.master import CoSimulation
    from quad_fmu.scenarios import SCENARIOS
    from bench.timing import limit_blas_threads
    limit_blas_threads(1)

    probes: list[_RssProbe] = []

    class Sampled(CoSimulation):
        def _progress(self, n, progress):
            probes.append(_RssProbe(n))
            return probes[-1]

    sc = SCENARIOS[scenario].with_overrides(stop=stop)
    gc.collect()
    base = _status_kb("VmRSS")
    with tempfile.TemporaryDirectory() as tmp, Sampled(plant_fmu, controller_fmu) as cs:
        loaded, loaded_peak = _status_kb("VmRSS"), _status_kb("VmHWM")
        csv_path = Path(tmp) / "results.csv"
        run = cs.run(sc, record_every=record_every, csv_path=csv_path, progress=True)
        with open(csv_path) as fh:
            csv_rows = sum(1 for _ in fh) - 1
        csv_bytes = csv_path.stat().st_size
    samples = probes[-1].samples
    samples[-1]["step"] = run.steps
    at = {s["fraction"]: s["rss_kb"] for s in samples}
    # VmHWM is brought up to date lazily by the kernel: the peak is the largest
    # of it and of every reading.
    peak = max([_status_kb("VmHWM")] + [max(s["rss_kb"], s["peak_kb"]) for s in samples])
    return {
        "scenario": scenario, "delta": sc.delta, "stop_s": stop, "steps": run.steps,
        "record_every": record_every, "rows": len(run.result), "csv_rows": csv_rows,
        "csv_bytes": csv_bytes, "record_bytes": int(run.result.nbytes),
        "stopped_early": run.stopped_early, "wall_s": run.wall_time,
        "real_time_factor": run.real_time_factor,
        "rss_after_imports_kb": base, "rss_after_load_kb": loaded,
        "peak_rss_after_load_kb": loaded_peak, "peak_rss_kb": peak,
        "samples": samples,
        "growth_10_to_100_kb": at[1.0] - at[0.1],
        "growth_50_to_100_kb": at[1.0] - at[0.5],
        "final_position_error_m": float(np.sqrt(sum(
            (run.result[c][-1] - run.result[f"{c}_ref"][-1]) ** 2 for c in ("x", "y", "z")))),
    }


def disturbance_memory(hours: float = 1.0, delta: float = 0.01) -> dict:
    """RSS the master side's stateful disturbances keep per simulated hour (this process).

    Each is called once per period for ``hours`` of simulated time, as the
    master does; measured on its own, in a fresh process.
    """
    from quad_fmu.disturbances import SensorModel, Turbulence
    from quad_fmu.names import N_STATES
    n = int(round(hours * 3600.0 / delta))
    out = {}
    x = np.zeros(N_STATES)
    for name, make in (("Turbulence (wind-turbulence)", lambda: Turbulence(seed=2, delta=delta)),
                       ("SensorModel noise (sensor-noise)",
                        lambda: SensorModel((0.01,) * N_STATES, seed=1).make())):
        gc.collect()
        before = _status_kb("VmRSS")
        model = make()
        if isinstance(model, Turbulence):
            for k in range(n):
                model(k * delta)
        else:
            for k in range(n):
                model(k * delta, x)
        gc.collect()
        out[name] = {"periods": n, "rss_growth_kb_per_hour": (_status_kb("VmRSS") - before)
                     / hours}
        del model
    return out


def _worker(args: list[str], timeout: float) -> dict:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    root = Path(__file__).resolve().parent.parent
    proc = subprocess.run([sys.executable, "-m", "bench.memory", *map(str, args)], cwd=root,
                          env=env, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        raise RuntimeError(f"memory worker failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def memory_bench(plant_fmu, controller_fmu, runs: int = 100, timeout: float = 900.0) -> dict:
    """:func:`measure` in a fresh subprocess; adds the verdict."""
    out = _worker(["cycles", plant_fmu, controller_fmu, runs], timeout)
    out["growth_per_100_runs_kb"] = 100.0 * out["fmu"]["slope_kb_per_run"]
    out["met"] = out["growth_per_100_runs_kb"] <= GROWTH_NOISE_KB
    return out


def long_run_bench(plant_fmu, controller_fmu, stop: float = 3600.0, record_every: int = 100,
                   scenario: str = "circle", timeout: float = 3600.0) -> dict:
    """:func:`long_run` and :func:`disturbance_memory`, each in a fresh subprocess;
    adds the verdict (growth from 10 % to the end within the record's size plus noise)."""
    out = _worker(["long", plant_fmu, controller_fmu, stop, record_every, scenario], timeout)
    out["allowed_growth_kb"] = out["record_bytes"] / 1024.0 + GROWTH_NOISE_KB
    out["met"] = (not out["stopped_early"]
                  and out["growth_10_to_100_kb"] <= out["allowed_growth_kb"])
    out["disturbances"] = _worker(["disturbances"], timeout)
    return out


if __name__ == "__main__":
    what, rest = sys.argv[1], sys.argv[2:]
    if what == "cycles":
        print(json.dumps(measure(rest[0], rest[1], int(rest[2]))))
    elif what == "long":
        print(json.dumps(long_run(rest[0], rest[1], float(rest[2]), int(rest[3]), rest[4])))
    elif what == "disturbances":
        print(json.dumps(disturbance_memory()))
    else:
        sys.exit(f"usage: python -m bench.memory cycles|long|disturbances ...; got {what!r}")
