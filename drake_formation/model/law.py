"""The synchronization formation control law of Sun et al. (2009).

The law is written once, by components: a 2-vector is a pair (x, y), a 2x2
matrix the 4-tuple (m00, m01, m10, m11) of its rows, and each component
is any scalar that has + - * / (a float, a NumPy array of any shape, and
so also Drake's AutoDiffXd or symbolic Expression). One robot's Drake
systems evaluate it on floats (the fastest Python allows: no array
overhead); the fleet build on arrays of n robots; the analysis of logs on
(T, n) arrays. These component functions end in ``_terms`` or take pairs.

The array functions below them (``synchronous_control``,
``translational_law``, ...) take and return arrays
vectorized over leading axes: a vector has shape (..., 2), a matrix
(..., 2, 2), a per-robot scalar (...); they split their arguments into
components and call the component functions. Gains beta, Lambda, K_eps,
K_r, k_p, k_v are scalars (the paper's diagonal matrices with equal
entries). Equation numbers are the paper's; docs/equations.md restates
them. No Drake here.

Beside it in :mod:`drake_formation.model`: the components' algebra
(:mod:`.components`), the neighbour graph (:mod:`.graphs`), the heading
laws (:mod:`.steering`), the drives (:mod:`.drives`), Theorem 1's V and
margin (:mod:`.stability`) and the actuator limits (:mod:`.saturation`).
"""

import typing

import numpy as np

from drake_formation.model.components import inv, join, mv, split, split_matrix, tmv

# When the law is evaluated: at every sample of a zero-order hold, or always.
MODES = ("sampled", "continuous")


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
