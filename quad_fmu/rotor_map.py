"""The rotor map of the paper's eq. 4: rotor speeds w [rad/s] to the input u and back.

    u1 = b (w1^2 + w2^2 + w3^2 + w4^2)
    u2 = b l (w4^2 - w2^2)
    u3 = b l (w3^2 - w1^2)
    u4 = d (w1^2 - w2^2 + w3^2 - w4^2)

u = M w^2 with M invertible; a commanded u whose w^2 leaves [0, w_max^2] cannot be
produced by real rotors and is clipped (:func:`rotor_speeds_from_u`).
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from .names import N_INPUTS
from .params import VehicleParams

#: A squared rotor speed within this fraction of w_max^2 outside [0, w_max^2] counts
#: as inside: a command the governor puts on the envelope lands there up to rounding,
#: and which side it falls on depends on the BLAS kernels of the machine.
ENVELOPE_TOLERANCE = 1e-9


@lru_cache(maxsize=32)
def _rotor_maps(p: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    b, bl, d = p.b, p.b * p.l, p.d
    M = np.array((
        (b, b, b, b),
        (0.0, -bl, 0.0, bl),
        (-bl, 0.0, bl, 0.0),
        (d, -d, d, -d),
    ))
    M.flags.writeable = False
    # The inverse in closed form (exact, and finite wherever 1/b, 1/(b l), 1/d are).
    a, c, e = 0.25 / b, 0.5 / bl, 0.25 / d
    M_inv = np.array((
        (a, 0.0, -c, e),
        (a, -c, 0.0, -e),
        (a, 0.0, c, e),
        (a, c, 0.0, -e),
    ))
    M_inv.flags.writeable = False
    return M, M_inv


def mixer(p: VehicleParams) -> np.ndarray:
    """The 4x4 matrix M of eq. 4 with u = M w^2 (w the rotor speeds [rad/s]); read-only."""
    return _rotor_maps(p)[0]


def rotor_squares_map(p: VehicleParams) -> np.ndarray:
    """The 4x4 inverse M^-1 of :func:`mixer`, with w^2 = M^-1 u; read-only."""
    return _rotor_maps(p)[1]


def u_from_rotor_speeds(w: np.ndarray, p: VehicleParams) -> np.ndarray:
    """The input u (thrust, torques) that rotor speeds w [rad/s] produce (eq. 4)."""
    w = np.asarray(w, dtype=float)
    return mixer(p) @ (w * w)


def rotor_squares(u: np.ndarray, p: VehicleParams) -> np.ndarray:
    """The squared rotor speeds w^2 [rad^2/s^2] that produce u; may be negative."""
    return rotor_squares_map(p) @ np.asarray(u, dtype=float)


def rotor_speeds_from_u(u: np.ndarray, p: VehicleParams,
                        w_max: float | np.ndarray | None = None) -> tuple[np.ndarray, bool]:
    """Rotor speeds for a commanded u, clipped to [0, w_max].

    Parameters
    ----------
    u : (4,) array
        Commanded thrust [N] and torques [N m].
    p : VehicleParams
    w_max : float or (4,) array, optional
        Largest speed of each rotor [rad/s]; ``p.max_rotor_speed`` if None.

    Returns
    -------
    w : (4,) array
        Rotor speeds [rad/s], each in [0, w_max].
    saturated : bool
        True if some w_i^2 fell outside [0, w_max^2] (by more than
        :data:`ENVELOPE_TOLERANCE` w_max^2), i.e. the rotors cannot produce u.
    """
    w_max = p.max_rotor_speed if w_max is None else w_max
    top = np.square(w_max) * np.ones(N_INPUTS)
    return clipped_rotor_speeds(rotor_squares(u, p), top)


def clipped_rotor_speeds(w2: np.ndarray, top: np.ndarray) -> tuple[np.ndarray, bool]:
    """Rotor speeds for squared speeds w2 clipped to [0, top] (top = w_max^2, (4,)),
    and whether any was outside by more than :data:`ENVELOPE_TOLERANCE`
    (:func:`rotor_speeds_from_u`)."""
    # Plain floats: four values, where NumPy's per-call cost would be most of the work
    # (the controller calls this every step).
    w2, top = w2.tolist(), top.tolist()
    saturated = not all(-ENVELOPE_TOLERANCE * hi <= v <= hi + ENVELOPE_TOLERANCE * hi
                        for v, hi in zip(w2, top))                      # nan: saturated
    return np.array([math.sqrt(min(max(v, 0.0), hi)) for v, hi in zip(w2, top)]), saturated


def priority_scales(base, tilt, yaw, top) -> tuple[float, float]:
    """(s, t) of :func:`desaturate`: the largest s in [0, 1] for which some t in
    [0, 1] keeps every rotor square 0 <= base_i + s tilt_i + t yaw_i <= top_i, and
    the largest such t.

    Each rotor with yaw_i != 0 bounds t between two lines in s,
    lower_i(s) <= t <= upper_i(s), and t in [0, 1] adds the lines 0 and 1. Some t
    exists while every lower line is below every upper line: for each pair,
    (a + c s) <= (e + f s), a bound s <= (e - a) / (c - f) where c > f (s = 0 always
    passes, since base fits). A rotor with yaw_i = 0 bounds s directly. So s is a
    ratio test over the pairs, and t the lowest upper line at s.
    """
    lower, upper = [(0.0, 0.0)], [(1.0, 0.0)]        # t >= a + c s,  t <= e + f s
    s = 1.0
    for b, p, q, hi in zip(base, tilt, yaw, top):
        if q > 0.0:
            lower.append((-b / q, -p / q))
            upper.append(((hi - b) / q, -p / q))
        elif q < 0.0:
            lower.append(((hi - b) / q, -p / q))
            upper.append((-b / q, -p / q))
        elif p > 0.0:
            s = min(s, (hi - b) / p)
        elif p < 0.0:
            s = min(s, -b / p)
    for a, c in lower:
        for e, f in upper:
            if c > f:
                s = min(s, (e - a) / (c - f))
    s = max(s, 0.0)
    t = min(e + f * s for e, f in upper)
    return s, min(max(t, 0.0), 1.0)


def desaturate(u: np.ndarray, params: VehicleParams,
               w_max: float | np.ndarray | None = None) -> np.ndarray:
    """The u closest to a command that rotors in [0, w_max] can produce, by priority.

    Thrust first, then the roll and pitch torques, then the yaw torque (the
    usual multicopter mixer priority). A thrust the rotors cannot give at all is
    clipped. With w^2 = base + s tilt + t yaw (the thrust's, the roll and pitch
    torques' and the yaw torque's rotor squares, eq. 4), the roll and pitch
    torques are scaled by the largest s in [0, 1] for which some yaw scale t in
    [0, 1] lets the rotor squares fit (the yaw torque gives way first), and the
    yaw torque by the largest such t (:func:`priority_scales`). Exact (ratio
    tests on the linear map of eq. 4), no iteration, and continuous in u: a
    command a rounding error outside the envelope gives what one just inside
    gives, itself.

    Parameters
    ----------
    u : (4,) array
        Commanded thrust [N] and torques [N m].
    params : VehicleParams
    w_max : float or (4,) array, optional
        Rotor-speed limits [rad/s]; ``params.max_rotor_speed`` if None.

    Returns
    -------
    (4,) array, producible by rotor speeds in [0, w_max].

    Notes
    -----
    Used by the cascaded PID and, with ``limiter=True``, by the receding-horizon
    controller (instead of clipping each rotor, which changes thrust and torques
    together).
    """
    w_max = params.max_rotor_speed if w_max is None else w_max
    top = np.square(np.asarray(w_max, dtype=float)) * np.ones(N_INPUTS)
    M_inv = np.linalg.inv(mixer(params))
    u = np.asarray(u, dtype=float)
    # Thrust alone, clipped to what the rotors give (all four equal).
    u1 = min(max(u[0], 0.0), 4.0 * params.b * float(np.min(top)))
    base = M_inv @ np.array((u1, 0.0, 0.0, 0.0))
    tilt = M_inv @ np.array((0.0, u[1], u[2], 0.0))
    yaw = M_inv @ np.array((0.0, 0.0, 0.0, u[3]))
    s, t = priority_scales(base.tolist(), tilt.tolist(), yaw.tolist(), top.tolist())
    w2 = np.clip(base + s * tilt + t * yaw, 0.0, top)
    return mixer(params) @ w2
