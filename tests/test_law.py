import numpy as np
import pytest

from drake_formation.model import (
    components,
    drives,
    graphs,
    law,
    saturation,
    stability,
    steering,
)
from drake_formation.model.formation import SuperellipseFormation
from drake_formation.model.schedules import Schedule

GAINS = dict(beta=15.0, Lambda=35.0, K_eps=10.0)
N = 5


def _formation(coupling="inverse_shape"):
    phases = [Schedule(np.radians(360 * (i + 0.5) / N) + 0.1, None) for i in range(N)]
    return SuperellipseFormation(
        a=Schedule(2.0, 2.5, "rational"),
        b=Schedule(1.0),
        m=Schedule(1.0, 0.5, "exponential"),
        phases=phases,
        coupling=coupling,
    )


def _deviation(t):
    """A smooth robot trajectory offset from the desired one: q, q', q''."""
    k = np.arange(N)[:, None] + np.array([1.0, 2.0])
    return (0.1 * np.sin(k * t), 0.1 * k * np.cos(k * t), -0.1 * k**2 * np.sin(k * t))


def _control(
    formation, t, q, v, w, active=None, topology="ring", mass=None, gamma=0.0, K_r=120.0
):
    r = formation.reference(t)
    mass = np.full((N, 2), 1.3) if mass is None else mass
    return law.fleet_synchronous_control(
        e=r.q_desired - q,
        e_dot=r.v_desired - v,
        v_desired=r.v_desired,
        a_desired=r.a_desired,
        v=v,
        c=r.c,
        c_dot=r.c_dot,
        c_ddot=r.c_ddot,
        w=w,
        mass_estimate=mass,
        active=np.ones(N) if active is None else active,
        graph=graphs.neighbor_graph(N, topology),
        K_r=K_r,
        adaptation_gain=gamma,
        **GAINS,
    ), r


@pytest.mark.parametrize("topology", ["ring", "chain"])
def test_fleet_velocity_terms_are_those_of_the_whole_law_bit_for_bit(topology):
    # analyze computes only these; they must be the controllers' own numbers.
    formation = _formation()
    t = np.array([0.05, 0.3, 1.2])
    q, v, _ = _deviation(t[:, None, None])
    r = formation.reference(t)
    q, v = r.q_desired + q, r.v_desired + v
    w = np.random.default_rng(2).normal(size=q.shape)
    active = np.ones((len(t), N))
    active[1, 2] = 0.0
    terms, _ = _control(formation, t, q, v, w, active=active, topology=topology)
    eps, velocity, rho = law.fleet_velocity_terms(
        e=r.q_desired - q,
        e_dot=r.v_desired - v,
        v_desired=r.v_desired,
        v=v,
        c=r.c,
        c_dot=r.c_dot,
        w=w,
        active=active,
        graph=graphs.neighbor_graph(N, topology),
        beta=GAINS["beta"],
        Lambda=GAINS["Lambda"],
    )
    np.testing.assert_array_equal(eps, terms.sync_error)
    np.testing.assert_array_equal(velocity, terms.velocity)
    np.testing.assert_array_equal(rho, terms.rho)
    # What a Monte Carlo batch computes, for samples stacked in front.
    e = r.q_desired - q
    stacked = law.fleet_sync_errors(
        e=np.stack([e, 2 * e]),
        c=r.c,
        active=np.stack([active, active]),
        graph=graphs.neighbor_graph(N, topology),
    )
    np.testing.assert_array_equal(stacked[0], terms.sync_error)
    np.testing.assert_array_equal(stacked[1], 2 * stacked[0])  # each its own


def test_inverse_of_2x2_stack():
    rng = np.random.default_rng(0)
    c = rng.normal(size=(7, 2, 2)) + 3 * np.eye(2)
    np.testing.assert_allclose(
        components.inverse(c) @ c, np.tile(np.eye(2), (7, 1, 1)), atol=1e-12
    )


