"""Weights Q, R chosen for closed-loop poles: the paper's open problem, part one.

The paper uses Q = I, R = I. Its unit velocity weights over-damp every channel
(a closed-loop pole near -1 rad/s is left in each translational chain), which is
why the receding-horizon controller loses to a cascaded PID on tracking. This
module derives weights from target closed-loop poles instead of picking numbers.

The derivation (``docs/model-and-algorithm.md``, section 12):

At hover (x = 0, u = (m g, 0, 0, 0)) the BL1 model splits into four chains once
the inputs are normalized, a = G u with G = diag(1/m, 1/Ix, 1/Iy, 1/Iz):

- z:   z_ddot = a1                         (double integrator)
- psi: psi_ddot = a4                       (double integrator)
- x:   x_ddot = g theta, theta_ddot = a3   (four integrators)
- y:   y_ddot = -g phi,  phi_ddot = a2     (four integrators)

In normalized inputs these chains are the same for every vehicle. For a chain
of n integrators from the input a to the chain states s_0 (the output), s_1,
..., s_(n-1) (s_k = d^k s_0/dt^k, up to the factor g in the x and y chains), a
diagonal state weight q_k on s_k and an input weight r, the return-difference
identity of LQR gives the closed-loop characteristic polynomial D(s):

    D(s) D(-s) = (-s^2)^n + (1/r) sum_k q_k c_k^2 (-s^2)^k,

with c_k the gain from the input a to s_k (g for x, x_dot and y, y_dot; 1
otherwise). Writing D(s) D(-s) = sum_k gamma_k (-s^2)^k (gamma_n = 1),

    q_k = r gamma_k / c_k^2.

So any target polynomial whose gamma_k are positive is reached exactly by a
diagonal Q. For a double integrator with D(s) = s^2 + 2 zeta w s + w^2:

    q_p = r w^4,    q_v = 2 r w^2 (2 zeta^2 - 1)      (zeta > 1/sqrt(2)).

For the four-integrator chains the target is two pairs,
D(s) = (s^2 + 2 zeta w s + w^2)(s^2 + 2 zeta n w s + (n w)^2): an outer
(position) pair at w and an attitude pair n times faster with the same damping.

The weights found for normalized inputs are mapped back to the vehicle with
R_phys = G R_norm G (Q is unchanged, the states are the same): the same poles
at hover on any vehicle, whatever r_norm is.

Away from hover the chains couple (a tilted thrust accelerates x and y, a tilt
changes the vertical acceleration), and then the input weights of the chains
against each other decide how the optimum trades one chain for another. In
normalized inputs the model is the same for every vehicle (the inertia ratios
of the gyroscopic terms aside, which act only on products of rates and are
bounded by 1 in size for any rigid body), so with r_norm the same constants for
every vehicle the whole normalized LQR problem, at hover and away from it, is
the same on every vehicle: so are its poles. The default is

    r_norm = (1, l_tilt^2, l_tilt^2, l_yaw^2)     (a1 [m/s^2], a2, a3, a4 [rad/s^2]),

l_tilt = 2 m and l_yaw = 0.4 m (``tilt_length``, ``yaw_length``): the lengths
that convert an angular acceleration into the thrust's unit, the values with
which the targets were chosen on the vcca2015 bench. Normalizing by the
vehicle's own m^2 and I^2 instead (R_phys = I) weights the chains against each
other by (I/m)^2, which differs by four orders of magnitude between vehicles,
and moves the slowest pole from -1.8 to -0.15 rad/s at 5 degrees of tilt on a
Crazyflie (docs section 12).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ParameterError
from .names import N_STATES, State as S
from .params import VehicleParams

#: Target closed-loop poles of the tuned weight set (chosen on the vcca2015 bench,
#: see docs section 12): frequencies [rad/s] and damping ratios per chain.
TUNED_TARGETS = {"w_xy": 2.4, "zeta_xy": 0.75, "attitude_ratio": 1.6,
                 "w_z": 7.0, "zeta_z": 0.75, "w_psi": 5.2, "zeta_psi": 0.75,
                 "tilt_length": 2.0, "yaw_length": 0.4, "authority_angle": 0.2}
#: Units of the design parameters (the controller FMU's parameters of the same names).
TUNED_TARGET_UNITS = {"w_xy": "rad/s", "zeta_xy": "1", "attitude_ratio": "1",
                      "w_z": "rad/s", "zeta_z": "1", "w_psi": "rad/s", "zeta_psi": "1",
                      "tilt_length": "m", "yaw_length": "m", "authority_angle": "rad"}
#: One line on each design parameter.
TUNED_TARGET_DESCRIPTIONS = {
    "w_xy": "tuned weights: frequency of the x and y chains' outer (position) pole pair",
    "zeta_xy": "tuned weights: damping of the x and y chains' two pole pairs (> 1/sqrt(2))",
    "attitude_ratio": "tuned weights: the roll/pitch pole pair at this multiple of w_xy",
    "w_z": "tuned weights: frequency of the altitude pole pair",
    "zeta_z": "tuned weights: damping of the altitude pole pair (> 1/sqrt(2))",
    "w_psi": "tuned weights: frequency of the yaw pole pair",
    "zeta_psi": "tuned weights: damping of the yaw pole pair (> 1/sqrt(2))",
    "tilt_length": "tuned weights: roll and pitch input weight relative to thrust, "
                   "r_norm = tilt_length^2 (normalized inputs)",
    "yaw_length": "tuned weights: yaw input weight relative to thrust, "
                  "r_norm = yaw_length^2 (normalized inputs)",
    "authority_angle": "tuned weights with rotor limits: the roll/pitch pair's and the yaw "
                       "pair's frequencies are at most sqrt(alpha / authority_angle), alpha "
                       "the angular acceleration the rotors give about hover (the x and y "
                       "chains slowed by the same factor)",
}


def pair(w: float, zeta: float) -> np.ndarray:
    """Coefficients (highest power first) of s^2 + 2 zeta w s + w^2."""
    return np.array((1.0, 2.0 * zeta * w, w * w))


def even_part(D: np.ndarray) -> np.ndarray:
    """gamma_0 .. gamma_n with D(s) D(-s) = sum_k gamma_k (-s^2)^k.

    Parameters
    ----------
    D : (n + 1,) array
        A polynomial in s, highest power first (``numpy.polyval`` order).
    """
    D = np.asarray(D, dtype=float)
    n = len(D) - 1
    a = D[::-1]                                   # a[k]: coefficient of s^k
    a_neg = a * (-1.0) ** np.arange(n + 1)        # D(-s)
    prod = np.convolve(a, a_neg)                  # coefficient of s^j, odd ones vanish
    # s^(2k) = (-1)^k (-s^2)^k
    return np.array([prod[2 * k] * (-1.0) ** k for k in range(n + 1)])


def chain_weights(D: np.ndarray, r: float, gains=None) -> np.ndarray:
    """Diagonal weights q_0 .. q_(n-1) of an n-integrator chain for closed-loop polynomial D.

    q_k = r gamma_k / c_k^2, gamma_k from :func:`even_part`, c_k = ``gains[k]``
    (1 if None). Raises ParameterError if some gamma_k is not positive (that D
    is not the LQR optimum of any positive diagonal Q).
    """
    gamma = even_part(D)
    if abs(gamma[-1] - 1.0) > 1e-12:
        raise ParameterError("D must be monic")
    q = r * gamma[:-1]
    if gains is not None:
        q = q / np.square(np.asarray(gains, dtype=float))
    if not np.all(q > 0.0):
        raise ParameterError(f"these poles need a non-positive weight (gamma = {gamma}); "
                             f"raise the damping")
    return q


@dataclass(frozen=True)
class TunedWeights:
    """Q (12,) and R (4,) diagonals, and the target poles of each hover chain."""

    q: np.ndarray
    r: np.ndarray
    poles: dict


def torque_authority(params: VehicleParams) -> tuple[float, float]:
    """(alpha_tilt, alpha_yaw) [rad/s^2]: the angular accelerations that rotors in
    [0, w_max] give about hover at unchanged thrust.

    From hover (every rotor square w_h^2 = m g / (4 b)) a rotor square can move by
    delta = min(w_max^2 - w_h^2, w_h^2) either way. Moving it up on one rotor and down on
    the opposite one rolls or pitches with 2 l b delta (eq. 4), moving it up on one pair
    and down on the other yaws with 4 d delta; divided by the inertia (the larger of Ix,
    Iy for the tilt). ``w_max``: ``params.max_rotor_speed``.

    >>> from quad_fmu.params import VCCA2015
    >>> [round(a, 3) for a in torque_authority(VCCA2015)]     # w_max = 2 w_h: delta = w_h^2
    [0.736, 0.938]
    """
    hover, top = params.hover_speed, params.max_rotor_speed
    hover2 = hover * hover
    delta = min(top * top - hover2, hover2)
    return (2.0 * params.l * params.b * delta / max(params.Ix, params.Iy),
            4.0 * params.d * delta / params.Iz)


def design(params: VehicleParams, *, rotor_limits: bool = False,
           **targets: float) -> dict[str, float]:
    """The design parameters of :data:`TUNED_TARGETS` a vehicle flies: the given ones
    (None or missing: the default), checked, and with ``rotor_limits`` the pole pairs
    held within the rotors' torque authority.

    A pole pair s^2 + 2 zeta w s + w^2 corrects an angle error e with an angular
    acceleration of about w^2 e. With rotor limits the roll/pitch pair's frequency
    n w_xy (n = attitude_ratio) is at most sqrt(alpha_tilt / authority_angle), and the
    yaw pair's w_psi at most sqrt(alpha_yaw / authority_angle)
    (:func:`torque_authority`): an error of ``authority_angle`` is corrected within
    what the rotors give. The x and y chains keep their shape (w_xy falls with the
    roll/pitch pair). On the real presets the bounds lie 1.8 to 12 times above the
    design's frequencies and change nothing; on the paper's vehicle (0.74 rad/s^2
    about roll and pitch, 0.94 about yaw) they halve its x and y pairs and its yaw pair
    (docs section 12).

    Raises ParameterError naming an unknown design parameter or one that is not
    positive and finite.
    """
    unknown = set(targets) - set(TUNED_TARGETS)
    if unknown:
        raise ParameterError(f"unknown tuning parameter(s) {sorted(unknown)}; "
                             f"known: {', '.join(TUNED_TARGETS)}")
    t = {**TUNED_TARGETS, **{k: v for k, v in targets.items() if v is not None}}
    for name, v in t.items():
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise ParameterError(f"{name} must be a number, got {v!r}") from None
        if not (math.isfinite(v) and v > 0):
            raise ParameterError(f"{name} must be positive and finite, got {v!r}")
        t[name] = v
    if rotor_limits:
        alpha_tilt, alpha_yaw = torque_authority(params)
        attitude = math.sqrt(alpha_tilt / t["authority_angle"])
        if attitude < t["attitude_ratio"] * t["w_xy"]:
            t["w_xy"] = attitude / t["attitude_ratio"]
        t["w_psi"] = min(t["w_psi"], math.sqrt(alpha_yaw / t["authority_angle"]))
    return t


def tuned_weights(params: VehicleParams, *, r_norm=None, rotor_limits: bool = False,
                  **targets: float) -> TunedWeights:
    """Diagonal Q and R that place the hover closed-loop poles of BL1 (module docstring).

    Parameters
    ----------
    params : VehicleParams
        The controller's vehicle (m, Ix, Iy, Iz, g are used; with ``rotor_limits``
        also b, l, d and w_max).
    r_norm : (4,) array, optional
        Input weights in normalized inputs a = G u; (1, tilt_length^2,
        tilt_length^2, yaw_length^2) if None (module docstring).
    rotor_limits : bool
        The controller has rotor limits: the pole pairs are held within the rotors'
        torque authority (:func:`design`).
    **targets : float
        Design parameters of :data:`TUNED_TARGETS` (each defaults to its value there):
        ``w_xy``, ``zeta_xy`` the outer pair of the x and y chains, s^2 + 2 zeta w s + w^2
        [rad/s]; ``attitude_ratio`` the roll/pitch pair of those chains at
        attitude_ratio * w_xy, same damping; ``w_z``, ``zeta_z``, ``w_psi``,
        ``zeta_psi`` the altitude and yaw pairs; ``tilt_length``, ``yaw_length`` [m]
        the input weights' lengths; ``authority_angle`` [rad] the torque-authority
        bound of :func:`design`.

    Returns
    -------
    TunedWeights
        q (12,), r (4,) diagonals (R_phys = G R_norm G) and the target poles by chain.

    Raises
    ------
    ParameterError
        Naming the design parameter: unknown, not positive and finite, or a damping
        that no positive diagonal Q reaches (zeta <= 1/sqrt(2)).

    Examples
    --------
    >>> from quad_fmu.params import VCCA2015
    >>> w = tuned_weights(VCCA2015)
    >>> round(float(w.q[4]), 1)                 # q_z = r_z w_z^4 = 7^4
    2401.0
    """
    t = design(params, rotor_limits=rotor_limits, **targets)
    G = np.array((1.0 / params.m, 1.0 / params.Ix, 1.0 / params.Iy, 1.0 / params.Iz))
    if r_norm is None:
        rn = np.array((1.0, t["tilt_length"] ** 2, t["tilt_length"] ** 2,
                       t["yaw_length"] ** 2))
    else:
        rn = np.asarray(r_norm, dtype=float)
    g = params.g
    D_z, D_psi = pair(t["w_z"], t["zeta_z"]), pair(t["w_psi"], t["zeta_psi"])
    D_xy = np.convolve(pair(t["w_xy"], t["zeta_xy"]),
                       pair(t["attitude_ratio"] * t["w_xy"], t["zeta_xy"]))
    q = np.zeros(N_STATES)
    # Chains: states from the output down; gains c_k from the last integrator.
    for states, D, r, gains, zeta in (
            ((S.x, S.x_dot, S.theta, S.theta_dot), D_xy, rn[2], (g, g, 1.0, 1.0), "zeta_xy"),
            ((S.y, S.y_dot, S.phi, S.phi_dot), D_xy, rn[1], (g, g, 1.0, 1.0), "zeta_xy"),
            ((S.z, S.z_dot), D_z, rn[0], None, "zeta_z"),
            ((S.psi, S.psi_dot), D_psi, rn[3], None, "zeta_psi")):
        try:
            q[list(states)] = chain_weights(D, r, gains)
        except ParameterError:
            raise ParameterError(f"{zeta} = {t[zeta]!r} is too low: these poles need a "
                                 f"non-positive weight; the damping must exceed "
                                 f"1/sqrt(2)") from None
    r = G * rn * G                                   # R_phys = G R_norm G
    poles = {name: np.sort_complex(np.roots(D)) for name, D in
             (("x", D_xy), ("y", D_xy), ("z", D_z), ("psi", D_psi))}
    return TunedWeights(q, r, poles)
