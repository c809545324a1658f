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


class Unit(Protocol):
    """A unit of :func:`run_units`: anything stepped at the communication points and
    read between them. Where a unit's outputs go and where its inputs come from is
    the unit's own business (a master wires the units before the run)."""

    def read(self, record: bool):
        """Fetch the current outputs (for the units that consume them) and return the
        unit's part of a recorded row if ``record`` (what it likes otherwise)."""

    def set_inputs(self, t: float) -> None:
        """Take the inputs for the step from t from the latest outputs."""

    def step(self, t: float, h: float) -> None:
        """Advance from t to t + h with the inputs held."""


def run_units(units: Sequence[Unit], *, signals: Callable[[float], object],
              record: Callable[[float, object, list], None], t0: float, delta: float,
              n: int, algorithm: str = DEFAULT_ALGORITHM, order: Sequence[int] | None = None,
              after: Sequence[bool] | None = None, record_every: int = 1,
              stop: Callable[[], bool] | None = None,
              interrupted: Callable[[], bool] | None = None) -> int:
    """The two master algorithms over N units, n periods of delta from t0; returns the
    steps done. The one implementation of both, for every master of the project.

    At every communication point t_k (k = 0 .. n): ``signals(t_k)`` sets the system's
    inputs (its value is passed to ``record``); the units are read; ``stop()`` is
    asked (True ends the run at t_k, recorded); then

    - ``jacobi``: every unit takes its inputs from the values at t_k, then every unit
      steps;
    - ``gauss-seidel``: the units step one after another in ``order`` (indices into
      ``units``; default as given), each taking its inputs from the latest outputs,
      and each but the last is read again after its step, for the units after it.

    ``record(t_k, signals, outputs)`` gets every ``record_every``-th point, the last
    and the one where the run stopped, with ``outputs[i]`` unit i's part of the row:
    at t_k, or, for a unit with ``after[i]`` true under Gauss-Seidel, after its step
    from t_k (the values its consumers received), recorded as soon as it is complete
    (an error in a later unit's step keeps it). A unit read after its step is not
    read again at the next point unless its row entry needs ``record``.
    ``interrupted()`` is asked between steps (raises KeyboardInterrupt if true).
    """
    gauss_seidel = check_algorithm(algorithm) == "gauss-seidel"
    count = len(units)
    order = list(range(count)) if order is None else list(order)
    after = [False] * count if after is None else list(after)
    if sorted(order) != list(range(count)) or len(after) != count:
        raise ParameterError(f"order must be a permutation of the {count} units and after "
                             f"one flag a unit, got {order!r} and {after!r}")
    loop = _gauss_seidel if gauss_seidel else _jacobi
    return loop(units, order, after, signals, record, stop, interrupted, t0, delta, n,
                record_every)


def _jacobi(units, order, after, signals, record, stop, interrupted, t0, delta, n,
            record_every) -> int:
    """:func:`run_units`' Jacobi loop: every unit read at every point."""
    reads = [u.read for u in units]
    sets = [u.set_inputs for u in units]
    steps = [u.step for u in units]
    k = 0
    for k in range(n + 1):
        if interrupted is not None and interrupted():
            raise KeyboardInterrupt
        t = t0 + k * delta
        s = signals(t)
        rec = k % record_every == 0 or k == n
        latest = [read(rec) for read in reads]
        if (stop is not None and stop()) or k == n:
            record(t, s, latest if rec else [read(True) for read in reads])
            break
        if rec:
            record(t, s, latest)
        for set_inputs in sets:
            set_inputs(t)
        for step in steps:
            step(t, delta)
    return k


def _gauss_seidel(units, order, after, signals, record, stop, interrupted, t0, delta, n,
                  record_every) -> int:
    """:func:`run_units`' Gauss-Seidel loop: each unit read after its step (the last
    in the order at the next point), the row recorded once complete."""
    count = len(units)
    reads = [u.read for u in units]
    early, last_set, last_step, complete = _gauss_seidel_plan(units, order, after)
    latest: list = [None] * count           # unit i's part of a row, from its last read
    recorded = [False] * count              # the last read of unit i was with record
    stale = [True] * count                  # unit i must be read at the next point
    k = 0
    for k in range(n + 1):
        if interrupted is not None and interrupted():
            raise KeyboardInterrupt
        t = t0 + k * delta
        s = signals(t)
        rec = k % record_every == 0 or k == n
        for i in range(count):
            if stale[i] or (rec and not recorded[i] and not after[i]):
                latest[i] = reads[i](rec)
                recorded[i] = rec
        if (stop is not None and stop()) or k == n:
            for i in range(count):
                if not recorded[i]:
                    latest[i] = reads[i](True)
            record(t, s, latest)
            break
        outputs = list(latest)
        if rec and complete < 0:
            record(t, s, outputs)
        for p, (i, set_inputs, step, read, take) in enumerate(early):
            set_inputs(t)
            step(t, delta)
            latest[i] = value = read(rec)
            recorded[i] = rec
            stale[i] = False
            if take:
                outputs[i] = value
            if rec and p == complete:
                record(t, s, outputs)
        if last_set is not None:
            last_set(t)
            last_step(t, delta)
    return k