def test_sync_errors_ring_sum_to_zero_and_chain_drops_the_last_link():
    rng = np.random.default_rng(1)
    z, z_dot = rng.normal(size=(N, 2)), rng.normal(size=(N, 2))
    for topology in ("ring", "chain"):
        links = graphs.ring_links(N, topology)
        eps, s, _ = law.sync_errors(
            z,
            z_dot,
            [
                (np.roll(z, 1, 0), np.roll(z_dot, 1, 0), np.roll(links, 1)),
                (np.roll(z, -1, 0), np.roll(z_dot, -1, 0), links),
            ],
            (False, True),
        )
        np.testing.assert_allclose(eps[0], z[0] - z[1])
        np.testing.assert_allclose(s.sum(axis=0), 0.0, atol=1e-12)
        if topology == "ring":
            np.testing.assert_allclose(eps.sum(axis=0), 0.0, atol=1e-12)
            np.testing.assert_allclose(s[1], 2 * z[1] - z[2] - z[0])
        else:
            np.testing.assert_array_equal(eps[-1], 0.0)
            np.testing.assert_allclose(s[0], z[0] - z[1])
            np.testing.assert_allclose(s[-1], z[-1] - z[-2])


def test_neighbor_graph_rejects_unknown_topology():
    with pytest.raises(ValueError, match=r"controller.topology.*'star'"):
        graphs.neighbor_graph(3, "star")


def _deviated_control(formation, t, w):
    """The law (terms, reference) at time t on the trajectory of _deviation."""
    d_q, d_v, _ = _deviation(t)
    r = formation.reference(t)
    return _control(formation, t, r.q_desired + d_q, r.v_desired + d_v, w)


@pytest.mark.parametrize("coupling", ["inverse_shape", "curve_frame"])
def test_u_dot_is_the_exact_derivative_of_u(coupling):
    # acceleration = c^{-1}(u' - c' q') and r = u - c q', so
    # acceleration = c^{-1} r' + q'' along any trajectory with w' = s.
    formation = _formation(coupling)
    t, h = 0.8, 1e-5
    w = 0.01 * np.random.default_rng(2).normal(size=(N, 2))
    terms, ref = _deviated_control(formation, t, w)
    d_a = _deviation(t)[2]
    plus, ref_p = _deviated_control(formation, t + h, w + h * terms.integral_rate)
    minus, ref_m = _deviated_control(formation, t - h, w - h * terms.integral_rate)
    r_plus = components.matvec(ref_p.c, plus.rho)
    r_minus = components.matvec(ref_m.c, minus.rho)
    r_dot = (r_plus - r_minus) / (2 * h)
    expected = components.matvec(components.inverse(ref.c), r_dot) + ref.a_desired + d_a
    # force = M acceleration + K_r rho + c^T K_eps s (eq. 12).
    feedforward = (
        terms.force
        - 120.0 * terms.rho
        - 10.0 * components.transpose_matvec(ref.c, terms.integral_rate)
    )
    np.testing.assert_allclose(feedforward, 1.3 * expected, rtol=1e-6, atol=1e-5)


def _fleet_rhs(formation, mass, t, x):
    q, v, w = x[:, 0:2], x[:, 2:4], x[:, 4:6]
    terms, _ = _control(formation, t, q, v, w, mass=mass)
    return np.concatenate([v, terms.force / mass, terms.integral_rate], axis=1)


def _rk4(formation, mass, x, t, dt):
    k1 = _fleet_rhs(formation, mass, t, x)
    k2 = _fleet_rhs(formation, mass, t + dt / 2, x + dt / 2 * k1)
    k3 = _fleet_rhs(formation, mass, t + dt / 2, x + dt / 2 * k2)
    k4 = _fleet_rhs(formation, mass, t + dt, x + dt * k3)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_lyapunov_function_decreases_along_the_closed_loop():
    # Theorem 1 with the corrected V (docs/equations.md section 4), integrated
    # here in plain NumPy (RK4) to test the law apart from Drake.
    formation = _formation()
    mass = np.repeat((0.5 + 0.3 * np.arange(N))[:, None], 2, axis=1)
    r0 = formation.reference(0.0)
    x = np.concatenate(
        [r0.q_desired + 0.05, np.zeros((N, 2)), np.zeros((N, 2))], axis=1
    )
    dt, values = 1e-3, []
    for k in range(1500):
        t = k * dt
        terms, _ = _control(formation, t, x[:, 0:2], x[:, 2:4], x[:, 4:6], mass=mass)
        values.append(
            stability.lyapunov(
                rho=terms.rho, mass=mass, eps=terms.sync_error, w=x[:, 4:6], **GAINS
            )
        )
        x = _rk4(formation, mass, x, t, dt)
    values = np.array(values)
    assert values[0] > 1.0
    assert np.max(np.diff(values)) < 1e-9 * values[0]
    assert values[-1] < 1e-3 * values[0]


