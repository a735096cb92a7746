import os

import numpy as np
import pytest

from drake_formation.analysis import metrics
from drake_formation.model import graphs, law, saturation
from drake_formation.model.formation import FormationError, make_formation
from drake_formation.result import RESULT_ARRAYS, Result
from drake_formation.run import simulate
from drake_formation.scenario import load_scenario
from drake_formation.scenario.schema import BUILDS
from drake_formation.systems import layout


def test_result_arrays_shapes_and_round_trip(small_scenario, tmp_path):
    result = simulate(small_scenario())
    T, n = len(result.t), 4
    assert T == 101 and result.t[-1] == pytest.approx(0.5)
    for name in (
        "q",
        "v",
        "q_desired",
        "position_error",
        "sync_error",
        "force",
        "mass_estimate",
        "integral",
    ):
        assert getattr(result, name).shape == (T, n, 2), name
    for name in ("theta", "omega", "heading_torque", "active", "actuator_gain"):
        assert getattr(result, name).shape == (T, n), name
    assert result.lyapunov.shape == (T,)
    np.testing.assert_allclose(result.position_error, result.q_desired - result.q)
    path = tmp_path / "run.npz"
    result.save(path)
    assert os.listdir(tmp_path) == ["run.npz"]  # no temporary file left behind
    with np.load(path) as data:
        assert set(RESULT_ARRAYS) | {"scenario"} <= set(data.files)
    back = Result.load(path)
    np.testing.assert_array_equal(back.sync_error, result.sync_error)
    assert load_scenario(data=back.scenario) == small_scenario()


def test_sampled_command_is_computed_from_the_state_at_each_sample(small_scenario):
    # The force logged at t_k is the law at the logged state of t_k, times the
    # actuator gain; at t = 0 the robots are at rest while the formation moves,
    # so the very first command is already non-zero.
    scenario = small_scenario()
    result = simulate(scenario)
    mass = np.ones((len(result.t), 4, 2))
    from drake_formation.model.formation import make_formation

    formation = make_formation(scenario.formation, scenario.robots.count)
    refs = [formation.reference(t) for t in result.t]
    c = np.stack([r.c for r in refs])
    terms = law.fleet_synchronous_control(
        e=result.position_error,
        e_dot=result.v_desired - result.v,
        v_desired=result.v_desired,
        a_desired=np.stack([r.a_desired for r in refs]),
        v=result.v,
        c=c,
        c_dot=np.stack([r.c_dot for r in refs]),
        c_ddot=np.stack([r.c_ddot for r in refs]),
        w=result.integral,
        mass_estimate=mass,
        active=result.active,
        graph=graphs.neighbor_graph(4, "ring"),
        beta=15.0,
        Lambda=35.0,
        K_eps=10.0,
        K_r=120.0,
        adaptation_gain=0.0,
    )
    np.testing.assert_allclose(result.force, terms.force, rtol=1e-9, atol=1e-9)
    assert np.linalg.norm(result.force[0]) > 1.0
    # w_{k+1} = w_k + h s_k.
    np.testing.assert_allclose(
        np.diff(result.integral, axis=0), 0.005 * terms.integral_rate[:-1], atol=1e-12
    )


def _true_reference_velocity(result):
    """c^-1 u of eq. 10 from a Result's true states (the paper's gains)."""
    scenario = load_scenario(data=result.scenario)
    ref = make_formation(scenario.formation, 4).reference(result.t)
    _, velocity, _ = law.fleet_velocity_terms(
        e=result.position_error,
        e_dot=result.v_desired - result.v,
        v_desired=result.v_desired,
        v=result.v,
        c=ref.c,
        c_dot=ref.c_dot,
        w=result.integral,
        active=result.active,
        graph=graphs.neighbor_graph(4, "ring"),
        beta=scenario.controller.beta,
        Lambda=scenario.controller.Lambda,
    )
    return velocity


