"""Named closed-loop scenarios: vehicle, weights, model, algorithm, references, disturbances.

A :class:`Scenario` fixes everything a run needs, the same way for the
in-process simulator (:meth:`Scenario.simulate`) and the FMU master
(``quad_fmu.fmi.master``), so the two can be compared run for run. Any field can
be overridden with :meth:`Scenario.with_overrides` (the CLI's options).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Callable

import numpy as np

from .controller import RecedingHorizonController
from .disturbances import (ConstantWind, GustPulse, ScaledForce, SensorModel, SumForce,
                           Turbulence, no_force)
from .errors import ParameterError, ScenarioError
from .linear_models import MODELS
from .names import N_INPUTS, N_OUTPUTS, N_STATES
from .params import PRESETS, VCCA2015, VehicleParams, preset, vehicle
from .plant import DEFAULT_MAX_STEP, Actuator, Plant
from .references import Reference, reference
from .closed_loop import check_algorithm, check_timing
from .simulate import simulate
from .step_shaper import STEP_RATE_NAMES
from .weights import design, tuned_weights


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
        Vehicle of the plant, a key of :data:`quad_fmu.params.PRESETS`
        (:func:`on_vehicle` flies a scenario with another one).
    plant_changes : dict
        Vehicle parameters of the plant changed from its preset, e.g.
        ``{"m": 0.06}`` (the controller believes them too unless
        ``controller_changes`` says otherwise).
    controller_changes : dict
        Vehicle parameters the controller believes differently (model mismatch),
        e.g. ``{"m": 0.06}``.
    model : {"BL1", "BL2", "SDC"}
    q, r : tuple
        Diagonals of Q (12) and R (4).
    delta, stop : float
        Period and duration [s].
    algorithm : {"jacobi", "gauss-seidel"}
        Master algorithm (:mod:`quad_fmu.closed_loop`), in process and through the FMUs.
    rotor_limits : bool
        Rotor limits in plant and controller.
    tau_motor : float
        Motor lag of the plant [s] (with rotor limits).
    force : callable
        t -> external force (Fx, Fy, Fz) [N] on the plant.
    x0 : tuple
        Initial state of the plant.
    literal : bool
        BL1 without its affine term, as the paper prints it.
    sensor : SensorModel or None
        Sensor noise / dropout between plant and controller (perfect if None).
    w_max : float or None
        Rotor-speed limit of plant and controller [rad/s] (the preset's if None).
    rotor_fraction : tuple of 4 floats
        Fraction of w_max each of the plant's rotors reaches (a weak rotor);
        the controller is not told.
    weights : {"paper", "tuned"}
        "paper": Q and R are ``q`` and ``r``; "tuned": both come from
        :func:`quad_fmu.weights.tuned_weights` for the controller's vehicle and
        rotor limits (:attr:`design`).
    feedforward, observer_gain, integral_gain, thrust_floor, limiter, governor
        The controller's additions beyond the paper (all off by default;
        :class:`~quad_fmu.controller.RecedingHorizonController`). The
        variants of :data:`VARIANTS` switch them on together
        (:func:`with_variant`).
    step_rates : tuple of 4 floats
        The step shaper's rates (x, y, z, psi) [1/s] (0: off; the controller's
        ``step_rate_x`` .. ``step_rate_psi``).
    reference_derivatives : bool
        With feedforward: the controller takes the reference's velocity and
        acceleration in closed form (:meth:`Reference.rates`), as a host that
        has them passes them to the controller FMU's inputs ``x_ref_dot`` ..
        ``psi_ref_ddot``; False (default): it differences the sampled reference.
    """

    name: str
    description: str
    reference: str | Reference = "steps"
    preset: str = "vcca2015"
    plant_changes: dict = field(default_factory=dict)
    controller_changes: dict = field(default_factory=dict)
    model: str = "BL1"
    q: tuple = (1.0,) * N_STATES
    r: tuple = (1.0,) * N_INPUTS
    delta: float = 0.01
    stop: float = 20.0
    algorithm: str = "jacobi"
    rotor_limits: bool = False
    tau_motor: float = 0.0
    force: Callable[[float], np.ndarray] = no_force
    x0: tuple = (0.0,) * N_STATES
    literal: bool = False
    sensor: SensorModel | None = None
    w_max: float | None = None
    rotor_fraction: tuple = (1.0,) * N_INPUTS
    weights: str = "paper"
    feedforward: bool = False
    observer_gain: float = 0.0
    integral_gain: float = 0.0
    thrust_floor: float = 0.0
    limiter: bool = False
    governor: bool = False
    step_rates: tuple = (0.0,) * N_OUTPUTS
    reference_derivatives: bool = False

    def __post_init__(self) -> None:
        if self.weights not in ("paper", "tuned"):
            raise ParameterError(f"weights must be 'paper' or 'tuned', got {self.weights!r}")
        if self.model not in MODELS:
            raise ParameterError(f"model must be one of {', '.join(MODELS)}, got {self.model!r}")
        check_algorithm(self.algorithm)
        if self.preset not in PRESETS:
            raise ParameterError(f"preset must be one of {', '.join(PRESETS)}, "
                                 f"got {self.preset!r}")
        if not isinstance(self.reference, Reference):
            reference(self.reference)        # raises ScenarioError listing the names
        if self.reference_derivatives and self.ref.derivatives is None:
            raise ScenarioError(f"reference_derivatives: the reference {self.ref.name!r} "
                                f"has no derivatives in closed form")
        check_timing(self.delta, self.stop)
        if len(self.q) != N_STATES or len(self.r) != N_INPUTS:
            raise ParameterError(f"q must have {N_STATES} and r {N_INPUTS} entries")
        if len(self.x0) != N_STATES or not np.all(np.isfinite(self.x0)):
            raise ParameterError(f"x0 must be {N_STATES} finite values")
        frac = np.asarray(self.rotor_fraction, dtype=float)
        if frac.shape != (N_INPUTS,) or not np.all((frac > 0) & (frac <= 1)):
            raise ParameterError(f"rotor_fraction must be {N_INPUTS} values in (0, 1], "
                                 f"got {self.rotor_fraction!r}")
        self.controller_params  # validates the mismatch

    @property
    def plant_params(self) -> VehicleParams:
        p = preset(self.preset)
        if self.plant_changes:
            p = p.replace(**self.plant_changes)
        return p if self.w_max is None else p.replace(w_max=self.w_max)

    @property
    def controller_params(self) -> VehicleParams:
        """The controller's belief: the plant's parameters with ``controller_changes``;
        the rotor-speed limit stays the plant's (the same rotors) unless changed."""
        p = self.plant_params
        return p.replace(**{"w_max": p.max_rotor_speed, **self.controller_changes})

    @property
    def ref(self) -> Reference:
        return self.reference if isinstance(self.reference, Reference) \
            else reference(self.reference)

    def with_overrides(self, **changes) -> "Scenario":
        """A copy with fields changed (None values are ignored)."""
        known = {f.name for f in fields(self)}
        for k in changes:
            if k not in known:
                raise ParameterError(f"unknown scenario field {k!r}")
        return replace(self, **{k: v for k, v in changes.items() if v is not None})

    @property
    def weight_diagonals(self) -> tuple[np.ndarray, np.ndarray]:
        """(q, r): the diagonals of Q and R the controller uses."""
        if self.weights == "tuned":
            w = tuned_weights(self.controller_params, rotor_limits=self.rotor_limits)
            return w.q, w.r
        return np.asarray(self.q, dtype=float), np.asarray(self.r, dtype=float)

    def make_controller(self) -> RecedingHorizonController:
        q, r = self.weight_diagonals
        return RecedingHorizonController(
            self.controller_params, self.model, np.diag(q), np.diag(r),
            rotor_limits=self.rotor_limits, literal=self.literal, delta=self.delta,
            feedforward=self.feedforward, observer_gain=self.observer_gain,
            integral_gain=self.integral_gain,
            computation_delay=self.algorithm == "jacobi", thrust_floor=self.thrust_floor,
            tau_motor=self.controller_tau_motor,
            limiter=self.limiter, governor=self.governor, **self.step_rate_values)

    def make_baseline(self, kind: str):
        """A controller of :data:`BASELINES` for this scenario, with its vehicle belief,
        period and rotor limits: ``"HoverLQR"`` with the scenario's weights
        (:attr:`weight_diagonals`) and feedforward switch, ``"SE3"`` and
        ``"CascadedPID"`` with feedforward and their gains from the vehicle (their hover
        poles at the tuned design, :mod:`quad_fmu.baselines`)."""
        from .baselines import CascadedPID, HoverLQR, SE3Control
        p = self.controller_params
        if kind == "HoverLQR":
            q, r = self.weight_diagonals
            return HoverLQR(p, np.diag(q), np.diag(r), rotor_limits=self.rotor_limits,
                            feedforward=self.feedforward, delta=self.delta)
        if kind == "SE3":
            return SE3Control(p, self.delta, rotor_limits=self.rotor_limits, **self.design)
        if kind == "CascadedPID":
            return CascadedPID(p, self.delta, rotor_limits=self.rotor_limits, **self.design)
        raise ScenarioError(f"unknown baseline {kind!r}; known: {', '.join(BASELINES)}")

    @property
    def design(self) -> dict:
        """The tuned design the controller's vehicle flies (:func:`quad_fmu.weights.design`):
        the default targets, held within the rotors' torque authority with rotor limits.
        The tuned weights and the baselines' gains place their hover poles there."""
        return design(self.controller_params, rotor_limits=self.rotor_limits)

    @property
    def controller_tau_motor(self) -> float:
        """The motor time constant the controller believes [s]: its vehicle preset's
        (:data:`quad_fmu.params.VEHICLES`), whatever the plant's motors do (the
        ``motor-lag`` fault slows them down unannounced)."""
        return vehicle(self.preset).tau_motor

    @property
    def step_rate_values(self) -> dict:
        """The step shaper's rates by parameter name (``step_rate_x`` ..)."""
        return dict(zip(STEP_RATE_NAMES, (float(a) for a in self.step_rates)))

    def make_plant(self, max_step: float = DEFAULT_MAX_STEP) -> Plant:
        p = self.plant_params
        act = Actuator(p, rotor_limits=self.rotor_limits, tau_motor=self.tau_motor,
                       w_max=p.max_rotor_speed * np.asarray(self.rotor_fraction, dtype=float))
        return Plant(p, act, np.array(self.x0, dtype=float), max_step=max_step)

    def simulate(self, controller=None, *, record_every: int = 1, **kwargs) -> np.ndarray:
        """Run this scenario in process (no FMU); ``controller`` replaces the RHC."""
        controller = self.make_controller() if controller is None else controller
        measure = None if self.sensor is None else self.sensor.make()
        # Every controller of the project takes the reference's derivatives.
        rates = self.ref.rates if self.reference_derivatives else None
        return simulate(controller, self.ref, plant=self.make_plant(), delta=self.delta,
                        stop=self.stop, algorithm=self.algorithm, force=self.force,
                        measure=measure, record_every=record_every,
                        reference_derivatives=rates, **kwargs)


