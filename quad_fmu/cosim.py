"""FMPy co-simulation master: the plant FMU and the controller FMU at the period delta.

:class:`CoSimulation` loads both FMUs once (read the model description, check
the variables they are to be connected by, extract, instantiate) and runs
scenarios with :meth:`CoSimulation.run`, resetting the instances between runs.
Connections are by name: plant outputs ``x .. psi_dot`` -> controller inputs of
the same names, scenario references -> ``x_ref .. psi_ref``, controller
outputs ``u1 .. u4`` -> plant inputs, scenario forces -> ``Fx_ext .. Fz_ext``.

Algorithms, with communication points t_k = t0 + k delta:

- ``jacobi`` (default): both FMUs step from the values at t_k. The control the
  controller computes from x(t_k) reaches the plant at t_{k+1}: the paper's
  Fig. 2 one-period computation delay (the in-process ``"delayed"`` timing).
- ``gauss-seidel``: the controller steps first and its output drives the plant
  over the same step (the in-process ``"instant"`` timing).

The result is a NumPy structured array (FMPy's result shape) with the columns
of :mod:`quad_fmu.records`; with ``csv_path`` the rows are also written as the
run goes, so an FMU error or Ctrl-C keeps everything recorded until then.
"""
from __future__ import annotations

import csv
import ctypes
import math
import shutil
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import QuadFmuError
from .linear_models import MODEL_CODES
from .names import FORCE_NAMES, INPUT_NAMES, REFERENCE_NAMES, STATE_NAMES
from .records import (CONTROLLER_OUTPUTS, PLANT_OUTPUTS, result_columns)
from .scenarios import ALGORITHMS, Scenario, scenario as named_scenario
from .simulate import check_timing, lost

#: A run longer than this many communication steps may show a progress bar.
PROGRESS_MIN_STEPS = 1000


class CosimError(QuadFmuError, RuntimeError):
    """An FMU refused a call, or is not the FMU it should be.

    Attributes
    ----------
    result : numpy structured array or None
        The rows recorded before the error.
    time : float or None
        Simulation time at which it happened.
    """

    def __init__(self, message: str, result: np.ndarray | None = None,
                 time: float | None = None) -> None:
        super().__init__(message)
        self.result = result
        self.time = time


class CosimInterrupted(CosimError, KeyboardInterrupt):
    """Ctrl-C during a run; ``result`` holds the rows recorded before it."""


_PLANT_ROLE = {
    "inputs": INPUT_NAMES,
    "outputs": PLANT_OUTPUTS,
    "parameters": ("b", "l", "d", "m", "g", "Ix", "Iy", "Iz", "w_max", "rotor_limits",
                   "tau_motor") + tuple(f"{n}_start" for n in STATE_NAMES),
}
_CONTROLLER_ROLE = {
    "inputs": STATE_NAMES + REFERENCE_NAMES,
    "outputs": CONTROLLER_OUTPUTS,
    "parameters": ("b", "l", "d", "m", "g", "Ix", "Iy", "Iz", "w_max", "rotor_limits", "model")
    + tuple(f"q{i}" for i in range(1, 13)) + tuple(f"r{i}" for i in range(1, 5)),
}


def plant_parameters(sc: Scenario) -> dict:
    """The plant FMU's parameters for a scenario, by variable name."""
    values = sc.plant_params.as_dict()
    values.update(rotor_limits=sc.rotor_limits, tau_motor=sc.tau_motor)
    values.update({f"{n}_start": float(v) for n, v in zip(STATE_NAMES, sc.x0)})
    if any(f != 1.0 for f in sc.rotor_fraction):
        values.update({f"rotor_fraction{i + 1}": float(f)
                       for i, f in enumerate(sc.rotor_fraction)})
    return values


def controller_parameters(sc: Scenario) -> dict:
    """The controller FMU's parameters for a scenario, by variable name."""
    values = sc.controller_params.as_dict()
    codes = {name: code for code, name in MODEL_CODES.items()}
    values.update(model=codes[sc.model], rotor_limits=sc.rotor_limits)
    values.update({f"q{i + 1}": float(v) for i, v in enumerate(sc.q)})
    values.update({f"r{i + 1}": float(v) for i, v in enumerate(sc.r)})
    if sc.literal:
        values["literal"] = True
    return values


