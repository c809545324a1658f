"""Linear models x_dot = A x + B u + e of the quadrotor around its current state.

Each model returns a :class:`LinearModel` (A, B, e) that equals the nonlinear
f(x, u) of eq. 5 at its linearization point. The paper (section 2.2) writes
x_dot = A x + B u and omits e; gravity makes e non-zero, so the project keeps
it (``docs/model-and-algorithm.md``, "The affine term"). ``bl1(..., literal=True)`` drops it,
the paper as printed.

- :func:`bl1`: the Jacobian of f at (x_k, u_v) (the paper's BL1).
- :func:`bl2`: the paper's state-dependent factorization A(x) x + B(x) u - g e_z
  (its BL2), faithfully; F = [[A, B], [C, 0]] is singular at every state.
- :func:`sdc`: a controllable factorization that keeps the last thrust u1_v in A.
"""
from __future__ import annotations

import math
from functools import lru_cache
from types import SimpleNamespace
from typing import Callable, NamedTuple

import numpy as np

from .dynamics import f
from .names import N_INPUTS, N_OUTPUTS, N_STATES, OUTPUT_STATES, State
from .params import VehicleParams

#: The state indices (:class:`~quad_fmu.names.State`) as plain ints: numpy indexes
#: with them several times faster than with IntEnum members.
S = SimpleNamespace(**{state.name: int(state) for state in State})


class LinearModel(NamedTuple):
    """x_dot = A x + B u + e: A (12, 12), B (12, 4), e (12,)."""

    A: np.ndarray
    B: np.ndarray
    e: np.ndarray


def output_matrix() -> np.ndarray:
    """C (4, 12), the constant selector of y = (x, y, z, psi)."""
    C = np.zeros((N_OUTPUTS, N_STATES))
    for row, state in enumerate(OUTPUT_STATES):
        C[row, state] = 1.0
    return C


# Integrator chain: each position/angle row is its rate.
_CHAIN = ((S.x, S.x_dot), (S.y, S.y_dot), (S.z, S.z_dot),
          (S.phi, S.phi_dot), (S.theta, S.theta_dot), (S.psi, S.psi_dot))


