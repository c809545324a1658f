"""The FMPy co-simulation master: the plant FMU and the controller FMU at the period delta.

:class:`CoSimulation` loads both FMUs once (:class:`~quad_fmu.fmi.instance.FmuInstance`:
model description, the variables of its role, extraction, instantiation) and
runs scenarios with :meth:`CoSimulation.run`, resetting the instances between
runs. The parts, in FMPy's style:

- the **inputs**: a scenario's references and forces as functions of time, and
  its parameters as FMU variable values (:func:`quad_fmu.fmi.slaves.variables.plant_parameters`,
  :func:`~quad_fmu.fmi.slaves.variables.controller_parameters`, from the same
  variable table the FMUs are built from);
- the **loop**: :func:`quad_fmu.closed_loop.run_closed_loop`, the one definition
  of the two master algorithms (``jacobi``, the paper's one-period computation
  delay and the default; ``gauss-seidel``, an instantaneous controller), shared
  with the in-process simulator, over the two FMU instances wrapped as units; and
  its per-period path, :func:`quad_fmu.fmi.lean.lean_closed_loop`, which makes a
  period's FMI calls in C with the same results to the bit (the default where its
  library compiles);
- the **recorder**: :class:`quad_fmu.records.Recorder`, a structured array with
  the columns of :mod:`quad_fmu.records` (FMPy's result shape) and, with
  ``csv_path``, a CSV written as the run goes, so an FMU error or Ctrl-C keeps
  everything recorded until then.

Connections are by name: plant outputs ``x .. psi_dot`` -> controller inputs of
the same names, scenario references -> ``x_ref .. psi_ref``, controller outputs
``u1 .. u4`` -> plant inputs, scenario forces -> ``Fx_ext .. Fz_ext``; with the
scenario's ``reference_derivatives``, the reference's closed-form velocity and
acceleration -> ``x_ref_dot .. psi_ref_ddot``.
"""
from __future__ import annotations

import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from ..closed_loop import ALGORITHMS, check_run, loop_signals, run_closed_loop
from ..names import (FORCE_NAMES, INPUT_NAMES, REFERENCE_DERIVATIVE_NAMES, REFERENCE_NAMES,
                     STATE_NAMES)
from ..records import Recorder, RunResult, result_columns, result_dtype
from ..scenarios import Scenario, scenario as named_scenario
from .errors import CosimError, CosimInterrupted
from .instance import FmuInstance, picker
from .lean import lean_closed_loop, period_library
from .slaves.variables import (CONTROLLER_VARIABLES, PLANT_VARIABLES, controller_parameters,
                               names, plant_parameters)

#: A run longer than this many communication steps may show a progress bar.
PROGRESS_MIN_STEPS = 1000


def _role(variables) -> dict:
    """causality -> the names a role's FMU must have (from the variable table)."""
    return {c: names(variables, c) for c in ("input", "output", "parameter")}


PLANT_ROLE = _role(PLANT_VARIABLES)
CONTROLLER_ROLE = _role(CONTROLLER_VARIABLES)


def scenario_plant_parameters(sc: Scenario) -> dict:
    """The plant FMU's parameters for a scenario, by variable name."""
    return plant_parameters(sc.plant_params, rotor_limits=sc.rotor_limits,
                            tau_motor=sc.tau_motor, rotor_fraction=sc.rotor_fraction,
                            x0=sc.x0)


def scenario_controller_parameters(sc: Scenario, algorithm: str | None = None) -> dict:
    """The controller FMU's parameters for a scenario (run with ``algorithm``, the
    scenario's if None), by variable name: what :meth:`Scenario.make_controller` builds.

    With the scenario's weights "tuned" the FMU computes Q and R itself from its vehicle
    parameters (``tuned_weights`` true, the design parameters at their defaults, as
    :attr:`Scenario.weight_diagonals`); with "paper" they are the scenario's q and r.
    ``tau_motor`` is the motor lag the controller believes,
    :attr:`Scenario.controller_tau_motor` (its vehicle preset's)."""
    algorithm = sc.algorithm if algorithm is None else algorithm
    values = controller_parameters(
        sc.controller_params, model=sc.model, q=sc.q, r=sc.r, rotor_limits=sc.rotor_limits,
        literal=sc.literal, tuned_weights=sc.weights == "tuned", delta=sc.delta,
        feedforward=sc.feedforward,
        observer_gain=sc.observer_gain, integral_gain=sc.integral_gain,
        computation_delay=algorithm == "jacobi", thrust_floor=sc.thrust_floor,
        limiter=sc.limiter, governor=sc.governor, tau_motor=sc.controller_tau_motor,
        **sc.step_rate_values)
    if sc.reference_derivatives:        # only then, so that older controller FMUs still run
        values["reference_derivatives"] = True
    return values


