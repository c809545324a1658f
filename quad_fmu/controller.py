"""The paper's receding-horizon controller (section 2.4), as a stateful object.

At every sampling instant t_k, :meth:`RecedingHorizonController.step`:

1. linearizes the model (BL1, BL2 or SDC) at (x_k, u_v), u_v the last control
   applied: A, B, e;
2. forms F = [[A, B], [C, 0]]; if F is singular or too badly conditioned, holds
   the last control (status ``SINGULAR_F_HELD``);
3. solves F [x_s; u_s] = [-e; y_d] for the steady state that holds y at y_d;
4. solves the Riccati equation for the stabilizing L (holds the last control
   with status ``RICCATI_FAILED_HELD`` if there is none);
5. returns u = u_s - R^-1 B' L (x_k - x_s) and the rotor speeds it needs.

Where the paper is silent or does not work as printed, the project's reading
(``docs/model-and-algorithm.md``): the controller starts from the hover
input, not u_v = 0 (with zero thrust F is singular); a singular F or a failed
Riccati solve holds the last control instead of looping; e is kept.

Additions beyond the paper (docs section 12), each off by default, and with all
of them off the controller is the paper's, operation for operation:

- ``feedforward``: the steady state follows the reference's velocity and
  acceleration, F [x_v; u_v] = [x_dot_des - e - d_hat; y_ref];
- ``observer_gain``: a disturbance observer d_hat that enters e; its prediction
  stands in for a held (repeated) measurement;
- ``integral_gain``: integral action on the output error (the alternative to
  the observer);
- ``thrust_floor``: the linearization thrust is at least this fraction of m g;
- ``limiter``: with rotor limits, a priority limiter (thrust, roll/pitch, yaw)
  instead of per-rotor clipping;
- ``governor``: with rotor limits, a reference governor that keeps the predicted
  rotor speeds in [0, w_max] (:mod:`quad_fmu.governor`);
- ``step_rate_x`` .. ``step_rate_psi``: without rotor limits, the reference's steps
  flown as smooth moves of their own pace (:mod:`quad_fmu.step_shaper`).
"""
from __future__ import annotations

import copy
import numbers
from dataclasses import dataclass, field
from functools import partial
from enum import IntEnum

import numpy as np
from scipy.linalg.lapack import dgecon, dgetrf, dgetrs

from .checks import all_finite, finite_vector, weight_matrix
from .dynamics import hover_input
from .rotor_map import (clipped_rotor_speeds, desaturate, mixer, rotor_speeds_from_u,
                        rotor_squares_map, u_from_rotor_speeds)
from .errors import InputError, ParameterError
from .governor import (GOVERNOR_POINTS_MAX, closed_loop_transition, largest_fraction,
                       predict_rotor_squares)
from .linear_models import MODELS, bl1, output_matrix
from .names import N_INPUTS, N_OUTPUTS, N_STATES, OUTPUT_STATES, REFERENCE_NAMES, STATE_NAMES
from .names import State as S
from .reference_rates import DEFAULT_STEP_THRESHOLD, ReferenceDifferentiator
from .step_shaper import STEP_RATE_NAMES, StepShaper
from .params import VCCA2015, VehicleParams
from .riccati import RiccatiError, RiccatiSolver


class Status(IntEnum):
    """Outcome of one control step (the controller FMU's ``status`` output)."""

    OK = 0
    SATURATED = 1            #: the command needs w^2 outside [0, w_max^2]
    SINGULAR_F_HELD = 2      #: F singular or ill-conditioned: last control held
    RICCATI_FAILED_HELD = 3  #: no stabilizing Riccati solution (or no finite control
                             #: from it): last control held


@dataclass(frozen=True)
class ControlStep:
    """What one step returns.

    Attributes
    ----------
    u : (4,) array
        Control to apply: thrust [N], torques [N m].
    w : (4,) array
        Rotor speeds [rad/s] that produce u (clipped to [0, w_max]).
    status : Status
    """

    u: np.ndarray
    w: np.ndarray
    status: Status


