"""drake_formation.linearize: the closed loop linearized in both modes
(Drake's Linearize aborts the process on the sampled loop, whose plants
are continuous and controllers discrete)."""

import numpy as np
import pytest
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.primitives import Linearize

from drake_formation import build_diagram, linearize

STATIC = "formation.m={initial: 1.0}"  # paper_sync's formation, standing still


def _state(context) -> np.ndarray:
    return np.concatenate(
        [
            context.get_continuous_state_vector().CopyToVector(),
            *(
                context.get_discrete_state(k).value()
                for k in range(context.num_discrete_state_groups())
            ),
        ]
    )


def _set_state(context, x) -> None:
    start = context.num_continuous_states()
    context.SetContinuousState(x[:start])
    for k in range(context.num_discrete_state_groups()):
        size = context.get_discrete_state(k).size()
        context.SetDiscreteState(k, x[start : start + size])
        start += size


def _one_period(built, x, h) -> np.ndarray:
    """The state at t = h of a double simulation from state x at t = 0."""
    context = built.diagram.CreateDefaultContext()
    _set_state(context, x)
    simulator = Simulator(built.diagram, context)
    ResetIntegratorFromFlags(simulator, "runge_kutta2", h)
    simulator.AdvanceTo(h)
    return _state(simulator.get_context())


@pytest.mark.parametrize("build", ["per_robot", "fleet"])
@pytest.mark.parametrize("drive", ["point_mass", "differential_drive"])
def test_the_sampled_map_predicts_a_simulated_period(small_scenario, build, drive):
    scenario = small_scenario(
        f"build={build}", f"robots.drive={drive}", "robots.initial_heading_deg=20"
    )
    built = build_diagram(scenario, log=False)
    linear = linearize(built)
    h = scenario.controller.period
    assert linear.period == h and linear.system.time_period() == h
    x0 = _state(built.diagram.CreateDefaultContext())
    assert linear.A.shape == (x0.size, x0.size) == (len(linear.state_names),) * 2
    rng = np.random.default_rng(1)
    for _ in range(3):
        dx = 1e-6 * rng.normal(size=x0.size)
        # Central differences: the map's curvature cancels to O(dx^3).
        moved = 0.5 * (_one_period(built, x0 + dx, h) - _one_period(built, x0 - dx, h))
        scale = np.max(np.abs(moved))
        assert scale > 1e-7  # the map moves
        np.testing.assert_allclose(moved, linear.A @ dx, rtol=0, atol=1e-8 * scale)


@pytest.mark.parametrize("build", ["per_robot", "fleet"])
def test_the_sampled_loop_at_a_static_formation_is_stable(small_scenario, build):
    """|eigenvalue| <= 1: the errors decay per period but for the modes the
    ring conserves (sum_i w_i), the neutral mass estimates and headings."""
    linear = linearize(build_diagram(small_scenario(f"build={build}", STATIC)))
    magnitude = np.abs(linear.eigenvalues)
    assert magnitude.max() < 1.0 + 1e-9
    names = np.array(linear.state_names)
    assert "robot_0/plant: x" in names or "plant: x[0]" in names
    # The positions' and velocities' modes decay: the largest eigenvalue
    # magnitudes 1 are of the ring's two sums and the neutral states.
    assert np.sum(magnitude > 1.0 - 1e-9) <= 2 + 3 * 4


@pytest.mark.parametrize("build", ["per_robot", "fleet"])
def test_the_continuous_loop_is_drakes_linearization(small_scenario, build):
    scenario = small_scenario(f"build={build}", "controller.mode=continuous", STATIC)
    built = build_diagram(scenario, log=False)
    linear = linearize(built)
    drake = Linearize(built.diagram, built.diagram.CreateDefaultContext())
    np.testing.assert_array_equal(linear.A, drake.A())
    assert linear.period == 0.0 and linear.eigenvalues.real.max() < 1e-9
    assert len(linear.state_names) == len(linear.A)


def test_both_builds_give_one_sampled_spectrum(small_scenario):
    spectra = [
        np.sort_complex(
            np.round(
                linearize(build_diagram(small_scenario(f"build={b}"))).eigenvalues, 8
            )
        )
        for b in ("per_robot", "fleet")
    ]
    np.testing.assert_allclose(spectra[0], spectra[1], atol=1e-7)


@pytest.mark.parametrize(
    "overrides, message",
    [
        (
            [
                "robots.initial_position=[[-1.4, -0.7], [1.4, -0.7], [1.4, 0.7], "
                "[-1.4, 0.7]]",
                "safety.min_distance=0.5",
            ],
            r"^linearize: the safety filter \(safety.min_distance > 0\) computes",
        ),
        (
            ["controller.mode=continuous", "planner.detect_position_error=0.01"],
            r"^linearize: continuous mode, but the diagram holds discrete state "
            r"\(planner\)$",
        ),
    ],
    ids=["safety-filter", "continuous-with-detection"],
)
def test_what_cannot_be_linearized_is_one_line(small_scenario, overrides, message):
    with pytest.raises(ValueError, match=message):
        linearize(build_diagram(small_scenario(*overrides)))
