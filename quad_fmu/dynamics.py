"""The quadrotor's equations of motion (paper eq. 5); the rotor map (eq. 4) is in
:mod:`quad_fmu.rotor_map`."""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .names import N_STATES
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
    return np.array(rates(x.tolist(), u.tolist(), p,
                          None if force is None else force.tolist()))


def rates(x: Sequence[float], u: Sequence[float], p: VehicleParams,
          force: Sequence[float] | None = None) -> list[float]:
    """:func:`f` on plain floats: eq. 5 itself, the same arithmetic (the plant's
    integrator calls it, where building arrays would cost more than the sums)."""
    (_, xd, _, yd, _, zd, phi, phid, th, thd, psi, psid) = x
    u1, u2, u3, u4 = u
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(th), math.sin(th)
    cps, sps = math.cos(psi), math.sin(psi)
    a = u1 / p.m
    ax = a * (cph * sth * cps + sph * sps)
    ay = a * (cph * sth * sps - sph * cps)
    az = a * cph * cth - p.g
    if force is not None:
        fx, fy, fz = force
        ax += fx / p.m
        ay += fy / p.m
        az += fz / p.m
    return [
        xd, ax,
        yd, ay,
        zd, az,
        phid, (p.Iy - p.Iz) / p.Ix * thd * psid + u2 / p.Ix,
        thd, (p.Iz - p.Ix) / p.Iy * phid * psid + u3 / p.Iy,
        psid, (p.Ix - p.Iy) / p.Iz * phid * thd + u4 / p.Iz,
    ]


def hover_state() -> np.ndarray:
    """The state at rest, level, at the origin (12 zeros)."""
    return np.zeros(N_STATES)


def hover_input(p: VehicleParams) -> np.ndarray:
    """The input that holds the vehicle at hover: (m g, 0, 0, 0)."""
    return np.array((p.hover_thrust, 0.0, 0.0, 0.0))
