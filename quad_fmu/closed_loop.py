"""The closed loop's master algorithms, written once for any plant and controller unit.

A *unit* is anything that is stepped at the communication points t_k = t0 + k delta
and read between steps: the in-process :class:`~quad_fmu.plant.Plant` and
controller (:mod:`quad_fmu.simulate`), or an FMU instance (``quad_fmu.fmi.master``).
Two algorithms:

- ``"jacobi"`` (the default, the paper's Fig. 2): both units step from the values
  at t_k. The control the controller computes from x(t_k) reaches the plant at
  t_{k+1} and is held for one period (a one-period computation delay); over the
  first period the plant gets the controller's initial output (hover).
- ``"gauss-seidel"``: the controller steps first and its output drives the plant
  over the same step [t_k, t_{k+1}): an instantaneous controller.

:func:`run_closed_loop` is that loop, and nothing else: the recorder, the
reference and force signals and the units come from the caller.
"""
from __future__ import annotations

import math
import numbers
from typing import Callable, Protocol, Sequence

import numpy as np

from .disturbances import no_force as _zero_force
from .errors import InputError, ParameterError
from .names import FORCE_NAMES, OUTPUT_NAMES, State

ALGORITHMS: tuple[str, ...] = ("jacobi", "gauss-seidel")
DEFAULT_ALGORITHM = "jacobi"

_X, _Y, _Z = int(State.x), int(State.y), int(State.z)


class PlantUnit(Protocol):
    """What the loop needs of a plant."""

    def read(self) -> tuple[Sequence[float], tuple]:
        """(x, outputs): the state (12 values) and every recorded output, in order."""

    def set_inputs(self, u: Sequence[float], force: Sequence[float]) -> None:
        """Command u (4 values) and the external force (3 values) from now on."""

    def step(self, t: float, h: float) -> None:
        """Advance from t to t + h with the inputs held."""


class ControllerUnit(Protocol):
    """What the loop needs of a controller."""

    def read(self, record: bool) -> tuple[Sequence[float], tuple | None]:
        """(u, outputs): the control being applied (4 values) and, if ``record``, every
        recorded output (None otherwise, so a unit reads only what is needed)."""

    def step(self, t: float, h: float, x: Sequence[float], y_ref: Sequence[float]) -> None:
        """Take the measured state and the reference at t; compute the next control."""


def check_algorithm(algorithm: str) -> str:
    if algorithm not in ALGORITHMS:
        raise ParameterError(f"algorithm must be one of {', '.join(ALGORITHMS)}, "
                             f"got {algorithm!r}")
    return algorithm


def check_timing(delta: float, stop: float, t0: float = 0.0) -> int:
    """Validate the period, the duration [s] and the start time [s]; returns the
    number of periods."""
    for name, value in (("delta", delta), ("stop", stop), ("t0", t0)):
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ParameterError(f"{name} must be a number, got {value!r}")
    if not (math.isfinite(delta) and delta > 0.0):
        raise ParameterError(f"delta must be positive and finite, got {delta!r}")
    if not (math.isfinite(stop) and stop >= 0.0):
        raise ParameterError(f"stop must be finite and >= 0, got {stop!r}")
    if not math.isfinite(t0):
        raise ParameterError(f"t0 must be finite, got {t0!r}")
    periods = stop / delta
    if not math.isfinite(periods):          # e.g. stop = 1e300 s at delta = 1e-300 s
        raise ParameterError(f"stop / delta must be a finite number of periods, got "
                             f"{stop!r} / {delta!r} = {periods!r}")
    # The times t0 + k delta must be told apart: a double near |t0| + stop has to
    # resolve half a period (at t0 = 1e300 s every t_k would be t0).
    if math.ulp(abs(t0) + stop) > 0.5 * delta:
        raise ParameterError(f"t0 = {t0!r} s and stop = {stop!r} s are too large for a "
                             f"period of {delta!r} s: the times t0 + k delta would repeat "
                             f"in double precision")
    return int(round(periods))


def check_run(delta: float, stop: float, t0: float = 0.0, record_every: int = 1,
              abort_distance: float = 1e3) -> int:
    """:func:`check_timing`, and the recording and early-stop settings of a run:
    ``record_every`` an integer >= 1, ``abort_distance`` [m] > 0 (inf: never stop
    early). Returns the number of periods."""
    n = check_timing(delta, stop, t0)
    if isinstance(record_every, bool) or not isinstance(record_every, numbers.Integral) \
            or record_every < 1:
        raise ParameterError(f"record_every must be an integer >= 1, got {record_every!r}")
    if not abort_distance > 0.0:
        raise ParameterError(f"abort_distance must be > 0 (inf: never stop early), got "
                             f"{abort_distance!r}")
    return n


