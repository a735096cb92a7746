"""Tests of drake_formation.model.safety: the pairwise barrier constraints
and the least-squares filter of the commanded forces."""

import numpy as np
import pytest

from drake_formation.model import safety

GAINS = dict(min_distance=0.5, gain=5.0)


def _head_on(speed=1.0, gap=1.0):
    """Two unit masses on the x axis closing at ``speed`` each (m/s)."""
    q = np.array([[-gap / 2, 0.0], [gap / 2, 0.0]])
    v = np.array([[speed, 0.0], [-speed, 0.0]])
    return q, v, np.ones(2), np.ones(2)


def test_constraint_is_the_second_order_barrier():
    q, v, mass, active = _head_on()
    i, j, a, b = safety.pair_constraints(q, v, mass, active, **GAINS)
    assert (i.tolist(), j.tolist()) == ([0], [1])
    h = 1.0 - 0.25
    h_dot = 2 * (-1.0) * 2.0  # p = -1, v_i - v_j = 2
    np.testing.assert_allclose(a, [[-2.0, 0.0]])
    np.testing.assert_allclose(b, [-2 * 4.0 - 2 * 5.0 * h_dot - 25.0 * h])


def test_safe_commands_pass_unchanged():
    q, v, mass, active = _head_on(speed=-1.0)  # moving apart
    forces = np.array([[0.3, -0.2], [0.1, 0.4]])
    out = safety.safe_forces(q, v, forces, mass, active, **GAINS)
    assert out.status == safety.UNCHANGED
    assert out.forces is forces or np.array_equal(out.forces, forces)


def test_closing_robots_are_braked_as_little_as_possible():
    q, v, mass, active = _head_on()
    forces = np.zeros((2, 2))
    out = safety.safe_forces(q, v, forces, mass, active, **GAINS)
    assert out.status == safety.ADJUSTED
    i, j, a, b = safety.pair_constraints(q, v, mass, active, **GAINS)
    # The constraint binds, and the braking is symmetric and along x only.
    assert safety.slack(out.forces, mass, i, j, a, b)[0] == pytest.approx(0, abs=1e-6)
    assert out.forces[0, 0] < 0 < out.forces[1, 0]
    assert out.forces[0, 0] == pytest.approx(-out.forces[1, 0], rel=1e-6)
    np.testing.assert_allclose(out.forces[:, 1], 0.0, atol=1e-8)


def test_robots_that_cannot_move_keep_their_force_and_are_obstacles():
    # Robot 1 is abandoned (or its actuator dead) but still there: robot 0
    # alone must stop short of it; nothing is asked of robot 1.
    q, v, mass, _ = _head_on()
    forces = np.array([[0.0, 0.0], [0.7, 0.0]])
    movable = np.array([1.0, 0.0])
    out = safety.safe_forces(q, v, forces, mass, movable, **GAINS)
    assert out.status == safety.ADJUSTED
    np.testing.assert_array_equal(out.forces[1], forces[1])
    i, j, a, b = safety.pair_constraints(q, v, mass, movable, **GAINS)
    assert safety.slack(out.forces, mass, i, j, a, b)[0] >= -1e-6
    assert out.forces[0, 0] < -1.0  # braking hard, alone
    # Two robots that cannot move: no pair, nothing to do.
    both = safety.safe_forces(q, v, forces, mass, np.zeros(2), **GAINS)
    assert both.status == safety.UNCHANGED


def test_force_limits_hold_where_they_can_and_are_dropped_where_not():
    q, v, mass, active = _head_on(speed=1.0)  # needs 3.3 N each
    forces = np.zeros((2, 2))
    loose = safety.safe_forces(
        q, v, forces, mass, active, max_force=np.full(2, 10.0), **GAINS
    )
    assert loose.status == safety.ADJUSTED
    assert np.all(np.linalg.norm(loose.forces, axis=1) <= 10.0 + 1e-6)
    # Closing fast from nearly the radius: no force within 0.01 N can stop them.
    q, v, mass, active = _head_on(speed=2.0, gap=0.55)
    tight = safety.safe_forces(
        q, v, forces, mass, active, max_force=np.full(2, 0.01), **GAINS
    )
    assert tight.status == safety.LIMITS_RELAXED
    i, j, a, b = safety.pair_constraints(q, v, mass, active, **GAINS)
    assert safety.slack(tight.forces, mass, i, j, a, b)[0] >= -1e-6