class _PlantUnit:
    """The plant FMU as a unit of the closed loop (:class:`quad_fmu.closed_loop.PlantUnit`).

    Its methods are closures over the FMU instance's per-step calls, which raise the
    CosimError naming the FMU, the call and its log message themselves: the master
    calls them every period, and a frame less a call is a measurable part of a
    native FMU's period."""

    def __init__(self, fmu: FmuInstance, with_force: bool) -> None:
        self.fmu = fmu
        read = fmu.reader(fmu.outputs)
        state = picker([fmu.outputs.index(n) for n in STATE_NAMES])

        def read_outputs():
            y = read()
            return state(y), y
        self.read = read_outputs
        write = fmu.writer(INPUT_NAMES + (FORCE_NAMES if with_force else ()))
        if with_force:
            def set_inputs(u, force) -> None:
                write([*u, *force])
        else:
            def set_inputs(u, force) -> None:
                write(u)
        self.set_inputs = set_inputs
        self.step = fmu.checked_step


class _ControllerUnit:
    """The controller FMU as a unit of the closed loop (closures, as :class:`_PlantUnit`)."""

    def __init__(self, fmu: FmuInstance, derivatives=None) -> None:
        self.fmu = fmu
        real = [n for n in fmu.outputs if fmu.vars[n].type == "Real"]
        integer = [n for n in fmu.outputs if fmu.vars[n].type != "Real"]
        read_real = fmu.reader(real)
        read_integer = fmu.reader(integer, "Integer")
        pick_u = picker([real.index(n) for n in INPUT_NAMES])
        if list(fmu.outputs) == real + integer:
            # All Real outputs in one call every step; the Integer ones (status,
            # held_steps) only for a recorded row.
            def read(record: bool):
                values = read_real()
                return pick_u(values), (values + read_integer() if record else None)
        else:                                # the outputs in the FMU's order, one by one
            order = [(0, real.index(n)) if n in real else (1, integer.index(n))
                     for n in fmu.outputs]

            def read(record: bool):
                values = read_real()
                if not record:
                    return pick_u(values), None
                both = (values, read_integer())
                return pick_u(values), [both[kind][i] for kind, i in order]
        self.read = read
        write = fmu.writer(STATE_NAMES + REFERENCE_NAMES + (
            () if derivatives is None else REFERENCE_DERIVATIVE_NAMES))
        checked_step = fmu.checked_step
        if derivatives is None:
            def step(t: float, h: float, x, y_ref) -> None:
                write([*x, *y_ref], t)
                checked_step(t, h)
        else:
            def step(t: float, h: float, x, y_ref) -> None:
                rate, accel = derivatives(t)
                write([*x, *y_ref, *rate, *accel], t)
                checked_step(t, h)
        self.step = step


class _CtrlC:
    """Ctrl-C as a flag checked between steps, so that it never lands inside an FMU's
    own code (a pythonfmu FMU would turn it into an FMU error); asked once a step,
    it also moves the progress bar."""

    def __init__(self, bar=None) -> None:
        self.hit = False
        self.steps = 0
        self._bar = bar
        self._previous = None

    def __enter__(self) -> "_CtrlC":
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum, frame) -> None:
        self.hit = True

    def __call__(self) -> bool:
        self.steps += 1
        if self._bar is not None and self.steps % 100 == 0:
            self._bar.update(100)
        return self.hit

    def __exit__(self, *exc) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


def _count(n: int) -> str:
    """A step count for a message: in full up to a trillion, else as 1.23e+14."""
    return str(n) if n < 10 ** 12 else f"{float(n):.3g}"


def _progress(n: int, progress: bool | None):
    show = (sys.stderr.isatty() and n >= PROGRESS_MIN_STEPS) if progress is None else progress
    if not show:
        return None
    from .errors import require
    tqdm = require("tqdm", "fmi", "the progress bar").tqdm
    return tqdm(total=n, unit="step", delay=2.0 if progress is None else 0.0,
                file=sys.stderr, leave=False)


