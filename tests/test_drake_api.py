"""The closed loop used as a Drake user uses a Diagram: its default Context,
a Simulator of one's own, the loop in one's own DiagramBuilder with forces
of one's own."""

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_formation import add_formation, build_diagram, simulate
from drake_formation.closed_loop import ClosedLoop, ClosedLoopDiagram
from drake_formation.numbers import initial_state, write_numbers
from drake_formation.result import RESULT_ARRAYS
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


def _with_external_force(scenario, force_of):
    """Simulates ``scenario`` in a user's DiagramBuilder, robot i pushed by
    the constant ``force_of(i)`` (N); returns the ClosedLoop and the root
    Context at the end."""
    builder = DiagramBuilder()
    formation = add_formation(builder, scenario)
    forces = np.array([force_of(i) for i in range(scenario.robots.count)], float)
    blocks = [forces] if formation.build == "fleet" else list(forces[:, None, :])
    for port, block in zip(formation.external_force_inputs, blocks, strict=True):
        source = builder.AddSystem(ConstantVectorSource(block.ravel()))
        builder.Connect(source.get_output_port(), port)
    simulator = Simulator(builder.Build())
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    simulator.AdvanceTo(scenario.duration)
    return formation, simulator.get_context()


@pytest.mark.parametrize("build", ["per_robot", "fleet"])
def test_add_formation_with_no_external_force_is_build_diagram(small_scenario, build):
    scenario = small_scenario(f"build={build}", "duration=0.2")
    formation, context = _with_external_force(scenario, lambda i: [0.0, 0.0])
    built = build_diagram(scenario)
    simulator = Simulator(built.diagram)
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    simulator.AdvanceTo(0.2)
    np.testing.assert_array_equal(
        formation.logger.FindLog(context).data(),
        built.logger.FindLog(simulator.get_context()).data(),
    )
    assert isinstance(formation, ClosedLoop)
    assert not isinstance(formation, ClosedLoopDiagram)


@pytest.mark.parametrize("build", ["per_robot", "fleet"])
@pytest.mark.parametrize("drive", ["point_mass", "differential_drive"])
def test_an_external_force_accelerates_its_robot_by_force_over_mass(
    small_scenario, build, drive
):
    """Over the first control period every command is the undisturbed one,
    so robot 1's velocity differs by F h / m (F its push) and no other
    robot's by anything."""
    h = 0.005
    push = np.array([0.8, -0.3])
    scenario = small_scenario(
        f"build={build}", f"robots.drive={drive}", f"duration={h}", "robots.mass=2.0"
    )
    pushed, context = _with_external_force(
        scenario, lambda i: push if i == 1 else [0.0, 0.0]
    )
    still, still_context = _with_external_force(scenario, lambda i: [0.0, 0.0])
    dv = _states(pushed, context) - _states(still, still_context)
    np.testing.assert_allclose(dv[1, layout.VELOCITY], push * h / 2.0, rtol=1e-9)
    np.testing.assert_allclose(dv[1, layout.POSITION], push * h**2 / 4.0, rtol=1e-6)
    np.testing.assert_array_equal(np.delete(dv, 1, axis=0), 0.0)


def test_both_builds_agree_under_an_external_force(small_scenario):
    results = []
    for build in ("per_robot", "fleet"):
        scenario = small_scenario(f"build={build}", "duration=0.3")
        formation, context = _with_external_force(
            scenario, lambda i: [0.5 * np.cos(i), 0.2 * i]
        )
        data = formation.logger.FindLog(context).data().T
        results.append(formation.telemetry(data))
    np.testing.assert_array_equal(results[0], results[1])


def test_the_built_diagram_exports_states_and_telemetry(small_scenario):
    for build, names in (
        (
            "per_robot",
            [*(f"state_{i}" for i in range(4)), *(f"telemetry_{i}" for i in range(4))],
        ),
        ("fleet", ["state", "telemetry"]),
    ):
        built = build_diagram(small_scenario(f"build={build}"))
        diagram = built.diagram
        assert diagram.num_input_ports() == 0
        outputs = [
            diagram.get_output_port(k).get_name()
            for k in range(diagram.num_output_ports())
        ]
        assert outputs == names
        context = diagram.CreateDefaultContext()
        states = np.concatenate(
            [
                diagram.GetOutputPort(name).Eval(context)
                for name in names
                if "state" in name
            ]
        )
        np.testing.assert_array_equal(states, _states(built, context).ravel())


