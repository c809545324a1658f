"""Sweep throughput on dask: runs per second with 1 and with 2 local workers, the
scheduling overhead per run, and the memory of each worker over the sweep.

:func:`sweep_bench` starts one ``LocalCluster`` per worker count (start-up not
counted), warms each up with one sweep (each worker loads the FMUs once), then
runs the same sweep ``repeats`` times on each, interleaved (1, 2, 1, 2, ...: a load
that drifts on a shared machine hits both) (``runs`` runs of ``stop`` seconds of the
``hover`` scenario, a grid over ``q``), each into a fresh folder, and reports
the median and the spread (min, max) of the rate, the speed-up of 2 workers over
1 (target >= 1.7), the worker time a run takes (longer with 2 workers when they do
not each get a core: the machine's other load, not dask), the overhead (1 - worker busy time / (elapsed x workers):
scheduling, transfer, the idle tail) and each worker's resident memory after
each of its tasks (flat: the growth from the first to the last task).

    python -m bench.sweep [--runs N] [--repeats K] [--in-process]

The machine may be shared: the spread says how much to trust the medians.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
from contextlib import ExitStack
from pathlib import Path

import numpy as np


def _spec(runs: int, stop: float, in_process: bool, fmus: str):
    from quad_fmu.sweep import parse_spec
    return parse_spec({"sweep": {"name": "bench", "scenario": "hover", "stop": stop,
                                 "in_process": in_process, "fmus": fmus,
                                 "metrics": ["rmse", "max_position_error", "diverged"]},
                       "parameters": {"q": {"start": 0.5, "stop": 2.0, "count": runs}}})


def _spin(n: int) -> float:
    import time
    t = time.perf_counter()
    x = 0
    for i in range(n):
        x += i * i
    return time.perf_counter() - t


def cpu_ceiling(n: int = 3_000_000) -> float:
    """The speed-up two processes of plain Python get on this machine right now (the
    ceiling of the 2-worker speed-up while others share it): work of 2 x n in two
    processes against n in one, as a rate ratio."""
    import time
    from concurrent.futures import ProcessPoolExecutor
    with ProcessPoolExecutor(2) as pool:
        list(pool.map(_spin, [10_000, 10_000]))          # start both
        one = min(_spin(n) for _ in range(2))
        t = time.perf_counter()
        list(pool.map(_spin, [n, n]))
        two = time.perf_counter() - t
    return 2 * one / two


def _spread(xs: list[float]) -> dict:
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "n": len(xs)}


def _memory(series: list[float], runs: int) -> dict:
    """A worker's RSS after each of its tasks: first, last, growth, slope per run."""
    x = np.arange(len(series), dtype=float)
    slope = float(np.polyfit(x, series, 1)[0]) if len(series) > 2 else 0.0
    per_task = runs / max(len(series), 1)
    return {"first": series[0], "last": series[-1], "max": max(series),
            "growth": series[-1] - series[0], "tasks": len(series),
            "slope_kb_per_run": 1024.0 * slope / per_task}


def sweep_bench(runs: int = 40, stop: float = 0.5, repeats: int = 3, workers=(1, 2), *,
                in_process: bool = False, fmus: str = "python", fmu_dir=None,
                plot: bool = False, out_dir=None) -> dict:
    """Throughput, overhead and worker memory of a sweep with each worker count."""
    from distributed import Client

    from quad_fmu.sweep import run_sweep
    from quad_fmu.sweep.runner import fmu_paths, local_cluster
    spec = _spec(runs, stop, in_process, fmus)
    if not in_process:
        fmu_paths(fmus, fmu_dir)                 # build once, before timing
    out: dict = {"runs": runs, "stop": stop, "repeats": repeats,
                 "runner": spec.runner, "by_workers": {}, "load_average": [os.getloadavg()]}
    with tempfile.TemporaryDirectory(prefix="sweep_bench_") as tmp, ExitStack() as stack:
        clients = {}
        for n in workers:                        # every cluster up and warm first
            cluster = stack.enter_context(local_cluster(n))
            clients[n] = stack.enter_context(Client(cluster))
            run_sweep(spec, Path(tmp) / f"warm{n}", client=clients[n], fmu_dir=fmu_dir,
                      progress=False)
        got = {n: {"rates": [], "overhead": [], "per_run": [], "run_ms": [], "rss": {}}
               for n in workers}
        for k in range(repeats):                 # interleaved: drifting load hits both
            for n in workers:
                o = run_sweep(spec, Path(tmp) / f"w{n}-{k}", client=clients[n],
                              fmu_dir=fmu_dir, progress=False)
                g = got[n]
                g["rates"].append(o.runs_per_s)
                g["overhead"].append(o.overhead_fraction)
                g["per_run"].append(o.overhead_per_run_ms)
                g["run_ms"].append(1e3 * o.busy_s / o.ran)
                g["batch"], g["tasks"] = o.batch_size, o.tasks
                for w, series in o.rss_mb.items():
                    g["rss"].setdefault(w, []).extend(series)
            out["load_average"].append(os.getloadavg())
        for n, g in got.items():
            out["by_workers"][n] = {
                "runs_per_s": _spread(g["rates"]), "overhead_fraction": _spread(g["overhead"]),
                "overhead_per_run_ms": _spread(g["per_run"]),
                "worker_ms_per_run": _spread(g["run_ms"]), "batch_size": g["batch"],
                "tasks": g["tasks"],
                "rss_mb": {w: _memory(s, runs * repeats) for w, s in g["rss"].items()}}
    out["cpu_ceiling_2_processes"] = cpu_ceiling()
    if 1 in out["by_workers"] and 2 in out["by_workers"]:
        one = out["by_workers"][1]["runs_per_s"]["median"]
        two = out["by_workers"][2]["runs_per_s"]["median"]
        out["speedup_2_over_1"] = two / one
        out["speedup_target_met"] = two / one >= 1.7
    if plot and out_dir is not None:
        _plot(out, Path(out_dir))
    return out


