"""What the synchronous and heading controllers share: their timing check
and how they split and read the vectors on their ports."""

import numpy as np

from drake_formation.model import law
from drake_formation.systems import layout


def check_timing(mode, period):
    if mode not in law.MODES:
        raise ValueError(f"controller.mode must be one of {law.MODES}, got {mode!r}")
    if mode == "sampled" and not period > 0.0:
        raise ValueError(f"controller.period must be > 0, got {period!r}")


class OneRobot:
    """One robot's port vectors as lists of floats, field by field: the law
    by components (:mod:`drake_formation.model.law`) runs on floats far
    faster than NumPy runs on 2-vectors."""

    @staticmethod
    def fields(vector, size):
        """Returns a (size,) vector's fields: a list of floats."""
        return vector.tolist()

    @staticmethod
    def pack(*components):
        """Returns one vector of per-field components (the inverse)."""
        return list(components)

    @staticmethod
    def divide(a, b):
        """a / b, 0 where b is not positive."""
        return a / b if b > 0.0 else 0.0

    @staticmethod
    def clip(x, limit):
        """x clipped to [-limit, limit]."""
        return min(max(x, -limit), limit)

    @staticmethod
    def rows(fields):
        """Returns fields as a (1, size) array."""
        return np.asarray(fields, dtype=float)[None, :]

    @staticmethod
    def unrows(rows):
        """Returns a (1, size) array's fields (the inverse of ``rows``)."""
        return rows[0].tolist()


class Fleet:
    """n robots' port vectors (robot after robot) as (size, n) arrays: field
    k of every robot is row k."""

    @staticmethod
    def fields(vector, size):
        """Returns a (n * size,) vector's fields: a (size, n) array."""
        return vector.reshape(-1, size).T

    @staticmethod
    def pack(*components):
        """Returns one vector, robot after robot, of per-field (n,) arrays
        (or numbers, the same for every robot)."""
        size = len(components)
        n = max(np.size(c) for c in components)
        out = np.empty(n * size)
        for k, component in enumerate(components):
            out[k::size] = component
        return out

    @staticmethod
    def divide(a, b):
        """a / b, 0 where b is not positive."""
        return np.divide(a, b, out=np.zeros(np.shape(a)), where=b > 0.0)

    clip = staticmethod(lambda x, limit: np.clip(x, -limit, limit))

    @staticmethod
    def rows(fields):
        """Returns fields as an (n, size) array (a copy)."""
        return np.array(fields, dtype=float).T

    @staticmethod
    def unrows(rows):
        """Returns an (n, size) array's fields (the inverse of ``rows``)."""
        return rows.T


def shift(fields, k):
    """Robot i gets robot i-k's fields (k = +-1) of a (size, n) array."""
    if k == 1:
        return np.concatenate([fields[:, -1:], fields[:, :-1]], axis=1)
    return np.concatenate([fields[:, 1:], fields[:, :1]], axis=1)


_X, _Y = layout.POSITION.start, layout.POSITION.start + 1
_VX, _VY = layout.VELOCITY.start, layout.VELOCITY.start + 1
_QD, _VD, _AD = layout.Q_DESIRED.start, layout.V_DESIRED.start, layout.A_DESIRED.start


def errors(ref, x, scale=None):
    """Returns e = q^d - q and e' (pairs) of a robot's reference and state
    fields, times ``scale`` if given."""
    e = [ref[_QD] - x[_X], ref[_QD + 1] - x[_Y]]
    e_dot = [ref[_VD] - x[_VX], ref[_VD + 1] - x[_VY]]
    if scale is not None:
        e = [scale * value for value in e]
        e_dot = [scale * value for value in e_dot]
    return e, e_dot


def acceleration_error(ref, acceleration):
    """Returns e'' = q^d'' - q'' (a pair) given q'' (a pair)."""
    return ref[_AD] - acceleration[0], ref[_AD + 1] - acceleration[1]


def read(state, noise, offset=0):
    """A state reading: ``state``'s fields (6) with ``noise``'s fields
    offset .. offset + 3 added to its position and velocity."""
    reading = list(state)
    reading[_X] = state[_X] + noise[offset]
    reading[_Y] = state[_Y] + noise[offset + 1]
    reading[_VX] = state[_VX] + noise[offset + 2]
    reading[_VY] = state[_VY] + noise[offset + 3]
    return reading
