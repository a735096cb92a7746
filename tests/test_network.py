"""Dropped links (hold, then virtual after a timeout) and delayed neighbour
measurements."""

import numpy as np
import pytest

from drake_formation.analysis import metrics
from drake_formation.model import law
from drake_formation.model.formation import make_formation
from drake_formation.run import simulate
from drake_formation.scenario import ScenarioError
from drake_formation.systems import layout
from drake_formation.systems.controllers import SyncController
from tests.test_systems import (
    FORCE0,
    MASS0,
    MASS_RATE0,
    PERIOD,
    S0,
    SYNC_GAINS,
    VELOCITY0,
    W0,
    _expected_terms,
    _fix_sync_inputs,
    _references,
    _states,
    sample_of,
    set_sample,
)

T = 0.7  # s, inside the drop below


def _controller(timeout):
    # Robot 1 hears nothing from robot 2 (its next) over [0.5, 1.0).
    return SyncController(
        mode="sampled",
        period=PERIOD,
        adaptation_gain=0.4,
        initial_mass_estimate=1.3,
        links_down=[(0, 1, 0.5, 1.0)],
        link_timeout=timeout,
        **SYNC_GAINS,
    )


def _update(system, x, refs, t, held_next, age_next):
    context = system.CreateDefaultContext()
    context.SetTime(t)
    _fix_sync_inputs(system, context, x, refs)
    hold = np.concatenate([x[0], held_next, [0.0, age_next]])
    set_sample(
        context, np.concatenate([FORCE0, W0, S0, MASS0, MASS_RATE0, hold, VELOCITY0])
    )
    return sample_of(system.EvalUniquePeriodicDiscreteUpdate(context))


def test_a_dropped_link_holds_the_last_reading():
    refs = _references(T)
    x = _states(refs)
    held = x[2] + np.array([0.05, -0.02, 0.0, 0.1, 0.0, 0.0])
    state = _update(_controller(timeout=None), x, refs, T, held, age_next=0.1)
    w1, mass1 = W0 + PERIOD * S0, MASS0 + PERIOD * MASS_RATE0
    x_seen = x.copy()
    x_seen[2] = held
    expected = _expected_terms(x_seen, refs, w=w1, mass=mass1)
    np.testing.assert_allclose(state[0:2], expected.force, rtol=1e-9)
    np.testing.assert_array_equal(state[16:22], held)  # still the old reading
    assert state[23] == pytest.approx(0.1 + PERIOD)  # its age grows
    np.testing.assert_array_equal(state[10:16], x[0])  # robot 0's link is up


def test_after_the_timeout_the_neighbour_is_virtual():
    refs = _references(T)
    x = _states(refs)
    state = _update(_controller(timeout=0.1), x, refs, T, x[2], age_next=0.1)
    w1, mass1 = W0 + PERIOD * S0, MASS0 + PERIOD * MASS_RATE0
    virtual = refs.copy()
    virtual[2, layout.ACTIVE] = 0.0
    expected = _expected_terms(x, virtual, w=w1, mass=mass1)
    np.testing.assert_allclose(state[0:2], expected.force, rtol=1e-9)


def test_outside_the_drop_the_link_is_used_and_refreshed():
    refs = _references(0.2)
    x = _states(refs)
    stale = x[2] + 1.0
    state = _update(_controller(timeout=0.1), x, refs, 0.2, stale, age_next=np.inf)
    w1, mass1 = W0 + PERIOD * S0, MASS0 + PERIOD * MASS_RATE0
    expected = _expected_terms(x, refs, w=w1, mass=mass1)
    np.testing.assert_allclose(state[0:2], expected.force, rtol=1e-9)
    np.testing.assert_array_equal(state[16:22], x[2])
    assert state[23] == 0.0


def test_a_dropped_link_leaves_the_formation_synchronized_but_offset(small_scenario):
    # While robot 1 hears nothing from robot 2, the two ends of that link use
    # different eps_1, so the ring's sum of integrals (conserved otherwise,
    # since sum_i s_i = 0) drifts. After the link returns the errors stay
    # bounded and synchronize: every c_i e_i converges to the same
    # -beta * mean(w), a displaced but intact formation. Measured: 0.065 m
    # with the hold, 0.001 m when the neighbour turns virtual after 0.05 s.
    drop = "network.drops=[{robot: 1, neighbor: next, start: 0.1, end: 0.4}]"
    clean = simulate(small_scenario("duration=1.5"))
    offsets = {}
    for timeout in ("null", "0.05"):
        scenario = small_scenario(
            "duration=1.5", drop, f"network.link_timeout={timeout}"
        )
        result = simulate(scenario)
        assert result.complete
        k0, k1 = 20, 80  # 0.1 s and 0.4 s
        np.testing.assert_array_equal(result.force[:k0, 1], clean.force[:k0, 1])
        assert not np.allclose(
            result.force[k0 + 2 : k1, 1], clean.force[k0 + 2 : k1, 1]
        )
        assert metrics.peak(result.position_error) < 0.2  # bounded
        assert metrics.peak(result.sync_error[-20:]) < 1e-8  # synchronized
        ref = make_formation(scenario.formation, scenario.robots.count).reference(
            result.t[-1]
        )
        z = np.einsum("nij,nj->ni", ref.c, result.position_error[-1])
        offset = -15.0 * result.integral[-1].mean(axis=0)
        np.testing.assert_allclose(z, np.tile(offset, (4, 1)), atol=1e-6)
        offsets[timeout] = np.linalg.norm(offset)
    assert offsets["null"] > 10 * offsets["0.05"] > 1e-4
    assert metrics.peak(clean.position_error[-20:]) < 1e-6


