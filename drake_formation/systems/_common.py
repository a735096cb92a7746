"""What the systems share: scalar-type templates, the controllers' timing
check and how they split and read the vectors on their ports."""

import contextlib
import inspect
import math
import sys

import numpy as np
from pydrake.common import cpp_template
from pydrake.common.value import Value
from pydrake.systems.framework import BasicVector_, LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem

from drake_formation.model import law
from drake_formation.systems import layout


def scalar_template(mixin):
    """Returns the TemplateSystem ``<Name>_`` of a LeafSystem written as a
    ``mixin`` class ``_<Name>``: its instantiation for a scalar type T
    (float, AutoDiffXd, symbolic Expression) is ``mixin`` on
    ``LeafSystem_[T]``, constructed by ``mixin._declare(self, **options)``
    with ``self._T`` set; a scalar-converted copy is declared again from the
    same options, so Drake's ``ToAutoDiffXd``, ``ToSymbolic`` and ``Clone``
    work. ``<Name>_[None]`` is the float system."""
    name = mixin.__name__.lstrip("_") + "_"

    @TemplateSystem.define(name, scope=sys.modules[mixin.__module__])
    def template(T):
        class Impl(mixin, LeafSystem_[T]):
            __doc__ = mixin.__doc__

            def _construct(self, converter=None, **options):
                LeafSystem_[T].__init__(self, converter)
                self._T, self._options = T, options
                mixin._declare(self, **options)

            def _construct_copy(self, other, converter=None):
                Impl._construct(self, converter=converter, **other._options)

        return Impl

    with _frames_for_modules():
        template[None]  # the float system, which every module names at import
    return template


@contextlib.contextmanager
def _frames_for_modules():
    """Within it, pydrake finds the module of a caller from its frame
    alone. Its templates find it with ``inspect.stack()``, which reads the
    source of every frame on the stack, a large share of every process's
    import (benchmarks/RESULTS.md); the module found is the same."""
    original = getattr(cpp_template, "_get_module_from_stack", None)
    if original is None:  # another pydrake: nothing to speed up
        yield
        return
    cpp_template._get_module_from_stack = lambda frame=2: inspect.getmodule(
        sys._getframe(frame)
    )
    try:
        yield
    finally:
        cpp_template._get_module_from_stack = original


def declare_cache(system, name: str, calc, prerequisites):
    """Declares and returns a cache entry ``name`` holding any Python object,
    computed by ``calc(context, value)`` (``value.set_value(...)``) and
    invalidated by the tickets ``prerequisites``."""
    return system.DeclareCacheEntry(
        name,
        ValueProducer(allocate=Value(object()).Clone, calc=calc),
        set(prerequisites),
    )


def declare_memo(system, make):
    """Declares and returns a cache entry that nothing invalidates, holding
    ``make()``: a memo of a pure function that lives in each Context (so
    that Contexts do not evict each other's) and is mutated in place."""
    return declare_cache(
        system,
        "memo",
        lambda context, value: value.set_value(make()),
        {system.nothing_ticket()},
    )


