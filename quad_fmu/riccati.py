"""The continuous algebraic Riccati equation of the controller (paper eq. 14).

    A' L + L A - L B R^-1 B' L + Q = 0,   L = L' > 0,  A - B R^-1 B' L stable.

:func:`solve_care_schur` solves it from scratch (scipy's Schur method).
:class:`RiccatiSolver` is what the controller calls every step: a Newton-Kleinman
iteration warm-started from the previous step's solution, checked (converged,
finite, stabilizing), falling back to the Schur method when a check fails.
Between two sampling instants A and B change little, so from the quadratic
extrapolation of the last three solutions one Newton step usually reaches the
Schur solution to the residual tolerance.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from scipy.linalg.lapack import dgees, dpotrf, dtrsyl

from .errors import QuadFmuError


class RiccatiError(QuadFmuError, ArithmeticError):
    """No stabilizing solution was found."""


@dataclass
class RiccatiSolution:
    """L (n, n), the gain K = R^-1 B' L (m, n), the relative residual and the method."""

    L: np.ndarray
    K: np.ndarray
    residual: float
    method: str


def _fro(M: np.ndarray) -> float:
    return math.sqrt(np.vdot(M, M))


def relative_residual(A, B, Q, R_inv, L, q_norm: float | None = None) -> float:
    """||A'L + LA - L B R^-1 B' L + Q||_F over the sum of the terms' norms
    (``q_norm``: ||Q||_F where the caller has it)."""
    AL = A.T.dot(L)               # ndarray.dot: the product of @, called faster
    LB = L.dot(B)
    quad = LB.dot(R_inv).dot(LB.T)
    res = AL + AL.T
    res -= quad
    res += Q
    if q_norm is None:
        q_norm = _fro(Q)
    return _fro(res) / (2.0 * _fro(AL) + _fro(quad) + q_norm)


def _stabilizing(Acl: np.ndarray) -> bool:
    return bool(np.all(np.linalg.eigvals(Acl).real < 0.0))


def solve_care_schur(A, B, Q, R) -> RiccatiSolution:
    """Stabilizing solution from scratch (``scipy.linalg.solve_continuous_are``).

    Raises
    ------
    RiccatiError
        If scipy fails, or the result is not finite or not stabilizing.
    """
    try:
        L = scipy.linalg.solve_continuous_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise RiccatiError(f"Schur solver failed: {exc}") from None
    if not np.all(np.isfinite(L)):
        raise RiccatiError("Schur solver returned a non-finite solution")
    L = 0.5 * (L + L.T)
    R_inv = np.linalg.inv(R)
    K = R_inv @ B.T @ L
    if not _stabilizing(A - B @ K):
        raise RiccatiError("no stabilizing solution (closed loop not Hurwitz)")
    return RiccatiSolution(L, K, relative_residual(A, B, Q, R_inv, L), "schur")


def _no_sort(wr, wi) -> int:
    return 0


def _lyapunov_stable(Acl: np.ndarray, W: np.ndarray) -> np.ndarray | None:
    """X with Acl' X + X Acl + W = 0, or None if Acl is not Hurwitz.

    Bartels-Stewart on the real Schur form Acl = U T U'; the diagonal of T
    carries the real parts of the eigenvalues, which gives the stability check
    for free.
    """
    T, _, _, _, U, _, info = dgees(_no_sort, Acl, compute_v=1, sort_t=0, overwrite_a=0)
    if info != 0 or not T.diagonal().max() < 0.0:
        return None
    C = U.T.dot(W).dot(U)                 # U' W U (ndarray.dot: @, called faster)
    np.negative(C, out=C)
    Y, scale, info = dtrsyl(T, T, C, trana="T", tranb="N", isgn=1, overwrite_c=1)
    if info < 0 or not math.isfinite(scale) or scale == 0.0:
        return None
    if scale != 1.0:                  # dtrsyl scaled the solution down to avoid overflow
        Y = Y / scale
    X = U.dot(Y).dot(U.T)
    return 0.5 * (X + X.T)


