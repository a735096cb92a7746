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


def fields(x, n):
    """Splits a (n*20,) reference or (n*6,) state vector into (n, 20|6)."""
    return x.reshape(n, -1)


def read(state, noise):
    """A state reading: ``state`` (..., 6) with ``noise`` (..., 4) added to
    its position and velocity."""
    reading = np.array(state, dtype=float)
    reading[..., layout.POSITION] += noise[..., 0:2]
    reading[..., layout.VELOCITY] += noise[..., 2:4]
    return reading