def _gauss_seidel_plan(units, order, after):
    """(early, last set_inputs, last step, complete): the units stepped and read again
    after their step (all but the last in ``order``) as (index, set_inputs, step,
    read, after), the last one's calls, and the position in ``early`` after which a
    Gauss-Seidel row is complete (-1: before the first step)."""
    early = [(i, units[i].set_inputs, units[i].step, units[i].read, after[i])
             for i in order[:-1]]
    if not order:
        return early, None, None, -1
    if after[order[-1]]:
        raise ParameterError("the last unit of the Gauss-Seidel order has no consumer after "
                             "it: its row entry cannot be taken after its step")
    return (early, units[order[-1]].set_inputs, units[order[-1]].step,
            max((p for p, i in enumerate(order[:-1]) if after[i]), default=-1))


def run_closed_loop(plant: PlantUnit, controller: ControllerUnit, *,
                    reference: Callable[[float], Sequence[float]],
                    force: Callable[[float], Sequence[float]] | None,
                    measure: Callable[[float, np.ndarray], np.ndarray] | None,
                    record: Callable[[tuple], None], t0: float, delta: float, n: int,
                    algorithm: str = DEFAULT_ALGORITHM, record_every: int = 1,
                    abort_distance: float = 1e3,
                    interrupted: Callable[[], bool] | None = None) -> int:
    """Co-simulate n periods of delta from t0 (:func:`run_units` over the plant and
    the controller); returns the steps done.

    At every communication point t_k (k = 0 .. n) the loop reads the plant,
    stops early if the vehicle is lost (:func:`lost`), passes the measured
    state (``measure(t, x)``, the true state if None) and ``reference(t)`` to
    the controller, records the row ``(t, *plant outputs, *reference, *force,
    *controller outputs)`` for every ``record_every``-th point, the last one and
    the one where it stopped, and steps both units by the algorithm's order
    (Gauss-Seidel: the controller first, its output recorded after its step).
    ``interrupted()`` is asked between steps (raises KeyboardInterrupt if true).
    """
    check_algorithm(algorithm)
    floats, force = loop_signals(reference, force, t0)
    loop = _Loop(plant, controller, floats, force, measure, abort_distance)
    # The controller first: under Jacobi it steps from x(t_k) before the plant moves.
    return run_units(
        (loop.controller_unit, loop.plant_unit), signals=loop.signals,
        record=lambda t, s, out: record((t, *out[1], *s[0], *s[1], *out[0])), t0=t0,
        delta=delta, n=n, algorithm=algorithm, order=(0, 1), after=(True, False),
        record_every=record_every, stop=loop.lost, interrupted=interrupted)


def loop_signals(reference: Callable[[float], Sequence[float]],
                 force: Callable[[float], Sequence[float]] | None, t0: float):
    """(floats, force) of a closed loop: ``floats(t)`` the reference at t as four
    Python floats, ``force(t)`` the force as three (None for no force or the zero
    force); InputError unless both give that many numbers at t0."""
    if force is _zero_force:
        force = None                        # the same zeros, without a call a period
    # A Reference gives its values as floats directly; any other callable is converted.
    floats = getattr(reference, "floats", None)
    if floats is None:
        def floats(t: float) -> list:
            return _floats(reference(t))
    check_signal(f"reference({t0!r})", reference(t0), OUTPUT_NAMES)
    if force is None:
        return floats, None
    check_signal(f"force({t0!r})", force(t0), FORCE_NAMES)

    def force_floats(t: float) -> list:
        return _floats(force(t))
    return floats, force_floats


class _Bound:
    """A unit of :func:`run_units` from three functions (read, set_inputs, step)."""

    __slots__ = ("read", "set_inputs", "step")

    def __init__(self, read, set_inputs, step) -> None:
        self.read, self.set_inputs, self.step = read, set_inputs, step


class _Loop:
    """The plant and the controller as two units of :func:`run_units`, wired through
    the values held here: the plant's state x, the command u, the reference r and the
    force f."""

    def __init__(self, plant: PlantUnit, controller: ControllerUnit, floats, force, measure,
                 abort_distance: float) -> None:
        no_force = (0.0, 0.0, 0.0)
        plant_read, plant_set_inputs, plant_step = plant.read, plant.set_inputs, plant.step
        controller_read, controller_step = controller.read, controller.step
        values = self                       # x, u, r, f, y as attributes

        def signals(t: float):
            values.r = r = floats(t)
            values.f = f = no_force if force is None else force(t)
            return r, f

        def read_plant(record: bool):
            values.x, outputs = plant_read()
            return outputs

        def read_controller(record: bool):
            values.u, outputs = controller_read(record)
            return outputs

        def set_plant(t: float) -> None:
            plant_set_inputs(values.u, values.f)

        def set_controller(t: float) -> None:
            """Nothing to do: the controller's step takes x and r (the plant steps
            after it under both algorithms)."""

        if measure is None:
            def step_controller(t: float, h: float) -> None:
                controller_step(t, h, values.x, values.r)
        else:
            def step_controller(t: float, h: float) -> None:
                controller_step(t, h, measure(t, np.asarray(values.x, dtype=float)), values.r)

        self.signals = signals
        self.lost = lambda: lost(values.x, values.r, abort_distance)
        self.plant_unit = _Bound(read_plant, set_plant, plant_step)
        self.controller_unit = _Bound(read_controller, set_controller, step_controller)
