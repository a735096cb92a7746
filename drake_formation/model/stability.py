"""Theorem 1's Lyapunov function V and the margin its gains need
(docs/equations.md section 4). No Drake here.
"""

import numpy as np

from drake_formation.model.components import inv, split_matrix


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
    edge_K_eps=None,
):
    """Returns V of Theorem 1 as corrected in docs/equations.md section 4.

    V = sum_i [1/2 rho_i^T M_i rho_i + 1/2 w_i^T (Lambda beta K_eps) w_i]
        + sum_e 1/2 eps_e^T K_eps eps_e
    plus, when adaptive, sum_i 1/2 M tilde_i^T Gamma^{-1} M tilde_i (eq. 29's
    argument). Arrays (..., n, 2) per robot; eps (..., m, 2) per edge of the
    graph (the ring: m = n, edge i from robot i to i+1; section 11.13 for
    any graph); mass (..., n, 2) is the diagonal of M. Inactive robots
    contribute no rho or w term. Units: J (kg m^2 / s^2) when the coupling
    is dimensionless. The gains are numbers or one per robot (n,);
    ``edge_K_eps`` (one number or (m,), default ``K_eps``) weighs the
    edges' terms.
    """
    weight = 1.0 if active is None else np.asarray(active, dtype=float)
    edge_K_eps = K_eps if edge_K_eps is None else edge_K_eps
    edge_terms = edge_K_eps * np.sum(eps * eps, axis=-1)
    robot_terms = weight * np.sum(mass * rho * rho, axis=-1)
    integral_terms = weight * Lambda * beta * K_eps * np.sum(w * w, axis=-1)
    # One edge per robot (the ring, the chain) is summed robot by robot, as
    # it always was; any other graph's edges apart (the same V).
    paired = edge_terms.shape[-1] == robot_terms.shape[-1]
    if paired:
        per_robot = 0.5 * (robot_terms + edge_terms + integral_terms)
    else:
        per_robot = 0.5 * (robot_terms + integral_terms)
    if mass_error is not None and np.ndim(adaptation_gain) > 0:
        adaptive = np.asarray(adaptation_gain) > 0.0
        gamma = np.where(adaptive, adaptation_gain, 1.0)
        mass_terms = 0.5 * np.sum(mass_error**2, axis=-1) / gamma
        per_robot = per_robot + np.where(adaptive, mass_terms, 0.0)
    elif adaptation_gain > 0.0 and mass_error is not None:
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