class _Unit:
    """One FMU: its model description, its instance, and fast accessors."""

    def __init__(self, path, role: str, spec: dict, instance_name: str) -> None:
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.path = Path(path)
        self.role = role
        self.log: list[str] = []
        self.logged = 0            # messages received so far (the list keeps the last 50)
        self.unzipdir: str | None = None
        self.fmu = None
        self._initialized = False
        if not self.path.is_file():
            raise CosimError(f"{self.path}: no such FMU file ({role})")
        try:
            md = read_model_description(str(self.path))
        except Exception as exc:       # fmpy raises zipfile, lxml and its own errors
            raise CosimError(f"{self.path}: not a readable FMU ({role}): {exc}") from None
        if md.fmiVersion != "2.0" or md.coSimulation is None:
            raise CosimError(f"{self.path}: not an FMI 2.0 co-simulation FMU ({role})")
        self.md = md
        self.vars = {v.name: v for v in md.modelVariables}
        for causality, names in (("input", spec["inputs"]), ("output", spec["outputs"]),
                                 ("parameter", spec["parameters"])):
            for name in names:
                v = self.vars.get(name)
                if v is None or v.causality != causality:
                    found = "is missing" if v is None else f"has causality {v.causality!r}"
                    raise CosimError(
                        f"{self.path}: variable {name!r} must be an {causality} of the {role} "
                        f"FMU, but it {found} (is this the {role} FMU?)")
        self.outputs = [v.name for v in md.modelVariables if v.causality == "output"]
        self.unzipdir = extract(str(self.path))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName=instance_name)
        self._callbacks = self._make_callbacks()
        try:
            self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        except Exception as exc:
            self.close()
            raise CosimError(f"{self.path}: could not instantiate: {exc}; "
                             f"{self.messages_since(0)}") from None
        self._instantiated = True

    def _make_callbacks(self):
        from fmpy import calloc, free
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

        def logger(env, instance, status, category, message):
            # The message is a printf format; these FMUs log no arguments, only "%%".
            text = message.decode("utf-8", "replace").replace("%%", "%") if message else ""
            self.log.append(text)
            self.logged += 1
            del self.log[:-50]

        # One logger per instance (FMPy's printf proxy keeps a single global
        # target, which would send both FMUs' messages to the last one loaded).
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._logger = cb.logger                   # keep the callback alive
        return cb

    def messages_since(self, mark: int) -> str:
        """The messages logged since ``self.logged`` was ``mark``, joined."""
        new = [m.strip().replace("\n", " ")
               for m in self.log[len(self.log) - min(self.logged - mark, len(self.log)):]]
        # pythonfmu's runtime echoes every Python exception with a generic line;
        # the slave's own message before it is the one that names the culprit.
        own = [m for m in new if not m.startswith("Fatal py exception")]
        return "; ".join(own or new) or "no log message"

    # -- value access by name, with value references resolved once ------------------
    def reals(self, names):
        vrs = [self.vars[n].valueReference for n in names]
        vr_arr = (ctypes.c_uint * len(vrs))(*vrs)
        values = (ctypes.c_double * len(vrs))()
        return vr_arr, values

    def set_parameters(self, values: dict) -> None:
        for name, value in values.items():
            v = self.vars.get(name)
            if v is None or v.causality not in ("parameter", "input"):
                raise CosimError(f"{self.path}: has no parameter {name!r}")
            vr = [v.valueReference]
            if v.type == "Real":
                self.fmu.setReal(vr, [float(value)])
            elif v.type == "Boolean":
                self.fmu.setBoolean(vr, [bool(value)])
            elif v.type in ("Integer", "Enumeration"):
                self.fmu.setInteger(vr, [int(value)])
            else:
                raise CosimError(f"{self.path}: parameter {name!r} has type {v.type}")

    def initialize(self, t0: float, parameters: dict) -> None:
        if self._initialized:
            self.fmu.reset()
            self._initialized = False
        self.fmu.setupExperiment(startTime=t0)
        self.fmu.enterInitializationMode()
        self._initialized = True
        self.set_parameters(parameters)
        self.fmu.exitInitializationMode()

    def close(self) -> None:
        if self.fmu is not None:
            try:
                if self._initialized:
                    self.fmu.terminate()
            except Exception:
                pass
            try:
                if getattr(self, "_instantiated", False):
                    self.fmu.freeInstance()
                else:
                    self.fmu.freeLibrary()
            except Exception:
                pass
            self.fmu = None
        if self.unzipdir is not None:
            shutil.rmtree(self.unzipdir, ignore_errors=True)
            self.unzipdir = None


@dataclass
class CosimRun:
    """The outcome of one co-simulation run.

    Attributes
    ----------
    result : numpy structured array, one row per recorded communication point
    scenario : Scenario
    algorithm : str
    steps : int
        Communication steps done.
    wall_time : float
        Seconds spent stepping (FMU loading excluded).
    csv_path : Path or None
    """

    result: np.ndarray
    scenario: Scenario
    algorithm: str
    steps: int
    wall_time: float
    csv_path: Path | None = None
    stopped_early: bool = False
    load_time: float = math.nan

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        simulated = self.steps * self.scenario.delta
        return simulated / self.wall_time if self.wall_time > 0 else math.inf


