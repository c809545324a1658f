"""A fixed-step co-simulation master for a system of N FMI 2.0 co-simulation FMUs.

:class:`SystemSimulation` takes a :class:`~quad_fmu.fmi.ssp.SystemSpec` (read from
an .ssp by :func:`~quad_fmu.fmi.ssp.read_ssp`), checks it against the FMUs,
loads every component through :class:`~quad_fmu.fmi.instance.FmuInstance`,
applies each component's parameter binding in initialization mode and steps
the components at the communication points t_k = t0 + k h.

Checks, all before the first step, reported together in one
:class:`~quad_fmu.fmi.errors.CosimError` naming each element: duplicate
component names; a component's FMU missing from the SSP, unreadable or not FMI
2.0 co-simulation; a connector the FMU lacks, or whose kind (causality), type or
unit differs from the FMU variable's; a connection whose end is unknown
(dangling), runs the wrong way (not output/system input -> input/system output),
joins different types or units (no unit conversion is done: units must have the
same name or the same SSP definition); an input connected twice; a component
input neither connected nor with a start value; a system input with no signal.

Algorithms (``h`` from the SSP's ``org.quad-fmu.master`` annotation or the caller):

- ``jacobi``: at t_k every output is read, every input set from the values at
  t_k, every component stepped. Row k of the result holds the outputs at t_k.
- ``gauss-seidel``: the components step one after another in the *Gauss-Seidel
  order*, each with its inputs set from the latest outputs (those of the
  components already stepped in this step are at t_(k+1)). The order is a
  topological order of the component graph (an edge from each component to every
  component its outputs feed); ties, and cycles, are resolved by the order of the
  components in the SSD: Kahn's algorithm takes, among the components whose
  feeding components are all placed, the first in document order, and when a
  cycle leaves none, the first remaining component in document order. Row k
  holds, for each component, the outputs its consumers received for the step
  from t_k: after its step if its first consumer in the order comes after it,
  else (and for a component nobody consumes) the outputs at t_k.

Both are :func:`quad_fmu.closed_loop.run_units`, the algorithms of the built-in
master (:class:`quad_fmu.fmi.master.CoSimulation`) too. For the quadrotor loop
(:func:`~quad_fmu.fmi.ssp.quadrotor_system`: a plant and a controller, the
controller first in the SSD) the run is the built-in master's and the result has
its columns (:mod:`quad_fmu.records`); for any other system the columns are
``time`` and every connected output as ``component.variable``.
"""
from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path
from typing import Callable


from ..closed_loop import ALGORITHMS, check_run, lost, run_units
from ..names import (FORCE_NAMES, INPUT_NAMES, REFERENCE_ACCEL_NAMES,
                     REFERENCE_DERIVATIVE_NAMES, REFERENCE_NAMES, REFERENCE_RATE_NAMES,
                     STATE_NAMES)
from ..records import Recorder, RunResult, result_columns, result_dtype
from .errors import CosimError, CosimInterrupted
from .instance import FmuInstance
from .ssp import Component, SystemSpec, read_ssp, same_unit

_ROLE_SIGNATURES = {
    # role: (inputs it must have, outputs it must have), by SSD connector
    "plant": (INPUT_NAMES, STATE_NAMES),
    "controller": (STATE_NAMES + REFERENCE_NAMES, INPUT_NAMES),
}


def component_role(comp: Component) -> str | None:
    """"plant" or "controller" if the component's connectors are the role's, else None."""
    inputs = {c.name for c in comp.connectors if c.kind == "input"}
    outputs = {c.name for c in comp.connectors if c.kind == "output"}
    for role, (ins, outs) in _ROLE_SIGNATURES.items():
        if set(ins) <= inputs and set(outs) <= outputs:
            return role
    return None


def gauss_seidel_order(names: list[str], edges: set[tuple[str, str]]) -> list[str]:
    """Components in Gauss-Seidel order (see the module doc): Kahn's algorithm over
    ``edges`` (producer, consumer), ties and cycles resolved by the order of ``names``."""
    remaining = list(names)
    placed: list[str] = []
    while remaining:
        ready = [n for n in remaining
                 if all(p in placed or p == n for p, c in edges if c == n)]
        pick = ready[0] if ready else remaining[0]
        placed.append(pick)
        remaining.remove(pick)
    return placed


