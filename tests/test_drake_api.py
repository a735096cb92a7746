"""The closed loop used as a Drake user uses a Diagram: its default Context,
a Simulator of one's own."""

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

from drake_formation import build_diagram, simulate
from drake_formation.build import initial_state
from drake_formation.run import _log_times
from drake_formation.systems import layout
from drake_formation.systems.network import NetworkDelay

CASES = [
    pytest.param("per_robot", [], id="per_robot"),
    pytest.param("fleet", [], id="fleet"),
    pytest.param("per_robot", ["network.delay_steps=2"], id="per_robot-delay"),
    pytest.param("fleet", ["network.delay_steps=2"], id="fleet-delay"),
    pytest.param(
        "fleet",
        ["controller.mode=continuous", "robots.initial_heading_deg=30"],
        id="fleet-continuous",
    ),
    pytest.param(
        "per_robot",
        [
            "robots.drive=differential_drive",
            "robots.initial_heading_deg=[0, 90, 45, 10]",
        ],
        id="per_robot-differential",
    ),
]


def _states(built, context) -> np.ndarray:
    """(n, 6): every plant's state in a root ``context``."""
    return np.concatenate(
        [
            plant.GetMyContextFromRoot(context)
            .get_continuous_state_vector()
            .CopyToVector()
            for plant in built.plants
        ]
    ).reshape(built.count, layout.STATE_SIZE)


@pytest.mark.parametrize("build, overrides", CASES)
def test_the_default_context_is_the_scenarios_start(small_scenario, build, overrides):
    scenario = small_scenario(f"build={build}", *overrides)
    built = build_diagram(scenario)
    context = built.diagram.CreateDefaultContext()
    references = built.planner.fleet_reference(0.0)
    expected = initial_state(scenario, references)
    np.testing.assert_array_equal(_states(built, context), expected)
    np.testing.assert_array_equal(
        expected[:, layout.POSITION], references[:, layout.Q_DESIRED]
    )
    np.testing.assert_array_equal(
        expected[:, layout.HEADING], scenario.initial_headings_rad()
    )
    delays = [s for s in built.diagram.GetSystems() if isinstance(s, NetworkDelay)]
    per_signal = 1 if build == "fleet" else scenario.robots.count
    delayed = scenario.network.delay_steps > 0
    assert len(delays) == (2 * per_signal if delayed else 0)
    for delay in delays:
        buffer = delay.GetMyContextFromRoot(context).get_discrete_state()
        held = buffer.value(0)
        name = delay.get_name()
        signal = references if name.startswith("reference") else expected
        rows = signal.ravel() if build == "fleet" else signal[int(name.split("_")[-1])]
        for k in range(delay.steps):
            np.testing.assert_array_equal(buffer.value(k), held)
        np.testing.assert_array_equal(held, rows)


def test_initial_positions_of_the_scenario_are_the_default(small_scenario):
    positions = [[1.0, 2.0], [-1.0, 0.5], [0.0, -3.0], [2.5, 2.5]]
    scenario = small_scenario(f"robots.initial_position={positions}")
    built = build_diagram(scenario)
    x = _states(built, built.diagram.CreateDefaultContext())
    np.testing.assert_array_equal(x[:, layout.POSITION], positions)
    np.testing.assert_array_equal(x[:, 3:], 0.0)


@pytest.mark.parametrize("build, overrides", CASES)
def test_a_users_simulator_runs_what_simulate_runs(small_scenario, build, overrides):
    scenario = small_scenario(f"build={build}", "duration=0.3", *overrides)
    result = simulate(scenario)
    built = build_diagram(scenario)
    simulator = Simulator(built.diagram)
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    simulator.AdvanceTo(scenario.duration)
    log = built.logger.FindLog(simulator.get_context())
    times = log.sample_times()
    # The logger's samples at the Result's log times.
    rows = [
        int(np.argmin(np.abs(times - t))) for t in _log_times(0.3, scenario.log_period)
    ]
    np.testing.assert_allclose(times[rows], result.t, rtol=0, atol=1e-12)
    state = built.telemetry_field(log.data().T, "state", rows)
    np.testing.assert_array_equal(state[:, :, layout.POSITION], result.q)
    np.testing.assert_array_equal(state[:, :, layout.VELOCITY], result.v)
    np.testing.assert_array_equal(state[:, :, layout.HEADING], result.theta)
    np.testing.assert_array_equal(state[:, :, layout.HEADING_RATE], result.omega)
    assert np.ptp(result.q[:, 0, 0]) > 1e-3  # the robots moved


def test_set_initial_state_moves_the_robots_as_the_scenario_would(small_scenario):
    positions = np.array([[1.0, 2.0], [-1.0, 0.5], [0.0, -3.0], [2.5, 2.5]])
    headings = np.radians([10.0, 20.0, 30.0, 40.0])
    overrides = ["build=per_robot", "network.delay_steps=1", "duration=0.2"]
    moved = small_scenario(
        *overrides,
        f"robots.initial_position={positions.tolist()}",
        "robots.initial_heading_deg=[10, 20, 30, 40]",
    )
    expected = build_diagram(moved)
    built = build_diagram(small_scenario(*overrides))
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context, positions, headings)
    reference = expected.diagram.CreateDefaultContext()
    np.testing.assert_array_equal(_states(built, context), _states(expected, reference))
    for a, b in ((built, context), (expected, reference)):
        simulator = Simulator(a.diagram, b)
        ApplySimulatorConfig(moved.simulator_config, simulator)
        simulator.AdvanceTo(0.2)
    np.testing.assert_array_equal(_states(built, context), _states(expected, reference))
