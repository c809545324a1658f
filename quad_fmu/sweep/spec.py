"""Sweep specs: a TOML file naming a base scenario, the parameters to vary and the
metrics to keep, checked whole before any run starts.

::

    [sweep]
    name = "mass-inertia"
    scenario = "vcca2015-fig3"        # quad-fmu list
    stop = 5.0                        # optional overrides: model, delta, algorithm, stop
    vehicle = "crazyflie2"            # optional: a vehicle preset (quad-fmu list)
    faults = ["wind-gust"]            # optional, switched on in every run
    metrics = ["rmse", "max_position_error", "diverged"]   # optional; default: all
    samples = 20                      # draws of the random parameters (needed with them)
    seed = 1
    plot_metric = "max_position_error"

    [parameters]
    "plant.m" = { start = 0.7, stop = 1.3, count = 7, scale = true }   # linear range
    "plant.inertia" = { values = [0.5, 1.0, 2.0] }                      # grid
    q = { start = 0.1, stop = 10, count = 5, spacing = "log" }          # log range
    r1 = { distribution = "lognormal", mean = 0.0, sigma = 0.5 }        # random
    fault = { values = ["none", "wind-gust"] }

Every grid parameter is a dimension of a Cartesian product; the random
parameters give ``samples`` draws, the same draws at every grid point (common
random numbers), each parameter from its own stream of ``seed``. See
:data:`PARAMETERS` for the names and docs/sweeps.md for the rules.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..closed_loop import ALGORITHMS
from ..errors import QuadFmuError
from ..linear_models import MODELS
from ..names import INPUT_NAMES, OUTPUT_NAMES, STATE_NAMES
from ..params import VEHICLES
from ..scenarios import (BASELINES, FAULTS, SCENARIOS, VARIANTS, Scenario, on_vehicle,
                         with_fault, with_variant)


class SweepSpecError(QuadFmuError, ValueError):
    """A sweep spec is refused (the message names what is wrong)."""


#: Vehicle parameters of plant and controller (``plant.m``, ``controller.Ix``, ...).
VEHICLE = ("b", "l", "d", "m", "g", "Ix", "Iy", "Iz", "w_max")
INERTIAS = ("Ix", "Iy", "Iz")
#: The controller a run flies (the ``controller`` parameter): in process only.
CONTROLLER_KINDS = ("RHC",) + BASELINES
#: FMU kinds (quad_fmu.fmi.build.FMU_KINDS): "native" (C, the default) and "python".
FMU_KINDS = ("native", "python")
Q_NAMES = tuple(f"q{i}" for i in range(1, len(STATE_NAMES) + 1))
R_NAMES = tuple(f"r{i}" for i in range(1, len(INPUT_NAMES) + 1))


@dataclass(frozen=True)
class ParamInfo:
    """What a sweep parameter is: numeric or a choice, and whether ``scale`` applies."""

    description: str
    choices: tuple | None = None       # categorical values, None for numbers
    scalable: bool = False             # scale = true multiplies the base value
    always_scale: bool = False         # the value is a factor by definition
    in_process_only: bool = False


def _parameters() -> dict[str, ParamInfo]:
    p: dict[str, ParamInfo] = {}
    for v in VEHICLE:
        p[f"plant.{v}"] = ParamInfo(f"the plant's {v} (the controller keeps its belief)",
                                    scalable=True)
        p[f"controller.{v}"] = ParamInfo(f"the controller's belief of {v}", scalable=True)
    p["plant.inertia"] = ParamInfo("factor on the plant's Ix, Iy, Iz", always_scale=True)
    p["controller.inertia"] = ParamInfo("factor on the controller's Ix, Iy, Iz",
                                        always_scale=True)
    for i, n in enumerate(Q_NAMES):
        p[n] = ParamInfo(f"Q[{i}, {i}] ({STATE_NAMES[i]})", scalable=True)
    for i, n in enumerate(R_NAMES):
        p[n] = ParamInfo(f"R[{i}, {i}] ({INPUT_NAMES[i]})", scalable=True)
    p["q"] = ParamInfo("factor on all of Q", always_scale=True)
    p["r"] = ParamInfo("factor on all of R", always_scale=True)
    p["delta"] = ParamInfo("communication and sampling period [s]")
    p["tau_motor"] = ParamInfo("motor time constant of the plant [s] (with rotor limits)")
    p["model"] = ParamInfo("linear model of the RHC", choices=tuple(MODELS))
    p["algorithm"] = ParamInfo("master algorithm", choices=tuple(ALGORITHMS))
    p["rotor_limits"] = ParamInfo("rotor limits in plant and controller",
                                  choices=(False, True))
    p["fault"] = ParamInfo("a fault of quad-fmu list, or none",
                           choices=("none",) + tuple(FAULTS))
    p["controller"] = ParamInfo("the controller flown (in process only)",
                                choices=CONTROLLER_KINDS, in_process_only=True)
    p["vehicle"] = ParamInfo("the vehicle preset flown (quad-fmu list; a real one with "
                             "rotor limits at its w_max and its motor lag)",
                             choices=tuple(VEHICLES))
    p["variant"] = ParamInfo("the RHC's additions beyond the paper (a variant of quad-fmu "
                             "list), or none: the paper's controller",
                             choices=("none",) + tuple(VARIANTS))
    return p


#: Every parameter a sweep can vary.
PARAMETERS: dict[str, ParamInfo] = _parameters()
#: Aliases accepted for a parameter name.
ALIASES = {"controller_kind": "controller"}

#: Columns every row has, whatever ``metrics`` keeps.
STATUS_COLUMNS = ("held_steps", "saturated_steps", "singular_F_rows", "riccati_failed_rows")
ALWAYS = ("wall_time_s",) + STATUS_COLUMNS
#: Metric columns that are not floats.
METRIC_TYPES = {"scenario": "string", "model": "string", "algorithm": "string",
                "steps": "int64", "diverged": "bool",
                **{n: "int64" for n in STATUS_COLUMNS}}
GROUPS = ("rmse", "max_error", "settling_time")

_SWEEP_KEYS = {"name", "scenario", "vehicle", "model", "delta", "algorithm", "stop", "faults",
               "metrics", "samples", "seed", "in_process", "fmus", "batch_size",
               "plot_metric"}
_DIM_KEYS = {"values", "start", "stop", "count", "spacing", "distribution", "low", "high",
             "mean", "std", "sigma", "scale"}
DISTRIBUTIONS = {"uniform": ("low", "high"), "normal": ("mean", "std"),
                 "lognormal": ("mean", "sigma")}
#: Runs a sweep may have: its runs are listed (and their ids hashed) before the first
#: starts; a larger study is split into several specs.
MAX_RUNS = 1_000_000


def metric_names(sc: Scenario) -> tuple[str, ...]:
    """The flattened keys of metrics.json (``quad-fmu simulate``) for a scenario."""
    steps = [s for s in sc.ref.steps if s.time > 0.0]
    settle = [f"settling_time.{s.output}@{s.time:g}"
              for name in OUTPUT_NAMES for s in steps if s.output == name]
    return ("scenario", "model", "algorithm", "delta", "stop", "steps",
            *(f"rmse.{n}" for n in OUTPUT_NAMES), *(f"max_error.{n}" for n in OUTPUT_NAMES),
            "max_position_error", *settle, "diverged", *STATUS_COLUMNS,
            "wall_time_s", "load_time_s", "real_time_factor")


@dataclass(frozen=True)
class Dimension:
    """One swept parameter: grid values, or the draws of a random one."""

    name: str
    kind: str                   # "grid" or "random"
    values: tuple
    scale: bool = False
    definition: dict = field(default_factory=dict)

    @property
    def numeric(self) -> bool:
        return PARAMETERS[self.name].choices is None


@dataclass(frozen=True)
class Run:
    """One run of a sweep: its position, stable id and parameter values."""

    index: int
    run_id: str
    values: dict
    sample: int | None = None


@dataclass
class SweepSpec:
    """A checked sweep spec (:func:`load_spec`, :func:`parse_spec`)."""

    name: str
    scenario: str
    overrides: dict
    faults: tuple
    dimensions: list
    metrics: tuple
    samples: int | None = None
    seed: int = 0
    in_process: bool = False
    fmus: str = "native"
    batch_size: int | None = None
    plot_metric: str = "max_position_error"
    source: str = ""
    vehicle: str | None = None

    # --- the scenario of a run -------------------------------------------------------
    @property
    def base(self) -> Scenario:
        """The base scenario with the [sweep] overrides and vehicle (faults not yet on)."""
        sc = SCENARIOS[self.scenario].with_overrides(**self.overrides)
        return sc if self.vehicle is None else on_vehicle(sc, self.vehicle)

    @property
    def grid(self) -> list[Dimension]:
        return [d for d in self.dimensions if d.kind == "grid"]

    @property
    def random(self) -> list[Dimension]:
        return [d for d in self.dimensions if d.kind == "random"]

    @property
    def runner(self) -> str:
        """"in-process" or "fmu:<kind>"."""
        return "in-process" if self.in_process else f"fmu:{self.fmus}"

    def definition(self) -> dict:
        """What every run id depends on besides its parameter values."""
        out = {"scenario": self.scenario, "overrides": self.overrides,
               "faults": list(self.faults), "runner": self.runner}
        if self.vehicle is not None:
            out["vehicle"] = self.vehicle
        return out

    def scenario_for(self, values: dict) -> tuple[Scenario, str]:
        """The scenario of a run and the controller it flies."""
        sc = self.base
        if values.get("variant", "none") != "none":
            sc = with_variant(sc, values["variant"])
        if "vehicle" in values:
            sc = on_vehicle(sc, values["vehicle"])
        fields_ = {k: values[k] for k in ("model", "algorithm", "delta", "rotor_limits",
                                          "tau_motor") if k in values}
        if fields_:
            sc = sc.with_overrides(**fields_)
        faults = list(self.faults)
        if values.get("fault", "none") != "none":
            faults.append(values["fault"])
        for f in faults:
            sc = with_fault(sc, f)
        plant_base = sc.plant_params.as_dict()
        belief = sc.controller_params.as_dict()
        plant, ctrl = dict(sc.plant_changes), dict(belief)
        q, r = list(sc.q), list(sc.r)
        for name, value in values.items():
            d = self._dim(name)
            scale = d.scale if d is not None else False
            if name in ("plant.inertia", "controller.inertia"):
                target, base = (plant, plant_base) if name.startswith("plant") else (ctrl, belief)
                for k in INERTIAS:
                    target[k] = value * base[k]
            elif name.startswith("plant."):
                k = name[6:]
                plant[k] = value * plant_base[k] if scale else value
            elif name.startswith("controller."):
                k = name[11:]
                ctrl[k] = value * belief[k] if scale else value
            elif name == "q":
                q = [value * v for v in q]
            elif name == "r":
                r = [value * v for v in r]
        for name, value in values.items():       # single weights after the factors
            d = self._dim(name)
            if name in Q_NAMES:
                i = Q_NAMES.index(name)
                q[i] = value * q[i] if d.scale else value
            elif name in R_NAMES:
                i = R_NAMES.index(name)
                r[i] = value * r[i] if d.scale else value
        sc = sc.with_overrides(plant_changes=plant, controller_changes=ctrl,
                               q=tuple(q), r=tuple(r))
        return sc, values.get("controller", "RHC")

    def _dim(self, name: str) -> Dimension | None:
        return next((d for d in self.dimensions if d.name == name), None)

    # --- the runs ----------------------------------------------------------------------
    def runs(self) -> list[Run]:
        """Every run, in a fixed order (grid points in order, then the samples)."""
        definition = self.definition()
        grid = self.grid
        samples = range(self.samples) if self.random else [None]
        out = []
        for point in itertools.product(*(d.values for d in grid)):
            for s in samples:
                values = {d.name: v for d, v in zip(grid, point)}
                if s is not None:
                    values.update({d.name: d.values[s] for d in self.random})
                out.append(Run(len(out), run_id(definition, values, s), values, s))
        return out


def run_id(definition: dict, values: dict, sample: int | None = None) -> str:
    """A stable id of a run: the spec's definition, the parameter values and the sample."""
    text = json.dumps({"definition": definition, "values": values, "sample": sample},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _number(where: str, key: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value):
        raise SweepSpecError(f"{where}: {key} must be a finite number, got {value!r}")
    return float(value)


def _flatten(table: dict, prefix: str = "") -> dict:
    """[parameters] with dotted TOML keys (plant.m = {...} nests) flattened."""
    out = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and value and not (set(value) & _DIM_KEYS):
            items = _flatten(value, name + ".").items()
        else:
            items = ((name, value),)
        for n, v in items:                 # "plant.m" = {...} beside [parameters.plant] m
            if n in out:
                raise SweepSpecError(f"parameter {n!r} is given twice")
            out[n] = v
    return out


def _table(where: str, value) -> dict:
    if not isinstance(value, dict):
        raise SweepSpecError(f"{where} must be a table, got {value!r}")
    return value


def _count(where: str, what: str, n: int) -> None:
    if n > MAX_RUNS:
        raise SweepSpecError(f"{where}: {what} {n:,} is more than the {MAX_RUNS:,} runs a "
                             f"sweep may have; split the study into several specs")


def _dimension(name: str, d, samples: int | None, seed: int) -> Dimension:
    """A [parameters] entry checked into a Dimension: its grid values or random draws."""
    where = f"parameter {name!r}"
    canonical = ALIASES.get(name, name)
    if canonical not in PARAMETERS:
        raise SweepSpecError(f"unknown parameter {name!r}; known: "
                             f"{', '.join(PARAMETERS)}")
    info = PARAMETERS[canonical]
    if not isinstance(d, dict):
        raise SweepSpecError(f"{where}: expected a table like {{ values = [...] }}, got {d!r}")
    unknown = set(d) - _DIM_KEYS
    if unknown:
        raise SweepSpecError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
    scale = _scale(where, info, d)
    kind = _dimension_kind(where, info, d)
    if kind == "values":
        return Dimension(canonical, "grid", _grid_values(where, info, d["values"]), scale,
                         dict(d))
    if kind == "range":
        return Dimension(canonical, "grid", _range_values(where, d), scale, dict(d))
    return Dimension(canonical, "random", _random_values(where, canonical, d, samples, seed),
                     scale, dict(d))


def _scale(where: str, info: ParamInfo, d: dict) -> bool:
    """The entry's ``scale`` flag, checked against what the parameter allows."""
    scale = d.get("scale", False)
    if not isinstance(scale, bool):
        raise SweepSpecError(f"{where}: scale must be true or false, got {scale!r}")
    if scale and not info.scalable:
        raise SweepSpecError(f"{where}: scale does not apply to it"
                             + (" (it is a factor already)" if info.always_scale else ""))
    return scale


def _dimension_kind(where: str, info: ParamInfo, d: dict) -> str:
    """The one form the entry takes: "values", "range" or "distribution"."""
    kinds = [k for k, keys in (("values", {"values"}), ("range", {"start", "stop", "count",
                                                                    "spacing"}),
                                ("distribution", {"distribution", "low", "high", "mean",
                                                  "std", "sigma"})) if set(d) & keys]
    if len(kinds) != 1:
        raise SweepSpecError(f"{where}: give exactly one of values = [...], a range "
                             f"(start, stop, count), or a distribution; got "
                             f"{', '.join(kinds) or 'none'}")
    kind = kinds[0]
    if info.choices is not None and kind != "values":
        raise SweepSpecError(f"{where}: takes values = [...] of {', '.join(map(str, info.choices))}")
    return kind


def _grid_values(where: str, info: ParamInfo, values) -> tuple:
    """The checked ``values = [...]`` of an entry: choices of the parameter, or numbers."""
    if not isinstance(values, list) or not values:
        raise SweepSpecError(f"{where}: empty values (expected a non-empty list)")
    if info.choices is not None:
        for v in values:
            if v not in info.choices or (isinstance(v, bool) != isinstance(
                    info.choices[0], bool)):
                raise SweepSpecError(f"{where}: unknown value {v!r}; known: "
                                     f"{', '.join(map(str, info.choices))}")
        values = tuple(values)
    else:
        values = tuple(_number(where, "each value", v) for v in values)
    if len(set(values)) != len(values):
        raise SweepSpecError(f"{where}: repeated values")
    return values


def _range_values(where: str, d: dict) -> tuple[float, ...]:
    """The values of a range entry (start, stop, count, linear or log spacing)."""
    missing = {"start", "stop", "count"} - set(d)
    if missing:
        raise SweepSpecError(f"{where}: a range needs start, stop and count "
                             f"(missing {', '.join(sorted(missing))})")
    a, b = _number(where, "start", d["start"]), _number(where, "stop", d["stop"])
    count = d["count"]
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise SweepSpecError(f"{where}: empty range (count must be an integer >= 1, "
                             f"got {count!r})")
    _count(where, "count", count)
    if count > 1 and a == b:
        raise SweepSpecError(f"{where}: empty range (start == stop with count {count})")
    if a > b:
        raise SweepSpecError(f"{where}: start {a:g} > stop {b:g} (a range runs from start "
                             f"up to stop: swap them)")
    spacing = d.get("spacing", "linear")
    if spacing == "linear":
        values = np.linspace(a, b, count)
    elif spacing == "log":
        if a <= 0 or b <= 0:
            raise SweepSpecError(f"{where}: a log range needs start and stop > 0")
        values = np.geomspace(a, b, count)
    else:
        raise SweepSpecError(f"{where}: spacing must be linear or log, got {spacing!r}")
    return tuple(float(v) for v in values)


def _random_values(where: str, canonical: str, d: dict, samples: int | None,
                   seed: int) -> tuple[float, ...]:
    """The ``samples`` draws of a distribution entry, from the parameter's own stream."""
    dist = d.get("distribution")
    if not isinstance(dist, str) or dist not in DISTRIBUTIONS:
        raise SweepSpecError(f"{where}: unknown distribution {dist!r}; known: "
                             f"{', '.join(DISTRIBUTIONS)}")
    args = DISTRIBUTIONS[dist]
    extra = (set(d) & {"low", "high", "mean", "std", "sigma"}) - set(args)
    missing = set(args) - set(d)
    if missing or extra:
        raise SweepSpecError(f"{where}: distribution {dist!r} takes {' and '.join(args)}"
                             + (f" (missing {', '.join(sorted(missing))})" if missing else "")
                             + (f" (not {', '.join(sorted(extra))})" if extra else ""))
    a, b = (_number(where, k, d[k]) for k in args)
    if dist == "uniform" and not b > a:
        raise SweepSpecError(f"{where}: uniform needs high > low, got low {a:g}, high {b:g}")
    if dist in ("normal", "lognormal") and not b > 0:
        raise SweepSpecError(f"{where}: {dist} needs {args[1]} > 0, got {b:g}")
    if samples is None:
        raise SweepSpecError(f"{where}: a random parameter needs samples = N in [sweep]")
    # one stream per parameter, from the seed and the name
    key = int(hashlib.sha256(canonical.encode()).hexdigest()[:8], 16)
    rng = np.random.default_rng([seed, key])
    draw = {"uniform": rng.uniform, "normal": rng.normal, "lognormal": rng.lognormal}[dist]
    return tuple(float(v) for v in draw(a, b, samples))


def _metrics(selected, names: tuple[str, ...]) -> tuple[str, ...]:
    if selected is None:
        return names
    if not isinstance(selected, list) or not all(isinstance(m, str) for m in selected):
        raise SweepSpecError(f"[sweep] metrics must be a list of names, got {selected!r}")
    keep = []
    for m in selected:
        hits = [n for n in names if n == m or (m in GROUPS and n.startswith(m + "."))]
        if not hits:
            raise SweepSpecError(f"unknown metric {m!r}; known: {', '.join(names)} "
                                 f"(or a group: {', '.join(GROUPS)})")
        keep += [h for h in hits if h not in keep]
    return tuple(keep) + tuple(n for n in ALWAYS if n not in keep)


def parse_spec(data: dict, source: str = "", *, in_process: bool | None = None,
               fmus: str | None = None) -> SweepSpec:
    """Check a spec (the TOML as a dict) whole; SweepSpecError naming the culprit."""
    sw = _sweep_table(data)
    name = _sweep_name(sw, source)
    sc_name = _scenario_name(sw)
    overrides = _overrides(sw)
    base, vehicle_name = _base(sw, sc_name, overrides)
    faults = _faults(sw)
    samples, seed = _samples_and_seed(sw)
    dims = _dimensions(data, samples, seed)
    ip, kind = _runner_choice(sw, dims, in_process, fmus)
    batch = _batch_size(sw)
    metrics, plot_metric = _kept_metrics(sw, base, faults)
    return SweepSpec(name, sc_name, overrides, tuple(faults), dims, metrics, samples, seed,
                     ip, kind, batch, plot_metric, source, vehicle_name)


def _sweep_table(data: dict) -> dict:
    """The [sweep] table, after checking the spec's tables and the table's keys."""
    unknown = set(data) - {"sweep", "parameters"}
    if unknown:
        raise SweepSpecError(f"unknown table(s) {', '.join(sorted(unknown))} "
                             f"(expected [sweep] and [parameters])")
    sw = _table("[sweep]", data.get("sweep", {}))
    unknown = set(sw) - _SWEEP_KEYS
    if unknown:
        raise SweepSpecError(f"[sweep]: unknown key(s) {', '.join(sorted(unknown))}; "
                             f"known: {', '.join(sorted(_SWEEP_KEYS))}")
    return sw


def _sweep_name(sw: dict, source: str) -> str:
    """The sweep's name (its results folder): [sweep] name, else the spec file's stem."""
    name = sw.get("name", Path(source).stem if source else "sweep")
    if not isinstance(name, str) or name in ("", ".", "..") or Path(name).name != name \
            or "\\" in name:
        raise SweepSpecError(f"[sweep] name must be a folder name (the results go to "
                             f"out/sweep/NAME), got {name!r}")
    return name


def _scenario_name(sw: dict) -> str:
    """The base scenario's name, checked to be a known scenario."""
    sc_name = sw.get("scenario")
    if sc_name is None:
        raise SweepSpecError("[sweep]: scenario = NAME is missing (see quad-fmu list)")
    if not isinstance(sc_name, str) or sc_name not in SCENARIOS:
        raise SweepSpecError(f"unknown scenario {sc_name!r}; known: {', '.join(SCENARIOS)}")
    return sc_name


def _overrides(sw: dict) -> dict:
    """The [sweep] overrides of the scenario (model, delta, algorithm, stop), typed."""
    overrides = {k: sw[k] for k in ("model", "delta", "algorithm", "stop") if k in sw}
    for k, v in overrides.items():
        if k in ("model", "algorithm"):
            if not isinstance(v, str):
                raise SweepSpecError(f"[sweep] {k} must be a name, got {v!r}")
        else:
            _number("[sweep]", k, v)
    return overrides


def _base(sw: dict, sc_name: str, overrides: dict) -> tuple[Scenario, str | None]:
    """The base scenario with the overrides and the [sweep] vehicle, and that vehicle."""
    try:
        base = SCENARIOS[sc_name].with_overrides(**overrides)
    except QuadFmuError as exc:
        raise SweepSpecError(f"[sweep]: {exc}") from None
    if base.delta > base.stop:
        raise SweepSpecError(f"[sweep]: delta = {base.delta:g} s is longer than stop = "
                             f"{base.stop:g} s: not one period to run")
    vehicle_name = sw.get("vehicle")
    if vehicle_name is not None:
        if not isinstance(vehicle_name, str) or vehicle_name not in VEHICLES:
            raise SweepSpecError(f"[sweep] unknown vehicle {vehicle_name!r}; known: "
                                 f"{', '.join(VEHICLES)}")
        base = on_vehicle(base, vehicle_name)
    return base, vehicle_name


def _faults(sw: dict) -> list:
    """The faults switched on in every run, checked to be known ones."""
    faults = sw.get("faults", [])
    if not isinstance(faults, list):
        raise SweepSpecError(f"[sweep] faults must be a list of names, got {faults!r}")
    for f in faults:
        if not isinstance(f, str) or f not in FAULTS:
            raise SweepSpecError(f"unknown fault {f!r}; known: {', '.join(FAULTS)}")
    return faults


def _samples_and_seed(sw: dict) -> tuple[int | None, int]:
    """The draws of the random parameters (None if not given) and their seed."""
    samples = sw.get("samples")
    if samples is not None and (isinstance(samples, bool) or not isinstance(samples, int)
                                or samples < 1):
        raise SweepSpecError(f"[sweep] samples must be an integer >= 1, got {samples!r}")
    if samples is not None:
        _count("[sweep]", "samples", samples)
    seed = sw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SweepSpecError(f"[sweep] seed must be an integer >= 0, got {seed!r}")
    return samples, seed


def _dimensions(data: dict, samples: int | None, seed: int) -> list[Dimension]:
    """The [parameters] as dimensions, checked one by one and together (each parameter
    once, the number of runs, samples with random parameters, weights with variants)."""
    params = _flatten(_table("[parameters]", data.get("parameters", {})))
    if not params:
        raise SweepSpecError("[parameters]: nothing to vary")
    dims = [_dimension(n, d, samples, seed) for n, d in params.items()]
    if len({d.name for d in dims}) != len(dims):
        raise SweepSpecError("a parameter is given twice (under two names)")
    sizes = [len(d.values) for d in dims if d.kind == "grid"] + (
        [] if samples is None else [samples])
    _count("[parameters]", f"{' x '.join(map(str, sizes))} =", math.prod(sizes))
    if samples is not None and not any(d.kind == "random" for d in dims):
        raise SweepSpecError("[sweep] samples is given but no parameter is random")
    tuned = [v for d in dims if d.name == "variant" for v in d.values
             if VARIANTS.get(v, {}).get("weights") == "tuned"]
    weights = [d.name for d in dims if d.name in ("q", "r") + Q_NAMES + R_NAMES]
    if tuned and weights:
        raise SweepSpecError(f"parameter {weights[0]!r}: the variant {tuned[0]!r} flies its "
                             f"tuned weights, not Q and R: sweep the weights with variant "
                             f"none or additions")
    return dims


def _runner_choice(sw: dict, dims: list[Dimension], in_process: bool | None,
                   fmus: str | None) -> tuple[bool, str]:
    """Whether the runs are in process and the FMU kind (the CLI's choice over the
    spec's), checked against parameters that are in process only."""
    ip = sw.get("in_process", False) if in_process is None else in_process
    if not isinstance(ip, bool):
        raise SweepSpecError(f"[sweep] in_process must be true or false, got {ip!r}")
    kind = sw.get("fmus", "native") if fmus is None else fmus
    if kind not in FMU_KINDS:
        raise SweepSpecError(f"unknown FMU kind {kind!r}; known: {', '.join(FMU_KINDS)}")
    if not ip:
        for d in dims:
            if PARAMETERS[d.name].in_process_only:
                raise SweepSpecError(f"parameter {d.name!r} is in process only (the FMUs "
                                     f"hold the RHC): set in_process = true or pass "
                                     f"--in-process")
    return ip, kind


def _batch_size(sw: dict) -> int | None:
    """The [sweep] batch_size (runs per task), None if not given."""
    batch = sw.get("batch_size")
    if batch is not None and (isinstance(batch, bool) or not isinstance(batch, int)
                              or batch < 1):
        raise SweepSpecError(f"[sweep] batch_size must be an integer >= 1, got {batch!r}")
    return batch


def _kept_metrics(sw: dict, base: Scenario, faults: list) -> tuple[tuple[str, ...], str]:
    """The metric columns kept and the numeric one plotted."""
    metrics = _metrics(sw.get("metrics"), metric_names(with_faults(base, faults)))
    numeric = [m for m in metrics if METRIC_TYPES.get(m) not in ("string", "bool")]
    plot_metric = sw.get("plot_metric", "max_position_error" if "max_position_error" in
                         metrics else numeric[0])
    if plot_metric not in metrics or METRIC_TYPES.get(plot_metric) in ("string", "bool"):
        raise SweepSpecError(f"[sweep] plot_metric {plot_metric!r} is not a numeric metric "
                             f"kept ({', '.join(numeric)})")
    return metrics, plot_metric


def with_faults(sc: Scenario, faults) -> Scenario:
    for f in faults:
        sc = with_fault(sc, f)
    return sc


def load_spec(path, **kwargs) -> SweepSpec:
    """Read and check a TOML sweep spec (``kwargs``: in_process, fmus from the CLI)."""
    try:
        import tomllib
    except ModuleNotFoundError:            # Python 3.10
        import tomli as tomllib
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SweepSpecError(f"{path}: no such sweep spec") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepSpecError(f"{path}: not valid TOML: {exc}") from None
    try:
        return parse_spec(data, str(path), **kwargs)
    except SweepSpecError as exc:
        raise SweepSpecError(f"{path}: {exc}") from None
