"""Every variable of the two FMUs, declared once, and the mapping to the library's objects.

This table is the one source of truth for the FMU variables (name, causality,
type, unit, start, bounds, description). The slaves register their variables
from it, the model description and the FMU documentation are generated from it
(``quad_fmu.fmi.model_description``, ``quad_fmu.fmi.documentation``), the master
connects and parameterizes the FMUs with it (``quad_fmu.fmi.master``), and the
README's variable tables are :func:`markdown_table` of it (a test checks).

The functions below map parameter values by variable name to the library's
objects and back: the slaves build their object with :func:`build_plant` and
:func:`build_controller`, the master sets the values of
:func:`plant_parameters` and :func:`controller_parameters`.

Runs on the host (imported as ``quad_fmu.fmi.slaves.variables``) and inside each
FMU (bundled, with its ``quad_fmu`` imports renamed); it imports nothing of FMI.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from quad_fmu.controller import RecedingHorizonController, Status
from quad_fmu.dynamics import hover_input
from quad_fmu.errors import ParameterError
from quad_fmu.governor import GOVERNOR_POINTS_MAX
from quad_fmu.step_shaper import STEP_RATE_MAX, STEP_RATE_NAMES
from quad_fmu.names import (FORCE_NAMES, FORCE_UNIT, INPUT_DESCRIPTIONS, INPUT_NAMES,
                            INPUT_UNITS, OUTPUT_NAMES, OUTPUT_UNITS, REFERENCE_ACCEL_NAMES,
                            REFERENCE_ACCEL_UNITS, REFERENCE_NAMES, REFERENCE_RATE_NAMES,
                            REFERENCE_RATE_UNITS, ROTOR_NAMES, ROTOR_UNIT, STATE_DESCRIPTIONS,
                            STATE_NAMES, STATE_UNITS)
from quad_fmu.params import PARAMETER_DESCRIPTIONS, PARAMETER_UNITS, VCCA2015, VehicleParams
from quad_fmu.plant import DEFAULT_MAX_STEP, Actuator, Plant
from quad_fmu.records import (CONTROLLER_INPUTS, CONTROLLER_OPTIONAL_INPUTS,
                              CONTROLLER_OUTPUTS, PLANT_OUTPUTS)
from quad_fmu.weights import (TUNED_TARGET_DESCRIPTIONS, TUNED_TARGET_UNITS, TUNED_TARGETS,
                              tuned_weights)


@dataclass(frozen=True)
class Var:
    """One FMU variable.

    Attributes
    ----------
    name : str
        FMU variable name (also the key of the slave's value dict).
    causality : {"input", "output", "parameter"}
    type : {"Real", "Integer", "Boolean"}
    unit : str or None
        FMI unit (``"m/s"``, ``"N.m"``, ``"1"``); required for Real.
    description : str
    start : float, int, bool or None
        Default of an input or parameter; None for outputs.
    min, max : float or None
        Bounds (inclusive), checked when initialization ends.
    variability : str or None
        FMI variability; None: ``fixed`` for parameters, ``continuous`` for
        Real inputs and outputs, ``discrete`` for Integer and Boolean ones.
    """

    name: str
    causality: str
    type: str = "Real"
    unit: str | None = None
    description: str = ""
    start: float | int | bool | None = None
    min: float | None = None
    max: float | None = None
    variability: str | None = None

    @property
    def fmi_variability(self) -> str:
        if self.variability is not None:
            return self.variability
        if self.causality == "parameter":
            return "fixed"
        return "continuous" if self.type == "Real" else "discrete"


def names(variables: tuple[Var, ...], causality: str) -> tuple[str, ...]:
    """The names of the variables of one causality, in declaration order."""
    return tuple(v.name for v in variables if v.causality == causality)


#: The vehicle constants b, l, d, m, g, Ix, Iy, Iz (w_max is declared apart).
VEHICLE = tuple(f.name for f in fields(VehicleParams) if f.name != "w_max")
_POSITIVE = {"b", "l", "d", "m", "Ix", "Iy", "Iz"}
_DEFAULTS = VCCA2015.as_dict()
ROTOR_FRACTION_NAMES = tuple(f"rotor_fraction{i}" for i in range(1, len(ROTOR_NAMES) + 1))
START_NAMES = tuple(f"{n}_start" for n in STATE_NAMES)
Q_NAMES = tuple(f"q{i}" for i in range(1, len(STATE_NAMES) + 1))
R_NAMES = tuple(f"r{i}" for i in range(1, len(INPUT_NAMES) + 1))
#: The controller FMU's Integer parameter ``model``: code -> linear model.
MODEL_CODES: dict[int, str] = {1: "BL1", 2: "BL2", 3: "SDC"}
_MODEL_BY_NAME = {name: code for code, name in MODEL_CODES.items()}
_MODEL_TEXT = ", ".join(f"{code} = {name}" for code, name in MODEL_CODES.items())
_STATUS_TEXT = ", ".join(f"{s.value} {s.name}" for s in Status)


def _vehicle(prefix: str = "") -> tuple[Var, ...]:
    return tuple(Var(name, "parameter", unit=PARAMETER_UNITS[name], start=_DEFAULTS[name],
                     min=0.0 if name in _POSITIVE else None,
                     description=prefix + PARAMETER_DESCRIPTIONS[name])
                 for name in VEHICLE)


PLANT_VARIABLES: tuple[Var, ...] = (
    *(Var(name, "input", unit=unit, description=f"commanded {text} (held over the step)",
          start=float(u))
      for name, unit, text, u in zip(INPUT_NAMES, INPUT_UNITS, INPUT_DESCRIPTIONS,
                                     hover_input(VCCA2015))),
    *(Var(name, "input", unit=FORCE_UNIT, start=0.0,
          description=f"external force along the inertial {name[1]} axis (wind, gust)")
      for name in FORCE_NAMES),
    *(Var(name, "output", unit=unit, description=text)
      for name, unit, text in zip(STATE_NAMES, STATE_UNITS, STATE_DESCRIPTIONS)),
    *(Var(name, "output", unit=ROTOR_UNIT, min=0.0,
          description=f"speed of rotor {i} as the actuator runs it")
      for i, name in enumerate(ROTOR_NAMES, start=1)),
    *_vehicle(),
    Var("w_max", "parameter", unit=PARAMETER_UNITS["w_max"], start=_DEFAULTS["w_max"],
        min=0.0, description=PARAMETER_DESCRIPTIONS["w_max"]
        + "; must exceed the hover rotor speed"),
    Var("rotor_limits", "parameter", type="Boolean", start=False,
        description="false: u applied as commanded (the paper's case); true: u mapped to "
                    "rotor speeds, clipped to [0, w_max], lagged by tau_motor, mapped back"),
    Var("tau_motor", "parameter", unit="s", start=0.0, min=0.0,
        description="motor time constant with rotor limits on (0: no lag)"),
    *(Var(name, "parameter", unit="1", start=1.0, min=0.0, max=1.0,
          description=f"fraction of w_max that rotor {i} reaches with rotor limits on "
                      f"(below 1: a weak rotor)")
      for i, name in enumerate(ROTOR_FRACTION_NAMES, start=1)),
    *(Var(start, "parameter", unit=unit, start=0.0, description=f"initial {text}")
      for start, unit, text in zip(START_NAMES, STATE_UNITS, STATE_DESCRIPTIONS)),
    Var("max_step", "parameter", unit="s", start=DEFAULT_MAX_STEP, min=0.0,
        description="largest inner Runge-Kutta 4 step; a communication step h is "
                    "integrated in ceil(h / max_step) equal steps"),
)

#: The controller's additions beyond the paper (docs section 12); every start is the
#: paper's behaviour (all off).
ADDITION_VARIABLES: tuple[Var, ...] = (
    Var("delta", "parameter", unit="s", start=0.01, min=0.0,
        description="sampling period that the feedforward's differences, the observer "
                    "and integral action assume: with one of them on, a doStep of another "
                    "size is refused"),
    Var("feedforward", "parameter", type="Boolean", start=False,
        description="reference feedforward: the steady state follows the reference's "
                    "velocity and acceleration (backward differences of the sampled "
                    "reference); false: the paper's constant-reference steady state"),
    Var("step_threshold", "parameter", unit="1", start=0.05, min=0.0,
        description="per-sample reference jump [m or rad] the feedforward takes as a step, "
                    "not a velocity (must be > 0)"),
    Var("observer_gain", "parameter", unit="1", start=0.0, min=0.0, max=1.0,
        description="disturbance-observer gain k: d_hat += k (x - x_hat)[rates] / delta; "
                    "a measurement equal to the last one is taken as held and x_hat "
                    "stands in for it (0: off, the paper)"),
    Var("integral_gain", "parameter", unit="1/s", start=0.0, min=0.0,
        description="integral action on the output error (0: off, the paper)"),
    Var("computation_delay", "parameter", type="Boolean", start=True,
        description="the observer's prediction applies the previous control over the step "
                    "(true: jacobi master) or the new one (false: gauss-seidel)"),
    Var("thrust_floor", "parameter", unit="1", start=0.0, min=0.0, max=1.0,
        description="the linearization thrust is at least this fraction of m g (0: the paper)"),
    Var("limiter", "parameter", type="Boolean", start=False,
        description="with rotor limits: priority limiter (thrust, roll/pitch, yaw) instead "
                    "of clipping each rotor"),
    Var("governor", "parameter", type="Boolean", start=False,
        description="with rotor limits: reference governor keeping the predicted rotor "
                    "speeds in [0, w_max]"),
    Var("governor_horizon", "parameter", unit="s", start=1.0, min=0.0,
        description="prediction horizon of the reference governor (must be > 0)"),
    Var("governor_points", "parameter", type="Integer", start=20, min=1,
        max=GOVERNOR_POINTS_MAX,
        description="sampled times of the governor's prediction over its horizon"),
    *(Var(name, "parameter", unit="1/s", start=0.0, min=0.0, max=STEP_RATE_MAX,
          description=f"without rotor limits: a step of the reference {ref} (a jump above "
                      f"step_threshold) is flown as the step response of four first-order "
                      f"lags of this rate, through the feedforward (0: off, the paper)")
      for name, ref in zip(STEP_RATE_NAMES, REFERENCE_NAMES)),
)
#: The reference's derivatives as inputs, for a host that has them (docs section 12).
REFERENCE_DERIVATIVE_VARIABLES: tuple[Var, ...] = (
    Var("reference_derivatives", "parameter", type="Boolean", start=False,
        description="with feedforward: true takes the reference's velocity and acceleration "
                    "from the inputs x_ref_dot .. psi_ref_ddot; false: backward differences "
                    "of the sampled reference, and those inputs are not used"),
    *(Var(name, "input", unit=unit, start=0.0,
          description=f"velocity of the reference {ref} (used with feedforward and "
                      f"reference_derivatives true)")
      for name, unit, ref in zip(REFERENCE_RATE_NAMES, REFERENCE_RATE_UNITS, REFERENCE_NAMES)),
    *(Var(name, "input", unit=unit, start=0.0,
          description=f"acceleration of the reference {ref} (used with feedforward and "
                      f"reference_derivatives true)")
      for name, unit, ref in zip(REFERENCE_ACCEL_NAMES, REFERENCE_ACCEL_UNITS,
                                 REFERENCE_NAMES)),
)
#: The tuned weights computed in the FMU (docs section 12): a switch and the design
#: parameters of :func:`quad_fmu.weights.tuned_weights`, its defaults, units and texts.
TUNING_NAMES = tuple(TUNED_TARGETS)
TUNED_WEIGHT_VARIABLES: tuple[Var, ...] = (
    Var("tuned_weights", "parameter", type="Boolean", start=False,
        description="false: Q and R are q1 .. q12, r1 .. r4 (the paper); true: Q and R "
                    "are computed at initialization from the controller's m, Ix, Iy, Iz, g "
                    "and the design parameters w_xy .. authority_angle (with rotor_limits "
                    "also b, l, d, w_max: the torque-authority bound; quad_fmu.weights."
                    "tuned_weights), and q1 .. r4 are not used"),
    *(Var(name, "parameter", unit=TUNED_TARGET_UNITS[name], start=float(TUNED_TARGETS[name]),
          min=0.0, description=TUNED_TARGET_DESCRIPTIONS[name])
      for name in TUNING_NAMES),
)
#: The controller's model of the motors: RecedingHorizonController's tau_motor (0, the
#: start, the rotors following the command at once).
MOTOR_LAG_VARIABLES: tuple[Var, ...] = (
    Var("tau_motor", "parameter", unit="s", start=0.0, min=0.0,
        description="the controller's model of the motors' time constant, used by the "
                    "observer's prediction with rotor_limits true and observer_gain > 0: "
                    "it applies the mean over the step of what rotors lagging by "
                    "tau_motor toward the commanded speeds produce, instead of the "
                    "command (0: no lag; set it to the plant's tau_motor)"),
)
ADDITION_NAMES = tuple(v.name for v in ADDITION_VARIABLES)
_ADDITION_DEFAULTS = {v.name: v.start for v in ADDITION_VARIABLES}

CONTROLLER_VARIABLES: tuple[Var, ...] = (
    *(Var(name, "input", unit=unit, start=0.0, description=f"measured {text}")
      for name, unit, text in zip(STATE_NAMES, STATE_UNITS, STATE_DESCRIPTIONS)),
    *(Var(name, "input", unit=unit, start=0.0, description=f"reference for the output {out}")
      for name, unit, out in zip(REFERENCE_NAMES, OUTPUT_UNITS, OUTPUT_NAMES)),
    *(Var(name, "output", unit=unit, variability="discrete",
          description=f"{text} to apply (held until the next step)")
      for name, unit, text in zip(INPUT_NAMES, INPUT_UNITS, INPUT_DESCRIPTIONS)),
    *(Var(name, "output", unit=ROTOR_UNIT, variability="discrete", min=0.0,
          description=f"speed of rotor {i} that produces the control (clipped to [0, w_max])")
      for i, name in enumerate(ROTOR_NAMES, start=1)),
    Var("status", "output", type="Integer",
        description=f"outcome of the last control step: {_STATUS_TEXT}"),
    Var("held_steps", "output", type="Integer",
        description="control steps so far whose control was held (singular F or failed "
                    "Riccati solve)"),
    Var("linear_model", "parameter", type="Integer", start=_MODEL_BY_NAME["BL1"],
        min=min(MODEL_CODES), max=max(MODEL_CODES),
        description=f"linear model of the controller: {_MODEL_TEXT}"),
    *(Var(q, "parameter", unit="1", start=1.0, min=0.0,
          description=f"diagonal entry of Q weighting the state {name} (must be > 0)")
      for q, name in zip(Q_NAMES, STATE_NAMES)),
    *(Var(r, "parameter", unit="1", start=1.0, min=0.0,
          description=f"diagonal entry of R weighting the input {name} (must be > 0)")
      for r, name in zip(R_NAMES, INPUT_NAMES)),
    Var("rotor_limits", "parameter", type="Boolean", start=False,
        description="false: u sent as computed (the paper's case); true: u clipped to what "
                    "rotors in [0, w_max] produce, and the next linearization is at it"),
    Var("w_max", "parameter", unit=PARAMETER_UNITS["w_max"], start=_DEFAULTS["w_max"],
        min=0.0, description=PARAMETER_DESCRIPTIONS["w_max"]
        + " (also sets status SATURATED); must exceed the hover rotor speed"),
    Var("literal", "parameter", type="Boolean", start=False,
        description="BL1 only: drop the affine term e, as the paper prints BL1"),
    *ADDITION_VARIABLES,
    *_vehicle("controller's model: "),
    # Declared after the others, in the order they came, so that every variable keeps
    # its value reference.
    *REFERENCE_DERIVATIVE_VARIABLES,
    *TUNED_WEIGHT_VARIABLES,
    *MOTOR_LAG_VARIABLES,
)

#: The log categories of every FMU (FMI 2.0 ``LogCategories``), pythonfmu's own: a
#: message's category is ``logStatus`` and its status (Warning, Discard, Error, Fatal),
#: ``logAll`` for the debug messages of status OK. The native FMUs filter by them
#: (``fmi2SetDebugLogging``); messages of status Error and Fatal always reach the logger.
LOG_CATEGORIES: dict[str, str] = {
    "logStatusWarning": "Log messages with fmi2Warning status.",
    "logStatusDiscard": "Log messages with fmi2Discard status.",
    "logStatusError": "Log messages with fmi2Error status.",
    "logStatusFatal": "Log messages with fmi2Fatal status.",
    "logAll": "Log all messages.",
}

#: Variable tables by FMU role.
VARIABLES: dict[str, tuple[Var, ...]] = {"plant": PLANT_VARIABLES,
                                         "controller": CONTROLLER_VARIABLES}
#: The model identifier of each FMU, by role: the name of its pythonfmu slave class, of
#: its binaries, of its archive (``<identifier>.fmu``) and of its component in the SSP.
MODEL_IDENTIFIERS: dict[str, str] = {"plant": "QuadrotorPlant", "controller": "RHCController"}

# The master connects the FMUs by these names (quad_fmu.records): the tables must agree.
for _role, _variables, _inputs, _outputs in (
        ("plant", PLANT_VARIABLES, INPUT_NAMES + FORCE_NAMES, PLANT_OUTPUTS),
        ("controller", CONTROLLER_VARIABLES, CONTROLLER_INPUTS + CONTROLLER_OPTIONAL_INPUTS,
         CONTROLLER_OUTPUTS)):
    for _causality, _expected in (("input", _inputs), ("output", _outputs)):
        if names(_variables, _causality) != tuple(_expected):
            raise ImportError(f"the {_role} FMU's {_causality}s must be {_expected}, "
                              f"found {names(_variables, _causality)}")


# --- parameter values <-> library objects ------------------------------------------------

def _vehicle_values(params: VehicleParams) -> dict:
    return {name: value for name, value in params.as_dict().items()}


def plant_parameters(params: VehicleParams = VCCA2015, *, rotor_limits: bool = False,
                     tau_motor: float = 0.0, rotor_fraction=(1.0,) * len(ROTOR_NAMES),
                     x0=(0.0,) * len(STATE_NAMES),
                     max_step: float = DEFAULT_MAX_STEP) -> dict:
    """The plant FMU's parameter values, by variable name, for these library settings."""
    values = _vehicle_values(params)
    values.update(rotor_limits=bool(rotor_limits), tau_motor=float(tau_motor),
                  max_step=float(max_step))
    values.update({n: float(v) for n, v in zip(ROTOR_FRACTION_NAMES, rotor_fraction)})
    values.update({n: float(v) for n, v in zip(START_NAMES, x0)})
    return values


def build_plant(values: dict) -> Plant:
    """The :class:`~quad_fmu.plant.Plant` for the plant FMU's parameter values."""
    params = VehicleParams(**{n: values[n] for n in VEHICLE}, w_max=values["w_max"])
    fractions = [values[n] for n in ROTOR_FRACTION_NAMES]
    for name, fraction in zip(ROTOR_FRACTION_NAMES, fractions):
        if not 0.0 < fraction <= 1.0:
            raise ParameterError(f"{name} must be in (0, 1], got {fraction!r}")
    actuator = Actuator(params, rotor_limits=values["rotor_limits"],
                        tau_motor=values["tau_motor"],
                        w_max=[params.max_rotor_speed * f for f in fractions])
    return Plant(params, actuator, [values[n] for n in START_NAMES],
                 max_step=values["max_step"])


def plant_outputs(plant: Plant) -> dict:
    """The plant FMU's output values, by name."""
    return dict(zip(PLANT_OUTPUTS, plant.x.tolist() + plant.rotor_speeds.tolist()))


def controller_parameters(params: VehicleParams = VCCA2015, *, model: str = "BL1",
                          q=(1.0,) * len(STATE_NAMES), r=(1.0,) * len(INPUT_NAMES),
                          rotor_limits: bool = False, literal: bool = False,
                          tuned_weights: bool = False, tuning: dict | None = None,
                          tau_motor: float = 0.0, **additions) -> dict:
    """The controller FMU's parameter values, by variable name, for these settings.

    ``tuned_weights``: the FMU computes Q and R itself (:func:`tuned_diagonals`) and
    ``q``, ``r`` are not used; ``tuning``: values of the design parameters
    :data:`TUNING_NAMES` by name, :data:`quad_fmu.weights.TUNED_TARGETS` where not given.
    ``tau_motor``: the controller's model of the motors' time constant [s] (the
    library's ``tau_motor``; 0: none).
    ``additions``: values of :data:`ADDITION_VARIABLES` by name (``feedforward=True``,
    ``observer_gain=0.1``, ...), the paper's behaviour where not given.
    """
    unknown = set(additions) - set(ADDITION_NAMES)
    if unknown:
        raise ParameterError(f"unknown controller parameters {sorted(unknown)}; "
                             f"known: {', '.join(ADDITION_NAMES)}")
    tuning = {} if tuning is None else dict(tuning)
    unknown = set(tuning) - set(TUNING_NAMES)
    if unknown:
        raise ParameterError(f"unknown tuning parameters {sorted(unknown)}; "
                             f"known: {', '.join(TUNING_NAMES)}")
    if model not in _MODEL_BY_NAME:
        raise ParameterError(f"model must be one of {', '.join(_MODEL_BY_NAME)}, "
                             f"got {model!r}")
    values = _vehicle_values(params)
    values.update(linear_model=_MODEL_BY_NAME[model], rotor_limits=bool(rotor_limits),
                  literal=bool(literal))
    values.update({n: float(v) for n, v in zip(Q_NAMES, q)})
    values.update({n: float(v) for n, v in zip(R_NAMES, r)})
    for name, default in _ADDITION_DEFAULTS.items():
        value = additions.get(name, default)
        values[name] = (bool(value) if isinstance(default, bool)
                        else int(value) if isinstance(default, int) else float(value))
    values["tuned_weights"] = bool(tuned_weights)
    values.update({n: float(tuning.get(n, TUNED_TARGETS[n])) for n in TUNING_NAMES})
    values["tau_motor"] = float(tau_motor)
    return values


def tuned_diagonals(params: VehicleParams, values: dict) -> tuple[np.ndarray, np.ndarray]:
    """The diagonals q (12,) and r (4,) of the controller FMU with ``tuned_weights`` true:
    :func:`quad_fmu.weights.tuned_weights` of its vehicle and its design parameters.

    Raises ParameterError starting "tuned_weights: ": the library's, naming the design
    parameter, or a weight that comes out infinite or 0 (values too large or too small
    together, which the library passes on, or fails on computing the poles of a chain
    whose coefficients overflowed: a damping of 1e308).
    """
    try:
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):  # checked below
            w = tuned_weights(params, rotor_limits=bool(values.get("rotor_limits", False)),
                              **{n: values.get(n, TUNED_TARGETS[n]) for n in TUNING_NAMES})
    except ParameterError as exc:
        raise ParameterError(f"tuned_weights: {exc}") from None
    except OverflowError:                   # the library's tilt_length ** 2, yaw_length ** 2
        raise ParameterError("tuned_weights: tilt_length or yaw_length is so large that its "
                             "square overflows") from None      # (qf_tuned_weights' words)
    except np.linalg.LinAlgError as exc:    # the library's poles of an overflowed chain
        raise ParameterError(f"tuned_weights: a weight comes out infinite or NaN ({exc}), "
                             f"not positive and finite: the vehicle (m, Ix, Iy, Iz, g) and "
                             f"the design parameters are out of range together") from None
    for name, v in zip(Q_NAMES + R_NAMES, (*w.q.tolist(), *w.r.tolist())):
        if not (math.isfinite(v) and v > 0.0):
            raise ParameterError(f"tuned_weights: {name} comes out as {v!r}, not positive "
                                 f"and finite: the vehicle (m, Ix, Iy, Iz, g) and the design "
                                 f"parameters are out of range together")
    return w.q, w.r


