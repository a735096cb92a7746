"""The time-varying generalized superellipse formation and its couplings.

Robot i is assigned the point (eqs. 34, 36)

    q_i^d(t) = centre(t) + [a(t) spow(cos phi_i(t), m(t)),
                            b(t) spow(sin phi_i(t), m(t))]

of the superellipse |x/a|^(2/m) + |y/b|^(2/m) = 1 (eq. 33), and a coupling
matrix c_i(t) such that c_1 e_1 = ... = c_n e_n is the formation goal (eq. 6):

- ``inverse_shape``: c_i = A_i^{-1}, A_i = diag(spow(cos phi_i, m),
  spow(sin phi_i, m)) (eq. 37); singular on the axes.
- ``curve_frame``: rows are the unit tangent and the unit outward normal of
  the desired curve at q_i^d (docs/equations.md section 2); orthonormal and never
  singular for m < 2.

Everything is vectorized over robots and differentiated exactly in time with
:mod:`drake_formation.model.jet`. Pure NumPy; no Drake here.
"""

import dataclasses
import math
import typing

import numpy as np

from drake_formation.model import jet
from drake_formation.model.jet import Jet
from drake_formation.model.schedules import Schedule, ScheduleBank, degrees

COUPLINGS = ("inverse_shape", "curve_frame")

# The layout of one robot's reference vector, as the planner outputs it.
REFERENCE_FIELDS = (
    ("q_desired", 2),  # m
    ("v_desired", 2),  # m/s
    ("a_desired", 2),  # m/s^2
    ("c", 4),  # coupling, row-major 2x2
    ("c_dot", 4),  # 1/s
    ("c_ddot", 4),  # 1/s^2
)
REFERENCE_SIZE = sum(size for _, size in REFERENCE_FIELDS)


class FormationError(ValueError):
    """A formation that cannot be tracked as asked (names field and value)."""


@dataclasses.dataclass
class Reference:
    """Desired trajectories and couplings of a set of robots at one time.

    Shapes: q_desired, v_desired, a_desired (n, 2) in m, m/s, m/s^2; c, c_dot,
    c_ddot (n, 2, 2) in 1, 1/s, 1/s^2.
    """

    q_desired: np.ndarray
    v_desired: np.ndarray
    a_desired: np.ndarray
    c: np.ndarray
    c_dot: np.ndarray
    c_ddot: np.ndarray

    def to_vectors(self) -> np.ndarray:
        """Returns (..., n, REFERENCE_SIZE): each robot's reference vector."""
        lead = self.q_desired.shape[:-1]
        return np.concatenate(
            [
                getattr(self, name).reshape((*lead, size))
                for name, size in REFERENCE_FIELDS
            ],
            axis=-1,
        )

    @staticmethod
    def from_vectors(x) -> "Reference":
        """Inverse of :meth:`to_vectors`; x has shape (..., REFERENCE_SIZE)."""
        x = np.asarray(x)
        fields = {}
        start = 0
        for name, size in REFERENCE_FIELDS:
            shape = (2,) if size == 2 else (2, 2)
            fields[name] = x[..., start : start + size].reshape(x.shape[:-1] + shape)
            start += size
        return Reference(**fields)


def _put(out, index, value: Jet) -> None:
    """Writes a jet's value and derivatives into out[0], out[1], out[2]."""
    out[0][index], out[1][index], out[2][index] = value.v, value.d1, value.d2


