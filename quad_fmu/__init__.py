"""quad_fmu: the receding-horizon quadrotor controller of Phuoc, Thang and Truong
(VCCA 2015) and its plant model, as a library that needs only numpy and scipy.

Physics and control are functions of arrays and a :class:`VehicleParams`; the
project's reading of the paper is ``docs/model-and-algorithm.md``. Modules by
topic: :mod:`.params` (vehicle constants, presets), :mod:`.names` (state,
input and output names), :mod:`.dynamics` (eq. 5), :mod:`.rotor_map` (eq. 4),
:mod:`.linear_models` (BL1, BL2, SDC), :mod:`.riccati` (the Riccati solver),
:mod:`.controller` (the receding-horizon controller), :mod:`.plant` (actuator
and integrator), :mod:`.closed_loop` (the master algorithms), :mod:`.simulate`
(the in-process closed loop), :mod:`.records`, :mod:`.references`,
:mod:`.scenarios`, :mod:`.disturbances`, :mod:`.metrics`, :mod:`.baselines`;
:mod:`.plots` needs matplotlib.

The FMI layer (the FMUs, their build, the FMPy master and the CLI) is
:mod:`quad_fmu.fmi`, with its own optional dependencies; importing
``quad_fmu`` imports nothing of it.
"""
from .baselines import CascadedPID, HoverLQR
from .closed_loop import ALGORITHMS
from .controller import ControlStep, Diagnostics, RecedingHorizonController, Status
from .dynamics import f, hover_input
from .rotor_map import rotor_speeds_from_u, u_from_rotor_speeds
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
    "ALGORITHMS", "Actuator", "CascadedPID", "ControlStep", "Diagnostics", "HoverLQR", "INPUT_NAMES", "InputError",
    "LUUKKONEN2011", "LinearModel", "Metrics", "OUTPUT_NAMES", "PRESETS", "ParameterError",
    "Plant", "QuadFmuError", "REFERENCES", "ROTOR_NAMES", "RecedingHorizonController",
    "Reference", "STATE_NAMES", "ScenarioError", "State", "Status", "VCCA2015",
    "VehicleParams", "bl1", "bl2", "f", "hover_input", "reference", "rotor_speeds_from_u",
    "sdc", "simulate", "tracking_metrics", "u_from_rotor_speeds",
]
