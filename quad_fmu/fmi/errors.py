"""The exceptions of the FMI layer."""
from __future__ import annotations

import numpy as np

from ..errors import QuadFmuError


class BuildError(QuadFmuError, RuntimeError):
    """An FMU cannot be built from the sources as they are."""


class MissingDependency(QuadFmuError, ImportError):
    """An optional dependency of the FMI layer (fmpy, pythonfmu, tqdm, matplotlib) is
    not installed; the message says which extra to install."""


class CosimError(QuadFmuError, RuntimeError):
    """An FMU refused a call, or is not the FMU it should be.

    Attributes
    ----------
    result : numpy structured array or None
        The rows recorded before the error.
    time : float or None
        Simulation time at which it happened.
    """

    def __init__(self, message: str, result: np.ndarray | None = None,
                 time: float | None = None) -> None:
        super().__init__(message)
        self.result = result
        self.time = time


class CosimInterrupted(CosimError, KeyboardInterrupt):
    """Ctrl-C during a run; ``result`` holds the rows recorded before it."""


def require(module: str, extra: str, purpose: str):
    """Import ``module``, or raise MissingDependency naming the extra that brings it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise MissingDependency(
            f"{purpose} needs {module}, which is not installed: "
            f"pip install 'quad-fmu[{extra}]'") from None