class _Recorder:
    """Rows into a preallocated structured array, and optionally a CSV as they come."""

    def __init__(self, columns, dtype, capacity: int, csv_path: Path | None) -> None:
        self.columns = columns
        self.data = np.zeros(capacity, dtype=dtype)
        self.n = 0
        self.csv_path = csv_path
        self._file = None
        if csv_path is not None:
            csv_path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(csv_path, "w", newline="")
            self._writer = csv.writer(self._file)
            self._writer.writerow(columns)

    def add(self, row: tuple) -> None:
        self.data[self.n] = row
        self.n += 1
        if self._file is not None:
            self._writer.writerow([repr(v) if isinstance(v, float) else v for v in row])
            if self.n % 200 == 0:
                self._file.flush()

    def close(self) -> np.ndarray:
        if self._file is not None:
            self._file.close()
            self._file = None
        return self.data[: self.n].copy()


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
            self.plant = _Unit(plant_fmu, "plant", _PLANT_ROLE, "plant")
            self.controller = _Unit(controller_fmu, "controller", _CONTROLLER_ROLE,
                                    "controller")
        except BaseException:
            self.close()
            raise
        self.load_time = time.perf_counter() - start
        p, c = self.plant, self.controller
        self.columns = result_columns(p.outputs, c.outputs)
        types = {**{n: c.vars[n].type for n in c.outputs}, **{n: p.vars[n].type
                                                               for n in p.outputs}}
        ctrl_cols = self.columns[-len(c.outputs):]
        dtype = [("time", "f8")]
        for col in self.columns[1:]:
            src = c.outputs[ctrl_cols.index(col)] if col in ctrl_cols else col
            kind = types.get(src, "Real")
            dtype.append((col, "i4" if kind in ("Integer", "Enumeration") else
                          "?" if kind == "Boolean" else "f8"))
        self.dtype = np.dtype(dtype)

    def __enter__(self) -> "CoSimulation":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for unit in (self.controller, self.plant):
            if unit is not None:
                unit.close()

    def run(self, scenario: Scenario | str, *, algorithm: str | None = None,
            record_every: int = 1, csv_path=None, progress: bool | None = None,
            plant_parameters_extra: dict | None = None,
            controller_parameters_extra: dict | None = None,
            abort_distance: float = 1e3, t0: float = 0.0) -> CosimRun:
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
        if record_every < 1:
            raise CosimError(f"record_every must be >= 1, got {record_every!r}")
        delta = sc.delta
        n = check_timing(delta, sc.stop)
        p, c = self.plant, self.controller
        forced = any(np.any(sc.force(t0 + k * delta)) for k in (0, n // 2, n))
        has_force = all(name in p.vars and p.vars[name].causality == "input"
                        for name in FORCE_NAMES)
        if forced and not has_force:
            raise CosimError(f"{p.path}: scenario {sc.name!r} applies a force, but the plant "
                             f"has no inputs {', '.join(FORCE_NAMES)}")
        pp = plant_parameters(sc)
        pp.update(plant_parameters_extra or {})
        cp = controller_parameters(sc)
        cp.update(controller_parameters_extra or {})
        for unit, params in ((p, pp), (c, cp)):
            mark = unit.logged
            try:
                unit.initialize(t0, params)
            except CosimError:
                raise
            except Exception as exc:
                raise CosimError(f"{unit.path.name}: initialization failed: "
                                 f"{unit.messages_since(mark)} ({exc})", None, t0) from None

        # Value references and buffers, resolved once.
        plant_out_vr, plant_out = p.reals(p.outputs)
        p_int = [i for i, name in enumerate(p.outputs) if p.vars[name].type != "Real"]
        if p_int:
            raise CosimError(f"{p.path}: non-Real plant outputs are not supported")
        c_real = [name for name in c.outputs if c.vars[name].type == "Real"]
        c_int = [name for name in c.outputs if c.vars[name].type != "Real"]
        ctrl_real_vr, ctrl_real = c.reals(c_real)
        ctrl_int_vr = (ctypes.c_uint * len(c_int))(*[c.vars[m].valueReference for m in c_int])
        ctrl_int = (ctypes.c_int * len(c_int))()
        plant_in_names = INPUT_NAMES + (FORCE_NAMES if has_force else ())
        plant_in_vr, plant_in = p.reals(plant_in_names)
        ctrl_in_vr, ctrl_in = c.reals(STATE_NAMES + REFERENCE_NAMES)
        state_idx = [p.outputs.index(name) for name in STATE_NAMES]
        u_idx = [c_real.index(name) for name in INPUT_NAMES]
        ctrl_order = [("r", c_real.index(m)) if m in c_real else ("i", c_int.index(m))
                      for m in c.outputs]
        pf, cf = p.fmu, c.fmu
        gs = algorithm == "gauss-seidel"
        measure = None if sc.sensor is None else sc.sensor.make()
        n_rows = n // record_every + 2
        recorder = _Recorder(self.columns, self.dtype, n_rows,
                             None if csv_path is None else Path(csv_path))
        bar = self._progress(n, progress)
        k = 0
        t = t0
        current = c
        # Ctrl-C sets a flag checked between steps, so that it never lands inside
        # an FMU's own code (a pythonfmu FMU would turn it into an FMU error).
        interrupted: list[int] = []
        previous_handler = None
        if threading.current_thread() is threading.main_thread():
            previous_handler = signal.signal(signal.SIGINT,
                                             lambda signum, frame: interrupted.append(signum))
        start = time.perf_counter()
        marks = {p: p.logged, c: c.logged}
        try:
            for k in range(n + 1):
                if interrupted:
                    raise KeyboardInterrupt
                marks[p], marks[c] = p.logged, c.logged
                t = t0 + k * delta
                r = [float(v) for v in sc.ref(t)]
                force = [float(v) for v in sc.force(t)] if has_force else [0.0, 0.0, 0.0]
                current = p
                pf.fmi2GetReal(pf.component, plant_out_vr, len(plant_out), plant_out)
                y = plant_out[:]
                x = [y[i] for i in state_idx]
                stop_now = lost(np.array(x), np.array(r), abort_distance)
                if measure is not None and not stop_now:
                    x = measure(t, np.array(x)).tolist()
                current = c
                if gs and k < n and not stop_now:
                    ctrl_in[:] = x + r
                    cf.fmi2SetReal(cf.component, ctrl_in_vr, len(ctrl_in), ctrl_in)
                    cf.fmi2DoStep(cf.component, t, delta, 1)
                cf.fmi2GetReal(cf.component, ctrl_real_vr, len(ctrl_real), ctrl_real)
                if c_int:
                    cf.fmi2GetInteger(cf.component, ctrl_int_vr, len(ctrl_int), ctrl_int)
                cr, ci = ctrl_real[:], ctrl_int[:]
                if stop_now or k % record_every == 0 or k == n:
                    recorder.add((t, *y, *r, *force,
                                  *[cr[j] if kind == "r" else ci[j] for kind, j in ctrl_order]))
                if stop_now or k == n:
                    break
                plant_in[:] = [cr[j] for j in u_idx] + (force if has_force else [])
                current = p
                pf.fmi2SetReal(pf.component, plant_in_vr, len(plant_in), plant_in)
                if not gs:
                    current = c
                    ctrl_in[:] = x + r
                    cf.fmi2SetReal(cf.component, ctrl_in_vr, len(ctrl_in), ctrl_in)
                    cf.fmi2DoStep(cf.component, t, delta, 1)
                current = p
                pf.fmi2DoStep(pf.component, t, delta, 1)
                if bar is not None and k % 100 == 0:
                    bar.update(100 if k else 0)
        except KeyboardInterrupt:
            result = recorder.close()
            raise CosimInterrupted(
                f"interrupted at t = {t:.6g} s after {k} of {n} steps; "
                f"{len(result)} rows kept" + (f" in {csv_path}" if csv_path else ""),
                result, t) from None
        except Exception as exc:
            result = recorder.close()
            what = str(exc).rstrip(".")
            if hasattr(exc, "function") and hasattr(exc, "status"):
                labels = ("ok", "warning", "discard", "error", "fatal", "pending")
                what = f"{exc.function} returned {labels[exc.status] if 0 <= exc.status < 6 else exc.status}"
            raise CosimError(
                f"{current.path.name}: {what} at t = {t:.6g} s: "
                f"{current.messages_since(marks[current])}",
                result, t) from None
        finally:
            if previous_handler is not None:
                signal.signal(signal.SIGINT, previous_handler)
            if bar is not None:
                bar.close()
        wall = time.perf_counter() - start
        result = recorder.close()
        return CosimRun(result, sc, algorithm, k, wall,
                        None if csv_path is None else Path(csv_path), stopped_early=k < n,
                        load_time=self.load_time)

    @staticmethod
    def _progress(n: int, progress: bool | None):
        show = (sys.stderr.isatty() and n >= PROGRESS_MIN_STEPS) if progress is None \
            else progress
        if not show:
            return None
        from tqdm import tqdm
        return tqdm(total=n, unit="step", delay=2.0 if progress is None else 0.0,
                    file=sys.stderr, leave=False)


def cosimulate(scenario: Scenario | str, plant_fmu, controller_fmu, **kwargs) -> CosimRun:
    """Load both FMUs, run one scenario, free everything; ``kwargs`` go to
    :meth:`CoSimulation.run`."""
    with CoSimulation(plant_fmu, controller_fmu) as cs:
        return cs.run(scenario, **kwargs)
