"""Second-order forward-mode differentiation in time ("jets"), in NumPy.

A :class:`Jet` carries a value x(t) with its exact first and second time
derivatives. Arithmetic and the few functions the formation needs propagate
all three by the chain rule, so desired trajectories and couplings get exact
q', q'', c', c'' from the schedules' derivatives without finite differences.
Values may be NumPy arrays; operations broadcast.
"""

import numpy as np

# Magnitudes below this are treated as this in the signed power's partial
# derivatives; they are then multiplied by zero rates (the formation refuses a
# run whose angle moves across an axis where they would matter).
_TINY = 1e-100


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
        other = Jet.lift(other)
        return Jet(
            self.v * other.v,
            self.d1 * other.v + self.v * other.d1,
            self.d2 * other.v + 2.0 * self.d1 * other.d1 + self.v * other.d2,
        )

    __rmul__ = __mul__

    def reciprocal(self):
        """1 / x: (1/x)' = -x'/x^2, (1/x)'' = -x''/x^2 + 2 x'^2 / x^3."""
        inv = 1.0 / self.v
        return Jet(inv, -self.d1 * inv**2, (2.0 * self.d1**2 * inv - self.d2) * inv**2)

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
    r = np.sqrt(x.v)
    d1 = x.d1 / (2.0 * r)
    return Jet(r, d1, (x.d2 - 2.0 * d1**2) / (2.0 * r))


def signed_power(x: Jet, m: Jet) -> Jet:
    """spow(x, m) = sign(x) |x|^m with x and m both functions of time.

    With f(x, m) the partial derivatives are f_x = m |x|^(m-1),
    f_m = f log|x|, f_xx = m (m-1) sign(x) |x|^(m-2),
    f_xm = |x|^(m-1) (1 + m log|x|), f_mm = f log^2|x|, and
    f' = f_x x' + f_m m', f'' = f_xx x'^2 + 2 f_xm x' m' + f_mm m'^2
    + f_x x'' + f_m m''. (docs/equations.md section 2: the paper's cos^m is the
    signed power.)
    """
    m = Jet.lift(m)
    sign = np.sign(x.v)
    ax = np.maximum(np.abs(x.v), _TINY)
    log_ax = np.log(ax)
    pow_m1 = ax ** (m.v - 1.0)
    f = sign * ax * pow_m1
    f_x = m.v * pow_m1
    f_m = f * log_ax
    f_xx = m.v * (m.v - 1.0) * sign * pow_m1 / ax
    f_xm = pow_m1 * (1.0 + m.v * log_ax)
    f_mm = f_m * log_ax
    d1 = f_x * x.d1 + f_m * m.d1
    d2 = (
        f_xx * x.d1**2
        + 2.0 * f_xm * x.d1 * m.d1
        + f_mm * m.d1**2
        + f_x * x.d2
        + f_m * m.d2
    )
    return Jet(f, d1, d2)
