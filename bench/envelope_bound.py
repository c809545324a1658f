"""What the rotor envelope allows on step references: a lower bound on the position RMSE.

Any controller whose commands keep every w_i^2 in [0, w_max^2] moves the vehicle
with bounded torques and thrust. Near hover, with thrust m g and small angles,

- x'''' = g theta_ddot and y'''' = -g phi_ddot, with the pitch and roll torques at
  most b l w_max^2 (one rotor of the pair at w_max, the other stopped), so
  |x''''| <= g b l w_max^2 / Iy and |y''''| <= g b l w_max^2 / Ix;
- z_ddot = u1 / m - g with 0 <= u1 <= 4 b w_max^2.

Relax the real problem: give each step of a piecewise-constant reference the
whole envelope to itself (no other channel shares the rotors), start it at rest,
and drop everything after a window of a few seconds (the error there is >= 0).
Each step is then a chain of n integrators from rest, its top derivative held
constant over each interval of ``dt`` and bounded; the least integral of the
squared error over the window is a box-constrained linear least-squares problem
(:func:`scipy.optimize.lsq_linear`). The sum over the steps, divided by the run's
duration, bounds the mean squared position error of the run from below.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy.optimize import lsq_linear

from quad_fmu.params import VehicleParams
from quad_fmu.references import Reference
from quad_fmu.scenarios import Scenario

#: Intervals the top derivative is constant over [s], and error samples per interval.
DT = 0.02
SAMPLES = 8


def chain_response(order: int, window: float, dt: float = DT,
                   samples: int = SAMPLES) -> tuple[np.ndarray, float]:
    """(G, h): the output of an ``order``-integrator chain from rest at the midpoints
    of ``samples`` sub-intervals of each interval of dt over [0, window], per unit of
    the top derivative on each interval (G[k, j]: sample k, interval j), and the
    sample spacing h (so that sum((G s - r)^2) h is the integral of the squared error).

    A unit held on [t_j, t_j + dt) adds ((t - t_j)_+^n - (t - t_j - dt)_+^n) / n! at t.
    """
    n_int = int(round(window / dt))
    h = dt / samples
    t = (np.arange(n_int * samples) + 0.5) * h
    starts = np.arange(n_int) * dt
    a = np.clip(t[:, None] - starts[None, :], 0.0, None)
    b = np.clip(t[:, None] - starts[None, :] - dt, 0.0, None)
    return (a ** order - b ** order) / math.factorial(order), h


def least_step_error(order: int, lower: float, upper: float, height: float = 1.0,
                     window: float = 6.0, dt: float = DT) -> dict:
    """The least integral of (y - height)^2 over [0, window] for y^(order) in
    [lower, upper], piecewise constant over dt, from rest: the integral [unit^2 s]
    and the optimal top derivative (one value per interval)."""
    if not (lower < 0.0 < upper):
        raise ValueError(f"the bounds must bracket 0, got [{lower!r}, {upper!r}]")
    G, h = chain_response(order, window, dt)
    w = math.sqrt(h)
    sol = lsq_linear(G * w, np.full(G.shape[0], height * w), bounds=(lower, upper),
                     method="bvls", tol=1e-12)
    return {"integral": float(sol.cost * 2.0), "snap": sol.x, "order": order,
            "bounds": (lower, upper), "window": window, "dt": dt}


def channel_bounds(p: VehicleParams) -> dict:
    """Per output: (order, lower, upper) of the integrator chain the envelope allows."""
    top = p.b * p.max_rotor_speed ** 2          # b w_max^2: one rotor's largest force
    torque = p.l * top
    return {"x": (4, -p.g * torque / p.Iy, p.g * torque / p.Iy),
            "y": (4, -p.g * torque / p.Ix, p.g * torque / p.Ix),
            "z": (2, -p.g, 4.0 * top / p.m - p.g)}


def envelope_bound(sc: Scenario, window: float = 6.0) -> dict:
    """Lower bound on the position RMSE of a step scenario for any controller that keeps
    its commands in the envelope of the scenario's vehicle (module docstring).

    Returns the bound [m], the integral per step, and the channel bounds."""
    return {"scenario": sc.name, **_bound(sc.plant_params, sc.ref, sc.stop, window)}


@lru_cache(maxsize=16)
def _bound(plant: VehicleParams, ref: Reference, stop: float, window: float) -> dict:
    bounds = channel_bounds(plant)                    # the vehicle that flies
    level = dict(zip(("x", "y", "z", "psi"), ref(0.0).tolist()))   # before each step
    per_step, total = [], 0.0
    for s in ref.steps:
        if s.output not in bounds:
            continue
        order, lo, hi = bounds[s.output]
        height = s.value - level[s.output]
        level[s.output] = s.value
        span = min(window, stop - s.time)
        if height == 0.0 or span <= 0.0:
            continue
        # A step down is a step up with the bounds mirrored.
        lo_, hi_ = (lo, hi) if height > 0 else (-hi, -lo)
        r = least_step_error(order, lo_ / abs(height), hi_ / abs(height), 1.0, span)
        integral = r["integral"] * height ** 2
        per_step.append({"time": s.time, "output": s.output, "height": height,
                         "integral_m2s": integral})
        total += integral
    return {"rmse_bound_m": math.sqrt(total / stop),
            "integral_m2s": total, "steps": per_step,
            "snap_bound_x": bounds["x"][2], "snap_bound_y": bounds["y"][2],
            "z_accel_bounds": bounds["z"][1:], "window_s": window, "dt_s": DT}
