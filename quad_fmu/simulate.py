"""In-process closed loop: the library's plant and a controller at the period delta, no FMU.

This is the reference the FMU path is checked against, and the fast path of the
tests and the bench. The loop and its two algorithms (``"jacobi"``, the paper's
one-period computation delay, and ``"gauss-seidel"``, an instantaneous
controller) are :func:`quad_fmu.closed_loop.run_closed_loop`, shared with the
FMU master; this module only wraps the plant and the controller as its units.
"""
from __future__ import annotations

from typing import Callable, Protocol

import numpy as np

from .closed_loop import DEFAULT_ALGORITHM, check_algorithm, check_run, run_closed_loop
from .controller import ControlStep
from .errors import InputError
from .plant import Plant
from .records import RESULT_COLUMNS, Recorder, result_dtype


class Controller(Protocol):
    """What the simulator needs of a controller."""

    @property
    def last(self) -> ControlStep: ...

    def step(self, x: np.ndarray, y_ref: np.ndarray) -> ControlStep: ...


def held_steps(controller) -> int:
    """Steps whose control the controller held so far (0 if it never holds)."""
    d = getattr(controller, "diagnostics", None)
    return int(d.held) if d is not None else 0


class _PlantUnit:
    def __init__(self, plant: Plant) -> None:
        self.plant = plant

    def read(self):
        x = self.plant.x
        return x, (*x.tolist(), *self.plant.rotor_speeds.tolist())

    def set_inputs(self, u, force) -> None:
        self.plant.set_input(u, np.asarray(force, dtype=float))

    def step(self, t: float, h: float) -> None:
        self.plant.advance(h)


class _ControllerUnit:
    def __init__(self, controller: Controller, derivatives=None) -> None:
        self.controller = controller
        self.derivatives = derivatives

    def read(self, record: bool):
        c = self.controller.last
        if not record:
            return c.u, None
        return c.u, (*c.u.tolist(), *c.w.tolist(), int(c.status), held_steps(self.controller))

    def step(self, t: float, h: float, x, y_ref) -> None:
        if self.derivatives is None:
            self.controller.step(x, y_ref)
        else:
            self.controller.step(x, y_ref, *self.derivatives(t))


def simulate(controller: Controller, reference: Callable[[float], np.ndarray], *,
             plant: Plant | None = None, delta: float = 0.01, stop: float = 20.0,
             algorithm: str = DEFAULT_ALGORITHM, t0: float = 0.0,
             force: Callable[[float], np.ndarray] | None = None,
             measure: Callable[[float, np.ndarray], np.ndarray] | None = None,
             record_every: int = 1, abort_distance: float = 1e3,
             reference_derivatives: Callable[[float], tuple] | None = None) -> np.ndarray:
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
    algorithm : {"jacobi", "gauss-seidel"}
        See :mod:`quad_fmu.closed_loop`.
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
    reference_derivatives : callable, optional
        t -> (velocity, acceleration) of the reference, each (4,), passed to the
        controller's step (a :class:`~quad_fmu.controller.RecedingHorizonController`
        with feedforward uses them instead of differencing the samples).

    Returns
    -------
    numpy structured array with the columns of :data:`quad_fmu.records.RESULT_COLUMNS`.

    Raises
    ------
    InputError
        If the controller or the plant refuses its input (a non-finite
        reference, say); the rows recorded so far are kept in the exception's
        ``result``.
    """
    n = check_run(delta, stop, t0, record_every, abort_distance)
    check_algorithm(algorithm)
    plant = Plant() if plant is None else plant
    recorder = Recorder(result_dtype(RESULT_COLUMNS), n // record_every + 2)
    try:
        run_closed_loop(_PlantUnit(plant), _ControllerUnit(controller, reference_derivatives),
                        reference=reference,
                        force=force, measure=measure, record=recorder.add, t0=t0, delta=delta,
                        n=n, algorithm=algorithm, record_every=record_every,
                        abort_distance=abort_distance)
    except InputError as exc:
        exc.result = recorder.close()
        raise
    return recorder.close()