def _run(built, scenario, context=None):
    simulator = Simulator(built.diagram, context)
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    simulator.AdvanceTo(scenario.duration)
    return np.array(built.logger.FindLog(simulator.get_context()).data())


DROP = "network.drops=[{robot: 1, neighbor: next, start: 0.05, end: 0.25}]"
DIFF = ["robots.drive=differential_drive", "robots.initial_heading_deg=30"]
# Four robots that cross in the middle, with the safety filter.
SAFE = [
    "robots.initial_position=[[-1.4, -0.7], [1.4, -0.7], [1.4, 0.7], [-1.4, 0.7]]",
    "safety.min_distance=0.5",
    "duration=1.0",
]
# Per Context parameter (PARAMETER_FIELDS): (a value, the overrides that make
# it matter). The scenario built with the value in the parameter's field is
# derived from PARAMETER_FIELDS.
KNOBS = {
    "beta": (5.0, []),
    "Lambda": (20.0, []),
    "K_eps": (30.0, []),
    "K_r": ([100.0, 110.0, 120.0, 130.0], []),
    "adaptation_gain": (
        0.5,
        ["controller.adaptation_gain=0.2", "controller.initial_mass_estimate=0.8"],
    ),
    "anti_windup_gain": (
        2.0,
        ["robots.max_force=2", "controller.anti_windup=back_calculation"],
    ),
    "k_p": (4.0, DIFF),
    "k_v": (3.0, DIFF),
    "deadband": (0.1, DIFF),
    "velocity_deadband": (0.5, [*DIFF, "controller.heading_target=velocity"]),
    "rotational_inertia_estimate": (0.3, DIFF),
    # The true ones: the estimates, which default to them, pinned.
    "mass": ([0.7, 0.9, 1.1, 1.3], ["controller.initial_mass_estimate=1.0"]),
    "rotational_inertia": (
        0.25,
        [*DIFF, "controller.rotational_inertia_estimate=0.2"],
    ),
    "max_force": (5.0, []),
    "max_torque": (0.02, DIFF),
    "link_timeout": (0.02, [DROP]),
    "wheel_radius": (0.12, DIFF),
    "half_wheel_base": (0.2, DIFF),
    "min_distance": (0.55, SAFE),
    "safety_gain": (5.0, SAFE),
}
# Parameters whose field also sets a state: the safety filter's masses are
# the controllers' initial mass estimates, whose own are their state
# (numbers.write_numbers writes both).
NOT_FIELD_ALONE = {"mass_estimate"}


def test_every_knob_has_a_case():
    from drake_formation.closed_loop import PARAMETER_FIELDS

    assert set(KNOBS) == set(PARAMETER_FIELDS) - NOT_FIELD_ALONE


def _built_with(name, value) -> str:
    from drake_formation.closed_loop import PARAMETER_FIELDS

    return f"{PARAMETER_FIELDS[name][0]}={value}"


@pytest.mark.parametrize("name", sorted(KNOBS))
@pytest.mark.parametrize("build", ["per_robot", "fleet"])
def test_a_knob_set_in_the_context_runs_as_a_scenario_built_with_it(
    small_scenario, build, name
):
    value, base = KNOBS[name]
    overrides = [f"build={build}", "duration=0.3", "robots.mass=[0.5, 1, 1.5, 2]"]
    scenario = small_scenario(*overrides, *base)
    built = build_diagram(scenario)
    context = built.diagram.CreateDefaultContext()
    built.set_parameter(context, name, value)
    np.testing.assert_array_equal(
        built.parameter_values(context, name), np.broadcast_to(value, (4,))
    )
    got = simulate(scenario, built=built, context=context)
    # The Result (V, sync errors, margin) is computed with the knob's value.
    wanted = simulate(small_scenario(*overrides, *base, _built_with(name, value)))
    assert _differing(got, wanted) == []
    assert _differing(got, simulate(scenario, built=built))  # the knob matters


