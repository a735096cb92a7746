"""The synchronization formation control law of Sun et al. (2009).

The law is written once, by components: a 2-vector is a pair (x, y), a 2x2
matrix the 4-tuple (m00, m01, m10, m11) of its rows, and each component
is any scalar that has + - * / (a float, a NumPy array of any shape, and
so also Drake's AutoDiffXd or symbolic Expression). One robot's Drake
systems evaluate it on floats (the fastest Python allows: no array
overhead); the fleet build on arrays of n robots; the analysis of logs on
(T, n) arrays. These component functions end in ``_terms`` or take pairs.

The array functions below them (``synchronous_control``,
``translational_law``, ``heading_law``, ...) take and return arrays
vectorized over leading axes: a vector has shape (..., 2), a matrix
(..., 2, 2), a per-robot scalar (...); they split their arguments into
components and call the component functions. Gains beta, Lambda, K_eps,
K_r, k_p, k_v are scalars (the paper's diagonal matrices with equal
entries). Equation numbers are the paper's; docs/equations.md restates
them. No Drake here.
"""

import math
import typing

import numpy as np

# The choices the law offers; the scenario schema and the systems check
# against these.
# Neighbour graph: a ring, an open chain (Remark 2), or any connected
# undirected graph given by its edges (docs/equations.md section 11.13).
TOPOLOGIES = ("ring", "chain", "graph")
# When the law is evaluated: at every sample of a zero-order hold, or always.
MODES = ("sampled", "continuous")
# What the heading law turns a robot toward (see heading_law and
# velocity_heading_law).
HEADING_TARGETS = ("goal", "velocity")
# The robot's dynamics: eq. 1, or the differential drive of eqs. 44-48.
DRIVES = ("point_mass", "differential_drive")


# Components: pairs for vectors, row-major 4-tuples for 2x2 matrices.


def split(x):
    """Returns the components (x[..., 0], x[..., 1]) of vectors (..., 2)."""
    return x[..., 0], x[..., 1]


def split_matrix(c):
    """Returns the entries (c00, c01, c10, c11) of matrices (..., 2, 2)."""
    return c[..., 0, 0], c[..., 0, 1], c[..., 1, 0], c[..., 1, 1]


def join(v):
    """Returns the vectors (..., 2) of a pair of components."""
    return np.stack(np.broadcast_arrays(*v), axis=-1)


def mv(c, x):
    """Returns c x (components)."""
    return c[0] * x[0] + c[1] * x[1], c[2] * x[0] + c[3] * x[1]


def tmv(c, x):
    """Returns c^T x (components)."""
    return c[0] * x[0] + c[2] * x[1], c[1] * x[0] + c[3] * x[1]


def inv(c):
    """Returns c^{-1} by the adjugate (components)."""
    det = c[0] * c[3] - c[1] * c[2]
    return c[3] / det, -c[1] / det, -c[2] / det, c[0] / det


def matvec(c, x):
    """Returns c x for stacks of 2x2 matrices and 2-vectors."""
    return join(mv(split_matrix(c), split(x)))


def transpose_matvec(c, x):
    """Returns c^T x for stacks of 2x2 matrices and 2-vectors."""
    return join(tmv(split_matrix(c), split(x)))


def inverse(c):
    """Returns c^{-1} of a stack of 2x2 matrices by the adjugate."""
    a, b, c_, d = inv(split_matrix(c))
    return np.stack([join((a, b)), join((c_, d))], axis=-2)


def coupled_error_terms(c, c_dot, e, e_dot):
    """Returns z = c e and z' = c' e + c e' (components; see
    :func:`coupled_error`)."""
    z = mv(c, e)
    a, b = mv(c_dot, e), mv(c, e_dot)
    return z, (a[0] + b[0], a[1] + b[1])


def coupled_error(c, c_dot, e, e_dot):
    """Returns z = c e and z' = c' e + c e' (the terms equated in eq. 6).

    e = q^d - q (m) and e' (m/s); z in m (c is dimensionless for both
    couplings: A_i^{-1} of eq. 37, or orthonormal rows).
    """
    z, z_dot = coupled_error_terms(
        split_matrix(c), split_matrix(c_dot), split(e), split(e_dot)
    )
    return join(z), join(z_dot)


def sync_error_terms(z, z_dot, neighbors, owned):
    """Returns eps_i, s_i and s_i' (components; see :func:`sync_errors`).

    ``neighbors`` holds, per neighbour slot k, (z_k, z_k', link_k): the
    slot's term is t_k = link_k (z_i - z_k), and s_i = sum_k t_k in slot
    order, s_i' likewise. ``owned`` says per slot (a bool, or an array of
    0/1 per robot) whether robot i is the first robot of the slot's edge;
    eps_i is the sum of those slots' terms (the ring: its one edge to
    i+1). Zero slots give zeros.
    """
    s = s_dot = eps = None
    for (z_k, z_dot_k, link), mine in zip(neighbors, owned, strict=True):
        t = (link * (z[0] - z_k[0]), link * (z[1] - z_k[1]))
        t_dot = (link * (z_dot[0] - z_dot_k[0]), link * (z_dot[1] - z_dot_k[1]))
        if s is None:
            s, s_dot = t, t_dot
        else:
            s = (s[0] + t[0], s[1] + t[1])
            s_dot = (s_dot[0] + t_dot[0], s_dot[1] + t_dot[1])
        if mine is False:
            continue
        if mine is not True:
            t = (mine * t[0], mine * t[1])
        eps = t if eps is None else (eps[0] + t[0], eps[1] + t[1])
    zero = (0.0 * z[0], 0.0 * z[1])
    return eps or zero, s or zero, s_dot or zero


def slot_terms(z, neighbors):
    """Returns each neighbour slot's term t_k = link_k (z_i - z_k) (pairs)
    of :func:`sync_error_terms`, the rate of its integral W_k under a
    repair (docs/equations.md section 11.14)."""
    return [
        (link * (z[0] - z_k[0]), link * (z[1] - z_k[1])) for z_k, _, link in neighbors
    ]


def slot_weighted_sum(slot_w, links):
    """Returns w = sum_k link_k W_k (a pair) of the slots' integrals
    ``slot_w`` (2 components per slot, slot after slot)."""
    w = [0.0 * slot_w[0], 0.0 * slot_w[1]]
    for k, link in enumerate(links):
        w = [w[0] + link * slot_w[2 * k], w[1] + link * slot_w[2 * k + 1]]
    return w