def test_per_robot_control_matches_the_fleet_and_virtual_robots_are_zero():
    formation = _formation()
    rng = np.random.default_rng(3)
    r = formation.reference(0.5)
    q = r.q_desired + 0.1 * rng.normal(size=(N, 2))
    v = r.v_desired + 0.1 * rng.normal(size=(N, 2))
    w = 0.05 * rng.normal(size=(N, 2))
    active = np.array([1.0, 1.0, 0.0, 1.0, 1.0])
    fleet, _ = _control(formation, 0.5, q, v, w, active=active, topology="chain")
    links = graphs.ring_links(N, "chain")
    e, e_dot = r.q_desired - q, r.v_desired - v
    z, z_dot = law.coupled_error(r.c, r.c_dot, e, e_dot)
    for i in (0, 1, 3, 4):
        nxt, prv = (i + 1) % N, (i - 1) % N
        one = law.synchronous_control(
            e=e[i],
            e_dot=e_dot[i],
            v_desired=r.v_desired[i],
            a_desired=r.a_desired[i],
            v=v[i],
            c=r.c[i],
            c_dot=r.c_dot[i],
            c_ddot=r.c_ddot[i],
            w=w[i],
            mass_estimate=np.full(2, 1.3),
            neighbors=[
                (active[prv] * z[prv], active[prv] * z_dot[prv], links[prv]),
                (active[nxt] * z[nxt], active[nxt] * z_dot[nxt], links[i]),
            ],
            owned=(False, True),
            K_r=120.0,
            adaptation_gain=0.0,
            **GAINS,
        )
        for a, b in zip(one, fleet, strict=True):
            np.testing.assert_allclose(a, b[i], rtol=1e-12, atol=1e-12)
    # Robot 1's next neighbour (2) is virtual: eps_1 = c_1 e_1 - 0.
    np.testing.assert_allclose(fleet.sync_error[1], z[1])


def _floats(row):
    return tuple(np.asarray(row, dtype=float).ravel().tolist())


def test_the_law_on_floats_equals_the_law_on_arrays_bit_for_bit():
    # One formulation: the per-robot systems call the component functions
    # with Python floats, the fleet and the analysis with arrays.
    formation = _formation()
    rng = np.random.default_rng(7)
    r = formation.reference(0.4)
    q = r.q_desired + 0.1 * rng.normal(size=(N, 2))
    v = r.v_desired + 0.1 * rng.normal(size=(N, 2))
    w = 0.05 * rng.normal(size=(N, 2))
    mass = rng.uniform(1.0, 2.0, size=(N, 2))
    fleet, _ = _control(formation, 0.4, q, v, w, mass=mass, gamma=0.2)
    e, e_dot = r.q_desired - q, r.v_desired - v
    z, z_dot = law.coupled_error(r.c, r.c_dot, e, e_dot)
    for i in range(N):
        nxt, prv = (i + 1) % N, (i - 1) % N
        one = law.control_terms(
            *map(_floats, (e[i], e_dot[i], r.v_desired[i], r.a_desired[i], v[i])),
            *map(_floats, (r.c[i], r.c_dot[i], r.c_ddot[i], w[i], mass[i])),
            [
                (_floats(z[prv]), _floats(z_dot[prv]), 1.0),
                (_floats(z[nxt]), _floats(z_dot[nxt]), 1.0),
            ],
            (False, True),
            K_r=120.0,
            adaptation_gain=0.2,
            **GAINS,
        )
        for a, b in zip(one, fleet, strict=True):
            assert all(isinstance(x, float) for x in a)
            np.testing.assert_array_equal(a, b[i])
    theta, omega = rng.normal(size=N), rng.normal(size=N)
    e_ddot = rng.normal(size=(N, 2))
    heading = dict(inertia=0.3, k_p=25.0, k_v=10.0, deadband=0.001)
    torques = steering.heading_law(
        e=e, e_dot=e_dot, e_ddot=e_ddot, theta=theta, omega=omega, **heading
    )
    toward = steering.velocity_heading_law(
        velocity=fleet.velocity,
        velocity_rate=fleet.velocity_rate,
        theta=theta,
        omega=omega,
        **heading,
    )
    for i in range(N):
        x = float(theta[i]), float(omega[i])
        one = steering.heading_terms(
            _floats(e[i]), _floats(e_dot[i]), _floats(e_ddot[i]), *x, **heading
        )
        assert isinstance(one, float) and one == torques[i]
        one = steering.velocity_heading_terms(
            _floats(fleet.velocity[i]), _floats(fleet.velocity_rate[i]), *x, **heading
        )
        assert isinstance(one, float) and one == toward[i]