def hover_step(params: VehicleParams, w_max=None) -> ControlStep:
    """The hover input (m g, 0, 0, 0) as a step: what every controller outputs first."""
    u = hover_input(params)
    return ControlStep(u, rotor_speeds_from_u(u, params, w_max)[0], Status.OK)


def checked_measurement(x, y_ref) -> tuple[np.ndarray, np.ndarray]:
    """x (12,) and y_ref (4,) as float arrays; InputError naming a bad entry."""
    return (finite_vector("x", x, N_STATES, STATE_NAMES),
            finite_vector("y_ref", y_ref, N_OUTPUTS, REFERENCE_NAMES))


def limited_step(u: np.ndarray, params: VehicleParams, w_max, rotor_limits: bool,
                 limiter: bool = False) -> ControlStep:
    """The step for a computed u: its rotor speeds, and with rotor limits on, the u
    those clipped speeds produce (``limiter``: the priority limiter
    :func:`quad_fmu.rotor_map.desaturate` instead of clipping each rotor);
    SATURATED where the rotors cannot give u."""
    w, saturated = rotor_speeds_from_u(u, params, w_max)
    if saturated and rotor_limits:
        if limiter:
            u = desaturate(u, params, w_max)
            w, _ = rotor_speeds_from_u(u, params, w_max)
        else:
            u = u_from_rotor_speeds(w, params)
    return ControlStep(u, w, Status.SATURATED if saturated else Status.OK)


#: Rows of the rate states (x_dot, y_dot, z_dot, phi_dot, theta_dot, psi_dot): where
#: the disturbance observer estimates d_hat.
RATE_ROWS = np.array((S.x_dot, S.y_dot, S.z_dot, S.phi_dot, S.theta_dot, S.psi_dot))
#: The same rows as a slice (every second state from x_dot): a view, cheaper to index.
_RATE_SLICE = slice(S.x_dot, None, 2)
assert (np.arange(N_STATES)[_RATE_SLICE] == RATE_ROWS).all()
#: Relative difference of a step size from delta that :meth:`RecedingHorizonController.
#: check_step_size` accepts (a host's t_(k+1) - t_k is delta to rounding).
PERIOD_TOLERANCE = 1e-6

#: The rates of the outputs x, y, z, psi: where x_dot_des holds the reference's
#: acceleration (its velocity goes in the output rows).
OUTPUT_RATE_ROWS = np.array((S.x_dot, S.y_dot, S.z_dot, S.psi_dot))
_OUTPUT_ROWS = np.array(OUTPUT_STATES)


@dataclass
class Diagnostics:
    """Numbers from the last step and counts since construction or reset.

    ``cond_F`` is LAPACK's estimate of the 1-norm condition number of F (inf
    where F is exactly singular); ``riccati_residual`` the relative residual of
    the Riccati equation (:func:`quad_fmu.riccati.relative_residual`).
    """

    cond_F: float = float("nan")
    riccati_residual: float = float("nan")
    worst_riccati_residual: float = 0.0
    steps: int = 0
    saturated: int = 0
    singular_F: int = 0
    riccati_failed: int = 0

    @property
    def held(self) -> int:
        """Steps whose control was held (singular F or failed Riccati)."""
        return self.singular_F + self.riccati_failed


