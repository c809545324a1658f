"""Reliability: every named fault, flown by the receding-horizon controller.

Each fault of :data:`quad_fmu.scenarios.FAULTS` is switched on
(:func:`~quad_fmu.scenarios.with_fault`) in a base scenario and flown with the
scenario's receding-horizon controller (BL1, Q = I, R = I), in process
(:meth:`~quad_fmu.scenarios.Scenario.simulate`; the FMU path gives the same
run bit for bit). The bases (:data:`BASES`):

- ``hover`` (take off to 1 m and hold, 10 s) with every fault;
- ``vcca2015-fig3`` (the paper's steps, 20 s) with every fault except the
  actuator ones (:data:`ACTUATOR_FAULTS`): those switch rotor limits on, and
  with rotor limits alone the step scenario already loses the vehicle (the
  ``rotor-limits`` scenario of the tracking table), so its rows would measure
  the step references, not the fault.

Each base is also flown without a fault, for comparison. Per run: diverged or
not (:func:`quad_fmu.metrics.tracking_metrics`), RMSE of x, y, z, psi, the
largest position error, held steps (singular F or failed Riccati), saturated
steps, the worst relative Riccati residual
(``controller.diagnostics.worst_riccati_residual``), and whether the run raised
an exception or recorded a value that is not finite (both must be none).

A few faults (:data:`FMU_FAULTS`) are also flown through the two FMUs with the
FMPy master, loaded once and reset between runs, and compared with the
in-process run column by column.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from quad_fmu.controller import Status
from quad_fmu.metrics import tracking_metrics
from quad_fmu.records import RESULT_COLUMNS
from quad_fmu.scenarios import FAULTS, SCENARIOS, Scenario, with_fault

#: Faults that switch rotor limits on (actuator faults).
ACTUATOR_FAULTS = ("motor-lag", "weak-rotor", "low-rotor-limit")

#: Base scenario -> the faults flown on it.
BASES: dict[str, tuple[str, ...]] = {
    "hover": tuple(FAULTS),
    "vcca2015-fig3": tuple(f for f in FAULTS if f not in ACTUATOR_FAULTS),
}

#: Faults also flown through the FMUs (on hover): one of each kind.
FMU_FAULTS = ("sensor-noise", "wind-turbulence", "mismatch-30", "weak-rotor",
              "low-rotor-limit", "roll60")

#: Name of the run without a fault in the table.
NO_FAULT = "none"


def _non_finite_columns(result: np.ndarray) -> list[str]:
    return [c for c in result.dtype.names if not np.all(np.isfinite(result[c]))]


def run_fault(sc: Scenario) -> tuple[dict, np.ndarray | None]:
    """One run of a scenario (a fault switched on) in process: (the table's row, result).

    Never raises: an exception of the run is reported in the row's ``exception``
    (and the result is None).
    """
    controller = sc.make_controller()
    start = time.perf_counter()
    try:
        result = sc.simulate(controller)
    except Exception as exc:            # reported, never hidden
        return {"exception": f"{type(exc).__name__}: {exc}", "non_finite": None,
                "diverged": None, "wall_time_s": time.perf_counter() - start}, None
    wall = time.perf_counter() - start
    m = tracking_metrics(result, sc.ref.steps, stop=sc.stop)
    d = controller.diagnostics
    return {
        "diverged": m.diverged,
        "end_time": float(result["time"][-1]),
        "rmse": m.rmse,
        "max_position_error": m.max_position_error,
        "held": int(d.held),
        "saturated": int(np.count_nonzero(result["status"] == Status.SATURATED)),
        "worst_riccati_residual": float(d.worst_riccati_residual),
        "steps": int(d.steps),
        "exception": None,
        "non_finite": _non_finite_columns(result),
        "wall_time_s": wall,
    }, result


def _fmu_runs(base: Scenario, faults, plant_fmu, controller_fmu, log) -> dict:
    """The faults through the FMUs, each compared with its in-process run."""
    from quad_fmu.fmi.errors import CosimError
    from quad_fmu.fmi.master import CoSimulation

    out = {"base": base.name, "stop": base.stop, "faults": {}}
    with CoSimulation(plant_fmu, controller_fmu) as cs:
        out["load_time_s"] = cs.load_time
        for name in faults:
            sc = with_fault(base, name)
            cell: dict = {"error": None}
            try:
                run = cs.run(sc)
            except CosimError as exc:       # reported, never hidden
                cell["error"] = str(exc)
                out["faults"][name] = cell
                continue
            ref = sc.simulate()
            fmu = run.result
            same_length = len(fmu) == len(ref)
            n = min(len(fmu), len(ref))
            diff = max(float(np.max(np.abs(fmu[c][:n].astype(float) - ref[c][:n])))
                       for c in RESULT_COLUMNS)
            identical = same_length and all(np.array_equal(fmu[c], ref[c])
                                            for c in RESULT_COLUMNS)
            m = tracking_metrics(fmu, sc.ref.steps, stop=sc.stop)
            cell.update(steps=run.steps, stopped_early=run.stopped_early,
                        diverged=m.diverged, non_finite=_non_finite_columns(fmu),
                        held=int(fmu["held_steps"][-1]),
                        saturated=int(np.count_nonzero(fmu["status"] == Status.SATURATED)),
                        max_difference_to_in_process=diff, identical_to_in_process=identical,
                        real_time_factor=run.real_time_factor)
            out["faults"][name] = cell
            if log:
                log(f"  FMU {sc.name:28s} {'identical' if identical else f'differs {diff:.3g}'}"
                    f"{'  DIVERGED' if m.diverged else ''}")
    return out


def run_reliability(bases: dict[str, tuple[str, ...]] | None = None, *,
                    stop: float | None = None, plant_fmu=None, controller_fmu=None,
                    fmu_faults=FMU_FAULTS, plot: bool = False, out_dir=None,
                    log=None) -> dict:
    """The reliability table.

    Parameters
    ----------
    bases : dict, optional
        Base scenario name -> fault names (:data:`BASES` if None).
    stop : float, optional
        Shorten every run to this duration [s] (tests; None: as defined).
    plant_fmu, controller_fmu : path, optional
        The built FMUs; the FMU part is left out (reported as not done) without them.
    fmu_faults : iterable of str
        The faults flown through the FMUs, on hover.
    plot : bool
        Write ``reliability_<base>.png`` (position error against time, one line
        per fault) into ``out_dir``.
    out_dir : path, optional
    log : callable, optional
        Progress messages (str).

    Returns
    -------
    dict: ``{"bases": {base: {"description", "stop", "faults": {fault: row}}},
    "fmu": {...}, "summary": {...}, "plots": [...]}``; a row as :func:`run_fault`
    returns it, the run without a fault under :data:`NO_FAULT`.
    """
    bases = BASES if bases is None else bases
    out: dict = {"bases": {}, "plots": []}
    for base, faults in bases.items():
        sc0 = SCENARIOS[base] if stop is None else SCENARIOS[base].with_overrides(stop=stop)
        rows, results = {}, {}
        for name in (NO_FAULT, *faults):
            sc = sc0 if name == NO_FAULT else with_fault(sc0, name)
            rows[name], result = run_fault(sc)
            if plot and result is not None:
                results[name] = result
            if log:
                r = rows[name]
                state = ("EXCEPTION " + r["exception"]) if r["exception"] else \
                    ("DIVERGED" if r["diverged"] else "ok")
                log(f"  {base:14s} {name:16s} {state}  ({r['wall_time_s']:.2f} s)")
        out["bases"][base] = {"description": sc0.description, "stop": sc0.stop,
                              "delta": sc0.delta, "faults": rows}
        if plot:
            out["plots"].append(str(plot_position_errors(base, results, Path(out_dir))))
    every = [r for b in out["bases"].values() for r in b["faults"].values()]
    out["summary"] = {
        "runs": len(every),
        "exceptions": sum(1 for r in every if r["exception"]),
        "runs_with_non_finite_values": sum(1 for r in every if r["non_finite"]),
        "diverged": sorted(f"{b}+{f}" for b, v in out["bases"].items()
                           for f, r in v["faults"].items() if r["diverged"]),
    }
    if plant_fmu is None or controller_fmu is None:
        out["fmu"] = {"not_done": "no FMUs given"}
    else:
        sc = SCENARIOS["hover"] if stop is None else SCENARIOS["hover"].with_overrides(stop=stop)
        try:
            out["fmu"] = _fmu_runs(sc, fmu_faults, plant_fmu, controller_fmu, log)
        except Exception as exc:            # reported, never hidden
            out["fmu"] = {"error": f"{type(exc).__name__}: {exc}"}
    return out


def plot_position_errors(base: str, results: dict, out_dir: Path) -> Path:
    """Position error against time, one line per fault, on a log scale."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(9, 5))
    colors = plt.get_cmap("tab20")
    for i, (name, res) in enumerate(results.items()):
        err = np.sqrt(sum((res[c] - res[f"{c}_ref"]) ** 2 for c in ("x", "y", "z")))
        ax.semilogy(res["time"], np.maximum(err, 1e-6), lw=2.4 if name == NO_FAULT else 1.1,
                    color="k" if name == NO_FAULT else colors(i % 20), label=name)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position error [m]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=3)
    ax.set_title(f"{base}: every fault, receding-horizon controller (BL1)", fontsize=10)
    fig.tight_layout()
    path = out_dir / f"reliability_{base}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


if __name__ == "__main__":
    import json
    import sys
    plant, controller = sys.argv[1:3] if len(sys.argv) == 3 else (None, None)
    table = run_reliability(plant_fmu=plant, controller_fmu=controller,
                            log=lambda s: print(s, file=sys.stderr))
    print(json.dumps(table, indent=1, default=float))
