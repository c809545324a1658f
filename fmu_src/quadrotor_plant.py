"""QuadrotorPlant: the quadrotor of Phuoc, Thang and Truong (VCCA 2015) as an FMI 2.0 slave.

A thin adapter over :class:`quad_fmu.plant.Plant`: in ``doStep(t, h)`` it
commands the inputs set at t (held over the step, zero-order hold) and
integrates the paper's eq. 5 over h; its outputs are then the state at t + h
and the rotor speeds the actuator runs at. Before the first step they are the
initial state and the hover rotor speeds. Any h >= 0 is accepted that needs at
most ``quad_fmu.plant.MAX_INNER_STEPS`` inner steps (500 s at the default max_step).
"""
from __future__ import annotations

from dataclasses import fields

from quad_fmu.names import (FORCE_NAMES, FORCE_UNIT, INPUT_DESCRIPTIONS, INPUT_NAMES,
                            INPUT_UNITS, ROTOR_NAMES, ROTOR_UNIT, STATE_DESCRIPTIONS,
                            STATE_NAMES, STATE_UNITS)
from quad_fmu.dynamics import hover_input
from quad_fmu.errors import ParameterError
from quad_fmu.params import PARAMETER_DESCRIPTIONS, PARAMETER_UNITS, VCCA2015, VehicleParams
from quad_fmu.plant import DEFAULT_MAX_STEP, Actuator, Plant
from quad_fmu.records import PLANT_OUTPUTS
from slave_base import SlaveBase, Var, check_names

#: The vehicle constants b, l, d, m, g, Ix, Iy, Iz (w_max is the actuator's).
VEHICLE = tuple(f.name for f in fields(VehicleParams) if f.name != "w_max")
_POSITIVE = {"b", "l", "d", "m", "Ix", "Iy", "Iz"}
_DEFAULTS = VCCA2015.as_dict()

VARIABLES: tuple[Var, ...] = (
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
    *(Var(name, "parameter", unit=PARAMETER_UNITS[name], start=_DEFAULTS[name],
          description=PARAMETER_DESCRIPTIONS[name], min=0.0 if name in _POSITIVE else None)
      for name in VEHICLE),
    Var("w_max", "parameter", unit=PARAMETER_UNITS["w_max"], start=_DEFAULTS["w_max"],
        min=0.0, description=PARAMETER_DESCRIPTIONS["w_max"]
        + "; must exceed the hover rotor speed"),
    Var("rotor_limits", "parameter", type="Boolean", start=False,
        description="false: u applied as commanded (the paper's case); true: u mapped to "
                    "rotor speeds, clipped to [0, w_max], lagged by tau_motor, mapped back"),
    Var("tau_motor", "parameter", unit="s", start=0.0, min=0.0,
        description="motor time constant with rotor limits on (0: no lag)"),
    *(Var(f"rotor_fraction{i}", "parameter", unit="1", start=1.0, min=0.0, max=1.0,
          description=f"fraction of w_max that rotor {i} reaches with rotor limits on "
                      f"(below 1: a weak rotor)")
      for i in range(1, len(ROTOR_NAMES) + 1)),
    *(Var(f"{name}_start", "parameter", unit=unit, start=0.0, description=f"initial {text}")
      for name, unit, text in zip(STATE_NAMES, STATE_UNITS, STATE_DESCRIPTIONS)),
    Var("max_step", "parameter", unit="s", start=DEFAULT_MAX_STEP, min=0.0,
        description="largest inner Runge-Kutta 4 step; a communication step h is "
                    "integrated in ceil(h / max_step) equal steps"),
)
check_names(VARIABLES, inputs=INPUT_NAMES + FORCE_NAMES, outputs=PLANT_OUTPUTS)


class QuadrotorPlant(SlaveBase):
    """The quadrotor plant (paper eq. 4-5) with an optional rotor-limit actuator model."""

    description = ("Quadrotor of Phuoc, Thang and Truong, 'Optimal Receding Horizon Control "
                   "for a Quadrotor' (VCCA 2015), eq. 5, with the input held over each "
                   "communication step and integrated by RK4 with inner steps; optional rotor "
                   "limits and motor lag (quad-fmu)")
    VARIABLES = VARIABLES

    def build(self, values) -> Plant:
        params = VehicleParams(**{n: values[n] for n in VEHICLE}, w_max=values["w_max"])
        fractions = [values[f"rotor_fraction{i}"] for i in range(1, len(ROTOR_NAMES) + 1)]
        for i, fraction in enumerate(fractions, start=1):
            if not 0.0 < fraction <= 1.0:
                raise ParameterError(f"rotor_fraction{i} must be in (0, 1], got {fraction!r}")
        actuator = Actuator(params, rotor_limits=values["rotor_limits"],
                            tau_motor=values["tau_motor"],
                            w_max=[params.w_max * f for f in fractions])
        x0 = [values[f"{n}_start"] for n in STATE_NAMES]
        return Plant(params, actuator, x0, max_step=values["max_step"])

    def step(self, plant: Plant, values, t: float, h: float) -> None:
        plant.set_input([values[n] for n in INPUT_NAMES], [values[n] for n in FORCE_NAMES])
        plant.advance(h)

    def outputs(self, plant: Plant) -> dict:
        return {**dict(zip(STATE_NAMES, plant.x.tolist())),
                **dict(zip(ROTOR_NAMES, plant.rotor_speeds.tolist()))}
