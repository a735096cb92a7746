"""Tests of drake_formation.scenario: loading, overrides, defaults, errors."""

import math
import re

import numpy as np
import pytest

from drake_formation.model.formation import make_formation
from drake_formation.model.schedules import Schedule
from drake_formation.scenario import (
    Scenario,
    ScenarioError,
    list_bundled_scenarios,
    list_scenarios,
    load_scenario,
    load_scenarios,
    scenario_to_yaml,
    validate,
)

PAPER_MASSES = 0.5 + 0.075 * (np.arange(20) + 1)

TWO_SCENARIOS = """
_shared: &shared
  duration: 2.0
fast:
  <<: *shared
  controller: {beta: 1.0}
slow:
  <<: *shared
  controller: {beta: 2.0}
"""


def test_bundled_names():
    names = list_bundled_scenarios()
    assert {"paper_sync", "paper_nonsync"} <= set(names)
    assert names == sorted(names)
    assert not any(name.startswith("_") for name in names)


def test_paper_sync_values():
    scenario = load_scenario(name="paper_sync")
    assert scenario.duration == 10.0
    assert scenario.robots.count == 20
    assert scenario.robots.drive == "point_mass"
    np.testing.assert_allclose(scenario.masses(), PAPER_MASSES, atol=1e-12)
    np.testing.assert_allclose(scenario.masses()[[0, -1]], [0.575, 2.0], atol=1e-12)
    controller = scenario.controller
    assert (controller.beta, controller.Lambda, controller.K_eps) == (15, 35, 10)
    np.testing.assert_allclose(scenario.K_r_values(), np.full(20, 120.0), atol=0)
    assert (controller.k_p, controller.k_v) == (10.0, 10.0)
    assert controller.mode == "sampled" and controller.period == 0.005
    assert controller.topology == "ring"
    assert scenario.formation.coupling == "inverse_shape"
    assert scenario.formation.a == Schedule(initial=2.0)
    assert scenario.formation.b == Schedule(initial=1.0)
    assert scenario.formation.m == Schedule(
        initial=1.0, final=0.125, profile="exponential", rate=1.0
    )
    config = scenario.simulator_config
    assert config.integration_scheme == "runge_kutta2"
    assert config.max_step_size == 0.005
    assert config.use_error_control is False
    assert scenario.log_period == 0.005
    # Default angles 360 (i + 0.5) / 20 deg: 9, 27, ..., 351.
    phases = make_formation(scenario.formation, scenario.robots.count).phases
    assert len(phases) == 20
    np.testing.assert_allclose(
        [phase.initial for phase in phases],
        np.radians(9.0 + 18.0 * np.arange(20)),
        atol=1e-12,
    )
    assert all(phase.is_constant() for phase in phases)
    assert scenario.initial_positions() is None
    np.testing.assert_allclose(scenario.initial_mass_estimates(), PAPER_MASSES)


def test_paper_nonsync_differs_only_in_sync_gains():
    sync = load_scenario(name="paper_sync")
    nonsync = load_scenario(name="paper_nonsync")
    assert (nonsync.controller.beta, nonsync.controller.K_eps) == (0.0, 0.0)
    assert nonsync == load_scenario(
        name="paper_sync",
        overrides=[
            "controller.beta=0",
            "controller.K_eps=0",
            f"description={nonsync.description!r}",
        ],
    )
    assert nonsync != sync


def test_empty_scenario_equals_dataclass_defaults():
    assert load_scenario(data="duration: 10.0") == Scenario()


def test_continuous_mode_simulator_defaults():
    scenario = load_scenario(data="controller: {mode: continuous}")
    config = scenario.simulator_config
    assert config.integration_scheme == "runge_kutta3"
    assert config.use_error_control is True
    assert config.accuracy == 1e-6
    assert config.max_step_size == 0.01


def test_user_simulator_config_field_keeps_other_defaults():
    scenario = load_scenario(
        data="controller: {period: 0.01}\n"
        "simulator_config: {max_step_size: 0.001}\n"
        "log_period: 0.01"
    )
    config = scenario.simulator_config
    assert config.max_step_size == 0.001
    assert config.integration_scheme == "runge_kutta2"
    assert config.use_error_control is False


