"""Tests of the bundled scenarios: they load, say what the paper says, and
the runs show what the paper's figures show (measured figures in the YAML
comments and below)."""

import math

import numpy as np
import pytest

from drake_formation import metrics
from drake_formation.scenario import list_bundled_scenarios, load_scenario
from drake_formation.schedules import Schedule
from drake_formation.simulation import check_scenario, simulate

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


def test_malfunction_is_paper_sync_with_a_fault_and_an_abandonment():
    assert load_scenario(name="paper_malfunction") == load_scenario(
        name="paper_sync",
        overrides=[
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
    assert (ctrl.mode, ctrl.period) == ("sampled", 0.2)
    assert (ctrl.beta, ctrl.Lambda, ctrl.K_eps, ctrl.K_r) == (1.0, 2.0, 5.0, 5.0)
    assert (ctrl.k_p, ctrl.k_v) == (10.0, 10.0)
    assert scenario.log_period == 0.2
    # The start: on the vertices at R = 2.4 m, robot 0 10 cm outside its own.
    start = scenario.initial_positions()
    np.testing.assert_allclose(
        np.linalg.norm(start, axis=1), [2.5, 2.4, 2.4], atol=1e-3
    )
    np.testing.assert_allclose(
        np.degrees(np.arctan2(start[:, 1], start[:, 0])), [30, 150, -90], atol=0.05
    )
    np.testing.assert_allclose(
        np.degrees(scenario.initial_headings_rad()), [120, 240, 0]
    )


def test_triangle_nonsync_differs_only_in_the_sync_gains():
    assert load_scenario(name="paper_triangle_nonsync") == load_scenario(
        name="paper_triangle", overrides=["controller.beta=0", "controller.K_eps=0"]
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
    assert ctrl.period == 0.2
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


# Measured on the development machine (drake 1.51.1); the run is sensitive to
# small changes (see experiments.yaml), so the peaks are checked to 10 %.
@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "max_position", "max_sync", "settles_by"),
    [
        ("paper_triangle", 0.828, 0.896, 10.0),
        ("paper_triangle_nonsync", 1.17, 1.20, 10.0),
        ("paper_ellipse_adaptive", 0.400, 0.409, 6.0),
    ],
)
def test_experiments_converge(full_run, name, max_position, max_sync, settles_by):
    result = full_run(name)
    figures = metrics.summary(result)
    np.testing.assert_allclose(figures["max_position_error"], max_position, rtol=0.1)
    np.testing.assert_allclose(figures["max_sync_error"], max_sync, rtol=0.1)
    assert figures["final_position_error"] < 1e-6
    assert figures["final_sync_error"] < 1e-6
    settling = metrics.settling_time(
        result.t, result.position_error, 0.05, result.active
    )
    assert settling < settles_by


@pytest.mark.slow
def test_triangle_sync_beats_nonsync_on_sync_errors(full_run):
    sync, nonsync = (
        metrics.summary(full_run(name))
        for name in ("paper_triangle", "paper_triangle_nonsync")
    )
    # Measured: 0.75 (peak eps) and 0.79 (RMS eps), sync over non-sync.
    assert sync["max_sync_error"] < 0.85 * nonsync["max_sync_error"]
    assert sync["rms_sync_error"] < 0.9 * nonsync["rms_sync_error"]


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
