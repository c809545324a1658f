"""The exceptions quad_fmu raises."""
from __future__ import annotations


class QuadFmuError(Exception):
    """Base class of every error raised by quad_fmu."""


class ParameterError(QuadFmuError, ValueError):
    """A parameter (vehicle constant, weight matrix, option) breaks its rule."""


class InputError(QuadFmuError, ValueError):
    """A run-time input (measured state, reference, control) is not usable."""


class ScenarioError(QuadFmuError, KeyError):
    """An unknown scenario or reference name."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it plain
        return str(self.args[0]) if self.args else ""
