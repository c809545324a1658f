"""Step shaping: a step of the sampled reference is flown as a smooth move.

The feedback poles of the tuned weights are chosen for disturbances and smooth
references; a step then settles at their pace. The shaper gives the steps a
response of their own (a two-degree-of-freedom design): a jump D of output i
at t_0 (a jump larger than ``step_threshold`` in one sample, as for the
feedforward's differentiator) is replaced by the step response of four equal
first-order lags of rate a_i,

    r_i(t) = r_i(t_0-) + D (1 - exp(-s) (1 + s + s^2/2 + s^3/6)),   s = a_i (t - t_0),

whose velocity and acceleration go to the feedforward. The shaper keeps what
is left of each step, the offset o = y_ref - r, as the free response of the
chain z' = a J z (J: -1 on the diagonal, 1 below it) from z = D (1, 1, 1, 1):

    o = z_4,   o' = a (z_3 - z_4),   o'' = a^2 (z_2 - 2 z_3 + z_4),

and z advances between samples exactly, z <- exp(a J delta) z, a lower
triangular Toeplitz matrix with entries exp(-x) x^k / k!, x = a delta. A
reference that moves by less than the threshold per sample passes unchanged, so
a smooth reference is not delayed.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import ParameterError
from .names import N_OUTPUTS

#: Number of first-order lags of the shaped step.
ORDER = 4
#: The controller's parameters holding the rates, per output (x, y, z, psi).
STEP_RATE_NAMES = ("step_rate_x", "step_rate_y", "step_rate_z", "step_rate_psi")


def transition(rate: float, delta: float) -> np.ndarray:
    """exp(a J delta) of the chain (module docstring), (4, 4)."""
    x = rate * delta
    E = np.zeros((ORDER, ORDER))
    for k in range(ORDER):
        c = math.exp(-x) * x ** k / math.factorial(k)
        for i in range(k, ORDER):
            E[i, i - k] = c
    return E


def shaped_step(t: float, rate: float) -> tuple[float, float, float]:
    """The unit step through the chain t seconds after it: (value, rate, acceleration)."""
    if t < 0.0:
        return 0.0, 0.0, 0.0
    s = rate * t
    e = math.exp(-s)
    value = 1.0 - e * (1.0 + s + s * s / 2.0 + s ** 3 / 6.0)
    return value, rate * e * s ** 3 / 6.0, rate * rate * e * (s * s / 2.0 - s ** 3 / 6.0)


class StepShaper:
    """The steps of a sampled reference as smooth moves (module docstring).

    Parameters
    ----------
    delta : float
        Sampling period [s].
    rates : (4,) array
        Rate a_i [1/s] of the lags per output (x, y, z, psi); 0 leaves that
        output's steps as they are.
    step_threshold : float
        A jump larger than this in one sample [m or rad] is a step.
    """

    def __init__(self, delta: float, rates, step_threshold: float) -> None:
        rates = np.asarray(rates, dtype=float).reshape(-1)
        if rates.shape != (N_OUTPUTS,):
            raise ParameterError(f"step rates must be four values, got {rates!r}")
        for name, rate in zip(STEP_RATE_NAMES, rates.tolist()):
            if not (math.isfinite(rate) and rate >= 0.0):
                raise ParameterError(f"{name} must be finite and >= 0, got {rate!r}")
        self.delta = float(delta)
        self.rates = rates
        self.step_threshold = float(step_threshold)
        self._shaped = rates > 0.0
        self._E = np.array([transition(a, delta) for a in rates])    # (4, 4, 4)
        self.reset()

    @property
    def shapes(self) -> bool:
        """True if some output's steps are shaped (a rate > 0)."""
        return bool(self._shaped.any())

    def reset(self) -> None:
        """No step under way."""
        self._prev = None
        self._z = np.zeros((N_OUTPUTS, ORDER))      # per output, the chain's states

    def get_state(self) -> tuple:
        return (None if self._prev is None else self._prev.copy(), self._z.copy())

    def set_state(self, state: tuple) -> None:
        prev, z = state
        self._prev = None if prev is None else prev.copy()
        self._z = z.copy()

    def update(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Take the sample y_k; return the offset o and its rate and acceleration,
        each (4,): the controller flies y_k - o with the feedforward's derivatives
        less o' and o''."""
        z = np.einsum("oij,oj->oi", self._E, self._z)
        if self._prev is not None:
            dy = y - self._prev
            jump = self._shaped & (np.abs(dy) > self.step_threshold)
            z[jump] += dy[jump, None]
        self._prev = np.array(y, dtype=float)
        self._z = z
        a = self.rates
        offset = z[:, 3].copy()
        rate = a * (z[:, 2] - z[:, 3])
        accel = a * a * (z[:, 1] - 2.0 * z[:, 2] + z[:, 3])
        return offset, rate, accel
