"""Controllers an engineer would use instead of the receding-horizon one.

:class:`HoverLQR` is an LQR designed once, at hover, with the same Q and R:
the receding-horizon controller without the re-linearization.
:class:`CascadedPID` is the textbook multicopter controller: position PID ->
attitude P -> Euler-angle-rate P -> torques, with the thrust and the attitude
set points from the exact inversion of eq. 5.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .checks import weight_matrix
from .controller import (ControlStep, Status, checked_measurement, hover_step,
                         limited_step)
from .dynamics import hover_input, hover_state
from .rotor_map import desaturate, rotor_speeds_from_u  # noqa: F401 (desaturate re-exported)
from .errors import ParameterError
from .linear_models import bl1, output_matrix
from .names import N_INPUTS, N_OUTPUTS, N_STATES
from .names import State as S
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
        self._last = hover_step(self.params)

    @property
    def last(self) -> ControlStep:
        return self._last

    def step(self, x: np.ndarray, y_ref: np.ndarray) -> ControlStep:
        x, y_ref = checked_measurement(x, y_ref)
        steady = self._F_inv @ np.concatenate((-self._e, y_ref))
        x_s, u_s = steady[:N_STATES], steady[N_STATES:]
        self._last = limited_step(u_s - self.K @ (x - x_s), self.params, None,
                                  self.rotor_limits)
        return self._last


@dataclass
class CascadedPID:
    """Cascaded PID: position -> attitude -> Euler-angle rates -> torques.

    The controller an engineer would fly instead of the receding-horizon one.
    Same interface (``last``, ``step(x, y_ref)``, ``reset()``). Every period:

    1. Position loop, PID per axis with the derivative on the measurement (the
       reference rates are not given, and the derivative of a step kicks):
       a_des = kp (r - p) + ki int(r - p) dt - kd v; the horizontal part
       limited to ``a_max`` [m/s^2], the vertical to [-0.8 g, 2 g].
    2. Thrust and attitude set points from a_des, the exact inversion of eq. 5
       for the current yaw: u1 = m (g + a_z) / (cos phi cos theta) with the
       measured angles (the cosine product bounded below by 0.5), and
       phi_des = asin(-a_y' / |a|), theta_des = atan2(a_x', g + a_z), with
       (a_x', a_y') the horizontal a_des rotated by -psi; both limited to
       ``tilt_max``.
    3. Attitude loop, P: rate command = k_att (angle_des - angle); for yaw,
       k_att_yaw (psi_ref - psi) (not wrapped: the references are continuous),
       limited to ``yaw_rate_max``.
    4. Rate loop, P on the Euler-angle rates: torque = I k_rate (rate_cmd - rate).

    The integrators stop while an output they feed is limited (anti-windup).
    With ``rotor_limits`` the command goes through :func:`desaturate` (thrust,
    then roll/pitch, then yaw priority) instead of plain clipping.

    Gains and how they were chosen: the inner loops by bandwidth separation,
    rate loop 20 rad/s (roll, pitch) and 10 rad/s (yaw), attitude 5 rad/s and
    3 rad/s, below the about 1/(1.5 delta) the one-period delay of the jacobi
    algorithm allows at delta = 0.01 s. The position loops by pole placement, each
    axis a triple pole at -omega (kd = 3 omega, kp = 3 omega^2, ki = omega^3),
    with omega_xy and omega_z chosen once by a grid search on the ``hover``
    and ``circle`` scenarios (vcca2015, no rotor limits), minimizing the sum
    of the x, y, z RMSEs of both runs plus 0.05 times the hover z settling
    time, rejecting every grid point whose commands leave the rotor limits
    (w in [0, 2 x hover]) in either run: the result, omega_xy = 1.0 rad/s and
    omega_z = 2.0 rad/s (kp = 3, kd = 3, ki = 1 in x, y; kp = 12, kd = 6,
    ki = 8 in z). ``bench/pid_tuning.py`` reruns that search and documents the
    grid. The same gains serve every scenario of the bench.

    Parameters
    ----------
    params : VehicleParams
        The controller's model of the vehicle (m, g and the inertias are used).
    delta : float
        Sampling period [s] (for the integrators).
    rotor_limits : bool
    w_max : float or (4,) array, optional
        Rotor-speed limits [rad/s]; ``params.max_rotor_speed`` if None.
    omega_xy, omega_z : float
        Position-loop pole [rad/s] (see above); the PID gains follow from them.
    """

    params: VehicleParams = VCCA2015
    delta: float = 0.01
    rotor_limits: bool = False
    w_max: float | np.ndarray | None = None
    omega_xy: float = 1.0
    omega_z: float = 2.0
    k_att: float = 5.0
    k_att_yaw: float = 3.0
    k_rate: float = 20.0
    k_rate_yaw: float = 10.0
    tilt_max: float = 0.5
    a_max: float = 5.0
    yaw_rate_max: float = 2.0
    _last: ControlStep = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("delta", "omega_xy", "omega_z", "k_att", "k_att_yaw", "k_rate",
                     "k_rate_yaw", "tilt_max", "a_max", "yaw_rate_max"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ParameterError(f"{name} must be positive and finite, got {value!r}")
        wx, wz = self.omega_xy, self.omega_z
        self.kp = np.array((3 * wx ** 2, 3 * wx ** 2, 3 * wz ** 2))
        self.kd = np.array((3 * wx, 3 * wx, 3 * wz))
        self.ki = np.array((wx ** 3, wx ** 3, wz ** 3))
        self.reset()

    def reset(self) -> None:
        """Hover input, integrators at zero."""
        self._last = hover_step(self.params, self.w_max)
        self._integral = np.zeros(3)

    @property
    def last(self) -> ControlStep:
        return self._last

    def step(self, x: np.ndarray, y_ref: np.ndarray) -> ControlStep:
        x, y_ref = checked_measurement(x, y_ref)
        p = self.params
        pos = x[[S.x, S.y, S.z]]
        vel = x[[S.x_dot, S.y_dot, S.z_dot]]
        err = y_ref[:3] - pos
        a = self.kp * err + self.ki * self._integral - self.kd * vel
        limited = np.zeros(3, dtype=bool)
        horiz = math.hypot(a[0], a[1])
        if horiz > self.a_max:
            a[:2] *= self.a_max / horiz
            limited[:2] = True
        az = min(max(a[2], -0.8 * p.g), 2.0 * p.g)
        limited[2] = az != a[2]
        a[2] = az
        phi, th, psi = x[S.phi], x[S.theta], x[S.psi]
        cps, sps = math.cos(psi), math.sin(psi)
        ax_b = a[0] * cps + a[1] * sps
        ay_b = -a[0] * sps + a[1] * cps
        vertical = p.g + a[2]
        norm = math.sqrt(ax_b * ax_b + ay_b * ay_b + vertical * vertical)
        phi_des = math.asin(max(-1.0, min(1.0, -ay_b / norm)))
        th_des = math.atan2(ax_b, vertical)
        if abs(phi_des) > self.tilt_max or abs(th_des) > self.tilt_max:
            limited[:2] = True
            phi_des = min(max(phi_des, -self.tilt_max), self.tilt_max)
            th_des = min(max(th_des, -self.tilt_max), self.tilt_max)
        u1 = p.m * vertical / max(math.cos(phi) * math.cos(th), 0.5)
        self._integral = np.where(limited, self._integral, self._integral + err * self.delta)
        yaw_rate = min(max(self.k_att_yaw * (y_ref[3] - psi), -self.yaw_rate_max),
                       self.yaw_rate_max)
        u = np.array((u1,
                      p.Ix * self.k_rate * (self.k_att * (phi_des - phi) - x[S.phi_dot]),
                      p.Iy * self.k_rate * (self.k_att * (th_des - th) - x[S.theta_dot]),
                      p.Iz * self.k_rate_yaw * (yaw_rate - x[S.psi_dot])))
        w, saturated = rotor_speeds_from_u(u, p, self.w_max)
        if saturated and self.rotor_limits:
            u = desaturate(u, p, self.w_max)
            w, _ = rotor_speeds_from_u(u, p, self.w_max)
        self._last = ControlStep(u, w, Status.SATURATED if saturated else Status.OK)
        return self._last
