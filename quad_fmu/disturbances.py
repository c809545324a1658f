"""Disturbances and sensor models a scenario can switch on.

Wind acts on the plant through its external-force inputs (``Fx_ext``,
``Fy_ext``, ``Fz_ext``); sensor models sit between the plant's outputs and the
controller's inputs (in the master, or the in-process simulator's ``measure``).
Neither touches the controller. Everything random is seeded: the same scenario
gives the same run, bit for bit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .errors import ParameterError
from .names import N_STATES
from .references import cosine_ramp


def no_force(t: float) -> np.ndarray:
    """No external force."""
    return np.zeros(3)


@dataclass(frozen=True)
class ConstantWind:
    """A constant force (Fx, Fy, Fz) [N] from ``start`` [s] on."""

    force: tuple[float, float, float]
    start: float = 0.0

    def __call__(self, t: float) -> np.ndarray:
        return np.array(self.force) if t >= self.start else np.zeros(3)


@dataclass(frozen=True)
class ScaledForce:
    """Another force times ``scale``: a scenario's wind on a vehicle of another mass
    (:func:`quad_fmu.scenarios.on_vehicle` keeps the acceleration it gives)."""

    force: Callable[[float], np.ndarray]
    scale: float

    def __call__(self, t: float) -> np.ndarray:
        return self.scale * self.force(t)


@dataclass(frozen=True)
class SumForce:
    """The sum of several forces (a constant wind with turbulence on top)."""

    forces: tuple

    def __call__(self, t: float) -> np.ndarray:
        return sum((f(t) for f in self.forces), np.zeros(3))


@dataclass(frozen=True)
class GustPulse:
    """A force pulse (Fx, Fy, Fz) [N] from ``start`` to ``end`` [s], with cosine
    ramps of ``ramp`` seconds at both ends."""

    force: tuple[float, float, float] = (0.1, 0.05, 0.0)
    start: float = 5.0
    end: float = 7.0
    ramp: float = 0.5

    def __call__(self, t: float) -> np.ndarray:
        s = (cosine_ramp(t, self.start, self.start + self.ramp)
             - cosine_ramp(t, self.end - self.ramp, self.end))
        return s * np.array(self.force)


class Turbulence:
    """A seeded turbulent force: first-order Gauss-Markov in each axis.

    The force is held over each period ``delta``; sample k follows
    F_k+1 = a F_k + sqrt(1 - a^2) sigma n_k with a = exp(-delta / tau) and n_k
    standard normal from ``numpy.random.default_rng(seed)``, so its stationary
    standard deviation is ``sigma`` and its correlation time ``tau``. Samples
    are made in order from the seed and only the latest is kept (an earlier t
    makes the sequence again), so the force is a pure function of t at
    constant memory.

    Parameters
    ----------
    sigma : (3,) floats [N]
    tau : float [s]
    seed : int
    delta : float [s]
    """

    def __init__(self, sigma=(0.03, 0.03, 0.01), tau: float = 0.5, seed: int = 0,
                 delta: float = 0.01) -> None:
        sigma = np.asarray(sigma, dtype=float)
        if sigma.shape != (3,) or not np.all(np.isfinite(sigma)) or np.any(sigma < 0):
            raise ParameterError(f"sigma must be 3 finite values >= 0, got {sigma!r}")
        if not (tau > 0 and delta > 0):
            raise ParameterError("tau and delta must be positive")
        self.sigma, self.tau, self.seed, self.delta = sigma, float(tau), int(seed), float(delta)
        self._a = math.exp(-delta / tau)
        self._b = math.sqrt(1.0 - self._a ** 2)
        self._restart()

    def _restart(self) -> None:
        self._rng = np.random.default_rng(self.seed)
        self._k = 0
        self._sample = self.sigma * self._rng.standard_normal(3)

    def __call__(self, t: float) -> np.ndarray:
        k = max(0, int(math.floor(t / self.delta + 1e-9)))
        if k < self._k:             # an earlier time: make the sequence again
            self._restart()
        while self._k < k:          # only the latest sample is kept
            self._sample = (self._a * self._sample
                            + self._b * self.sigma * self._rng.standard_normal(3))
            self._k += 1
        return self._sample.copy()

    def __repr__(self) -> str:
        return (f"Turbulence(sigma={tuple(self.sigma)}, tau={self.tau}, seed={self.seed}, "
                f"delta={self.delta})")


@dataclass(frozen=True)
class SensorModel:
    """What the controller measures of the true state.

    Attributes
    ----------
    noise_std : tuple of 12 floats
        Standard deviation of seeded Gaussian noise on each state, in its unit.
    seed : int
    dropout : (start, end) or None
        Between these times [s] the measurement is frozen at its last value
        before ``start``.
    """

    noise_std: tuple = (0.0,) * N_STATES
    seed: int = 0
    dropout: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        std = np.asarray(self.noise_std, dtype=float)
        if std.shape != (N_STATES,) or not np.all(np.isfinite(std)) or np.any(std < 0):
            raise ParameterError(f"noise_std must be {N_STATES} finite values >= 0")

    def make(self) -> Callable[[float, np.ndarray], np.ndarray]:
        """A fresh measurement function (t, x) -> measured x, its RNG seeded anew."""
        rng = np.random.default_rng(self.seed)
        std = np.asarray(self.noise_std, dtype=float)
        noisy = bool(std.any())
        last: list[np.ndarray] = []

        def measure(t: float, x: np.ndarray) -> np.ndarray:
            if self.dropout is not None and self.dropout[0] <= t < self.dropout[1] and last:
                return last[0]
            y = x + std * rng.standard_normal(N_STATES) if noisy else np.array(x, float)
            last[:] = [y]
            return y

        return measure
