"""Time schedules x(t) with exact first and second derivatives.

A schedule moves a formation parameter (a radius, the exponent m, a robot's
angle, a centre coordinate) from ``initial`` to ``final``:

- ``constant``:    x(t) = x0
- ``exponential``: x(t) = x0 + (xf - x0) (1 - exp(-rate t))         (eq. 35)
- ``rational``:    x(t) = x0 + (xf - x0) g(rate t),
                   g(s) = s / (s + exp(1 - s))                         (eqs. 39-43)

Both non-constant profiles start at x0 (g(0) = 0) and tend to xf. Pure NumPy;
no Drake here.
"""

import dataclasses
import math
import typing

import numpy as np

PROFILES = ("constant", "exponential", "rational")


@dataclasses.dataclass
class Schedule:
    """A scalar schedule; in YAML a bare number means a constant.

    Fields:
        initial: the value at t = 0 (unit of the scheduled quantity).
        final: the limit as t -> inf; ``None`` means ``initial``.
        profile: one of ``constant``, ``exponential``, ``rational``.
        rate: time scale of the transition, 1/s (the paper uses 1).
    """

    initial: float = 0.0
    final: float | None = None
    profile: str = "constant"
    rate: float = 1.0

    def final_value(self) -> float:
        return self.initial if self.final is None else self.final

    def is_constant(self) -> bool:
        return self.profile == "constant" or self.final_value() == self.initial

    def evaluate(self, t):
        """Returns (x, x', x'') at time(s) t (s), as float arrays shaped like t."""
        return evaluate_schedule(
            profile=self.profile,
            initial=self.initial,
            final=self.final_value(),
            rate=self.rate,
            t=t,
        )


def rational_profile(s):
    """Returns (g, dg/ds, d2g/ds2) of g(s) = s / (s + exp(1 - s)), eqs. 39-43.

    With h = exp(1 - s) and D = s + h: g' = h (1 + s) / D^2 and
    g'' = -h (s D + 2 (1 + s)(1 - h)) / D^3. D > 0 for s >= 0.
    """
    s = np.asarray(s, dtype=float)
    h = np.exp(1.0 - s)
    d = s + h
    g = s / d
    g1 = h * (1.0 + s) / d**2
    g2 = -h * (s * d + 2.0 * (1.0 + s) * (1.0 - h)) / d**3
    return g, g1, g2


def evaluate_schedule(*, profile, initial, final, rate, t):
    """Returns (x, x', x'') of a schedule at time(s) t (s).

    Units: x in the scheduled quantity's unit, x' per second, x'' per second
    squared. See the module docstring for the profiles (eqs. 35, 39-43).
    ``initial``, ``final`` and ``rate`` may be arrays that broadcast with t.
    """
    t = np.asarray(t, dtype=float)
    delta = np.subtract(final, initial)
    if profile == "constant" or np.all(delta == 0.0):
        x = np.broadcast_to(initial, np.broadcast_shapes(t.shape, np.shape(initial)))
        return (
            np.array(x, dtype=float),
            np.zeros_like(x, dtype=float),
            np.zeros_like(x, dtype=float),
        )
    if profile == "exponential":
        decay = np.exp(-rate * t)
        return (
            initial + delta * (1.0 - decay),
            delta * rate * decay,
            -delta * rate**2 * decay,
        )
    if profile == "rational":
        g, g1, g2 = rational_profile(rate * t)
        return (initial + delta * g, delta * rate * g1, delta * rate**2 * g2)
    raise ValueError(f"profile must be one of {PROFILES}, got {profile!r}")


class ScheduleBank:
    """k schedules evaluated together: one NumPy call per profile in use.

    ``evaluate(t)`` returns (x, x', x'') of shape t.shape + (k,), equal to
    evaluating each schedule on its own.
    """

    def __init__(self, schedules: typing.Sequence[Schedule]):
        schedules = list(schedules)
        self.count = len(schedules)
        self._constant = np.array([s.initial for s in schedules], dtype=float)
        self._groups = []
        for profile in ("exponential", "rational"):
            index = np.array(
                [
                    k
                    for k, s in enumerate(schedules)
                    if s.profile == profile and not s.is_constant()
                ],
                dtype=int,
            )
            if index.size:
                picked = [schedules[k] for k in index]
                self._groups.append(
                    (
                        profile,
                        index,
                        np.array([s.initial for s in picked]),
                        np.array([s.final_value() for s in picked]),
                        np.array([s.rate for s in picked]),
                    )
                )

    def evaluate(self, t):
        t = np.asarray(t, dtype=float)
        shape = (*t.shape, self.count)
        x = np.broadcast_to(self._constant, shape).copy()
        d1, d2 = np.zeros(shape), np.zeros(shape)
        for profile, index, initial, final, rate in self._groups:
            values = evaluate_schedule(
                profile=profile,
                initial=initial,
                final=final,
                rate=rate,
                t=t[..., None],
            )
            x[..., index], d1[..., index], d2[..., index] = values
        return x, d1, d2


def degrees(schedule: Schedule) -> Schedule:
    """Returns ``schedule`` (in degrees) converted to radians."""
    return dataclasses.replace(
        schedule,
        initial=math.radians(schedule.initial),
        final=None if schedule.final is None else math.radians(schedule.final),
    )