def test_many_robots_every_pair_holds():
    # Eight robots converging on the origin: every pair's constraint holds
    # after filtering, though only the violated pairs entered the QP first.
    angles = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    q = 0.6 * np.column_stack([np.cos(angles), np.sin(angles)])
    v = -q
    mass = np.linspace(0.5, 1.5, 8)
    active = np.ones(8)
    forces = -2.0 * q
    out = safety.safe_forces(q, v, forces, mass, active, **GAINS)
    assert out.status == safety.ADJUSTED
    i, j, a, b = safety.pair_constraints(q, v, mass, active, **GAINS)
    assert np.all(safety.slack(out.forces, mass, i, j, a, b) >= -1e-6 * (1 + abs(b)))
    assert np.all(safety.slack(forces, mass, i, j, a, b)[:1] < 0)


def _run(name, *overrides):
    from drake_formation.run import simulate
    from drake_formation.scenario import load_scenario

    return simulate(load_scenario(name=name, overrides=list(overrides)))


def test_the_crossing_without_and_with_the_filter():
    from drake_formation.analysis import metrics

    unsafe = _run("crossing")
    assert metrics.min_distance(unsafe.q) < 0.01  # m: they nearly touch
    assert metrics.time_below(unsafe.t, unsafe.q, 0.3) > 0.1
    assert not unsafe.safety_correction.any() and not unsafe.safety_status.any()
    safe = _run("crossing_safe")
    assert safe.complete
    # Never closer than the radius, sampled at 5 ms (within 1 mm).
    assert metrics.min_distance(safe.q) >= 0.3 - 1e-3
    assert metrics.time_below(safe.t, safe.q, 0.3 - 1e-3) == 0.0
    # ... and the formation converges after the crossing.
    assert np.linalg.norm(safe.position_error[-1], axis=-1).max() < 1e-6
    activity = metrics.safety_activity(safe)
    assert activity["safety_active_time"] > 0.5 and activity["safety_relaxed_time"] == 0
    # The applied force is the command plus the filter's change.
    np.testing.assert_allclose(safe.force, safe.force_command + safe.safety_correction)
    assert np.abs(safe.safety_correction).max() > 1.0


def test_the_filter_runs_the_same_in_both_builds():
    from drake_formation.result import RESULT_ARRAYS

    fleet = _run("crossing_safe", "duration=1.5", "build=fleet")
    per_robot = _run("crossing_safe", "duration=1.5", "build=per_robot")
    assert fleet.safety_status.any()
    for name in RESULT_ARRAYS:
        np.testing.assert_array_equal(
            getattr(fleet, name), getattr(per_robot, name), err_msg=name
        )


def test_without_a_radius_there_is_no_filter():
    from drake_formation.build import build_diagram
    from drake_formation.montecarlo import batch_problem
    from drake_formation.scenario import load_scenario

    for build in ("fleet", "per_robot"):
        scenario = load_scenario(name="crossing", overrides=[f"build={build}"])
        built = build_diagram(scenario)
        assert built.safety is None and built.safety_logger is None
        assert not built.diagram.HasSubsystemNamed("safety_filter")
        safe = build_diagram(
            load_scenario(name="crossing_safe", overrides=[f"build={build}"])
        )
        assert safe.diagram.HasSubsystemNamed("safety_filter")
    assert "safety.min_distance" in batch_problem(load_scenario(name="crossing_safe"))


def test_the_report_says_when_the_limits_were_dropped(capsys):
    from drake_formation.cli import commands

    class Run:
        t = np.arange(5) * 0.1
        q = np.array([[[0.0, 0.0], [1.0, 0.0]]] * 5)
        active = np.ones((5, 2))
        safety_correction = np.zeros((5, 2, 2))
        safety_status = np.array([0, 1, 2, 2, 0])

    commands.safety_report(Run(), 0.5)
    out, err = capsys.readouterr()
    assert "changed the commands for 0.3 s" in out
    assert "closer than safety.min_distance = 0.5 m for 0 s" in out
    assert "for 0.2 s (first at t = 0.2 s)" in err and "\n" == err[-1]


def test_results_written_before_the_filter_load_with_zeros(tmp_path):
    from drake_formation.result import RESULT_ARRAYS, Result

    result = _run("crossing", "duration=0.1")
    arrays = {k: getattr(result, k) for k in RESULT_ARRAYS}
    del arrays["safety_correction"], arrays["safety_status"]
    path = tmp_path / "old.npz"
    np.savez(path, **arrays, scenario=np.array(""), complete=True, stop_reason="")
    old = Result.load(path)
    assert old.safety_correction.shape == result.q.shape
    assert not old.safety_correction.any() and old.safety_status.shape == result.t.shape


