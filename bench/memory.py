"""Peak resident memory of the closed loop, and its growth over many runs in one process.

Measured in a fresh subprocess (``python -m bench.memory``), so that what the
rest of the bench allocated does not count: after the imports, it does
``runs`` times "load the two FMUs (``CoSimulation``: extract, instantiate),
run ``vcca2015-fig3``, close and free", reading the resident set size
(``VmRSS``) after each, and the peak (``VmHWM``). Then the same number of
runs with the FMUs loaded once and reset between runs, and as many in-process
runs, as controls. The growth is the RSS after the last run
minus the RSS after the warm-up runs, and the least-squares slope per run
after the warm-up.
"""
from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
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
    from quad_fmu.cosim import CoSimulation
    from quad_fmu.scenarios import SCENARIOS
    from bench.timing import limit_blas_threads
    limit_blas_threads(1)
    sc = SCENARIOS[scenario]
    gc.collect()
    base = _status_kb("VmRSS")
    path_before = len(sys.path)
    fmu_rss, peak_first = [], None
    for i in range(runs):
        with CoSimulation(plant_fmu, controller_fmu) as cs:
            run = cs.run(sc)
            steps = run.steps
        del cs, run
        gc.collect()
        fmu_rss.append(_status_kb("VmRSS"))
        if i == 0:
            peak_first = _status_kb("VmHWM")
    peak_fmu = _status_kb("VmHWM")
    path_growth = len(sys.path) - path_before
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
        "fmu": {"rss_kb": fmu_rss, **_growth(fmu_rss, warmup)},
        "sys_path_growth": path_growth,
        "fmu_loaded_once": {"runs": reset_runs, "rss_kb": reset_rss,
                            **_growth(reset_rss, min(warmup, max(reset_runs - 2, 0)))},
        "in_process": {"rss_kb": inproc_rss, **_growth(inproc_rss, warmup)},
        "noise_kb": GROWTH_NOISE_KB,
    }


def memory_bench(plant_fmu, controller_fmu, runs: int = 100, timeout: float = 900.0) -> dict:
    """:func:`measure` in a fresh subprocess; adds the verdict."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    root = Path(__file__).resolve().parent.parent
    proc = subprocess.run(
        [sys.executable, "-m", "bench.memory", str(plant_fmu), str(controller_fmu), str(runs)],
        cwd=root, env=env, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        raise RuntimeError(f"memory worker failed ({proc.returncode}): {proc.stderr[-2000:]}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["growth_per_100_runs_kb"] = 100.0 * out["fmu"]["slope_kb_per_run"]
    out["met"] = out["growth_per_100_runs_kb"] <= GROWTH_NOISE_KB
    return out


if __name__ == "__main__":
    plant, controller, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    print(json.dumps(measure(plant, controller, n)))