class CoSimulation:
    """The two FMUs, loaded once, ready to run scenarios.

    Parameters
    ----------
    plant_fmu, controller_fmu : path
        ``QuadrotorPlant.fmu`` and ``RHCController.fmu`` (``quad-fmu build``).

    Use as a context manager, or call :meth:`close`: it terminates and frees
    both instances and removes the extracted folders, on error too.
    """

    def __init__(self, plant_fmu, controller_fmu) -> None:
        start = time.perf_counter()
        self.plant = None
        self.controller = None
        try:
            self.plant = FmuInstance(plant_fmu, role="plant", expect=PLANT_ROLE,
                                     instance_name="plant")
            self.controller = FmuInstance(controller_fmu, role="controller",
                                          expect=CONTROLLER_ROLE, instance_name="controller")
        except BaseException:
            self.close()
            raise
        self.load_time = time.perf_counter() - start
        p, c = self.plant, self.controller
        non_real = [n for n in p.outputs if p.vars[n].type != "Real"]
        if non_real:
            self.close()
            raise CosimError(f"{p.path}: non-Real plant outputs are not supported: {non_real}")
        self.columns = result_columns(p.outputs, c.outputs)
        ctrl_columns = dict(zip(self.columns[-len(c.outputs):], c.outputs))
        kinds = {col: c.vars[ctrl_columns[col]].type for col in ctrl_columns}
        self.dtype = result_dtype(
            self.columns, [col for col, k in kinds.items() if k in ("Integer", "Enumeration")],
            [col for col, k in kinds.items() if k == "Boolean"])

    def __enter__(self) -> "CoSimulation":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _progress(self, n: int, progress: bool | None):
        """The progress bar of a run of n steps (``update(k)``, ``close()``), or None."""
        return _progress(n, progress)

    def close(self) -> None:
        for unit in (self.controller, self.plant):
            if unit is not None:
                unit.close()

    def run(self, scenario: Scenario | str, *, algorithm: str | None = None,
            record_every: int = 1, csv_path=None, progress: bool | None = None,
            plant_parameters_extra: dict | None = None,
            controller_parameters_extra: dict | None = None,
            abort_distance: float = 1e3, t0: float = 0.0, lean: bool = True) -> RunResult:
        """Initialize both FMUs for the scenario and co-simulate it.

        Parameters
        ----------
        scenario : Scenario or name
        algorithm : {"jacobi", "gauss-seidel"}, optional
            The scenario's if None.
        record_every : int
            Record every N-th communication point (and the last).
        csv_path : path, optional
            Also write the rows there as the run goes (header row first).
        progress : bool, optional
            Progress bar; by default shown on a terminal for long runs.
        plant_parameters_extra, controller_parameters_extra : dict, optional
            Further parameters by FMU variable name (override the scenario's).
        abort_distance : float
            Stop (keeping the record) once the vehicle is this far [m] from the
            reference or its state is not finite, as the in-process simulator does.
        t0 : float
            Start time [s].
        lean : bool
            The per-period path with a period's FMI calls made in C
            (:func:`quad_fmu.fmi.lean.lean_closed_loop`, where its library compiles);
            False runs :func:`quad_fmu.closed_loop.run_closed_loop` over the two FMUs
            as units, the reference it equals to the bit.

        Raises
        ------
        CosimError
            An FMU call failed; the message names the FMU, the call, the time
            and the FMU's log message; ``.result`` holds the rows recorded.
        CosimInterrupted
            Ctrl-C; ``.result`` holds the rows recorded.
        """
        sc = named_scenario(scenario) if isinstance(scenario, str) else scenario
        algorithm = sc.algorithm if algorithm is None else algorithm
        if algorithm not in ALGORITHMS:
            raise CosimError(f"algorithm must be one of {', '.join(ALGORITHMS)}, "
                             f"got {algorithm!r}")
        n = check_run(sc.delta, sc.stop, t0, record_every, abort_distance)
        with_force, derivatives = self._connections(sc, t0, n)
        self._initialize(sc, algorithm, t0, plant_parameters_extra,
                         controller_parameters_extra)
        recorder = Recorder(self.dtype, n // record_every + 2, csv_path)
        bar = self._progress(n, progress)
        lib = period_library() if lean else None       # compiled before the clock starts
        start = time.perf_counter()
        ctrl_c = _CtrlC(bar)
        try:
            with ctrl_c:
                steps = self._fly(sc, with_force, derivatives, recorder.add, t0, n,
                                  algorithm, record_every, abort_distance, ctrl_c, lib)
        except KeyboardInterrupt:
            result = recorder.close()
            k = ctrl_c.steps - 1            # the step that was about to start
            t = t0 + k * sc.delta
            raise CosimInterrupted(
                f"interrupted at t = {t:.6g} s after {k} of {_count(n)} steps; "
                f"{len(result)} rows kept"
                + (f" in {csv_path}" if csv_path else ""), result, t) from None
        except CosimError as exc:
            exc.result = recorder.close()
            raise
        finally:
            if bar is not None:
                bar.close()
        wall = time.perf_counter() - start
        return RunResult(recorder.close(), algorithm, steps, wall, sc.delta, sc,
                         None if csv_path is None else Path(csv_path),
                         stopped_early=steps < n, load_time=self.load_time)

    def _fly(self, sc: Scenario, with_force: bool, derivatives, record, t0: float, n: int,
             algorithm: str, record_every: int, abort_distance: float, interrupted,
             lib) -> int:
        """The closed loop of the two initialized FMUs (:meth:`run`): the per-period
        path with the period library ``lib``, or the generic loop if it is None."""
        measure = None if sc.sensor is None else sc.sensor.make()
        force = sc.force if with_force else None
        if lib is None:
            return run_closed_loop(
                _PlantUnit(self.plant, with_force), _ControllerUnit(self.controller, derivatives),
                reference=sc.ref, force=force, measure=measure, record=record, t0=t0,
                delta=sc.delta, n=n, algorithm=algorithm, record_every=record_every,
                abort_distance=abort_distance, interrupted=interrupted)
        floats, force = loop_signals(sc.ref, force, t0)
        return lean_closed_loop(
            lib, self.plant, self.controller, with_force=with_force, floats=floats,
            force=force, derivatives=derivatives, measure=measure, record=record, t0=t0,
            delta=sc.delta, n=n, algorithm=algorithm, record_every=record_every,
            abort_distance=abort_distance, interrupted=interrupted)

    def _connections(self, sc: Scenario, t0: float, n: int):
        """(with_force, derivatives): whether the plant takes the force inputs, and the
        reference's derivatives the controller gets (None unless the scenario passes
        them); CosimError where the scenario needs variables an FMU does not have."""
        p, c = self.plant, self.controller
        forced = any(np.any(sc.force(t0 + k * sc.delta)) for k in (0, n // 2, n))
        with_force = all(name in p.vars and p.vars[name].causality == "input"
                         for name in FORCE_NAMES)
        if forced and not with_force:
            raise CosimError(f"{p.path}: scenario {sc.name!r} applies a force, but the plant "
                             f"has no inputs {', '.join(FORCE_NAMES)}")
        if not sc.reference_derivatives:
            return with_force, None
        missing = [n for n in ("reference_derivatives", *REFERENCE_DERIVATIVE_NAMES)
                   if n not in c.vars]
        if missing:
            raise CosimError(f"{c.path}: scenario {sc.name!r} passes the reference's "
                             f"derivatives, but the controller FMU has no variables "
                             f"{', '.join(missing)} (an older build?)")
        return with_force, sc.ref.rates

    def _initialize(self, sc: Scenario, algorithm: str, t0: float, plant_extra: dict | None,
                    controller_extra: dict | None) -> None:
        """Both FMUs through initialization with the scenario's parameters (and the
        extra ones, which win); CosimError naming the FMU and its log otherwise."""
        for fmu, parameters, extra in (
                (self.plant, scenario_plant_parameters(sc), plant_extra),
                (self.controller, scenario_controller_parameters(sc, algorithm),
                 controller_extra)):
            mark = fmu.logged
            try:
                fmu.initialize(t0, {**parameters, **(extra or {})})
            except CosimError:
                raise
            except Exception as exc:
                raise CosimError(f"{fmu.path.name}: initialization failed: "
                                 f"{fmu.messages_since(mark)} ({exc})", None, t0) from None


def cosimulate(scenario: Scenario | str, plant_fmu, controller_fmu, **kwargs) -> RunResult:
    """Load both FMUs, run one scenario, free everything; ``kwargs`` go to
    :meth:`CoSimulation.run`."""
    with CoSimulation(plant_fmu, controller_fmu) as cs:
        return cs.run(scenario, **kwargs)
