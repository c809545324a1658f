"""What a user would write without this project: the baselines of the speed bench.

- :class:`NaiveRHC`: the paper's controller step written directly, BL1 with a
  central finite-difference Jacobian of f and
  ``scipy.linalg.solve_continuous_are`` from scratch at every step. Same
  interface as :class:`quad_fmu.controller.RecedingHorizonController`
  (``last``, ``step``, ``reset``), so it runs in the same closed loop.
- :func:`ivp_closed_loop`: the closed loop with ``scipy.integrate.solve_ivp``
  over every period, the control computed from x(t_k) applied from t_{k+1}
  (the paper's Fig. 2, the ``"jacobi"`` algorithm). With
  :class:`NaiveRHC` and a user's tolerances it is the naive closed loop; with
  the project's controller and DOP853 at rtol 1e-10 it is the accuracy
  reference of the plant trajectory.
"""
from __future__ import annotations

import numpy as np
import scipy.integrate
import scipy.linalg

from quad_fmu.controller import ControlStep, Status
from quad_fmu.dynamics import f, hover_input
from quad_fmu.rotor_map import rotor_speeds_from_u
from quad_fmu.linear_models import output_matrix
from quad_fmu.names import N_INPUTS, N_OUTPUTS, N_STATES, STATE_NAMES
from quad_fmu.params import VCCA2015, VehicleParams
from quad_fmu.records import RESULT_COLUMNS, to_structured


class NaiveRHC:
    """The receding-horizon step as a user would write it (BL1, no safeguards).

    Parameters
    ----------
    params : VehicleParams
    Q : (12, 12) array
    R : (4, 4) array
    h : float
        Relative finite-difference step; central differences with step
        h * max(1, |value|) per coordinate.
    """

    def __init__(self, params: VehicleParams = VCCA2015, Q=None, R=None, h: float = 1e-6):
        self.params = params
        self.Q = np.eye(N_STATES) if Q is None else np.asarray(Q, dtype=float)
        self.R = np.eye(N_INPUTS) if R is None else np.asarray(R, dtype=float)
        self.h = h
        self.C = output_matrix()
        self.reset()

    def reset(self) -> None:
        u = hover_input(self.params)
        self._last = ControlStep(u, rotor_speeds_from_u(u, self.params)[0], Status.OK)

    @property
    def last(self) -> ControlStep:
        return self._last

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A = df/dx (12, 12) and B = df/du (12, 4) by central differences."""
        p = self.params
        A = np.empty((N_STATES, N_STATES))
        for i in range(N_STATES):
            step = self.h * max(1.0, abs(x[i]))
            xp, xm = x.copy(), x.copy()
            xp[i] += step
            xm[i] -= step
            A[:, i] = (f(xp, u, p) - f(xm, u, p)) / (2.0 * step)
        B = np.empty((N_STATES, N_INPUTS))
        for j in range(N_INPUTS):
            step = self.h * max(1.0, abs(u[j]))
            up, um = u.copy(), u.copy()
            up[j] += step
            um[j] -= step
            B[:, j] = (f(x, up, p) - f(x, um, p)) / (2.0 * step)
        return A, B

    def step(self, x: np.ndarray, y_ref: np.ndarray) -> ControlStep:
        x = np.asarray(x, dtype=float)
        u_v = self._last.u
        A, B = self.jacobians(x, u_v)
        e = f(x, u_v, self.params) - A @ x - B @ u_v
        F = np.block([[A, B], [self.C, np.zeros((N_OUTPUTS, N_INPUTS))]])
        steady = np.linalg.solve(F, np.concatenate((-e, y_ref)))
        x_s, u_s = steady[:N_STATES], steady[N_STATES:]
        L = scipy.linalg.solve_continuous_are(A, B, self.Q, self.R)
        K = np.linalg.solve(self.R, B.T @ L)
        u = u_s - K @ (x - x_s)
        w, saturated = rotor_speeds_from_u(u, self.params)
        self._last = ControlStep(u, w, Status.SATURATED if saturated else Status.OK)
        return self._last


def ivp_closed_loop(scenario, controller, *, method: str = "RK45", rtol: float = 1e-3,
                    atol: float = 1e-6, stop: float | None = None) -> np.ndarray:
    """The closed loop of a scenario, the plant integrated by ``solve_ivp`` per period.

    The jacobi algorithm (the paper's Fig. 2): over [t_k, t_{k+1}) the plant gets
    the control computed from x(t_{k-1}) (hover over the first period). Ideal
    actuator, no external force (the scenarios the speed bench uses).

    Parameters
    ----------
    scenario : quad_fmu.scenarios.Scenario
    controller : object with ``last`` and ``step(x, y_ref)``, in its initial state
    method, rtol, atol : passed to ``scipy.integrate.solve_ivp``
    stop : float, optional
        Run only up to this time [s] (the scenario's stop if None).

    Returns
    -------
    Structured array with the columns of :data:`quad_fmu.records.RESULT_COLUMNS`.
    """
    if scenario.rotor_limits:
        raise ValueError("ivp_closed_loop models the ideal actuator only")
    p = scenario.plant_params
    delta = scenario.delta
    n = int(round((scenario.stop if stop is None else stop) / delta))
    ref = scenario.ref
    x = np.array(scenario.x0, dtype=float)
    rows = []
    u_applied = controller.last
    for k in range(n + 1):
        t = k * delta
        r = np.asarray(ref(t), dtype=float)
        force = scenario.force(t)
        if k == n:
            rows.append(_row(t, x, u_applied, r, force))
            break
        rows.append(_row(t, x, u_applied, r, force))
        u_now = u_applied.u
        sol = scipy.integrate.solve_ivp(lambda _t, s: f(s, u_now, p), (t, t + delta), x,
                                        method=method, rtol=rtol, atol=atol)
        u_applied = controller.step(x, r)
        x = sol.y[:, -1]
    return to_structured(rows, RESULT_COLUMNS)


def _row(t, x, c: ControlStep, r, force) -> tuple:
    # Rotor speeds of the plant: those of the applied command (ideal actuator).
    return (t, *x.tolist(), *c.w.tolist(), *r.tolist(), *np.asarray(force).tolist(),
            *c.u.tolist(), *c.w.tolist(), int(c.status), 0)


def state_matrix(result: np.ndarray) -> np.ndarray:
    """(rows, 12) states of a result."""
    return np.column_stack([result[n] for n in STATE_NAMES])
