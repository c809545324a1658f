"""The one-time tuning of :class:`quad_fmu.baselines.CascadedPID`'s position loops.

Each position axis of the PID is a triple pole at -omega (kd = 3 omega,
kp = 3 omega^2, ki = omega^3). This grid search picked ``omega_xy`` and
``omega_z`` once, on the ``hover`` and ``circle`` scenarios (vcca2015, no rotor
limits, delta = 0.01 s, jacobi algorithm), minimizing

    sum over both runs of RMSE(x) + RMSE(y) + RMSE(z)  +  0.05 * settling time of z in hover

(a hover that never settles within 2 % counts as the run's length), subject to the
commands staying within the rotor limits (w in [0, w_max], w_max = 2 x hover) at
every step of both runs: a point that saturates is rejected, so the gains are
the fastest the rotors can follow on these two manoeuvres. The
defaults of CascadedPID are the result; rerun with ``python -m bench.pid_tuning``.
The inner-loop gains are fixed by bandwidth separation (see the class docstring)
and not searched.
"""
from __future__ import annotations

import itertools

import numpy as np

from quad_fmu.baselines import CascadedPID
from quad_fmu.controller import Status
from quad_fmu.metrics import tracking_metrics
from quad_fmu.scenarios import SCENARIOS

OMEGA_XY = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0)
OMEGA_Z = (1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0)
SETTLING_WEIGHT = 0.05


def score(omega_xy: float, omega_z: float) -> dict:
    """The objective (and its parts) for one pair of position-loop poles."""
    parts = {}
    total = 0.0
    feasible = True
    for name in ("hover", "circle"):
        sc = SCENARIOS[name]
        pid = CascadedPID(sc.controller_params, sc.delta, omega_xy=omega_xy, omega_z=omega_z)
        result = sc.simulate(controller=pid)
        m = tracking_metrics(result, sc.ref.steps, stop=sc.stop)
        saturated = int(np.count_nonzero(result["status"] == Status.SATURATED))
        parts[f"{name}_saturated"] = saturated
        feasible = feasible and saturated == 0 and not m.diverged
        rmse = m.rmse["x"] + m.rmse["y"] + m.rmse["z"]
        parts[name] = rmse
        total += rmse
        if name == "hover":
            settle = m.settling_time.get("z@1")
            parts["hover_z_settling"] = settle
            total += SETTLING_WEIGHT * (sc.stop if settle is None else settle)
    return {"omega_xy": omega_xy, "omega_z": omega_z, "feasible": feasible,
            "objective": total, **parts}


def tune(omega_xy=OMEGA_XY, omega_z=OMEGA_Z) -> list[dict]:
    """Every grid point, best first (feasible ones before the rest)."""
    rows = [score(a, b) for a, b in itertools.product(omega_xy, omega_z)]
    return sorted(rows, key=lambda r: (not r["feasible"], r["objective"]))


if __name__ == "__main__":
    for row in tune()[:10]:
        print(row)
