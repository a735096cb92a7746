"""A scenario's numbers written into a Context of a diagram built for
another scenario of its structure run as a fresh build of it, bit for bit:
one case per number field (numbers.NUMBER_FIELDS), in both builds."""

import numpy as np
import pytest

from drake_formation import cache, simulate
from drake_formation.build import build_diagram
from drake_formation.numbers import NUMBER_FIELDS, structure_key, write_numbers
from drake_formation.result import RESULT_ARRAYS
from drake_formation.scenario import load_scenario

# Four robots of paper_sync, 0.3 s.
SMALL = ["robots.count=4", "robots.mass=1.0", "duration=0.3"]
DIFF = ["robots.drive=differential_drive", "robots.initial_heading_deg=30"]
# Each robot starts at the opposite one's place: they cross in the middle.
SAFE = [
    "robots.initial_position=[[-1.4, -0.7], [1.4, -0.7], [1.4, 0.7], [-1.4, 0.7]]",
    "safety.min_distance=0.5",
    "duration=1.0",
]
DETECT = [
    "planner.detect_position_error=0.002",
    "planner.faults=[{robot: 1, time: 0.05, actuator_gain: 0.0}]",
]
DROPS = [
    "network.drops=[{robot: 1, neighbor: next, start: 0.05, end: 0.25}]",
    "network.link_timeout=0.2",
]
WINDUP = ["robots.max_force=2", "controller.anti_windup=back_calculation"]
ADAPT = ["controller.adaptation_gain=0.2", "controller.initial_mass_estimate=0.8"]

# Per number field: (overrides that make it matter, [overrides that change
# it]); the base and each changed scenario share one structure.
CASES = {
    "description": ([], ["description=another run"]),
    "duration": ([], ["duration=0.25"]),
    "runaway_position_error": (
        ["robots.initial_position=[[2.5, 0], [0, 1.5], [-2.5, 0], [0, -1.5]]"],
        ["runaway_position_error=0.2"],
    ),
    "simulator_config": (
        [],
        [
            "simulator_config={integration_scheme: runge_kutta3, "
            "max_step_size: 0.005, accuracy: 1.0e-4, use_error_control: true}"
        ],
    ),
    "robots.mass": ([], ["robots.mass=[1.0, 1.3, 0.8, 1.6]"]),
    "robots.rotational_inertia": (DIFF, ["robots.rotational_inertia=0.25"]),
    "robots.wheel_radius": (DIFF, ["robots.wheel_radius=0.12"]),
    "robots.half_wheel_base": (DIFF, ["robots.half_wheel_base=0.2"]),
    "robots.initial_position": (
        [],
        ["robots.initial_position=[[1.5, 0.2], [0, 1.1], [-2.1, 0], [0, -0.9]]"],
    ),
    "robots.initial_heading_deg": (
        DIFF,
        ["robots.initial_heading_deg=[0, 45, 90, 10]"],
    ),
    "robots.max_force": ([], ["robots.max_force=3"]),
    "robots.max_heading_torque": (DIFF, ["robots.max_heading_torque=0.02"]),
    "formation": (
        [],
        [
            "formation.a={initial: 2.5}",
            "formation.b={initial: 1.0, final: 1.4, profile: exponential, rate: 2}",
            "formation.m={initial: 1.0, final: 0.5, profile: exponential, rate: 3}",
            "formation.phase_deg=[10, 100, 190, 280]",
            "formation.center_x={initial: 0.0, final: 0.5, profile: exponential}",
            "formation.center_y={initial: 0.2}",
            "formation.coupling=curve_frame",
        ],
    ),
    "controller.beta": ([], ["controller.beta=5"]),
    "controller.Lambda": ([], ["controller.Lambda=20"]),
    "controller.K_eps": ([], ["controller.K_eps=30"]),
    "controller.K_r": ([], ["controller.K_r=[100, 110, 120, 130]"]),
    "controller.k_p": (DIFF, ["controller.k_p=4"]),
    "controller.k_v": (DIFF, ["controller.k_v=3"]),
    "controller.heading_deadband": (DIFF, ["controller.heading_deadband=0.1"]),
    "controller.heading_velocity_deadband": (
        [*DIFF, "controller.heading_target=velocity"],
        ["controller.heading_velocity_deadband=0.3"],
    ),
    "controller.adaptation_gain": (ADAPT, ["controller.adaptation_gain=0.5"]),
    "controller.initial_mass_estimate": (
        ADAPT,
        ["controller.initial_mass_estimate=[0.7, 0.9, 1.1, 1.3]"],
    ),
    "controller.rotational_inertia_estimate": (
        DIFF,
        ["controller.rotational_inertia_estimate=0.3"],
    ),
    "controller.anti_windup_gain": (WINDUP, ["controller.anti_windup_gain=2"]),
    "planner.faults": (
        [],
        ["planner.faults=[{robot: 1, time: 0.1, actuator_gain: 0.4}]"],
    ),
    "planner.abandon": ([], ["planner.abandon=[{robot: 2, time: 0.1}]"]),
    "planner.detect_position_error": (
        DETECT,
        ["planner.detect_position_error=0.02"],
    ),
    "planner.detect_dwell": (DETECT, ["planner.detect_dwell=0.02"]),
    "network.link_timeout": (DROPS, ["network.link_timeout=0.05"]),
    "safety.min_distance": (
        SAFE,
        ["safety.min_distance=0.55"],
    ),
    "safety.gain": (SAFE, ["safety.gain=5"]),
    "measurement.position_noise": (
        ["measurement.position_noise=0.002"],
        ["measurement.position_noise=0.004"],
    ),
    "measurement.velocity_noise": (
        ["measurement.position_noise=0.002"],
        ["measurement.velocity_noise=0.01"],
    ),
    "random_seed": (["measurement.velocity_noise=0.01"], ["random_seed=7"]),
}
# Fields that change what a run reports, not its arrays.
REPORTED_ONLY = {"description"}