@pytest.mark.parametrize("mode", ["sampled", "continuous"])
def test_what_the_controllers_computed_is_the_truth_when_they_read_it(
    small_scenario, mode
):
    """Without noise, delays or dropped links the controllers read the true
    states: their logged sync errors and reference velocities are the ones
    computed from the true states."""
    # Unequal masses, so that the robots fall out of step.
    masses = "robots.mass=[0.5, 1.0, 1.5, 2.0]"
    result = simulate(small_scenario(f"controller.mode={mode}", masses))
    np.testing.assert_allclose(
        result.measured_sync_error, result.sync_error, rtol=0, atol=1e-12
    )
    assert np.abs(result.sync_error).max() > 1e-4
    np.testing.assert_allclose(
        result.reference_velocity, _true_reference_velocity(result), rtol=0, atol=1e-10
    )


def test_with_noise_the_result_holds_what_the_controllers_computed(small_scenario):
    """The controllers read noisy states: their sync errors differ from the
    true ones by about the noise, and the reference velocity logged is theirs
    (the heading controller's target), not one from the true states."""
    masses = "robots.mass=[0.5, 1.0, 1.5, 2.0]"
    quiet = simulate(small_scenario(masses))
    noisy = simulate(
        small_scenario(
            masses,
            "measurement.position_noise=0.002",
            "measurement.velocity_noise=0.01",
        )
    )
    gap = np.abs(noisy.measured_sync_error - noisy.sync_error)
    assert 1e-4 < gap.max() < 0.05
    np.testing.assert_allclose(
        quiet.measured_sync_error, quiet.sync_error, rtol=0, atol=1e-12
    )
    # What the controllers steered to is not what the true states give.
    off = np.abs(noisy.reference_velocity - _true_reference_velocity(noisy))
    assert off.max() > 0.05


def test_rk2_at_the_period_integrates_the_held_command_exactly(small_scenario):
    result = simulate(small_scenario())
    h = 0.005
    v_next = result.v[:-1] + h * result.force[:-1] / 1.0
    q_next = result.q[:-1] + h * result.v[:-1] + 0.5 * h**2 * result.force[:-1]
    np.testing.assert_allclose(result.v[1:], v_next, atol=1e-12)
    np.testing.assert_allclose(result.q[1:], q_next, atol=1e-12)


def test_fault_and_abandonment(small_scenario):
    result = simulate(
        small_scenario(
            "planner.faults=[{robot: 2, time: 0.05, actuator_gain: 0.1}]",
            "planner.abandon=[{robot: 2, time: 0.25}]",
        )
    )
    k_fault, k_abandon = 10, 50
    assert result.actuator_gain[k_fault - 1, 2] == 1.0
    assert result.actuator_gain[k_fault, 2] == pytest.approx(0.1)
    np.testing.assert_array_equal(result.active[k_abandon - 1], [1, 1, 1, 1])
    np.testing.assert_array_equal(result.active[k_abandon:, 2], 0.0)
    np.testing.assert_array_equal(result.force[k_abandon:, 2], 0.0)
    np.testing.assert_array_equal(result.heading_torque[k_abandon:, 2], 0.0)
    assert np.all(result.force[k_abandon:, [0, 1, 3]] != 0.0)
    # Robot 2 is virtual from 0.25 s: its neighbours see c_2 e_2 = 0, so the
    # sync error eps_1 = c_1 e_1 - 0 and eps_2 = 0 - c_3 e_3.
    from drake_formation.model.formation import make_formation

    formation = make_formation(
        small_scenario().formation, small_scenario().robots.count
    )
    k = 80
    r = formation.reference(result.t[k])
    z = np.einsum("nij,nj->ni", r.c, result.position_error[k])
    np.testing.assert_allclose(result.sync_error[k, 1], z[1], atol=1e-12)
    np.testing.assert_allclose(result.sync_error[k, 2], -z[3], atol=1e-12)


def test_singular_inverse_coupling_is_refused_before_simulating(small_scenario):
    scenario = small_scenario("formation.phase_deg=[0, 100, 200, 300]")
    with pytest.raises(FormationError, match=r"robot 0 is at 0 deg.*curve_frame"):
        simulate(scenario)


