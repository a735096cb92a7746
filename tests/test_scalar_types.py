"""The closed loop in Drake's other scalar types: AutoDiffXd (derivatives,
Linearize) and symbolic Expression, and the Clone of a diagram."""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd
from pydrake.symbolic import Expression, MakeVectorVariable
from pydrake.systems.analysis import (
    ApplySimulatorConfig,
    ResetIntegratorFromFlags,
    Simulator,
    Simulator_,
)
from pydrake.systems.primitives import Linearize

from drake_formation import build_diagram
from drake_formation.systems import layout

BUILDS = ["per_robot", "fleet"]
VARIANTS = [
    pytest.param([], id="sampled"),
    pytest.param(["controller.mode=continuous"], id="continuous"),
    pytest.param(
        ["robots.drive=differential_drive", "robots.initial_heading_deg=30"],
        id="differential",
    ),
    pytest.param(
        [
            "robots.drive=differential_drive",
            "robots.no_slip=true",
            "controller.heading_target=velocity",
            "controller.mode=continuous",
        ],
        id="no_slip",
    ),
    pytest.param(
        [
            "network.delay_steps=1",
            "measurement.position_noise=0.001",
            "robots.max_force=50",
            "controller.adaptation_gain=0.5",
            "controller.heading_target=velocity",
        ],
        id="features",
    ),
]


def _values(vector) -> np.ndarray:
    return np.array([x.value() for x in vector])


def _state(context) -> np.ndarray:
    return context.get_continuous_state_vector().CopyToVector()


@pytest.mark.parametrize("overrides", VARIANTS)
@pytest.mark.parametrize("build", BUILDS)
def test_the_diagram_converts_and_autodiff_evaluates_as_double(
    small_scenario, build, overrides
):
    scenario = small_scenario(f"build={build}", *overrides)
    diagram = build_diagram(scenario).diagram
    autodiff = diagram.ToAutoDiffXd()
    symbolic = diagram.ToSymbolic()
    names = [s.get_name() for s in diagram.GetSystems()]
    assert [s.get_name() for s in autodiff.GetSystems()] == names
    assert [s.get_name() for s in symbolic.GetSystems()] == names
    context = diagram.CreateDefaultContext()
    context.SetTime(0.3)
    # Away from rest, so that every term of the law is non-zero.
    x = _state(context)
    context.SetContinuousState(x + 0.01 * np.sin(np.arange(x.size)))
    ad_context = autodiff.CreateDefaultContext()
    ad_context.SetTimeStateAndParametersFrom(context)
    if scenario.controller.mode == "continuous":
        expected = diagram.EvalTimeDerivatives(context).CopyToVector()
        got = _values(autodiff.EvalTimeDerivatives(ad_context).CopyToVector())
    else:
        update = diagram.EvalUniquePeriodicDiscreteUpdate(context)
        ad_update = autodiff.EvalUniquePeriodicDiscreteUpdate(ad_context)
        expected = update.get_vector().CopyToVector()
        got = _values(ad_update.get_vector().CopyToVector())
    finite = np.isfinite(expected)  # the hold's "never received": inf
    np.testing.assert_array_equal(np.isfinite(got), finite)
    scale = np.abs(expected[finite]).max()
    np.testing.assert_allclose(
        got[finite], expected[finite], rtol=0, atol=1e-13 * scale
    )


