"""Tests of the bundled scenarios: they load, say what the paper says, and
the runs show what the paper's figures show (measured figures in the YAML
comments and below)."""

import math

import numpy as np
import pytest

from drake_formation.analysis import metrics
from drake_formation.model import components
from drake_formation.model.schedules import Schedule
from drake_formation.run import check_scenario, simulate
from drake_formation.scenario import list_bundled_scenarios, load_scenario

BUNDLED = list_bundled_scenarios()


def _rational(initial, final):
    return Schedule(initial=initial, final=final, profile="rational", rate=1.0)


@pytest.mark.parametrize("name", BUNDLED)
def test_every_bundled_scenario_loads_and_passes_the_checks(name):
    scenario = load_scenario(name=name)
    check_scenario(scenario)


def test_the_paper_scenarios_are_bundled():
    assert {
        "paper_sync",
        "paper_nonsync",
        "paper_malfunction",
        "paper_triangle",
        "paper_triangle_nonsync",
        "paper_ellipse_adaptive",
    } <= set(BUNDLED)


def _base_with(variant, base, overrides):
    """The bundled ``base`` with ``overrides`` and the description of the
    bundled ``variant`` (which says what the variant is, so always differs)."""
    description = load_scenario(name=variant).description
    return load_scenario(
        name=base, overrides=[*overrides, f"description={description!r}"]
    )


def test_malfunction_is_paper_sync_with_a_fault_and_an_abandonment():
    assert load_scenario(name="paper_malfunction") == _base_with(
        "paper_malfunction",
        "paper_sync",
        [
            "planner.faults=[{robot: 17, time: 0.05, actuator_gain: 0.0}]",
            "planner.abandon=[{robot: 17, time: 0.75}]",
        ],
    )


def test_triangle_values():
    scenario = load_scenario(name="paper_triangle")
    robots, formation, ctrl = scenario.robots, scenario.formation, scenario.controller
    assert (robots.count, robots.drive) == (3, "differential_drive")
    np.testing.assert_allclose(scenario.masses(), 1.8)
    assert (robots.wheel_radius, robots.half_wheel_base) == (0.0975, 0.165)
    assert formation.a == formation.b == _rational(2.4, 4.8)
    assert formation.m == Schedule(initial=1.0)
    assert formation.phase_deg == [
        _rational(30.0, 150.0),
        _rational(150.0, 270.0),
        _rational(270.0, 390.0),
    ]
    assert formation.coupling == "curve_frame"
    # 50 ms, not the paper's 200 ms, and the no-slip robots facing their
    # reference velocity (experiments.yaml says why).
    assert (ctrl.mode, ctrl.period) == ("sampled", 0.05)
    assert (ctrl.beta, ctrl.Lambda, ctrl.K_eps, ctrl.K_r) == (1.0, 2.0, 5.0, 5.0)
    assert (ctrl.k_p, ctrl.k_v) == (10.0, 10.0)
    assert (robots.no_slip, ctrl.heading_target) == (True, "velocity")
    assert scenario.log_period == 0.05
    # The start: by hand near the vertices at R = 2.4 m, facing about along
    # the circle (within 0.15 m and 15 deg; robot 0's vertex moved to 2.5 m).
    start = scenario.initial_positions()
    vertices = np.array(
        [[2.5 * np.cos(np.pi / 6), 2.5 * np.sin(np.pi / 6)]]
        + [[2.4 * np.cos(a), 2.4 * np.sin(a)] for a in np.radians([150, 270])]
    )
    assert np.all(np.abs(start - vertices) <= 0.15)
    tangents = np.radians([120.0, 240.0, 0.0])
    offsets = np.degrees(
        components.wrap_angle(scenario.initial_headings_rad() - tangents)
    )
    assert np.all(np.abs(offsets) <= 15.0)


def test_triangle_nonsync_differs_only_in_the_sync_gains():
    assert load_scenario(name="paper_triangle_nonsync") == _base_with(
        "paper_triangle_nonsync",
        "paper_triangle",
        ["controller.beta=0", "controller.K_eps=0"],
    )


def test_ellipse_adaptive_values():
    scenario = load_scenario(name="paper_ellipse_adaptive")
    robots, formation, ctrl = scenario.robots, scenario.formation, scenario.controller
    assert (robots.count, robots.drive) == (3, "differential_drive")
    np.testing.assert_allclose(scenario.masses(), 1.8)
    assert formation.a == _rational(3.0, 5.0)
    assert formation.b == _rational(1.0, 3.0)
    assert formation.phase_deg == [
        _rational(30.0, 75.0),
        _rational(0.0, 25.0),
        _rational(-30.0, -75.0),
    ]
    assert formation.coupling == "curve_frame"
    assert (ctrl.beta, ctrl.Lambda, ctrl.K_eps, ctrl.K_r) == (1.0, 1.3, 1.0, 10.0)
    assert ctrl.adaptation_gain == 0.1
    np.testing.assert_allclose(scenario.initial_mass_estimates(), 0.0)
    assert ctrl.period == 0.05
    assert (robots.no_slip, ctrl.heading_target) == (True, "velocity")
    # In a line (x = 2.6 m), all with the same heading.
    start = scenario.initial_positions()
    np.testing.assert_allclose(start[:, 0], 2.6)
    assert len(set(scenario.initial_headings_rad())) == 1


def _active_norms(result, errors):
    return np.where(result.active > 0, metrics.error_norms(errors), np.nan)