#: The controllers :meth:`Scenario.make_baseline` builds.
BASELINES = ("HoverLQR", "SE3", "CascadedPID")

_SCENARIOS = (
    Scenario("vcca2015-fig3", "the paper's Fig. 3: vcca2015, Q = I, R = I, BL1, step references "
             "(the project's reconstruction)"),
    Scenario("hover", "take off to 1 m and hold", reference="hover", stop=10.0),
    Scenario("circle", "circle of radius 1 m at 1 m altitude", reference="circle", stop=20.0),
    Scenario("helix", "climbing circle", reference="helix", stop=20.0),
    Scenario("figure8", "figure-eight at 1 m altitude", reference="figure8", stop=20.0),
    Scenario("yaw180", "yaw through 180 degrees while moving", reference="yaw180", stop=15.0),
    Scenario("gust", "hover at 1 m through a wind gust pulse on Fx_ext/Fy_ext",
             reference="hover", stop=15.0, force=GustPulse()),
    Scenario("fast-circle", "circle of radius 2 m in 8 s at 1.5 m altitude",
             reference="fast-circle", stop=16.0),
    Scenario("big-steps", "steps of 3 m in x and y, 2 m in z and 1.5 rad in psi at once, "
             "at 1 s", reference="big-steps", stop=10.0),
    Scenario("mass-mismatch", "the step scenario with the controller believing m 20 % high",
             controller_changes={"m": 0.06}),
    Scenario("rotor-limits", "the step scenario with rotor limits (w_max = 2 x hover) on in "
             "plant and controller", rotor_limits=True),
    Scenario("rotor-limits-tuned", "the rotor-limits scenario with torque weights raised to "
             "R = diag(1, 1000, 1000, 1000) (the paper's open problem: weights that respect "
             "the rotors)", rotor_limits=True, r=(1.0, 1000.0, 1000.0, 1000.0)),
)
SCENARIOS: dict[str, Scenario] = {s.name: s for s in _SCENARIOS}