def test_bare_numbers_become_schedules_and_floats():
    scenario = load_scenario(
        data="robots: {count: 3, mass: [1, 2, 3], initial_heading_deg: 90}\n"
        "formation: {a: 3, m: 0.5, phase_deg: [10, {initial: 100}, 200]}\n"
        "controller: {K_r: 5, period: 5e-3}"
    )
    formation = scenario.formation
    assert formation.a == Schedule(initial=3.0)
    assert isinstance(formation.a.initial, float)
    assert formation.m == Schedule(initial=0.5)
    assert formation.phase_deg == [Schedule(10.0), Schedule(100.0), Schedule(200.0)]
    assert scenario.robots.mass == [1.0, 2.0, 3.0]
    assert scenario.controller.K_r == 5.0
    assert scenario.controller.period == 0.005  # YAML 1.1 reads 5e-3 as a string
    np.testing.assert_allclose(scenario.initial_headings_rad(), np.full(3, math.pi / 2))
    np.testing.assert_allclose(
        [
            phase.initial
            for phase in make_formation(
                scenario.formation, scenario.robots.count
            ).phases
        ],
        np.radians([10.0, 100.0, 200.0]),
    )


def test_schedule_mapping_is_complete():
    # Unwritten keys take the Schedule defaults, not the default m's.
    scenario = load_scenario(data="formation: {m: {initial: 0.5}}")
    assert scenario.formation.m == Schedule(initial=0.5)
    # An override edits the default schedule.
    scenario = load_scenario(data="duration: 5", overrides=["formation.m.final=0.5"])
    assert scenario.formation.m == Schedule(
        initial=1.0, final=0.5, profile="exponential", rate=1.0
    )


def test_per_robot_accessors():
    scenario = load_scenario(
        data="robots:\n"
        "  count: 3\n"
        "  rotational_inertia: [0.1, 0.2, 0.3]\n"
        "  initial_position: [[0, 1], [2, 3], [4, 5]]\n"
        "controller: {K_r: [1, 2, 3], initial_mass_estimate: 0}"
    )
    np.testing.assert_allclose(scenario.rotational_inertias(), [0.1, 0.2, 0.3])
    np.testing.assert_allclose(scenario.K_r_values(), [1.0, 2.0, 3.0])
    np.testing.assert_allclose(scenario.initial_mass_estimates(), np.zeros(3))
    positions = scenario.initial_positions()
    assert positions.shape == (3, 2)
    np.testing.assert_allclose(positions, [[0, 1], [2, 3], [4, 5]])


def test_overrides():
    scenario = load_scenario(
        name="paper_sync",
        overrides=[
            "controller.beta=0",
            "robots.count=3",
            "robots.mass=[1,2,3]",
            "formation.a=3",
            "formation.a.final=4",
            "formation.a.profile=rational",
            "formation.m.final=0.5",
            "simulator_config.max_step_size=0.001",
        ],
    )
    assert scenario.controller.beta == 0.0
    np.testing.assert_allclose(scenario.masses(), [1.0, 2.0, 3.0])
    assert scenario.formation.a == Schedule(initial=3.0, final=4.0, profile="rational")
    assert scenario.formation.m.final == 0.5
    assert scenario.formation.m.initial == 1.0
    assert scenario.simulator_config.max_step_size == 0.001
    assert scenario.simulator_config.integration_scheme == "runge_kutta2"


def test_period_override_moves_the_sampled_step():
    scenario = load_scenario(
        name="paper_sync", overrides=["controller.period=0.01", "log_period=0.01"]
    )
    assert scenario.simulator_config.max_step_size == 0.01


@pytest.mark.parametrize(
    "override, expected",
    [
        ("controller.beta", ["controller.beta", "KEY=VALUE"]),
        ("controller.betta=3", ["controller.betta", "did you mean 'controller.beta'"]),
        ("controller.beta.x=3", ["controller.beta", "no sub-keys"]),
        ("controller.beta=fast", ["controller.beta", "'fast'"]),
        ("robots.mass=[1, 2]", ["robots.mass", "2 entries", "20"]),
    ],
)
def test_bad_overrides(override, expected):
    with pytest.raises(ScenarioError) as info:
        load_scenario(name="paper_sync", overrides=[override])
    for text in expected:
        assert text in str(info.value)


def test_round_trip():
    paper = load_scenario(name="paper_sync")
    assert load_scenario(data=scenario_to_yaml(paper)) == paper
    scenario = load_scenario(
        name="paper_nonsync",
        overrides=[
            "robots.count=3",
            "robots.mass=2",
            "robots.initial_position=[[0, 0], [1, 1], [2, 2]]",
            "formation.phase_deg=[10, {initial: 100, final: 120, "
            "profile: rational}, 200]",
            "planner.faults=[{robot: 2, time: 0.05, actuator_gain: 0.1}]",
            "planner.abandon=[{robot: 2, time: 0.75}]",
            "controller.mode=continuous",
        ],
    )
    text = scenario_to_yaml(scenario)
    assert load_scenario(data=text) == scenario
    named = scenario_to_yaml(scenario, name="copy")
    assert load_scenario(data=named, name="copy") == scenario


