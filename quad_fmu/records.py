"""Columns of a closed-loop result, shared by the in-process simulator and the FMU master.

A result is a NumPy structured array with one row per communication point t_k
(the shape of FMPy's results). Row k holds the plant outputs at t_k (the state,
and the rotor speeds the actuator runs at just before t_k's command), the
references and external forces set at t_k, and the controller outputs that the
plant receives over [t_k, t_{k+1}).
"""
from __future__ import annotations

import numpy as np

from .names import FORCE_NAMES, INPUT_NAMES, REFERENCE_NAMES, ROTOR_NAMES, STATE_NAMES

PLANT_OUTPUTS: tuple[str, ...] = STATE_NAMES + ROTOR_NAMES
CONTROLLER_INPUTS: tuple[str, ...] = STATE_NAMES + REFERENCE_NAMES
CONTROLLER_OUTPUTS: tuple[str, ...] = INPUT_NAMES + ROTOR_NAMES + ("status", "fallbacks")
CONTROLLER_PREFIX = "ctrl."
INTEGER_COLUMNS = ("status", "fallbacks")


def result_columns(plant_outputs=PLANT_OUTPUTS, controller_outputs=CONTROLLER_OUTPUTS,
                   ) -> tuple[str, ...]:
    """time, plant outputs, references, forces, controller outputs (prefixed on clashes)."""
    plant = set(plant_outputs)
    ctrl = tuple(CONTROLLER_PREFIX + n if n in plant else n for n in controller_outputs)
    return ("time",) + tuple(plant_outputs) + REFERENCE_NAMES + FORCE_NAMES + ctrl


RESULT_COLUMNS = result_columns()


def result_dtype(columns=RESULT_COLUMNS) -> np.dtype:
    return np.dtype([(c, np.int32 if c in INTEGER_COLUMNS else np.float64) for c in columns])


def to_structured(rows: list[tuple], columns=RESULT_COLUMNS) -> np.ndarray:
    """Rows (tuples in column order) as a structured array."""
    return np.array([tuple(r) for r in rows], dtype=result_dtype(columns))
