"""The vehicle matrix: every preset x the bench's references, the tuned RHC against the
controllers an engineer would fly instead, at equal bandwidth, under the vehicle's rotors.

Rows: the vehicles of :data:`quad_fmu.params.VEHICLES` (the paper's ``vcca2015`` and three
real quadrotors); columns: the references of :data:`MATRIX` (the paper's Fig. 3 steps,
hover, circle, figure-eight, a gust, a fast circle and big steps). Each scenario is
flown by :func:`quad_fmu.scenarios.on_vehicle`: the real vehicles with rotor limits at
their own w_max and their motor lag in the plant, the paper's vehicle in the paper's
unconstrained case.

Controllers (:data:`VEHICLE_CONTROLLERS`), each with the same vehicle belief, period and
rotor limits, and each with its hover closed-loop poles at the tuned design
(:data:`quad_fmu.weights.TUNED_TARGETS`):

- ``RHC tuned``: the scenario variant ``"tuned"`` (tuned weights, every addition, the
  vehicle's motor time constant in the observer's model);
- ``SE3``: :class:`quad_fmu.baselines.SE3Control` with feedforward;
- ``CascadedPID``: :class:`quad_fmu.baselines.CascadedPID` with feedforward;
- ``HoverLQR tuned``: :class:`quad_fmu.baselines.HoverLQR` with the tuned Q and R and
  feedforward.

Every baseline's command is clipped to the rotors as a real vehicle clips (the rotor
speeds to [0, w_max]) where the vehicle has rotor limits. A row ``combined faults``
flies every cell again with :data:`quad_fmu.scenarios.COMBINED_FAULTS` at once.

Verdict per cell (:func:`verdicts`): the tuned RHC is not lost, beats the cascaded PID
(position RMSE) and is within 10 % of SE(3) or better. Every cell reports the commands
that leave the rotor envelope (:func:`quad_fmu.metrics.envelope_violations`).
"""
from __future__ import annotations

from dataclasses import replace
from typing import Callable

from quad_fmu.params import VEHICLES
from quad_fmu.scenarios import COMBINED_FAULTS, SCENARIOS, Scenario, on_vehicle, with_faults

from .tracking import CONTROLLERS, position_rmse, run_cell_with

#: The references of the matrix: column name -> the scenario flown (on the paper's
#: vehicle; :func:`quad_fmu.scenarios.on_vehicle` moves it to each preset).
MATRIX: dict[str, Scenario] = {
    "fig3": SCENARIOS["vcca2015-fig3"],
    **{name: SCENARIOS[name] for name in ("hover", "circle", "figure8", "gust", "fast-circle",
                                          "big-steps")},
}

#: A cell of the tuned RHC within this factor of the SE(3) controller's position RMSE
#: counts as a match.
SE3_MARGIN = 1.10


#: Controller name -> factory from a scenario (those of the tracking table).
VEHICLE_CONTROLLERS: dict[str, Callable[[Scenario], object]] = {
    name: CONTROLLERS[name] for name in ("RHC tuned", "SE3", "CascadedPID", "HoverLQR tuned")}


def matrix_scenario(vehicle: str, column: str, faults: bool = False,
                    stop: float | None = None) -> Scenario:
    """The scenario of one cell: the column's scenario on the vehicle, with the combined
    faults if ``faults``, shortened to ``stop`` [s] if given."""
    sc = on_vehicle(MATRIX[column], vehicle)
    if faults:
        sc = with_faults(sc, COMBINED_FAULTS)
    return sc if stop is None else replace(sc, stop=min(stop, sc.stop))


def run_vehicles(vehicles=None, columns=None, controllers=None, *, faults: bool = True,
                 stop: float | None = None, log=None) -> dict:
    """The vehicle matrix.

    Returns ``{"controllers": [...], "columns": [...], "rows": {vehicle: {"faults":
    bool, "cells": {column: {controller: cell}}}}}``, one row per vehicle and, with
    ``faults``, one more per vehicle named ``"<vehicle>+faults"`` (every controller
    under :data:`~quad_fmu.scenarios.COMBINED_FAULTS`). Cells as
    :func:`bench.tracking.run_cell`.
    """
    vehicles = list(VEHICLES) if vehicles is None else list(vehicles)
    columns = list(MATRIX) if columns is None else list(columns)
    ctrl = list(VEHICLE_CONTROLLERS) if controllers is None else list(controllers)
    out = {"controllers": ctrl, "columns": columns, "faults": list(COMBINED_FAULTS),
           "se3_margin": SE3_MARGIN, "rows": {}}
    for name in vehicles:
        for faulted in ((False, True) if faults else (False,)):
            row = f"{name}+faults" if faulted else name
            cells = {}
            for column in columns:
                sc = matrix_scenario(name, column, faulted, stop)
                cells[column] = {}
                for cname in ctrl:
                    cell, _ = run_cell_with(sc, VEHICLE_CONTROLLERS[cname](sc))
                    cells[column][cname] = cell
                    if log:
                        log(f"  {row:22s} {column:12s} {cname:15s} pos RMSE "
                            f"{position_rmse(cell):8.3g} m"
                            f"{'  LOST' if cell['diverged'] else ''}"
                            f"  outside {cell['outside_envelope']}"
                            f"  ({cell['wall_time_s']:.1f} s)")
            out["rows"][row] = {"vehicle": name, "faults": faulted,
                                "real": VEHICLES[name].real, "cells": cells}
    out["verdicts"] = verdicts(out)
    return out


