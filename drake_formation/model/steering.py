"""The heading laws: eq. 23 toward the goal, or along the velocity the
synchronous law steers to, each with its dead band (smoothed at its edge
in continuous mode). No Drake here.
"""

import numpy as np

from drake_formation.model.components import ops_of, split, wrap_angle_terms

# What the heading law turns a robot toward (see heading_law and
# velocity_heading_law).
HEADING_TARGETS = ("goal", "velocity")


# The width of the smooth edge of the heading dead bands in continuous mode,
# in units of the band (see band_edge).
BAND_EDGE = 4.0


def band_edge(norm2, deadband, width):
    """Returns the weight of the heading law at |x|^2 = ``norm2`` beside a
    dead band of radius ``deadband``: 0 inside it, 1 beyond (1 + width)
    deadband, and between them the quintic smoothstep u^3 (10 - 15 u + 6 u^2)
    of u = (|x| - deadband) / (width deadband), twice continuously
    differentiable in |x|."""
    ops = ops_of(norm2)
    u = (ops.sqrt(norm2) - deadband) / (width * deadband)
    u = ops.minimum(ops.maximum(u, 0.0), 1.0)
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


def _blend(torque, norm2, deadband, width, inertia, k_v, omega):
    # Inside the band the torque only damps: -I k_v omega.
    if not width:
        return torque
    damping = -inertia * k_v * omega
    return damping + band_edge(norm2, deadband, width) * (torque - damping)


def heading_terms(
    e, e_dot, e_ddot, theta, omega, inertia, k_p, k_v, deadband, band_edge=0.0
):
    """:func:`heading_law` by components: e, e', e'' pairs, the rest scalars.

    ``band_edge`` > 0 smooths the dead band's edge over [deadband, (1 +
    band_edge) deadband] (:func:`band_edge`): the torque goes from the band's
    -I k_v omega to eq. 23's with a weight twice differentiable in |e|. 0 is
    the hard switch of eq. 23's dead band.
    """
    ops = ops_of(e[0])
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
        theta_d_ddot
        + k_v * (theta_d_dot - omega)
        + k_p * wrap_angle_terms(theta_d - theta)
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
    ops = ops_of(velocity[0])
    vx, vy = velocity
    norm2 = vx * vx + vy * vy
    outside = norm2 >= deadband * deadband
    theta_d = ops.where(outside, ops.atan2(vy, vx), theta)
    cross = vx * velocity_rate[1] - vy * velocity_rate[0]
    theta_d_dot = ops.where(outside, cross / ops.where(outside, norm2, 1.0), 0.0)
    torque = inertia * (
        k_v * (theta_d_dot - omega) + k_p * wrap_angle_terms(theta_d - theta)
    )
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
