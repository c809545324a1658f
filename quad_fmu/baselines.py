"""Controllers an engineer would use instead of the receding-horizon one.

:class:`HoverLQR` is an LQR designed once, at hover, with the same Q and R:
the receding-horizon controller without the re-linearization.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .checks import finite_vector, weight_matrix
from .controller import ControlStep, Status
from .dynamics import hover_input, hover_state, rotor_speeds_from_u
from .linear_models import bl1, output_matrix
from .names import N_INPUTS, N_OUTPUTS, N_STATES, REFERENCE_NAMES, STATE_NAMES
from .params import VCCA2015, VehicleParams
from .riccati import solve_care_schur


@dataclass
class HoverLQR:
    """Fixed-gain LQR about hover: u = u_s(y_ref) - K (x - x_s(y_ref)).

    K solves the Riccati equation of BL1 at hover (x = 0, u1 = m g) once; the
    steady state (x_s, u_s) for a reference comes from the same F, once
    inverted. Same interface as the receding-horizon controller.
    """

    params: VehicleParams = VCCA2015
    Q: np.ndarray | float = 1.0
    R: np.ndarray | float = 1.0
    rotor_limits: bool = False
    _last: ControlStep = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.Q = weight_matrix("Q", self.Q, N_STATES)
        self.R = weight_matrix("R", self.R, N_INPUTS)
        u0 = hover_input(self.params)
        A, B, e = bl1(hover_state(), u0, self.params)
        F = np.block([[A, B], [output_matrix(), np.zeros((N_OUTPUTS, N_INPUTS))]])
        self._F_inv = np.linalg.inv(F)
        self._e = e
        self.K = solve_care_schur(A, B, self.Q, self.R).K
        self.reset()

    def reset(self) -> None:
        u = hover_input(self.params)
        self._last = ControlStep(u, rotor_speeds_from_u(u, self.params)[0], Status.OK)

    @property
    def last(self) -> ControlStep:
        return self._last

    def step(self, x: np.ndarray, y_ref: np.ndarray) -> ControlStep:
        x = finite_vector("x", x, N_STATES, STATE_NAMES)
        y_ref = finite_vector("y_ref", y_ref, N_OUTPUTS, REFERENCE_NAMES)
        steady = self._F_inv @ np.concatenate((-self._e, y_ref))
        x_s, u_s = steady[:N_STATES], steady[N_STATES:]
        u = u_s - self.K @ (x - x_s)
        w, saturated = rotor_speeds_from_u(u, self.params)
        if saturated and self.rotor_limits:
            from .dynamics import u_from_rotor_speeds
            u = u_from_rotor_speeds(w, self.params)
        self._last = ControlStep(u, w, Status.SATURATED if saturated else Status.OK)
        return self._last