def test_non_synchronous_baseline_ignores_the_neighbours():
    formation = _formation()
    r = formation.reference(0.3)
    gains = dict(beta=0.0, Lambda=35.0, K_eps=0.0)

    def forces(q):
        return law.fleet_synchronous_control(
            e=r.q_desired - q,
            e_dot=np.zeros((N, 2)),
            v_desired=r.v_desired,
            a_desired=r.a_desired,
            v=r.v_desired,
            c=r.c,
            c_dot=r.c_dot,
            c_ddot=r.c_ddot,
            w=np.zeros((N, 2)),
            mass_estimate=np.ones((N, 2)),
            active=np.ones(N),
            graph=graphs.neighbor_graph(N, "ring"),
            K_r=120.0,
            adaptation_gain=0.0,
            **gains,
        ).force

    q = r.q_desired + 0.1
    moved = q.copy()
    moved[1] += 0.3
    before, after = forces(q), forces(moved)
    np.testing.assert_allclose(np.delete(after, 1, 0), np.delete(before, 1, 0))
    assert not np.allclose(after[1], before[1])
    gains.update(GAINS)
    assert not np.allclose(np.delete(forces(moved), 1, 0), np.delete(forces(q), 1, 0))


def test_adaptation_rate_is_elementwise_product():
    np.testing.assert_allclose(
        law.adaptation_rate(np.array([1.0, -2.0]), np.array([3.0, 0.5]), 0.1),
        [0.3, -0.1],
    )


def test_heading_law_matches_atan2_derivatives():
    # e(t) = [cos 0.3 t + 2, t^2]: theta_d = atan2(e_y, e_x).
    def e_of(t):
        return np.array([np.cos(0.3 * t) + 2, t**2])

    t, h = 0.9, 1e-4
    e = e_of(t)
    e_dot = (e_of(t + h) - e_of(t - h)) / (2 * h)
    e_ddot = (e_of(t + h) - 2 * e + e_of(t - h)) / h**2

    def theta_d(s):
        x = e_of(s)
        return np.arctan2(x[1], x[0])

    td_dot = (theta_d(t + h) - theta_d(t - h)) / (2 * h)
    td_ddot = (theta_d(t + h) - 2 * theta_d(t) + theta_d(t - h)) / h**2
    theta, omega = 0.2, -0.4
    torque = steering.heading_law(
        e=e,
        e_dot=e_dot,
        e_ddot=e_ddot,
        theta=theta,
        omega=omega,
        inertia=1.8,
        k_p=10.0,
        k_v=10.0,
        deadband=1e-3,
    )
    expected = 1.8 * (td_ddot + 10 * (td_dot - omega) + 10 * (theta_d(t) - theta))
    np.testing.assert_allclose(torque, expected, rtol=1e-5)