def sync_errors(z, z_dot, neighbors, owned):
    """Returns eps_i (eq. 7), s_i (eq. 8) and s_i' of arrays (..., 2).

    ``neighbors``: per neighbour slot (z_k, z_k', link_k), the slot's
    neighbour's coupled error and its rate (zero for a virtual robot) and 1
    where the link exists (0 where an open chain cuts it, Remark 2, or for
    a padding slot). s_i = sum_k link_k (z_i - z_k) = (L z)_i for the
    graph's Laplacian L (the ring: eps_i - eps_{i-1}); eps_i sums the
    ``owned`` slots' terms (the ring: eps_i = c_i e_i - c_{i+1} e_{i+1}).
    See :func:`sync_error_terms`, :func:`neighbor_graph`.
    """
    terms = sync_error_terms(
        split(z),
        split(z_dot),
        [
            (split(z_k), split(z_dot_k), np.asarray(link, dtype=float))
            for z_k, z_dot_k, link in neighbors
        ],
        owned,
    )
    return tuple(join(v) for v in terms)


class LawTerms(typing.NamedTuple):
    """Outputs of the translational law for one or more robots.

    force: tau_q of eq. 12 (eq. 28 with the estimate), N.
    acceleration: c^{-1} (u' - c' q'), the reference acceleration, m/s^2.
    rho: c^{-1} r, the velocity-level error of Theorem 1, m/s.
    velocity: c^{-1} u, the velocity the law steers the robot to (eq. 10;
        rho = velocity - q'), m/s.
    velocity_rate: its time derivative c^{-1} (u' - c' c^{-1} u), m/s^2.

    Arrays (..., 2) from :func:`translational_law`, pairs of components from
    :func:`law_terms`.
    """

    force: typing.Any
    acceleration: typing.Any
    rho: typing.Any
    velocity: typing.Any
    velocity_rate: typing.Any


def velocity_terms(e, v_desired, v, c, c_dot, z, s, w, beta, Lambda):
    """Returns (velocity, rho, c^{-1}) by components: u = c q^d' + c' e
    + beta s + Lambda E (eq. 10, E = z + beta w of eq. 8), the velocity
    c^{-1} u (m/s) the law steers the robot to, and rho = c^{-1} r with
    r = u - c q' (eq. 11), the velocity-level error of Theorem 1 (m/s)."""
    cv_d, cd_e, c_v = mv(c, v_desired), mv(c_dot, e), mv(c, v)
    c_inv = inv(c)
    u, r = [], []
    for k in (0, 1):
        E = z[k] + beta * w[k]
        u_k = cv_d[k] + cd_e[k] + beta * s[k] + Lambda * E
        u.append(u_k)
        r.append(u_k - c_v[k])
    return mv(c_inv, u), mv(c_inv, r), c_inv


def law_terms(
    e,
    e_dot,
    v_desired,
    a_desired,
    v,
    c,
    c_dot,
    c_ddot,
    z,
    z_dot,
    s,
    s_dot,
    w,
    mass_estimate,
    beta,
    Lambda,
    K_eps,
    K_r,
) -> LawTerms:
    """:func:`translational_law` by components: vectors are pairs, matrices
    4-tuples, ``mass_estimate`` a pair (the diagonal of M hat); returns
    LawTerms of pairs."""
    velocity, rho, c_inv = velocity_terms(
        e, v_desired, v, c, c_dot, z, s, w, beta, Lambda
    )
    cd_vd, c_ad = mv(c_dot, v_desired), mv(c, a_desired)
    cdd_e, cd_ed, cd_v = mv(c_ddot, e), mv(c_dot, e_dot), mv(c_dot, v)
    u_dot, a_dot = [], []
    for k in (0, 1):
        E_dot = z_dot[k] + beta * s[k]
        u_dot_k = (
            cd_vd[k] + c_ad[k] + cdd_e[k] + cd_ed[k] + beta * s_dot[k] + Lambda * E_dot
        )
        u_dot.append(u_dot_k)
        a_dot.append(u_dot_k - cd_v[k])
    acceleration = mv(c_inv, a_dot)
    coupling = tmv(c, s)
    force = tuple(
        mass_estimate[k] * acceleration[k] + K_r * rho[k] + K_eps * coupling[k]
        for k in (0, 1)
    )
    cd_vel = mv(c_dot, velocity)
    velocity_rate = mv(c_inv, (u_dot[0] - cd_vel[0], u_dot[1] - cd_vel[1]))
    return LawTerms(force, acceleration, rho, velocity, velocity_rate)


def translational_law(
    *,
    e,
    e_dot,
    v_desired,
    a_desired,
    v,
    c,
    c_dot,
    c_ddot,
    z,
    z_dot,
    s,
    s_dot,
    w,
    mass_estimate,
    beta,
    Lambda,
    K_eps,
    K_r,
) -> LawTerms:
    """Evaluates the synchronous torque law (eq. 12; eq. 28 when adaptive).

    E = z + beta w (eq. 8), E' = z' + beta s (eq. 9),
    u = c q^d' + c' e + beta s + Lambda E (eq. 10), r = u - c q' (eq. 11),
    u' = c' q^d' + c q^d'' + c'' e + c' e' + beta s' + Lambda E' (exact, no
    accelerations needed), tau = M c^{-1}(u' - c' q') + K_r c^{-1} r
    + c^T K_eps s.

    Args:
        e, e_dot: position error q^d - q (m) and its rate (m/s).
        v_desired, a_desired: q^d' (m/s) and q^d'' (m/s^2).
        v: the robot's velocity q' (m/s).
        c, c_dot, c_ddot: the coupling and its two time derivatives.
        z, z_dot: c e and its rate, from :func:`coupled_error`.
        s, s_dot: from :func:`sync_errors`.
        w: the integral of s (eq. 8), m s.
        mass_estimate: diagonal of M (or M hat), kg, shape (..., 2).
        beta, Lambda, K_eps: scalar gains (1/s, 1/s, N/m); K_r per robot (N s/m).
    """
    terms = law_terms(
        *map(split, (e, e_dot, v_desired, a_desired, v)),
        *map(split_matrix, (c, c_dot, c_ddot)),
        *map(split, (z, z_dot, s, s_dot, w, mass_estimate)),
        beta,
        Lambda,
        K_eps,
        np.asarray(K_r, dtype=float),
    )
    return LawTerms(*(join(v) for v in terms))


