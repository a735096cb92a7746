"""The per-robot and fleet builds run the same law: their results agree."""

import dataclasses

import numpy as np
import pytest

from drake_formation.build import build_diagram
from drake_formation.run import simulate
from drake_formation.scenario import list_bundled_scenarios, load_scenario

COMPARED = (
    "q",
    "v",
    "theta",
    "omega",
    "force",
    "force_command",
    "heading_torque",
    "integral",
    "mass_estimate",
    "sync_error",
    "lyapunov",
)


def _assert_same(scenario):
    # The same law on floats and on arrays, the same rounding in both
    # plants: the builds agree to the last bit.
    a = simulate(dataclasses.replace(scenario, build="per_robot"))
    b = simulate(dataclasses.replace(scenario, build="fleet"))
    assert "build: per_robot" in a.scenario and "build: fleet" in b.scenario
    for name in COMPARED:
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name), name)


def test_fleet_diagram_has_one_system_each():
    built = build_diagram(load_scenario(name="paper_sync"))
    names = sorted(s.get_name() for s in built.diagram.GetSystems())
    assert names == [
        "heading_controller",
        "logger",
        "no_external_force",
        "planner",
        "plant",
        "sensors",
        "sync_controller",
        "telemetry",
    ]
    assert built.plants[0].get_state_output_port().size() == 6 * 20


@pytest.mark.parametrize(
    "overrides",
    [
        [],
        ["controller.mode=continuous", "duration=0.1"],
        ["controller.topology=chain"],
        ["controller.adaptation_gain=0.5", "controller.initial_mass_estimate=0.2"],
        [
            "planner.faults=[{robot: 1, time: 0.05, actuator_gain: 0.2}]",
            "planner.abandon=[{robot: 2, time: 0.2}]",
        ],
        [
            "robots.drive=differential_drive",
            "formation.coupling=curve_frame",
            "robots.initial_heading_deg=[0, 90, 180, 270]",
        ],
        [
            "robots.drive=differential_drive",
            "robots.no_slip=true",
            "formation.coupling=curve_frame",
            "robots.initial_heading_deg=[10, 80, 200, 300]",
            "controller.heading_target=velocity",
        ],
        ["measurement.position_noise=0.002", "measurement.velocity_noise=0.01"],
        ["robots.max_force=[1, 2, 1.5, 3]", "robots.max_heading_torque=0.01"],
        ["robots.max_force=[1, 2, 1.5, 3]", "controller.anti_windup=conditional"],
        [
            "robots.max_force=2",
            "controller.anti_windup=back_calculation",
            "controller.mode=continuous",
            "duration=0.05",
        ],
        [
            "network.delay_steps=2",
            "network.drops=[{robot: 1, neighbor: next, start: 0.1, end: 0.3},"
            " {robot: 3, neighbor: prev, start: 0.2, end: 0.4}]",
            "network.link_timeout=0.05",
        ],
        [
            "planner.faults=[{robot: 1, time: 0.05, actuator_gain: 0.0}]",
            "planner.detect_position_error=0.01",
            "planner.detect_dwell=0.05",
        ],
    ],
)
def test_builds_agree_on_small_runs(small_scenario, overrides):
    _assert_same(small_scenario(*overrides))


# Every bundled scenario's events (faults from 0.05 s, the abandonment at
# 0.75 s, the crossing's closest pass at 3.1 s) fall in its first 4 s;
# the rest is the same law converging (scripts/check_numbers.py compares
# whole runs of both builds with their snapshots).
BUNDLED_SECONDS = 4.0


@pytest.mark.slow
@pytest.mark.parametrize("name", list_bundled_scenarios())
def test_builds_agree_on_every_bundled_scenario(name):
    duration = min(load_scenario(name=name).duration, BUNDLED_SECONDS)
    _assert_same(load_scenario(name=name, overrides=[f"duration={duration}"]))