#: The controller's additions at the settings of the bench (docs section 12).
#: The step rates: without rotor limits, an x or y step is flown in about 4 / 6 = 0.7 s;
#: the z and psi pairs of the tuned weights are fast enough on their own, and their steps
#: pass unshaped (docs section 12, with the sweep).
ADDITIONS = {"feedforward": True, "observer_gain": 0.15, "thrust_floor": 0.2,
             "limiter": True, "governor": True, "step_rates": (6.0, 6.0, 0.0, 0.0)}

#: Named controller variants: scenario changes that switch the additions on.
#: ``"additions"`` keeps the scenario's weights (e.g. the paper's Q = I, R = I);
#: ``"tuned"`` adds the tuned weights (:func:`quad_fmu.weights.tuned_weights`);
#: ``"tuned-integral"`` is ``"tuned"`` with integral action instead of the observer;
#: ``"tuned-no-governor"`` is ``"tuned"`` without the governor, which acts only under
#: rotor limits (there the priority limiter alone then meets the rotor envelope).
VARIANTS: dict[str, dict] = {
    "additions": dict(ADDITIONS),
    "tuned": {**ADDITIONS, "weights": "tuned"},
    "tuned-integral": {**ADDITIONS, "weights": "tuned", "observer_gain": 0.0,
                       "integral_gain": 1.0},
    "tuned-no-governor": {**ADDITIONS, "weights": "tuned", "governor": False},
}
#: One line on each variant (``quad-fmu list``).
VARIANT_DESCRIPTIONS: dict[str, str] = {
    "additions": "every addition (feedforward, observer, thrust floor, priority limiter, "
                 "reference governor, step shaping) with the scenario's weights",
    "tuned": "every addition with the tuned weights (the bench's RHC tuned)",
    "tuned-integral": "tuned, with integral action instead of the disturbance observer",
    "tuned-no-governor": "tuned without the reference governor (the same as tuned "
                         "without rotor limits)",
}