def adaptation_rate(acceleration, rho, gain):
    """Returns M hat' = Gamma diag(acceleration * rho) (eq. 29), kg/s.

    ``acceleration`` and ``rho`` come from :func:`translational_law`; the
    product is elementwise; ``gain`` is Gamma (kg s^2 / m^2, so that the
    rate is in kg/s), 0 turns adaptation off.
    """
    return gain * acceleration * rho


class _FloatOps:
    """The functions the component law needs beyond + - * /, on floats."""

    sqrt = staticmethod(math.sqrt)  # correctly rounded, as np.sqrt

    @staticmethod
    def atan2(y, x):
        # NumPy's own atan2, not math.atan2: they differ in the last bit for
        # about 7% of arguments (measured), and one robot must get the same
        # numbers as a fleet.
        return float(np.arctan2(y, x))

    minimum = staticmethod(min)
    maximum = staticmethod(max)

    @staticmethod
    def where(condition, a, b):
        return a if condition else b


class _ArrayOps:
    """... and on NumPy arrays."""

    atan2 = staticmethod(np.arctan2)
    sqrt = staticmethod(np.sqrt)
    minimum = staticmethod(np.minimum)
    maximum = staticmethod(np.maximum)
    where = staticmethod(np.where)


def _quiet(function):
    # At e = 0 the derivatives of sqrt |e|^2 and atan2(e_y, e_x) are 0/0;
    # the dead band's branch discards them, so their warnings are noise.
    def quiet(*args):
        with np.errstate(invalid="ignore", divide="ignore"):
            return function(*args)

    return staticmethod(quiet)


class _ObjectOps(_FloatOps):
    """... and on one AutoDiffXd or Expression (NumPy's functions call the
    object's own; a comparison of Expressions is a Formula, so the dead
    bands and saturations cannot be evaluated symbolically)."""

    atan2 = _quiet(np.arctan2)
    sqrt = _quiet(np.sqrt)


class _ObjectArrayOps(_ArrayOps):
    """... and on NumPy arrays of them."""

    atan2 = _quiet(np.arctan2)
    sqrt = _quiet(np.sqrt)


def _ops(x):
    if isinstance(x, float):
        return _FloatOps
    if isinstance(x, np.ndarray):
        return _ObjectArrayOps if x.dtype == object else _ArrayOps
    return _ObjectOps


# How the integral w of eq. 8 treats a clipped command (integral_rate_terms).
ANTI_WINDUP = ("none", "conditional", "back_calculation")


def integral_rate_terms(
    s, commanded, applied, c, held, *, method, gain, K_r, beta, Lambda, limited=None
):
    """Returns (w', H') (pairs, m) for the integral w of eq. 8 and the part
    H of it held back, when the actuators deliver ``applied`` instead of
    ``commanded`` (pairs, N: the law's tau times the actuator gain, and
    that saturated), by ``method``:

    - ``conditional``: w' = 0 while integrating would push the clipped
      command further out, else w' = s + gain H. tau depends on w through
      K_r c^{-1} r, r containing Lambda beta w (eqs. 8, 10, 11), so w' moves
      tau by K_r Lambda beta c^{-1} w', outward where d . c^{-1} w' < 0 for
      d = applied - commanded (which points inward). While the force
      limit clips the command (``limited``, the command after the limit
      and before any filter, differs from ``commanded``), H is not
      returned: w' = 0 or s. (Returned at ``gain`` while clipped, H moved
      the command by h gain K_r Lambda beta c^{-1} H per sample, beyond
      zero and out at the limit on the other side: bang-bang against the
      limit, and w wound up in those steps.);
    - ``back_calculation``: w' = s + gain / (K_r Lambda beta) c d while
      clipped, which makes the clipped excess decay at ``gain`` (1/s)
      through w (at gain times the actuator gain g, which scales the
      command; no correction where K_r Lambda beta = 0: w is then not in
      the law), else w' = s + gain H.

    H' = s - w' in both, so that w + H integrates s: the ring's sum of
    w + H stays 0 (sum s_i = 0), and what was held back returns into w at
    ``gain`` once the command is back within the limit, so that sum w
    returns to 0 and the formation to no common offset (holding w alone
    leaves one: every robot ends at z_i = -beta mean(w)). Where nothing is clipped
    (d = 0) and H = 0, w' = s and H' = 0 exactly: the law of Theorem 1.
    Shapes as :func:`control_terms`' pairs; ``c`` a 4-tuple
    (docs/equations.md, section 11).
    """
    ops = _ops(s[0])
    d = (applied[0] - commanded[0], applied[1] - commanded[1])
    release = (s[0] + gain * held[0], s[1] + gain * held[1])
    if method == "conditional":
        if limited is not None:
            saturated = (limited[0] - commanded[0]) ** 2 + (
                limited[1] - commanded[1]
            ) ** 2 > 0.0
            release = tuple(
                ops.where(saturated, s[k] + 0.0 * held[k], release[k]) for k in (0, 1)
            )
        c_inv_rate = mv(inv(c), release)
        outward = d[0] * c_inv_rate[0] + d[1] * c_inv_rate[1] < 0.0
        rate = tuple(ops.where(outward, 0.0 * r, r) for r in release)
    elif method == "back_calculation":
        scale = K_r * Lambda * beta
        factor = gain / ops.where(scale > 0.0, scale, 1.0) * (scale > 0.0)
        c_d = mv(c, d)
        clipped = d[0] * d[0] + d[1] * d[1] > 0.0
        rate = tuple(
            ops.where(clipped, s[k] + factor * c_d[k], release[k]) for k in (0, 1)
        )
    else:
        raise ValueError(
            f"anti_windup must be one of {ANTI_WINDUP[1:]}, got {method!r}"
        )
    return rate, (s[0] - rate[0], s[1] - rate[1])


