"""The quadrotor's equations of motion (paper eq. 5) and its rotor map (eq. 4)."""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from .names import N_INPUTS, N_STATES
from .params import VehicleParams


def f(x: np.ndarray, u: np.ndarray, p: VehicleParams,
      force: np.ndarray | None = None) -> np.ndarray:
    """Right-hand side x_dot = f(x, u) of the paper's eq. 5.

    Parameters
    ----------
    x : (12,) array
        State in the order of :class:`quad_fmu.names.State` [m, m/s, rad, rad/s].
    u : (4,) array
        Thrust u1 [N] and torques u2, u3, u4 [N m].
    p : VehicleParams
    force : (3,) array, optional
        External force (Fx, Fy, Fz) in the inertial frame [N], e.g. wind; zero if None.

    Returns
    -------
    (12,) array
    """
    (_, xd, _, yd, _, zd, phi, phid, th, thd, psi, psid) = x.tolist()
    u1, u2, u3, u4 = u.tolist()
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(th), math.sin(th)
    cps, sps = math.cos(psi), math.sin(psi)
    a = u1 / p.m
    ax = a * (cph * sth * cps + sph * sps)
    ay = a * (cph * sth * sps - sph * cps)
    az = a * cph * cth - p.g
    if force is not None:
        fx, fy, fz = force.tolist()
        ax += fx / p.m
        ay += fy / p.m
        az += fz / p.m
    return np.array((
        xd, ax,
        yd, ay,
        zd, az,
        phid, (p.Iy - p.Iz) / p.Ix * thd * psid + u2 / p.Ix,
        thd, (p.Iz - p.Ix) / p.Iy * phid * psid + u3 / p.Iy,
        psid, (p.Ix - p.Iy) / p.Iz * phid * thd + u4 / p.Iz,
    ))


def hover_state() -> np.ndarray:
    """The state at rest, level, at the origin (12 zeros)."""
    return np.zeros(N_STATES)


def hover_input(p: VehicleParams) -> np.ndarray:
    """The input that holds the vehicle at hover: (m g, 0, 0, 0)."""
    return np.array((p.hover_thrust, 0.0, 0.0, 0.0))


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


def u_from_rotor_speeds(w: np.ndarray, p: VehicleParams) -> np.ndarray:
    """The input u (thrust, torques) that rotor speeds w [rad/s] produce (eq. 4)."""
    w = np.asarray(w, dtype=float)
    return mixer(p) @ (w * w)


def rotor_squares(u: np.ndarray, p: VehicleParams) -> np.ndarray:
    """The squared rotor speeds w^2 [rad^2/s^2] that produce u; may be negative."""
    return _rotor_maps(p)[1] @ np.asarray(u, dtype=float)


def rotor_speeds_from_u(u: np.ndarray, p: VehicleParams,
                        w_max: float | np.ndarray | None = None) -> tuple[np.ndarray, bool]:
    """Rotor speeds for a commanded u, clipped to [0, w_max].

    Parameters
    ----------
    u : (4,) array
        Commanded thrust [N] and torques [N m].
    p : VehicleParams
    w_max : float or (4,) array, optional
        Largest speed of each rotor [rad/s]; ``p.w_max`` if None.

    Returns
    -------
    w : (4,) array
        Rotor speeds [rad/s], each in [0, w_max].
    saturated : bool
        True if some w_i^2 fell outside [0, w_max^2] and was clipped, i.e. the
        rotors cannot produce u.
    """
    w2 = rotor_squares(u, p)
    w_max = p.w_max if w_max is None else w_max
    top = np.square(w_max) * np.ones(N_INPUTS)
    clipped = np.clip(w2, 0.0, top)
    saturated = bool(np.any(clipped != w2))
    return np.sqrt(clipped), saturated