def _plot(data: dict, out_dir: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out_dir.mkdir(parents=True, exist_ok=True)
    ns = sorted(data["by_workers"])
    med = [data["by_workers"][n]["runs_per_s"]["median"] for n in ns]
    lo = [m - data["by_workers"][n]["runs_per_s"]["min"] for m, n in zip(med, ns)]
    hi = [data["by_workers"][n]["runs_per_s"]["max"] - m for m, n in zip(med, ns)]
    fig, ax = plt.subplots(figsize=(4, 3))
    ax.bar([str(n) for n in ns], med, yerr=[lo, hi], capsize=4)
    ax.set_xlabel("workers")
    ax.set_ylabel("runs / s")
    path = out_dir / "sweep_throughput.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def markdown(data: dict) -> str:
    lines = [f"Sweep throughput ({data['runner']}, {data['runs']} runs of {data['stop']:g} s, "
             f"{data['repeats']} repeats; median [min, max]; shared machine)", "",
             "| workers | runs/s | overhead | overhead/run | worker ms/run | batch | "
             "worker RSS first -> last |",
             "|---|---|---|---|---|---|---|"]
    for n, d in sorted(data["by_workers"].items()):
        r, o, p = d["runs_per_s"], d["overhead_fraction"], d["overhead_per_run_ms"]
        w = d["worker_ms_per_run"]
        mem = "; ".join(f"{m['first']:.0f} -> {m['last']:.0f} MB ({m['slope_kb_per_run']:+.1f} "
                        f"kB/run)" for m in d["rss_mb"].values())
        lines.append(f"| {n} | {r['median']:.2f} [{r['min']:.2f}, {r['max']:.2f}] | "
                     f"{100 * o['median']:.1f} % [{100 * o['min']:.1f}, {100 * o['max']:.1f}] | "
                     f"{p['median']:.1f} ms [{p['min']:.1f}, {p['max']:.1f}] | "
                     f"{w['median']:.1f} [{w['min']:.1f}, {w['max']:.1f}] | "
                     f"{d['batch_size']} x {d['tasks']} | {mem} |")
    lines.append("\nload average (1, 5, 15 min) before and after each repeat: "
                 + "; ".join("/".join(f"{v:.1f}" for v in la) for la in data["load_average"]))
    if "speedup_2_over_1" in data:
        lines.append(f"\nspeed-up 2 over 1 worker: {data['speedup_2_over_1']:.2f} "
                     f"(target 1.7: {'met' if data['speedup_target_met'] else 'not met'}); "
                     f"two plain Python processes got {data['cpu_ceiling_2_processes']:.2f} "
                     f"on this machine just after")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.sweep", description=__doc__.split("\n")[0])
    p.add_argument("--runs", type=int, default=40)
    p.add_argument("--stop", type=float, default=0.5)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--in-process", action="store_true")
    p.add_argument("--out", help="also write sweep_bench.json (and the figure) here")
    args = p.parse_args(argv)
    data = sweep_bench(args.runs, args.stop, args.repeats, in_process=args.in_process,
                       plot=args.out is not None, out_dir=args.out)
    print(markdown(data))
    if args.out:
        (Path(args.out) / "sweep_bench.json").write_text(json.dumps(data, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