def saturate_terms(force, limit):
    """:func:`saturate` by components: ``force`` a pair, ``limit`` a scalar."""
    ops = _ops(force[0])
    norm = ops.sqrt(force[0] * force[0] + force[1] * force[1])
    scale = ops.minimum(1.0, limit / ops.where(norm > 0.0, norm, 1.0))
    return force[0] * scale, force[1] * scale


def saturate(force, limit):
    """Returns ``force`` (..., 2) scaled down to norm ``limit`` (...) where it
    is longer (actuator saturation keeps the direction); inf: no limit."""
    return join(saturate_terms(split(np.asarray(force, dtype=float)), limit))


def wrap_angle(x):
    """Returns x wrapped to (-pi, pi] (rad)."""
    return np.pi - np.remainder(np.pi - x, 2.0 * np.pi)


def _wrap(x):
    # Python's float % has np.remainder's sign convention.
    if isinstance(x, float):
        return math.pi - (math.pi - x) % (2.0 * math.pi)
    if isinstance(x, np.ndarray) and x.dtype != object:
        return wrap_angle(x)
    # AutoDiffXd has no %: the same wrap as x + 2 pi floor((pi - x) / 2 pi).
    return x + 2.0 * np.pi * np.floor((np.pi - x) / (2.0 * np.pi))


# The width of the smooth edge of the heading dead bands in continuous mode,
# in units of the band (see _band_edge).
BAND_EDGE = 4.0


def _band_edge(norm2, deadband, width):
    """Returns the weight of the heading law at |x|^2 = ``norm2`` beside a
    dead band of radius ``deadband``: 0 inside it, 1 beyond (1 + width)
    deadband, and between them the quintic smoothstep u^3 (10 - 15 u + 6 u^2)
    of u = (|x| - deadband) / (width deadband), twice continuously
    differentiable in |x|."""
    ops = _ops(norm2)
    u = (ops.sqrt(norm2) - deadband) / (width * deadband)
    u = ops.minimum(ops.maximum(u, 0.0), 1.0)
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


def _blend(torque, norm2, deadband, width, inertia, k_v, omega):
    # Inside the band the torque only damps: -I k_v omega.
    if not width:
        return torque
    damping = -inertia * k_v * omega
    return damping + _band_edge(norm2, deadband, width) * (torque - damping)


def heading_terms(
    e, e_dot, e_ddot, theta, omega, inertia, k_p, k_v, deadband, band_edge=0.0
):
    """:func:`heading_law` by components: e, e', e'' pairs, the rest scalars.

    ``band_edge`` > 0 smooths the dead band's edge over [deadband, (1 +
    band_edge) deadband] (:func:`_band_edge`): the torque goes from the band's
    -I k_v omega to eq. 23's with a weight twice differentiable in |e|. 0 is
    the hard switch of eq. 23's dead band.
    """
    ops = _ops(e[0])
    ex, ey = e
    norm2 = ex * ex + ey * ey
    outside = norm2 >= deadband * deadband
    safe2 = ops.where(outside, norm2, 1.0)
    cross = ex * e_dot[1] - ey * e_dot[0]
    dot = ex * e_dot[0] + ey * e_dot[1]
    cross_dd = ex * e_ddot[1] - ey * e_ddot[0]
    theta_d = ops.where(outside, ops.atan2(ey, ex), theta)
    theta_d_dot = ops.where(outside, cross / safe2, 0.0)
    theta_d_ddot = ops.where(
        outside, cross_dd / safe2 - 2.0 * dot * cross / (safe2 * safe2), 0.0
    )
    torque = inertia * (
        theta_d_ddot + k_v * (theta_d_dot - omega) + k_p * _wrap(theta_d - theta)
    )
    return _blend(torque, norm2, deadband, band_edge, inertia, k_v, omega)


def heading_law(*, e, e_dot, e_ddot, theta, omega, inertia, k_p, k_v, deadband):
    """Returns the heading torque tau_theta of eq. 23, N m.

    theta^d = atan2(e_y, e_x) faces the desired position (eq. 23), with
    theta^d' = (e x e') / |e|^2 and
    theta^d'' = (e x e'') / |e|^2 - 2 (e . e')(e x e') / |e|^4;
    tau = I (theta^d'' + k_v (theta^d' - omega) + k_p wrap(theta^d - theta)).
    Dead band: where |e| < ``deadband`` (m), the desired heading is the actual
    heading and its rates are zero ("no update is needed"), so the torque only
    damps omega; this never divides by a small |e|^2.
    """
    return heading_terms(
        *map(split, (np.asarray(e, dtype=float), e_dot, e_ddot)),
        np.asarray(theta, dtype=float),
        omega,
        inertia,
        k_p,
        k_v,
        deadband,
    )


def velocity_heading_terms(
    velocity, velocity_rate, theta, omega, inertia, k_p, k_v, deadband, band_edge=0.0
):
    """:func:`velocity_heading_law` by components (pairs and scalars);
    ``band_edge`` as for :func:`heading_terms`, on |v|."""
    ops = _ops(velocity[0])
    vx, vy = velocity
    norm2 = vx * vx + vy * vy
    outside = norm2 >= deadband * deadband
    theta_d = ops.where(outside, ops.atan2(vy, vx), theta)
    cross = vx * velocity_rate[1] - vy * velocity_rate[0]
    theta_d_dot = ops.where(outside, cross / ops.where(outside, norm2, 1.0), 0.0)
    torque = inertia * (k_v * (theta_d_dot - omega) + k_p * _wrap(theta_d - theta))
    return _blend(torque, norm2, deadband, band_edge, inertia, k_v, omega)


def velocity_heading_law(
    *, velocity, velocity_rate, theta, omega, inertia, k_p, k_v, deadband
):
    """Returns a heading torque, N m, that turns each robot along the
    velocity its translational law steers it to.

    The alternative to eq. 23 for robots that cannot slide sideways:
    theta^d = atan2(v_y, v_x) of v = c^{-1} u (eq. 10, ``LawTerms.velocity``),
    theta^d' = (v x v') / |v|^2, and the torque law of eq. 23 with
    theta^d'' = 0 (v'' is not computed). v depends on positions, the
    reference and the integral only, not on the robot's heading or
    velocity, so turning does not move the target (turning toward the
    wanted force instead, which depends on the velocity, makes the robots
    swing back and forth). A differential drive delivers only the force
    along its heading (eq. 45); facing the goal (eq. 23) instead, a robot
    can face its goal while the law asks for a force elsewhere (the
    synchronous integral, its neighbours' terms) that the wheels cannot
    deliver (measured: in paper_triangle with no-slip wheels and eq. 23,
    the robots stay 6 to 7 m off their goals). Dead band: where |v| <
    ``deadband`` (m/s) the desired heading is the actual one and its rate
    zero.
    """
    return velocity_heading_terms(
        split(np.asarray(velocity, dtype=float)),
        split(velocity_rate),
        np.asarray(theta, dtype=float),
        omega,
        inertia,
        k_p,
        k_v,
        deadband,
    )


