"""Boundary checks with messages that say what was expected and what was found."""
from __future__ import annotations

import math

import numpy as np

from .errors import InputError, ParameterError


def all_finite(v: np.ndarray) -> bool:
    """True if every entry of the 1-D float array v is finite.

    The sum of v's entries as Python floats is NaN or infinite if any entry is,
    and otherwise finite unless it overflows (entries near 1e308), which the
    elementwise test then settles. For the short vectors of a control step this
    takes about a quarter of the time of ``np.isfinite(v).all()`` (0.7 - 0.9 us
    against 3.7 - 4.0 us for 4 to 16 entries, measured here), with the same answer."""
    return math.isfinite(sum(v.tolist())) or bool(np.isfinite(v).all())


def finite_vector(name: str, value, n: int, names: tuple[str, ...] | None = None) -> np.ndarray:
    """``value`` as a float (n,) array; InputError naming the culprit otherwise."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,):
        raise InputError(f"{name} must have shape ({n},), found {arr.shape}")
    if all_finite(arr):
        return arr
    finite = np.isfinite(arr)
    if not finite.all():
        i = int(np.argmin(finite))
        label = f"{name}[{i}]" + (f" ({names[i]})" if names else "")
        raise InputError(f"{label} must be finite, got {arr[i]!r}")
    return arr


def weight_matrix(name: str, value, n: int) -> np.ndarray:
    """A symmetric positive definite (n, n) weight; a scalar or (n,) diagonal is accepted."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = arr * np.eye(n)
    elif arr.ndim == 1 and arr.shape == (n,):
        arr = np.diag(arr)
    if arr.shape != (n, n):
        raise ParameterError(
            f"Incompatible dimensions of {name} matrix; expected ({n}, {n}) but found {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be finite")
    if not np.allclose(arr, arr.T, rtol=1e-12, atol=0.0):
        raise ParameterError(f"{name} must be symmetric")
    try:
        np.linalg.cholesky(arr)
    except np.linalg.LinAlgError:
        eig = np.linalg.eigvalsh(arr).min()
        raise ParameterError(
            f"{name} must be positive definite; its smallest eigenvalue is {eig:.3g}"
        ) from None
    return arr
