"""Second-order forward-mode differentiation in time ("jets"), in NumPy.

A jet carries a value x(t) with its exact first and second time derivatives.
Arithmetic and the few functions the formation needs propagate all three by
the chain rule, so desired trajectories and couplings get exact q', q'', c',
c'' from the schedules' derivatives without finite differences. Values may be
NumPy arrays; operations broadcast.

Two forms share the same formulas:

- the kernels (:func:`mul`, :func:`reciprocal_of`, :func:`sqrt_of`,
  :func:`signed_power_of`) take and return plain tuples ``(x, x', x'')`` in
  which a derivative may be ``None``, meaning identically zero: terms with a
  zero factor are skipped instead of computed, which is what makes the
  formation of constant angles, radii or exponent cheap
  (:meth:`drake_formation.model.formation.SuperellipseFormation.reference`).
  Skipping ``0 * y`` changes nothing but, at most, the sign of a zero;
- :class:`Jet` wraps them with operators, for tests and exploration.
"""

import numpy as np

# Magnitudes below this are treated as this in the signed power's partial
# derivatives; they are then multiplied by zero rates (the formation refuses a
# run whose angle moves across an axis where they would matter).
_TINY = 1e-100


def _times(x, y):
    """x * y, with None (zero) absorbing."""
    return None if x is None or y is None else x * y


def plus(x, y):
    """x + y, with None (zero) neutral."""
    if x is None:
        return y
    return x if y is None else x + y


def _twice(x):
    # 2 x, exactly (x + x rounds like 2.0 * x).
    return None if x is None else x + x


def mul(x, y):
    """The jet of x y: (x y, x' y + x y', x'' y + 2 x' y' + x y'')."""
    xv, x1, x2 = x
    yv, y1, y2 = y
    d2 = plus(plus(_times(x2, yv), _times(_twice(x1), y1)), _times(xv, y2))
    return xv * yv, plus(_times(x1, yv), _times(xv, y1)), d2


def reciprocal_of(x):
    """The jet of 1 / x: (1/x)' = -x'/x^2, (1/x)'' = -x''/x^2 + 2 x'^2 / x^3."""
    xv, x1, x2 = x
    inv = 1.0 / xv
    if x1 is None and x2 is None:
        return inv, None, None
    inv2 = inv**2
    d1 = None if x1 is None else -x1 * inv2
    if x1 is None:
        d2 = -x2 * inv2
    else:
        top = 2.0 * x1**2 * inv
        d2 = (top if x2 is None else top - x2) * inv2
    return inv, d1, d2


def sqrt_of(x):
    """The jet of sqrt(x): r' = x' / (2 r), r'' = (x'' - 2 r'^2) / (2 r)."""
    xv, x1, x2 = x
    r = np.sqrt(xv)
    if x1 is None and x2 is None:
        return r, None, None
    twice_r = 2.0 * r
    if x1 is None:
        return r, None, x2 / twice_r
    d1 = x1 / twice_r
    top = -(2.0 * d1**2) if x2 is None else x2 - 2.0 * d1**2
    return r, d1, top / twice_r


def signed_power_parts(xv):
    """What :func:`signed_power_of` needs of x alone: sign(x), sign(x) |x|,
    |x| floored at _TINY, and its log."""
    sign = np.sign(xv)
    ax = np.maximum(np.abs(xv), _TINY)
    return sign, sign * ax, ax, np.log(ax)