def test_file_with_two_scenarios_needs_a_name(tmp_path):
    path = tmp_path / "two.yaml"
    path.write_text(TWO_SCENARIOS)
    assert list_scenarios(path) == ["fast", "slow"]
    with pytest.raises(ScenarioError, match=r"several scenarios.*fast, slow"):
        load_scenario(path)
    assert load_scenario(path, name="slow").controller.beta == 2.0
    scenarios = load_scenarios(str(path), overrides=["duration=3"])
    assert sorted(scenarios) == ["fast", "slow"]
    assert scenarios["fast"].duration == 3.0


def test_file_with_one_scenario_needs_no_name(tmp_path):
    path = tmp_path / "one.yaml"
    path.write_text("only:\n  duration: 4.0\n")
    assert load_scenario(path).duration == 4.0
    flat = tmp_path / "flat.yaml"
    flat.write_text("duration: 5.0\n")
    assert list_scenarios(flat) == ["flat"]
    assert load_scenario(flat).duration == 5.0


def test_unknown_bundled_name():
    with pytest.raises(ScenarioError) as info:
        load_scenario(name="paper_snyc")
    message = str(info.value)
    assert "unknown scenario 'paper_snyc'" in message
    assert "paper_sync" in message and "paper_nonsync" in message
    with pytest.raises(ScenarioError, match="several scenarios"):
        load_scenario()


def test_load_scenarios_names_the_failing_scenario():
    with pytest.raises(ScenarioError, match=r"scenario 'slow': controller.beta"):
        load_scenarios(data=TWO_SCENARIOS.replace("beta: 2.0", "beta: -2.0"))


def test_missing_file():
    with pytest.raises(ScenarioError, match="cannot read scenario file"):
        load_scenario("/nonexistent/scenario.yaml")


def test_validate_checks_code_built_scenarios():
    scenario = Scenario()
    validate(scenario)
    scenario.controller.K_r = [1.0] * 19
    with pytest.raises(ScenarioError, match=r"controller\.K_r has 19 entries"):
        validate(scenario)


