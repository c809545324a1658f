"""The simulated vehicle: actuator model plus eq. 5 integrated with the input held.

:class:`Actuator` turns a commanded u into the u the airframe feels:

- ideal (``rotor_limits=False``, the paper's case): u as commanded;
- rotor limits: u mapped to w^2 (eq. 4), clipped to [0, w_max^2], optionally
  lagged by a first-order motor model of time constant ``tau_motor``
  (dw/dt = (w_cmd - w) / tau, solved exactly over a held command), mapped back.

:class:`Plant` integrates eq. 5 over a communication step h with the command
held (zero-order hold), by classical Runge-Kutta 4 with ceil(h / max_step)
equal inner steps. It accepts any h >= 0 that needs at most MAX_INNER_STEPS
inner steps (500 s at the default max_step).
"""
from __future__ import annotations

import math

import numpy as np

from .checks import finite_vector
from .dynamics import hover_input, rates
from .rotor_map import mixer, rotor_squares_map
from .errors import InputError, ParameterError
from .names import FORCE_NAMES, INPUT_NAMES, N_INPUTS, N_STATES, STATE_NAMES
from .params import VCCA2015, VehicleParams

#: Default largest inner integration step [s]; see tests for its accuracy.
DEFAULT_MAX_STEP = 0.005
#: A communication step needing more inner steps than this is refused (it would
#: keep the host waiting for minutes).
MAX_INNER_STEPS = 100_000


class Actuator:
    """Maps a commanded u to the applied u, with optional rotor limits and lag.

    Parameters
    ----------
    params : VehicleParams
    rotor_limits : bool
    tau_motor : float
        Motor time constant [s]; 0 means no lag. Used with rotor limits only.
    w_max : float or (4,) array, optional
        Per-rotor speed limit [rad/s]; ``params.max_rotor_speed`` if None.
    """

    def __init__(self, params: VehicleParams = VCCA2015, *, rotor_limits: bool = False,
                 tau_motor: float = 0.0, w_max: float | np.ndarray | None = None) -> None:
        if not (math.isfinite(tau_motor) and tau_motor >= 0.0):
            raise ParameterError(f"tau_motor must be finite and >= 0, got {tau_motor!r}")
        w_max = params.max_rotor_speed if w_max is None else w_max
        w_max_arr = np.asarray(w_max, dtype=float) * np.ones(N_INPUTS)
        if not np.all(np.isfinite(w_max_arr)) or np.any(w_max_arr <= 0.0):
            raise ParameterError(f"w_max must be positive and finite, got {w_max!r}")
        self.params = params
        self.rotor_limits = bool(rotor_limits)
        self.tau_motor = float(tau_motor)
        self.w_max = w_max_arr
        self._M = mixer(params)
        self._M_inv = rotor_squares_map(params)
        # Below this |u_i|, M^-1 u cannot overflow (no floating-point warning to silence).
        self._no_overflow = 1e300 / (N_INPUTS * float(np.abs(self._M_inv).max()))
        self.reset()

    def reset(self, u: np.ndarray | None = None) -> None:
        """Rotors settled at the speeds for u (hover if None)."""
        u = hover_input(self.params) if u is None else u
        self.w = self._target(u)
        self._w_cmd = self.w.copy()
        self._u_cmd = self._M @ (self.w * self.w) if self.rotor_limits else np.array(u, float)

    def _target(self, u: np.ndarray) -> np.ndarray:
        """Rotor speeds for u: clipped to [0, w_max] with rotor limits, else to >= 0.
        A finite u whose w^2 overflows gives infinite speeds (the ideal actuator's
        step then refuses it), without a warning."""
        u = np.asarray(u, dtype=float)
        if max(map(abs, u.tolist())) <= self._no_overflow:
            w2 = self._M_inv.dot(u).tolist()   # ndarray.dot: the product of @, called faster
        else:
            with np.errstate(over="ignore", invalid="ignore"):
                w2 = self._M_inv.dot(u).tolist()
        # Plain floats for four values (the plant does this every step); nan stays nan.
        if self.rotor_limits:
            return np.array([math.sqrt(min(max(v, 0.0), top * top))
                             for v, top in zip(w2, self.w_max.tolist())])
        return np.array([math.sqrt(max(v, 0.0)) for v in w2])

    def command(self, u: np.ndarray) -> None:
        """Hold a new command from now on."""
        self._u_cmd = np.array(u, dtype=float)
        self._w_cmd = self._target(u)
        if not self.lagged:
            self.w = self._w_cmd.copy()

    @property
    def lagged(self) -> bool:
        return self.rotor_limits and self.tau_motor > 0.0

    def applied(self, s: float) -> np.ndarray:
        """The u acting s seconds after the current time, under the held command."""
        if not self.rotor_limits:
            return self._u_cmd
        w = self._w_cmd + (self.w - self._w_cmd) * math.exp(-s / self.tau_motor) \
            if self.lagged else self._w_cmd
        return self._M @ (w * w)

    def advance(self, h: float) -> None:
        """Move the motor state h seconds on."""
        if self.lagged:
            self.w = self._w_cmd + (self.w - self._w_cmd) * math.exp(-h / self.tau_motor)

    def get_state(self) -> tuple:
        return (self.w.copy(), self._w_cmd.copy(), self._u_cmd.copy())

    def set_state(self, state: tuple) -> None:
        w, w_cmd, u_cmd = state
        self.w, self._w_cmd, self._u_cmd = w.copy(), w_cmd.copy(), u_cmd.copy()


