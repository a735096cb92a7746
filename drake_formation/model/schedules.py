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

# 1 and 2 as 0-d arrays: NumPy combines these with small arrays faster than
# Python floats, with the same result.
_ONE, _TWO = np.array(1.0), np.array(2.0)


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
    """k schedules evaluated together, in one vectorized pass.

    ``evaluate(t)`` returns (x, x', x'') of shape t.shape + (k,), equal to
    evaluating each schedule on its own (the same operations on the same
    numbers); :meth:`evaluate_stacked` returns them as one array. Whatever
    depends on the schedules only (their grouping by profile, the
    coefficients delta rate and delta rate^2, the constants) is computed
    here, once. ``is_constant[j]`` says whether schedule j is constant.
    """

    def __init__(self, schedules: typing.Sequence[Schedule]):
        schedules = list(schedules)
        self.count = len(schedules)
        self.is_constant = [s.is_constant() for s in schedules]
        for s in schedules:
            if not s.is_constant() and s.profile not in PROFILES:
                raise ValueError(
                    f"profile must be one of {PROFILES}, got {s.profile!r}"
                )
        groups = [
            [
                k
                for k, s in enumerate(schedules)
                if s.profile == p and not s.is_constant()
            ]
            for p in ("exponential", "rational")
        ]
        constant = [k for k in range(self.count) if self.is_constant[k]]
        # Columns: the exponential schedules, the rational ones, the constants.
        order = [*groups[0], *groups[1], *constant]
        inverse = np.argsort(np.array(order, dtype=int))
        self._inverse = None if order == sorted(order) else inverse
        self._constant = slice(self.count - len(constant), self.count)
        self._template = np.zeros((3, self.count))
        self._template[0, self._constant] = [schedules[k].initial for k in constant]
        # Per group: its columns, rate (negated for the exponential), initial
        # value, delta = final - initial and the coefficients of x' and x''
        # (delta rate and -/+ delta rate^2), computed as Schedule.evaluate
        # does (Python floats).
        self._groups = []
        start = 0
        for profile, index in zip(("exponential", "rational"), groups, strict=True):
            if not index:
                continue
            picked = [schedules[k] for k in index]
            rates = [float(s.rate) for s in picked]
            deltas = [s.final_value() - s.initial for s in picked]
            sign = -1.0 if profile == "exponential" else 1.0
            pairs = list(zip(deltas, rates, strict=True))
            self._groups.append(
                (
                    profile,
                    slice(start, start + len(index)),
                    sign * np.array(rates),
                    np.array([s.initial for s in picked], dtype=float),
                    np.array(deltas, dtype=float),
                    np.array([d * r for d, r in pairs]),
                    np.array([sign * d * r**2 for d, r in pairs]),
                )
            )
            start += len(index)

    def evaluate_stacked(self, t) -> np.ndarray:
        """Returns x, x', x'' of every schedule at t (s) as one array: shape
        (3, k) for one time (t a scalar), (3, T, k) for times of shape (T,)."""
        t = np.asarray(t, dtype=float)
        if t.ndim == 0:
            out, at = self._template.copy(), t
        else:
            out, at = np.empty((3, t.shape[0], self.count)), t[:, None]
            out[:, :, self._constant] = self._template[:, None, self._constant]
        x, d1, d2 = out
        for profile, columns, rate, initial, delta, k1, k2 in self._groups:
            if profile == "exponential":
                # rate holds -rate: exp(-rate t).
                decay = np.exp(rate * at)
                np.add(initial, delta * (_ONE - decay), out=x[..., columns])
                np.multiply(k1, decay, out=d1[..., columns])
                np.multiply(k2, decay, out=d2[..., columns])
            else:
                # rational_profile's operations, with 1 + s computed once.
                s = rate * at
                h = np.exp(_ONE - s)
                d = s + h
                one_s = _ONE + s
                np.add(initial, delta * (s / d), out=x[..., columns])
                np.multiply(k1, h * one_s / d**2, out=d1[..., columns])
                g2 = -h * (s * d + _TWO * one_s * (_ONE - h)) / d**3
                np.multiply(k2, g2, out=d2[..., columns])
        return out if self._inverse is None else out[..., self._inverse]

    def evaluate(self, t):
        t = np.asarray(t, dtype=float)
        out = self.evaluate_stacked(t.reshape(-1))
        out = out.reshape((3, *t.shape, self.count))
        return out[0], out[1], out[2]


def degrees(schedule: Schedule) -> Schedule:
    """Returns ``schedule`` (in degrees) converted to radians."""
    return dataclasses.replace(
        schedule,
        initial=math.radians(schedule.initial),
        final=None if schedule.final is None else math.radians(schedule.final),
    )