class SuperellipseFormation:
    """A superellipse formation of n robots (eqs. 33-37).

    Args:
        a, b: radii schedules (m).
        m: exponent schedule (1 ellipse, < 1 rounded rectangle, > 1 diamond).
        phases: one angle schedule per robot (rad).
        center_x, center_y: formation centre schedules (m); default 0.
        coupling: ``inverse_shape`` or ``curve_frame``.
    """

    def __init__(
        self,
        *,
        a: Schedule,
        b: Schedule,
        m: Schedule,
        phases: typing.Sequence[Schedule],
        center_x: Schedule | None = None,
        center_y: Schedule | None = None,
        coupling: str = "inverse_shape",
    ):
        if coupling not in COUPLINGS:
            raise FormationError(
                f"formation.coupling must be one of {COUPLINGS}, got {coupling!r}"
            )
        self.a, self.b, self.m = a, b, m
        self.phases = list(phases)
        self.center_x = center_x or Schedule()
        self.center_y = center_y or Schedule()
        self.coupling = coupling
        self.count = len(self.phases)
        self._phases = ScheduleBank(self.phases)

    def reference(self, t) -> Reference:
        """Returns every robot's desired trajectory and coupling at t (s).

        A scalar t gives arrays (n, 2) and (n, 2, 2); an array of times,
        shape (T,), gives (T, n, 2) and (T, n, 2, 2).
        """
        t = np.asarray(t, dtype=float)
        column = t[..., None]  # broadcasts the shared schedules over robots
        a, b, m, cx, cy = (
            Jet(*s.evaluate(column))
            for s in (self.a, self.b, self.m, self.center_x, self.center_y)
        )
        phi = Jet(*self._phases.evaluate(t))
        cos_phi, sin_phi = jet.cos(phi), jet.sin(phi)
        ax = jet.signed_power(cos_phi, m)
        ay = jet.signed_power(sin_phi, m)
        shape = (3, *phi.v.shape)
        q = np.empty((*shape, 2))
        _put(q, (Ellipsis, 0), a * ax + cx)
        _put(q, (Ellipsis, 1), b * ay + cy)
        c = np.zeros((*shape, 2, 2))
        if self.coupling == "inverse_shape":
            _put(c, (Ellipsis, 0, 0), ax.reciprocal())
            _put(c, (Ellipsis, 1, 1), ay.reciprocal())
        else:
            # The raw tangent d q^d / d phi scaled by |cos|^(1-m) |sin|^(1-m)
            # (a positive factor): smooth and non-zero for m < 2.
            tx = -1.0 * a * jet.signed_power(sin_phi, 2.0 - m)
            ty = b * jet.signed_power(cos_phi, 2.0 - m)
            norm = jet.sqrt(tx * tx + ty * ty)
            tx, ty = tx / norm, ty / norm
            _put(c, (Ellipsis, 0, 0), tx)
            _put(c, (Ellipsis, 0, 1), ty)
            _put(c, (Ellipsis, 1, 0), ty)
            _put(c, (Ellipsis, 1, 1), -1.0 * tx)
        return Reference(q[0], q[1], q[2], c[0], c[1], c[2])

    def check(self, times, *, axis_tolerance_deg: float) -> None:
        """Raises FormationError if the run cannot be tracked at some time.

        Checked at every time in ``times`` (s): an angle within
        ``axis_tolerance_deg`` of an axis under ``inverse_shape`` (c_i
        singular); an angle moving across an axis while m != 1 (the desired
        speed or acceleration is unbounded there for m < 2); ``curve_frame``
        with m >= 2 (its tangent formula needs m < 2).
        """
        times = np.asarray(times, dtype=float)
        tol = math.radians(axis_tolerance_deg)
        m_values = self.m.evaluate(times)[0]
        m_is_one = self.m.is_constant() and self.m.initial == 1.0
        if self.coupling == "curve_frame" and np.any(m_values >= 2.0):
            k = int(np.argmax(m_values >= 2.0))
            raise FormationError(
                f"formation.m must be < 2 with formation.coupling: curve_frame, "
                f"got {m_values[k]:g} at t = {times[k]:g} s"
            )
        for i, phase in enumerate(self.phases):
            phi, phi_dot, _ = phase.evaluate(times)
            # Distance of the angle to the nearest multiple of 90 degrees.
            off_axis = np.abs(
                np.remainder(phi + math.pi / 4, math.pi / 2) - math.pi / 4
            )
            near = off_axis < tol
            if not np.any(near):
                continue
            k = int(np.argmax(near))
            where = (
                f"robot {i} is at {math.degrees(phi[k]):.6g} deg at t = {times[k]:g} s"
            )
            if self.coupling == "inverse_shape":
                raise FormationError(
                    f"formation.phase_deg[{i}]: {where}, within "
                    f"{axis_tolerance_deg:g} deg of an axis, where the inverse_shape "
                    "coupling is singular; use formation.coupling: curve_frame"
                )
            moving = near & (np.abs(phi_dot) > 0.0)
            if np.any(moving) and not (m_is_one or np.all(m_values >= 2.0)):
                k = int(np.argmax(moving))
                raise FormationError(
                    f"formation.phase_deg[{i}]: robot {i} crosses an axis at "
                    f"t = {times[k]:g} s with m = {m_values[k]:g}; the desired "
                    "speed of a moving angle is unbounded there unless m = 1"
                )


def _schedule(value) -> Schedule:
    return value if isinstance(value, Schedule) else Schedule(initial=float(value))


def make_formation(config, count: int) -> SuperellipseFormation:
    """Returns the formation of ``count`` robots that a scenario's
    ``formation`` section describes (:class:`drake_formation.scenario.Formation`:
    radii in m, angles ``phase_deg`` in degrees; a bare number is a constant
    schedule). An empty ``phase_deg`` spaces the robots evenly at
    360 (i + 0.5) / count degrees."""
    phases = config.phase_deg
    if len(phases) == 0:
        phases = [360.0 * (i + 0.5) / count for i in range(count)]
    if len(phases) != count:
        raise FormationError(
            f"formation.phase_deg has {len(phases)} entries, expected "
            f"robots.count = {count}"
        )
    return SuperellipseFormation(
        a=_schedule(config.a),
        b=_schedule(config.b),
        m=_schedule(config.m),
        phases=[degrees(_schedule(phase)) for phase in phases],
        center_x=_schedule(config.center_x),
        center_y=_schedule(config.center_y),
        coupling=config.coupling,
    )