def _fmu_unit(v) -> str | None:
    return v.unit or (v.declaredType.unit if v.declaredType is not None else None)


def _fmu_type(v) -> str:
    return v.type


class SystemCheckError(CosimError):
    """The system cannot run as described; ``problems`` lists each one."""

    def __init__(self, where: str, problems: list[str]) -> None:
        super().__init__(f"{where}: {len(problems)} problem{'s' if len(problems) > 1 else ''} "
                         f"before the start:\n  " + "\n  ".join(problems))
        self.problems = problems


class _Unit:
    """One loaded component: its instance, and readers of all its outputs."""

    def __init__(self, comp: Component, fmu: FmuInstance) -> None:
        self.comp = comp
        self.name = comp.name
        self.fmu = fmu
        self.outputs = list(fmu.outputs)
        kinds = {n: fmu.vars[n].type for n in self.outputs}
        self.real = [n for n in self.outputs if kinds[n] == "Real"]
        self.integer = [n for n in self.outputs if kinds[n] in ("Integer", "Enumeration")]
        self.boolean = [n for n in self.outputs if kinds[n] == "Boolean"]
        unknown = [n for n in self.outputs
                   if n not in self.real + self.integer + self.boolean]
        self._read_real = fmu.reader(self.real)
        self._read_int = fmu.reader(self.integer, "Integer")
        self._unknown = unknown
        self._keys = [(self.name, n) for n in self.outputs]
        self.values: dict = {}                  # the system's values, shared by the units
        self.real_inputs: list[tuple[str, tuple]] = []   # (input, source key)
        self.other_inputs: list[tuple[str, tuple]] = []
        self._write = None

    def connect(self, inputs: list[tuple[str, tuple]]) -> None:
        for name, key in inputs:
            (self.real_inputs if self.fmu.vars[name].type == "Real"
             else self.other_inputs).append((name, key))
        self._write = self.fmu.writer([n for n, _ in self.real_inputs])
        self._real_keys = [k for _, k in self.real_inputs]

    def read(self, record: bool = True) -> list:
        """Put the current outputs into :attr:`values` under (component, output); they
        are returned in the order of :attr:`outputs` (the unit's part of a row)."""
        values = self.values
        mark = self.fmu.logged
        try:
            for n, v in zip(self.real, self._read_real()):
                values[(self.name, n)] = v
            for n, v in zip(self.integer, self._read_int()):
                values[(self.name, n)] = v
            if self.boolean:
                for n, v in zip(self.boolean,
                                self.fmu.fmu.getBoolean(self.fmu.vrs(self.boolean))):
                    values[(self.name, n)] = bool(v)
        except Exception as exc:
            raise self.fmu.error(exc, mark) from None
        return [values[key] for key in self._keys]

    def set_inputs(self, t: float) -> None:
        """Set the connected inputs from :attr:`values`."""
        values = self.values
        mark = self.fmu.logged
        try:
            if self._real_keys:
                self._write([values[k] for k in self._real_keys])
            if self.other_inputs:
                self.fmu.set_values({n: values[k] for n, k in self.other_inputs})
        except Exception as exc:
            raise self.fmu.error(exc, mark) from None

    def step(self, t: float, h: float) -> None:
        self.fmu.checked_step(t, h)