def test_curve_frame_runs_robots_on_the_axes(small_scenario):
    result = simulate(
        small_scenario(
            "formation.phase_deg=[0, 90, 180, 270]", "formation.coupling=curve_frame"
        )
    )
    assert np.all(np.isfinite(result.force))
    assert metrics.peak(result.position_error) < 0.05


def test_chain_topology_holds_the_last_link_at_zero(small_scenario):
    result = simulate(small_scenario("controller.topology=chain"))
    np.testing.assert_array_equal(result.sync_error[:, -1], 0.0)
    assert np.any(result.sync_error[:, 0] != 0.0)


def test_adaptive_law_moves_the_mass_estimate(small_scenario):
    result = simulate(
        small_scenario(
            "controller.adaptation_gain=0.5", "controller.initial_mass_estimate=0.0"
        )
    )
    np.testing.assert_array_equal(result.mass_estimate[0], 0.0)
    assert np.all(np.abs(result.mass_estimate[-1]) > 1e-4)
    fixed = simulate(small_scenario())
    np.testing.assert_array_equal(fixed.mass_estimate, 1.0)


def test_differential_drive_tracks_a_growing_rotating_triangle():
    # Like the paper's first experiment (Section V-A): three wheeled robots on
    # a circle growing from 2.4 m to 4.8 m while it turns by 120 degrees,
    # with the no-slip wheels, force-facing heading and 50-ms loop of
    # scenarios/experiments.yaml.
    rational = "profile: rational"
    phases = ", ".join(
        f"{{initial: {d}, final: {d + 120}, {rational}}}" for d in (30, 150, 270)
    )
    scenario = load_scenario(
        name="paper_sync",
        overrides=[
            "robots.count=3",
            "robots.mass=1.8",
            "robots.rotational_inertia=0.5",
            "robots.drive=differential_drive",
            "duration=20",
            f"formation.a={{initial: 2.4, final: 4.8, {rational}}}",
            f"formation.b={{initial: 2.4, final: 4.8, {rational}}}",
            "formation.m=1.0",
            f"formation.phase_deg=[{phases}]",
            "formation.coupling=curve_frame",
            "robots.initial_heading_deg=[120, 240, 0]",
            "controller.period=0.05",
            "log_period=0.05",
            "controller.heading_target=velocity",
            "robots.no_slip=true",
            "controller.beta=1",
            "controller.Lambda=2",
            "controller.K_eps=5",
            "controller.K_r=5",
        ],
    )
    result = simulate(scenario)
    errors = metrics.error_norms(result.position_error)
    assert np.all(np.isfinite(result.force))
    # Only the force along the heading reaches a differential-drive robot.
    cross = (
        np.cos(result.theta) * result.force[..., 1]
        - np.sin(result.theta) * result.force[..., 0]
    )
    np.testing.assert_allclose(cross, 0.0, atol=1e-9)
    assert errors.max() > 0.5  # the robots start at rest and fall behind ...
    assert errors[-10:].max() < 0.1  # ... and catch up.


@pytest.mark.slow
def test_lyapunov_function_is_non_increasing_in_continuous_mode():
    # Theorem 1 (V as corrected in docs/equations.md section 4): with the law
    # evaluated continuously, known inertia and a tight integrator, V(t) of
    # the paper scenario must not increase. The heading dead band is widened
    # so that the (decoupled, irrelevant) heading loop of these point masses
    # does not force tiny steps.
    scenario = load_scenario(
        name="paper_sync",
        overrides=[
            "duration=0.5",
            "controller.mode=continuous",
            "controller.heading_deadband=1",
            "simulator_config.accuracy=1e-7",
            "log_period=0.01",
        ],
    )
    result = simulate(scenario)
    V = result.lyapunov
    assert V[0] > 1.0
    assert np.max(np.diff(V)) <= 1e-9 * V[0]
    assert V[-1] < 0.5 * V[0]