def test_heading_dead_band_only_damps():
    torque = steering.heading_law(
        e=np.array([1e-5, -2e-5]),
        e_dot=np.array([3.0, 1.0]),
        e_ddot=np.array([5.0, 5.0]),
        theta=1.0,
        omega=0.5,
        inertia=2.0,
        k_p=10.0,
        k_v=4.0,
        deadband=1e-3,
    )
    assert torque == pytest.approx(-2.0 * 4.0 * 0.5)
    just_outside = steering.heading_law(
        e=np.array([1e-3, 0.0]),
        e_dot=np.zeros(2),
        e_ddot=np.zeros(2),
        theta=0.5,
        omega=0.0,
        inertia=1.0,
        k_p=10.0,
        k_v=4.0,
        deadband=1e-3,
    )
    assert just_outside == pytest.approx(10.0 * (0.0 - 0.5))


def test_velocity_heading_law_turns_along_the_reference_velocity():
    common = dict(inertia=2.0, k_p=10.0, k_v=4.0, deadband=1e-3)
    # v along +y, turning at v x v' / |v|^2 = (0 * 0 - 3 * (-1.5)) / 9 =
    # 0.5 rad/s; the robot faces +x at rest.
    torque = steering.velocity_heading_law(
        velocity=np.array([0.0, 3.0]),
        velocity_rate=np.array([-1.5, 0.0]),
        theta=0.0,
        omega=0.0,
        **common,
    )
    assert torque == pytest.approx(2.0 * (4.0 * 0.5 + 10.0 * np.pi / 2))
    # The shortest way round: v at -170 deg from a heading of 170 deg.
    torque = steering.velocity_heading_law(
        velocity=np.array([np.cos(-np.radians(170)), np.sin(-np.radians(170))]),
        velocity_rate=np.zeros(2),
        theta=np.radians(170),
        omega=0.0,
        **common,
    )
    assert torque == pytest.approx(2.0 * 10.0 * np.radians(20))
    # Inside the dead band the heading is held: the torque only damps.
    torque = steering.velocity_heading_law(
        velocity=np.array([9e-4, 0.0]),
        velocity_rate=np.array([0.0, 5.0]),
        theta=1.0,
        omega=0.5,
        **common,
    )
    assert torque == pytest.approx(-2.0 * 4.0 * 0.5)


@pytest.mark.parametrize("coupling", ["inverse_shape", "curve_frame"])
def test_reference_velocity_is_c_inverse_u_and_its_rate_is_exact(coupling):
    formation = _formation(coupling)
    t, h = 0.8, 1e-5
    w = 0.01 * np.random.default_rng(4).normal(size=(N, 2))
    terms, ref = _deviated_control(formation, t, w)
    # rho = c^{-1} r = c^{-1} u - q' (eq. 11).
    np.testing.assert_allclose(
        terms.velocity - terms.rho, ref.v_desired + _deviation(t)[1], atol=1e-12
    )
    plus, _ = _deviated_control(formation, t + h, w + h * terms.integral_rate)
    minus, _ = _deviated_control(formation, t - h, w - h * terms.integral_rate)
    np.testing.assert_allclose(
        terms.velocity_rate,
        (plus.velocity - minus.velocity) / (2 * h),
        rtol=1e-6,
        atol=1e-6,
    )


def test_no_slip_force_keeps_the_speed_and_removes_the_sideways_velocity():
    rng = np.random.default_rng(3)
    mass, theta, omega = (
        rng.uniform(0.5, 2, 4),
        rng.uniform(-3, 3, 4),
        rng.normal(size=4),
    )
    velocity = rng.normal(size=(4, 2))
    drive = rng.normal(size=4)  # the wheels' force along the heading, N
    h = np.stack([np.cos(theta), np.sin(theta)], -1)
    h_perp = np.stack([-h[:, 1], h[:, 0]], -1)
    reaction = drives.no_slip_force(mass, theta, velocity, omega, settling_rate=7.0)
    acceleration = (drive[:, None] * h + reaction) / mass[:, None]
    # d/dt (q' . h) = q'' . h + q' . (omega h_perp), likewise for h_perp.
    v_dot = np.sum(acceleration * h, -1) + omega * np.sum(velocity * h_perp, -1)
    w_dot = np.sum(acceleration * h_perp, -1) - omega * np.sum(velocity * h, -1)
    np.testing.assert_allclose(v_dot, drive / mass, atol=1e-12)
    np.testing.assert_allclose(w_dot, -7.0 * np.sum(velocity * h_perp, -1), atol=1e-12)
    # Rolling along the heading, the reaction is the centripetal force.
    along = 1.5 * h
    np.testing.assert_allclose(
        drives.no_slip_force(mass, theta, along, omega),
        (mass * omega * 1.5)[:, None] * h_perp,
        atol=1e-12,
    )


