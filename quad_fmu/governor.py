"""A reference governor that keeps the predicted rotor speeds inside their envelope.

The paper's open problem is to respect the input constraints u in U. Instead of
changing Q and R step by step, the governor changes the reference the controller
is given. Each step, with the linear model (A, B, e) and the gain K of this step,
the controller's reference r_c moves toward the true reference r by the largest
fraction kappa in [0, 1],

    r_c <- r_c + kappa (r - r_c),

for which the predicted linear closed loop keeps every squared rotor speed in
[0, w_max^2] over a horizon T. The steady state is linear in the reference, so
with [x_s0; u_s0] the steady state for r_c and [X; U] the change of the steady
state per unit of (r - r_c) (F [X; U] = [0; r - r_c]), the prediction is

    z(t)   = exp((A - B K) t) (x_k - x_s0 - kappa X)
    u(t)   = u_s0 + kappa U - K z(t)
    w^2(t) = M^-1 u(t) = a(t) + kappa b(t),

affine in kappa. :func:`largest_fraction` finds the largest kappa with
0 <= a_j + kappa b_j <= w_max^2 at every sampled time t_j = j T / N,
j = 0 .. N (j = 0 is the command sent now), by a ratio test: no QP. A
constraint that kappa = 0 already violates does not forbid kappa > 0 when
kappa moves it toward the envelope; when it moves it away, kappa = 0.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

#: Most sampled times a prediction may have: a step costs O(points) (about 1 ms in C
#: and 13 ms in Python at this many), so a larger count would stall the host's loop.
GOVERNOR_POINTS_MAX = 10_000


def largest_fraction(a: np.ndarray, b: np.ndarray, top) -> float:
    """Largest kappa in [0, 1] with 0 <= a + kappa b <= top (elementwise; module docstring).

    Parameters
    ----------
    a, b : arrays of the same shape
        The prediction at kappa = 0 and its change per unit kappa.
    top : float or array broadcasting to a
        Upper bound (w_max^2); the lower bound is 0.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    room = np.where(b > 0.0, top - a, a)          # distance to the bound b moves toward
    speed = np.abs(b)
    # room / speed where b moves the prediction (nan where a or b is nan), inf where it
    # does not.
    ratio = np.divide(room, speed, out=np.full(room.shape, np.inf), where=speed != 0.0)
    if (ratio < 0.0).any():                       # already outside, and moving further out
        return 0.0
    k = float(ratio.min())
    return min(k, 1.0) if k >= 0.0 else 0.0       # nan: no prediction, so no move


@lru_cache(maxsize=8)
def _identity(n: int) -> np.ndarray:
    eye = np.eye(n)
    eye.flags.writeable = False
    return eye


def closed_loop_transition(A: np.ndarray, B: np.ndarray, K: np.ndarray, h: float) -> np.ndarray:
    """exp((A - B K) h): the closed loop's transition over one prediction interval.

    Scaling and squaring with a degree-8 Taylor polynomial (relative error below
    1e-9 after scaling the 1-norm to 1/2), a tenth of the cost of
    ``scipy.linalg.expm`` at 12 x 12, which matters at one call per control step.
    """
    M = A - B.dot(K)                  # ndarray.dot: the products of @, called faster
    M *= h
    norm = float(np.abs(M).sum(axis=0).max())
    if not math.isfinite(norm):                   # (A - B K) h overflowed
        return np.full_like(M, np.nan)
    s = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    if s:
        M /= 2.0 ** s
    eye = _identity(M.shape[0])
    T = M / 8.0
    T += eye
    for k in (7, 6, 5, 4, 3, 2, 1):           # Horner: T <- I + M T / k
        T = M.dot(T)
        T /= k
        T += eye
    for _ in range(s):
        T = T.dot(T)
    return T


def predict_rotor_squares(Phi: np.ndarray, K: np.ndarray, M_inv: np.ndarray,
                          z0: np.ndarray, u_s0: np.ndarray, X: np.ndarray, U: np.ndarray,
                          n: int) -> tuple[np.ndarray, np.ndarray]:
    """(a, b): w^2(t_j) = a_j + sum_i kappa_i b_j,i for j = 0 .. n.

    z0 = x_k - x_s0; Phi = exp((A - B K) T / n); X (12, m), U (4, m): the steady
    state's change per reference component moved (m columns, one per output;
    a single column for one common kappa). Returns a (n + 1, 4) and
    b (m, n + 1, 4).
    """
    X = X.reshape(X.shape[0], -1)
    U = U.reshape(U.shape[0], -1)
    # Rows M^-1 K Phi^j for j = 0 .. n, by doubling: the first `count` blocks times
    # P = Phi^count give the next ones, then P is squared.
    S = np.empty((4 * (n + 1), K.shape[1]))
    S[:4] = M_inv.dot(K)              # ndarray.dot: the products of @, called faster
    P = Phi
    count = 1
    while count < n + 1:
        new = min(count, n + 1 - count)
        S[4 * count:4 * (count + new)] = S[:4 * new].dot(P)
        count += new
        if count < n + 1:
            P = P.dot(P)
    Z = np.empty((z0.shape[0], 1 + X.shape[1]))
    Z[:, 0] = z0
    Z[:, 1:] = X
    W = S.dot(Z)                                   # (4 (n+1), 1+m)
    a = M_inv.dot(u_s0)[None, :] - W[:, 0].reshape(n + 1, 4)
    b = M_inv.dot(U).T[:, None, :] + W[:, 1:].T.reshape(-1, n + 1, 4)
    return a, b