class Plant:
    """The quadrotor under a held input, advanced one communication step at a time.

    Parameters
    ----------
    params : VehicleParams
    actuator : Actuator, optional
        Ideal actuator if None.
    x0 : (12,) array, optional
        Initial state; at rest at the origin if None.
    max_step : float
        Largest inner RK4 step [s].
    """

    def __init__(self, params: VehicleParams = VCCA2015, actuator: Actuator | None = None,
                 x0: np.ndarray | None = None, max_step: float = DEFAULT_MAX_STEP) -> None:
        if not (math.isfinite(max_step) and max_step > 0.0):
            raise ParameterError(f"max_step must be positive and finite, got {max_step!r}")
        self.params = params
        self.actuator = Actuator(params) if actuator is None else actuator
        self.x0 = np.zeros(N_STATES) if x0 is None else finite_vector("x0", x0, N_STATES,
                                                                      STATE_NAMES)
        self.max_step = float(max_step)
        self.reset()

    def reset(self) -> None:
        """Back to x0 with the rotors at hover and no external force."""
        self.x = self.x0.copy()
        self.force = np.zeros(3)
        self.actuator.reset()

    @property
    def rotor_speeds(self) -> np.ndarray:
        """Speeds [rad/s] the rotors run at now."""
        return self.actuator.w

    def set_input(self, u: np.ndarray, force: np.ndarray | None = None) -> None:
        """Command u [N, N m] (and the external force [N]) from now on."""
        u = finite_vector("u", u, N_INPUTS, INPUT_NAMES)
        if force is not None:
            self.force = finite_vector("force", force, 3, FORCE_NAMES)
        self.actuator.command(u)

    def advance(self, h: float) -> np.ndarray:
        """Integrate over h seconds with the input held; returns the new state."""
        if not (math.isfinite(h) and h >= 0.0):
            raise InputError(f"step size must be finite and >= 0, got {h!r}")
        if h == 0.0:
            return self.x
        ratio = h / self.max_step
        if not ratio <= MAX_INNER_STEPS:
            raise InputError(
                f"step size {h!r} needs more than {MAX_INNER_STEPS} inner steps of max_step "
                f"= {self.max_step!r}; use a shorter communication step or a larger max_step")
        n = max(1, math.ceil(ratio - 1e-9))
        try:
            with np.errstate(over="ignore", invalid="ignore"):
                x = self._integrate(h, n)
            finite = bool(np.isfinite(x).all())
        except (ValueError, OverflowError):        # math.sin(inf) and the like
            x, finite = None, False
        if not finite:
            bad = ["the attitude"] if x is None else \
                [name for name, v in zip(STATE_NAMES, x.tolist()) if not math.isfinite(v)]
            inputs = ", ".join(f"{name}={v!r}" for name, v in
                               zip(INPUT_NAMES + FORCE_NAMES,
                                   self.actuator.applied(0.0).tolist() + self.force.tolist()))
            p = self.params
            # The parameters of the overflowed state's equation (eq. 5).
            translational = bad[0] in STATE_NAMES[:6]
            coefficients = {"m": p.m, "g": p.g} if translational else \
                {"Ix": p.Ix, "Iy": p.Iy, "Iz": p.Iz}
            start = [(name, v) for name, v in sorted(zip(STATE_NAMES, self.x.tolist()),
                                                     key=lambda nv: -abs(nv[1]))[:3] if v]
            raise InputError(
                f"{bad[0]} overflowed over the step of {h!r} s with inputs {inputs}, "
                + ", ".join(f"{k}={v!r}" for k, v in coefficients.items())
                + ("" if not start else ", from a state whose largest entries are "
                   + ", ".join(f"{name}={v!r}" for name, v in start))
                + "; step refused")
        self.actuator.advance(h)
        self.x = x
        return x

    def _integrate(self, h: float, n: int) -> np.ndarray:
        hs = h / n
        p, act = self.params, self.actuator
        force = self.force.tolist() if self.force.any() else None
        x = self.x.tolist()
        if act.lagged:
            for i in range(n):
                s = i * hs
                x = _rk4_step(x, act.applied(s).tolist(), act.applied(s + 0.5 * hs).tolist(),
                              act.applied(s + hs).tolist(), hs, p, force)
        else:
            u = act.applied(0.0).tolist()
            for _ in range(n):
                x = _rk4_step(x, u, u, u, hs, p, force)
        return np.array(x)

    def get_state(self) -> tuple:
        return (self.x.copy(), self.force.copy(), self.actuator.get_state())

    def set_state(self, state: tuple) -> None:
        x, force, act = state
        self.x, self.force = x.copy(), force.copy()
        self.actuator.set_state(act)


def _rk4_step(x: list, u0: list, u_mid: list, u1: list, hs: float, p: VehicleParams,
              force: list | None) -> list:
    """One classical Runge-Kutta 4 step of eq. 5 over hs, on plain floats, with the
    input u0 at the start, u_mid at the midpoint and u1 at the end."""
    half = 0.5 * hs
    k1 = rates(x, u0, p, force)
    k2 = rates([xi + half * k for xi, k in zip(x, k1)], u_mid, p, force)
    k3 = rates([xi + half * k for xi, k in zip(x, k2)], u_mid, p, force)
    k4 = rates([xi + hs * k for xi, k in zip(x, k3)], u1, p, force)
    sixth = hs / 6.0
    return [xi + sixth * (a + 2.0 * (b + c) + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4)]