def _check_static(spec: SystemSpec, where: str) -> list[str]:
    """The problems visible in the SSD alone (no FMU opened)."""
    problems = []
    seen = set()
    for comp in spec.components:
        if comp.name in seen:
            problems.append(f"duplicate component name {comp.name!r}")
        seen.add(comp.name)
        if comp.fmu is None:
            problems.append(f"component {comp.name}: FMU {comp.source!r} is missing from "
                            f"the SSP")
    seen = set()
    for c in spec.connectors:
        if c.name in seen:
            problems.append(f"duplicate system connector {c.name!r}")
        seen.add(c.name)
        if c.kind not in ("input", "output"):
            problems.append(f"system connector {c.name}: kind {c.kind!r} is not supported "
                            f"(input or output)")
    fed: dict[str, list[str]] = {}
    for conn in spec.connections:
        ends = []
        for element, connector, side in ((conn.start_element, conn.start_connector, "start"),
                                         (conn.end_element, conn.end_connector, "end")):
            if element is not None and spec.component(element) is None:
                problems.append(f"connection {conn}: no element {element!r} ({side})")
                ends.append(None)
                continue
            c = spec.connector(element, connector)
            if c is None:
                owner = "the system" if element is None else f"component {element}"
                problems.append(f"connection {conn}: {owner} has no connector "
                                f"{connector!r} ({side})")
            ends.append(c)
        start, end = ends
        if start is not None:
            ok = start.kind == ("input" if conn.start_element is None else "output")
            if not ok:
                problems.append(f"connection {conn}: starts at {conn.start()} of kind "
                                f"{start.kind!r} (a component output or a system input "
                                f"must start a connection)")
        if end is not None:
            ok = end.kind == ("output" if conn.end_element is None else "input")
            if not ok:
                problems.append(f"connection {conn}: ends at {conn.end()} of kind "
                                f"{end.kind!r} (a component input or a system output "
                                f"must end a connection)")
            fed.setdefault(conn.end(), []).append(str(conn))
        if start is not None and end is not None:
            if start.type and end.type and start.type != end.type:
                problems.append(f"connection {conn}: type {start.type} -> {end.type}")
            elif not same_unit(spec.units, start.unit, end.unit):
                problems.append(f"connection {conn}: unit {start.unit or 'none'!s} -> "
                                f"{end.unit or 'none'!s}")
    for end, conns in fed.items():
        if len(conns) > 1:
            problems.append(f"input {end} is connected {len(conns)} times: "
                            + ", ".join(conns))
    return problems


def _check_fmu(comp: Component, fmu: FmuInstance, spec: SystemSpec,
               connected: set[str]) -> list[str]:
    """The problems between a component's connectors and its FMU."""
    problems = []
    for c in comp.connectors:
        v = fmu.vars.get(c.name)
        label = f"{comp.name}.{c.name}"
        if v is None:
            problems.append(f"connector {label}: FMU {fmu.path.name} has no variable "
                            f"{c.name!r}")
            continue
        if v.causality != c.kind:
            problems.append(f"connector {label}: kind {c.kind!r}, but the FMU variable has "
                            f"causality {v.causality!r}")
        if c.type is not None and c.type != _fmu_type(v):
            problems.append(f"connector {label}: type {c.type}, but the FMU variable is "
                            f"{_fmu_type(v)}")
        unit = _fmu_unit(v)
        if c.unit is not None and unit is not None and not same_unit(spec.units, c.unit, unit):
            problems.append(f"connector {label}: unit {c.unit}, but the FMU variable has "
                            f"unit {unit}")
    for v in fmu.md.modelVariables:
        if v.causality == "input" and f"{comp.name}.{v.name}" not in connected \
                and v.start is None:
            problems.append(f"input {comp.name}.{v.name} is not connected and has no start "
                            f"value")
    return problems


