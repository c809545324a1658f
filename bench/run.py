"""The whole bench: tracking quality, speed and reliability, written to bench.json and bench.md.

``run_bench`` is what ``python -m bench [--quick] [--out DIR]`` and ``quad-fmu bench``
call (:mod:`bench.__main__`); called without FMUs it builds them into DIR/fmus.
"""
from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from . import memory, reliability, speed, tracking, vehicles
from .report import markdown
from .timing import blas_threads, environment, limit_blas_threads

#: Sizes of the full and the quick bench.
SIZES = {
    False: {"step_steps": 2000, "step_repeats": 7, "closed_loop_repeats": 3,
            "closed_loop_stop": None, "fmu_repeats": 5, "memory_runs": 100,
            "profile_steps": 2000, "long_run_stop": 3600.0, "sweep_runs": 200,
            "sweep_repeats": 3},
    True: {"step_steps": 500, "step_repeats": 3, "closed_loop_repeats": 2,
           "closed_loop_stop": 5.0, "fmu_repeats": 2, "memory_runs": 10,
           "profile_steps": 500, "long_run_stop": 360.0, "sweep_runs": 40,
           "sweep_repeats": 1},
}


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else str(v)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _fmus(plant_fmu, controller_fmu, out_dir: Path):
    """The FMU paths, building them if not given; (None, None, reason) if impossible."""
    if plant_fmu is not None and controller_fmu is not None:
        return Path(plant_fmu), Path(controller_fmu), None
    try:
        from quad_fmu.fmi.build import ensure
    except ImportError as exc:
        return None, None, f"no FMUs given and quad_fmu.fmi.build is not available ({exc})"
    plant, ctrl = ensure(out_dir / "fmus", "python", _log)
    return plant, ctrl, None


def _header(quick: bool, size: dict, out_dir: Path, before, command: str | None) -> dict:
    """The start of bench.json: mode, sizes, command, environment, BLAS threads, targets
    and the notes (a note on quick mode)."""
    data = {"quick": bool(quick), "sizes": size,
            "command": command or ("quad-fmu bench" + (" --quick" if quick else "")
                                   + f" --out {out_dir}"),
            "environment": environment(), "blas_threads_before": before,
            "blas_threads_used": 1, "targets": speed.TARGETS, "notes": []}
    if quick:
        data["notes"].append(
            f"quick mode: controller step over {size['step_steps']} steps x "
            f"{size['step_repeats']} repeats, naive closed loop timed over the first "
            f"{size['closed_loop_stop']:g} s x {size['closed_loop_repeats']}, "
            f"{size['fmu_repeats']} FMU runs, memory over {size['memory_runs']} runs "
            f"(not 100), long flight of {size['long_run_stop']:g} s (not one hour); the "
            "tracking and reliability tables are complete.")
    return data


def _in_process_speed(sp: dict, size: dict, quick: bool, log) -> None:
    """Speed parts 1 and 4 (in process) into ``sp``."""
    log("speed 1: closed loop, fast Riccati path vs Schur every step")
    sp["fast_path_accuracy"] = speed.fast_path_accuracy()
    log("speed 1: controller step, project vs naive")
    sp["controller_step"] = speed.controller_step_speed(size["step_steps"], size["step_repeats"])
    log(f"  median speed-up {sp['controller_step']['speedup_vs_naive']['median']:.1f}x")
    log("speed 1: controller step with every addition on (tuned) beside the paper's")
    sp["tuned_step"] = speed.tuned_step_speed(size["step_steps"], max(3, size["step_repeats"] - 2))
    sp["profile"] = speed.profile_controller_step(size["profile_steps"])
    sp["blas_threads"] = speed.blas_thread_effect(50 if quick else 200)
    log("speed 4: closed loop, project vs naive (solve_ivp), and a DOP853 reference")
    sp["closed_loop"] = speed.closed_loop_vs_naive(size["closed_loop_repeats"],
                                                  size["closed_loop_stop"])
    log(f"  median speed-up {sp['closed_loop']['speedup']['median']:.1f}x")


def _fmus_for_master(plant_fmu, controller_fmu, out_dir: Path):
    """:func:`_fmus`, or (None, None, reason) if the FMPy master is not available."""
    try:
        import quad_fmu.fmi.master  # noqa: F401
        plant, ctrl, reason = _fmus(plant_fmu, controller_fmu, out_dir)
    except ImportError as exc:
        plant = ctrl = None
        reason = f"quad_fmu.fmi.master is not available ({exc})"
    return plant, ctrl, reason