def _load(*overrides):
    return load_scenario(name="paper_sync", overrides=[*SMALL, *overrides])


def _fresh(scenario):
    """``scenario`` simulated by a diagram built for it alone."""
    return simulate(scenario, extend=lambda builder, formation: None)


def _differing(a, b) -> list:
    return [
        name
        for name in RESULT_ARRAYS
        if not np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True)
    ]


def test_every_number_field_has_a_case():
    assert set(CASES) == set(NUMBER_FIELDS)


@pytest.mark.parametrize("build", ["per_robot", "fleet"])
@pytest.mark.parametrize(
    "field, base, change",
    [
        pytest.param(field, base, change, id=f"{field}:{change.split('=')[0]}")
        for field, (base, changes) in CASES.items()
        for change in changes
    ],
)
def test_a_reused_diagram_runs_each_number_as_a_fresh_build(build, field, base, change):
    before = _load(f"build={build}", *base)
    after = _load(f"build={build}", *base, change)
    assert structure_key(before) == structure_key(after)
    cache.clear()
    first = simulate(before)
    reused = simulate(after)
    assert cache.cached() == 1
    fresh = _fresh(after)
    assert _differing(reused, fresh) == []
    assert (reused.complete, reused.stop_reason) == (fresh.complete, fresh.stop_reason)
    assert reused.scenario == fresh.scenario
    if field not in REPORTED_ONLY:
        assert _differing(first, reused), f"{change} changed nothing"


@pytest.mark.parametrize("build", ["per_robot", "fleet"])
@pytest.mark.parametrize("overrides", [[], DIFF, DROPS, SAFE, DETECT, ADAPT])
def test_writing_a_scenarios_own_numbers_changes_nothing(build, overrides):
    scenario = _load(f"build={build}", "network.delay_steps=2", *overrides)
    built = build_diagram(scenario)
    default = built.diagram.CreateDefaultContext()
    written = built.diagram.CreateDefaultContext()
    write_numbers(built, written, scenario)
    for context in (default, written):
        assert context.num_numeric_parameter_groups() > 0
    np.testing.assert_array_equal(
        written.get_continuous_state_vector().CopyToVector(),
        default.get_continuous_state_vector().CopyToVector(),
    )
    for k in range(default.num_discrete_state_groups()):
        np.testing.assert_array_equal(
            written.get_discrete_state(k).value(), default.get_discrete_state(k).value()
        )
    for k in range(default.num_numeric_parameter_groups()):
        np.testing.assert_array_equal(
            written.get_numeric_parameter(k).CopyToVector(),
            default.get_numeric_parameter(k).CopyToVector(),
        )


@pytest.mark.parametrize(
    "change",
    [
        "robots.count=5",
        "controller.topology=chain",
        "robots.drive=differential_drive",
        "build=per_robot",
        "controller.mode=continuous",
        "network.delay_steps=1",
        "measurement.position_noise=0.01",
        "uncertainty.mass_scale=!Uniform {min: 0.9, max: 1.1}",
        "safety.min_distance=0.3",
        "planner.detect_position_error=0.01",
        "log_period=0.01",
    ],
)
def test_structure_is_in_the_key_and_refused_by_write_numbers(change):
    scenario, other = _load(), _load(change)
    assert structure_key(scenario) != structure_key(other)
    built = build_diagram(scenario)
    with pytest.raises(ValueError, match="structure differs"):
        write_numbers(built, built.diagram.CreateDefaultContext(), other)


def test_a_batch_keeps_its_runaway_bound_in_the_key():
    a, b = _load(), _load("runaway_position_error=5")
    assert structure_key(a) == structure_key(b)
    assert structure_key(a, copies=3) != structure_key(b, copies=3)
