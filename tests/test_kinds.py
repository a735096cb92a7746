"""Tests of drake_formation.plots.kinds: what each kind of figure draws,
on short runs."""

import matplotlib
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.text import Text

from drake_formation.analysis import experiments
from drake_formation.plots import kinds
from drake_formation.run import simulate
from drake_formation.scenario import load_scenario

FOUR = ["robots.count=4", "robots.mass=1.0", "duration=0.3"]


@pytest.fixture(scope="module")
def ring():
    """paper_sync, 20 robots, 0.3 s."""
    return simulate(load_scenario(name="paper_sync", overrides=["duration=0.3"]))


@pytest.fixture(scope="module")
def four_abandoned():
    """paper_sync with 4 robots, robot 1 abandoned at 0.2 s."""
    return simulate(
        load_scenario(
            name="paper_sync",
            overrides=[*FOUR, "planner.abandon=[{robot: 1, time: 0.2}]"],
        )
    )


@pytest.fixture(scope="module")
def ellipses():
    """The first second of paper_ellipse_adaptive (3 robots, curve frame)."""
    return simulate(
        load_scenario(name="paper_ellipse_adaptive", overrides=["duration=1"])
    )


def _laid_out(fig):
    """Lays ``fig`` out as save_figure does; returns its renderer."""
    canvas = FigureCanvasAgg(fig)
    with matplotlib.rc_context(kinds.STYLE):
        canvas.draw()
    return canvas.get_renderer()


def _suptitle(fig, title):
    (text,) = [
        child
        for child in fig.get_children()
        if isinstance(child, Text) and child.get_text() == title
    ]
    return text


def test_formation_legend_stays_clear_of_the_title(ring):
    title = "Ellipse to rounded rectangle, synchronous control (cf. Fig. 4)"
    fig = kinds.formation_figure(
        ring,
        title,
        (0.0, 0.1, 0.2),
        connect=False,
        curve_label="desired curve",
        height=3.4,
    )
    renderer = _laid_out(fig)
    (legend,) = fig.legends  # 20 robots: a colour bar, not a robot legend
    assert [ax.get_ylabel() for ax in fig.axes][1:] == ["robot index"]
    # Three snapshots and the end, then the three marker entries.
    assert [t.get_text() for t in legend.get_texts()][:4] == [
        f"t = {t:.3g} s" for t in (0.0, 0.1, 0.2, 0.3)
    ]
    box = legend.get_window_extent(renderer)
    assert not box.overlaps(_suptitle(fig, title).get_window_extent(renderer))
    assert box.x1 <= fig.bbox.x1 + 1 and box.y1 <= fig.bbox.y1 + 1


def test_formation_of_few_robots_has_a_robot_legend(four_abandoned):
    fig = kinds.formation_figure(
        four_abandoned, "t", (0.0,), connect=True, curve_label="c", height=4.0
    )
    _, robots = fig.legends
    assert [t.get_text() for t in robots.get_texts()] == [
        f"robot {i}" for i in range(4)
    ]
    ax = fig.axes[0]
    # The last snapshot leaves out the abandoned robot: 3 of 4 squares.
    assert ax.collections[-1].get_offsets().shape == (3, 2)


def test_error_figure_limits_components_and_events(four_abandoned, ellipses):
    fig = kinds.error_figure(four_abandoned, "t", (0.5, 0.25), time_scale="symlog")
    axes = np.reshape(fig.axes, (2, 2))
    for ax in axes[0]:
        assert ax.get_ylim() == (-0.5, 0.5)
        assert ax.get_xscale() == "symlog"
        assert ax.get_xlim() == (0.0, 0.3)
    for ax in axes[1]:
        assert ax.get_ylim() == (-0.25, 0.25)
    assert axes[1, 0].get_ylabel() == "sync. error $\\varepsilon_{x}$ (m)"
    (legend,) = fig.legends
    labels = [t.get_text() for t in legend.get_texts()]
    assert labels == [*(f"robot {i}" for i in range(4)), "robot 1 abandoned at 0.2 s"]
    # After its abandonment, robot 1's error is not drawn.
    line = axes[0, 0].get_lines()[1]
    assert np.all(np.isnan(line.get_ydata()[four_abandoned.t > 0.2 + 1e-9]))

    fig = kinds.error_figure(ellipses, "t", mass_estimates=True, height=6.6)
    axes = np.reshape(fig.axes, (3, 2))
    assert axes[1, 0].get_ylabel() == "$\\varepsilon_{t}$ (m)"
    assert axes[1, 1].get_title() == "(b) sync. errors, normal"
    assert axes[2, 0].get_ylabel() == "$\\hat m_{x}$ (kg)"
    assert axes[2, 0].get_ylim()[1] >= ellipses.mass.max()
    assert [ax.get_xlabel() for ax in axes[:, 0]] == ["", "", "time (s)"]
    # Without limits, each row's own: 5 % above its largest error.
    largest = np.max(np.abs(ellipses.position_error))
    np.testing.assert_allclose(axes[0, 0].get_ylim()[1], 1.05 * largest)


def test_error_limits_cover_every_run(ring, four_abandoned):
    position, sync = kinds.error_limits(ring, four_abandoned)
    for result in (ring, four_abandoned):
        active = result.active[..., None] > 0
        assert np.max(np.abs(np.where(active, result.position_error, 0))) < position
        assert np.max(np.abs(np.where(active, result.sync_error, 0))) < sync


def test_series_figures_heading_and_wheel_torques(ellipses):
    fig = kinds.series_figure(ellipses, "t", "heading")
    heading, rate = fig.axes[:2]
    assert heading.get_ylim() == (-185.0, 185.0)
    np.testing.assert_array_equal(heading.get_yticks(), [-180, -90, 0, 90, 180])
    np.testing.assert_allclose(
        heading.get_lines()[0].get_ydata(),
        np.degrees(experiments.heading_errors(ellipses)[:, 0]),
    )
    np.testing.assert_allclose(rate.get_lines()[2].get_ydata(), ellipses.omega[:, 2])
    fig = kinds.series_figure(ellipses, "t", "wheel_torques")
    left, right = fig.axes[:2]
    assert left.get_ylim() == right.get_ylim()
    torques = experiments.wheel_torques(ellipses)
    np.testing.assert_allclose(left.get_ylim()[1], 1.05 * np.max(np.abs(torques)))
    assert right.get_title() == "(b) right wheel"


def test_snapshot_times_keep_those_within_the_run_and_add_its_end():
    assert kinds.snapshot_times(2.5, (0.0, 1.0, 2.0, 3.0)) == [0.0, 1.0, 2.0, 2.5]
    assert kinds.snapshot_times(2.0, (0.0, 1.0, 2.0)) == [0.0, 1.0, 2.0]