def _fmu_speed(sp: dict, plant: Path, ctrl: Path, native_fmus, size: dict, out_dir: Path,
               log) -> None:
    """Speed parts 2, 3, 6 and 5 (through the FMUs) into ``sp``; a part that raises is
    recorded as its error."""
    log("speed 2, 3: closed loop through the FMUs")
    try:
        sp["fmu"] = speed.fmu_speed(plant, ctrl, size["fmu_repeats"])
        log(f"  real-time factor {sp['fmu']['real_time_factor']['median']:.0f}x")
    except Exception as exc:          # report, never fake a number
        sp["fmu"] = {"error": f"{type(exc).__name__}: {exc}"}
    log("speed 6: native FMUs vs pythonfmu FMUs vs in process, side by side")
    try:
        if native_fmus is None:
            from quad_fmu.fmi.build import ensure
            native_fmus = ensure(out_dir / "fmus", "native", log)
        sp["native"] = speed.fmu_kinds_speed(tuple(native_fmus), (plant, ctrl),
                                             size["fmu_repeats"])
        rt = sp["native"]["real_time_factor"]
        log(f"  real-time factor native {rt['native']['median']:.0f}x, "
            f"python {rt['python']['median']:.0f}x")
    except Exception as exc:          # report, never fake a number
        sp["native"] = {"error": f"{type(exc).__name__}: {exc}"}
    log("speed 7: the master's own cost, the native loop beside the C host")
    try:
        if native_fmus is None:
            from quad_fmu.fmi.build import ensure
            native_fmus = ensure(out_dir / "fmus", "native", log)
        sp["master"] = speed.master_floor(tuple(native_fmus), size["fmu_repeats"],
                                          out_dir=out_dir)
        log(f"  master / C host {sp['master']['over_host']['lean']['median']:.2f}")
    except Exception as exc:          # report, never fake a number
        sp["master"] = {"error": f"{type(exc).__name__}: {exc}"}
    log(f"speed 5: memory over {size['memory_runs']} runs (subprocess)")
    try:
        sp["memory"] = memory.memory_bench(plant, ctrl, size["memory_runs"])
    except Exception as exc:
        sp["memory"] = {"error": f"{type(exc).__name__}: {exc}"}
    log(f"speed 5: a {size['long_run_stop']:g} s flight through the FMUs (subprocess)")
    try:
        sp["long_run"] = memory.long_run_bench(plant, ctrl, size["long_run_stop"])
    except Exception as exc:
        sp["long_run"] = {"error": f"{type(exc).__name__}: {exc}"}


def _sweep(plant, reason: str | None, size: dict, log) -> dict:
    """The sweep throughput through the pythonfmu FMUs; not done without FMUs."""
    log("sweeps: throughput with 1 and with 2 dask workers (through the pythonfmu FMUs)")
    if reason:
        return {"not_done": reason}
    try:
        from . import sweep
        return sweep.sweep_bench(runs=size["sweep_runs"], repeats=size["sweep_repeats"],
                                 fmus="python", fmu_dir=Path(plant).parent)
    except Exception as exc:          # report, never fake a number
        return {"error": f"{type(exc).__name__}: {exc}"}


def _write(data: dict, out_dir: Path, start: float, log) -> dict:
    """Finish ``data`` (BLAS threads, load average, wall time), write bench.json and
    bench.md; returns the data as written."""
    data["blas_threads_end"] = blas_threads()
    data["load_average_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    data["wall_time_s"] = time.perf_counter() - start
    data = _jsonable(data)
    (out_dir / "bench.json").write_text(json.dumps(data, indent=1) + "\n")
    (out_dir / "bench.md").write_text(markdown(data))
    log(f"bench written to {out_dir}/bench.json, bench.md ({data['wall_time_s']:.0f} s)")
    return data


def run_bench(quick: bool = False, out_dir="out/bench", plant_fmu=None, controller_fmu=None,
              *, native_fmus: tuple | None = None, plot: bool = True, progress: bool = True,
              command: str | None = None) -> dict:
    """Run the bench; write ``out_dir/bench.json``, ``out_dir/bench.md`` and the plots.

    Parameters
    ----------
    quick : bool
        Fewer repeats and shorter timed runs (about a minute); the tracking
        table is complete either way.
    out_dir : path
    plant_fmu, controller_fmu : path, optional
        The built FMUs for the parts through FMPy; built into out_dir/fmus if
        None and ``quad_fmu.fmi.build`` exists, else those parts are reported as
        not done.
    native_fmus : (plant, controller), optional
        The native FMUs, for part 6 (native vs pythonfmu vs in process); built
        into out_dir/fmus/native if None and the FMI layer is there.
    plot : bool
        Write the comparison plots of the step and the large-yaw scenarios.
    progress : bool
        Progress messages on stderr.

    Returns
    -------
    dict: everything written to bench.json.
    """
    log = _log if progress else (lambda msg: None)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    size = SIZES[bool(quick)]
    start = time.perf_counter()
    before = limit_blas_threads(1)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")    # for subprocesses
    data = _header(quick, size, out_dir, before, command)

    log("tracking: every scenario x every controller")
    data["tracking"] = tracking.run_tracking(plot=plot, out_dir=out_dir, log=log)
    data["quality"] = tracking.quality_summary(data["tracking"])
    log("vehicles: every preset x the matrix's references, with and without the "
        "combined faults")
    data["vehicles"] = vehicles.run_vehicles(log=log)

    sp = data["speed"] = {}
    _in_process_speed(sp, size, quick, log)
    plant, ctrl, reason = _fmus_for_master(plant_fmu, controller_fmu, out_dir)
    if reason:
        sp["fmu"] = {"not_done": reason}
        sp["memory"] = {"not_done": reason}
        sp["long_run"] = {"not_done": reason}
        data["notes"].append(f"parts 2, 3, 5 and the FMU part of the reliability table not "
                             f"done: {reason}")
    else:
        data["fmus"] = {"plant": str(plant), "controller": str(ctrl)}
        _fmu_speed(sp, plant, ctrl, native_fmus, size, out_dir, log)

    log("reliability: every fault, in process; a few through the FMUs")
    data["reliability"] = reliability.run_reliability(
        plant_fmu=None if reason else plant, controller_fmu=None if reason else ctrl,
        plot=plot, out_dir=out_dir, log=log)
    data["sweep"] = _sweep(plant, reason, size, log)
    return _write(data, out_dir, start, log)