BAD_INPUTS = [
    # (YAML text, substrings of the message: dotted path and bad value)
    ("controller: {betta: 1}", ["'controller.betta'", "controller.beta"]),
    ("duration: 1\nrobots: {colour: red}", ["'robots.colour'"]),
    ("formation: {m: {initial: 1, finale: 2}}", ["'formation.m.finale'"]),
    ("controller: {beta: fast}", ["controller.beta", "'fast'"]),
    ("robots: {drive: 3}", ["robots.drive", "3"]),
    ("robots: {no_slip: sometimes}", ["robots.no_slip", "'sometimes'"]),
    ("controller: {heading_target: north}", ["controller.heading_target", "north"]),
    (
        "controller: {heading_velocity_deadband: 0}",
        ["heading_velocity_deadband", "0.0"],
    ),
    ("robots: {count: 2.5}", ["robots.count", "2.5"]),
    ("robots: {mass: true}", ["robots.mass", "true"]),
    ("controller: {k_p: false}", ["controller.k_p", "false"]),
    ("robots: {mass: [1, 2, 3]}", ["robots.mass", "3 entries", "20"]),
    ("formation: {phase_deg: [10, 20]}", ["formation.phase_deg", "2 entries"]),
    (
        "robots: {count: 3, initial_position: [[0, 0], [1], [2, 2]]}",
        ["robots.initial_position[1]", "[1.0]"],
    ),
    ("robots: {mass: -1}", ["robots.mass", "-1.0"]),
    ("robots: {count: 3, mass: [1, -2, 3]}", ["robots.mass[1]", "-2.0"]),
    ("controller: {period: 0}", ["controller.period", "0.0"]),
    ("controller: {period: -0.01}", ["controller.period", "-0.01"]),
    ("formation: {a: {initial: .nan}}", ["formation.a.initial", "nan"]),
    ("robots: {count: 3, mass: [1, .inf, 2]}", ["robots.mass[1]", "inf"]),
    ("duration: null", ["duration", "null"]),
    (
        "planner: {faults: [{robot: 20, time: 0.1, actuator_gain: 0.1}]}",
        ["planner.faults[0].robot", "20"],
    ),
    (
        "planner: {faults: [{robot: 1, time: 0.1}]}",
        ["planner.faults[0].actuator_gain", "required"],
    ),
    (
        "planner: {abandon: [{robot: 1, time: 11.0}]}",
        ["planner.abandon[0].time", "11.0"],
    ),
    (
        "planner: {abandon: [{robot: 1, time: 1}, {robot: 1, time: 2}]}",
        ["planner.abandon[1].robot", "1"],
    ),
    (
        "robots: {count: 1}\ncontroller: {topology: chain}",
        ["robots.count", ">= 2", "1"],
    ),
    ("robots: {count: 2}", ["robots.count", ">= 3", "ring", "2"]),
    (
        "formation: {m: {initial: 1, final: 0.5, profile: cubic}}",
        ["formation.m.profile", "'cubic'"],
    ),
    ("formation: {m: {initial: 1, final: 0.5}}", ["formation.m.profile", "'constant'"]),
    ("formation: {b: 0}", ["formation.b.initial", "0.0"]),
    ("formation: {coupling: inverse}", ["formation.coupling", "'inverse'"]),
    ("formation: {axis_tolerance_deg: 45}", ["formation.axis_tolerance_deg", "45.0"]),
    ("controller: {mode: sampeld}", ["controller.mode", "'sampeld'"]),
    ("controller: {Lambda: 0}", ["controller.Lambda", "0.0"]),
    (
        "controller: {initial_mass_estimate: -1}",
        ["controller.initial_mass_estimate", "-1.0"],
    ),
    ("log_period: 0.007", ["log_period", "multiple", "0.007"]),
    (
        "simulator_config: {integration_scheme: rk9}",
        ["simulator_config.integration_scheme", "'rk9'"],
    ),
    ("simulator_config: {max_step_size: 0}", ["simulator_config.max_step_size", "0.0"]),
    ("random_seed: -1", ["random_seed", "-1"]),
    (
        "robots: {max_force: 5}\ncontroller: {anti_windup: clamp}",
        ["controller.anti_windup", "'clamp'", "conditional"],
    ),
    (
        "robots: {max_force: 5}\ncontroller: {anti_windup_gain: -1}",
        ["controller.anti_windup_gain", "-1.0"],
    ),
    ("safety: {min_distance: -0.1}", ["safety.min_distance", "-0.1"]),
    ("safety: {min_distance: 0.1, gain: 0}", ["safety.gain", "0.0"]),
    (
        "safety: {min_distance: 0.5}",
        ["safety.min_distance must be <= 0.3128", "robots 9 and 10", "got 0.5"],
    ),
    (
        "robots: {drive: differential_drive}\nsafety: {min_distance: 0.1}",
        ["safety.min_distance > 0 needs robots.drive: point_mass"],
    ),
    (
        "controller: {mode: continuous}\nsafety: {min_distance: 0.1}",
        ["safety.min_distance > 0 needs controller.mode: sampled"],
    ),
    (
        "robots: {count: 3, initial_position: [[0, 0], [0.05, 0], [1, 1]]}\n"
        "safety: {min_distance: 0.1}",
        ["robots 0 and 1 in robots.initial_position", "0.1"],
    ),
    (
        "controller: {anti_windup: conditional}",
        ["controller.anti_windup = conditional", "robots.max_force or safety", "[]"],
    ),
]


@pytest.mark.parametrize("text, expected", BAD_INPUTS)
def test_bad_input(text, expected):
    with pytest.raises(ScenarioError) as info:
        load_scenario(data=text)
    message = str(info.value)
    assert "\n" not in message
    for part in expected:
        assert part in message, message


def test_invalid_yaml():
    with pytest.raises(ScenarioError, match="invalid YAML"):
        load_scenario(data="duration: [1, 2")


def test_uncertainty_distributions_load_round_trip_and_compare():
    from pydrake.common.schema import Gaussian, Uniform

    scenario = load_scenario(
        name="paper_sync",
        overrides=[
            "uncertainty.mass_scale=!Uniform {min: 0.8, max: 1.2}",
            "uncertainty.controller.beta=!Gaussian {mean: 15, stddev: 1}",
            "uncertainty.initial_position_offset=0.01",
        ],
    )
    u = scenario.uncertainty
    assert isinstance(u.mass_scale, Uniform) and u.mass_scale.max == 1.2
    assert isinstance(u.controller.beta, Gaussian) and u.controller.beta.stddev == 1
    assert u.initial_position_offset == 0.01 and u.controller.Lambda is None
    text = scenario_to_yaml(scenario)
    assert "!Uniform" in text
    assert load_scenario(data=text) == scenario
    assert load_scenario(name="paper_sync") != scenario


