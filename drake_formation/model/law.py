"""The synchronization formation control law of Sun et al. (2009), in NumPy.

Every function is vectorized over leading axes: a vector argument has shape
(..., 2), a matrix (..., 2, 2), a per-robot scalar (...). The per-robot Drake
systems call these with one robot's data; whole-fleet code and the analysis
of logs call them with (n, ...) or (T, n, ...) arrays. Gains beta, Lambda,
K_eps, K_r, k_p, k_v are scalars (the paper's diagonal matrices with equal
entries). Equation numbers are the paper's; docs/equations.md restates them.
No Drake here.
"""

import typing

import numpy as np

# The choices the law offers; the scenario schema and the systems check
# against these.
# Neighbour graph: a ring, or an open chain (Remark 2).
TOPOLOGIES = ("ring", "chain")
# When the law is evaluated: at every sample of a zero-order hold, or always.
MODES = ("sampled", "continuous")
# What the heading law turns a robot toward (see heading_law and
# velocity_heading_law).
HEADING_TARGETS = ("goal", "velocity")
# The robot's dynamics: eq. 1, or the differential drive of eqs. 44-48.
DRIVES = ("point_mass", "differential_drive")


# Above this many 2x2 products in one call, matvec works on the four
# entries as arrays: np.matmul loops over a stack of tiny matrices one by one
# (measured, (1000, 2, 2) @ (1000, 2): 186 us against 39 us; at 20 the two
# cost the same, and for one robot matmul is 4x faster).
_STACK_THRESHOLD = 64


def _entrywise(c00, c01, c10, c11, x):
    """Returns [[c00, c01], [c10, c11]] x with the entries as arrays."""
    x0, x1 = x[..., 0], x[..., 1]
    return np.stack([c00 * x0 + c01 * x1, c10 * x0 + c11 * x1], axis=-1)


def matvec(c, x):
    """Returns c x for stacks of 2x2 matrices and 2-vectors."""
    if c.size > 4 * _STACK_THRESHOLD:
        return _entrywise(c[..., 0, 0], c[..., 0, 1], c[..., 1, 0], c[..., 1, 1], x)
    return np.matmul(c, x[..., None])[..., 0]


def transpose_matvec(c, x):
    """Returns c^T x for stacks of 2x2 matrices and 2-vectors."""
    if c.size > 4 * _STACK_THRESHOLD:
        return _entrywise(c[..., 0, 0], c[..., 1, 0], c[..., 0, 1], c[..., 1, 1], x)
    return np.matmul(x[..., None, :], c)[..., 0, :]


def inverse(c):
    """Returns c^{-1} of a stack of 2x2 matrices by the adjugate."""
    det = c[..., 0, 0] * c[..., 1, 1] - c[..., 0, 1] * c[..., 1, 0]
    adj = np.stack(
        [
            np.stack([c[..., 1, 1], -c[..., 0, 1]], axis=-1),
            np.stack([-c[..., 1, 0], c[..., 0, 0]], axis=-1),
        ],
        axis=-2,
    )
    return adj / det[..., None, None]


def coupled_error(c, c_dot, e, e_dot):
    """Returns z = c e and z' = c' e + c e' (the terms equated in eq. 6).

    e = q^d - q (m) and e' (m/s); z in m (c is dimensionless for both
    couplings: A_i^{-1} of eq. 37, or orthonormal rows).
    """
    return matvec(c, e), matvec(c_dot, e) + matvec(c, e_dot)


def sync_errors(
    z, z_dot, z_next, z_dot_next, z_prev, z_dot_prev, link_next=1.0, link_prev=1.0
):
    """Returns eps_i (eq. 7), s_i = eps_i - eps_{i-1} (eq. 8) and s_i'.

    eps_i = c_i e_i - c_{i+1} e_{i+1}. ``link_next`` (``link_prev``) is 1 where
    the link to robot i+1 (from robot i-1) exists and 0 where an open chain
    removes it (Remark 2: eps_n is held at 0).
    """
    link_next = np.asarray(link_next, dtype=float)[..., None]
    link_prev = np.asarray(link_prev, dtype=float)[..., None]
    eps = link_next * (z - z_next)
    eps_prev = link_prev * (z_prev - z)
    s = eps - eps_prev
    s_dot = link_next * (z_dot - z_dot_next) - link_prev * (z_dot_prev - z_dot)
    return eps, s, s_dot