def wheel_torques(
    force, heading_torque, theta, *, wheel_radius, half_wheel_base, max_force=np.inf
):
    """Returns (tau_l, tau_r) (N m) realizing a wanted force and heading torque.

    Eq. 47 divides the x force by cos(theta); eq. 48 the y force by sin(theta).
    The map uses (47) where |cos theta| >= |sin theta| and (48) elsewhere, so
    the divisor is never below 1/sqrt(2). Only the force along the heading
    reaches the robot (eq. 45); ``max_force`` (N) saturates it.
    """
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    use_x = np.abs(cos_t) >= np.abs(sin_t)
    along = np.where(
        use_x,
        force[..., 0] / np.where(use_x, cos_t, 1.0),
        force[..., 1] / np.where(use_x, 1.0, sin_t),
    )
    along = np.clip(along, -max_force, max_force)
    turn = heading_torque / half_wheel_base
    half_r = 0.5 * wheel_radius
    return np.stack([half_r * (along + turn), half_r * (along - turn)], axis=-1)


def no_slip_force(mass, theta, velocity, omega, *, settling_rate=10.0):
    """Returns the ground's lateral reaction (..., 2), N, of wheels that roll
    without slipping sideways.

    The constraint keeps the velocity along the heading h = [cos theta,
    sin theta]: with v = q' . h and lateral speed w = q' . h_perp, the
    reaction m (omega v - k w) h_perp - m omega w h turns the velocity with
    the heading (the centripetal force m omega v) and, when w is not zero
    (a start with a sideways velocity, or integration drift), takes it to
    zero as exp(-k t) without changing v. ``settling_rate`` k is in 1/s.
    """
    # No dtype: AutoDiffXd and Expression pass through.
    mass = np.asarray(mass)[..., None]
    h = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    h_perp = np.stack([-h[..., 1], h[..., 0]], axis=-1)
    v = np.sum(velocity * h, axis=-1)[..., None]
    w = np.sum(velocity * h_perp, axis=-1)[..., None]
    omega = np.asarray(omega)[..., None]
    return mass * ((omega * v - settling_rate * w) * h_perp - omega * w * h)


def body_wrench(wheel_torque, theta, *, wheel_radius, half_wheel_base):
    """Returns (force (..., 2) N, heading torque (...) N m) of wheel torques.

    tau_q = [cos theta, sin theta] (tau_l + tau_r) / r (eq. 45),
    tau_theta = (R / r)(tau_l - tau_r) (eq. 46).
    """
    total = (wheel_torque[..., 0] + wheel_torque[..., 1]) / wheel_radius
    force = np.stack([np.cos(theta) * total, np.sin(theta) * total], axis=-1)
    torque = (
        half_wheel_base / wheel_radius * (wheel_torque[..., 0] - wheel_torque[..., 1])
    )
    return force, torque


def lyapunov(
    *,
    rho,
    mass,
    eps,
    w,
    beta,
    Lambda,
    K_eps,
    active=None,
    mass_error=None,
    adaptation_gain=0.0,
):
    """Returns V of Theorem 1 as corrected in docs/equations.md section 4.

    V = sum_i [1/2 rho_i^T M_i rho_i + 1/2 w_i^T (Lambda beta K_eps) w_i]
        + sum_e 1/2 eps_e^T K_eps eps_e
    plus, when adaptive, sum_i 1/2 M tilde_i^T Gamma^{-1} M tilde_i (eq. 29's
    argument). Arrays (..., n, 2) per robot; eps (..., m, 2) per edge of the
    graph (the ring: m = n, edge i from robot i to i+1; section 11.13 for
    any graph); mass (..., n, 2) is the diagonal of M. Inactive robots
    contribute no rho or w term. Units: J (kg m^2 / s^2) when the coupling
    is dimensionless.
    """
    weight = 1.0 if active is None else np.asarray(active, dtype=float)
    edge_terms = K_eps * np.sum(eps * eps, axis=-1)
    robot_terms = weight * np.sum(mass * rho * rho, axis=-1)
    integral_terms = weight * Lambda * beta * K_eps * np.sum(w * w, axis=-1)
    # One edge per robot (the ring, the chain) is summed robot by robot, as
    # it always was; any other graph's edges apart (the same V).
    paired = edge_terms.shape[-1] == robot_terms.shape[-1]
    if paired:
        per_robot = 0.5 * (robot_terms + edge_terms + integral_terms)
    else:
        per_robot = 0.5 * (robot_terms + integral_terms)
    if adaptation_gain > 0.0 and mass_error is not None:
        per_robot = per_robot + 0.5 * np.sum(mass_error**2, axis=-1) / adaptation_gain
    total = np.sum(per_robot, axis=-1)
    return total if paired else total + 0.5 * np.sum(edge_terms, axis=-1)


def theorem1_margin(c, c_dot, mass, K_r):
    """Returns the smallest eigenvalue of sym(K_r I - M (c^{-1})' c), N s/m.

    Theorem 1 needs it >= 0 at all times. (c^{-1})' c = -c^{-1} c', so the
    matrix is K_r I + M c^{-1} c'. Shapes: c (..., 2, 2), mass and K_r (...).
    """
    a, b, c_, d = inv(split_matrix(c))
    e, f, g, h = split_matrix(c_dot)
    mass = np.asarray(mass, dtype=float)
    # sym(M c^{-1} c') = [[p, q], [q, r]]; its eigenvalues in closed form.
    p = (a * e + b * g) * mass
    q = 0.5 * ((a * f + b * h) * mass + (c_ * e + d * g) * mass)
    r = (c_ * f + d * h) * mass
    smallest = 0.5 * (p + r) - np.sqrt(0.25 * (p - r) ** 2 + q * q)
    return np.asarray(K_r, dtype=float) + smallest