@pytest.mark.slow
def test_continuous_paper_run_at_rk5_keeps_v_within_the_accuracy():
    # The check as a user runs it: the bundled paper scenario, its
    # own heading dead band, RK5 at accuracy 1e-8, 1 s. V may rise only by
    # what the integrator's error control allows.
    accuracy = 1e-8
    scenario = load_scenario(
        name="paper_sync",
        overrides=[
            "duration=1",
            "controller.mode=continuous",
            "simulator_config.integration_scheme=runge_kutta5",
            f"simulator_config.accuracy={accuracy}",
        ],
    )
    result = simulate(scenario)
    assert result.complete, result.stop_reason
    V = result.lyapunov
    assert np.max(np.diff(V)) <= accuracy * V[0]
    assert V[-1] < 0.1 * V[0]


@pytest.mark.slow
def test_paper_sync_beats_nonsync_and_both_converge():
    figures = {}
    for name in ("paper_sync", "paper_nonsync"):
        figures[name] = metrics.summary(simulate(load_scenario(name=name)))
    sync, nonsync = figures["paper_sync"], figures["paper_nonsync"]
    # Measured: max |eps| 8.25e-3 (sync) against 1.09e-2 (non-sync).
    assert sync["max_sync_error"] == pytest.approx(8.25e-3, rel=0.02)
    assert nonsync["max_sync_error"] == pytest.approx(1.09e-2, rel=0.02)
    assert sync["max_sync_error"] < 0.8 * nonsync["max_sync_error"]
    for figure in (sync, nonsync):
        assert figure["final_position_error"] < 1e-6
        assert figure["final_sync_error"] < 1e-6


def test_a_runaway_stops_the_run_and_keeps_what_was_logged(small_scenario, tmp_path):
    # K_r h / m = 5000: the sampled loop is unstable and diverges at once.
    result = simulate(small_scenario("controller.K_r=1e6"))
    assert not result.complete
    assert "position error" in result.stop_reason
    assert "beyond runaway_position_error = 100 m" in result.stop_reason
    assert 0 < len(result.t) < 101
    assert np.all(np.isfinite(result.q))
    path = tmp_path / "stopped.npz"
    result.save(path)
    back = Result.load(path)
    assert not back.complete and back.stop_reason == result.stop_reason
    assert simulate(small_scenario()).complete


@pytest.mark.parametrize(
    "overrides",
    [
        [],
        ["controller.mode=continuous", "duration=0.1"],
        [
            "robots.drive=differential_drive",
            "formation.coupling=curve_frame",
            "planner.abandon=[{robot: 2, time: 0.2}]",
        ],
        [  # stopped early by the runaway check
            "controller.K_r=1",
            "controller.beta=1000",
            "controller.K_eps=500",
            "runaway_position_error=0.3",
        ],
    ],
)
def test_results_do_not_depend_on_the_block_size(
    small_scenario, monkeypatch, overrides
):
    # simulate copies the log and analyze computes a block of log times at a
    # time; small blocks split every run into many, unevenly.
    import drake_formation.run

    whole = simulate(small_scenario(*overrides))
    monkeypatch.setattr(drake_formation.run, "BLOCK", 24)
    blocks = simulate(small_scenario(*overrides))
    assert len(whole.t) > 10
    assert whole.complete == blocks.complete
    for name in RESULT_ARRAYS:
        np.testing.assert_array_equal(getattr(blocks, name), getattr(whole, name), name)


@pytest.mark.parametrize("build", BUILDS)
def test_a_non_finite_state_stops_the_run(small_scenario, build):
    # Valid scenarios bound every number, so a runaway is caught first; the
    # monitor's non-finite branch is checked on a state set by hand.
    from drake_formation.build import build_diagram
    from drake_formation.run import _Watch

    built = build_diagram(small_scenario(f"build={build}"))
    context = built.diagram.CreateDefaultContext()
    watch = _Watch(built, context, 100.0)
    assert watch(context).severity() == watch(context).Severity.kSucceeded
    # Robot 2's x' (the plants hold the robots' states one after another).
    plant = built.plants[2 if build == "per_robot" else 0]
    state = plant.GetMyMutableContextFromRoot(context).get_mutable_continuous_state()
    vector = state.CopyToVector()
    vector[(2 * layout.STATE_SIZE if build == "fleet" else 0) + 3] = np.nan
    state.SetFromVector(vector)
    status = watch(context)
    assert status.severity() == status.Severity.kReachedTermination
    assert "robot 2's x' is nan" in watch.stop_reasons[0]