def test_wrap_angle_range():
    x = np.array([-np.pi, np.pi, 3 * np.pi, 0.1, -7.0])
    w = components.wrap_angle(x)
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(x), atol=1e-12)


@pytest.mark.parametrize(
    "theta_deg", [0.0, 30.0, 44.9, 45.1, 89.999, 90.0, 135.0, 180.0, -60.0]
)
def test_wheel_map_inverts_the_body_wrench(theta_deg):
    theta = np.radians(theta_deg)
    geometry = dict(wheel_radius=0.0975, half_wheel_base=0.165)
    wanted = np.array([2.0, -1.5])
    tau = drives.wheel_torques(wanted, 0.7, theta, **geometry)
    assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) < 10)
    force, torque = drives.body_wrench(tau, theta, **geometry)
    assert torque == pytest.approx(0.7)
    # Eq. 47 keeps the x force where |cos| >= |sin|, eq. 48 the y force.
    axis = 0 if abs(np.cos(theta)) >= abs(np.sin(theta)) else 1
    assert force[axis] == pytest.approx(wanted[axis])
    cross = np.cos(theta) * force[1] - np.sin(theta) * force[0]
    assert cross == pytest.approx(0.0, abs=1e-12)


def test_theorem1_margin_closed_forms():
    # Orthonormal curve frame: (c^{-1})' c is skew, the margin is K_r itself.
    r = _formation("curve_frame").reference(0.4)
    np.testing.assert_allclose(
        stability.theorem1_margin(r.c, r.c_dot, 2.0, 5.0), 5.0, atol=1e-12
    )
    # Inverse shape: c^{-1} = A diagonal, margin = K_r - m max(A'/A).
    r = _formation("inverse_shape").reference(0.4)
    A = np.stack([1 / r.c[:, 0, 0], 1 / r.c[:, 1, 1]], axis=1)
    A_dot = np.stack(
        [-r.c_dot[:, 0, 0] / r.c[:, 0, 0] ** 2, -r.c_dot[:, 1, 1] / r.c[:, 1, 1] ** 2],
        axis=1,
    )
    expected = 5.0 - 2.0 * np.max(A_dot / A, axis=1)
    np.testing.assert_allclose(
        stability.theorem1_margin(r.c, r.c_dot, 2.0, 5.0), expected, rtol=1e-10
    )


def test_lyapunov_terms():
    eps = np.array([[1.0, 0.0], [0.0, 2.0]])
    v = stability.lyapunov(
        rho=np.zeros((2, 2)),
        mass=np.ones((2, 2)),
        eps=eps,
        w=np.ones((2, 2)),
        beta=2.0,
        Lambda=3.0,
        K_eps=0.5,
    )
    assert v == pytest.approx(0.5 * 0.5 * 5.0 + 0.5 * 3.0 * 2.0 * 0.5 * 4.0)


def test_lyapunov_with_a_gain_per_robot_is_the_sum_of_each_robots_terms():
    rng = np.random.default_rng(3)
    terms = dict(
        rho=rng.normal(size=(2, 2)),
        mass=np.ones((2, 2)),
        eps=rng.normal(size=(2, 2)),
        w=rng.normal(size=(2, 2)),
        mass_error=rng.normal(size=(2, 2)),
    )
    gains = dict(beta=[2.0, 4.0], Lambda=[3.0, 1.0], K_eps=[0.5, 2.0])
    v = stability.lyapunov(
        **terms,
        **{name: np.array(value) for name, value in gains.items()},
        adaptation_gain=np.array([0.0, 0.25]),
    )
    # Robot i with its own gains (a paired graph: edge i is robot i's).
    expected = 0.0
    for i, gamma in enumerate((0.0, 0.25)):
        row = {name: value[i : i + 1] for name, value in terms.items()}
        expected += stability.lyapunov(
            **row,
            **{name: value[i] for name, value in gains.items()},
            adaptation_gain=gamma,
        )
    assert v == pytest.approx(expected, rel=1e-14)
    uniform = {name: np.full(2, 1.5) for name in gains}
    np.testing.assert_array_equal(
        stability.lyapunov(**terms, **uniform, adaptation_gain=np.full(2, 0.5)),
        stability.lyapunov(**terms, **dict.fromkeys(gains, 1.5), adaptation_gain=0.5),
    )


