"""Tests of drake_formation.plots.common: colours, nearest rows, desired
curves, hiding abandoned robots."""

import matplotlib
import numpy as np
import pytest

from drake_formation.model.formation import make_formation
from drake_formation.plots import common
from drake_formation.scenario import load_scenario


def test_few_robots_get_the_tab10_cycle_and_many_viridis_end_to_end():
    few = common.robot_colors(3)
    assert few.shape == (3, 4)
    # The same colours as matplotlib's default cycle C0, C1, C2.
    np.testing.assert_allclose(few, matplotlib.colors.to_rgba_array(["C0", "C1", "C2"]))
    many = common.robot_colors(20)
    assert many.shape == (20, 4)
    assert len({tuple(c) for c in many}) == 20
    viridis = matplotlib.colormaps["viridis"]
    np.testing.assert_allclose(many[0], viridis(0.0))
    np.testing.assert_allclose(many[-1], viridis(1.0))
    np.testing.assert_allclose(many[:, 3], 1.0)
    assert common.robot_colors(common.FEW_ROBOTS).shape == (common.FEW_ROBOTS, 4)
    assert common.robot_colors(0).shape == (0, 4)


def test_nearest_rows_picks_the_closest_log_time():
    t = np.array([0.0, 0.1, 0.2, 0.3])
    rows = common.nearest_rows(t, [0.0, 0.04, 0.06, 0.3, 0.5, -1.0])
    np.testing.assert_array_equal(rows, [0, 0, 1, 3, 3, 0])
    np.testing.assert_array_equal(common.nearest_rows([1.0], [0.0, 2.0]), [0, 0])
    # A tie goes to the earlier row, as np.argmin of the distances does.
    assert common.nearest_row(t, 0.15) == int(np.argmin(np.abs(t - 0.15))) == 1
    assert common.nearest_row(t, 0.26) == 3
    assert isinstance(common.nearest_row(t, 0.26), int)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(
        name="paper_sync", overrides=["robots.count=4", "robots.mass=1.0"]
    )


def test_desired_curves_lie_on_eq_33_and_close(scenario):
    times = np.array([0.0, 0.5, 3.0])
    curves = common.desired_curves(scenario, times, points=64)
    assert curves.shape == (3, 65, 2)
    a, b = 2.0, 1.0
    m = 0.125 + (1.0 - 0.125) * np.exp(-times)  # eq. 35
    x, y = curves[..., 0], curves[..., 1]
    level = np.abs(x / a) ** (2 / m[:, None]) + np.abs(y / b) ** (2 / m[:, None])
    np.testing.assert_allclose(level, 1.0, atol=1e-9)
    # The first point is angle 0, on the x axis; the last is angle 2 pi, the
    # same point of the curve to within what spow(sin 2 pi, m) leaves (mm).
    np.testing.assert_allclose(curves[:, 0], [[a, 0.0]] * 3, atol=1e-12)
    np.testing.assert_allclose(curves[:, -1], curves[:, 0], atol=5e-3)


def test_desired_curves_pass_through_the_robots_desired_points():
    # The triangle: three robots on a circle whose radius and rotation move.
    triangle = load_scenario(name="paper_triangle")
    formation = make_formation(triangle.formation, triangle.robots.count)
    time = 1.3
    (curve,) = common.desired_curves(triangle, [time], points=3600)
    for point in formation.reference(time).q_desired:
        distance = np.min(np.linalg.norm(curve - point, axis=1))
        assert distance < 0.01  # m; 3600 points on a circle of radius < 5 m


def test_active_only_hides_abandoned_robots():
    values = np.arange(12.0).reshape(2, 3, 2)
    active = np.array([[1, 1, 1], [1, 0, 1]])
    hidden = common.active_only(values, active)
    assert np.all(np.isnan(hidden[1, 1]))
    np.testing.assert_array_equal(hidden[0], values[0])
    np.testing.assert_array_equal(hidden[1, [0, 2]], values[1, [0, 2]])
    flat = common.active_only(values[..., 0], active)
    assert np.isnan(flat[1, 1]) and flat[1, 2] == values[1, 2, 0]