def lost(x, r, abort_distance: float) -> bool:
    """True once the state is not finite or the vehicle is farther than
    ``abort_distance`` [m] from a finite reference position.

    Plain Python on the 12 values (it runs every period of every run; NumPy's
    per-call overhead would be most of a native FMU period)."""
    values = x.tolist() if isinstance(x, np.ndarray) else x
    # One sum instead of twelve tests: it is NaN or infinite if any value is; it
    # overflows otherwise only with a value beyond 1e307, a state as lost as that.
    if not math.isfinite(sum(values)):
        return True
    return math.dist((values[_X], values[_Y], values[_Z]), r[:3]) > abort_distance


def check_signal(name: str, values, names: Sequence[str]) -> None:
    """InputError naming the signal (``name``: "reference(0.0)") unless its value at
    the start is ``len(names)`` numbers. Checked once a run: a function that gives
    the wrong shape gives it at every time."""
    try:
        floats = _floats(values)
    except (TypeError, ValueError):
        floats = None
    if floats is None or len(floats) != len(names) \
            or not all(isinstance(v, float) for v in floats):      # a (4, 1) array, say
        raise InputError(f"{name} must give {len(names)} numbers ({', '.join(names)}), "
                         f"got {values!r}")


def _floats(values) -> list:
    """A signal's value (a float array, as the references and forces give, or any
    sequence of numbers) as a list of Python floats."""
    if isinstance(values, np.ndarray) and values.dtype == np.float64:
        return values.tolist()
    return [float(v) for v in values]


def run_closed_loop(plant: PlantUnit, controller: ControllerUnit, *,
                    reference: Callable[[float], Sequence[float]],
                    force: Callable[[float], Sequence[float]] | None,
                    measure: Callable[[float, np.ndarray], np.ndarray] | None,
                    record: Callable[[tuple], None], t0: float, delta: float, n: int,
                    algorithm: str = DEFAULT_ALGORITHM, record_every: int = 1,
                    abort_distance: float = 1e3,
                    interrupted: Callable[[], bool] | None = None) -> int:
    """Co-simulate n periods of delta from t0; returns the steps done.

    At every communication point t_k (k = 0 .. n) the loop reads the plant,
    stops early if the vehicle is lost (:func:`lost`), passes the measured
    state (``measure(t, x)``, the true state if None) and ``reference(t)`` to
    the controller, records the row ``(t, *plant outputs, *reference, *force,
    *controller outputs)`` for every ``record_every``-th point, the last one and
    the one where it stopped, and steps both units by the algorithm's order.
    ``interrupted()`` is asked between steps (raises KeyboardInterrupt if true).
    """
    gauss_seidel = check_algorithm(algorithm) == "gauss-seidel"
    no_force = (0.0, 0.0, 0.0)
    if force is _zero_force:
        force = None                        # the same zeros, without a call a period
    # A Reference gives its values as floats directly; any other callable is converted.
    floats = getattr(reference, "floats", None)
    if floats is None:
        def floats(t: float) -> list:
            return _floats(reference(t))
    check_signal(f"reference({t0!r})", reference(t0), OUTPUT_NAMES)
    if force is not None:
        check_signal(f"force({t0!r})", force(t0), FORCE_NAMES)
    # The units' calls bound once: the loop runs them every period.
    plant_read, plant_set_inputs, plant_step = plant.read, plant.set_inputs, plant.step
    controller_read, controller_step = controller.read, controller.step
    k = 0
    for k in range(n + 1):
        if interrupted is not None and interrupted():
            raise KeyboardInterrupt
        t = t0 + k * delta
        r = floats(t)
        f = no_force if force is None else _floats(force(t))
        x, plant_outputs = plant_read()
        stop_now = lost(x, r, abort_distance)
        y = x if measure is None or stop_now else measure(t, np.asarray(x, dtype=float))
        if gauss_seidel and k < n and not stop_now:
            controller_step(t, delta, y, r)
        recorded = stop_now or k % record_every == 0 or k == n
        u, controller_outputs = controller_read(recorded)
        if recorded:
            record((t, *plant_outputs, *r, *f, *controller_outputs))
        if stop_now or k == n:
            break
        plant_set_inputs(u, f)
        if not gauss_seidel:
            controller_step(t, delta, y, r)
        plant_step(t, delta)
    return k