def test_actuator_saturation_limits_force_and_torque(small_scenario):
    free = simulate(
        small_scenario(
            "robots.drive=differential_drive", "formation.coupling=curve_frame"
        )
    )
    limited = simulate(
        small_scenario(
            "robots.drive=differential_drive",
            "formation.coupling=curve_frame",
            "robots.max_force=[2.0, 2.0, 1.0, 2.0]",
            "robots.max_heading_torque=0.05",
        )
    )
    peak_free = np.linalg.norm(free.force, axis=-1).max(axis=0)
    assert np.all(peak_free > 2.5)  # the limits bind
    peaks = np.linalg.norm(limited.force, axis=-1).max(axis=0)
    assert np.all(peaks <= np.array([2.0, 2.0, 1.0, 2.0]) + 1e-12)
    assert np.abs(limited.heading_torque).max() <= 0.05 + 1e-12
    assert limited.complete
    assert metrics.peak(limited.position_error) > metrics.peak(free.position_error)


def test_saturation_keeps_the_direction():
    force = np.array([[3.0, 4.0], [0.3, 0.4], [0.0, 0.0]])
    out = saturation.saturate(force, np.array([1.0, 1.0, 1.0]))
    np.testing.assert_allclose(out, [[0.6, 0.8], [0.3, 0.4], [0.0, 0.0]])
    np.testing.assert_array_equal(saturation.saturate(force, np.inf), force)


def test_results_do_not_depend_on_the_duration():
    # The simulation advances in chunks for its progress reports; they end on
    # sample times, so a longer run repeats a shorter one exactly.
    base = [
        "robots.count=3",
        "robots.mass=1.8",
        "robots.drive=differential_drive",
        "formation.a=1.0",
        "formation.b=1.0",
        "formation.m=1.0",
        "formation.phase_deg=[10, 130, 250]",
        "formation.coupling=curve_frame",
        "controller.period=0.2",
        "log_period=0.2",
        "simulator_config.max_step_size=0.002",
    ]
    short = simulate(load_scenario(name="paper_sync", overrides=[*base, "duration=3"]))
    long = simulate(load_scenario(name="paper_sync", overrides=[*base, "duration=7"]))
    k = len(short.t)
    np.testing.assert_array_equal(long.q[:k], short.q)
    np.testing.assert_array_equal(long.force[:k], short.force)


def test_anti_windup_converges_where_the_paper_law_winds_up():
    # paper_sync under a 5 N limit (docs/equations.md, section 11.11).
    def run(*overrides):
        return metrics.summary(
            simulate(
                load_scenario(
                    name="paper_sync",
                    overrides=["duration=4", "robots.max_force=5", *overrides],
                )
            )
        )

    wound_up = run()
    assert wound_up["final_position_error"] > 1.0  # m
    for method in ("conditional", "back_calculation"):
        cured = run(f"controller.anti_windup={method}")
        assert cured["max_position_error"] < 0.1
        assert cured["final_position_error"] < 1e-3
        assert cured["final_sync_error"] < 1e-3
    # Nothing clipped: every method runs the paper's law to the last bit.
    free = load_scenario(name="paper_sync", overrides=["duration=0.5"])
    plain = simulate(free)
    for method in ("conditional", "back_calculation"):
        same = simulate(
            load_scenario(
                name="paper_sync",
                overrides=[
                    "duration=0.5",
                    "robots.max_force=1000",
                    f"controller.anti_windup={method}",
                ],
            )
        )
        np.testing.assert_array_equal(same.q, plain.q)
        np.testing.assert_array_equal(same.integral, plain.integral)