class ControlTerms(typing.NamedTuple):
    """One evaluation of the synchronous controller (eqs. 7-12, 28-29).

    force: the law's tau_q, N (before any actuator fault).
    sync_error: eps_i (eq. 7). integral_rate: s_i = w_i' (eq. 8).
    mass_rate: M hat_i' (eq. 29), kg/s; zero when not adaptive.
    rho: c^{-1} r (Theorem 1), m/s.
    velocity, velocity_rate: c^{-1} u (eq. 10), m/s, and its rate, m/s^2
        (:class:`LawTerms`).

    Arrays (..., 2) from :func:`synchronous_control`, pairs from
    :func:`control_terms`.
    """

    force: typing.Any
    sync_error: typing.Any
    integral_rate: typing.Any
    mass_rate: typing.Any
    rho: typing.Any
    velocity: typing.Any
    velocity_rate: typing.Any


def control_terms(
    e,
    e_dot,
    v_desired,
    a_desired,
    v,
    c,
    c_dot,
    c_ddot,
    w,
    mass_estimate,
    neighbors,
    owned,
    beta,
    Lambda,
    K_eps,
    K_r,
    adaptation_gain,
    z=None,
    z_dot=None,
) -> ControlTerms:
    """:func:`synchronous_control` by components (pairs, 4-tuples, scalars;
    ``neighbors`` and ``owned`` as :func:`sync_error_terms`'); returns
    ControlTerms of pairs."""
    if z is None:
        z, z_dot = coupled_error_terms(c, c_dot, e, e_dot)
    eps, s, s_dot = sync_error_terms(z, z_dot, neighbors, owned)
    terms = law_terms(
        e,
        e_dot,
        v_desired,
        a_desired,
        v,
        c,
        c_dot,
        c_ddot,
        z,
        z_dot,
        s,
        s_dot,
        w,
        mass_estimate,
        beta,
        Lambda,
        K_eps,
        K_r,
    )
    acceleration, rho = terms.acceleration, terms.rho
    mass_rate = tuple(
        adaptation_rate(acceleration[k], rho[k], adaptation_gain) for k in (0, 1)
    )
    return ControlTerms(
        terms.force,
        eps,
        s,
        mass_rate,
        rho,
        terms.velocity,
        terms.velocity_rate,
    )


def synchronous_control(
    *,
    e,
    e_dot,
    v_desired,
    a_desired,
    v,
    c,
    c_dot,
    c_ddot,
    w,
    mass_estimate,
    neighbors,
    owned,
    beta,
    Lambda,
    K_eps,
    K_r,
    adaptation_gain,
    z=None,
    z_dot=None,
) -> ControlTerms:
    """Evaluates robot i's synchronous controller given its neighbours' c e.

    Robot i's own data (errors e = q^d - q and e', desired q^d' and q^d'',
    velocity v, coupling c, c', c'', integral w, mass estimate) and, per
    neighbour slot, (z_k, z_k', link_k): the neighbour's coupled error
    z = c e and its rate (zero for a virtual robot) and whether the link
    exists (:func:`sync_errors`; the ring: robots i-1 then i+1, ``owned``
    (False, True)) give the force of eq. 12 (eq. 28), eps_i, s_i and
    M hat' (eq. 29). The non-synchronous baseline is beta = K_eps = 0.
    ``z``, ``z_dot``: the robot's own c e and its rate, when the caller has
    them already.
    """
    vectors = dict(
        e=e,
        e_dot=e_dot,
        v_desired=v_desired,
        a_desired=a_desired,
        v=v,
        w=w,
        mass_estimate=mass_estimate,
    )
    if z is not None:
        vectors.update(z=z, z_dot=z_dot)
    terms = control_terms(
        **{name: split(np.asarray(x, dtype=float)) for name, x in vectors.items()},
        c=split_matrix(c),
        c_dot=split_matrix(c_dot),
        c_ddot=split_matrix(c_ddot),
        neighbors=[
            (
                split(np.asarray(z_k, dtype=float)),
                split(np.asarray(z_dot_k, dtype=float)),
                np.asarray(link, dtype=float),
            )
            for z_k, z_dot_k, link in neighbors
        ],
        owned=owned,
        beta=beta,
        Lambda=Lambda,
        K_eps=K_eps,
        K_r=np.asarray(K_r, dtype=float),
        adaptation_gain=adaptation_gain,
    )
    return ControlTerms(*(join(v) for v in terms))


def fleet_synchronous_control(
    *,
    e,
    e_dot,
    v_desired,
    a_desired,
    v,
    c,
    c_dot,
    c_ddot,
    w,
    mass_estimate,
    active,
    graph,
    beta,
    Lambda,
    K_eps,
    K_r,
    adaptation_gain,
) -> ControlTerms:
    """Evaluates every robot's controller at once; arrays (..., n, 2 [, 2]).

    Robot i's neighbours are those of ``graph`` (:func:`neighbor_graph`;
    the ring: i-1 and i+1 modulo n) along the robot axis (-2 for vectors).
    Inactive robots are virtual: their c e and its rate are zero in their
    neighbours' laws (Remark 3); their own rows are computed as if their own
    c e were zero, too. Matches :func:`synchronous_control` robot by robot;
    ``sync_error`` is each robot's eps_i (the sum over the edges it is the
    first robot of; :func:`fleet_sync_errors` gives them edge by edge).
    """
    return synchronous_control(
        **_graph_inputs(e, e_dot, c, c_dot, active, graph),
        v_desired=v_desired,
        a_desired=a_desired,
        v=v,
        c=c,
        c_dot=c_dot,
        c_ddot=c_ddot,
        w=w,
        mass_estimate=mass_estimate,
        beta=beta,
        Lambda=Lambda,
        K_eps=K_eps,
        K_r=K_r,
        adaptation_gain=adaptation_gain,
    )


