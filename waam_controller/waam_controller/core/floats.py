"""The one parse of a control tick's inputs: vectors and matrices of any kind (lists,
tuples, arrays, garbage) into Python floats, without numpy where they already are floats.

- `pair` / `quad`: a float64 array of shape (2,) / (2, 2), or a list or tuple of two
  floats, as Python floats; None for anything else (the caller converts it then). Values
  are not checked (NaN passes).
- `vector_floats` / `matrix_floats`: the same, finite or None, converting anything else
  with numpy (`as_vector` / `as_matrix`); they never raise.
"""
import math
from typing import Any, Optional, Tuple

import numpy as np

_NDARRAY = np.ndarray
_F64 = np.dtype(float)
_isfinite = math.isfinite


def pair(x):
    """x as two Python floats when it is a float64 array of shape (2,) or a list / tuple of
    two floats; None otherwise."""
    if type(x) is _NDARRAY:
        if x.dtype == _F64 and x.shape == (2,):
            return x.tolist()
    elif (type(x) is list or type(x) is tuple) and len(x) == 2:
        if type(x[0]) is float and type(x[1]) is float:
            return x
    return None


def quad(x):
    """A float64 array of shape (2, 2) as four Python floats (row major), else None."""
    if type(x) is _NDARRAY and x.dtype == _F64 and x.shape == (2, 2):
        (a, b), (c, d) = x.tolist()
        return a, b, c, d
    return None


def as_vector(x: Any, n: int = 2) -> Optional[np.ndarray]:
    """Return x as a finite float vector of length n, or None if it is not one (never raises)."""
    try:
        with np.errstate(all='ignore'):
            v = np.array(x, dtype=float).reshape(-1)
    except Exception:  # noqa: B902 -- garbage of any kind is 'not a vector'
        return None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        return None
    return v


def as_matrix(x: Any) -> Optional[np.ndarray]:
    """Return x as a finite 2x2 float matrix, or None if it is not one (never raises)."""
    try:
        with np.errstate(all='ignore'):
            m = np.array(x, dtype=float)
    except Exception:  # noqa: B902 -- garbage of any kind is 'not a matrix'
        return None
    if m.shape != (2, 2) or not np.all(np.isfinite(m)):
        return None
    return m


def vector_floats(x: Any) -> Optional[Tuple[float, float]]:
    """as_vector(x) as a pair of Python floats, or None (never raises)."""
    p = pair(x)
    if p is not None:
        a, b = p
        return (a, b) if _isfinite(a) and _isfinite(b) else None
    v = as_vector(x)
    return None if v is None else tuple(v.tolist())


def matrix_floats(x: Any) -> Optional[Tuple[float, float, float, float]]:
    """as_matrix(x) as four Python floats, row major, or None (never raises)."""
    q = quad(x)
    if q is not None:
        a, b, c, d = q
        if _isfinite(a) and _isfinite(b) and _isfinite(c) and _isfinite(d):
            return a, b, c, d
        return None
    m = as_matrix(x)
    return None if m is None else tuple(m.reshape(4).tolist())
