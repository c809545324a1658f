"""Columns of a closed-loop result, and the recorder that fills them.

A result is a NumPy structured array with one row per communication point t_k
(the shape of FMPy's results). Row k holds the plant outputs at t_k (the state,
and the rotor speeds the actuator runs at just before t_k's command), the
references and external forces set at t_k, and the controller outputs that the
plant receives over [t_k, t_{k+1}). The in-process simulator and the FMU master
record the same columns through the same :class:`Recorder`, and every run, in
process, through the FMU master or of an SSP system, is described by one
:class:`RunResult`.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .names import (FORCE_NAMES, INPUT_NAMES, REFERENCE_DERIVATIVE_NAMES, REFERENCE_NAMES,
                    ROTOR_NAMES, STATE_NAMES)

PLANT_OUTPUTS: tuple[str, ...] = STATE_NAMES + ROTOR_NAMES
CONTROLLER_INPUTS: tuple[str, ...] = STATE_NAMES + REFERENCE_NAMES
#: Controller inputs the master leaves at their start (0): the reference's derivatives,
#: read only with the parameters feedforward and reference_derivatives true.
CONTROLLER_OPTIONAL_INPUTS: tuple[str, ...] = REFERENCE_DERIVATIVE_NAMES
#: ``status``: the :class:`quad_fmu.controller.Status` of the step; ``held_steps``:
#: steps so far whose control was held (singular F or failed Riccati solve).
CONTROLLER_OUTPUTS: tuple[str, ...] = INPUT_NAMES + ROTOR_NAMES + ("status", "held_steps")
CONTROLLER_PREFIX = "ctrl."
INTEGER_COLUMNS = ("status", "held_steps")


def result_columns(plant_outputs=PLANT_OUTPUTS, controller_outputs=CONTROLLER_OUTPUTS,
                   ) -> tuple[str, ...]:
    """time, plant outputs, references, forces, controller outputs (prefixed on clashes)."""
    plant = set(plant_outputs)
    ctrl = tuple(CONTROLLER_PREFIX + n if n in plant else n for n in controller_outputs)
    return ("time",) + tuple(plant_outputs) + REFERENCE_NAMES + FORCE_NAMES + ctrl


RESULT_COLUMNS = result_columns()
#: Rows a Recorder allocates at most before the first arrives; past them the array
#: doubles as rows come. A run asked for 1e14 steps (stop / delta) starts, and
#: keeps its rows when stopped, instead of failing to allocate them all at once.
PREALLOCATED_ROWS_MAX = 100_000


def result_dtype(columns=RESULT_COLUMNS, integer_columns=INTEGER_COLUMNS,
                 boolean_columns=()) -> np.dtype:
    """float64 columns, int32 for ``integer_columns``, bool for ``boolean_columns``."""
    return np.dtype([(c, np.int32 if c in integer_columns else
                      np.bool_ if c in boolean_columns else np.float64) for c in columns])


def to_structured(rows: list[tuple], columns=RESULT_COLUMNS) -> np.ndarray:
    """Rows (tuples in column order) as a structured array."""
    return np.array([tuple(r) for r in rows], dtype=result_dtype(columns))


class Recorder:
    """Rows into a preallocated array, and optionally into a CSV as they come.

    The rows are kept as float64 (every column of :func:`result_dtype` is a float,
    an int32 or a bool, each exact in a float64) and become a structured array of
    ``dtype`` in :meth:`result`. Assigning a row of a plain 2-D float array is the
    cheaper per-row operation, and the master records a row every period.

    Parameters
    ----------
    dtype : numpy dtype
        The result's columns (:func:`result_dtype`): numeric fields only.
    capacity : int
        Rows expected: preallocated up to :data:`PREALLOCATED_ROWS_MAX` (the array
        grows if more come).
    csv_path : path, optional
        Also write each row there (header first), flushed every ``flush_every``
        rows and on :meth:`close`, so that an interrupted run keeps its rows.
    """

    def __init__(self, dtype: np.dtype, capacity: int, csv_path=None,
                 flush_every: int = 200) -> None:
        self.dtype = np.dtype(dtype)
        names = self.dtype.names or ()
        exact = [(f.kind == "f" and f.itemsize <= 8) or f.kind == "b"
                 or (f.kind in "iu" and f.itemsize <= 4)
                 for f in (self.dtype[c] for c in names)]
        if not names or not all(exact):
            raise ValueError("a result needs named float, int32 or bool columns (each exact "
                             f"in a float64), got {self.dtype}")
        self._rows = np.zeros((min(max(int(capacity), 1), PREALLOCATED_ROWS_MAX), len(names)))
        self.n = 0
        self.csv_path = None if csv_path is None else Path(csv_path)
        self._flush_every = flush_every
        self._file = None
        if self.csv_path is not None:
            self.csv_path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.csv_path, "w", newline="")
            self._writer = csv.writer(self._file)
            self._writer.writerow(self.dtype.names)

    def add(self, row: tuple) -> None:
        if self.n == len(self._rows):
            self._rows = np.concatenate((self._rows, np.zeros_like(self._rows)))
        self._rows[self.n] = row
        self.n += 1
        if self._file is not None:
            # csv writes a float as its shortest repr, a NumPy scalar as its value
            self._writer.writerow(row)
            if self.n % self._flush_every == 0:
                self._file.flush()

    def result(self) -> np.ndarray:
        """The rows so far, as a structured array of ``dtype`` (a copy)."""
        out = np.empty(self.n, dtype=self.dtype)
        rows = self._rows[: self.n]
        for j, name in enumerate(self.dtype.names):
            out[name] = rows[:, j]
        return out

    def close(self) -> np.ndarray:
        """Close the CSV (if any) and return the rows."""
        if self._file is not None:
            self._file.close()
            self._file = None
        return self.result()


@dataclass
class RunResult:
    """The outcome of one run: in process, through the FMU master
    (:class:`quad_fmu.fmi.master.CoSimulation`) or of an SSP system
    (:class:`quad_fmu.fmi.system.SystemSimulation`).

    Attributes
    ----------
    result : numpy structured array, one row per recorded communication point
    algorithm : str
    steps : int
        Communication steps done.
    wall_time : float
        Seconds spent stepping (loading excluded).
    step_size : float
        The communication step [s].
    scenario : Scenario or None
        The scenario run (None for an SSP system run without one).
    csv_path : Path or None
    stopped_early : bool
        The vehicle was lost before the end (see :func:`quad_fmu.closed_loop.lost`).
    load_time : float
        Seconds the FMUs took to load (0 in process).
    order : list of str
        The components in Gauss-Seidel order (an SSP system's; empty otherwise).
    quadrotor : bool
        The result has the closed loop's columns (:func:`result_columns`).
    warnings : list of str
        What the set-up noticed and went on with (an SSP system's).
    """

    result: np.ndarray
    algorithm: str
    steps: int
    wall_time: float
    step_size: float
    scenario: object = None
    csv_path: Path | None = None
    stopped_early: bool = False
    load_time: float = 0.0
    order: list = field(default_factory=list)
    quadrotor: bool = True
    warnings: list = field(default_factory=list)

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        simulated = self.steps * self.step_size
        return simulated / self.wall_time if self.wall_time > 0 else math.inf