def fleet_velocity_terms(
    *, e, e_dot, v_desired, v, c, c_dot, w, active, graph, beta, Lambda
):
    """Returns (eps, velocity, rho): the sync errors of the graph's edges
    (eq. 7, (..., m, 2), :func:`fleet_sync_errors`), the reference
    velocity c^{-1} u (eq. 10) and rho (Theorem 1), (..., n, 2), of
    :func:`fleet_synchronous_control`, the same to the last bit, without
    the rest of the law (forces, rates), for analysis."""
    inputs = _graph_inputs(e, e_dot, c, c_dot, active, graph)
    pairs = {
        name: split(np.asarray(inputs[name], dtype=float))
        for name in ("e", "z", "z_dot")
    }
    _, s, _ = sync_error_terms(
        pairs["z"],
        pairs["z_dot"],
        [
            (split(z_k), split(z_dot_k), np.asarray(link, dtype=float))
            for z_k, z_dot_k, link in inputs["neighbors"]
        ],
        inputs["owned"],
    )
    velocity, rho, _ = velocity_terms(
        pairs["e"],
        split(np.asarray(v_desired, dtype=float)),
        split(np.asarray(v, dtype=float)),
        split_matrix(c),
        split_matrix(c_dot),
        pairs["z"],
        s,
        split(np.asarray(w, dtype=float)),
        beta,
        Lambda,
    )
    eps = _edge_errors(inputs["z"], graph)
    return eps, join(velocity), join(rho)


def fleet_sync_errors(*, e, c, active, graph):
    """Returns eps_e = link_e (c_i e_i - c_j e_j) (eq. 7) of every edge
    (i, j) of ``graph``, (..., m, 2) in m (the ring: edge i joins i and
    i+1), with inactive robots' z = c e held at 0 (virtual) and eps_e = 0
    where the link is cut: the sync errors of :func:`fleet_velocity_terms`,
    the same to the last bit, from the errors e (..., n, 2) and couplings
    c (..., n, 2, 2) alone."""
    mask = np.asarray(active, dtype=float)[..., None]
    return _edge_errors(join(mv(split_matrix(c), split(e))) * mask, graph)


def _edge_errors(z, graph):
    first, second = graph.edges[:, 0], graph.edges[:, 1]
    return graph.edge_link[..., None] * (z[..., first, :] - z[..., second, :])


def _graph_inputs(e, e_dot, c, c_dot, active, graph) -> dict:
    """The fleet's own and neighbour terms of :func:`synchronous_control`:
    e, e' and z = c e, z' masked by ``active`` (inactive robots are
    virtual), and per neighbour slot of ``graph`` the neighbours' z, z' and
    the links, with which slots each robot owns."""
    mask = np.asarray(active, dtype=float)[..., None]
    z, z_dot = coupled_error(c, c_dot, e, e_dot)
    z, z_dot = z * mask, z_dot * mask
    neighbors = [
        (z[..., index, :], z_dot[..., index, :], link)
        for index, link in zip(
            graph.neighbor.T, np.moveaxis(graph.link, -1, 0), strict=True
        )
    ]
    return dict(
        e=e * mask,
        e_dot=e_dot * mask,
        z=z,
        z_dot=z_dot,
        neighbors=neighbors,
        owned=graph.slot_owned(),
    )


class Graph(typing.NamedTuple):
    """Who reads whom (docs/equations.md section 11.13), for n robots.

    neighbor: (n, D) int, the robot robot i's k-th neighbour slot reads
        (padding slots: robot i itself, with link 0).
    link: (n, D) 1 where the slot's link exists, 0 where it is cut (the
        chain's ends, Remark 2), where it waits for a repair, or where the
        slot pads robot i's row to D; (..., n, D) from :meth:`repaired`.
    owned: (n, D) bool, whether robot i is the first robot of the slot's
        edge (its eps is z_i - z_j).
    edges: (m, 2) int, each edge's (first, second) robot: the topology's,
        sorted by the first (stably), then the repair's (section 11.14):
        the order of :func:`fleet_sync_errors`.
    edge_link: (m,) the edges' links; (..., m) from :meth:`repaired`.
    edge_slot: (m,) int, the edge's slot in its first robot's row.
    repair_slot: (n, D) bool, whether the slot waits for a repair (the
        repair's, and with a repair the chain's cut link).
    edge_cut: (m,) bool, whether the topology cuts the edge (the chain's
        link from robot n-1 to robot 0; a repair may link it).
    adjacency: per robot, the robots its linked edges join it to (the
        topology's, not the repair's).
    repair: whether the links follow :meth:`repaired` (planner.repair).

    A robot's slots hold the edges it is the second robot of, then those it
    is the first of, each in edge order, then the repair's: the ring's are
    robot i-1, then i+1, and a ring given as the edges [i, i+1] gets the
    same slots.
    """

    neighbor: np.ndarray
    link: np.ndarray
    owned: np.ndarray
    edges: np.ndarray
    edge_link: np.ndarray
    edge_slot: np.ndarray
    repair_slot: np.ndarray
    edge_cut: np.ndarray
    adjacency: tuple
    repair: bool = False

    def slot_owned(self):
        """``owned`` as :func:`sync_error_terms` takes it: a bool per slot
        where every robot agrees, else the slot's (n,) 0/1 floats."""
        out = []
        for column in self.owned.T:
            if column.all() or not column.any():
                out.append(bool(column.all()))
            else:
                out.append(column.astype(float))
        return tuple(out)

    def row(self, i: int):
        """Robot i's real slots (padding dropped): (neighbour, link, owned)
        per slot, in slot order."""
        return [
            (int(j), float(link), bool(mine))
            for j, link, mine, later in zip(
                self.neighbor[i],
                self.link[i],
                self.owned[i],
                self.repair_slot[i],
                strict=True,
            )
            if not (j == i and link == 0.0 and not mine and not later)
        ]

    def repaired_row(self, i: int, active) -> list:
        """Robot i's slot links (floats) when it sees the robots' ``active``
        flags (n,) (1 active): 0 for every slot if robot i is inactive,
        else 1 for a slot whose robot is active and joined to robot i by a
        linked path whose inner robots are all inactive (the graph with the
        inactive robots removed and their neighbours linked to each other;
        the ring closes around a gap), 0 for the others (section 11.14)."""
        if not active[i]:
            return [0.0] * self.link.shape[1]
        inactive = {j for j, flag in enumerate(active) if not flag}
        reached = _reachable(i, self.adjacency, inactive) - inactive
        return [
            1.0 if j in reached and (link > 0.0 or later) else 0.0
            for j, link, later in zip(
                self.neighbor[i], self.link[i], self.repair_slot[i], strict=True
            )
        ]

    def repaired(self, active) -> "Graph":
        """This graph with the links of :meth:`repaired_row` for every robot
        at the flags ``active`` (..., n) that all robots see: ``link``
        (..., n, D) and ``edge_link`` (..., m)."""
        active = np.asarray(active, dtype=float)
        flat = active.reshape(-1, active.shape[-1])
        link = np.empty((len(flat), *self.link.shape))
        known = {}
        for k, flags in enumerate(flat):
            key = flags.tobytes()
            if key not in known:
                known[key] = [self.repaired_row(i, flags) for i in range(len(flags))]
            link[k] = known[key]
        edge_link = link[:, self.edges[:, 0], self.edge_slot]
        shape = active.shape[:-1]
        return self._replace(
            link=link.reshape(*shape, *self.link.shape),
            edge_link=edge_link.reshape(*shape, len(self.edges)),
        )

    def tile(self, copies: int, block: int) -> "Graph":
        """Returns ``copies`` copies of this graph of ``block`` robots side
        by side (robots copy after copy; no edge across copies)."""
        offsets = block * np.arange(copies)
        return Graph(
            neighbor=(self.neighbor[None] + offsets[:, None, None]).reshape(
                -1, self.neighbor.shape[1]
            ),
            link=np.tile(self.link, (copies, 1)),
            owned=np.tile(self.owned, (copies, 1)),
            edges=(self.edges[None] + offsets[:, None, None]).reshape(-1, 2),
            edge_link=np.tile(self.edge_link, copies),
            edge_slot=np.tile(self.edge_slot, copies),
            repair_slot=np.tile(self.repair_slot, (copies, 1)),
            edge_cut=np.tile(self.edge_cut, copies),
            adjacency=tuple(
                tuple(j + offset for j in row)
                for offset in offsets
                for row in self.adjacency
            ),
            repair=self.repair,
        )


