"""What every picture of a run shares: robot colours, the log row nearest a
time, the desired curve, and hiding abandoned robots.

Used by :mod:`~drake_formation.plots.figures`,
:mod:`~drake_formation.plots.animation` and the notebooks, so that a robot
has the same colour and the desired curve the same shape in all of them.

The palette is the figures': matplotlib's ``tab10`` for up to
:data:`FEW_ROBOTS` robots (distinct hues, one legend entry each), ``viridis``
sampled evenly from robot 0 to robot n - 1 for more (perceptually uniform
and colour-blind safe, read with a colour bar of robot indices).
"""

import math

import matplotlib
import numpy as np

from drake_formation.model.formation import SuperellipseFormation, make_formation
from drake_formation.model.schedules import Schedule

# Robot counts up to this get distinct colours and a legend; more get a
# colour map and a colour bar.
FEW_ROBOTS = 10
# The colour maps of few and of many robots.
FEW_COLORMAP = "tab10"
MANY_COLORMAP = "viridis"


def robot_colors(n: int) -> np.ndarray:
    """Returns (n, 4) RGBA colours, one per robot: :data:`FEW_COLORMAP`'s
    first n for n <= :data:`FEW_ROBOTS`, else :data:`MANY_COLORMAP` at
    i / (n - 1)."""
    if n <= FEW_ROBOTS:
        few = matplotlib.colormaps[FEW_COLORMAP].colors[:n]
        return np.array([(*rgb, 1.0) for rgb in few]).reshape(n, 4)
    cmap = matplotlib.colormaps[MANY_COLORMAP]
    return np.array(cmap(np.arange(n) / (n - 1)))


def nearest_rows(t, times) -> np.ndarray:
    """Returns, for each time in ``times`` (s), the index of the nearest log
    time in the sorted array ``t`` (s); the earlier one on a tie."""
    t = np.asarray(t, dtype=float)
    times = np.atleast_1d(np.asarray(times, dtype=float))
    if len(t) == 1:
        return np.zeros(len(times), dtype=int)
    right = np.clip(np.searchsorted(t, times), 1, len(t) - 1)
    left = right - 1
    closer_left = np.abs(times - t[left]) <= np.abs(t[right] - times)
    return np.where(closer_left, left, right)


def nearest_row(t, time: float) -> int:
    """Returns the index of the log time in the sorted array ``t`` (s)
    nearest ``time`` (s)."""
    return int(nearest_rows(t, [time])[0])


def desired_curves(scenario, times, *, points: int = 720) -> np.ndarray:
    """Returns the scenario's whole desired curve at each time (s):
    (len(times), points + 1, 2) in m.

    The points are the formation's own desired positions (eq. 34) at the
    angles 2 pi k / points, k = 0..points, so the curve is exactly the one
    the robots are asked to track, and closed (the angle 2 pi is the angle
    0).
    """
    f = make_formation(scenario.formation, scenario.robots.count)
    angles = np.linspace(0.0, 2.0 * math.pi, points + 1)
    curve = SuperellipseFormation(
        a=f.a,
        b=f.b,
        m=f.m,
        phases=[Schedule(initial=float(phi)) for phi in angles],
        center_x=f.center_x,
        center_y=f.center_y,
        coupling="curve_frame",
    )
    times = np.atleast_1d(np.asarray(times, dtype=float))
    # Only q^d is used; the coupling the reference also computes may be
    # singular on the axes (inverse_shape) or for m >= 2 (curve_frame).
    with np.errstate(all="ignore"):
        q = curve.reference(times).q_desired
    return q.reshape(len(times), points + 1, 2)


def active_only(values, active) -> np.ndarray:
    """Returns float ``values`` (T, n, ...) with NaN where a robot is
    abandoned (``active`` (T, n) == 0), so that plots leave it out."""
    values = np.array(values, dtype=float)
    mask = np.asarray(active) > 0
    mask = mask.reshape(mask.shape + (1,) * (values.ndim - mask.ndim))
    return np.where(mask, values, np.nan)


__all__ = [
    "FEW_COLORMAP",
    "FEW_ROBOTS",
    "MANY_COLORMAP",
    "active_only",
    "desired_curves",
    "nearest_row",
    "nearest_rows",
    "robot_colors",
]
