"""The cascaded PID's gains, derived, and the one choice left: its integrator poles.

:class:`quad_fmu.baselines.CascadedPID` no longer has grid-searched gains: each
vehicle's gains follow from its mass and inertia and the design polynomials of the
receding-horizon controller's tuned weights (:func:`quad_fmu.baselines.design_polynomials`),
so that its hover closed-loop poles are the receding-horizon controller's and
:class:`~quad_fmu.baselines.SE3Control`'s, plus one real pole per position axis for
its integrator, at -integral_ratio * w (w_xy for x and y, w_z for z). The default
``integral_ratio`` 0.5 is the choice :func:`integral_study` documents: it compares
ratios on the ``hover``, ``gust`` and ``circle`` scenarios on every vehicle (without
rotor limits, and on the real vehicles with their rotor limits and motor lag,
:func:`quad_fmu.scenarios.on_vehicle`), the reference's closed-form derivatives
given to the controller. Measured (position RMSE of the whole run [m], ratios 0.25,
0.5, 0.75, 1.0): hover 0.153, 0.169, 0.185, 0.196 on every vehicle without limits
(a faster integrator adds overshoot through its zero); the gust after 3 s on
vcca2015 0.274, 0.237, 0.210, 0.191 (a faster one rejects it sooner); the circle on
the Crazyflie with its rotor limits 0.164, 0.173, 0.906, 0.909 (from 0.75 on it
loses the circle after the take-off). 0.5 is the fastest integrator that keeps the
Crazyflie on its circle. The gains in normalized units (per m and per I) are the
same on every vehicle; the torques scale with I. Rerun with
``python -m bench.pid_tuning`` (about a minute).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from quad_fmu.baselines import CascadedPID, SE3Control
from quad_fmu.controller import Status
from quad_fmu.metrics import tracking_metrics
from quad_fmu.params import PRESETS, VEHICLES
from quad_fmu.scenarios import SCENARIOS, on_vehicle
from quad_fmu.simulate import simulate

INTEGRAL_RATIOS = (0.25, 0.5, 0.75, 1.0)
STUDY_SCENARIOS = ("hover", "gust", "circle")


def gains() -> list[dict]:
    """The derived gains of both baselines on every preset (SI units, see the class
    docstrings)."""
    rows = []
    for name, p in PRESETS.items():
        se3, pid = SE3Control(p), CascadedPID(p)
        rows.append({"vehicle": name,
                     "se3_Kx": se3.Kx.tolist(), "se3_Kv": se3.Kv.tolist(),
                     "se3_kR": se3.kR.tolist(), "se3_kW": se3.kW.tolist(),
                     "pid_kp": pid.kp.tolist(), "pid_kd": pid.kd.tolist(),
                     "pid_ki": pid.ki.tolist(), "pid_k_att": float(pid.k_att),
                     "pid_k_rate": float(pid.k_rate), "pid_k_att_yaw": float(pid.k_att_yaw),
                     "pid_k_rate_yaw": float(pid.k_rate_yaw)})
    return rows


def score(vehicle: str, scenario: str, integral_ratio: float, limits: bool) -> dict:
    """Position RMSE (whole run and after 3 s) and saturated steps of one run."""
    base = SCENARIOS[scenario]
    sc = on_vehicle(base, vehicle) if limits else dataclasses.replace(base, preset=vehicle)
    pid = CascadedPID(sc.controller_params, sc.delta, rotor_limits=sc.rotor_limits,
                      integral_ratio=integral_ratio)
    derivatives = sc.ref.rates if sc.ref.derivatives is not None else None
    result = simulate(pid, sc.ref, plant=sc.make_plant(), delta=sc.delta, stop=sc.stop,
                      algorithm=sc.algorithm, force=sc.force,
                      reference_derivatives=derivatives)
    m = tracking_metrics(result, sc.ref.steps, stop=sc.stop)

    def pos(r):
        return math.sqrt(r["x"] ** 2 + r["y"] ** 2 + r["z"] ** 2)

    return {"vehicle": vehicle, "scenario": scenario, "limits": sc.rotor_limits,
            "integral_ratio": integral_ratio, "rmse": pos(m.rmse),
            "rmse_steady": pos(m.rmse_steady), "diverged": m.diverged,
            "saturated": int(np.count_nonzero(result["status"] == Status.SATURATED))}


def integral_study(ratios=INTEGRAL_RATIOS, scenarios=STUDY_SCENARIOS,
                   vehicles=tuple(PRESETS)) -> list[dict]:
    """Every (vehicle, rotor limits, scenario, ratio); rotor limits only on the real
    vehicles (:data:`quad_fmu.params.VEHICLES`)."""
    rows = []
    for v in vehicles:
        for limits in ((False, True) if VEHICLES[v].real else (False,)):
            for s in scenarios:
                rows += [score(v, s, r, limits) for r in ratios]
    return rows


if __name__ == "__main__":
    for row in gains():
        print(row)
    for row in integral_study():
        print(f"{row['vehicle']:14s} {'limits' if row['limits'] else 'free':6s} "
              f"{row['scenario']:7s} ratio {row['integral_ratio']:.2f}  "
              f"rmse {row['rmse']:.4f}  after 3 s {row['rmse_steady']:.4f}  "
              f"saturated {row['saturated']:4d}  diverged {row['diverged']}", flush=True)