def signed_power_of(x, m, parts=None, x1_squared=None):
    """The jet of spow(x, m) = sign(x) |x|^m with x and m both jets.

    With f(x, m) the partial derivatives are f_x = m |x|^(m-1),
    f_m = f log|x|, f_xx = m (m-1) sign(x) |x|^(m-2),
    f_xm = |x|^(m-1) (1 + m log|x|), f_mm = f log^2|x|, and
    f' = f_x x' + f_m m', f'' = f_xx x'^2 + 2 f_xm x' m' + f_mm m'^2
    + f_x x'' + f_m m''. (docs/equations.md section 2: the paper's cos^m is
    the signed power.) ``parts`` (:func:`signed_power_parts` of x) and
    ``x1_squared`` (x'^2) may be given when they are already known.
    """
    xv, x1, x2 = x
    mv, m1, m2 = m
    sign, signed_ax, ax, log_ax = signed_power_parts(xv) if parts is None else parts
    pow_m1 = ax ** (mv - 1.0)
    f = signed_ax * pow_m1
    f_x = None if x1 is None and x2 is None else mv * pow_m1
    f_m = None if m1 is None and m2 is None else f * log_ax
    d1 = plus(_times(f_x, x1), _times(f_m, m1))
    if x1 is None:
        f_xx_x1_2 = f_xm_x1_m1 = None
    else:
        if x1_squared is None:
            x1_squared = x1**2
        f_xx_x1_2 = mv * (mv - 1.0) * sign * pow_m1 / ax * x1_squared
        f_xm_x1_m1 = None
        if m1 is not None:
            f_xm = pow_m1 * (1.0 + mv * log_ax)
            f_xm_x1_m1 = 2.0 * f_xm * x1 * m1
    f_mm_m1_2 = None if m1 is None else f_m * log_ax * m1**2
    d2 = plus(plus(f_xx_x1_2, f_xm_x1_m1), f_mm_m1_2)
    d2 = plus(plus(d2, _times(f_x, x2)), _times(f_m, m2))
    return f, d1, d2


class Jet:
    """x, x', x'' of a quantity (arrays broadcast together)."""

    __slots__ = ("d1", "d2", "v")

    def __init__(self, v, d1=0.0, d2=0.0):
        self.v = np.asarray(v, dtype=float)
        self.d1 = np.asarray(d1, dtype=float)
        self.d2 = np.asarray(d2, dtype=float)

    @staticmethod
    def lift(x):
        return x if isinstance(x, Jet) else Jet(x)

    def parts(self):
        """Returns the kernels' tuple (x, x', x'')."""
        return self.v, self.d1, self.d2

    def __add__(self, other):
        other = Jet.lift(other)
        return Jet(self.v + other.v, self.d1 + other.d1, self.d2 + other.d2)

    __radd__ = __add__

    def __neg__(self):
        return Jet(-self.v, -self.d1, -self.d2)

    def __sub__(self, other):
        return self + (-Jet.lift(other))

    def __rsub__(self, other):
        return Jet.lift(other) - self

    def __mul__(self, other):
        return Jet(*mul(self.parts(), Jet.lift(other).parts()))

    __rmul__ = __mul__

    def reciprocal(self):
        """1 / x: (1/x)' = -x'/x^2, (1/x)'' = -x''/x^2 + 2 x'^2 / x^3."""
        return Jet(*reciprocal_of(self.parts()))

    def __truediv__(self, other):
        return self * Jet.lift(other).reciprocal()

    def __getitem__(self, index):
        return Jet(
            np.broadcast_to(self.v, self.shape)[index],
            np.broadcast_to(self.d1, self.shape)[index],
            np.broadcast_to(self.d2, self.shape)[index],
        )

    @property
    def shape(self):
        return np.broadcast_shapes(self.v.shape, self.d1.shape, self.d2.shape)

    def stack(self):
        """Returns an array of shape (3, *shape): value, x', x''."""
        shape = self.shape
        return np.stack([np.broadcast_to(x, shape) for x in (self.v, self.d1, self.d2)])


def cos(x: Jet) -> Jet:
    c, s = np.cos(x.v), np.sin(x.v)
    return Jet(c, -s * x.d1, -c * x.d1**2 - s * x.d2)


def sin(x: Jet) -> Jet:
    c, s = np.cos(x.v), np.sin(x.v)
    return Jet(s, c * x.d1, -s * x.d1**2 + c * x.d2)


def sqrt(x: Jet) -> Jet:
    return Jet(*sqrt_of(x.parts()))


def signed_power(x: Jet, m: Jet) -> Jet:
    """spow(x, m) = sign(x) |x|^m with x and m both functions of time (see
    :func:`signed_power_of`)."""
    return Jet(*signed_power_of(x.parts(), Jet.lift(m).parts()))