@dataclass
class RiccatiSolver:
    """Warm-started Newton-Kleinman with a Schur fallback.

    Parameters
    ----------
    Q : (n, n) array, symmetric positive definite
    R : (m, m) array, symmetric positive definite
    tol : float
        Newton stops once the relative residual (:func:`relative_residual`)
        of its iterate is at most tol.
    max_iter : int
        Newton steps before giving up and calling the Schur solver.
    warm_start : bool
        False: solve every call from scratch with the Schur method.
    """

    Q: np.ndarray
    R: np.ndarray
    tol: float = 1e-10
    max_iter: int = 10
    warm_start: bool = True
    _R_inv: np.ndarray = field(init=False, repr=False)
    _Q_norm: float = field(init=False, repr=False)
    _L: np.ndarray | None = field(default=None, init=False, repr=False)
    _L_prev: np.ndarray | None = field(default=None, init=False, repr=False)
    _L_prev2: np.ndarray | None = field(default=None, init=False, repr=False)
    newton_steps: int = field(default=0, init=False)
    schur_fallbacks: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        self._R_inv = np.linalg.inv(self.R)
        self._Q_norm = _fro(self.Q)

    def reset(self) -> None:
        """Forget the warm start and the counters."""
        self._L = None
        self._L_prev = None
        self._L_prev2 = None
        self.newton_steps = 0
        self.schur_fallbacks = 0

    @property
    def warm(self) -> np.ndarray | None:
        """The last solution (None: the next call solves from scratch)."""
        return self._L

    @warm.setter
    def warm(self, L: np.ndarray | None) -> None:
        self._L = None if L is None else np.array(L, dtype=float)
        self._L_prev = None
        self._L_prev2 = None

    def get_state(self) -> tuple:
        """Everything the next solve depends on, and the counters (copies)."""
        copy = (lambda M: None if M is None else M.copy())
        return (copy(self._L), copy(self._L_prev), copy(self._L_prev2), self.newton_steps,
                self.schur_fallbacks)

    def set_state(self, state: tuple) -> None:
        copy = (lambda M: None if M is None else M.copy())
        L, L_prev, L_prev2, self.newton_steps, self.schur_fallbacks = state
        self._L, self._L_prev, self._L_prev2 = copy(L), copy(L_prev), copy(L_prev2)

    def solve(self, A: np.ndarray, B: np.ndarray) -> RiccatiSolution:
        """The stabilizing solution for (A, B); raises RiccatiError if none.

        Newton starts from the quadratic extrapolation 3 L_k - 3 L_(k-1) + L_(k-2)
        of the last three solutions (A and B drift smoothly between sampling
        instants, so each earlier solution taken in makes the start one order
        closer), from the linear one 2 L_k - L_(k-1) while only two exist; from
        the last solution if that fails; the Schur method from scratch is the
        fallback.
        """
        sol = None
        if self.warm_start and self._L is not None:
            L, L_prev = self._L, self._L_prev
            if L_prev is not None:
                start = 2.0 * L - L_prev if self._L_prev2 is None else \
                    3.0 * (L - L_prev) + self._L_prev2
                sol = self._newton(A, B, start)
            if sol is None:
                sol = self._newton(A, B, self._L)
            if sol is None:
                self.schur_fallbacks += 1
        if sol is None:
            sol = solve_care_schur(A, B, self.Q, self.R)
        self._L_prev2, self._L_prev, self._L = self._L_prev, self._L, sol.L
        return sol

    def _newton(self, A, B, L) -> RiccatiSolution | None:
        Q, R, R_inv = self.Q, self.R, self._R_inv
        BR = B.dot(R_inv)                 # ndarray.dot: the products of @, called faster
        for _ in range(self.max_iter):
            K = BR.T.dot(L)
            L = _lyapunov_stable(A - B.dot(K), Q + K.T.dot(R).dot(K))
            self.newton_steps += 1
            if L is None or not np.isfinite(L).all():
                return None
            residual = relative_residual(A, B, Q, R_inv, L, self._Q_norm)
            if residual <= self.tol:
                # Kleinman: the previous gain stabilized (checked by the Lyapunov
                # solve) and L > 0 (its Cholesky factorization exists), so the
                # gain of L stabilizes too.
                if dpotrf(L, lower=1, clean=0)[1] != 0:
                    return None
                return RiccatiSolution(L, BR.T.dot(L), residual, "newton")
        return None