@dataclass
class RecedingHorizonController:
    """Infinite-horizon receding-horizon controller for the quadrotor.

    Parameters
    ----------
    params : VehicleParams
        The controller's model of the vehicle (may differ from the plant's).
    model : {"BL1", "BL2", "SDC"}
    Q : (12, 12) array, (12,) diagonal or scalar; symmetric positive definite
        State weight (the paper: I12).
    R : (4, 4) array, (4,) diagonal or scalar; symmetric positive definite
        Input weight (the paper: I4).
    rotor_limits : bool
        False (the paper's case): u is sent as computed. True: u is clipped to
        what rotors in [0, w_max] produce, and the next linearization is at the
        clipped u.
    w_max : float or (4,) array, optional
        Rotor-speed limits [rad/s]; ``params.max_rotor_speed`` if None (resolved
        from ``params`` at construction, so ``dataclasses.replace`` with other
        parameters gets their limit).
    literal : bool
        BL1 only: drop the affine term e, as the paper prints BL1.
    cond_max : float
        F with an estimated 1-norm condition number above this counts as singular.
    warm_start : bool
        Warm-started Newton-Kleinman Riccati solves (False: Schur from scratch
        every step; same result to rounding, slower).
    delta : float
        Sampling period [s]; used by the additions below only.
    feedforward : bool
        Reference feedforward (default False, the paper): the steady state solves

            F [x_v; u_v] = [x_dot_des - e - d_hat; y_ref],

        x_dot_des holding the reference's velocity in the rows x, y, z, psi and
        its acceleration in x_dot, y_dot, z_dot, psi_dot (zero elsewhere), so
        the steady state moves with the reference. The derivatives are the ones
        passed to :meth:`step`, else backward differences of the sampled
        reference (:class:`~quad_fmu.reference_rates.ReferenceDifferentiator`).
    step_threshold : float
        Per-sample reference jump [m or rad] the differentiator takes as a step.
    observer_gain : float
        Disturbance-observer gain k in [0, 1] (default 0: off). Each step

            d_hat <- d_hat + k (x_k - x_hat_k)[rate rows] / delta,

        x_hat_k the previous step's linear model (with d_hat) integrated over
        delta from x_(k-1) with the control applied over that period (second-order
        Taylor); d_hat is added to e in the steady state and the prediction. A
        measurement equal to the previous one in all twelve states, to the bit, is
        a held sample (a sensor that dropped out), not a measurement: the
        controller takes x_hat_k in its place (dead reckoning) and d_hat does not
        move.
    integral_gain : float
        Integral action [1/s] (default 0: off), the alternative to the observer:
        xi <- xi + integral_gain delta (y_ref - C x_k), and the steady state holds
        C x_s = y_ref + xi.
    computation_delay : bool
        The control applied over [t_k, t_(k+1)) is the previous output (True, the
        jacobi master: the paper's Fig. 2) or the one computed at t_k (False,
        gauss-seidel). Used by the observer's prediction only.
    tau_motor : float
        With rotor limits and the observer: the controller's model of the motors'
        time constant [s] (default 0: the rotors follow the command at once). The
        plant's motors (:class:`~quad_fmu.plant.Actuator`) lag the commanded rotor
        speeds, dw/dt = (w_cmd - w) / tau; the controller runs the same model on the
        speeds it commands (w_hat), and the observer's prediction applies the mean
        over the period of what the lagged rotors produce instead of the command.
        Without it the observer takes the lag for a disturbance, and with a slow
        motor (72 ms on a Crazyflie) its estimate feeds the lag back and loses the
        vehicle.
    thrust_floor : float
        Fraction of m g (default 0): the model is linearized at
        u_v = (max(u1_v, thrust_floor m g), u2_v, u3_v, u4_v). A clipped zero
        thrust otherwise gives a singular F and the loop falls.
    limiter : bool
        With rotor limits: replace per-rotor clipping by the priority limiter
        :func:`quad_fmu.rotor_map.desaturate` (thrust, then roll/pitch, then yaw).
    governor : bool
        With rotor limits: reference governor (:mod:`quad_fmu.governor`): the
        reference given to the steady state moves toward y_ref by the largest
        fraction kappa in [0, 1] for which the predicted linear closed loop keeps
        every w_i^2 in [0, w_max^2] over ``governor_horizon`` [s]
        (``governor_points`` samples). Without rotor limits the rotors have no
        envelope to keep, and the reference is passed on as it is (as the limiter
        acts only with rotor limits).
    step_rate_x, step_rate_y, step_rate_z, step_rate_psi : float
        Without rotor limits: step shaping (:mod:`quad_fmu.step_shaper`; default
        0: off). A jump of that output's reference larger than ``step_threshold``
        is flown as the step response of four first-order lags of this rate
        [1/s], its velocity and acceleration going to the feedforward. With rotor
        limits the governor moves the reference instead, by what the rotors allow,
        and the steps pass unshaped.
    """

    params: VehicleParams = VCCA2015
    model: str = "BL1"
    Q: np.ndarray | float = 1.0
    R: np.ndarray | float = 1.0
    rotor_limits: bool = False
    w_max: float | np.ndarray | None = None
    literal: bool = False
    cond_max: float = 1e12
    warm_start: bool = True
    delta: float = 0.01
    feedforward: bool = False
    step_threshold: float = DEFAULT_STEP_THRESHOLD
    observer_gain: float = 0.0
    integral_gain: float = 0.0
    computation_delay: bool = True
    tau_motor: float = 0.0
    thrust_floor: float = 0.0
    limiter: bool = False
    governor: bool = False
    governor_horizon: float = 1.0
    governor_points: int = 20
    step_rate_x: float = 0.0
    step_rate_y: float = 0.0
    step_rate_z: float = 0.0
    step_rate_psi: float = 0.0
    diagnostics: Diagnostics = field(init=False)

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ParameterError(f"model must be one of {', '.join(MODELS)}, got {self.model!r}")
        if self.literal and self.model != "BL1":
            raise ParameterError("literal applies to model BL1 only")
        self.Q = weight_matrix("Q", self.Q, N_STATES)
        self.R = weight_matrix("R", self.R, N_INPUTS)
        w_max = np.asarray(self.params.max_rotor_speed if self.w_max is None else self.w_max,
                           dtype=float)
        if w_max.shape not in ((), (N_INPUTS,)) or not np.all(np.isfinite(w_max)) \
                or np.any(w_max <= 0):
            raise ParameterError(f"w_max must be positive and finite, got {self.w_max!r}")
        self._w_max = w_max
        if not np.isfinite(self.cond_max) or self.cond_max <= 1:
            raise ParameterError(f"cond_max must be finite and > 1, got {self.cond_max!r}")
        self._linearize = (partial(bl1, literal=True) if self.literal
                           else MODELS[self.model])
        self._C = output_matrix()
        self._F = np.zeros((N_STATES + N_OUTPUTS, N_STATES + N_INPUTS))
        self._F[N_STATES:, :N_STATES] = self._C
        self._rhs = np.zeros(N_STATES + N_OUTPUTS)
        self._rhs2 = np.zeros((N_STATES + N_OUTPUTS, 2))   # the governor's two columns
        self._riccati = RiccatiSolver(self.Q, self.R, warm_start=self.warm_start)
        for name in ("delta", "governor_horizon"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ParameterError(f"{name} must be positive and finite, got {v!r}")
        if not 0.0 <= self.observer_gain <= 1.0:
            raise ParameterError(f"observer_gain must be in [0, 1], got {self.observer_gain!r}")
        if not (np.isfinite(self.integral_gain) and self.integral_gain >= 0.0):
            raise ParameterError(f"integral_gain must be >= 0, got {self.integral_gain!r}")
        if not (np.isfinite(self.tau_motor) and self.tau_motor >= 0.0):
            raise ParameterError(f"tau_motor must be finite and >= 0, got {self.tau_motor!r}")
        if not 0.0 <= self.thrust_floor <= 1.0:
            raise ParameterError(f"thrust_floor must be in [0, 1], got {self.thrust_floor!r}")
        points = self.governor_points
        if isinstance(points, bool) or not isinstance(points, numbers.Real) \
                or not float(points).is_integer():
            raise ParameterError(f"governor_points must be an integer, got {points!r}")
        if not 1 <= int(points) <= GOVERNOR_POINTS_MAX:
            raise ParameterError(f"governor_points must be in [1, {GOVERNOR_POINTS_MAX}], "
                                 f"got {self.governor_points!r}")
        self._differentiator = ReferenceDifferentiator(self.delta, self.step_threshold)
        self._shaper = StepShaper(self.delta, self.step_rates, self.step_threshold)
        self._M_inv = rotor_squares_map(self.params)
        self._M = mixer(self.params)
        self._top = np.square(self._w_max) * np.ones(N_INPUTS)
        self.reset()

    def reset(self) -> None:
        """Back to the initial state: hover input, no warm start, zero counts."""
        self._last = hover_step(self.params, self._w_max)
        self._riccati.reset()
        self.diagnostics = Diagnostics()
        self._differentiator.reset()
        self._shaper.reset()
        self.d_hat = np.zeros(N_STATES)          # disturbance estimate (rate rows)
        self._prediction = None                  # x_hat_(k+1) from this step's model
        self._measured = None                    # the last measurement (observer on)
        self.xi = np.zeros(N_OUTPUTS)            # integral-action state
        self.r_c = None                          # the governor's reference
        self.kappa = 1.0                         # the governor's last fraction
        self.w_hat = self._last.w.copy()         # the motors' speeds (tau_motor)

    @property
    def governs(self) -> bool:
        """True if the reference governor acts: it is on and the rotors are limited."""
        return bool(self.governor and self.rotor_limits)

    @property
    def additions(self) -> bool:
        """True if some addition beyond the paper is on."""
        return bool(self.feedforward or self.observer_gain > 0 or self.integral_gain > 0
                    or self.thrust_floor > 0 or self.governor or self.shapes)

    @property
    def step_rates(self) -> tuple[float, float, float, float]:
        """The step shaper's rates (x, y, z, psi) [1/s]."""
        return tuple(getattr(self, name) for name in STEP_RATE_NAMES)

    @property
    def shapes(self) -> bool:
        """True if the step shaper acts: some step rate > 0 (and no rotor limits)."""
        return bool(self._shaper.shapes and not self.rotor_limits)

    def period_users(self, differences: bool = True) -> tuple[str, ...]:
        """The additions switched on that take the steps to come every ``delta``
        seconds: the feedforward's backward differences (``differences``: the
        reference's derivatives are not passed to :meth:`step`), the observer's
        one-step prediction, integral action, the step shaper's lags. The paper's
        controller and the other additions do not depend on the period."""
        users = []                      # (called every doStep of the controller FMU)
        if self.feedforward and differences:
            users.append("feedforward")
        if self.observer_gain > 0.0:
            users.append("observer_gain")
        if self.integral_gain > 0.0:
            users.append("integral_gain")
        if self.shapes:
            users += [name for name, rate in zip(STEP_RATE_NAMES, self.step_rates) if rate > 0.0]
        return tuple(users)

    def check_step_size(self, h: float, differences: bool = True) -> None:
        """Raise InputError if steps of h seconds break what :meth:`period_users`
        assume: h must equal ``delta`` (to a relative 1e-6) where one is on."""
        users = self.period_users(differences)
        if users and not abs(h - self.delta) <= PERIOD_TOLERANCE * self.delta:
            raise InputError(
                f"communication step size {h!r} s differs from delta = {self.delta!r} s, "
                f"the sampling period that {', '.join(users)} assume; set the parameter "
                "delta to the communication step")

    @property
    def last(self) -> ControlStep:
        """The control currently applied (the hover input before the first step)."""
        return self._last

    @property
    def newton_steps(self) -> int:
        """Newton-Kleinman iterations since construction or reset."""
        return self._riccati.newton_steps

    @property
    def schur_fallbacks(self) -> int:
        """Riccati solves where Newton failed and the Schur method took over."""
        return self._riccati.schur_fallbacks

    def get_state(self) -> dict:
        """A deep copy of the complete internal state (for FMU get/set state)."""
        return {"last": self._last, "diagnostics": copy.copy(self.diagnostics),
                "riccati": self._riccati.get_state(),
                "additions": (self._differentiator.get_state(), self.d_hat.copy(),
                              None if self._prediction is None else self._prediction.copy(),
                              self.xi.copy(), None if self.r_c is None else self.r_c.copy(),
                              self.kappa,
                              None if self._measured is None else self._measured.copy(),
                              self._shaper.get_state()),
                "motors": self.w_hat.copy()}

    def set_state(self, state: dict) -> None:
        """Restore a state returned by :meth:`get_state`."""
        self._last = state["last"]
        self.diagnostics = copy.copy(state["diagnostics"])
        self._riccati.set_state(state["riccati"])
        if "additions" in state:
            diff, d_hat, pred, xi, r_c, kappa, measured, shaper = state["additions"]
            self._differentiator.set_state(diff)
            self.d_hat = d_hat.copy()
            self._prediction = None if pred is None else pred.copy()
            self.xi = xi.copy()
            self.r_c = None if r_c is None else r_c.copy()
            self.kappa = kappa
            self._measured = None if measured is None else measured.copy()
            self._shaper.set_state(shaper)
        if "motors" in state:
            self.w_hat = state["motors"].copy()

    def step(self, x: np.ndarray, y_ref: np.ndarray, y_ref_rate: np.ndarray | None = None,
             y_ref_accel: np.ndarray | None = None) -> ControlStep:
        """One control step from the measured state and the output reference.

        Parameters
        ----------
        x : (12,) array
            Measured state x_k.
        y_ref : (4,) array
            Reference (x, y, z, psi) [m, m, m, rad].
        y_ref_rate, y_ref_accel : (4,) arrays, optional
            The reference's velocity and acceleration, where the host has them
            (feedforward only); backward differences of y_ref if None.

        Returns
        -------
        ControlStep
            Never raises for a numerical reason: where F is singular or no
            stabilizing Riccati solution exists, the last control is held and the
            status says so.

        Raises
        ------
        InputError
            If x or y_ref is not finite or has the wrong shape.
        """
        x, y_ref = checked_measurement(x, y_ref)
        if self.additions:
            return self._step_extended(x, y_ref, y_ref_rate, y_ref_accel)
        d = self.diagnostics
        d.steps += 1
        u_v = self._last.u
        A, B, e = self._linearize(x, u_v, self.params)
        lu, piv = self._factor_F(A, B)
        if lu is None:
            return self._hold(Status.SINGULAR_F_HELD)
        rhs = self._rhs
        np.negative(e, out=rhs[:N_STATES])
        rhs[N_STATES:] = y_ref
        steady, _ = dgetrs(lu, piv, rhs)
        if not all_finite(steady):      # e overflowed: no usable steady state
            d.singular_F += 1
            return self._hold(Status.SINGULAR_F_HELD)
        x_s, u_s = steady[:N_STATES], steady[N_STATES:]
        sol = self._solve_riccati(A, B)
        if sol is None:
            return self._hold(Status.RICCATI_FAILED_HELD)
        step = self._control(u_s - sol.K.dot(x - x_s))      # ndarray.dot: @, called faster
        if step is None:
            return self._hold(Status.RICCATI_FAILED_HELD)
        self._last = step
        return step

    def _control(self, u: np.ndarray) -> ControlStep | None:
        """The rotor command of the control u (limited as the rotors and the limiter
        require), counted if saturated; None, counted as a failed step, where u or its
        rotor speeds overflowed (far from hover)."""
        step = self._limited_step(u) if all_finite(u) else None
        if step is None or not all_finite(step.w):
            self.diagnostics.riccati_failed += 1
            return None
        if step.status is Status.SATURATED:
            self.diagnostics.saturated += 1
        return step

    def _step_extended(self, x, y_ref, y_ref_rate, y_ref_accel) -> ControlStep:
        """:meth:`step` with the additions (class docstring); the same steps 1-6."""
        self.diagnostics.steps += 1
        y_ref, rate, accel = self._moving_reference(y_ref, y_ref_rate, y_ref_accel)
        x = self._observe(x, y_ref)
        A, B, e = self._extended_model(x)
        lu, piv = self._factor_F(A, B)
        if lu is None:
            return self._hold(Status.SINGULAR_F_HELD)
        top = -e
        if self.feedforward:
            top[_OUTPUT_ROWS] += rate
            top[OUTPUT_RATE_ROWS] += accel
        steady, change, gap, r_c = self._steady_states(lu, piv, top, x, y_ref + self.xi)
        if not all_finite(steady):
            self.diagnostics.singular_F += 1
            return self._hold(Status.SINGULAR_F_HELD)
        sol = self._solve_riccati(A, B)
        if sol is None:
            return self._hold(Status.RICCATI_FAILED_HELD)
        K = sol.K
        if self.governs:
            steady = self._govern(A, B, K, x, steady, change, gap, r_c)
        x_s, u_s = steady[:N_STATES], steady[N_STATES:]
        step = self._control(u_s - K.dot(x - x_s))
        if step is None:
            return self._hold(Status.RICCATI_FAILED_HELD)
        if self.observer_gain > 0.0:
            self._predict(A, B, e, x, step)
        self._last = step
        return step

    def _moving_reference(self, y_ref, y_ref_rate, y_ref_accel):
        """(y_ref, rate, accel): the reference the steady state holds and, with the
        feedforward, its velocity and acceleration (the host's, else backward
        differences; None without the feedforward), steps shaped by the shaper."""
        rate = accel = None
        if self.feedforward:
            rate, accel = self._differentiator.update(y_ref)
            if y_ref_rate is not None:
                rate = finite_vector("y_ref_rate", y_ref_rate, N_OUTPUTS)
                accel = (np.zeros(N_OUTPUTS) if y_ref_accel is None
                         else finite_vector("y_ref_accel", y_ref_accel, N_OUTPUTS))
        if self.shapes:
            offset, offset_rate, offset_accel = self._shaper.update(y_ref)
            y_ref = y_ref - offset
            if self.feedforward:
                rate = rate - offset_rate
                accel = accel - offset_accel
        return y_ref, rate, accel

    def _observe(self, x: np.ndarray, y_ref: np.ndarray) -> np.ndarray:
        """The state the step works from, and the observer's and the integrator's
        updates. Disturbance observer: the innovation of the last step's prediction
        moves d_hat; a held measurement (equal to the last one to the bit) is
        replaced by the prediction. Integral action integrates the output error."""
        if self.observer_gain > 0.0:
            held = self._prediction is not None and np.array_equal(x, self._measured)
            self._measured = x.copy()
            if held:
                x = self._prediction
            elif self._prediction is not None:
                self.d_hat[_RATE_SLICE] += (self.observer_gain / self.delta) * (
                    x[_RATE_SLICE] - self._prediction[_RATE_SLICE])
        self._prediction = None
        if self.integral_gain > 0.0:
            self.xi += self.integral_gain * self.delta * (y_ref - x[_OUTPUT_ROWS])
        return x

    def _extended_model(self, x: np.ndarray):
        """(A, B, e) of the linear model around x and the last control (its thrust
        raised to the thrust floor), with the disturbance estimate in e."""
        p = self.params
        u_v = self._last.u
        if self.thrust_floor > 0.0 and u_v[0] < self.thrust_floor * p.m * p.g:
            u_v = u_v.copy()
            u_v[0] = self.thrust_floor * p.m * p.g
        A, B, e = self._linearize(x, u_v, p)
        return A, B, e + self.d_hat

    def _steady_states(self, lu, piv, top, x, target):
        """(steady, change, gap, r_c): F's steady state for the right-hand side
        (top, r), with r the target, or, when the governor acts, its reference r_c
        (the vehicle's outputs at the first step), with the change of the steady state
        per unit move toward the target (gap = target - r_c) as a second column."""
        if not self.governs:
            rhs = self._rhs
            rhs[:N_STATES] = top
            rhs[N_STATES:] = target
            steady, _ = dgetrs(lu, piv, rhs)
            return steady, None, None, None
        r_c = x[_OUTPUT_ROWS] + self.xi if self.r_c is None else self.r_c
        rhs = self._rhs2
        rhs[:N_STATES, 0] = top
        rhs[N_STATES:, 0] = r_c
        gap = target - r_c
        rhs[N_STATES:, 1] = gap
        sol2, _ = dgetrs(lu, piv, rhs)
        return sol2[:, 0], sol2[:, 1:], gap, r_c

    def _govern(self, A, B, K, x, steady, change, gap, r_c) -> np.ndarray:
        """The reference governor: the largest fraction kappa of the move toward the
        target whose predicted rotor squares stay in the envelope; moves r_c and
        returns the steady state of r_c + kappa gap."""
        # r_c already at the reference (gap = 0): the change is 0, so b = 0, and
        # largest_fraction returns 1 whatever a is; the prediction is skipped.
        kappa = 1.0
        if gap.any():
            n = int(self.governor_points)
            Phi = closed_loop_transition(A, B, K, self.governor_horizon / n)
            x_s0, u_s0 = steady[:N_STATES], steady[N_STATES:]
            X, U = change[:N_STATES], change[N_STATES:]
            a, b = predict_rotor_squares(Phi, K, self._M_inv, x - x_s0, u_s0, X, U, n)
            kappa = largest_fraction(a, b[0], self._top)      # one common kappa
        self.kappa = kappa
        self.r_c = r_c + kappa * gap
        return steady + kappa * change[:, 0]

    def _predict(self, A, B, e, x, step: ControlStep) -> None:
        """The observer's x_hat_(k+1): this model over delta with the control the
        plant gets (the last one with a computation delay; through the motors' lag)."""
        applied = self._last if self.computation_delay else step
        u_applied = self._lagged_input(applied.w) if self.lags else applied.u
        fx = A.dot(x) + B.dot(u_applied) + e
        self._prediction = x + self.delta * fx + (0.5 * self.delta ** 2) * A.dot(fx)

    @property
    def lags(self) -> bool:
        """True if the observer's prediction runs the motor model (tau_motor > 0,
        rotor limits on: the plant's motors lag only with rotor limits)."""
        return bool(self.tau_motor > 0.0 and self.rotor_limits)

    def _lagged_input(self, w_cmd: np.ndarray) -> np.ndarray:
        """The mean over one period of the input that rotors lagging toward w_cmd
        from w_hat produce, and w_hat moved to the period's end.

        With w(s) = w_cmd + D exp(-s / tau), D = w_hat - w_cmd, the mean of w^2 over
        [0, delta] is w_cmd^2 + 2 w_cmd D c1 + D^2 c2, c1 = tau (1 - a) / delta,
        c2 = tau (1 - a^2) / (2 delta), a = exp(-delta / tau).
        """
        a = np.exp(-self.delta / self.tau_motor)
        c1 = self.tau_motor * (1.0 - a) / self.delta
        c2 = self.tau_motor * (1.0 - a * a) / (2.0 * self.delta)
        D = self.w_hat - w_cmd
        mean_square = w_cmd * w_cmd + 2.0 * c1 * w_cmd * D + c2 * D * D
        self.w_hat = w_cmd + a * D
        return self._M.dot(mean_square)

    def _solve_riccati(self, A: np.ndarray, B: np.ndarray):
        """The stabilizing Riccati solution for (A, B), its residual recorded; None (a
        failed solve, counted) if there is none."""
        d = self.diagnostics
        try:
            sol = self._riccati.solve(A, B)
        except RiccatiError:
            d.riccati_failed += 1
            d.riccati_residual = float("nan")
            return None
        d.riccati_residual = sol.residual
        d.worst_riccati_residual = max(d.worst_riccati_residual, sol.residual)
        return sol

    def _factor_F(self, A: np.ndarray, B: np.ndarray):
        """LU of F = [[A, B], [C, 0]] and its pivots; (None, None) where F is singular or
        its estimated 1-norm condition number exceeds cond_max (counted as singular)."""
        d = self.diagnostics
        F = self._F
        F[:N_STATES, :N_STATES] = A
        F[:N_STATES, N_STATES:] = B
        lu, piv, info = dgetrf(F)
        if info == 0:
            rcond, _ = dgecon(lu, np.abs(F).sum(axis=0).max(), norm="1")
            d.cond_F = 1.0 / rcond if rcond > 0.0 else float("inf")
        else:
            d.cond_F = float("inf")
        if not d.cond_F <= self.cond_max:      # also catches inf and nan
            d.singular_F += 1
            return None, None
        return lu, piv

    def _limited_step(self, u: np.ndarray) -> ControlStep:
        """:func:`limited_step` for this controller, with its rotor map and limits at hand."""
        w, saturated = clipped_rotor_speeds(self._M_inv.dot(u), self._top)
        if saturated and self.rotor_limits:        # the limits change u
            return limited_step(u, self.params, self._w_max, True, self.limiter)
        return ControlStep(u, w, Status.SATURATED if saturated else Status.OK)

    def _hold(self, status: Status) -> ControlStep:
        if self.lags:                   # the motors move on over the held period
            self._lagged_input(self._last.w)
        self._last = ControlStep(self._last.u, self._last.w, status)
        return self._last
