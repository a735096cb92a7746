"""Vectors and 2x2 matrices by components, and the functions the law needs
beyond + - * / for each kind of scalar.

The law is written once, by components: a 2-vector is a pair (x, y), a 2x2
matrix the 4-tuple (m00, m01, m10, m11) of its rows, and each component is
any scalar that has + - * / (a float, a NumPy array of any shape, and so
also Drake's AutoDiffXd or symbolic Expression). :func:`ops` gives the
functions (sqrt, atan2, where, ...) that suit a component. No Drake here.
"""

import math

import numpy as np


def split(x):
    """Returns the components (x[..., 0], x[..., 1]) of vectors (..., 2)."""
    return x[..., 0], x[..., 1]


def split_matrix(c):
    """Returns the entries (c00, c01, c10, c11) of matrices (..., 2, 2)."""
    return c[..., 0, 0], c[..., 0, 1], c[..., 1, 0], c[..., 1, 1]


def join(v):
    """Returns the vectors (..., 2) of a pair of components."""
    return np.stack(np.broadcast_arrays(*v), axis=-1)


def mv(c, x):
    """Returns c x (components)."""
    return c[0] * x[0] + c[1] * x[1], c[2] * x[0] + c[3] * x[1]


def tmv(c, x):
    """Returns c^T x (components)."""
    return c[0] * x[0] + c[2] * x[1], c[1] * x[0] + c[3] * x[1]


def inv(c):
    """Returns c^{-1} by the adjugate (components)."""
    det = c[0] * c[3] - c[1] * c[2]
    return c[3] / det, -c[1] / det, -c[2] / det, c[0] / det


def matvec(c, x):
    """Returns c x for stacks of 2x2 matrices and 2-vectors."""
    return join(mv(split_matrix(c), split(x)))


def transpose_matvec(c, x):
    """Returns c^T x for stacks of 2x2 matrices and 2-vectors."""
    return join(tmv(split_matrix(c), split(x)))


def inverse(c):
    """Returns c^{-1} of a stack of 2x2 matrices by the adjugate."""
    a, b, c_, d = inv(split_matrix(c))
    return np.stack([join((a, b)), join((c_, d))], axis=-2)


class _FloatOps:
    """The functions the component law needs beyond + - * /, on floats."""

    sqrt = staticmethod(math.sqrt)  # correctly rounded, as np.sqrt

    @staticmethod
    def atan2(y, x):
        # NumPy's own atan2, not math.atan2: they differ in the last bit for
        # about 7% of arguments (measured), and one robot must get the same
        # numbers as a fleet.
        return float(np.arctan2(y, x))

    minimum = staticmethod(min)
    maximum = staticmethod(max)

    @staticmethod
    def where(condition, a, b):
        return a if condition else b


class _ArrayOps:
    """... and on NumPy arrays."""

    atan2 = staticmethod(np.arctan2)
    sqrt = staticmethod(np.sqrt)
    minimum = staticmethod(np.minimum)
    maximum = staticmethod(np.maximum)
    where = staticmethod(np.where)


def _quiet(function):
    # At e = 0 the derivatives of sqrt |e|^2 and atan2(e_y, e_x) are 0/0;
    # the dead band's branch discards them, so their warnings are noise.
    def quiet(*args):
        with np.errstate(invalid="ignore", divide="ignore"):
            return function(*args)

    return staticmethod(quiet)


class _ObjectOps(_FloatOps):
    """... and on one AutoDiffXd or Expression (NumPy's functions call the
    object's own; a comparison of Expressions is a Formula, so the dead
    bands and saturations cannot be evaluated symbolically)."""

    atan2 = _quiet(np.arctan2)
    sqrt = _quiet(np.sqrt)


class _ObjectArrayOps(_ArrayOps):
    """... and on NumPy arrays of them."""

    atan2 = _quiet(np.arctan2)
    sqrt = _quiet(np.sqrt)


def ops_of(x):
    if isinstance(x, float):
        return _FloatOps
    if isinstance(x, np.ndarray):
        return _ObjectArrayOps if x.dtype == object else _ArrayOps
    return _ObjectOps


def wrap_angle(x):
    """Returns x wrapped to (-pi, pi] (rad)."""
    return np.pi - np.remainder(np.pi - x, 2.0 * np.pi)


def wrap_angle_terms(x):
    # Python's float % has np.remainder's sign convention.
    if isinstance(x, float):
        return math.pi - (math.pi - x) % (2.0 * math.pi)
    if isinstance(x, np.ndarray) and x.dtype != object:
        return wrap_angle(x)
    # AutoDiffXd has no %: the same wrap as x + 2 pi floor((pi - x) / 2 pi).
    return x + 2.0 * np.pi * np.floor((np.pi - x) / (2.0 * np.pi))