def ring_links(count: int, topology: str):
    """Returns link_next (count,): 1 where robot i is linked to robot i+1.

    A ring links every robot to the next modulo n; an open chain (Remark 2)
    drops the link from robot n-1 back to robot 0.
    """
    if topology not in ("ring", "chain"):
        raise ValueError(
            f"controller.topology must be ring or chain here, got {topology!r}"
        )
    links = np.ones(count)
    if topology == "chain":
        links[-1] = 0.0
    return links


def neighbor_graph(count: int, topology: str, edges=(), repairable=None) -> Graph:
    """Returns the :class:`Graph` of ``count`` robots linked by
    ``topology``: ``ring`` (robot i to i+1 modulo n), ``chain`` (the ring
    with the link from robot n-1 to robot 0 cut, Remark 2: its eps held at
    0) or ``graph``, whose ``edges`` [[i, j], ...] (undirected, each once,
    i != j; validated by the scenario) are oriented as given: the edge's
    eps is z_i - z_j.

    ``repairable``: None, no repair; else the robots that may be abandoned
    (planner.repair, section 11.14). Every robot then also gets a slot,
    with link 0 until a repair, for each robot a linked path through
    repairable robots joins it to (the repair's edges [i, j], i < j, after
    the topology's)."""
    if topology not in TOPOLOGIES:
        raise ValueError(
            f"controller.topology must be one of {TOPOLOGIES}, got {topology!r}"
        )
    if topology == "graph":
        edges = np.asarray(edges, dtype=int).reshape(-1, 2)
        edges = edges[np.argsort(edges[:, 0], kind="stable")]
        links = np.ones(len(edges))
    else:
        robots = np.arange(count)
        edges = np.stack([robots, (robots + 1) % count], axis=1)
        links = ring_links(count, topology)
    adjacency = [[] for _ in range(count)]
    for (first, second), link in zip(edges, links, strict=True):
        if link > 0.0:
            adjacency[first].append(int(second))
            adjacency[second].append(int(first))
    extra = []
    if repairable is not None:
        passable, known = set(repairable), {frozenset(e) for e in edges.tolist()}
        for i in range(count):
            for j in sorted(_reachable(i, adjacency, passable)):
                if j > i and frozenset((i, j)) not in known:
                    extra.append((i, j))
    slots = [[] for _ in range(count)]
    edge_slot = []
    for block, later in ((edges.tolist(), False), (extra, True)):
        for first, second in block:
            slots[second].append((first, False, later))
        for first, second in block:
            edge_slot.append(len(slots[first]))
            slots[first].append((second, True, later))
    # Links of the topology's slots, by edge.
    link_of = {}
    for (first, second), link in zip(edges.tolist(), links, strict=True):
        link_of[(first, second, True)] = link_of[(second, first, False)] = link
    width = max(len(row) for row in slots)
    neighbor = np.tile(np.arange(count)[:, None], (1, width))
    link = np.zeros((count, width))
    owned = np.zeros((count, width), dtype=bool)
    repair_slot = np.zeros((count, width), dtype=bool)
    for i, row in enumerate(slots):
        for k, (j, mine, later) in enumerate(row):
            neighbor[i, k], owned[i, k] = j, mine
            link[i, k] = 0.0 if later else link_of[(i, j, mine)]
            # A cut link (the chain's) may be linked by a repair too.
            cut = not later and link[i, k] == 0.0 and repairable is not None
            repair_slot[i, k] = later or cut
    all_edges = np.concatenate([edges, np.asarray(extra, dtype=int).reshape(-1, 2)])
    return Graph(
        neighbor=neighbor,
        link=link,
        owned=owned,
        edges=all_edges,
        edge_link=np.concatenate([links, np.zeros(len(extra))]),
        edge_slot=np.asarray(edge_slot, dtype=int),
        repair_slot=repair_slot,
        edge_cut=np.concatenate([links == 0.0, np.zeros(len(extra), dtype=bool)]),
        adjacency=tuple(tuple(row) for row in adjacency),
        repair=repairable is not None,
    )


def _reachable(i: int, adjacency, passable) -> set:
    """The robots other than i that a path from robot i reaches whose inner
    robots are all in ``passable``."""
    reached, frontier = set(), [i]
    seen = {i}
    while frontier:
        for j in adjacency[frontier.pop()]:
            if j not in seen:
                seen.add(j)
                reached.add(j)
                if j in passable:
                    frontier.append(j)
    return reached
