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

Everything is vectorized over robots and times, evaluated in one pass (what
does not move is computed once), and differentiated exactly in time with the
jet kernels of :mod:`drake_formation.model.jet`. The schedules are read when
the formation is made. Pure NumPy; no Drake here.
"""

import dataclasses
import math
import typing

import numpy as np

from drake_formation.model import jet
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


# The formation's parameters, by their columns in its schedule bank: a, b,
# m, centre x, centre y, then the angles.
_COLUMNS = {
    "radii": slice(0, 2),
    "exponent": 2,
    "center": slice(3, 5),
    "phases": slice(5, None),
}
_TWO = np.array(2.0)


def _pair(x, n):
    """x (2,) as a contiguous (n, 2) array: NumPy combines arrays of one
    shape faster than it broadcasts."""
    return np.ascontiguousarray(np.broadcast_to(x, (n, 2)))


class SuperellipseFormation:
    """A superellipse formation of n robots (eqs. 33-37).

    Args:
        a, b: radii schedules (m).
        m: exponent schedule (1 ellipse, < 1 rounded rectangle, > 1 diamond).
        phases: one angle schedule per robot (rad).
        center_x, center_y: formation centre schedules (m); default 0.
        coupling: ``inverse_shape`` or ``curve_frame``.

    The schedules are read once, here: whatever depends on them only (their
    grouping, and the parts of the formation that do not move) is computed
    once; :meth:`reference` evaluates the rest in one vectorized pass over
    robots and times, with the jet kernels of :mod:`drake_formation.model.jet`
    (derivatives of constant schedules are known zeros, not computed).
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
        shared = (self.a, self.b, self.m, self.center_x, self.center_y)
        self._bank = ScheduleBank([*shared, *self.phases])
        moving = [not constant for constant in self._bank.is_constant]
        self._moving = {
            name: bool(np.any(moving[index])) for name, index in _COLUMNS.items()
        }
        # What does not move, computed once (at t = 0) with one time's
        # shapes (n, ...), which broadcast over times. Quietly: a formation
        # whose values overflow is the callers' to report (run.check_scenario).
        with np.errstate(all="ignore"):
            self._precompute()

    def _precompute(self):
        n, at_zero = self.count, self._bank.evaluate_stacked(np.float64(0.0))
        self._static = {}
        for name in ("radii", "center"):
            if not self._moving[name]:
                value = at_zero[0, _COLUMNS[name]]
                self._static[name] = (_pair(value, n), None, None)
        if not self._moving["radii"]:
            # [b, a], for the curve frame's tangent (see _vectors).
            radii = at_zero[0, _COLUMNS["radii"]]
            self._static["radii_swapped"] = (_pair(radii[::-1], n), None, None)
        if not self._moving["phases"]:
            self._static["angles"] = self._angles(at_zero)
            if not self._moving["exponent"]:
                self._static["shape"] = self._shape(at_zero, self._static["angles"])
                if not (self._moving["radii"] or self._moving["center"]):
                    self._static["vectors"] = self._vectors(np.float64(0.0))

    def _jet(self, stacked, name):
        """The jet of parameter ``name`` from the bank's output, its shapes
        broadcasting against (..., n, 2); derivatives None when constant."""
        static = self._static.get(name)
        if static is not None:
            return static
        index = _COLUMNS[name]
        if stacked.ndim == 2:  # one time: radii (2,), m a 0-d array
            parts = [stacked[k, index, ...] for k in range(3)]
        elif name == "exponent":
            parts = [stacked[k, :, index, None, None] for k in range(3)]
        else:
            parts = [stacked[k, :, None, index] for k in range(3)]
        return tuple(parts) if self._moving[name] else (parts[0], None, None)

    def _angles(self, stacked):
        """The jet of [cos phi_i, sin phi_i] (..., n, 2), the signed power's
        parts of it (jet.signed_power_parts) and x'^2."""
        phi, phi1, phi2 = (stacked[k, ..., _COLUMNS["phases"]] for k in range(3))
        cos, sin = np.cos(phi), np.sin(phi)
        x = np.empty((*phi.shape, 2))
        x[..., 0], x[..., 1] = cos, sin
        x1 = x2 = x1_squared = None
        if self._moving["phases"]:
            # d/dt [cos, sin] = [-sin, cos] phi'.
            rotated = np.empty_like(x)
            np.negative(sin, out=rotated[..., 0])
            rotated[..., 1] = cos
            phi1, phi2 = phi1[..., None], phi2[..., None]
            x1 = rotated * phi1
            x2 = -x * phi1**2 + rotated * phi2
            x1_squared = x1**2
        return (x, x1, x2), jet.signed_power_parts(x), x1_squared

    def _shape(self, stacked, angles):
        """spow([cos, sin], m) (..., n, 2) and, with curve_frame, also
        spow([cos, sin], 2 - m)."""
        x, parts, x1_squared = angles
        m = self._jet(stacked, "exponent")
        shape = jet.signed_power_of(x, m, parts, x1_squared)
        if self.coupling == "inverse_shape":
            return shape, None
        mv, m1, m2 = m
        exponent = (_TWO - mv, None if m1 is None else -m1, None if m2 is None else -m2)
        return shape, jet.signed_power_of(x, exponent, parts, x1_squared)

    def _vectors(self, t, extra: int = 0) -> np.ndarray:
        """(..., n, REFERENCE_SIZE + extra) at t (s), a scalar or shape (T,);
        the extra columns are zero."""
        lead, n = t.shape, self.count
        out = np.zeros((*lead, n, REFERENCE_SIZE + extra))
        static = self._static.get("vectors")
        if static is not None:
            out[..., :REFERENCE_SIZE] = static
            return out
        stacked = self._bank.evaluate_stacked(t)
        angles = self._static.get("angles")
        if angles is None:
            angles = self._angles(stacked)
        shapes = self._static.get("shape")
        if shapes is None:
            shapes = self._shape(stacked, angles)
        shape, tangent_shape = shapes
        radii = self._jet(stacked, "radii")
        q = jet.mul(radii, shape)
        center = self._jet(stacked, "center")
        for k in range(3):
            value = jet.plus(q[k], center[k])
            if value is not None:
                out[..., 2 * k : 2 * k + 2] = value
        coupling = out[..., 6:18].reshape((*lead, n, 3, 4))
        if self.coupling == "inverse_shape":
            c = jet.reciprocal_of(shape)
            for k in range(3):
                if c[k] is not None:
                    coupling[..., k, ::3] = c[k]
            return out
        # The raw tangent d q^d / d phi scaled by |cos|^(1-m) |sin|^(1-m)
        # (a positive factor), smooth and non-zero for m < 2, is
        # t = [-a spow(sin, 2 - m), b spow(cos, 2 - m)]. Here w = [t_y, -t_x]
        # = [b, a] spow([cos, sin], 2 - m), its length |t| in both columns.
        swapped = self._static.get("radii_swapped")
        if swapped is None:
            swapped = tuple(None if p is None else p[..., ::-1] for p in radii)
        w = jet.mul(swapped, tangent_shape)
        squares = jet.mul(w, w)
        length = jet.sqrt_of(
            tuple(None if p is None else p + p[..., ::-1] for p in squares)
        )
        w = jet.mul(w, jet.reciprocal_of(length))
        # c = [[t_x, t_y], [t_y, -t_x]] / |t| = [[-w_1, w_0], [w_0, w_1]].
        for k in range(3):
            if w[k] is not None:
                np.negative(w[k][..., 1], out=coupling[..., k, 0])
                coupling[..., k, 1:3] = w[k][..., :1]
                coupling[..., k, 3] = w[k][..., 1]
        return out

    def reference_vectors(self, t, *, extra: int = 0) -> np.ndarray:
        """Returns every robot's reference vector at t (s), laid out as
        REFERENCE_FIELDS: shape t.shape + (n, REFERENCE_SIZE + extra), the
        ``extra`` trailing columns zero (for the caller to fill). A scalar t
        and an array of times give the same numbers."""
        t = np.asarray(t, dtype=float)
        if t.ndim <= 1:
            return self._vectors(t, extra)
        out = self._vectors(t.reshape(-1), extra)
        return out.reshape((*t.shape, *out.shape[1:]))

    def reference(self, t) -> Reference:
        """Returns every robot's desired trajectory and coupling at t (s).

        A scalar t gives arrays (n, 2) and (n, 2, 2); an array of times,
        shape (T,), gives (T, n, 2) and (T, n, 2, 2). The arrays are views of
        one :meth:`reference_vectors` array.
        """
        x = self.reference_vectors(t)
        matrix = (*x.shape[:-1], 2, 2)
        return Reference(
            x[..., 0:2],
            x[..., 2:4],
            x[..., 4:6],
            x[..., 6:10].reshape(matrix),
            x[..., 10:14].reshape(matrix),
            x[..., 14:18].reshape(matrix),
        )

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