def test_a_batch_and_its_guard_convert_to_autodiff(small_scenario):
    """Two copies, the first far off: both types freeze it and zero its
    plant's derivatives alone."""
    built = build_diagram(small_scenario("build=fleet"), copies=2)
    diagram, autodiff = built.diagram, built.diagram.ToAutoDiffXd()
    context = diagram.CreateDefaultContext()
    # Moving (a nonzero derivative), and the first copy far off.
    x = _state(context) + 0.01 * np.sin(np.arange(context.num_continuous_states()))
    x[: x.size // 2] += 1e3  # beyond runaway_position_error
    context.SetContinuousState(x)
    ad_context = autodiff.CreateDefaultContext()
    ad_context.SetTimeStateAndParametersFrom(context)
    guard, ad_guard = built.guard, autodiff.GetSubsystemByName("guard")
    guard_context = guard.GetMyMutableContextFromRoot(context)
    ad_guard_context = ad_guard.GetMyMutableContextFromRoot(ad_context)
    update = guard.EvalUniquePeriodicDiscreteUpdate(guard_context)
    ad_update = ad_guard.EvalUniquePeriodicDiscreteUpdate(ad_guard_context)
    for k in range(update.num_groups()):
        np.testing.assert_array_equal(
            _values(ad_update.get_vector(k).CopyToVector()),
            update.get_vector(k).CopyToVector(),
        )
    guard_context.get_mutable_discrete_state().SetFrom(update)
    np.testing.assert_array_equal(guard.frozen_times(guard_context), [0.0, np.inf])
    ad_context.SetTimeStateAndParametersFrom(context)
    xdot = diagram.EvalTimeDerivatives(context).CopyToVector()
    ad_xdot = _values(autodiff.EvalTimeDerivatives(ad_context).CopyToVector())
    np.testing.assert_array_equal(ad_xdot, xdot)
    half = xdot.size // 2
    assert not xdot[:half].any() and xdot[half:].any()


@pytest.mark.parametrize("build", BUILDS)
def test_an_autodiff_simulation_agrees_with_the_double_one(small_scenario, build):
    """Sampled, RK2 with fixed steps of h in both: the same steps."""
    scenario = small_scenario(f"build={build}", "duration=0.1")
    h = scenario.controller.period
    diagram = build_diagram(scenario).diagram
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    simulator.AdvanceTo(0.1)
    autodiff = diagram.ToAutoDiffXd()
    ad_simulator = Simulator_[AutoDiffXd](autodiff)
    ad_context = ad_simulator.get_mutable_context()
    ad_context.SetTimeStateAndParametersFrom(diagram.CreateDefaultContext())
    integrator = ResetIntegratorFromFlags(ad_simulator, "runge_kutta2", AutoDiffXd(h))
    integrator.set_fixed_step_mode(True)
    assert scenario.simulator_config.integration_scheme == "runge_kutta2"
    assert not scenario.simulator_config.use_error_control
    assert scenario.simulator_config.max_step_size == h
    ad_simulator.AdvanceTo(0.1)
    expected = _state(simulator.get_context())
    got = _values(_state(ad_context))
    assert np.abs(expected).max() > 1.0
    np.testing.assert_allclose(
        got, expected, rtol=0, atol=1e-12 * np.abs(expected).max()
    )


@pytest.mark.parametrize("build", BUILDS)
def test_autodiff_derivatives_match_finite_differences(small_scenario, build):
    scenario = small_scenario(f"build={build}", "controller.mode=continuous")
    diagram = build_diagram(scenario, log=False).diagram
    context = diagram.CreateDefaultContext()
    context.SetTime(0.2)
    x0 = _state(context) + 0.01 * np.cos(np.arange(diagram.num_continuous_states()))
    context.SetContinuousState(x0)
    A = Linearize(diagram, context, equilibrium_check_tolerance=np.inf).A()
    step = 1e-6
    J = np.empty_like(A)
    for k in range(x0.size):
        rates = []
        for sign in (1.0, -1.0):
            x = x0.copy()
            x[k] += sign * step
            context.SetContinuousState(x)
            rates.append(diagram.EvalTimeDerivatives(context).CopyToVector())
        J[:, k] = (rates[0] - rates[1]) / (2.0 * step)
    assert np.abs(A).max() > 10.0
    np.testing.assert_allclose(A, J, rtol=0, atol=1e-5 * np.abs(A).max())


def _owners(built, context):
    """Returns the indices of the root state vector that hold the robots'
    positions and velocities, and the synchronous integrals w."""
    x0 = _state(context)
    translation, integrals = [], []
    syncs = (
        [built.diagram.GetSubsystemByName("sync_controller")]
        if built.build == "fleet"
        else [r.GetSubsystemByName("sync_controller") for r in built.robots]
    )
    for k in range(x0.size):
        probe = context.Clone()
        x = x0.copy()
        x[k] += 1.0
        probe.SetContinuousState(x)
        for plant in built.plants:
            moved = _state(plant.GetMyContextFromRoot(probe)) - _state(
                plant.GetMyContextFromRoot(context)
            )
            if np.any(moved) and np.argmax(moved != 0) % layout.STATE_SIZE in (
                0,
                1,
                3,
                4,
            ):
                translation.append(k)
        for sync in syncs:
            moved = _state(sync.GetMyContextFromRoot(probe)) - _state(
                sync.GetMyContextFromRoot(context)
            )
            if np.any(moved[: 2 * built.count if built.build == "fleet" else 2]):
                integrals.append(k)
    return translation, integrals


@pytest.mark.parametrize("build", BUILDS)
def test_the_linearized_loop_at_a_static_formation_is_stable(small_scenario, build):
    """At rest at a formation that does not move (continuous mode), the
    linearized translational errors and integrals (q, q', w) decay except
    for the two modes the ring conserves (sum_i w_i, as sum_i s_i = 0);
    the mass estimates (no adaptation) and the headings (inside the dead
    band) are neutral: all 3n other eigenvalues are 0."""
    n = 4
    scenario = small_scenario(
        f"build={build}", "controller.mode=continuous", "formation.m={initial: 1.0}"
    )
    built = build_diagram(scenario, log=False)
    context = built.diagram.CreateDefaultContext()
    A = Linearize(built.diagram, context, equilibrium_check_tolerance=1e-9).A()
    eigenvalues = np.linalg.eigvals(A)
    assert eigenvalues.real.max() < 1e-9
    translation, integrals = _owners(built, context)
    assert len(translation) == 4 * n and len(integrals) == 2 * n
    block = np.ix_(translation + integrals, translation + integrals)
    modes = np.sort(np.linalg.eigvals(A[block]).real)
    np.testing.assert_allclose(modes[-2:], 0.0, atol=1e-9)
    assert modes[-3] < -1.0, modes
    assert np.sum(np.abs(eigenvalues) < 1e-9) == 2 + 3 * n


def test_both_builds_linearize_to_the_same_eigenvalues(small_scenario):
    spectra = []
    for build in BUILDS:
        scenario = small_scenario(
            f"build={build}", "controller.mode=continuous", "formation.m={initial: 1.0}"
        )
        diagram = build_diagram(scenario, log=False).diagram
        A = Linearize(diagram, diagram.CreateDefaultContext()).A()
        spectra.append(np.sort_complex(np.round(np.linalg.eigvals(A), 8)))
    np.testing.assert_allclose(spectra[0], spectra[1], atol=1e-6)


def test_the_synchronous_force_is_an_expression_of_its_inputs(small_scenario):
    """Robot 0's force (eq. 12) as a symbolic Expression of its ports,
    evaluated at numbers, is the double system's force there."""
    scenario = small_scenario("build=per_robot", "controller.mode=continuous")
    built = build_diagram(scenario)
    sync = built.robots[0].GetSubsystemByName("sync_controller")
    symbolic = sync.ToSymbolic()
    context = symbolic.CreateDefaultContext()
    double_context = sync.CreateDefaultContext()
    rng = np.random.default_rng(3)
    environment = {}
    for k in range(sync.num_input_ports()):
        port = symbolic.get_input_port(k)
        variables = MakeVectorVariable(port.size(), port.get_name())
        port.FixValue(context, np.array([Expression(v) for v in variables]))
        values = rng.uniform(-1.0, 1.0, port.size())
        if port.get_name().endswith("reference") or "reference_" in port.get_name():
            values[layout.ACTIVE] = values[layout.ACTUATOR_GAIN] = 1.0
        sync.get_input_port(k).FixValue(double_context, values)
        environment.update(zip(variables, values, strict=True))
    force = symbolic.get_force_output_port().Eval(context)
    expected = sync.get_force_output_port().Eval(double_context)
    got = [f.Evaluate(environment) for f in force]
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    assert force[0].GetVariables().size() > 20


@pytest.mark.parametrize("build", BUILDS)
def test_a_cloned_diagram_and_two_contexts_give_identical_runs(small_scenario, build):
    scenario = small_scenario(
        f"build={build}",
        "duration=0.3",
        "measurement.position_noise=0.002",
        "network.delay_steps=1",
    )
    built = build_diagram(scenario)
    clone = built.diagram.Clone()
    start = _state(built.diagram.CreateDefaultContext())
    # Cloned and converted copies start where the original does.
    np.testing.assert_array_equal(_state(clone.CreateDefaultContext()), start)
    autodiff = built.diagram.ToAutoDiffXd().CreateDefaultContext()
    np.testing.assert_array_equal(_values(_state(autodiff)), start)
    simulators = [Simulator(built.diagram), Simulator(built.diagram), Simulator(clone)]
    for simulator in simulators:
        ApplySimulatorConfig(scenario.simulator_config, simulator)
    # Interleaved, so that each Context's memos must hold their own.
    for t in np.linspace(0.01, 0.3, 30):
        for simulator in simulators:
            simulator.AdvanceTo(t)
    memos = [
        system._memo.Eval(system.GetMyContextFromRoot(s.get_context()))
        for system in (built.planner, built.diagram.GetSubsystemByName("sensors"))
        for s in simulators[:2]
    ]
    assert memos[0] is not memos[1] and memos[2] is not memos[3]
    states = [_state(s.get_context()) for s in simulators]
    assert np.abs(states[0] - _state(built.diagram.CreateDefaultContext())).max() > 1e-3
    for other in states[1:]:
        np.testing.assert_array_equal(other, states[0])