class LawTerms(typing.NamedTuple):
    """Outputs of the translational law for one or more robots.

    force: tau_q of eq. 12 (eq. 28 with the estimate), N.
    acceleration: c^{-1} (u' - c' q'), the reference acceleration, m/s^2.
    rho: c^{-1} r, the velocity-level error of Theorem 1, m/s.
    velocity: c^{-1} u, the velocity the law steers the robot to (eq. 10;
        rho = velocity - q'), m/s.
    velocity_rate: its time derivative c^{-1} (u' - c' c^{-1} u), m/s^2.
    """

    force: np.ndarray
    acceleration: np.ndarray
    rho: np.ndarray
    velocity: np.ndarray
    velocity_rate: np.ndarray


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
    E = z + beta * w
    E_dot = z_dot + beta * s
    u = matvec(c, v_desired) + matvec(c_dot, e) + beta * s + Lambda * E
    r = u - matvec(c, v)
    u_dot = (
        matvec(c_dot, v_desired)
        + matvec(c, a_desired)
        + matvec(c_ddot, e)
        + matvec(c_dot, e_dot)
        + beta * s_dot
        + Lambda * E_dot
    )
    c_inv = inverse(c)
    acceleration = matvec(c_inv, u_dot - matvec(c_dot, v))
    rho = matvec(c_inv, r)
    K_r = np.asarray(K_r, dtype=float)[..., None]
    force = mass_estimate * acceleration + K_r * rho + K_eps * transpose_matvec(c, s)
    velocity = matvec(c_inv, u)
    velocity_rate = matvec(c_inv, u_dot - matvec(c_dot, velocity))
    return LawTerms(force, acceleration, rho, velocity, velocity_rate)


def adaptation_rate(acceleration, rho, gain):
    """Returns M hat' = Gamma diag(acceleration * rho) (eq. 29), kg/s.

    ``acceleration`` and ``rho`` come from :func:`translational_law`; the
    product is elementwise; ``gain`` is Gamma (kg s^2 / m^2, so that the
    rate is in kg/s), 0 turns adaptation off.
    """
    return gain * acceleration * rho


def saturate(force, limit):
    """Returns ``force`` (..., 2) scaled down to norm ``limit`` (...) where it
    is longer (actuator saturation keeps the direction); inf: no limit."""
    norm = np.linalg.norm(force, axis=-1)
    scale = np.minimum(1.0, limit / np.where(norm > 0.0, norm, 1.0))
    return force * scale[..., None]


def wrap_angle(x):
    """Returns x wrapped to (-pi, pi] (rad)."""
    return np.pi - np.remainder(np.pi - x, 2.0 * np.pi)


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
    ex, ey = e[..., 0], e[..., 1]
    norm2 = ex * ex + ey * ey
    outside = norm2 >= deadband * deadband
    safe2 = np.where(outside, norm2, 1.0)
    cross = ex * e_dot[..., 1] - ey * e_dot[..., 0]
    dot = ex * e_dot[..., 0] + ey * e_dot[..., 1]
    cross_dd = ex * e_ddot[..., 1] - ey * e_ddot[..., 0]
    theta_d = np.where(outside, np.arctan2(ey, ex), theta)
    theta_d_dot = np.where(outside, cross / safe2, 0.0)
    theta_d_ddot = np.where(
        outside, cross_dd / safe2 - 2.0 * dot * cross / safe2**2, 0.0
    )
    return inertia * (
        theta_d_ddot + k_v * (theta_d_dot - omega) + k_p * wrap_angle(theta_d - theta)
    )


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
    vx, vy = velocity[..., 0], velocity[..., 1]
    norm2 = vx * vx + vy * vy
    outside = norm2 >= deadband * deadband
    theta_d = np.where(outside, np.arctan2(vy, vx), theta)
    cross = vx * velocity_rate[..., 1] - vy * velocity_rate[..., 0]
    theta_d_dot = np.where(outside, cross / np.where(outside, norm2, 1.0), 0.0)
    return inertia * (k_v * (theta_d_dot - omega) + k_p * wrap_angle(theta_d - theta))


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
    mass = np.asarray(mass, dtype=float)[..., None]
    h = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    h_perp = np.stack([-h[..., 1], h[..., 0]], axis=-1)
    v = np.sum(velocity * h, axis=-1)[..., None]
    w = np.sum(velocity * h_perp, axis=-1)[..., None]
    omega = np.asarray(omega, dtype=float)[..., None]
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


