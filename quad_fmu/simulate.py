"""In-process closed loop: plant and controller stepped at the period delta, no FMU.

This is the reference the FMU path is checked against, and the fast path of the
tests. Two timings (``design/model-and-algorithm.md``):

- ``"delayed"`` (the paper's Fig. 2, and the Jacobi master): the control computed
  from x(t_k) reaches the plant at t_{k+1} and is held for one period; over the
  first period the plant gets the controller's initial output (hover);
- ``"instant"`` (the Gauss-Seidel master): the control computed from x(t_k) is
  applied over [t_k, t_{k+1}).
"""
from __future__ import annotations

import math
from typing import Callable, Protocol

import numpy as np

from .controller import ControlStep
from .errors import InputError, ParameterError
from .names import State
from .plant import Plant
from .records import RESULT_COLUMNS, to_structured

TIMINGS = ("delayed", "instant")


class Controller(Protocol):
    """What the simulator needs of a controller."""

    @property
    def last(self) -> ControlStep: ...

    def step(self, x: np.ndarray, y_ref: np.ndarray) -> ControlStep: ...


def _held(controller) -> int:
    d = getattr(controller, "diagnostics", None)
    return int(d.held) if d is not None else 0


_POSITION = [State.x, State.y, State.z]


def lost(x: np.ndarray, r: np.ndarray, abort_distance: float) -> bool:
    """True once the state is not finite or the vehicle is farther than
    ``abort_distance`` [m] from a finite reference position."""
    if not np.all(np.isfinite(x)):
        return True
    distance = np.linalg.norm(x[_POSITION] - r[:3])
    return bool(distance > abort_distance)


def check_timing(delta: float, stop: float, timing: str = "delayed") -> int:
    """Validate delta, stop and timing; returns the number of periods."""
    if not (math.isfinite(delta) and delta > 0.0):
        raise ParameterError(f"delta must be positive and finite, got {delta!r}")
    if not (math.isfinite(stop) and stop >= 0.0):
        raise ParameterError(f"stop must be finite and >= 0, got {stop!r}")
    if timing not in TIMINGS:
        raise ParameterError(f"timing must be one of {', '.join(TIMINGS)}, got {timing!r}")
    return int(round(stop / delta))


def simulate(controller: Controller, reference: Callable[[float], np.ndarray], *,
             plant: Plant | None = None, delta: float = 0.01, stop: float = 20.0,
             timing: str = "delayed", t0: float = 0.0,
             force: Callable[[float], np.ndarray] | None = None,
             measure: Callable[[float, np.ndarray], np.ndarray] | None = None,
             record_every: int = 1, abort_distance: float = 1e3) -> np.ndarray:
    """Run the closed loop from t0 to t0 + stop.

    Parameters
    ----------
    controller : Controller
        E.g. a :class:`~quad_fmu.controller.RecedingHorizonController`, in its
        current state (call ``reset()`` first for a fresh run).
    reference : callable
        t [s] -> (4,) reference (x, y, z, psi).
    plant : Plant, optional
        The vehicle, in its current state; a fresh vcca2015 plant if None.
    delta : float
        Sampling and communication period [s].
    stop : float
        Duration [s]; the run has round(stop / delta) periods.
    timing : {"delayed", "instant"}
    force : callable, optional
        t -> (3,) external force [N] held over each period.
    measure : callable, optional
        (t, x) -> what the controller is given as the measured state (sensor
        models); the true state if None.
    record_every : int
        Record every N-th communication point (and the last).
    abort_distance : float
        Stop early, keeping what was recorded, once the vehicle is farther than
        this [m] from the reference or its state is no longer finite.

    Returns
    -------
    numpy structured array with the columns of :data:`quad_fmu.records.RESULT_COLUMNS`.

    Raises
    ------
    InputError
        If the controller refuses its input (a non-finite reference, say); the
        rows recorded so far are kept in the exception's ``result``.
    """
    n = check_timing(delta, stop, timing)
    if record_every < 1:
        raise ParameterError(f"record_every must be >= 1, got {record_every!r}")
    plant = Plant() if plant is None else plant
    instant = timing == "instant"
    zero = np.zeros(3)
    rows: list[tuple] = []

    def record(t, x, w, r, fz, c: ControlStep) -> None:
        rows.append((t, *x.tolist(), *w.tolist(), *r.tolist(), *fz.tolist(), *c.u.tolist(),
                     *c.w.tolist(), int(c.status), _held(controller)))

    try:
        for k in range(n + 1):
            t = t0 + k * delta
            x = plant.x
            r = np.asarray(reference(t), dtype=float)
            fz = zero if force is None else np.asarray(force(t), dtype=float)
            w = plant.rotor_speeds.copy()
            if lost(x, r, abort_distance):
                record(t, x, w, r, fz, controller.last)
                break
            y = x if measure is None else measure(t, x)
            if instant and k < n:
                controller.step(y, r)
            current = controller.last
            if k % record_every == 0 or k == n:
                record(t, x, w, r, fz, current)
            if k == n:
                break
            plant.set_input(current.u, fz)
            if not instant:
                controller.step(y, r)
            plant.advance(delta)
    except InputError as exc:
        exc.result = to_structured(rows, RESULT_COLUMNS)
        raise
    return to_structured(rows, RESULT_COLUMNS)