class SystemSimulation:
    """A system of FMUs, checked and loaded once, ready to run.

    Parameters
    ----------
    system : SystemSpec or path of an .ssp
    replace : dict, optional
        component name or role ("plant", "controller") -> another .fmu to use
        for that component (its connectors stay those of the SSD, checked
        against the new FMU).
    validate : bool
        Check the SSD and SSVs against the SSP 1.0 schemas when reading a file.

    Raises
    ------
    SystemCheckError
        Every problem found before the start (see the module doc), in one message.
    """

    def __init__(self, system, *, replace: dict | None = None,
                 validate: bool = False) -> None:
        start = time.perf_counter()
        self._tmp = None
        self.units: list[_Unit] = []
        if isinstance(system, SystemSpec):
            spec, where = system, system.name
        else:
            self._tmp = tempfile.mkdtemp(prefix="quadfmu_ssp_")
            try:
                spec = read_ssp(system, self._tmp, validate=validate)
            except BaseException:
                self.close()
                raise
            where = str(system)
        self.spec = spec
        self.where = where
        self.warnings: list[str] = []
        try:
            self._load(replace or {})
        except BaseException:
            self.close()
            raise
        self.load_time = time.perf_counter() - start

    # -- set-up ------------------------------------------------------------------------------
    def _load(self, replace: dict) -> None:
        spec = self.spec
        problems = []
        roles = {comp.name: component_role(comp) for comp in spec.components}
        fmus = {comp.name: comp.fmu for comp in spec.components}
        for key, path in replace.items():
            targets = [n for n in fmus if n == key] or [n for n, r in roles.items() if r == key]
            if len(targets) != 1:
                problems.append(f"--replace {key}: no component {'or role ' if not targets else ''}"
                                f"named {key!r}" if not targets else
                                f"--replace {key}: the role matches {', '.join(targets)}")
                continue
            fmus[targets[0]] = Path(path)
            if not Path(path).is_file():
                problems.append(f"component {targets[0]}: replacement FMU {path} does not exist")
        problems += _check_static(spec, self.where)
        connected = {conn.end() for conn in spec.connections}
        instances = {}
        seen = set()
        for comp in spec.components:
            if comp.name in seen or fmus[comp.name] is None or not Path(fmus[comp.name]).is_file():
                continue
            seen.add(comp.name)
            try:
                inst = FmuInstance(fmus[comp.name], role=f"component {comp.name}",
                                   instance_name=comp.name)
            except CosimError as exc:
                problems.append(f"component {comp.name}: {exc}")
                continue
            instances[comp.name] = inst
            self.units.append(_Unit(comp, inst))
            problems += _check_fmu(comp, inst, spec, connected)
            for p in comp.parameters:
                v = inst.vars.get(p.name)
                if v is None:
                    self.warnings.append(f"{comp.name}: parameter {p.name} of the binding "
                                         f"is not a variable of the FMU (ignored)")
                elif v.causality not in ("parameter", "input"):
                    problems.append(f"{comp.name}: parameter binding {p.name}: the FMU "
                                    f"variable has causality {v.causality!r}")
        if problems:
            raise SystemCheckError(self.where, problems)

        # the wiring: every connected input -> its source key
        self.system_inputs = [c.name for c in spec.connectors if c.kind == "input"]
        sources = {}
        for conn in spec.connections:
            key = (("system", conn.start_connector) if conn.start_element is None
                   else (conn.start_element, conn.start_connector))
            sources[(conn.end_element, conn.end_connector)] = key
        for unit in self.units:
            unit.connect([(n, key) for (e, n), key in sources.items() if e == unit.name])
        self.system_outputs = [(c.name, sources.get((None, c.name)))
                               for c in spec.connectors if c.kind == "output"]
        self.connected_outputs = []
        for conn in spec.connections:
            if conn.start_element is not None:
                key = (conn.start_element, conn.start_connector)
                if key not in self.connected_outputs:
                    self.connected_outputs.append(key)
        names = [u.name for u in self.units]
        edges = {(conn.start_element, conn.end_element) for conn in spec.connections
                 if conn.start_element is not None and conn.end_element is not None}
        self.order = gauss_seidel_order(names, edges)
        self._consumers = {n: [c for p, c in edges if p == n] for n in names}
        self._roles = roles
        self._layout()

    def _layout(self) -> None:
        """The result's columns: the quadrotor loop's or time + connected outputs."""
        roles = self._roles
        plant = [u for u in self.units if roles[u.name] == "plant"]
        ctrl = [u for u in self.units if roles[u.name] == "controller"]
        self.quadrotor = (len(self.units) == 2 and len(plant) == 1 and len(ctrl) == 1
                          and set(self.system_inputs) - set(REFERENCE_DERIVATIVE_NAMES)
                          == set(REFERENCE_NAMES + FORCE_NAMES)
                          and all(plant[0].fmu.vars[n].type == "Real"
                                  for n in plant[0].outputs))
        if self.quadrotor:
            p, c = plant[0], ctrl[0]
            self.plant, self.controller = p, c
            self.columns = result_columns(p.outputs, c.outputs)
            ctrl_columns = dict(zip(self.columns[-len(c.outputs):], c.outputs))
            kinds = {col: c.fmu.vars[ctrl_columns[col]].type for col in ctrl_columns}
            self.dtype = result_dtype(
                self.columns,
                [col for col, k in kinds.items() if k in ("Integer", "Enumeration")],
                [col for col, k in kinds.items() if k == "Boolean"])
            keys = ([(p.name, n) for n in p.outputs]
                    + [("system", n) for n in REFERENCE_NAMES + FORCE_NAMES]
                    + [(c.name, n) for n in c.outputs])
        else:
            keys = list(self.connected_outputs)
            self.columns = ("time",) + tuple(f"{e}.{n}" for e, n in keys)
            by_name = {u.name: u for u in self.units}
            kinds = {f"{e}.{n}": by_name[e].fmu.vars[n].type for e, n in keys}
            self.dtype = result_dtype(
                self.columns, [c for c, k in kinds.items() if k in ("Integer", "Enumeration")],
                [c for c, k in kinds.items() if k == "Boolean"])
        self._row_keys = keys

    def __enter__(self) -> "SystemSimulation":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for unit in reversed(self.units):
            unit.fmu.close()
        self.units = []
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    # -- the run -------------------------------------------------------------------------------
    def run(self, *, stop: float | None = None, step_size: float | None = None,
            algorithm: str | None = None, scenario=None,
            inputs: Callable[[float], dict] | None = None, t0: float | None = None,
            record_every: int = 1, csv_path=None, abort_distance: float = 1e3,
            interrupted: Callable[[], bool] | None = None) -> RunResult:
        """Initialize every component with its parameter binding and co-simulate.

        Parameters
        ----------
        stop, step_size, algorithm, t0 : optional
            Default: the SSP's (DefaultExperiment stop time, the master annotation's
            step size and algorithm; jacobi if none; t0 the DefaultExperiment's or 0).
        scenario : Scenario or name, optional
            Its reference and force signals drive the system inputs of the same
            names (x_ref .. psi_ref, Fx_ext .. Fz_ext). Default: the SSP's
            annotated scenario, if any.
        inputs : callable, optional
            t -> {system input name: value}, for system inputs not in the scenario.
        """
        from ..scenarios import SCENARIOS, scenario as named_scenario

        spec = self.spec
        algorithm = algorithm or spec.algorithm or "jacobi"
        if algorithm not in ALGORITHMS:
            raise CosimError(f"algorithm must be one of {', '.join(ALGORITHMS)}, "
                             f"got {algorithm!r}")
        h = step_size if step_size is not None else spec.step_size
        if h is None:
            raise CosimError(f"{self.where}: no communication step: the SSP has no "
                             f"org.quad-fmu.master annotation; give a step size")
        stop = stop if stop is not None else spec.stop_time
        if stop is None:
            raise CosimError(f"{self.where}: no stop time: the SSP has no DefaultExperiment "
                             f"stopTime; give one")
        t0 = t0 if t0 is not None else (spec.start_time or 0.0)
        n = check_run(h, stop - t0, t0, record_every, abort_distance)
        if scenario is None and spec.scenario in SCENARIOS:
            scenario = spec.scenario
        sc = named_scenario(scenario) if isinstance(scenario, str) else scenario
        if sc is not None and sc.sensor is not None:
            raise CosimError(f"scenario {sc.name!r} has sensor noise, which the built-in "
                             f"master applies; an SSP run does not")
        signal = self._signals(sc, inputs, t0)

        for unit in self.units:
            fmu = unit.fmu
            params = {p.name: p.value for p in unit.comp.parameters if p.name in fmu.vars}
            mark = fmu.logged
            try:
                fmu.initialize(t0, params)
            except CosimError:
                raise
            except Exception as exc:
                raise CosimError(f"{unit.name} ({fmu.path.name}): initialization failed: "
                                 f"{fmu.messages_since(mark)} ({exc})", None, t0) from None

        recorder = Recorder(self.dtype, n // record_every + 2, csv_path)
        start = time.perf_counter()
        try:
            k = self._loop(signal, t0, h, n, algorithm, record_every, recorder.add,
                           abort_distance, interrupted)
        except KeyboardInterrupt:
            result = recorder.close()
            raise CosimInterrupted(f"interrupted; {len(result)} rows kept", result) from None
        except CosimError as exc:
            exc.result = recorder.close()
            raise
        wall = time.perf_counter() - start
        return RunResult(recorder.close(), algorithm, k, wall, h, sc,
                         None if csv_path is None else Path(csv_path), stopped_early=k < n,
                         load_time=self.load_time, order=list(self.order),
                         quadrotor=self.quadrotor, warnings=list(self.warnings))

    def _signals(self, sc, inputs, t0) -> Callable[[float], dict]:
        """t -> values of every system input; refuses one that nothing drives."""
        names = self.system_inputs
        derivatives = sc is not None and sc.ref.derivatives is not None
        from_scenario = [n for n in names if sc is not None
                         and (n in REFERENCE_NAMES + FORCE_NAMES
                              or derivatives and n in REFERENCE_DERIVATIVE_NAMES)]
        extra = {} if inputs is None else inputs(t0)
        missing = [n for n in names if n not in from_scenario and n not in extra]
        if missing:
            raise SystemCheckError(self.where, [
                f"system input {n} has no signal (give a scenario or an inputs function)"
                for n in missing])
        ref_idx = [(n, REFERENCE_NAMES.index(n)) for n in from_scenario if n in REFERENCE_NAMES]
        force_idx = [(n, FORCE_NAMES.index(n)) for n in from_scenario if n in FORCE_NAMES]
        rate_idx = [(n, 0, REFERENCE_RATE_NAMES.index(n)) for n in from_scenario
                    if n in REFERENCE_RATE_NAMES] + [
            (n, 1, REFERENCE_ACCEL_NAMES.index(n)) for n in from_scenario
            if n in REFERENCE_ACCEL_NAMES]

        def signal(t: float) -> dict:
            out = {} if inputs is None else dict(inputs(t))
            if ref_idx:
                r = sc.ref(t)
                out.update({n: float(r[i]) for n, i in ref_idx})
            if force_idx:
                f = sc.force(t)
                out.update({n: float(f[i]) for n, i in force_idx})
            if rate_idx:
                d = sc.ref.rates(t)
                out.update({n: float(d[which][i]) for n, which, i in rate_idx})
            return out
        return signal

    def _loop(self, signal, t0, h, n, algorithm, record_every, record, abort_distance,
              interrupted) -> int:
        """The run: :func:`quad_fmu.closed_loop.run_units` over the components, wired
        through one dict of values keyed (component, variable) and ("system", input)."""
        values: dict = {}
        for unit in self.units:
            unit.values = values
        index = {u.name: i for i, u in enumerate(self.units)}
        row_sources = [(-1, name) if e == "system"
                       else (index[e], self.units[index[e]].outputs.index(name))
                       for e, name in self._row_keys]

        def signals(t: float) -> dict:
            s = signal(t)
            for name, v in s.items():
                values[("system", name)] = v
            return s

        def add(t: float, s: dict, outputs: list) -> None:
            record((t, *(s[j] if i < 0 else outputs[i][j] for i, j in row_sources)))

        stop = None
        if self.quadrotor:
            state_keys = [(self.plant.name, x) for x in STATE_NAMES]
            ref_keys = [("system", r) for r in REFERENCE_NAMES]

            def stop() -> bool:
                return lost([values[key] for key in state_keys],
                            [values[key] for key in ref_keys], abort_distance)
        position = {name: i for i, name in enumerate(self.order)}
        after = [bool(cons) and position[min(cons, key=position.get)] > position[u.name]
                 for u, cons in ((u, self._consumers[u.name]) for u in self.units)]
        return run_units(self.units, signals=signals, record=add, t0=t0, delta=h, n=n,
                         algorithm=algorithm, order=[index[name] for name in self.order],
                         after=after, record_every=record_every, stop=stop,
                         interrupted=interrupted)


def simulate_ssp(path, *, replace: dict | None = None, **kwargs) -> RunResult:
    """Load an .ssp, run it once (``kwargs`` go to :meth:`SystemSimulation.run`), free all."""
    with SystemSimulation(path, replace=replace) as sim:
        return sim.run(**kwargs)
