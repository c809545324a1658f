"""quad_fmu: the receding-horizon quadrotor controller of Phuoc, Thang and Truong
(VCCA 2015), its plant model, and the tools to run both as FMI co-simulation units.

The library itself is free of FMI: physics and control are functions of arrays
and a :class:`VehicleParams`. The FMU adapters live in ``fmu_src/``; the FMPy
master in :mod:`quad_fmu.cosim`.
"""
from .baselines import HoverLQR
from .controller import ControlStep, Diagnostics, RecedingHorizonController, Status
from .dynamics import f, hover_input, rotor_speeds_from_u, u_from_rotor_speeds
from .errors import InputError, ParameterError, QuadFmuError, ScenarioError
from .linear_models import LinearModel, bl1, bl2, sdc
from .metrics import Metrics, tracking_metrics
from .names import INPUT_NAMES, OUTPUT_NAMES, ROTOR_NAMES, STATE_NAMES, State
from .params import LUUKKONEN2011, PRESETS, VCCA2015, VehicleParams
from .plant import Actuator, Plant
from .references import REFERENCES, Reference, reference
from .simulate import simulate

__version__ = "0.1.0"

__all__ = [
    "Actuator", "ControlStep", "Diagnostics", "HoverLQR", "INPUT_NAMES", "InputError",
    "LUUKKONEN2011", "LinearModel", "Metrics", "OUTPUT_NAMES", "PRESETS", "ParameterError",
    "Plant", "QuadFmuError", "REFERENCES", "ROTOR_NAMES", "RecedingHorizonController",
    "Reference", "STATE_NAMES", "ScenarioError", "State", "Status", "VCCA2015",
    "VehicleParams", "bl1", "bl2", "f", "hover_input", "reference", "rotor_speeds_from_u",
    "sdc", "simulate", "tracking_metrics", "u_from_rotor_speeds",
]