def ring_links(count: int, topology: str):
    """Returns link_next (count,): 1 where robot i is linked to robot i+1.

    A ring links every robot to the next modulo n; an open chain (Remark 2)
    drops the link from robot n-1 back to robot 0.
    """
    if topology not in TOPOLOGIES:
        raise ValueError(
            f"controller.topology must be one of {TOPOLOGIES}, got {topology!r}"
        )
    links = np.ones(count)
    if topology == "chain":
        links[-1] = 0.0
    return links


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

    V = sum_i [1/2 rho_i^T M_i rho_i + 1/2 eps_i^T K_eps eps_i
               + 1/2 w_i^T (Lambda beta K_eps) w_i]
    plus, when adaptive, sum_i 1/2 M tilde_i^T Gamma^{-1} M tilde_i (eq. 29's
    argument). Arrays (..., n, 2); mass (..., n, 2) is the diagonal of M.
    Inactive robots contribute no rho or w term. Units: J (kg m^2 / s^2) when
    the coupling is dimensionless.
    """
    weight = 1.0 if active is None else np.asarray(active, dtype=float)
    per_robot = 0.5 * (
        weight * np.sum(mass * rho * rho, axis=-1)
        + K_eps * np.sum(eps * eps, axis=-1)
        + weight * Lambda * beta * K_eps * np.sum(w * w, axis=-1)
    )
    if adaptation_gain > 0.0 and mass_error is not None:
        per_robot = per_robot + 0.5 * np.sum(mass_error**2, axis=-1) / adaptation_gain
    return np.sum(per_robot, axis=-1)


def theorem1_margin(c, c_dot, mass, K_r):
    """Returns the smallest eigenvalue of sym(K_r I - M (c^{-1})' c), N s/m.

    Theorem 1 needs it >= 0 at all times. (c^{-1})' c = -c^{-1} c', so the
    matrix is K_r I + M c^{-1} c'. Shapes: c (..., 2, 2), mass and K_r (...).
    """
    P = np.matmul(inverse(c), c_dot) * np.asarray(mass, dtype=float)[..., None, None]
    sym = 0.5 * (P + np.swapaxes(P, -1, -2))
    # Eigenvalues of a symmetric 2x2 [[p, q], [q, r]] in closed form.
    p, q, r = sym[..., 0, 0], sym[..., 0, 1], sym[..., 1, 1]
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
    """

    force: np.ndarray
    sync_error: np.ndarray
    integral_rate: np.ndarray
    mass_rate: np.ndarray
    rho: np.ndarray
    velocity: np.ndarray
    velocity_rate: np.ndarray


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
    z_next,
    z_dot_next,
    z_prev,
    z_dot_prev,
    link_next,
    link_prev,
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
    velocity v, coupling c, c', c'', integral w, mass estimate) and the coupled
    errors z = c e, z' of robots i+1 and i-1 (zero for a virtual robot) give
    the force of eq. 12 (eq. 28), eps_i, s_i and M hat' (eq. 29).
    The non-synchronous baseline is beta = K_eps = 0. ``z``, ``z_dot``: the
    robot's own c e and its rate, when the caller has them already.
    """
    if z is None:
        z, z_dot = coupled_error(c, c_dot, e, e_dot)
    eps, s, s_dot = sync_errors(
        z, z_dot, z_next, z_dot_next, z_prev, z_dot_prev, link_next, link_prev
    )
    terms = translational_law(
        e=e,
        e_dot=e_dot,
        v_desired=v_desired,
        a_desired=a_desired,
        v=v,
        c=c,
        c_dot=c_dot,
        c_ddot=c_ddot,
        z=z,
        z_dot=z_dot,
        s=s,
        s_dot=s_dot,
        w=w,
        mass_estimate=mass_estimate,
        beta=beta,
        Lambda=Lambda,
        K_eps=K_eps,
        K_r=K_r,
    )
    mass_rate = adaptation_rate(terms.acceleration, terms.rho, adaptation_gain)
    return ControlTerms(
        terms.force,
        eps,
        s,
        mass_rate,
        terms.rho,
        terms.velocity,
        terms.velocity_rate,
    )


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
    link_next,
    beta,
    Lambda,
    K_eps,
    K_r,
    adaptation_gain,
) -> ControlTerms:
    """Evaluates every robot's controller at once; arrays (..., n, 2 [, 2]).

    Robot i's neighbours are i-1 and i+1 modulo n along the robot axis (-2 for
    vectors). Inactive robots are virtual: their c e and its rate are zero in
    their neighbours' laws (Remark 3); their own rows are computed as if their
    own c e were zero, too. Matches :func:`synchronous_control` robot by robot.
    """
    mask = np.asarray(active, dtype=float)[..., None]
    z, z_dot = coupled_error(c, c_dot, e, e_dot)
    z, z_dot = z * mask, z_dot * mask
    link_prev = ring_shift(np.asarray(link_next, dtype=float)[..., None], 1)[..., 0]
    return synchronous_control(
        e=e * mask,
        e_dot=e_dot * mask,
        v_desired=v_desired,
        a_desired=a_desired,
        v=v,
        c=c,
        c_dot=c_dot,
        c_ddot=c_ddot,
        w=w,
        mass_estimate=mass_estimate,
        z_next=ring_shift(z, -1),
        z_dot_next=ring_shift(z_dot, -1),
        z_prev=ring_shift(z, 1),
        z_dot_prev=ring_shift(z_dot, 1),
        link_next=link_next,
        link_prev=link_prev,
        beta=beta,
        Lambda=Lambda,
        K_eps=K_eps,
        K_r=K_r,
        adaptation_gain=adaptation_gain,
        z=z,
        z_dot=z_dot,
    )


def ring_shift(x, k):
    """np.roll(x, k, axis=-2) for k = +-1 (robot i gets robot i-k's row),
    without np.roll's overhead."""
    if k == 1:
        return np.concatenate([x[..., -1:, :], x[..., :-1, :]], axis=-2)
    return np.concatenate([x[..., 1:, :], x[..., :1, :]], axis=-2)