def with_variant(sc: Scenario, name: str) -> Scenario:
    """The scenario with the named controller variant of :data:`VARIANTS`."""
    try:
        changes = VARIANTS[name]
    except KeyError:
        raise ScenarioError(f"unknown variant {name!r}; known: {', '.join(VARIANTS)}") from None
    return replace(sc, **changes)


def scenario(name: str) -> Scenario:
    """The named scenario; ScenarioError listing the known names otherwise."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ScenarioError(
            f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}") from None


def _deg(a: float) -> float:
    return math.radians(a)


_X0_FAR = (3.0, 0.0, 4.0, 0.0) + (0.0,) * 8              # 5 m from the origin
_X0_ROLL = (0.0,) * 6 + (_deg(60.0),) + (0.0,) * 5
_X0_SPIN = (0.0,) * 11 + (5.0,)


def per_mass(sc: Scenario, force: Callable[[float], np.ndarray]) -> Callable:
    """A force given for the paper's vehicle, scaled to the mass of the scenario's plant:
    the same acceleration on every vehicle."""
    scale = sc.plant_params.m / VCCA2015.m
    return force if scale == 1.0 else ScaledForce(force, scale)


def _believed(sc: Scenario, **factors: float) -> dict:
    """controller_changes: the controller believes these plant parameters times a factor."""
    p = sc.plant_params
    return {"controller_changes": {**sc.controller_changes,
                                   **{k: f * getattr(p, k) for k, f in factors.items()}}}


def _scaled_vehicle(scale: float):
    def changes(sc: Scenario) -> dict:
        p = sc.plant_params
        return {"controller_changes": {k: scale * getattr(p, k) for k in ("m", "Ix", "Iy", "Iz")}}
    return changes


@dataclass(frozen=True)
class Fault:
    """A named fault: what it is, and the scenario changes that switch it on."""

    description: str
    changes: Callable[[Scenario], dict]


#: Faults a scenario can switch on (:func:`with_fault`), through the plant's
#: parameters and inputs or the master; none edits the controller.
FAULTS: dict[str, Fault] = {
    "sensor-noise": Fault(
        "seeded Gaussian noise on every measured state (1 cm, 2 cm/s, 0.3 deg, 0.6 deg/s)",
        lambda sc: {"sensor": SensorModel((0.01, 0.02) * 3 + (0.005, 0.01) * 3, seed=1)}),
    "sensor-dropout": Fault("measurement frozen from 3 s to 3.5 s",
                            lambda sc: {"sensor": SensorModel(dropout=(3.0, 3.5))}),
    "wind-constant": Fault("constant wind force (1, -0.6, 0) N per kg of the vehicle "
                           "((0.05, -0.03, 0) N on vcca2015) from 2 s",
                           lambda sc: {"force": per_mass(sc, ConstantWind((0.05, -0.03, 0.0),
                                                                          start=2.0))}),
    "wind-gust": Fault("gust pulse (2, 1, 0) N per kg ((0.1, 0.05, 0) N on vcca2015) from 5 s "
                       "to 7 s", lambda sc: {"force": per_mass(sc, GustPulse())}),
    "wind-turbulence": Fault(
        "seeded turbulent force, sigma (0.6, 0.6, 0.2) N per kg ((0.03, 0.03, 0.01) N on "
        "vcca2015), tau 0.5 s",
        lambda sc: {"force": per_mass(sc, Turbulence(seed=2, delta=sc.delta))}),
    "mass+20": Fault("the vehicle is 20 % heavier than the controller believes (m only)",
                     lambda sc: _believed(sc, m=1.0 / 1.2)),
    "mass-20": Fault("the vehicle is 20 % lighter than the controller believes (m only)",
                     lambda sc: _believed(sc, m=1.0 / 0.8)),
    "mismatch+30": Fault("the controller believes m, Ix, Iy, Iz 30 % high", _scaled_vehicle(1.3)),
    "mismatch-30": Fault("the controller believes m, Ix, Iy, Iz 30 % low", _scaled_vehicle(0.7)),
    "motor-lag": Fault("rotor limits on, motor time constant 0.05 s, or the vehicle's own "
                       "if longer",
                       lambda sc: {"rotor_limits": True,
                                   "tau_motor": max(0.05, sc.tau_motor)}),
    "weak-rotor": Fault("rotor limits on, rotor 1 limited to half its speed",
                        lambda sc: {"rotor_limits": True,
                                    "rotor_fraction": (0.5, 1.0, 1.0, 1.0)}),
    "low-rotor-limit": Fault("rotor limits on, w_max only 0.1 % above hover: the rotors "
                             "saturate at almost every step",
                             lambda sc: {"rotor_limits": True,
                                         "w_max": 1.001 * sc.plant_params.hover_speed}),
    "far-start": Fault("start 5 m from the reference", lambda sc: {"x0": _X0_FAR}),
    "roll60": Fault("start rolled 60 degrees", lambda sc: {"x0": _X0_ROLL}),
    "yaw-spin": Fault("start spinning at 5 rad/s in yaw", lambda sc: {"x0": _X0_SPIN}),
}


def with_fault(sc: Scenario, name: str) -> Scenario:
    """The scenario with a named fault of :data:`FAULTS` switched on."""
    try:
        fault = FAULTS[name]
    except KeyError:
        raise ScenarioError(f"unknown fault {name!r}; known: {', '.join(FAULTS)}") from None
    return replace(sc, name=f"{sc.name}+{name}",
                   description=f"{sc.description}; fault: {fault.description}",
                   **fault.changes(sc))


#: Faults flown together by :data:`COMBINED_FAULTS` (``quad-fmu simulate --fault`` takes
#: them one by one).
COMBINED_FAULTS = ("sensor-noise", "wind-constant", "wind-turbulence", "mass+20", "motor-lag")


def with_faults(sc: Scenario, names) -> Scenario:
    """The scenario with several faults of :data:`FAULTS`, in order. Two forces add up
    (a constant wind and turbulence); any other field the later fault sets wins."""
    for name in names:
        force = sc.force
        sc = with_fault(sc, name)
        if force is not no_force and sc.force is not force:
            sc = replace(sc, force=SumForce((force, sc.force)))
    return sc


def on_vehicle(sc: Scenario, name: str) -> Scenario:
    """The scenario flown by the vehicle preset ``name`` (:data:`quad_fmu.params.VEHICLES`).

    A real vehicle flies with rotor limits at its own w_max and its motor lag (the
    longer of the scenario's and its own); the paper's vehicle keeps the scenario's
    settings (the unconstrained case of the paper). What the scenario gives in the
    units of its own vehicle moves with the vehicle: the external force keeps its
    acceleration (scaled by the mass ratio), and the plant's and the controller's
    changed parameters keep their ratio to the preset (a controller believing m
    20 % high still does).
    """
    v = vehicle(name)
    old, new = preset(sc.preset), v.params
    ratio = {k: getattr(new, k) / getattr(old, k) for k in ("b", "l", "d", "m", "g",
                                                           "Ix", "Iy", "Iz")}

    def moved(changes: dict) -> dict:
        return {k: (val * ratio[k] if k in ratio else val) for k, val in changes.items()
                if k != "w_max"}

    changes = dict(preset=name, plant_changes=moved(sc.plant_changes),
                   controller_changes=moved(sc.controller_changes), w_max=None)
    if sc.force is not no_force:
        scale = new.m / old.m
        changes["force"] = sc.force if scale == 1.0 else ScaledForce(sc.force, scale)
    if v.real:
        changes.update(rotor_limits=True, tau_motor=max(sc.tau_motor, v.tau_motor))
    return replace(sc, name=f"{sc.name}@{name}",
                   description=f"{sc.description}; vehicle {name}", **changes)
