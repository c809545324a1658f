"""RHCController: the paper's receding-horizon controller as an FMI 2.0 slave.

A thin adapter over :class:`quad_fmu.controller.RecedingHorizonController`: in
``doStep(t, h)`` it takes the measured state and the reference as set at t,
computes one control step, and its outputs after the step are that control,
held until the next step. Before the first step they are the hover input
(u1 = m g). With a co-simulation master that steps plant and controller in
parallel (Jacobi) the control computed from x(t_k) reaches the plant at
t_{k+1}: the paper's one-period computation delay (its Fig. 2).
"""
from __future__ import annotations

from dataclasses import fields

import numpy as np

from quad_fmu.controller import RecedingHorizonController, Status
from quad_fmu.errors import ParameterError
from quad_fmu.linear_models import MODEL_CODES
from quad_fmu.names import (INPUT_DESCRIPTIONS, INPUT_NAMES, INPUT_UNITS, OUTPUT_NAMES,
                            OUTPUT_UNITS, REFERENCE_NAMES, ROTOR_NAMES, ROTOR_UNIT,
                            STATE_DESCRIPTIONS, STATE_NAMES, STATE_UNITS)
from quad_fmu.params import PARAMETER_DESCRIPTIONS, PARAMETER_UNITS, VCCA2015, VehicleParams
from quad_fmu.records import CONTROLLER_INPUTS, CONTROLLER_OUTPUTS, INTEGER_COLUMNS
from slave_base import SlaveBase, Var, check_names

VEHICLE = tuple(f.name for f in fields(VehicleParams) if f.name != "w_max")
_POSITIVE = {"b", "l", "d", "m", "Ix", "Iy", "Iz"}
_DEFAULTS = VCCA2015.as_dict()
_MODEL_BY_NAME = {name: code for code, name in MODEL_CODES.items()}
Q_NAMES = tuple(f"q{i}" for i in range(1, len(STATE_NAMES) + 1))
R_NAMES = tuple(f"r{i}" for i in range(1, len(INPUT_NAMES) + 1))
_STATUS_TEXT = ", ".join(f"{s.value} {s.name}" for s in Status)
_MODEL_TEXT = ", ".join(f"{code} = {name}" for code, name in MODEL_CODES.items())
STATUS, FALLBACKS = INTEGER_COLUMNS

VARIABLES: tuple[Var, ...] = (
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
    Var(STATUS, "output", type="Integer",
        description=f"outcome of the last control step: {_STATUS_TEXT}"),
    Var(FALLBACKS, "output", type="Integer",
        description="control steps so far whose control was held (singular F or failed "
                    "Riccati solve)"),
    Var("model", "parameter", type="Integer", start=_MODEL_BY_NAME["BL1"],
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
    *(Var(name, "parameter", unit=PARAMETER_UNITS[name], start=_DEFAULTS[name],
          min=0.0 if name in _POSITIVE else None,
          description=f"controller's model: {PARAMETER_DESCRIPTIONS[name]}")
      for name in VEHICLE),
)
check_names(VARIABLES, inputs=CONTROLLER_INPUTS, outputs=CONTROLLER_OUTPUTS)


class RHCController(SlaveBase):
    """The receding-horizon controller (paper section 2.4) with BL1, BL2 or SDC."""

    description = ("Receding-horizon controller of Phuoc, Thang and Truong, 'Optimal Receding "
                   "Horizon Control for a Quadrotor' (VCCA 2015): linearize (BL1, BL2 or SDC), "
                   "solve the steady state and the Riccati equation, u = u_s - R^-1 B' L "
                   "(x - x_s), each communication step (quad-fmu)")
    VARIABLES = VARIABLES

    def build(self, values) -> RecedingHorizonController:
        for name in Q_NAMES + R_NAMES:
            if not values[name] > 0.0:
                raise ParameterError(f"{name} must be positive, got {values[name]!r}")
        code = values["model"]
        if code not in MODEL_CODES:
            raise ParameterError(f"model must be one of {_MODEL_TEXT}, got {code!r}")
        params = VehicleParams(**{n: values[n] for n in VEHICLE}, w_max=values["w_max"])
        return RecedingHorizonController(
            params, MODEL_CODES[code], np.array([values[n] for n in Q_NAMES]),
            np.array([values[n] for n in R_NAMES]), rotor_limits=values["rotor_limits"],
            literal=values["literal"])

    def step(self, controller: RecedingHorizonController, values, t: float, h: float) -> None:
        controller.step([values[n] for n in STATE_NAMES], [values[n] for n in REFERENCE_NAMES])

    def outputs(self, controller: RecedingHorizonController) -> dict:
        last = controller.last
        return {**dict(zip(INPUT_NAMES, last.u.tolist())),
                **dict(zip(ROTOR_NAMES, last.w.tolist())),
                STATUS: int(last.status), FALLBACKS: int(controller.diagnostics.held)}