def test_the_non_synchronous_baseline_ignores_dropped_links(small_scenario):
    nonsync = ("controller.beta=0", "controller.K_eps=0")
    drop = "network.drops=[{robot: 1, neighbor: next, start: 0.1, end: 0.4}]"
    a = simulate(small_scenario(*nonsync))
    b = simulate(small_scenario(*nonsync, drop))
    np.testing.assert_array_equal(a.q, b.q)


def test_delayed_neighbours_are_read_delay_steps_late(small_scenario):
    steps = 3
    scenario = small_scenario(f"network.delay_steps={steps}")
    result = simulate(scenario)
    ref = make_formation(scenario.formation, scenario.robots.count).reference(result.t)
    k, i = 40, 2
    x = np.concatenate(
        [result.q, result.theta[..., None], result.v, result.omega[..., None]], axis=-1
    )

    def z(j, kk):
        # The neighbour as it was at t_kk: its state and its reference then.
        e = ref.q_desired[kk, j] - x[kk, j, layout.POSITION]
        e_dot = ref.v_desired[kk, j] - x[kk, j, layout.VELOCITY]
        return law.coupled_error(ref.c[kk, j], ref.c_dot[kk, j], e, e_dot)

    (zn, zn_dot), (zp, zp_dot) = z(3, k - steps), z(1, k - steps)
    terms = law.synchronous_control(
        e=result.position_error[k, i],
        e_dot=result.v_desired[k, i] - result.v[k, i],
        v_desired=ref.v_desired[k, i],
        a_desired=ref.a_desired[k, i],
        v=result.v[k, i],
        c=ref.c[k, i],
        c_dot=ref.c_dot[k, i],
        c_ddot=ref.c_ddot[k, i],
        w=result.integral[k, i],
        mass_estimate=result.mass_estimate[k, i],
        neighbors=[(zp, zp_dot, 1.0), (zn, zn_dot, 1.0)],
        owned=(False, True),
        beta=15.0,
        Lambda=35.0,
        K_eps=10.0,
        K_r=120.0,
        adaptation_gain=0.0,
    )
    np.testing.assert_allclose(result.force[k, i], terms.force, rtol=1e-9, atol=1e-9)
    # Measured on this run: a peak of 1.8 mm as without delay, and no offset
    # left (the delayed reading is paired with the neighbour's reference of
    # the same time, so nothing looks like an error).
    assert result.complete
    clean = simulate(small_scenario())
    assert metrics.peak(result.position_error) < 1.5 * metrics.peak(
        clean.position_error
    )


@pytest.mark.parametrize(
    "override",
    [
        "network.delay_steps=2",
        "network.drops=[{robot: 0, neighbor: prev, start: 0.0, end: 0.1}]",
    ],
)
def test_the_network_needs_sampled_mode(small_scenario, override):
    with pytest.raises(ScenarioError, match="network delays and drops need"):
        small_scenario(override, "controller.mode=continuous")


def test_the_planner_detects_and_abandons_failed_robots(small_scenario):
    # Robots 1 and 2 (neighbours) lose their actuators; the planner abandons
    # each once its position error has stayed above 2 cm for 0.05 s.
    scenario = small_scenario(
        "duration=1.0",
        "planner.faults=[{robot: 1, time: 0.05, actuator_gain: 0.0},"
        " {robot: 2, time: 0.2, actuator_gain: 0.0}]",
        "planner.detect_position_error=0.02",
        "planner.detect_dwell=0.05",
    )
    result = simulate(scenario)
    errors = metrics.error_norms(result.position_error)
    assert np.isinf(result.abandon_time[[0, 3]]).all()
    for robot in (1, 2):
        when = float(result.abandon_time[robot])
        assert np.isfinite(when)
        k = round(when / 0.005)
        assert result.active[k, robot] == 0.0
        assert result.active[k - 1, robot] == 1.0
        # Above the threshold at the 10 samples (0.05 s) before it, not at
        # the one before those.
        assert np.all(errors[k - 10 : k, robot] > 0.02)
        assert errors[k - 11, robot] <= 0.02
    assert result.abandon_time[1] < result.abandon_time[2]
    healthy = metrics.peak(result.position_error[-1:, [0, 3]])
    assert healthy < 0.01


def test_no_detection_without_a_threshold(small_scenario):
    scenario = small_scenario(
        "planner.faults=[{robot: 1, time: 0.05, actuator_gain: 0.0}]"
    )
    result = simulate(scenario)
    assert np.isinf(result.abandon_time).all()
    assert result.active[-1].all()