@lru_cache(maxsize=32)
def _base_arrays(p: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    A = np.zeros((N_STATES, N_STATES))
    for row, col in _CHAIN:
        A[row, col] = 1.0
    B = np.zeros((N_STATES, N_INPUTS))
    B[S.phi_dot, 1] = 1.0 / p.Ix
    B[S.theta_dot, 2] = 1.0 / p.Iy
    B[S.psi_dot, 3] = 1.0 / p.Iz
    A.flags.writeable = False
    B.flags.writeable = False
    return A, B


def _base(p: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """A with the integrator chain, B with the torque columns (new arrays each call)."""
    A, B = _base_arrays(p)
    return A.copy(), B.copy()


def _gravity(p: VehicleParams) -> np.ndarray:
    e = np.zeros(N_STATES)
    e[S.z_dot] = -p.g
    return e


def _sinc(a: float) -> float:
    """sin(a) / a, continuous at 0."""
    return math.sin(a) / a if abs(a) > 1e-6 else 1.0 - a * a / 6.0


def _thrust_directions(x) -> tuple[float, ...]:
    phi, th, psi = x[S.phi], x[S.theta], x[S.psi]
    return (math.cos(phi), math.sin(phi), math.cos(th), math.sin(th),
            math.cos(psi), math.sin(psi))


def bl1(x: np.ndarray, u: np.ndarray, p: VehicleParams, *, literal: bool = False) -> LinearModel:
    """BL1: the analytic Jacobian of f at (x, u), with e = f(x, u) - A x - B u.

    Parameters
    ----------
    x : (12,) array
        Linearization state x_k.
    u : (4,) array
        Linearization input u_v (the last control applied).
    p : VehicleParams
    literal : bool
        Drop e (e = 0), as the paper prints BL1.
    """
    # From Python floats: the same values, cheaper scalar arithmetic than numpy's.
    cph, sph, cth, sth, cps, sps = _thrust_directions(x.tolist())
    a = float(u[0]) / p.m
    A, B = _base(p)
    # Translational rows: d/d(phi, theta, psi) of u1/m * (thrust direction).
    A[S.x_dot, S.phi] = a * (-sph * sth * cps + cph * sps)
    A[S.x_dot, S.theta] = a * cph * cth * cps
    A[S.x_dot, S.psi] = a * (-cph * sth * sps + sph * cps)
    A[S.y_dot, S.phi] = a * (-sph * sth * sps - cph * cps)
    A[S.y_dot, S.theta] = a * cph * cth * sps
    A[S.y_dot, S.psi] = a * (cph * sth * cps + sph * sps)
    A[S.z_dot, S.phi] = -a * sph * cth
    A[S.z_dot, S.theta] = -a * cph * sth
    # Gyroscopic rows.
    k_phi = (p.Iy - p.Iz) / p.Ix
    k_th = (p.Iz - p.Ix) / p.Iy
    k_psi = (p.Ix - p.Iy) / p.Iz
    A[S.phi_dot, S.theta_dot] = k_phi * x[S.psi_dot]
    A[S.phi_dot, S.psi_dot] = k_phi * x[S.theta_dot]
    A[S.theta_dot, S.phi_dot] = k_th * x[S.psi_dot]
    A[S.theta_dot, S.psi_dot] = k_th * x[S.phi_dot]
    A[S.psi_dot, S.phi_dot] = k_psi * x[S.theta_dot]
    A[S.psi_dot, S.theta_dot] = k_psi * x[S.phi_dot]
    B[S.x_dot, 0] = (cph * sth * cps + sph * sps) / p.m
    B[S.y_dot, 0] = (cph * sth * sps - sph * cps) / p.m
    B[S.z_dot, 0] = cph * cth / p.m
    if literal:
        e = np.zeros(N_STATES)
    else:
        e = f(x, u, p) - A.dot(x) - B.dot(u)   # ndarray.dot: the products of @, called faster
    return LinearModel(A, B, e)


def bl2(x: np.ndarray, u: np.ndarray, p: VehicleParams) -> LinearModel:
    """BL2: the paper's state-dependent factorization f = A(x) x + B(x) u + e.

    A(x) holds the integrator chain and the gyroscopic terms, B(x) the thrust
    direction over m and the inverse inertias, e = -g in the z_dot row. ``u`` is
    not used (kept for a common signature). The roll and pitch columns of A are
    zero and C does not select them, so F = [[A, B], [C, 0]] is singular.
    """
    cph, sph, cth, sth, cps, sps = _thrust_directions(x)
    A, B = _base(p)
    A[S.phi_dot, S.theta_dot] = (p.Iy - p.Iz) / p.Ix * x[S.psi_dot]
    A[S.theta_dot, S.psi_dot] = (p.Iz - p.Ix) / p.Iy * x[S.phi_dot]
    A[S.psi_dot, S.phi_dot] = (p.Ix - p.Iy) / p.Iz * x[S.theta_dot]
    B[S.x_dot, 0] = (cph * sth * cps + sph * sps) / p.m
    B[S.y_dot, 0] = (cph * sth * sps - sph * cps) / p.m
    B[S.z_dot, 0] = cph * cth / p.m
    return LinearModel(A, B, _gravity(p))


def sdc(x: np.ndarray, u: np.ndarray, p: VehicleParams) -> LinearModel:
    """SDC: a controllable state-dependent factorization, exact at (x, u).

    The thrust u1_v = u[0] is kept in A: the x_ddot and y_ddot brackets are
    written as coefficients times phi and theta, using sin(a) = sinc(a) a,

        cos(phi) sin(theta) cos(psi) + sin(phi) sin(psi)
            = [cos(phi) cos(psi) sinc(theta)] theta + [sin(psi) sinc(phi)] phi,

    so the attitude columns are non-zero; z_ddot keeps u1 in B. The gyroscopic
    terms are as in BL2, and e = -g in the z_dot row.
    """
    phi, th = x[S.phi], x[S.theta]
    cph, _, cth, _, cps, sps = _thrust_directions(x)
    a = u[0] / p.m
    s_phi, s_th = _sinc(phi), _sinc(th)
    A, B = _base(p)
    A[S.x_dot, S.theta] = a * cph * cps * s_th
    A[S.x_dot, S.phi] = a * sps * s_phi
    A[S.y_dot, S.theta] = a * cph * sps * s_th
    A[S.y_dot, S.phi] = -a * cps * s_phi
    A[S.phi_dot, S.theta_dot] = (p.Iy - p.Iz) / p.Ix * x[S.psi_dot]
    A[S.theta_dot, S.psi_dot] = (p.Iz - p.Ix) / p.Iy * x[S.phi_dot]
    A[S.psi_dot, S.phi_dot] = (p.Ix - p.Iy) / p.Iz * x[S.theta_dot]
    B[S.z_dot, 0] = cph * cth / p.m
    return LinearModel(A, B, _gravity(p))


ModelFn = Callable[[np.ndarray, np.ndarray, VehicleParams], LinearModel]

#: The models by name, as the controller knows them.
MODELS: dict[str, ModelFn] = {"BL1": bl1, "BL2": bl2, "SDC": sdc}