@pytest.mark.parametrize("n", [1, 3, 64, 65, 1000])
def test_matvec_and_its_transpose_on_small_and_large_stacks(n):
    # Both branches of matvec (np.matmul for few products, the entries as
    # arrays for many) against einsum.
    rng = np.random.default_rng(n)
    c, x = rng.normal(size=(n, 2, 2)), rng.normal(size=(n, 2))
    np.testing.assert_allclose(
        components.matvec(c, x), np.einsum("...ij,...j->...i", c, x), rtol=0, atol=1e-15
    )
    np.testing.assert_allclose(
        components.transpose_matvec(c, x),
        np.einsum("...ji,...j->...i", c, x),
        rtol=0,
        atol=1e-15,
    )


def test_the_smooth_band_edge_joins_damping_to_eq_23():
    deadband, width = 0.001, steering.BAND_EDGE
    gains = dict(inertia=0.3, k_p=25.0, k_v=10.0, deadband=deadband)
    theta, omega = 0.4, -0.7
    e_dot, e_ddot = (0.3, -0.2), (1.5, 2.0)
    damping = -0.3 * 10.0 * omega

    def torque(r, edge):
        e = (r * np.cos(1.0), r * np.sin(1.0))
        return steering.heading_terms(
            e, e_dot, e_ddot, theta, omega, band_edge=edge, **gains
        )

    # Inside the band and at its edge: damping only; beyond (1 + width) d:
    # eq. 23 exactly (the hard switch's value).
    for r in (0.5 * deadband, deadband):
        assert torque(r, width) == pytest.approx(damping, abs=1e-12)
    for r in ((1 + width) * deadband, 0.1):
        assert torque(r, width) == pytest.approx(torque(r, 0.0), rel=1e-12)
    # Between them, continuous with a continuous slope (finite differences
    # across the two ends of the edge agree from both sides).
    for r0 in (deadband, (1 + width) * deadband):
        h = 1e-9
        left = (torque(r0, width) - torque(r0 - h, width)) / h
        right = (torque(r0 + h, width) - torque(r0, width)) / h
        assert left == pytest.approx(right, rel=1e-3, abs=1e-3)
    weights = [
        steering.band_edge(r * r, deadband, width) for r in np.linspace(0, 0.006, 61)
    ]
    assert weights[0] == 0.0 and weights[-1] == 1.0
    assert np.all(np.diff(weights) >= 0.0)


