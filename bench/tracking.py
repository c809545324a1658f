"""Tracking quality: every scenario x every controller, all through the same plant.

Controllers (:data:`CONTROLLERS`):

- ``RHC BL1``, ``RHC BL2``, ``RHC SDC``: the receding-horizon controller with
  each model; ``RHC BL1 literal``: BL1 without the affine term e (the paper as
  printed);
- ``RHC tuned``: BL1 with every addition beyond the paper on and the tuned
  weights (the scenario variant ``"tuned"``, :data:`quad_fmu.scenarios.VARIANTS`);
- ``HoverLQR``: a fixed-gain LQR designed once at hover with the scenario's Q, R (the
  paper's RHC without the re-linearization);
- ``HoverLQR tuned``: the same with the tuned Q and R and feedforward;
- ``SE3``: the geometric tracking controller of Lee, Leok and McClamroch
  (:class:`quad_fmu.baselines.SE3Control`) with feedforward;
- ``CascadedPID``: position PID -> attitude P -> rate P with feedforward
  (:class:`quad_fmu.baselines.CascadedPID`).

The tuned RHC, the tuned hover LQR, SE(3) and the PID have their hover closed-loop poles
at the same design (:data:`quad_fmu.weights.TUNED_TARGETS`), from each vehicle's mass
and inertia.

Each controller gets the scenario's vehicle belief (``controller_params``,
e.g. the mass mismatch), delta and rotor-limit switch; each cell is one
in-process run of :meth:`quad_fmu.scenarios.Scenario.simulate`.

Per cell: RMSE of x, y, z, psi, the largest position error, the settling time
of each step of a piecewise-constant reference (2 % band), the number of held
steps (singular F / failed Riccati), the number of steps whose command needed
rotor speeds outside [0, w_max] (status SATURATED), the number of steps whose
sent command leaves the rotor envelope (:func:`quad_fmu.metrics.envelope_violations`,
whatever rotor_limits is), the RMSE after the first 3 s, and diverged or not
(:func:`quad_fmu.metrics.tracking_metrics`).
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

import numpy as np

from quad_fmu.controller import Status
from quad_fmu.metrics import envelope_violations, tracking_metrics
from quad_fmu.names import OUTPUT_NAMES, REFERENCE_NAMES
from quad_fmu.scenarios import SCENARIOS, Scenario, with_variant

from .envelope_bound import envelope_bound


def _rhc(model: str, literal: bool = False) -> Callable[[Scenario], object]:
    def make(sc: Scenario):
        return sc.with_overrides(model=model, literal=literal).make_controller()
    return make


def _variant(name: str) -> Callable[[Scenario], object]:
    def make(sc: Scenario):
        return with_variant(sc, name).make_controller()
    return make


def _baseline(kind: str, variant: str | None = None) -> Callable[[Scenario], object]:
    def make(sc: Scenario):
        return (sc if variant is None else with_variant(sc, variant)).make_baseline(kind)
    return make


#: Controller name -> factory from a scenario.
CONTROLLERS: dict[str, Callable[[Scenario], object]] = {
    "RHC BL1": _rhc("BL1"),
    "RHC BL2": _rhc("BL2"),
    "RHC SDC": _rhc("SDC"),
    "RHC BL1 literal": _rhc("BL1", literal=True),
    "RHC tuned": _variant("tuned"),
    "HoverLQR": _baseline("HoverLQR"),
    "HoverLQR tuned": _baseline("HoverLQR", "tuned"),
    "SE3": _baseline("SE3"),
    "CascadedPID": _baseline("CascadedPID"),
}

#: Scenarios whose comparison is plotted (the step and the large-yaw ones).
PLOTTED = ("vcca2015-fig3", "yaw180")
#: Scenarios whose side-by-side figure shows the paper's RHC, the tuned one and the PID.
SIDE_BY_SIDE = ("circle", "rotor-limits")
SIDE_BY_SIDE_CONTROLLERS = ("RHC BL1", "RHC tuned", "CascadedPID")


def run_cell(sc: Scenario, controller_name: str) -> tuple[dict, np.ndarray]:
    """One scenario with one controller of :data:`CONTROLLERS`: (metrics dict, result)."""
    return run_cell_with(sc, CONTROLLERS[controller_name](sc))


def run_cell_with(sc: Scenario, controller) -> tuple[dict, np.ndarray]:
    """One scenario with this controller (its interface: ``step``, ``last``,
    ``reset``): (metrics dict, result)."""
    start = time.perf_counter()
    result = sc.simulate(controller=controller)
    wall = time.perf_counter() - start
    m = tracking_metrics(result, sc.ref.steps, stop=sc.stop)
    cell = {
        "rmse": m.rmse,
        "rmse_steady": m.rmse_steady,
        "outside_envelope": envelope_violations(result, sc.controller_params),
        "outside_envelope_after_3s": envelope_violations(result, sc.controller_params,
                                                         after=3.0),
        "max_position_error": m.max_position_error,
        "settling_time": m.settling_time,
        "held": int(result["held_steps"][-1]),
        "saturated": int(np.count_nonzero(result["status"] == Status.SATURATED)),
        "diverged": m.diverged,
        "end_time": float(result["time"][-1]),
        "wall_time_s": wall,
    }
    return cell, result


def run_tracking(scenarios=None, controllers=None, *, stop: float | None = None,
                 plot: bool = False, out_dir=None, log=None) -> dict:
    """The tracking table.

    Parameters
    ----------
    scenarios : iterable of str, optional
        Scenario names (all of :data:`quad_fmu.scenarios.SCENARIOS` if None).
    controllers : iterable of str, optional
        Controller names (all of :data:`CONTROLLERS` if None).
    stop : float, optional
        Shorten every scenario to this duration [s] (tests; None: as defined).
    plot : bool
        Write ``tracking_<scenario>.png`` into ``out_dir`` for the scenarios of
        :data:`PLOTTED` that were run.
    out_dir : path, optional
    log : callable, optional
        Progress messages (str) go here.

    Returns
    -------
    dict: ``{"controllers": [...], "scenarios": {name: {"description", "stop",
    "cells": {controller: cell}}}, "plots": [paths]}``.
    """
    names = list(SCENARIOS) if scenarios is None else list(scenarios)
    ctrl_names = list(CONTROLLERS) if controllers is None else list(controllers)
    out = {"controllers": ctrl_names, "scenarios": {}, "plots": []}
    for name in names:
        sc = SCENARIOS[name]
        if stop is not None:
            sc = sc.with_overrides(stop=stop)
        cells, results = {}, {}
        for cname in ctrl_names:
            cells[cname], results[cname] = run_cell(sc, cname)
            if log:
                c = cells[cname]
                log(f"  {name:14s} {cname:16s} pos RMSE {position_rmse(c):8.3g} m"
                    f"{'  DIVERGED' if c['diverged'] else ''}  ({c['wall_time_s']:.2f} s)")
        out["scenarios"][name] = {"description": sc.description, "stop": sc.stop,
                                  "delta": sc.delta, "cells": cells}
        if plot and name in PLOTTED:
            out["plots"].append(str(plot_comparison(sc, results, Path(out_dir))))
        chosen = {c: results[c] for c in SIDE_BY_SIDE_CONTROLLERS if c in results}
        if plot and name in SIDE_BY_SIDE and len(chosen) > 1:
            out["plots"].append(str(plot_comparison(sc, chosen, Path(out_dir),
                                                    suffix="-side-by-side")))
    return out


#: Position-RMSE targets [m] of the tuned controller (every addition on, one weight
#: set), with the paper's Q = I, R = I under rotor limits as its own row.
QUALITY_TARGETS = {"helix": 0.03, "yaw180": 0.02, "circle": 0.12, "figure8": 0.12,
                   "hover": 0.15, "gust": 0.15, "vcca2015-fig3": 0.28,
                   "rotor-limits-tuned": 0.40}
#: Steady tracking (RMSE after 3 s) of the circle [m], at most.
STEADY_CIRCLE_TARGET = 0.005
#: rotor-limits with Q = I, R = I and the additions: position RMSE [m], at most.
PAPER_WEIGHTS_ROTOR_LIMITS_TARGET = 0.42


def quality_summary(tracking: dict) -> dict:
    """The tuned controller's targets against the tracking table's cells (and one run:
    rotor-limits with the paper's weights and every addition, variant "additions").

    Rows: name, measured, target (text), met, and the PID's figure where it is the
    yardstick ("beats the PID" on every scenario without rotor limits)."""
    cells = {n: v["cells"] for n, v in tracking["scenarios"].items()}
    rows = []

    def tuned(name):
        return cells[name]["RHC tuned"] if name in cells and "RHC tuned" in cells[name] \
            else None

    for name, target in QUALITY_TARGETS.items():
        c = tuned(name)
        if c is not None:
            rows.append({"name": f"{name}: position RMSE [m]", "value": position_rmse(c),
                         "target": f"<= {target:g}", "met": position_rmse(c) <= target})
    for name, per in cells.items():
        c, pid = per.get("RHC tuned"), per.get("CascadedPID")
        if c is None or pid is None or SCENARIOS[name].rotor_limits:
            continue
        rows.append({"name": f"{name}: beats the cascaded PID", "value": position_rmse(c),
                     "target": f"< {position_rmse(pid):.3g} (PID)",
                     "met": position_rmse(c) < position_rmse(pid)})
    fig3, mm = tuned("vcca2015-fig3"), tuned("mass-mismatch")
    if fig3 is not None and mm is not None:
        ratio = position_rmse(mm) / position_rmse(fig3)
        rows.append({"name": "mass-mismatch / vcca2015-fig3", "value": ratio,
                     "target": "within 5 %", "met": abs(ratio - 1.0) <= 0.05})
    for name in ("vcca2015-fig3", "mass-mismatch", "rotor-limits-tuned"):
        c, pid = tuned(name), cells.get(name, {}).get("CascadedPID")
        if c is None:
            continue
        bound = envelope_bound(SCENARIOS[name])["rmse_bound_m"]
        note = f"RHC tuned {position_rmse(c):.3g} ({c['outside_envelope']} commands outside)"
        if pid is not None:
            note += ("; PID diverged" if pid["diverged"] else
                     f"; PID {position_rmse(pid):.3g} ({pid['outside_envelope']} outside)")
        rows.append({"name": f"{name}: position RMSE bound inside the rotor envelope [m]",
                     "value": bound, "target": "report", "met": None, "note": note})
    c = tuned("circle")
    if c is not None:
        steady = float(np.sqrt(sum(c["rmse_steady"][k] ** 2 for k in ("x", "y", "z"))))
        rows.append({"name": "circle: position RMSE after 3 s [m]", "value": steady,
                     "target": f"<= {STEADY_CIRCLE_TARGET:g}",
                     "met": steady <= STEADY_CIRCLE_TARGET})
    for name in ("hover", "circle"):
        c = tuned(name)
        if c is not None:
            rows.append({"name": f"{name}: commands outside the rotor envelope after 3 s",
                         "value": c["outside_envelope_after_3s"], "target": "0",
                         "met": c["outside_envelope_after_3s"] == 0,
                         "note": f"{c['outside_envelope']} in the whole run"})
    if "rotor-limits" in cells:
        sc = with_variant(SCENARIOS["rotor-limits"], "additions")
        result = sc.simulate()
        m = tracking_metrics(result, sc.ref.steps, stop=sc.stop)
        cell = {"rmse": m.rmse}
        held = int(result["held_steps"][-1])
        rows.append({"name": "rotor-limits, Q = I, R = I, every addition: position RMSE [m]",
                     "value": position_rmse(cell),
                     "target": f"<= {PAPER_WEIGHTS_ROTOR_LIMITS_TARGET:g}, never lost, "
                               "no held step",
                     "met": (position_rmse(cell) <= PAPER_WEIGHTS_ROTOR_LIMITS_TARGET
                             and not m.diverged and held == 0),
                     "note": f"lost: {'yes' if m.diverged else 'no'}, held {held}"})
    return {"rows": rows}


def position_rmse(cell: dict) -> float:
    """sqrt(RMSE_x^2 + RMSE_y^2 + RMSE_z^2) [m]: the RMS of the position error."""
    r = cell["rmse"]
    return float(np.sqrt(r["x"] ** 2 + r["y"] ** 2 + r["z"] ** 2))


def plot_comparison(sc: Scenario, results: dict, out_dir: Path, suffix: str = "") -> Path:
    """Four panels (x, y, z, psi) against time, one line per controller, reference dashed.

    The axes are scaled to the reference and the controllers that stayed
    bounded; a diverged controller is drawn until it leaves the frame.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    units = {"x": "m", "y": "m", "z": "m", "psi": "rad"}
    any_result = next(iter(results.values()))
    for ax, out, ref in zip(axes, OUTPUT_NAMES, REFERENCE_NAMES):
        lo = float(np.min(any_result[ref]))
        hi = float(np.max(any_result[ref]))
        for i, (cname, res) in enumerate(results.items()):
            m = tracking_metrics(res, sc.ref.steps, stop=sc.stop)
            label = cname + (" (diverged)" if m.diverged else "")
            # Earlier lines wider, so that coinciding ones stay visible.
            ax.plot(res["time"], res[out], lw=max(2.6 - 0.35 * i, 0.8), label=label)
            if not m.diverged:
                lo, hi = min(lo, float(np.min(res[out]))), max(hi, float(np.max(res[out])))
        longest = max(results.values(), key=len)
        ax.plot(longest["time"], longest[ref], "k:", lw=1.2, label="reference")
        pad = 0.1 * max(hi - lo, 0.1)
        ax.set_ylim(lo - pad, hi + pad)
        ax.set_ylabel(f"{out} [{units[out]}]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, ncol=2, loc="best")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"{sc.name}: {sc.description}", fontsize=10)
    fig.tight_layout()
    path = out_dir / f"tracking_{sc.name}{suffix}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


if __name__ == "__main__":
    import json
    import sys
    table = run_tracking(plot=True, out_dir="out/bench", log=lambda s: print(s, file=sys.stderr))
    print(json.dumps(table, indent=1, default=float))