def _differing(a, b) -> list:
    """The RESULT_ARRAYS in which Results a and b differ."""
    return [
        name
        for name in RESULT_ARRAYS
        if not np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True)
    ]


def test_simulate_refuses_a_context_it_cannot_run(small_scenario):
    scenario = small_scenario("duration=0.05")
    built = build_diagram(scenario)
    context = built.diagram.CreateDefaultContext()
    with pytest.raises(ValueError, match=r"a context needs its diagram \(built=\)"):
        simulate(scenario, context=context)
    with pytest.raises(ValueError, match="structure differs"):
        simulate(small_scenario("robots.drive=differential_drive"), built=built)
    context.SetTime(0.1)
    with pytest.raises(ValueError, match=r"context: its time is 0.1 s"):
        simulate(scenario, built=built, context=context)


BAD_KNOBS = [
    ("K_r", -5, r"^K_r \(controller.K_r\) must be > 0, got -5$"),
    ("K_r", [100, 110, -1, 130], r"^K_r\[2\] \(controller.K_r\) must be > 0"),
    ("max_force", float("nan"), r"max_force \(robots.max_force\) must be > 0 or inf"),
    ("Lambda", float("inf"), r"Lambda \(controller.Lambda\) must be > 0, got inf"),
    ("beta", [1, 2, 3], r"beta \(controller.beta\) takes a number or 4 \(one per"),
    ("k_p", "fast", r"k_p \(controller.k_p\) must be a number, got 'fast'"),
    ("deadband", [0.1, 0.2, 0.1, 0.1], r"deadband .* is one number for all robots"),
]


@pytest.mark.parametrize("name, value, message", BAD_KNOBS)
def test_a_bad_knob_is_refused_naming_its_field(small_scenario, name, value, message):
    built = build_diagram(small_scenario("robots.drive=differential_drive"))
    context = built.diagram.CreateDefaultContext()
    before = built.parameter_values(context, name)
    with pytest.raises(ValueError, match=message):
        built.set_parameter(context, name, value)
    np.testing.assert_array_equal(built.parameter_values(context, name), before)


def test_every_knob_has_its_field_and_check(small_scenario):
    from drake_formation.closed_loop import PARAMETER_FIELDS

    names = set()
    for overrides in (
        ["robots.drive=differential_drive", "network.link_timeout=0.1"],
        [
            "robots.initial_position="
            "[[-1.4, -0.7], [1.4, -0.7], [1.4, 0.7], [-1.4, 0.7]]",
            "safety.min_distance=0.5",
            "controller.anti_windup=back_calculation",
        ],
    ):
        built = build_diagram(small_scenario(*overrides))
        names |= {n for s, _ in built.parameterized for n in s.parameter_slices()}
    assert names == set(PARAMETER_FIELDS)


@pytest.mark.parametrize(
    "positions, headings, message",
    [
        (np.zeros((3, 2)), np.zeros(4), r"positions must have shape \(4, 2\)"),
        (np.zeros((4, 2)), np.zeros(2), r"headings must have shape \(4,\)"),
        (np.full((4, 2), np.nan), np.zeros(4), "positions must be finite"),
    ],
)
def test_a_bad_initial_state_is_refused(small_scenario, positions, headings, message):
    built = build_diagram(small_scenario())
    with pytest.raises(ValueError, match=message):
        built.set_initial_state(
            built.diagram.CreateDefaultContext(), positions, headings
        )