def test_the_plant_gets_the_filtered_force_once_per_sample(monkeypatch):
    from drake_formation.systems import safety as filter_system

    calls = []
    solve = safety.safe_forces

    def counted(*args, **kwargs):
        calls.append(1)
        return solve(*args, **kwargs)

    monkeypatch.setattr(filter_system.safety, "safe_forces", counted)
    result = _run("crossing_safe", "duration=0.5")
    # One solution per control sample (101), not one per integrator stage.
    assert len(result.t) <= len(calls) <= len(result.t) + 3
    # The velocities change by F / m over each held sample: F is the
    # filtered force, not the command (which differs by up to kN here).
    h = result.t[1] - result.t[0]
    mass = np.array([1.0, 1.2, 1.4, 1.6])[:, None]
    rate = np.diff(result.v, axis=0) / h
    np.testing.assert_allclose(rate, result.force[:-1] / mass, rtol=1e-9, atol=1e-6)
    assert np.abs(result.force_command[:-1] / mass - rate).max() > 10.0


@pytest.mark.parametrize(
    ("name", "value", "built_with"),
    [
        ("min_distance", 0.25, "safety.min_distance=0.25"),
        ("safety_gain", 30.0, "safety.gain=30"),
        ("max_force", 400.0, "robots.max_force=400"),
    ],
)
@pytest.mark.parametrize("build", ["per_robot", "fleet"])
def test_the_filters_settings_set_in_the_context_run_as_built(
    build, name, value, built_with
):
    # The filter's radius, gain and force limits are Context parameters:
    # set in a Context, the run is that of the scenario built with them.
    from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

    from drake_formation.build import build_diagram
    from drake_formation.scenario import load_scenario

    def run(built, scenario, context=None):
        simulator = Simulator(built.diagram, context)
        ApplySimulatorConfig(scenario.simulator_config, simulator)
        simulator.AdvanceTo(scenario.duration)
        return np.array(built.logger.FindLog(simulator.get_context()).data())

    overrides = [f"build={build}", "duration=2.0"]
    scenario = load_scenario(name="crossing_safe", overrides=overrides)
    built = build_diagram(scenario)
    context = built.diagram.CreateDefaultContext()
    built.set_parameter(context, name, value)
    got = run(built, scenario, context)
    wanted = load_scenario(name="crossing_safe", overrides=[*overrides, built_with])
    np.testing.assert_array_equal(got, run(build_diagram(wanted), wanted))
    assert not np.array_equal(got, run(built, scenario))  # the setting matters


def test_the_crossing_with_a_force_limit_converges_with_conditional_anti_windup():
    # The filter and a 20-N limit together: conditional anti-windup returns
    # nothing held while the limit clips (docs/equations.md 11.11); it ran
    # away at 11.3 s when it did.
    from drake_formation.analysis import metrics
    from drake_formation.run import simulate
    from drake_formation.scenario import load_scenario

    result = simulate(
        load_scenario(name="crossing_safe", overrides=["robots.max_force=20"])
    )
    assert result.complete
    assert np.linalg.norm(result.position_error[-1], axis=-1).max() < 1e-6
    # The QP's cone constraints hold to Clarabel's tolerance.
    assert np.linalg.norm(result.force, axis=-1).max() <= 20.0 * (1 + 1e-6)
    assert metrics.min_distance(result.q, result.active) > 0.2999


@pytest.mark.parametrize("build", ["per_robot", "fleet"])
def test_a_diagram_with_the_filter_clones_and_runs_alike(build):
    """Clone() copies the filter with its Context (it failed, naming only
    ::formation); its AutoDiffXd copy exists and says, when evaluated, that
    the filter computes on floats only."""
    from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

    from drake_formation.build import build_diagram
    from drake_formation.scenario import load_scenario

    scenario = load_scenario(
        name="crossing_safe", overrides=[f"build={build}", "duration=0.5"]
    )
    built = build_diagram(scenario)
    clone = built.diagram.Clone()
    states = []
    for diagram in (built.diagram, clone):
        simulator = Simulator(diagram)
        ApplySimulatorConfig(scenario.simulator_config, simulator)
        simulator.AdvanceTo(scenario.duration)
        states.append(
            simulator.get_context().get_continuous_state_vector().CopyToVector()
        )
    np.testing.assert_array_equal(states[0], states[1])
    autodiff = built.diagram.ToAutoDiffXd()
    context = autodiff.CreateDefaultContext()
    safety = autodiff.GetSubsystemByName("safety_filter")
    port = safety.GetOutputPort("safety_telemetry")
    with pytest.raises(RuntimeError, match=r"safety filter .* computes on floats only"):
        port.Eval(safety.GetMyContextFromRoot(context))