def build_controller(values: dict) -> RecedingHorizonController:
    """The :class:`~quad_fmu.controller.RecedingHorizonController` for the controller
    FMU's parameter values (Q and R by :func:`tuned_diagonals` with ``tuned_weights``)."""
    tuned = values.get("tuned_weights", False)
    if not tuned:
        for name in Q_NAMES + R_NAMES:
            if not values[name] > 0.0:
                raise ParameterError(f"{name} must be positive, got {values[name]!r}")
    code = values["linear_model"]
    if code not in MODEL_CODES:
        raise ParameterError(f"linear_model must be one of {_MODEL_TEXT}, got {code!r}")
    params = VehicleParams(**{n: values[n] for n in VEHICLE}, w_max=values["w_max"])
    if tuned:
        q, r = tuned_diagonals(params, values)
    else:
        q, r = np.array([values[n] for n in Q_NAMES]), np.array([values[n] for n in R_NAMES])
    return RecedingHorizonController(
        params, MODEL_CODES[code], q, r, rotor_limits=values["rotor_limits"],
        literal=values["literal"], tau_motor=values.get("tau_motor", 0.0),
        **{n: values.get(n, default) for n, default in _ADDITION_DEFAULTS.items()})


def controller_outputs(controller: RecedingHorizonController) -> dict:
    """The controller FMU's output values, by name."""
    last = controller.last
    return dict(zip(CONTROLLER_OUTPUTS, last.u.tolist() + last.w.tolist()
                    + [int(last.status), int(controller.diagnostics.held)]))


# --- the README's tables ------------------------------------------------------------------

def _format_start(var: Var) -> str:
    if var.start is None:
        return ""
    if isinstance(var.start, bool):
        return "true" if var.start else "false"
    return f"{var.start:.6g}" if isinstance(var.start, float) else str(var.start)


def markdown_table(variables: tuple[Var, ...]) -> str:
    """The variables as a Markdown table: name, causality, type, unit, start, description."""
    rows = ["| name | causality | type | unit | start | description |",
            "|---|---|---|---|---|---|"]
    for v in variables:
        bounds = ", ".join(f"{k} {getattr(v, k):g}" for k in ("min", "max")
                           if getattr(v, k) is not None)
        text = v.description + (f" ({bounds})" if bounds else "")
        rows.append(f"| `{v.name}` | {v.causality} | {v.type} | {v.unit or ''} | "
                    f"{_format_start(v)} | {text} |")
    return "\n".join(rows) + "\n"