@pytest.mark.parametrize("build", ["per_robot", "fleet"])
def test_two_named_formations_share_one_diagram(small_scenario, build):
    scenarios = {
        "a": small_scenario(f"build={build}", "duration=0.2"),
        "b": small_scenario(f"build={build}", "duration=0.2", "controller.K_r=60"),
    }
    builder = DiagramBuilder()
    formations = {
        name: add_formation(builder, scenario, name=name)
        for name, scenario in scenarios.items()
    }
    for formation in formations.values():
        for port in formation.external_force_inputs:
            zero = builder.AddSystem(ConstantVectorSource(np.zeros(port.size())))
            builder.Connect(zero.get_output_port(), port)
    diagram = builder.Build()
    assert {"a/planner", "b/planner"} <= {s.get_name() for s in diagram.GetSystems()}
    context = diagram.CreateDefaultContext()
    for name, formation in formations.items():  # the numbers find their systems
        write_numbers(formation, context, scenarios[name])
    simulator = Simulator(diagram, context)
    ApplySimulatorConfig(scenarios["a"].simulator_config, simulator)
    simulator.AdvanceTo(0.2)
    for name, formation in formations.items():
        log = formation.logger.FindLog(simulator.get_context()).data().T
        alone = build_diagram(scenarios[name])
        np.testing.assert_array_equal(
            formation.telemetry(log), _run(alone, scenarios[name])
        )


def test_two_formations_without_names_are_refused(small_scenario):
    builder = DiagramBuilder()
    add_formation(builder, small_scenario())
    with pytest.raises(ValueError, match=r"already holds systems named .*name="):
        add_formation(builder, small_scenario())


def test_an_unknown_parameter_is_refused(small_scenario):
    built = build_diagram(small_scenario())
    with pytest.raises(ValueError, match=r"unknown parameter 'beta_'; known: .*K_r"):
        built.set_parameter(built.diagram.CreateDefaultContext(), "beta_", 1.0)


# A study scenario: what a random Context draws (the noise stream too).
UNCERTAIN = """
uncertain:
  duration: 0.3
  robots: {count: 4, mass: [1.0, 1.2, 1.4, 1.6]}
  random_seed: 7
  measurement: {position_noise: 0.001}
  planner:
    faults: [{robot: 1, time: 0.1, actuator_gain: 0.5}]
  uncertainty:
    mass_scale: !Uniform {min: 0.8, max: 1.2}
    rotational_inertia_scale: !Uniform {min: 0.8, max: 1.2}
    initial_position_offset: !Gaussian {mean: 0.0, stddev: 0.01}
    initial_heading_offset_deg: !Uniform {min: -5, max: 5}
    actuator_gain: !Uniform {min: 0.9, max: 1.0}
    controller:
      beta: !Uniform {min: 10, max: 20}
      K_r: !Uniform {min: 100, max: 140}
      k_p: !Uniform {min: 300, max: 500}
"""


def _run(built, scenario, context=None):
    """Simulates ``built`` from ``context`` (default: its default Context)
    over the scenario; returns its telemetry (T, n, TELEMETRY_SIZE)."""
    simulator = Simulator(built.diagram, context)
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    simulator.AdvanceTo(scenario.duration)
    return built.telemetry(built.logger.FindLog(simulator.get_context()).data().T)


RANDOM_CASES = [
    pytest.param(build, drive, [], id=f"{build}-{drive}")
    for build in ("per_robot", "fleet")
    for drive in ("point_mass", "differential_drive")
] + [
    pytest.param(build, "point_mass", extra, id=f"{build}-{tag}")
    for build in ("per_robot", "fleet")
    for tag, extra in (
        ("delay", ["network.delay_steps=2"]),
        ("continuous", ["controller.mode=continuous", "measurement.position_noise=0"]),
        (
            "fault-at-0",
            ["planner.faults=[{robot: 2, time: 0.0, actuator_gain: 0.7}]"],
        ),
    )
]


@pytest.mark.parametrize("build, drive, extra", RANDOM_CASES)
def test_a_random_context_runs_the_monte_carlo_sample_of_its_seed(build, drive, extra):
    """SetRandomContext draws masses, inertias, initial offsets, actuator
    gains and the noise stream: the run equals the study's scenario of the
    same seed, and differs from the nominal run."""
    from pydrake.common import RandomGenerator

    from drake_formation.montecarlo import scenario_of_seed
    from drake_formation.scenario import load_scenario

    base = load_scenario(
        data=UNCERTAIN,
        overrides=[
            f"build={build}",
            f"robots.drive={drive}",
            "robots.initial_heading_deg=[30, 17.3, -45, 100]",
            *extra,
        ],
    )
    built = build_diagram(base)
    context = built.diagram.CreateDefaultContext()
    built.diagram.SetRandomContext(context, RandomGenerator(5))
    seed, draws, gains = built.sample(context)
    assert seed is not None
    sampled, drawn = scenario_of_seed(base, seed)
    np.testing.assert_array_equal(draws[:, layout.MASS_SCALE], drawn["mass_scale"])
    np.testing.assert_array_equal(draws[:, layout.DRAWN_GAIN], drawn["actuator_gain"])
    assert gains == {name: drawn[name] for name in ("beta", "K_r", "k_p")}
    random = simulate(base, built=built, context=context)
    expected = simulate(sampled)
    # Its Result too: the drawn masses, gains and actuator gains in V, the
    # sync errors and the margin.
    assert _differing(random, expected) == []
    nominal = simulate(base, built=built)
    assert np.max(np.abs(random.q - nominal.q)) > 1e-3