class Parameterized:
    """A mixin for a system whose numeric parameter vector 0 is laid out
    field by field (a layout of (name, size) with size an int, or "n" for
    one per robot)."""

    def _declare_parameters(self, layout_, count: int, **values) -> None:
        """Declares parameter vector 0 of ``values`` laid out by ``layout_``."""
        self._declare_layout(layout_, count)
        self.DeclareNumericParameter(
            BasicVector_[self._T](pack_parameters(self._slices, values))
        )

    def _declare_layout(self, layout_, count: int) -> None:
        """Names the fields of parameter vector 0 (declared by the caller)."""
        self._slices = _layout_slices(layout_, count)
        self._shared = frozenset(name for name, size in layout_ if size != "n")

    def _declare_draws(self, count: int) -> None:
        """Declares the ``draws`` input (layout.DRAW_SIZE per robot, from
        systems.uncertainty): a drawn controller gain (not NaN) replaces
        this system's parameter of its name. Declare it after the system's
        other inputs."""
        from drake_formation.scenario import GAIN_DRAWS

        self._draws_port = self.DeclareVectorInputPort(
            "draws", layout.DRAW_SIZE * count
        )
        self._drawn_gains = [
            (layout.DRAWN_GAINS.start + k, self._slices[name])
            for k, name in enumerate(GAIN_DRAWS)
            if name in self._slices
        ]

    def get_draws_input_port(self):
        """The ``draws`` input, or None (no drawn gains)."""
        return getattr(self, "_draws_port", None)

    def _with_drawn_gains(self, context, p):
        """Returns the parameter vector ``p`` with the drawn gains in it."""
        port = getattr(self, "_draws_port", None)
        if port is None:
            return p
        draws = as_float(port.Eval(context)).reshape(-1, layout.DRAW_SIZE)
        p = np.array(p, copy=True)
        for column, part in self._drawn_gains:
            value = draws[:, column]
            p[part] = np.where(np.isnan(value), p[part], value)
        return p

    def parameter_slices(self) -> dict:
        """Where each parameter sits in the numeric parameter vector 0 of
        this system's Context: {name: slice}."""
        return dict(self._slices)

    def shared_parameters(self) -> frozenset:
        """The names of the parameters that are one number for all the
        robots this system serves."""
        return self._shared

    def parameter_values(self, context) -> dict:
        """Returns {name: (size,) float array}: the parameters this system
        computes with in ``context`` (its own, double), drawn gains in."""
        p = self._with_drawn_gains(
            context, np.array(context.get_numeric_parameter(0).value(), dtype=float)
        )
        return {name: p[part].copy() for name, part in self._slices.items()}

    def set_numbers(self, context, **numbers) -> None:
        """Writes the constructor's numbers (its parameters, by name: all
        of them, units as there) into ``context`` (this system's). Systems
        with other numbers (a state's start) say so in their own."""
        self.set_parameters(context, **numbers)

    def set_parameters(self, context, **values) -> None:
        """Writes ``values`` (every field of the layout, by name: a number,
        or one per robot) into numeric parameter vector 0 of ``context``
        (this system's Context, double)."""
        context.get_mutable_numeric_parameter(0).SetFromVector(
            pack_parameters(self._slices, values)
        )


def _layout_slices(layout_, count: int) -> dict:
    """Returns {name: slice} of a numeric parameter vector laid out as
    ``layout_`` ((name, size) with size an int, or "n" for one per robot)
    for ``count`` robots."""
    out, start = {}, 0
    for name, size in layout_:
        size = count if size == "n" else size
        out[name] = slice(start, start + size)
        start += size
    return out


def pack_parameters(slices: dict, values: dict) -> np.ndarray:
    """Returns the parameter vector of ``values`` ({name: a number, or one
    per robot}, numbers broadcast) laid out by ``slices``."""
    if set(values) != set(slices):
        raise TypeError(
            f"parameters {sorted(values)} are not those of the layout, {sorted(slices)}"
        )
    out = np.empty(max(part.stop for part in slices.values()))
    for name, part in slices.items():
        out[part] = np.broadcast_to(
            np.asarray(values[name], dtype=float), (part.stop - part.start,)
        )
    return out


def ops(T, one_robot: bool):
    """The port-vector helpers of a system of scalar type T: for one robot
    or a fleet, on floats or on objects (AutoDiffXd, Expression)."""
    if T is float:
        return OneRobot if one_robot else Fleet
    return OneRobotObjects if one_robot else FleetObjects


def as_float(values) -> np.ndarray:
    """Returns the float values of an array of any scalar type (for the
    quantities a system only compares or looks up, such as times): a float
    array itself (a port's view: not to be written), else a new array."""
    values = np.asarray(values)
    if values.dtype != object:
        return values.astype(float, copy=False)
    return np.array([_value(v) for v in values.ravel()]).reshape(values.shape)


