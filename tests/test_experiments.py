"""Tests of drake_formation.analysis.experiments: heading errors and wheel
torques of a differential-drive run."""

import dataclasses

import numpy as np
import pytest

from drake_formation.analysis import experiments
from drake_formation.model import drives
from drake_formation.run import simulate
from drake_formation.scenario import load_scenario, scenario_to_yaml


@pytest.fixture(scope="module")
def triangle_result():
    """The first second of paper_triangle (about 0.3 s to run)."""
    return simulate(load_scenario(name="paper_triangle", overrides=["duration=1"]))


def test_wheel_torques_reproduce_the_applied_wrench(triangle_result):
    result = triangle_result
    scenario = load_scenario(data=result.scenario)
    torques = experiments.wheel_torques(result)
    assert torques.shape == result.force.shape
    force, torque = drives.body_wrench(
        torques,
        result.theta,
        wheel_radius=scenario.robots.wheel_radius,
        half_wheel_base=scenario.robots.half_wheel_base,
    )
    np.testing.assert_allclose(force, result.force, atol=1e-9)
    np.testing.assert_allclose(torque, result.heading_torque, atol=1e-9)
    assert np.any(np.abs(torques) > 0.01)


def _with(result, target, toward):
    """result with the heading target ``target`` and its vector ``toward``
    (T, 3, 2) set; robot 2 abandoned over the second half."""
    scenario = load_scenario(
        name="paper_triangle",
        overrides=["duration=1", f"controller.heading_target={target}"],
    )
    T = len(result.t)
    theta = np.zeros((T, 3))
    theta[:, 0] = np.radians(-135.0)
    theta[:, 2] = 0.5
    active = np.ones((T, 3))
    active[T // 2 :, 2] = 0.0
    field = "reference_velocity" if target == "velocity" else "position_error"
    return dataclasses.replace(
        result,
        scenario=scenario_to_yaml(scenario),
        theta=theta,
        active=active,
        **{field: toward},
    )


@pytest.mark.parametrize("target", ["goal", "velocity"])
def test_heading_errors_are_wrapped_zero_in_the_dead_band_nan_when_abandoned(
    triangle_result, target
):
    T = len(triangle_result.t)
    toward = np.zeros((T, 3, 2))
    toward[:, 0] = [0.0, 2.0]  # desired heading 90 deg, heading -135 deg
    toward[:, 1] = [1e-4, 0.0]  # below the 1e-3 dead band
    toward[:, 2] = [1.0, 0.0]  # desired heading 0, heading 0.5 rad
    error = experiments.heading_errors(_with(triangle_result, target, toward))
    assert error.shape == (T, 3)
    # 90 - (-135) = 225 deg, wrapped to -135 deg.
    np.testing.assert_allclose(error[:, 0], np.radians(-135.0), atol=1e-12)
    np.testing.assert_array_equal(error[:, 1], 0.0)
    np.testing.assert_allclose(error[: T // 2, 2], -0.5, atol=1e-12)
    assert np.all(np.isnan(error[T // 2 :, 2]))


def test_heading_errors_of_the_run_stay_within_half_a_turn(triangle_result):
    error = experiments.heading_errors(triangle_result)
    assert np.all(np.abs(error) <= np.pi + 1e-12)
    # The robots start facing about along the circle, not along c^-1 u.
    assert np.max(np.abs(error[:5])) > 0.01