def test_set_random_context_gives_different_reproducible_samples():
    from pydrake.common import RandomGenerator

    from drake_formation.scenario import load_scenario

    base = load_scenario(data=UNCERTAIN)
    built = build_diagram(base)
    default = built.diagram.CreateDefaultContext()
    seed, draws, gains = built.sample(default)
    assert seed is None and gains == {}
    np.testing.assert_array_equal(draws, np.tile(layout.NOMINAL_DRAWS[:6], (4, 1)))
    samples = []
    for generator_seed in (1, 2, 1):
        context = built.diagram.CreateDefaultContext()
        built.diagram.SetRandomContext(context, RandomGenerator(generator_seed))
        samples.append(built.sample(context))
    assert samples[0][0] == samples[2][0] != samples[1][0]
    np.testing.assert_array_equal(samples[0][1], samples[2][1])
    assert np.all(samples[0][1][:, layout.MASS_SCALE] != samples[1][1][:, 0])
    # The default Context is still the plain simulation.
    result = simulate(base)
    telemetry = _run(built, base, default)
    np.testing.assert_array_equal(telemetry[-1, :, layout.POSITION], result.q[-1])


def test_monte_carlo_simulation_takes_the_diagram_as_it_is():
    from pydrake.common import RandomGenerator
    from pydrake.systems.analysis import MonteCarloSimulation

    from drake_formation.scenario import load_scenario

    base = load_scenario(data=UNCERTAIN)
    built = build_diagram(base)

    def make_simulator(generator):
        simulator = Simulator(built.diagram)
        ApplySimulatorConfig(base.simulator_config, simulator)
        return simulator

    def output(system, context):
        return float(_states(built, context)[0, 0])

    runs = [
        [
            r.output
            for r in MonteCarloSimulation(
                make_simulator=make_simulator,
                output=output,
                final_time=0.05,
                num_samples=3,
                generator=RandomGenerator(4),
            )
        ]
        for _ in range(2)
    ]
    assert runs[0] == runs[1]
    assert len(set(runs[0])) == 3


def test_without_an_uncertainty_section_nothing_is_drawn(small_scenario):
    from pydrake.common import RandomGenerator

    built = build_diagram(small_scenario("duration=0.1"))
    assert built.uncertainty is None
    context = built.diagram.CreateDefaultContext()
    built.diagram.SetRandomContext(context, RandomGenerator(3))
    np.testing.assert_array_equal(
        _states(built, context), _states(built, built.diagram.CreateDefaultContext())
    )
    with pytest.raises(ValueError, match="no uncertainty section"):
        built.sample(context)


def test_an_uncertain_diagram_converts_and_clones():
    from pydrake.common import RandomGenerator

    from drake_formation.scenario import load_scenario

    built = build_diagram(load_scenario(data=UNCERTAIN, overrides=["build=fleet"]))
    built.diagram.ToAutoDiffXd().CreateDefaultContext()
    clone = built.diagram.Clone()
    seeds = []
    for diagram in (built.diagram, clone):
        context = diagram.CreateDefaultContext()
        diagram.SetRandomContext(context, RandomGenerator(9))
        draws = diagram.GetSubsystemByName("uncertainty").GetSubsystemByName("draws")
        seeds.append(draws.sample(draws.GetMyContextFromRoot(context))[0])
    assert seeds[0] == seeds[1] is not None