def verdicts(matrix: dict) -> list[dict]:
    """One verdict per cell of the tuned RHC: ``{"row", "column", "rhc", "pid", "se3",
    "lost", "beats_pid", "within_se3", "met", "text"}`` (RMSEs in m, None where the
    controller was not run; a lost baseline is beaten by any controller that is not)."""
    out = []
    for row, data in matrix["rows"].items():
        for column, cells in data["cells"].items():
            rhc = cells.get("RHC tuned")
            if rhc is None:
                continue
            pid, se3 = cells.get("CascadedPID"), cells.get("SE3")
            lost = bool(rhc["diverged"])
            r = position_rmse(rhc)

            def better(other, margin=1.0):
                if other is None:
                    return None
                if other["diverged"]:
                    return not lost
                return (not lost) and r <= margin * position_rmse(other)

            beats_pid = better(pid)
            if pid is not None and not pid["diverged"] and not lost:
                beats_pid = r < position_rmse(pid)
            within_se3 = better(se3, SE3_MARGIN)
            met = (not lost) and beats_pid is not False and within_se3 is not False
            parts = [f"RHC {'lost' if lost else f'{r:.3g} m'}"]
            for label, other in (("PID", pid), ("SE3", se3)):
                if other is not None:
                    parts.append(f"{label} " + ("lost" if other["diverged"]
                                                else f"{position_rmse(other):.3g} m"))
            failed = [w for w, ok in (("lost", not lost), ("does not beat the PID",
                                                           beats_pid is not False),
                                      (f"more than {SE3_MARGIN - 1:.0%} above SE3",
                                       within_se3 is not False)) if not ok]
            out.append({"row": row, "column": column, "rhc": None if lost else r,
                        "pid": None if pid is None or pid["diverged"] else position_rmse(pid),
                        "se3": None if se3 is None or se3["diverged"] else position_rmse(se3),
                        "lost": lost, "beats_pid": beats_pid, "within_se3": within_se3,
                        "met": met,
                        "text": ", ".join(parts) + ("" if met else ": " + "; ".join(failed))})
    return out


def markdown(matrix: dict) -> list[str]:
    """The vehicle matrix as Markdown: per row (vehicle, or vehicle under the combined
    faults) one line per controller with the position RMSE of every column, the
    commands outside the rotor envelope, and the verdict of every cell."""
    ctrls, cols = matrix["controllers"], matrix["columns"]
    out = ["Position RMS error [m] per cell, `lost` = the vehicle was lost; in brackets "
           "the commands outside the rotor envelope (of the cell's steps). Real vehicles "
           "fly with rotor limits at their w_max and their motor lag; `+faults` is the "
           "same row under " + ", ".join(f"`{f}`" for f in matrix["faults"]) + " at once.",
           "", "| vehicle | controller | " + " | ".join(f"`{c}`" for c in cols) + " |",
           "|---|---|" + "---|" * len(cols)]
    for row, data in matrix["rows"].items():
        for cname in ctrls:
            texts = []
            for col in cols:
                cell = data["cells"][col][cname]
                text = "lost" if cell["diverged"] else f"{position_rmse(cell):.3g}"
                if cell["outside_envelope"]:
                    text += f" ({cell['outside_envelope']})"
                texts.append(text)
            out.append(f"| `{row}` | {cname} | " + " | ".join(texts) + " |")
    v = matrix["verdicts"]
    met = sum(1 for x in v if x["met"])
    out += ["", f"Verdict per cell (the tuned RHC never lost, better than the cascaded PID, "
            f"within {SE3_MARGIN - 1:.0%} of SE(3) or better): {met} of {len(v)} cells "
            f"met.", ""]
    missed = [x for x in v if not x["met"]]
    if missed:
        out += ["Cells not met:", ""] + [f"- `{x['row']}` / `{x['column']}`: {x['text']}"
                                         for x in missed]
    else:
        out += ["Every cell met."]
    return out