@pytest.mark.parametrize(
    ("override", "message"),
    [
        (
            "uncertainty.mass_scale=!Uniform {min: 0.8, maxx: 1.2}",
            "unknown key 'uncertainty.mass_scale.maxx'",
        ),
        ("uncertainty.mass_scale=!Bogus {a: 1}", "uncertainty.mass_scale must be"),
        ("uncertainty.actuator_gain=fast", "uncertainty.actuator_gain must be"),
        # Before: these loaded, and ran (or failed every sample).
        (
            "uncertainty.mass_scale=!Uniform {min: 1.2, max: 0.8}",
            "uncertainty.mass_scale.max must be >= uncertainty.mass_scale.min = 1.2, "
            "got 0.8",
        ),
        (
            "uncertainty.mass_scale=!Gaussian {mean: 1.0, stddev: -1.0}",
            "uncertainty.mass_scale.stddev must be >= 0, got -1.0",
        ),
        (
            "uncertainty.controller.K_r=!Gaussian {mean: .nan, stddev: 1.0}",
            "uncertainty.controller.K_r.mean must be finite, got nan",
        ),
        (
            "uncertainty.actuator_gain=!UniformDiscrete {values: []}",
            "uncertainty.actuator_gain.values must be a non-empty list, got []",
        ),
        (
            "uncertainty.initial_heading_offset_deg=!Deterministic {value: .inf}",
            "uncertainty.initial_heading_offset_deg.value must be finite",
        ),
        ("uncertainty.initial_position_offset=.inf", "initial_position_offset must"),
    ],
)
def test_bad_distributions_name_the_field(override, message):
    with pytest.raises(ScenarioError, match=re.escape(message)):
        load_scenario(name="paper_sync", overrides=[override])


def test_a_key_given_twice_is_an_error_naming_it_and_both_lines():
    text = "a:\n  robots:\n    count: 3\n    mass: 1.0\n    count: 4\n"
    with pytest.raises(
        ScenarioError,
        match=r"line 5: key 'a\.robots\.count' is given twice \(first on line 3\)",
    ):
        load_scenario(data=text, name="a")


def test_a_key_given_twice_in_an_override_value_is_an_error():
    with pytest.raises(ScenarioError, match="VALUE: line 1: key 'count' is given"):
        load_scenario(name="paper_sync", overrides=["robots={count: 3, count: 4}"])


def test_a_merged_key_may_be_overridden():
    text = "_base: &base\n  duration: 1.0\na:\n  <<: *base\n  duration: 2.0\n"
    assert load_scenario(data=text, name="a").duration == 2.0


def test_a_tab_in_the_indentation_says_how_to_fix_it():
    with pytest.raises(
        ScenarioError, match=r"line 2: a tab character; YAML indents with spaces"
    ):
        load_scenario(data="a:\n\tduration: 1.0\n", name="a")


def test_a_new_count_names_every_per_robot_list_to_change():
    overrides = [
        "robots.count=4",
        "formation.phase_deg=[10, 100, 200]",
        "controller.K_r=[1, 2, 3, 4, 5]",
    ]
    with pytest.raises(ScenarioError) as error:
        load_scenario(name="paper_sync", overrides=overrides)
    message = str(error.value)
    assert message.startswith("robots.count is 4, but per-robot lists")
    assert "robots.mass has 20 entries (give 4, or one number)" in message
    assert "formation.phase_deg has 3 entries (give 4, or []: evenly spaced)" in message
    assert "controller.K_r has 5 entries" in message
    assert "\n" not in message


def test_a_scalar_broadcasts_to_every_robot():
    scenario = load_scenario(
        name="paper_sync",
        overrides=["robots.count=8", "robots.mass=1.5", "controller.K_r=50"],
    )
    np.testing.assert_array_equal(scenario.masses(), np.full(8, 1.5))
    np.testing.assert_array_equal(scenario.K_r_values(), np.full(8, 50.0))


@pytest.mark.parametrize("gain", ["-1.0", "2.2e-309", "1e-12"])
def test_an_adaptation_gain_is_zero_or_a_usable_positive_number(gain):
    # V divides by it (eq. 29): 2.2e-309 made V overflow (a mutated scenario).
    with pytest.raises(
        ScenarioError,
        match=r"controller\.adaptation_gain must be 0 or in \[1e-09, 1e\+09\]",
    ):
        load_scenario(
            name="paper_sync", overrides=[f"controller.adaptation_gain={gain}"]
        )
    load_scenario(name="paper_sync", overrides=["controller.adaptation_gain=0"])