@pytest.mark.parametrize("method", ["conditional", "back_calculation"])
def test_anti_windup_rates(method):
    rng = np.random.default_rng(7)
    n = 6
    c = components.split_matrix(rng.normal(size=(n, 2, 2)) + 3 * np.eye(2))
    s = components.split(rng.normal(size=(n, 2)))
    commanded = components.split(10 * rng.normal(size=(n, 2)))
    gains = dict(method=method, gain=10.0, K_r=120.0, beta=15.0, Lambda=35.0)
    zero = (np.zeros(n), np.zeros(n))

    # Nothing clipped, nothing held: the paper's w' = s, to the last bit.
    rate, held_rate = saturation.integral_rate_terms(
        s, commanded, commanded, c, zero, **gains
    )
    np.testing.assert_array_equal(components.join(rate), components.join(s))
    np.testing.assert_array_equal(components.join(held_rate), 0.0)

    # Clipped at 4 N; something held back already.
    applied = saturation.saturate_terms(commanded, 4.0)
    held = components.split(0.01 * rng.normal(size=(n, 2)))
    rate, held_rate = saturation.integral_rate_terms(
        s, commanded, applied, c, held, **gains
    )
    rate, held_rate = components.join(rate), components.join(held_rate)
    # w + H integrates s: the ring's sum of w + H is conserved.
    np.testing.assert_allclose(rate + held_rate, components.join(s), atol=1e-15)
    d = components.join(applied) - components.join(commanded)
    clipped = np.linalg.norm(d, axis=1) > 0
    assert clipped.any() and not clipped.all()
    # How w' moves the command: K_r Lambda beta c^-1 w'.
    c_inv = components.inverse(
        components.join([components.join(c[:2]), components.join(c[2:])]).swapaxes(
            -1, -2
        )
    )
    push = 120.0 * 35.0 * 15.0 * np.einsum("nij,nj->ni", c_inv, rate)
    release = components.join(s) + 10.0 * components.join(held)
    if method == "conditional":
        stopped = np.all(rate == 0.0, axis=1)
        outward = np.einsum("ni,nij,nj->n", d, c_inv, release) < 0
        np.testing.assert_array_equal(stopped, outward)
        np.testing.assert_array_equal(rate[~outward], release[~outward])
        assert np.all(np.einsum("ni,ni->n", d, push)[stopped] == 0.0)
    else:
        # While clipped the w term moves the command by gain d per second.
        s_push = (
            120.0 * 35.0 * 15.0 * np.einsum("nij,nj->ni", c_inv, components.join(s))
        )
        np.testing.assert_allclose((push - s_push)[clipped], 10.0 * d[clipped])
        np.testing.assert_array_equal(rate[~clipped], release[~clipped])
    # One robot on floats gets the fleet's numbers.
    k = int(np.flatnonzero(clipped)[0])
    one = saturation.integral_rate_terms(
        *[tuple(float(x[k]) for x in v) for v in (s, commanded, applied, c, held)],
        **gains,
    )
    np.testing.assert_array_equal(np.array(one[0]), rate[k])


def test_back_calculation_without_w_in_the_law_changes_nothing():
    s, commanded = (1.0, -2.0), (30.0, 40.0)
    applied = saturation.saturate_terms(commanded, 5.0)
    rate, held_rate = saturation.integral_rate_terms(
        s,
        commanded,
        applied,
        (1.0, 0.0, 0.0, 1.0),
        (0.0, 0.0),
        method="back_calculation",
        gain=10.0,
        K_r=120.0,
        beta=0.0,
        Lambda=35.0,
    )
    assert rate == s and held_rate == (0.0, 0.0)


def test_conditional_returns_nothing_held_while_the_limit_clips():
    # Returning H while the force limit clips moved the command by
    # h k_a K_r Lambda beta c^-1 H per sample, through zero and out at the
    # limit on the other side (crossing_safe with robots.max_force=20 ran
    # away): while the limit clips, w' is 0 or s, never s + k_a H.
    rng = np.random.default_rng(11)
    n = 8
    c = components.split_matrix(rng.normal(size=(n, 2, 2)) + 3 * np.eye(2))
    s = components.split(rng.normal(size=(n, 2)))
    commanded = components.split(10 * rng.normal(size=(n, 2)))
    held = components.split(rng.normal(size=(n, 2)))
    limited = saturation.saturate_terms(commanded, 8.0)
    # A filter's change on top: d is the clip and the filter's change.
    applied = tuple(limited[k] + 0.5 * rng.normal(size=n) for k in (0, 1))
    gains = dict(method="conditional", gain=10.0, K_r=120.0, beta=15.0, Lambda=35.0)
    rate, held_rate = saturation.integral_rate_terms(
        s, commanded, applied, c, held, limited=limited, **gains
    )
    rate, held_rate, s_ = (
        components.join(rate),
        components.join(held_rate),
        components.join(s),
    )
    np.testing.assert_allclose(rate + held_rate, s_, atol=1e-15)
    saturated = (
        np.linalg.norm(components.join(limited) - components.join(commanded), axis=1)
        > 0
    )
    assert saturated.any() and not saturated.all()
    stopped = np.all(rate == 0.0, axis=1)
    np.testing.assert_array_equal(rate[saturated & ~stopped], s_[saturated & ~stopped])
    # Where the limit does not clip, as without ``limited``.
    free = components.join(
        saturation.integral_rate_terms(s, commanded, applied, c, held, **gains)[0]
    )
    np.testing.assert_array_equal(rate[~saturated], free[~saturated])
