"""Velocity and acceleration of a sampled reference, by backward differences.

The controller FMU receives only the sampled reference y_ref(t_k); the reference
feedforward of :class:`~quad_fmu.controller.RecedingHorizonController` needs its
first and second derivatives. :class:`ReferenceDifferentiator` estimates them
from the samples, the same way in process and inside the FMU:

    rate_k  = (y_k - y_(k-1)) / delta
    accel_k = (rate_k - rate_(k-1)) / delta

per output, with two exceptions:

- a jump |y_k - y_(k-1)| > ``step_threshold`` is a step, not a velocity: its
  rate and acceleration are 0 (a step reference is held, so its steady state
  does not move), and the next sample's acceleration is 0 as well;
- the first sample after a reset has rate 0, and the first two have
  acceleration 0 (there is no history to difference).

The rate of a ramp is exact; a smooth reference's rate lags by delta / 2 and
its acceleration by delta.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import ParameterError
from .names import N_OUTPUTS

#: Default per-sample jump [m or rad] that counts as a step (5 m/s at delta = 0.01 s).
DEFAULT_STEP_THRESHOLD = 0.05


class ReferenceDifferentiator:
    """Backward-difference rate and acceleration of a sampled reference (module docstring).

    Parameters
    ----------
    delta : float
        Sampling period [s].
    step_threshold : float
        A jump larger than this in one sample [m, m, m, rad] is a step.
    """

    def __init__(self, delta: float, step_threshold: float = DEFAULT_STEP_THRESHOLD) -> None:
        if not (math.isfinite(delta) and delta > 0.0):
            raise ParameterError(f"delta must be positive and finite, got {delta!r}")
        if not (math.isfinite(step_threshold) and step_threshold > 0.0):
            raise ParameterError(f"step_threshold must be positive and finite, "
                                 f"got {step_threshold!r}")
        self.delta = float(delta)
        self.step_threshold = float(step_threshold)
        self.reset()

    def reset(self) -> None:
        """Forget the history."""
        self._prev = None                                # last sample
        self._rate = np.zeros(N_OUTPUTS)                 # last rate
        self._rate_valid = np.zeros(N_OUTPUTS, dtype=bool)

    def get_state(self) -> tuple:
        return (None if self._prev is None else self._prev.copy(), self._rate.copy(),
                self._rate_valid.copy())

    def set_state(self, state: tuple) -> None:
        prev, rate, valid = state
        self._prev = None if prev is None else prev.copy()
        self._rate, self._rate_valid = rate.copy(), valid.copy()

    def update(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Take the sample y_k; return (rate_k, accel_k), each (4,)."""
        y = np.asarray(y, dtype=float)
        if self._prev is None:
            rate = np.zeros(N_OUTPUTS)
            valid = np.zeros(N_OUTPUTS, dtype=bool)
        else:
            dy = y - self._prev
            valid = np.abs(dy) <= self.step_threshold
            rate = np.where(valid, dy / self.delta, 0.0)
        both = valid & self._rate_valid
        accel = np.where(both, (rate - self._rate) / self.delta, 0.0)
        self._prev = y.copy()
        self._rate, self._rate_valid = rate, valid
        return rate, accel