def _value(x) -> float:
    if isinstance(x, float | int):
        return float(x)
    if hasattr(x, "value"):  # AutoDiffXd
        return float(x.value())
    return float(x.Evaluate())  # a constant symbolic Expression


_DEGREES, _RADIANS = 180.0 / math.pi, math.pi / 180.0


def drawn_start(x, draws):
    """Returns the states ``x`` (n, 6) moved by the initial offsets of
    ``draws`` (n, layout.DRAW_SIZE): x and y plus the offsets (m), the
    heading in degrees plus its offset (deg), back in radians. The same
    arithmetic as a scenario whose start has the offsets in it (NumPy's
    degrees and radians are these products), so both start alike to the
    last bit."""
    x = np.array(x, copy=True)
    offset = draws[:, layout.INITIAL_OFFSET]
    x[:, layout.POSITION] = x[:, layout.POSITION] + offset[:, 0:2]
    x[:, layout.HEADING] = (x[:, layout.HEADING] * _DEGREES + offset[:, 2]) * _RADIANS
    return x


def time(context) -> float:
    """The Context's time as a float, s (a symbolic time must be constant)."""
    t = context.get_time()
    return t if isinstance(t, float) else _value(t)


def sample_index(t: float, period: float) -> int | None:
    """Returns k where t (s) is the sample time k h of the period h (s), to
    rounding (1e-12 relative), else None."""
    k = round(t / period)
    return k if abs(t - k * period) <= 1e-12 * max(1.0, abs(t)) else None


def check_timing(mode, period):
    if mode not in law.MODES:
        raise ValueError(f"controller.mode must be one of {law.MODES}, got {mode!r}")
    if mode == "sampled" and not period > 0.0:
        raise ValueError(f"controller.period must be > 0, got {period!r}")


class OneRobot:
    """One robot's port vectors as lists of floats, field by field: the law
    by components (:mod:`drake_formation.model.law`) runs on floats far
    faster than NumPy runs on 2-vectors."""

    dtype = float

    @staticmethod
    def parameters(context):
        """The system's numeric parameter vector (a view)."""
        return context.get_numeric_parameter(0).value()

    @staticmethod
    def group(values, k):
        """Discrete-state group k of ``values`` (a view)."""
        return values.value(k)

    @staticmethod
    def values(vector):
        """A BasicVector's values (a view, valid while it does not change)."""
        return vector.get_value()

    @staticmethod
    def evaluate(port, context):
        """A vector input port's value: a read-only view of the cached
        vector, valid while ``context`` does not change (``port.Eval``
        copies it: 24 us for a batch's 40,000 references, against 1 us)."""
        return port.EvalBasicVector(context).get_value()

    @staticmethod
    def any_finite(vector) -> bool:
        """Whether any entry of a parameter vector is finite (a limit that
        is there); one robot's has one entry."""
        return math.isfinite(vector[0])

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

    @classmethod
    def rows(cls, fields):
        """Returns fields as a (1, size) array."""
        return np.asarray(fields, dtype=cls.dtype)[None, :]

    @staticmethod
    def unrows(rows):
        """Returns a (1, size) array's fields (the inverse of ``rows``)."""
        return rows[0].tolist()


