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
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
from functools import partial
from enum import IntEnum

import numpy as np
from scipy.linalg.lapack import dgecon, dgetrf, dgetrs

from .checks import finite_vector, weight_matrix
from .dynamics import hover_input
from .rotor_map import rotor_speeds_from_u, u_from_rotor_speeds
from .errors import ParameterError
from .linear_models import MODELS, bl1, output_matrix
from .names import N_INPUTS, N_OUTPUTS, N_STATES, REFERENCE_NAMES, STATE_NAMES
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


def limited_step(u: np.ndarray, params: VehicleParams, w_max, rotor_limits: bool) -> ControlStep:
    """The step for a computed u: its rotor speeds, and with rotor limits on, the u
    those clipped speeds produce; SATURATED where the rotors cannot give u."""
    w, saturated = rotor_speeds_from_u(u, params, w_max)
    if saturated and rotor_limits:
        u = u_from_rotor_speeds(w, params)
    return ControlStep(u, w, Status.SATURATED if saturated else Status.OK)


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
        self._riccati = RiccatiSolver(self.Q, self.R, warm_start=self.warm_start)
        self.reset()

    def reset(self) -> None:
        """Back to the initial state: hover input, no warm start, zero counts."""
        self._last = hover_step(self.params, self._w_max)
        self._riccati.reset()
        self.diagnostics = Diagnostics()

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
                "riccati": self._riccati.get_state()}

    def set_state(self, state: dict) -> None:
        """Restore a state returned by :meth:`get_state`."""
        self._last = state["last"]
        self.diagnostics = copy.copy(state["diagnostics"])
        self._riccati.set_state(state["riccati"])

    def step(self, x: np.ndarray, y_ref: np.ndarray) -> ControlStep:
        """One control step from the measured state and the output reference.

        Parameters
        ----------
        x : (12,) array
            Measured state x_k.
        y_ref : (4,) array
            Reference (x, y, z, psi) [m, m, m, rad].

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
        d = self.diagnostics
        d.steps += 1
        u_v = self._last.u
        A, B, e = self._linearize(x, u_v, self.params)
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
            return self._hold(Status.SINGULAR_F_HELD)
        rhs = self._rhs
        rhs[:N_STATES] = -e
        rhs[N_STATES:] = y_ref
        steady, _ = dgetrs(lu, piv, rhs)
        if not np.isfinite(steady).all():      # e overflowed: no usable steady state
            d.singular_F += 1
            return self._hold(Status.SINGULAR_F_HELD)
        x_s, u_s = steady[:N_STATES], steady[N_STATES:]
        try:
            sol = self._riccati.solve(A, B)
        except RiccatiError:
            d.riccati_failed += 1
            d.riccati_residual = float("nan")
            return self._hold(Status.RICCATI_FAILED_HELD)
        d.riccati_residual = sol.residual
        d.worst_riccati_residual = max(d.worst_riccati_residual, sol.residual)
        u = u_s - sol.K @ (x - x_s)
        step = limited_step(u, self.params, self._w_max, self.rotor_limits) \
            if np.isfinite(u).all() else None
        if step is None or not np.isfinite(step.w).all():   # overflowed far from hover
            d.riccati_failed += 1
            return self._hold(Status.RICCATI_FAILED_HELD)
        if step.status is Status.SATURATED:
            d.saturated += 1
        self._last = step
        return step

    def _hold(self, status: Status) -> ControlStep:
        self._last = ControlStep(self._last.u, self._last.w, status)
        return self._last
