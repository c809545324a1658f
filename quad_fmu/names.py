"""Names, indices and units of the quadrotor's states, inputs and outputs.

This module is the one source of truth for naming: the library indexes arrays
with :class:`State`, the FMU adapters declare their variables from these
tuples, and the co-simulation master connects the FMUs by these names.

The state is the paper's eq. 2, in its order: positions and their rates, then
the Euler angles (roll phi, pitch theta, yaw psi) and their *Euler-angle* rates
(not body rates: the paper's model is Lagrangian).
"""
from __future__ import annotations

from enum import IntEnum


class State(IntEnum):
    """Index of each state in the 12-vector x (0-based; the paper counts from 1)."""

    x = 0
    x_dot = 1
    y = 2
    y_dot = 3
    z = 4
    z_dot = 5
    phi = 6
    phi_dot = 7
    theta = 8
    theta_dot = 9
    psi = 10
    psi_dot = 11


STATE_NAMES: tuple[str, ...] = tuple(s.name for s in State)
STATE_UNITS: tuple[str, ...] = (
    "m", "m/s", "m", "m/s", "m", "m/s",
    "rad", "rad/s", "rad", "rad/s", "rad", "rad/s",
)
STATE_DESCRIPTIONS: tuple[str, ...] = (
    "position x (inertial frame)",
    "velocity along x",
    "position y (inertial frame)",
    "velocity along y",
    "altitude z (inertial frame, up)",
    "vertical velocity",
    "roll angle phi",
    "roll Euler-angle rate",
    "pitch angle theta",
    "pitch Euler-angle rate",
    "yaw angle psi",
    "yaw Euler-angle rate",
)

INPUT_NAMES: tuple[str, ...] = ("u1", "u2", "u3", "u4")
INPUT_UNITS: tuple[str, ...] = ("N", "N.m", "N.m", "N.m")
INPUT_DESCRIPTIONS: tuple[str, ...] = (
    "total thrust",
    "roll torque",
    "pitch torque",
    "yaw torque",
)

ROTOR_NAMES: tuple[str, ...] = ("w1", "w2", "w3", "w4")
ROTOR_UNIT = "rad/s"

FORCE_NAMES: tuple[str, ...] = ("Fx_ext", "Fy_ext", "Fz_ext")
FORCE_UNIT = "N"

#: Outputs y = C x of the paper's eq. 3: (x, y, z, psi).
OUTPUT_STATES: tuple[State, ...] = (State.x, State.y, State.z, State.psi)
OUTPUT_NAMES: tuple[str, ...] = tuple(s.name for s in OUTPUT_STATES)
OUTPUT_UNITS: tuple[str, ...] = tuple(STATE_UNITS[s] for s in OUTPUT_STATES)
REFERENCE_NAMES: tuple[str, ...] = tuple(f"{n}_ref" for n in OUTPUT_NAMES)
#: The reference's first and second time derivatives, where a host has them
#: (the controller's reference feedforward): ``x_ref_dot`` .. and ``x_ref_ddot`` ..
REFERENCE_RATE_NAMES: tuple[str, ...] = tuple(f"{n}_dot" for n in REFERENCE_NAMES)
REFERENCE_ACCEL_NAMES: tuple[str, ...] = tuple(f"{n}_ddot" for n in REFERENCE_NAMES)
REFERENCE_RATE_UNITS: tuple[str, ...] = tuple(f"{u}/s" for u in OUTPUT_UNITS)
REFERENCE_ACCEL_UNITS: tuple[str, ...] = tuple(f"{u}/s2" for u in OUTPUT_UNITS)
REFERENCE_DERIVATIVE_NAMES: tuple[str, ...] = REFERENCE_RATE_NAMES + REFERENCE_ACCEL_NAMES

N_STATES = len(STATE_NAMES)
N_INPUTS = len(INPUT_NAMES)
N_OUTPUTS = len(OUTPUT_NAMES)