def test_malfunction_errors_rise_until_the_abandonment_then_decay():
    # 1.5 s of the 10-s run (about 2 s to simulate).
    result = simulate(
        load_scenario(name="paper_malfunction", overrides=["duration=1.5"])
    )
    t = result.t
    k = {time: int(np.argmin(np.abs(t - time))) for time in (0.3, 0.75, 1.0, 1.5)}
    others = [i for i in range(20) if i != 17]
    e = _active_norms(result, result.position_error)
    eps = _active_norms(result, result.sync_error)
    assert np.all(result.active[: k[0.75], 17] == 1)
    assert np.all(result.active[k[0.75] :, 17] == 0)
    # Rising: every other robot's error at 0.75 s is at least 4 times its
    # error at 0.3 s (measured: 4.2 to 97 times); robot 17 lags 0.1 m.
    assert np.all(e[k[0.75], others] > 4.0 * e[k[0.3], others])
    lag = metrics.error_norms(result.position_error)[k[0.75] - 1, 17]
    np.testing.assert_allclose(lag, 0.102, rtol=0.05)
    np.testing.assert_allclose(np.max(e[k[0.75], others]), 0.0710, rtol=0.05)
    # Decaying after the abandonment (measured: 71, 17 and 8.9 mm).
    peak, at_1, at_15 = (np.nanmax(e[k[time]]) for time in (0.75, 1.0, 1.5))
    assert peak > 0.06 and at_1 < 0.3 * peak and at_15 < 0.6 * at_1
    assert np.nanmax(eps[k[1.5]]) < 0.1 * np.nanmax(eps[: k[0.75] + 1])


def test_experiments_run_and_adapt_over_a_short_horizon():
    for name in ("paper_triangle", "paper_triangle_nonsync"):
        result = simulate(load_scenario(name=name, overrides=["duration=2"]))
        assert result.complete and np.all(np.isfinite(result.q))
    result = simulate(
        load_scenario(name="paper_ellipse_adaptive", overrides=["duration=2"])
    )
    assert np.all(result.mass_estimate[0] == 0.0)
    assert np.all(result.mass_estimate[-1] > 0.0)  # the estimates adapt


@pytest.fixture(scope="module")
def full_run():
    """Returns the full-length Result of a bundled scenario, simulated once
    per module."""
    cache = {}

    def run(name):
        if name not in cache:
            cache[name] = simulate(load_scenario(name=name))
        return cache[name]

    return run


# Measured on the development machine (drake 1.51.1; RK2 at 1-ms steps gives
# the same to 3 digits, experiments.yaml), checked to 10 %. The robots stop
# within a fraction of a millimetre, not at zero: a robot cannot move
# sideways, and below the heading's dead band (1 mm/s of reference
# velocity) it no longer turns toward the last bit of error (measured at
# 30 s: 0.08, 0.002 and 0.08 mm).
@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "max_position", "max_sync", "settles_by"),
    [
        ("paper_triangle", 0.764, 0.481, 6.0),
        ("paper_triangle_nonsync", 0.858, 0.771, 6.0),
        ("paper_ellipse_adaptive", 0.653, 0.906, 6.0),
    ],
)
def test_experiments_converge(full_run, name, max_position, max_sync, settles_by):
    result = full_run(name)
    assert result.complete
    figures = metrics.summary(result)
    np.testing.assert_allclose(figures["max_position_error"], max_position, rtol=0.1)
    np.testing.assert_allclose(figures["max_sync_error"], max_sync, rtol=0.1)
    assert figures["final_position_error"] < 1e-3
    assert figures["final_sync_error"] < 1e-3
    settling = metrics.settling_time(
        result.t, result.position_error, 0.05, result.active
    )
    assert settling < settles_by
    # The wheels hold: no sideways velocity (measured: below 1e-8 m/s).
    sideways = (
        -np.sin(result.theta) * result.v[..., 0]
        + np.cos(result.theta) * result.v[..., 1]
    )
    assert np.max(np.abs(sideways)) < 1e-6


@pytest.mark.slow
def test_triangle_sync_keeps_the_formation_better(full_run):
    sync, nonsync = (
        metrics.summary(full_run(name))
        for name in ("paper_triangle", "paper_triangle_nonsync")
    )
    # Measured, sync over non-sync: 0.62 (peak eps), 0.59 (RMS eps), 0.97
    # (RMS e); the 40-start study's medians are 0.62, 0.56 and 0.96.
    assert sync["max_sync_error"] < 0.75 * nonsync["max_sync_error"]
    assert sync["rms_sync_error"] < 0.75 * nonsync["rms_sync_error"]
    ratio = sync["rms_position_error"] / nonsync["rms_position_error"]
    assert 0.8 < ratio < 1.2


@pytest.mark.slow
def test_goal_facing_heading_keeps_the_synchronous_triangle_off_its_goals():
    """Why the experiments face the reference velocity: with eq. 23 the
    no-slip robots of the synchronous run never converge (measured: 6.2 to
    7.6 m off their goals from 10 s to 60 s; 6.3 to 6.8 m at 30 s)."""
    result = simulate(
        load_scenario(
            name="paper_triangle", overrides=["controller.heading_target=goal"]
        )
    )
    e = metrics.error_norms(result.position_error)
    assert np.all(e[result.t >= 10.0] > 2.0)


@pytest.mark.slow
def test_malfunction_converges_after_the_abandonment():
    result = simulate(load_scenario(name="paper_malfunction"))
    figures = metrics.summary(result)
    # Measured: 0.45 mm and 0.074 mm at 10 s, from 0.10 m.
    assert figures["final_position_error"] < 1e-3
    assert figures["final_sync_error"] < 2e-4
    assert math.isfinite(
        metrics.settling_time(result.t, result.position_error, 1e-3, result.active)
    )
