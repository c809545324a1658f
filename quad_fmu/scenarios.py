"""Named closed-loop scenarios: vehicle, weights, model, timing, references, disturbances.

A :class:`Scenario` fixes everything a run needs, the same way for the
in-process simulator (:meth:`Scenario.simulate`) and the FMU master
(:mod:`quad_fmu.cosim`), so the two can be compared run for run. Any field can
be overridden with :meth:`Scenario.with_overrides` (the CLI's options).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Callable

import numpy as np

from .controller import RecedingHorizonController
from .errors import ParameterError, ScenarioError
from .linear_models import MODELS
from .names import N_INPUTS, N_STATES
from .params import PRESETS, VehicleParams, preset
from .plant import DEFAULT_MAX_STEP, Actuator, Plant
from .references import Reference, reference
from .simulate import TIMINGS, check_timing, simulate


def _no_force(t: float) -> np.ndarray:
    return np.zeros(3)


def gust_pulse(t: float) -> np.ndarray:
    """A wind gust: 0.1 N along x and 0.05 N along y (0.2 g and 0.1 g on the
    vcca2015 vehicle) from 5 s to 7 s, with 0.5 s cosine ramps."""
    def ramp(a, b):
        if t <= a:
            return 0.0
        if t >= b:
            return 1.0
        return 0.5 - 0.5 * math.cos(math.pi * (t - a) / (b - a))
    s = ramp(5.0, 5.5) - ramp(6.5, 7.0)
    return np.array((0.1 * s, 0.05 * s, 0.0))


@dataclass(frozen=True)
class Scenario:
    """One closed-loop experiment.

    Attributes
    ----------
    name, description : str
    reference : str or Reference
        A reference trajectory, or the name of one in
        :data:`quad_fmu.references.REFERENCES`.
    preset : str
        Vehicle of the plant (``vcca2015`` or ``luukkonen2011``).
    controller_changes : dict
        Vehicle parameters the controller believes differently (model mismatch),
        e.g. ``{"m": 0.06}``.
    model : {"BL1", "BL2", "SDC"}
    q, r : tuple
        Diagonals of Q (12) and R (4).
    delta, stop : float
        Period and duration [s].
    algorithm : {"jacobi", "gauss-seidel"}
        Master algorithm; in process, jacobi is the "delayed" timing.
    rotor_limits : bool
        Rotor limits in plant and controller.
    tau_motor : float
        Motor lag of the plant [s] (with rotor limits).
    force : callable
        t -> external force (Fx, Fy, Fz) [N] on the plant.
    x0 : tuple
        Initial state of the plant.
    """

    name: str
    description: str
    reference: str | Reference = "steps"
    preset: str = "vcca2015"
    controller_changes: dict = field(default_factory=dict)
    model: str = "BL1"
    q: tuple = (1.0,) * N_STATES
    r: tuple = (1.0,) * N_INPUTS
    delta: float = 0.01
    stop: float = 20.0
    algorithm: str = "jacobi"
    rotor_limits: bool = False
    tau_motor: float = 0.0
    force: Callable[[float], np.ndarray] = _no_force
    x0: tuple = (0.0,) * N_STATES
    literal: bool = False

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ParameterError(f"model must be one of {', '.join(MODELS)}, got {self.model!r}")
        if self.algorithm not in ALGORITHMS:
            raise ParameterError(
                f"algorithm must be one of {', '.join(ALGORITHMS)}, got {self.algorithm!r}")
        if self.preset not in PRESETS:
            raise ParameterError(f"preset must be one of {', '.join(PRESETS)}, "
                                 f"got {self.preset!r}")
        if not isinstance(self.reference, Reference):
            reference(self.reference)        # raises ScenarioError listing the names
        check_timing(self.delta, self.stop)
        if len(self.q) != N_STATES or len(self.r) != N_INPUTS:
            raise ParameterError(f"q must have {N_STATES} and r {N_INPUTS} entries")
        self.controller_params  # validates the mismatch

    @property
    def plant_params(self) -> VehicleParams:
        return preset(self.preset)

    @property
    def controller_params(self) -> VehicleParams:
        return self.plant_params.replace(**self.controller_changes)

    @property
    def ref(self) -> Reference:
        return self.reference if isinstance(self.reference, Reference) \
            else reference(self.reference)

    @property
    def timing(self) -> str:
        return ALGORITHMS[self.algorithm]

    def with_overrides(self, **changes) -> "Scenario":
        """A copy with fields changed (None values are ignored)."""
        known = {f.name for f in fields(self)}
        for k in changes:
            if k not in known:
                raise ParameterError(f"unknown scenario field {k!r}")
        return replace(self, **{k: v for k, v in changes.items() if v is not None})

    def make_controller(self) -> RecedingHorizonController:
        return RecedingHorizonController(
            self.controller_params, self.model, np.diag(self.q), np.diag(self.r),
            rotor_limits=self.rotor_limits, literal=self.literal)

    def make_plant(self, max_step: float = DEFAULT_MAX_STEP) -> Plant:
        p = self.plant_params
        act = Actuator(p, rotor_limits=self.rotor_limits, tau_motor=self.tau_motor)
        return Plant(p, act, np.array(self.x0, dtype=float), max_step=max_step)

    def simulate(self, controller=None, *, record_every: int = 1, **kwargs) -> np.ndarray:
        """Run this scenario in process (no FMU); ``controller`` replaces the RHC."""
        controller = self.make_controller() if controller is None else controller
        return simulate(controller, self.ref, plant=self.make_plant(), delta=self.delta,
                        stop=self.stop, timing=self.timing, force=self.force,
                        record_every=record_every, **kwargs)


#: Master algorithm -> the in-process timing it reproduces.
ALGORITHMS = {"jacobi": "delayed", "gauss-seidel": "instant"}
assert set(ALGORITHMS.values()) == set(TIMINGS)

_SCENARIOS = (
    Scenario("vcca2015-fig3", "the paper's Fig. 3: vcca2015, Q = I, R = I, BL1, step references "
             "(the project's reconstruction)"),
    Scenario("hover", "take off to 1 m and hold", reference="hover", stop=10.0),
    Scenario("circle", "circle of radius 1 m at 1 m altitude", reference="circle", stop=20.0),
    Scenario("helix", "climbing circle", reference="helix", stop=20.0),
    Scenario("figure8", "figure-eight at 1 m altitude", reference="figure8", stop=20.0),
    Scenario("yaw180", "yaw through 180 degrees while moving", reference="yaw180", stop=15.0),
    Scenario("gust", "hover at 1 m through a wind gust pulse on Fx_ext/Fy_ext",
             reference="hover", stop=15.0, force=gust_pulse),
    Scenario("mass-mismatch", "the step scenario with the controller believing m 20 % high",
             controller_changes={"m": 0.06}),
    Scenario("rotor-limits", "the step scenario with rotor limits (w_max = 2 x hover) on in "
             "plant and controller", rotor_limits=True),
)
SCENARIOS: dict[str, Scenario] = {s.name: s for s in _SCENARIOS}


def scenario(name: str) -> Scenario:
    """The named scenario; ScenarioError listing the known names otherwise."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ScenarioError(
            f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}") from None