class Fleet:
    """n robots' port vectors (robot after robot) as (size, n) arrays: field
    k of every robot is row k."""

    dtype = float
    parameters = staticmethod(OneRobot.parameters)
    group = staticmethod(OneRobot.group)
    values = staticmethod(OneRobot.values)
    evaluate = staticmethod(OneRobot.evaluate)

    @staticmethod
    def any_finite(vector) -> bool:
        return bool(np.isfinite(vector).any())

    @staticmethod
    def fields(vector, size):
        """Returns a (n * size,) vector's fields: a (size, n) array (a view,
        each field's entries ``size`` apart)."""
        return vector.reshape(-1, size).T

    @staticmethod
    def copied_fields(vector, size):
        """Returns :meth:`fields` as a new (size, n) array, each field's
        entries side by side: NumPy reads a large fleet's field several
        times faster so than through the view (benchmarks/RESULTS.md),
        which pays for the copy where a field is read many times (the
        synchronous law)."""
        return np.ascontiguousarray(Fleet.fields(vector, size))

    @classmethod
    def pack(cls, *components):
        """Returns one vector, robot after robot, of per-field (n,) arrays
        (or numbers, the same for every robot)."""
        size = len(components)
        n = max(np.size(c) for c in components)
        out = np.empty(n * size, dtype=cls.dtype)
        for k, component in enumerate(components):
            out[k::size] = component
        return out

    @staticmethod
    def divide(a, b):
        """a / b, 0 where b is not positive."""
        return np.divide(a, b, out=np.zeros(np.shape(a)), where=b > 0.0)

    clip = staticmethod(lambda x, limit: np.clip(x, -limit, limit))

    @classmethod
    def rows(cls, fields):
        """Returns fields as an (n, size) array (a copy)."""
        return np.array(fields, dtype=cls.dtype).T

    @staticmethod
    def unrows(rows):
        """Returns an (n, size) array's fields (the inverse of ``rows``)."""
        return rows.T


class OneRobotObjects(OneRobot):
    """:class:`OneRobot` for a system of AutoDiffXd or Expression: vectors of
    objects cannot be viewed, only copied."""

    dtype = object

    @staticmethod
    def parameters(context):
        return context.get_numeric_parameter(0).CopyToVector()

    @staticmethod
    def group(values, k):
        return values.get_vector(k).CopyToVector()

    @staticmethod
    def values(vector):
        return vector.CopyToVector()

    @staticmethod
    def evaluate(port, context):
        return port.Eval(context)

    @staticmethod
    def any_finite(vector) -> bool:
        return bool(np.isfinite(as_float(vector)).any())


class FleetObjects(Fleet):
    """:class:`Fleet` for a system of AutoDiffXd or Expression."""

    dtype = object
    parameters = staticmethod(OneRobotObjects.parameters)
    group = staticmethod(OneRobotObjects.group)
    values = staticmethod(OneRobotObjects.values)
    evaluate = staticmethod(OneRobotObjects.evaluate)
    any_finite = staticmethod(OneRobotObjects.any_finite)

    @staticmethod
    def divide(a, b):
        """a / b, 0 where b is not positive."""
        positive = b > 0.0
        return np.where(positive, a / np.where(positive, b, 1.0), 0.0)


_X, _Y = layout.POSITION.start, layout.POSITION.start + 1
_VX, _VY = layout.VELOCITY.start, layout.VELOCITY.start + 1
_QD, _VD, _AD = layout.Q_DESIRED.start, layout.V_DESIRED.start, layout.A_DESIRED.start


def side_by_side(a, b) -> np.ndarray:
    """Returns [a b], (n, 2 k), of two (n, k) arrays whose rows are
    contiguous. Float rows are copied as one item each, faster than float
    by float (benchmarks/RESULTS.md)."""
    n, k = a.shape
    if not (a.dtype == b.dtype == float and a.strides[-1] == b.strides[-1] == 8):
        return np.concatenate([a, b], axis=1)
    out = np.empty((n, 2 * k))
    row = np.dtype((np.void, 8 * k))
    items = out.view(row)
    items[:, 0:1] = a.view(row)
    items[:, 1:2] = b.view(row)
    return out


def same_vector(a, b) -> bool:
    """Whether two port values are views of one vector (two input ports
    connected to one output; 1 us)."""
    data = a.__array_interface__["data"][0], b.__array_interface__["data"][0]
    return data[0] == data[1] and a.shape == b.shape and a.strides == b.strides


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
