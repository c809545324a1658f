"""Controllers an engineer would use instead of the receding-horizon one.

- :class:`HoverLQR`: an LQR designed once, at hover, with given Q and R (the
  bench passes the tuned ones of :func:`quad_fmu.weights.tuned_weights`): the
  receding-horizon controller without the re-linearization.
- :class:`SE3Control`: the geometric tracking controller of Lee, Leok and
  McClamroch (CDC 2010), the one RotorPy's ``SE3Control`` and the Crazyflie's
  Mellinger controller fly, written for this model (Euler angles and their rates,
  the torques of eq. 5).
- :class:`CascadedPID`: the textbook multicopter controller, position PID ->
  attitude P -> Euler-angle-rate P -> torques, with reference feedforward.

The gains of the last two are not tuned: they follow from the vehicle's mass and
inertia and the design frequencies of the receding-horizon controller's tuned
weights (:data:`quad_fmu.weights.TUNED_TARGETS`), so that at hover every
controller of the bench has its closed-loop poles at the same places
(:func:`design_polynomials`), on every vehicle. Both take the reference's
velocity and acceleration in :meth:`step` where the host has them, and otherwise
difference the sampled reference with the same
:class:`~quad_fmu.reference_rates.ReferenceDifferentiator` the receding-horizon
controller uses: every controller sees the same feedforward information.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .checks import finite_vector, weight_matrix
from .controller import (ControlStep, Status, checked_measurement, hover_step,
                         limited_step)
from .dynamics import hover_input, hover_state
from .rotor_map import desaturate, rotor_speeds_from_u  # noqa: F401 (desaturate re-exported)
from .errors import ParameterError
from .linear_models import bl1, output_matrix
from .names import N_INPUTS, N_OUTPUTS, N_STATES
from .names import State as S
from .params import VCCA2015, VehicleParams
from .reference_rates import DEFAULT_STEP_THRESHOLD, ReferenceDifferentiator
from .riccati import solve_care_schur
from .weights import TUNED_TARGETS, pair

#: The design parameters of :data:`~quad_fmu.weights.TUNED_TARGETS` that place poles;
#: the others (``tilt_length``, ``yaw_length``) weigh the LQR's inputs against each
#: other and do not move the hover poles.
POLE_TARGETS = ("w_xy", "zeta_xy", "attitude_ratio", "w_z", "zeta_z", "w_psi", "zeta_psi")

_E3 = np.array((0.0, 0.0, 1.0))
_POSITION = np.array((S.x, S.y, S.z))
_VELOCITY = np.array((S.x_dot, S.y_dot, S.z_dot))


def design_targets(**targets: float | None) -> dict[str, float]:
    """The pole targets of :data:`POLE_TARGETS`: :data:`~quad_fmu.weights.TUNED_TARGETS`
    with the given ones changed (None: the default).

    Names of TUNED_TARGETS that place no pole are accepted and ignored (so that one
    set of targets configures the tuned weights and the baselines alike). Raises
    ParameterError naming an unknown name or a value that is not positive and finite.
    """
    unknown = set(targets) - set(TUNED_TARGETS)
    if unknown:
        raise ParameterError(f"unknown design target(s) {sorted(unknown)}; "
                             f"known: {', '.join(TUNED_TARGETS)}")
    out = {}
    for name in POLE_TARGETS:
        value = targets.get(name)
        value = TUNED_TARGETS[name] if value is None else value
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ParameterError(f"{name} must be a number, got {value!r}") from None
        if not (math.isfinite(value) and value > 0.0):
            raise ParameterError(f"{name} must be positive and finite, got {value!r}")
        out[name] = value
    return out


def design_polynomials(**targets: float | None) -> dict[str, np.ndarray]:
    """The hover closed-loop characteristic polynomials of the tuned weights, highest
    power first: ``"xy"`` (each of the x and y chains)

        D_xy(s) = (s^2 + 2 zeta_xy w_xy s + w_xy^2)(s^2 + 2 zeta_xy n w_xy s + (n w_xy)^2),

    n = attitude_ratio, ``"z"`` s^2 + 2 zeta_z w_z s + w_z^2 and ``"psi"``
    s^2 + 2 zeta_psi w_psi s + w_psi^2 [rad/s]; targets as :func:`design_targets`."""
    t = design_targets(**targets)
    return {"xy": np.convolve(pair(t["w_xy"], t["zeta_xy"]),
                              pair(t["attitude_ratio"] * t["w_xy"], t["zeta_xy"])),
            "z": pair(t["w_z"], t["zeta_z"]),
            "psi": pair(t["w_psi"], t["zeta_psi"])}


def rotation_matrix(phi: float, theta: float, psi: float) -> np.ndarray:
    """R = Rz(psi) Ry(theta) Rx(phi) (3, 3): body to inertial frame for the ZYX Euler
    angles of the state [rad]. Its third column R e3 is the thrust direction of eq. 5
    (cos phi sin theta cos psi + sin phi sin psi, cos phi sin theta sin psi
    - sin phi cos psi, cos phi cos theta)."""
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    return np.array((
        (cps * cth, cps * sth * sph - sps * cph, cps * sth * cph + sps * sph),
        (sps * cth, sps * sth * sph + cps * cph, sps * sth * cph - cps * sph),
        (-sth, cth * sph, cth * cph),
    ))


def euler_rate_matrix(phi: float, theta: float) -> np.ndarray:
    """W (3, 3) with body rates Omega = W (phi_dot, theta_dot, psi_dot) (ZYX angles):
    rows (1, 0, -sin theta), (0, cos phi, sin phi cos theta),
    (0, -sin phi, cos phi cos theta). Singular at theta = +-pi/2."""
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    return np.array(((1.0, 0.0, -sth), (0.0, cph, sph * cth), (0.0, -sph, cph * cth)))


def _vee(M: np.ndarray) -> np.ndarray:
    """The vector of a skew-symmetric 3x3 matrix (the inverse of the hat map)."""
    return np.array((M[2, 1], M[0, 2], M[1, 0]))


def _checked_w_max(params: VehicleParams, w_max) -> np.ndarray:
    """The rotor-speed limit [rad/s], scalar or (4,): ``params.max_rotor_speed`` if None."""
    w = np.asarray(params.max_rotor_speed if w_max is None else w_max, dtype=float)
    if w.shape not in ((), (N_INPUTS,)) or not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise ParameterError(f"w_max must be positive and finite, got {w_max!r}")
    return w


def _checked_positive(**values: float) -> None:
    for name, value in values.items():
        if not (math.isfinite(value) and value > 0.0):
            raise ParameterError(f"{name} must be positive and finite, got {value!r}")


def _reference_derivatives(differentiator: ReferenceDifferentiator, y_ref: np.ndarray,
                           rate, accel, feedforward: bool = True
                           ) -> tuple[np.ndarray, np.ndarray]:
    """The reference's (rate, accel), each (4,): the ones given, else the backward
    differences (the differentiator sees every sample either way, as in the
    receding-horizon controller); zeros without ``feedforward``."""
    diff_rate, diff_accel = differentiator.update(y_ref)
    if not feedforward:
        return np.zeros(N_OUTPUTS), np.zeros(N_OUTPUTS)
    if rate is None:
        return diff_rate, diff_accel
    rate = finite_vector("y_ref_rate", rate, N_OUTPUTS)
    accel = (np.zeros(N_OUTPUTS) if accel is None
             else finite_vector("y_ref_accel", accel, N_OUTPUTS))
    return rate, accel


class _Baseline:
    """What the baselines share: the hover input before the first step, the reference's
    differentiator (``_differentiator``) and the control applied (``_last``)."""

    def reset(self) -> None:
        """Hover input, no reference history."""
        self._last = hover_step(self.params, self._w_max)
        self._differentiator.reset()

    @property
    def last(self) -> ControlStep:
        """The control currently applied (the hover input before the first step)."""
        return self._last


@dataclass
class HoverLQR(_Baseline):
    """Fixed-gain LQR about hover: u = u_s(y_ref) - K (x - x_s(y_ref)).

    K solves the Riccati equation of BL1 at hover (x = 0, u1 = m g) once; the
    steady state (x_s, u_s) for a reference comes from the same F, once
    inverted. Same interface as the receding-horizon controller. The bench
    passes the tuned Q and R (:func:`quad_fmu.weights.tuned_weights`), which put
    its hover poles where the other controllers' are.

    Parameters
    ----------
    params : VehicleParams
    Q, R : arrays or scalars
        Weights as :class:`~quad_fmu.controller.RecedingHorizonController` takes them.
    rotor_limits : bool
        With rotor limits each rotor speed is clipped to [0, w_max] (as the
        receding-horizon controller without its limiter).
    w_max : float or (4,) array, optional
        Rotor-speed limits [rad/s]; ``params.max_rotor_speed`` if None.
    feedforward : bool
        The steady state follows the reference's velocity and acceleration, as the
        receding-horizon controller's feedforward: F [x_s; u_s] = [x_dot_des - e;
        y_ref] (default False: the reference's derivatives passed to :meth:`step`
        are ignored).
    delta : float
        Sampling period [s] (for the differences of the reference, with feedforward
        and no derivatives given).
    step_threshold : float
        Per-sample reference jump [m or rad] taken as a step by the differences.
    """

    params: VehicleParams = VCCA2015
    Q: np.ndarray | float = 1.0
    R: np.ndarray | float = 1.0
    rotor_limits: bool = False
    w_max: float | np.ndarray | None = None
    feedforward: bool = False
    delta: float = 0.01
    step_threshold: float = DEFAULT_STEP_THRESHOLD
    _last: ControlStep = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.Q = weight_matrix("Q", self.Q, N_STATES)
        self.R = weight_matrix("R", self.R, N_INPUTS)
        self._w_max = _checked_w_max(self.params, self.w_max)
        u0 = hover_input(self.params)
        A, B, e = bl1(hover_state(), u0, self.params)
        F = np.block([[A, B], [output_matrix(), np.zeros((N_OUTPUTS, N_INPUTS))]])
        self._F_inv = np.linalg.inv(F)
        self._e = e
        self.K = solve_care_schur(A, B, self.Q, self.R).K
        self._differentiator = ReferenceDifferentiator(self.delta, self.step_threshold)
        self.reset()

    def step(self, x: np.ndarray, y_ref: np.ndarray, rate: np.ndarray | None = None,
             accel: np.ndarray | None = None) -> ControlStep:
        """One control step; ``rate``, ``accel`` (4,) the reference's derivatives (used
        with ``feedforward`` only; differences of y_ref if None)."""
        x, y_ref = checked_measurement(x, y_ref)
        top = -self._e
        if self.feedforward:
            rate, accel = _reference_derivatives(self._differentiator, y_ref, rate, accel)
            top = top.copy()
            top[[S.x, S.y, S.z, S.psi]] += rate
            top[[S.x_dot, S.y_dot, S.z_dot, S.psi_dot]] += accel
        steady = self._F_inv @ np.concatenate((top, y_ref))
        x_s, u_s = steady[:N_STATES], steady[N_STATES:]
        self._last = limited_step(u_s - self.K @ (x - x_s), self.params, self._w_max,
                                  self.rotor_limits)
        return self._last


@dataclass(frozen=True)
class GeometricCommand:
    """What :meth:`SE3Control.command` computes, before any rotor limit.

    Attributes
    ----------
    u : (4,) array
        Thrust [N] and torques [N m] of eq. 5.
    force : (3,) array
        F_des, the desired force in the inertial frame [N].
    R_des : (3, 3) array
        Desired attitude (body to inertial).
    e_R, e_W : (3,) arrays
        Attitude error [rad] and body-rate error [rad/s].
    alpha : (3,) array
        Desired body angular acceleration [rad/s^2] of the attitude law.
    euler_accel : (3,) array
        The Euler-angle accelerations that give ``alpha`` [rad/s^2].
    """

    u: np.ndarray
    force: np.ndarray
    R_des: np.ndarray
    e_R: np.ndarray
    e_W: np.ndarray
    alpha: np.ndarray
    euler_accel: np.ndarray


class SE3Control(_Baseline):
    """Geometric tracking control on SE(3) (Lee, Leok, McClamroch, CDC 2010), for eq. 5.

    Every period, with p, v the position and velocity, R = Rz(psi) Ry(theta) Rx(phi)
    (:func:`rotation_matrix`; R e3 is eq. 5's thrust direction), the body rates
    Omega = W(phi, theta) eta_dot from the Euler rates eta_dot
    (:func:`euler_rate_matrix`), and the reference r, r_dot, r_ddot (position part
    of y_ref and of its derivatives) and psi_r, psi_r_dot, psi_r_ddot (yaw):

    1. Force: F_des = -Kx e_x - Kv e_v + m g e3 + m r_ddot, e_x = p - r,
       e_v = v - r_dot [N]; thrust u1 = F_des . R e3 [N].
    2. Desired attitude: b3_d = F_des / |F_des| (turned toward e3 onto the cone of
       half-angle ``tilt_max`` where it tilts more, so that a force pointing down, a
       braking climb, asks for no flip), c2 = (-sin psi_r, cos psi_r, 0),
       b1_d = c2 x b3_d / |c2 x b3_d|, b2_d = b3_d x b1_d, R_d = [b1_d b2_d b3_d]:
       the attitude whose ZYX yaw is psi_r (b1_d in the vertical plane of
       c1 = (cos psi_r, sin psi_r, 0), as the first column of Rz Ry Rx is). Lee's
       b2_d = b3_d x c1 / |b3_d x c1| (RotorPy's) puts b1_d in the plane of c1 and
       b3_d instead, whose ZYX yaw differs from psi_r to second order in the tilt
       when the vehicle tilts in roll and pitch at once (on the figure8 reference,
       yaw RMSE 9.3e-3 rad with Lee's, 1.8e-3 rad with this; after the take-off,
       1.0e-4 and 3.3e-6 rad); the output here is the ZYX yaw.
    3. Errors: e_R = vee(R_d' R - R' R_d) / 2 [rad]; e_W = Omega - R' R_d Omega_d
       [rad/s], with Omega_d = psi_r_dot R_d' e3 the desired frame's yaw rate about
       the inertial vertical (the tilt rate of R_d, which would need the
       reference's jerk, is not fed forward; RotorPy's SE3Control neither).
    4. Attitude law, per body axis i with J = diag(Ix, Iy, Iz):
       alpha = -J^-1 (kR e_R + kW e_W) - Omega x (R' R_d Omega_d)
       + R' R_d Omega_d_dot, Omega_d_dot = psi_r_ddot R_d' e3 (Lee's moment law
       divided by J, without its Omega x J Omega: this model has its own).
    5. To this model's inputs: the Euler accelerations that give alpha,
       eta_ddot = W^-1 (alpha - W_dot eta_dot), then the torques of eq. 5,
       u2 = Ix phi_ddot - (Iy - Iz) theta_dot psi_dot,
       u3 = Iy theta_ddot - (Iz - Ix) phi_dot psi_dot,
       u4 = Iz psi_ddot - (Ix - Iy) phi_dot theta_dot.

    Gains from the vehicle (m, Ix, Iy, Iz) and the design polynomials
    (:func:`design_polynomials`). Linearized at hover (R = I + hat(phi, theta,
    psi), W = I), x_ddot = g theta and the desired tilt is theta_d = F_x / (m g)
    = -(kx x + kv x_dot) / (m g); with Iy theta_ddot = -kR (theta - theta_d)
    - kW theta_dot the x chain has

        s^4 + (kW/Iy) s^3 + (kR/Iy) s^2 + (kR kv / (Iy m)) s + kR kx / (Iy m),

    the y chain the same with Ix (y_ddot = -g phi, phi_d = -F_y / (m g)), z
    s^2 + (kv_z/m) s + kx_z/m, yaw s^2 + (kW_z/Iz) s + kR_z/Iz. Equal to
    D_xy = s^4 + c3 s^3 + c2 s^2 + c1 s + c0, D_z = s^2 + 2 zeta_z w_z s + w_z^2,
    D_psi = s^2 + 2 zeta_psi w_psi s + w_psi^2 when

        kW = (Ix c3, Iy c3, Iz 2 zeta_psi w_psi)          [N m s/rad]
        kR = (Ix c2, Iy c2, Iz w_psi^2)                   [N m/rad]
        Kv = (m c1/c2, m c1/c2, m 2 zeta_z w_z)           [N s/m]
        Kx = (m c0/c2, m c0/c2, m w_z^2)                  [N/m]

    (attributes ``kW``, ``kR``, ``Kv``, ``Kx``, per body axis and per inertial axis).
    With the reference's derivatives, the error dynamics at hover are exactly these
    polynomials. A Crazyflie and the paper's vehicle get the same poles: the gains
    scale with m and I.

    Parameters
    ----------
    params : VehicleParams
        The controller's model of the vehicle (m, g, Ix, Iy, Iz; b, l, d for the
        rotor limits).
    delta : float
        Sampling period [s] (for the differences of the reference).
    rotor_limits : bool
        With rotor limits the command goes through the priority limiter
        :func:`~quad_fmu.rotor_map.desaturate` (thrust, then roll/pitch, then yaw),
        or, with ``limiter=False``, each rotor speed is clipped to [0, w_max].
    w_max : float or (4,) array, optional
        Rotor-speed limits [rad/s]; ``params.max_rotor_speed`` if None.
    limiter : bool
        See ``rotor_limits`` (default True, the multicopter mixers' priority).
    feedforward : bool
        Use the reference's velocity and acceleration (default True); False: they
        are taken as zero (r_dot = r_ddot = 0, psi_r_dot = psi_r_ddot = 0), the
        law on the position and attitude errors alone.
    tilt_max : float
        Largest tilt of b3_d from the vertical [rad] (default 0.5, the cascaded PID's;
        on the take-offs of the circle and figure8 references it gives lower RMSEs
        than 0.8, 1, 1.5 rad or no limit).
    step_threshold : float
        Per-sample reference jump [m or rad] the differences take as a step.
    **targets : float
        Design targets (:func:`design_targets`; default
        :data:`~quad_fmu.weights.TUNED_TARGETS`).
    """

    def __init__(self, params: VehicleParams = VCCA2015, delta: float = 0.01,
                 rotor_limits: bool = False, w_max: float | np.ndarray | None = None, *,
                 limiter: bool = True, feedforward: bool = True, tilt_max: float = 0.5,
                 step_threshold: float = DEFAULT_STEP_THRESHOLD, **targets: float) -> None:
        _checked_positive(delta=delta, tilt_max=tilt_max)
        if tilt_max > math.pi:
            raise ParameterError(f"tilt_max must be at most pi, got {tilt_max!r}")
        self.tilt_max = float(tilt_max)
        self.params, self.delta = params, float(delta)
        self.rotor_limits, self.limiter = bool(rotor_limits), bool(limiter)
        self.feedforward = bool(feedforward)
        self.w_max = w_max
        self._w_max = _checked_w_max(params, w_max)
        self.targets = design_targets(**targets)
        D = design_polynomials(**self.targets)
        _, c3, c2, c1, c0 = D["xy"]
        _, dz1, dz0 = D["z"]
        _, dp1, dp0 = D["psi"]
        m = params.m
        self._J = np.array((params.Ix, params.Iy, params.Iz))
        self.kW = self._J * np.array((c3, c3, dp1))
        self.kR = self._J * np.array((c2, c2, dp0))
        self.Kv = m * np.array((c1 / c2, c1 / c2, dz1))
        self.Kx = m * np.array((c0 / c2, c0 / c2, dz0))
        self._differentiator = ReferenceDifferentiator(self.delta, step_threshold)
        self.reset()

    def __repr__(self) -> str:
        return (f"SE3Control(params={self.params!r}, delta={self.delta!r}, "
                f"rotor_limits={self.rotor_limits!r}, w_max={self.w_max!r}, "
                f"limiter={self.limiter!r}, feedforward={self.feedforward!r}, "
                f"tilt_max={self.tilt_max!r}, targets={self.targets!r})")

    def step(self, x: np.ndarray, y_ref: np.ndarray, rate: np.ndarray | None = None,
             accel: np.ndarray | None = None) -> ControlStep:
        """One control step.

        Parameters
        ----------
        x : (12,) array
            Measured state.
        y_ref : (4,) array
            Reference (x, y, z, psi) [m, m, m, rad].
        rate, accel : (4,) arrays, optional
            The reference's velocity and acceleration; backward differences of the
            sampled reference if None.
        """
        x, y_ref = checked_measurement(x, y_ref)
        rate, accel = _reference_derivatives(self._differentiator, y_ref, rate, accel,
                                             self.feedforward)
        u = self.command(x, y_ref, rate, accel).u
        self._last = limited_step(u, self.params, self._w_max, self.rotor_limits,
                                  self.limiter)
        return self._last

    def _thrust_direction(self, force: np.ndarray) -> np.ndarray:
        """b3_d = F_des / |F_des|, turned toward e3 onto the cone of half-angle
        tilt_max where it tilts more (e3 if F_des points straight down or is 0)."""
        horizontal = math.hypot(force[0], force[1])
        if math.atan2(horizontal, force[2]) <= self.tilt_max:
            return force / math.sqrt(float(force @ force))
        if horizontal == 0.0:
            return _E3.copy()
        s = math.sin(self.tilt_max) / horizontal
        return np.array((s * force[0], s * force[1], math.cos(self.tilt_max)))

    def command(self, x: np.ndarray, y_ref: np.ndarray, rate: np.ndarray,
                accel: np.ndarray) -> GeometricCommand:
        """The control law for one state (class docstring), no rotor limits; changes
        nothing (the closed loop's linearization calls it)."""
        p = self.params
        phi, th, psi = x[S.phi], x[S.theta], x[S.psi]
        eta_dot = x[[S.phi_dot, S.theta_dot, S.psi_dot]]
        R = rotation_matrix(phi, th, psi)
        W = euler_rate_matrix(phi, th)
        omega = W @ eta_dot
        # 1. Force and thrust.
        e_x = x[_POSITION] - y_ref[:3]
        e_v = x[_VELOCITY] - rate[:3]
        force = -self.Kx * e_x - self.Kv * e_v + p.m * (p.g * _E3 + accel[:3])
        u1 = float(force @ R[:, 2])
        # 2. Desired attitude, its tilt at most tilt_max.
        b3 = self._thrust_direction(force)
        psi_r = y_ref[3]
        c1 = np.array((math.cos(psi_r), math.sin(psi_r), 0.0))
        c2 = np.array((-c1[1], c1[0], 0.0))
        b1 = np.cross(c2, b3)
        n1 = math.sqrt(float(b1 @ b1))
        if n1 < 1e-9:               # thrust along c2: Lee's construction from c1 instead
            b2 = np.cross(b3, c1)
            b2 /= math.sqrt(float(b2 @ b2))
            b1 = np.cross(b2, b3)
        else:
            b1 /= n1
            b2 = np.cross(b3, b1)
        R_des = np.column_stack((b1, b2, b3))
        # 3. Errors; the desired rates are the reference's yaw about the vertical.
        e_R = 0.5 * _vee(R_des.T @ R - R.T @ R_des)
        omega_d = R.T @ (_E3 * rate[3])          # R' R_d Omega_d, Omega_d = psi_r_dot R_d' e3
        omega_d_dot = R.T @ (_E3 * accel[3])
        e_W = omega - omega_d
        # 4. Attitude law.
        alpha = -(self.kR * e_R + self.kW * e_W) / self._J - np.cross(omega, omega_d) \
            + omega_d_dot
        # 5. Euler accelerations, then the torques of eq. 5.
        phid, thd, psid = eta_dot
        cph, sph = math.cos(phi), math.sin(phi)
        cth, sth = math.cos(th), math.sin(th)
        W_dot = np.array((
            (0.0, 0.0, -cth * thd),
            (0.0, -sph * phid, cph * cth * phid - sph * sth * thd),
            (0.0, -cph * phid, -sph * cth * phid - cph * sth * thd),
        ))
        euler_accel = np.linalg.solve(W, alpha - W_dot @ eta_dot)
        Ix, Iy, Iz = self._J
        u = np.array((u1,
                      Ix * euler_accel[0] - (Iy - Iz) * thd * psid,
                      Iy * euler_accel[1] - (Iz - Ix) * phid * psid,
                      Iz * euler_accel[2] - (Ix - Iy) * phid * thd))
        return GeometricCommand(u, force, R_des, e_R, e_W, alpha, euler_accel)


class CascadedPID(_Baseline):
    """Cascaded PID: position -> attitude -> Euler-angle rates -> torques, with feedforward.

    The controller an engineer would fly instead of the receding-horizon one.
    Same interface (``last``, ``step(x, y_ref, rate=None, accel=None)``,
    ``reset()``); ``rate``, ``accel`` the reference's velocity and acceleration
    (backward differences of the sampled reference if None). Every period:

    1. Position loop, PID per axis with feedforward:
       a_des = r_ddot + kp (r - p) + kd (r_dot - v) + ki xi, xi the integral of
       r - p [m s] (attribute ``integral``); the horizontal part limited to
       ``a_max`` [m/s^2], the vertical to [-0.8 g, 2 g].
    2. Thrust and attitude set points from a_des, the exact inversion of eq. 5
       for the current yaw: u1 = m (g + a_z) / (cos phi cos theta) with the
       measured angles (the cosine product bounded below by 0.5), and
       phi_des = asin(-a_y' / |a|), theta_des = atan2(a_x', g + a_z), with
       (a_x', a_y') the horizontal a_des rotated by -psi; both limited to
       ``tilt_max``.
    3. Attitude loop, P: rate command = k_att (angle_des - angle); for yaw,
       psi_r_dot + k_att_yaw (psi_r - psi) (not wrapped: the references are
       continuous), limited to ``yaw_rate_max``.
    4. Rate loop, P on the Euler-angle rates: torque = I k_rate (rate_cmd - rate)
       for roll and pitch, Iz (k_rate_yaw (rate_cmd - psi_dot) + psi_r_ddot) for yaw.

    The integrators stop while an output they feed is limited (anti-windup). With
    ``rotor_limits`` the command goes through :func:`desaturate` (thrust, then
    roll/pitch, then yaw priority), and all three integrators stop while it
    changes the command (the rotors do not give what a_des asks: on the Crazyflie's
    circle with its rotor limits and motor lag this brings the position RMSE after
    the first 3 s from 0.070 m to 0.020 m).

    Gains: from the design polynomials of the tuned weights
    (:func:`design_polynomials`), the same hover poles as the receding-horizon
    controller and :class:`SE3Control`, plus one real pole per position axis for
    its integrator, at -w_i with w_i = ``integral_ratio`` times that chain's outer
    frequency (w_xy for x and y, w_z for z). The default ratio 0.5 (w_i = 1.2 rad/s
    in x and y, 3.5 rad/s in z with the tuned targets) is the fastest of 0.25, 0.5,
    0.75, 1 that keeps the Crazyflie on the circle under its rotor limits; a
    faster integrator rejects a gust sooner, a slower one overshoots a step less
    (``bench/pid_tuning.py``). Linearized at hover
    (x_ddot = g theta, theta_des = a_x / g, theta_ddot = k_rate (k_att (theta_des -
    theta) - theta_dot)), the x chain with its integrator has

        s^5 + k_rate s^4 + K s^3 + K kd s^2 + K kp s + K ki,     K = k_rate k_att,

    (the y chain the same through roll), the z chain s^3 + kd s^2 + kp s + ki, the
    yaw chain s^2 + k_rate_yaw s + k_rate_yaw k_att_yaw. Set equal to
    P_xy = D_xy (s + w_i,xy) = s^5 + p4 s^4 + ... + p0, P_z = D_z (s + w_i,z)
    = s^3 + q2 s^2 + q1 s + q0 and D_psi:

        k_rate = p4, k_att = p3 / p4                       [1/s]
        kd = p2 / p3 [1/s], kp = p1 / p3 [1/s^2], ki = p0 / p3 [1/s^3]     (x, y)
        kd = q2, kp = q1, ki = q0                                          (z)
        k_rate_yaw = 2 zeta_psi w_psi, k_att_yaw = w_psi / (2 zeta_psi)    [1/s]

    The torques are I times these rates' gains, so the poles are the same on every
    vehicle. (They replace the grid search on vcca2015 that chose the gains before.)

    Parameters
    ----------
    params : VehicleParams
        The controller's model of the vehicle (m, g and the inertias are used).
    delta : float
        Sampling period [s] (for the integrators and the reference's differences).
    rotor_limits : bool
    w_max : float or (4,) array, optional
        Rotor-speed limits [rad/s]; ``params.max_rotor_speed`` if None.
    integral_ratio : float
        The integrator poles, w_i / w (see above).
    tilt_max : float
        Largest roll and pitch set point [rad] (0.5 rad, 29 degrees).
    a_max : float
        Largest horizontal acceleration command [m/s^2] (g tan(tilt_max) = 5.4 at
        the default tilt).
    yaw_rate_max : float
        Largest yaw-rate command [rad/s].
    feedforward : bool
        Use the reference's velocity and acceleration (default True); False: they
        are taken as zero, the PID on the errors alone.
    step_threshold : float
        Per-sample reference jump [m or rad] the differences take as a step.
    **targets : float
        Design targets (:func:`design_targets`; default
        :data:`~quad_fmu.weights.TUNED_TARGETS`).
    """

    def __init__(self, params: VehicleParams = VCCA2015, delta: float = 0.01,
                 rotor_limits: bool = False, w_max: float | np.ndarray | None = None, *,
                 integral_ratio: float = 0.5, tilt_max: float = 0.5, a_max: float = 5.0,
                 yaw_rate_max: float = 2.0, feedforward: bool = True,
                 step_threshold: float = DEFAULT_STEP_THRESHOLD, **targets: float) -> None:
        _checked_positive(delta=delta, integral_ratio=integral_ratio, tilt_max=tilt_max,
                          a_max=a_max, yaw_rate_max=yaw_rate_max)
        if tilt_max >= math.pi / 2:
            raise ParameterError(f"tilt_max must be below pi/2, got {tilt_max!r}")
        self.params, self.delta = params, float(delta)
        self.rotor_limits, self.feedforward = bool(rotor_limits), bool(feedforward)
        self.w_max = w_max
        self._w_max = _checked_w_max(params, w_max)
        self.integral_ratio = float(integral_ratio)
        self.tilt_max, self.a_max = float(tilt_max), float(a_max)
        self.yaw_rate_max = float(yaw_rate_max)
        self.targets = t = design_targets(**targets)
        D = design_polynomials(**t)
        _, p4, p3, p2, p1, p0 = np.convolve(D["xy"], (1.0, integral_ratio * t["w_xy"]))
        _, q2, q1, q0 = np.convolve(D["z"], (1.0, integral_ratio * t["w_z"]))
        self.k_rate, self.k_att = float(p4), float(p3 / p4)
        self.k_rate_yaw = 2.0 * t["zeta_psi"] * t["w_psi"]
        self.k_att_yaw = t["w_psi"] / (2.0 * t["zeta_psi"])
        self.kp = np.array((p1 / p3, p1 / p3, q1))
        self.kd = np.array((p2 / p3, p2 / p3, q2))
        self.ki = np.array((p0 / p3, p0 / p3, q0))
        self._differentiator = ReferenceDifferentiator(self.delta, step_threshold)
        self.reset()

    def __repr__(self) -> str:
        return (f"CascadedPID(params={self.params!r}, delta={self.delta!r}, "
                f"rotor_limits={self.rotor_limits!r}, w_max={self.w_max!r}, "
                f"integral_ratio={self.integral_ratio!r}, tilt_max={self.tilt_max!r}, "
                f"a_max={self.a_max!r}, yaw_rate_max={self.yaw_rate_max!r}, "
                f"feedforward={self.feedforward!r}, targets={self.targets!r})")

    def reset(self) -> None:
        """Hover input, integrators at zero, no reference history."""
        super().reset()
        self.integral = np.zeros(3)

    def step(self, x: np.ndarray, y_ref: np.ndarray, rate: np.ndarray | None = None,
             accel: np.ndarray | None = None) -> ControlStep:
        """One control step (arguments as :meth:`SE3Control.step`); the integrators
        advance by delta."""
        x, y_ref = checked_measurement(x, y_ref)
        rate, accel = _reference_derivatives(self._differentiator, y_ref, rate, accel,
                                             self.feedforward)
        u, err, limited = self._command(x, y_ref, rate, accel)
        p = self.params
        w, saturated = rotor_speeds_from_u(u, p, self._w_max)
        if saturated and self.rotor_limits:
            u = desaturate(u, p, self._w_max)
            w, _ = rotor_speeds_from_u(u, p, self._w_max)
            limited[:] = True            # the rotors do not give what a_des asks
        self.integral = np.where(limited, self.integral, self.integral + err * self.delta)
        self._last = ControlStep(u, w, Status.SATURATED if saturated else Status.OK)
        return self._last

    def command(self, x: np.ndarray, y_ref: np.ndarray, rate: np.ndarray,
                accel: np.ndarray) -> np.ndarray:
        """The control law (4,) for one state with the current ``integral``, no rotor
        limits; changes nothing (the closed loop's linearization calls it)."""
        return self._command(x, y_ref, rate, accel)[0]

    def _command(self, x, y_ref, rate, accel):
        """(u, position error r - p, which position outputs are limited)."""
        p = self.params
        err = y_ref[:3] - x[_POSITION]
        a = accel[:3] + self.kp * err + self.kd * (rate[:3] - x[_VELOCITY]) \
            + self.ki * self.integral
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
        yaw_rate = min(max(rate[3] + self.k_att_yaw * (y_ref[3] - psi), -self.yaw_rate_max),
                       self.yaw_rate_max)
        u = np.array((u1,
                      p.Ix * self.k_rate * (self.k_att * (phi_des - phi) - x[S.phi_dot]),
                      p.Iy * self.k_rate * (self.k_att * (th_des - th) - x[S.theta_dot]),
                      p.Iz * (self.k_rate_yaw * (yaw_rate - x[S.psi_dot]) + accel[3])))
        return u, err, limited
