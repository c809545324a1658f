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
#: Largest rate [1/s]: a step flown in 0.4 ms, far faster than any sampling resolves
#: (and a^2 in the acceleration stays far from overflow).
STEP_RATE_MAX = 1e4


def transition_entries(rate: float, delta: float) -> list[float]:
    """exp(-x) x^k / k! for k = 0 .. 3, x = rate delta: the k-th subdiagonal of the
    chain's transition exp(a J delta) (module docstring). Where exp(-x) underflows to
    0 (x > 745) the chain forgets a step within one sample, and x^k could overflow:
    the entries are 0."""
    x = rate * delta
    e = math.exp(-x)
    return [0.0 if e == 0.0 else e * x ** k / math.factorial(k) for k in range(ORDER)]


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
            if not 0.0 <= rate <= STEP_RATE_MAX:
                raise ParameterError(f"{name} must be in [0, {STEP_RATE_MAX:g}] 1/s, "
                                     f"got {rate!r}")
        self.delta = float(delta)
        self.rates = rates
        self.step_threshold = float(step_threshold)
        # The outputs shaped, each with its transition's entries exp(-x) x^k / k!: the
        # other outputs' chains stay at zero, and their offsets are zero.
        self._outputs = [i for i, a in enumerate(rates.tolist()) if a > 0.0]
        self._rates = rates.tolist()
        self._entries = [transition_entries(a, delta) for a in self._rates]
        self.reset()

    @property
    def shapes(self) -> bool:
        """True if some output's steps are shaped (a rate > 0)."""
        return bool(self._outputs)

    def reset(self) -> None:
        """No step under way."""
        self._prev = None
        self._z = [[0.0] * ORDER for _ in range(N_OUTPUTS)]   # per output, the chain

    def get_state(self) -> tuple:
        return (None if self._prev is None else list(self._prev),
                [list(z) for z in self._z])

    def set_state(self, state: tuple) -> None:
        prev, z = state
        self._prev = None if prev is None else [float(v) for v in prev]
        self._z = [[float(v) for v in row] for row in z]

    def update(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Take the sample y_k; return the offset o and its rate and acceleration,
        each (4,): the controller flies y_k - o with the feedforward's derivatives
        less o' and o''."""
        y = [float(v) for v in y]
        prev, threshold = self._prev, self.step_threshold
        offset, rate, accel = [0.0] * N_OUTPUTS, [0.0] * N_OUTPUTS, [0.0] * N_OUTPUTS
        for i in self._outputs:             # plain floats: a few operations per output
            c0, c1, c2, c3 = self._entries[i]
            z0, z1, z2, z3 = self._z[i]
            z = [c0 * z0, c1 * z0 + c0 * z1, c2 * z0 + c1 * z1 + c0 * z2,
                 c3 * z0 + c2 * z1 + c1 * z2 + c0 * z3]        # exp(a J delta) z
            if prev is not None:
                dy = y[i] - prev[i]
                if abs(dy) > threshold:
                    z = [zk + dy for zk in z]
            self._z[i] = z
            a = self._rates[i]
            offset[i] = z[3]
            rate[i] = a * (z[2] - z[3])
            accel[i] = a * a * (z[1] - 2.0 * z[2] + z[3])
        self._prev = y
        return np.array(offset), np.array(rate), np.array(accel)
