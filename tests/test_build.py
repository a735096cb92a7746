"""Tests of drake_formation.build: names, ring wiring, the open chain.

Wiring is read through the Diagram API (``connection_map``,
``GetInputPortLocators``, ``get_output_port_locator``, ``AreConnected``),
never from the Graphviz text.
"""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_formation.build import ROBOT_INPUTS, build_diagram
from drake_formation.closed_loop import TELEMETRY_SIZE
from drake_formation.model import graphs, law
from drake_formation.model.formation import make_formation
from drake_formation.scenario import load_scenario
from drake_formation.systems import layout
from drake_formation.systems.controllers import SyncController
from drake_formation.systems.heading_controller import HeadingController
from drake_formation.systems.planner import FormationPlanner
from drake_formation.systems.plant import (
    DifferentialDrivePlant,
    PointMassPlant,
)
from drake_formation.systems.sensors import NOISE_SIZE
from drake_formation.systems.wheels import WheelTorqueMap

# Forces of O(10^2) N computed by the same NumPy law in two arrangements.
ATOL = 1e-9


def _scenario(count, *overrides):
    """paper_sync with ``count`` robots of 1 kg. For 3 robots the angles are
    20, 140, 260 deg: the default 360 (i + 0.5) / 3 puts robot 1 at 180 deg,
    on an axis, where the inverse_shape coupling is singular."""
    extra = ["formation.phase_deg=[20, 140, 260]"] if count == 3 else []
    return load_scenario(
        name="paper_sync",
        overrides=[
            f"robots.count={count}",
            "robots.mass=1.0",
            "build=per_robot",
            *extra,
            *overrides,
        ],
    )


def _connections(diagram):
    """{(input system, input port): (output system, output port)} by name."""
    result = {}
    for (in_system, in_index), (
        out_system,
        out_index,
    ) in diagram.connection_map().items():
        key = (in_system.get_name(), in_system.get_input_port(in_index).get_name())
        value = (
            out_system.get_name(),
            out_system.get_output_port(out_index).get_name(),
        )
        result[key] = value
    return result


def _ring_connections(n):
    """The connections of the closed loop a ring (or chain) must have."""
    expected = {}
    for i in range(n):
        prev, next_ = (i - 1) % n, (i + 1) % n
        robot = f"robot_{i}"
        expected[(robot, "reference")] = ("planner", f"reference_{i}")
        expected[(robot, "neighbor_reference_prev")] = ("planner", f"reference_{prev}")
        expected[(robot, "neighbor_reference_next")] = (
            "planner",
            f"reference_{next_}",
        )
        expected[(robot, "neighbor_state_prev")] = (f"robot_{prev}", "state")
        expected[(robot, "neighbor_state_next")] = (f"robot_{next_}", "state")
        expected[(robot, "measurement_noise")] = ("sensors", f"noise_{i}")
        expected[(robot, "external_force")] = ("no_external_force", "y0")
        expected[("telemetry", f"u{i}")] = (robot, "telemetry")
    expected[("logger", "data")] = ("telemetry", "y0")
    return expected


def _set_states(built):
    """Returns a root context with every robot near its desired state."""
    context = built.diagram.CreateDefaultContext()
    refs = built.planner.fleet_reference(0.0)
    n = len(built.robots)
    rng = np.random.default_rng(7)
    x = np.zeros((n, layout.STATE_SIZE))
    x[:, layout.POSITION] = refs[:, layout.Q_DESIRED] + rng.normal(0, 0.05, (n, 2))
    x[:, layout.HEADING] = rng.uniform(-np.pi, np.pi, n)
    x[:, layout.VELOCITY] = refs[:, layout.V_DESIRED] + rng.normal(0, 0.1, (n, 2))
    for robot, state in zip(built.robots, x, strict=True):
        plant = robot.GetSubsystemByName("plant")
        plant.GetMyMutableContextFromRoot(context).SetContinuousState(state)
    return context, x, refs


def _force(built, context, i):
    """Robot i's commanded force from this context on (either mode)."""
    sync = built.robots[i].GetSubsystemByName("sync_controller")
    sync_context = sync.GetMyContextFromRoot(context)
    if sync.GetUniquePeriodicDiscreteUpdateAttribute() is None:
        return sync.get_force_output_port().Eval(sync_context)
    update = sync.EvalUniquePeriodicDiscreteUpdate(sync_context)
    return update.get_vector(0).CopyToVector()


@pytest.mark.parametrize("count", [3, 20])
def test_subsystem_names(count):
    built = build_diagram(_scenario(count))
    names = [system.get_name() for system in built.diagram.GetSystems()]
    robots = [f"robot_{i}" for i in range(count)]
    assert sorted(names) == sorted(
        ["planner", "sensors", *robots, "telemetry", "logger", "no_external_force"]
    )
    assert [robot.get_name() for robot in built.robots] == robots
    assert isinstance(built.planner, FormationPlanner)
    assert built.diagram.GetSubsystemByName("planner") is built.planner
    assert built.diagram.GetSubsystemByName("logger") is built.logger
    assert built.logger.get_input_port().size() == count * TELEMETRY_SIZE


def test_per_robot_paper_sync_has_twenty_robots():
    built = build_diagram(
        load_scenario(name="paper_sync", overrides=["build=per_robot"])
    )
    assert len(built.robots) == 20
    assert built.planner.num_output_ports() == 21  # reference_i and fleet_reference


def test_the_default_build_is_the_fleet():
    built = build_diagram(load_scenario(name="paper_sync"))
    assert built.build == "fleet"
    assert list(built.robots) == []
    names = {system.get_name() for system in built.diagram.GetSystems()}
    assert "sync_controller" in names


def test_no_logger_without_log():
    built = build_diagram(_scenario(3), log=False)
    names = {system.get_name() for system in built.diagram.GetSystems()}
    assert names == {
        "planner",
        "sensors",
        "robot_0",
        "robot_1",
        "robot_2",
        "no_external_force",
    }
    assert built.logger is None


def test_a_state_log_holds_the_fleet_state_alone():
    scenario = _scenario(3, "build=fleet", "duration=0.02")
    built = build_diagram(scenario, log="state")
    assert built.logged == "state"
    assert built.logger.get_input_port().size() == 3 * layout.STATE_SIZE
    simulator = Simulator(built.diagram)
    simulator.AdvanceTo(scenario.duration)
    data = built.logger.FindLog(simulator.get_context()).data().T
    state = simulator.get_context().get_continuous_state_vector().CopyToVector()
    np.testing.assert_array_equal(
        built.telemetry_field(data, "state")[-1].ravel(), state
    )
    np.testing.assert_array_equal(
        built.positions(data), built.telemetry_field(data, "state")[:, :, 0:2]
    )
    with pytest.raises(ValueError, match="the logger logs the state alone, not force"):
        built.telemetry_field(data, "force_command")
    with pytest.raises(ValueError, match="log='state' needs build=fleet"):
        build_diagram(_scenario(3, "build=per_robot"), log="state")
    with pytest.raises(
        ValueError, match="log must be True, False, 'state' or 'positions', got 'x'"
    ):
        build_diagram(scenario, log="x")


def test_a_positions_log_holds_the_fleet_positions_alone():
    scenario = _scenario(3, "build=fleet", "duration=0.02")
    built = build_diagram(scenario, log="positions")
    assert built.logged == "positions"
    assert built.logger.get_input_port().size() == 3 * 2
    simulator = Simulator(built.diagram)
    simulator.AdvanceTo(scenario.duration)
    data = built.logger.FindLog(simulator.get_context()).data().T
    state = simulator.get_context().get_continuous_state_vector().CopyToVector()
    np.testing.assert_array_equal(
        built.positions(data)[-1], state.reshape(3, 6)[:, layout.POSITION]
    )
    np.testing.assert_array_equal(built.positions(data, [0]), built.positions(data)[:1])
    with pytest.raises(ValueError, match="logs the positions alone, not state"):
        built.telemetry_field(data, "state")
    with pytest.raises(ValueError, match="log='positions' needs build=fleet"):
        build_diagram(_scenario(3, "build=per_robot"), log="positions")
    # The other logs give the same positions.
    full = build_diagram(scenario)
    simulator = Simulator(full.diagram)
    simulator.AdvanceTo(scenario.duration)
    np.testing.assert_array_equal(
        full.positions(full.logger.FindLog(simulator.get_context()).data().T),
        built.positions(data),
    )


@pytest.mark.parametrize(
    "drive, plant_type",
    [("point_mass", PointMassPlant), ("differential_drive", DifferentialDrivePlant)],
)
def test_robot_subdiagram(drive, plant_type):
    built = build_diagram(_scenario(3, f"robots.drive={drive}"))
    for i, robot in enumerate(built.robots):
        names = {system.get_name() for system in robot.GetSystems()}
        expected = {"plant", "sync_controller", "heading_controller", "telemetry"}
        if drive == "differential_drive":
            expected.add("wheel_torque_map")
            assert isinstance(
                robot.GetSubsystemByName("wheel_torque_map"), WheelTorqueMap
            )
        assert names == expected, i
        assert isinstance(robot.GetSubsystemByName("plant"), plant_type)
        assert isinstance(robot.GetSubsystemByName("sync_controller"), SyncController)
        assert isinstance(
            robot.GetSubsystemByName("heading_controller"), HeadingController
        )
        inputs = [
            robot.get_input_port(k).get_name() for k in range(robot.num_input_ports())
        ]
        assert inputs == list(ROBOT_INPUTS)
        for name in ROBOT_INPUTS:
            size = (
                2
                if name == "external_force"
                else NOISE_SIZE
                if name == "measurement_noise"
                else layout.STATE_SIZE
                if "state" in name
                else layout.REFERENCE_SIZE
            )
            assert robot.GetInputPort(name).size() == size, name
        outputs = [
            robot.get_output_port(k).get_name() for k in range(robot.num_output_ports())
        ]
        assert outputs == ["state", "telemetry"]
        assert robot.GetOutputPort("state").size() == layout.STATE_SIZE
        assert robot.GetOutputPort("telemetry").size() == TELEMETRY_SIZE


@pytest.mark.parametrize("drive", ["point_mass", "differential_drive"])
def test_robot_internal_wiring(drive):
    robot = build_diagram(_scenario(3, f"robots.drive={drive}")).robots[1]
    connections = _connections(robot)
    expected = {
        ("sync_controller", "state"): ("plant", "state"),
        ("heading_controller", "state"): ("plant", "state"),
        ("heading_controller", "force"): ("sync_controller", "force"),
        ("heading_controller", "mass_estimate"): ("sync_controller", "mass_estimate"),
        ("heading_controller", "reference_velocity"): (
            "sync_controller",
            "reference_velocity",
        ),
        ("telemetry", "u0"): ("plant", "state"),
        ("telemetry", "u1"): ("sync_controller", "force"),
        ("telemetry", "u2"): ("heading_controller", "heading_torque"),
        ("telemetry", "u3"): ("sync_controller", "integral"),
        ("telemetry", "u4"): ("sync_controller", "mass_estimate"),
        ("telemetry", "u5"): ("sync_controller", "reference_velocity"),
        ("telemetry", "u6"): ("sync_controller", "sync_error"),
    }
    if drive == "differential_drive":
        expected |= {
            ("wheel_torque_map", "force"): ("sync_controller", "force"),
            ("wheel_torque_map", "heading_torque"): (
                "heading_controller",
                "heading_torque",
            ),
            ("wheel_torque_map", "state"): ("plant", "state"),
            ("plant", "wheel_torques"): ("wheel_torque_map", "wheel_torques"),
        }
    else:
        expected |= {
            ("plant", "force"): ("sync_controller", "force"),
            ("plant", "heading_torque"): ("heading_controller", "heading_torque"),
        }
    assert connections == expected

    def exported(name):
        locators = robot.GetInputPortLocators(robot.GetInputPort(name).get_index())
        return sorted(
            (system.get_name(), system.get_input_port(index).get_name())
            for system, index in locators
        )

    assert exported("reference") == [
        ("heading_controller", "reference"),
        ("sync_controller", "reference"),
    ]
    for name in ROBOT_INPUTS[1:-2]:
        assert exported(name) == [("sync_controller", name)]
    assert exported("external_force") == [("plant", "external_force")]
    assert exported("measurement_noise") == [
        ("heading_controller", "measurement_noise"),
        ("sync_controller", "measurement_noise"),
    ]
    for name, source in (
        ("state", ("plant", "state")),
        ("telemetry", ("telemetry", "y0")),
    ):
        system, index = robot.get_output_port_locator(
            robot.GetOutputPort(name).get_index()
        )
        assert (system.get_name(), system.get_output_port(index).get_name()) == source


@pytest.mark.parametrize("topology", ["ring", "chain"])
@pytest.mark.parametrize("count", [3, 20])
def test_ring_wiring(count, topology):
    """Robot i reads robots i-1 and i+1 mod n and references i, i-1, i+1; an
    open chain is wired the same way (its law zeroes the missing link)."""
    built = build_diagram(_scenario(count, f"controller.topology={topology}"))
    assert _connections(built.diagram) == _ring_connections(count)
    diagram, robots = built.diagram, built.robots
    for i in range(count):
        prev, next_ = robots[(i - 1) % count], robots[(i + 1) % count]
        assert diagram.AreConnected(
            prev.GetOutputPort("state"), robots[i].GetInputPort("neighbor_state_prev")
        )
        assert diagram.AreConnected(
            next_.GetOutputPort("state"), robots[i].GetInputPort("neighbor_state_next")
        )
        assert not diagram.AreConnected(
            next_.GetOutputPort("state"), robots[i].GetInputPort("neighbor_state_prev")
        )


@pytest.mark.parametrize("mode", ["continuous", "sampled"])
@pytest.mark.parametrize("topology", ["ring", "chain"])
def test_forces_match_the_fleet_law(topology, mode):
    """Every robot's force in the Diagram equals law.fleet_synchronous_control
    on the same states: the neighbours' data reaches the right robots."""
    scenario = _scenario(
        4, f"controller.topology={topology}", f"controller.mode={mode}"
    )
    built = build_diagram(scenario)
    context, x, refs = _set_states(built)
    r = make_formation(scenario.formation, scenario.robots.count).reference(0.0)
    n = len(built.robots)
    terms = law.fleet_synchronous_control(
        e=r.q_desired - x[:, layout.POSITION],
        e_dot=r.v_desired - x[:, layout.VELOCITY],
        v_desired=r.v_desired,
        a_desired=r.a_desired,
        v=x[:, layout.VELOCITY],
        c=r.c,
        c_dot=r.c_dot,
        c_ddot=r.c_ddot,
        w=np.zeros((n, 2)),
        mass_estimate=np.ones((n, 2)),
        active=refs[:, layout.ACTIVE],
        graph=graphs.neighbor_graph(n, topology),
        beta=scenario.controller.beta,
        Lambda=scenario.controller.Lambda,
        K_eps=scenario.controller.K_eps,
        K_r=scenario.K_r_values(),
        adaptation_gain=scenario.controller.adaptation_gain,
    )
    forces = np.array([_force(built, context, i) for i in range(n)])
    np.testing.assert_allclose(forces, terms.force, atol=ATOL)


def _perturb(built, context, i):
    plant = built.robots[i].GetSubsystemByName("plant")
    plant_context = plant.GetMyMutableContextFromRoot(context)
    x = plant_context.get_continuous_state_vector().CopyToVector()
    plant_context.SetContinuousState(x + np.array([0.3, -0.2, 0.5, 0.4, 0.1, -0.2]))


@pytest.mark.parametrize("mode", ["continuous", "sampled"])
@pytest.mark.parametrize("count", [3, 20])
def test_chain_cuts_the_link_between_the_last_and_the_first_robot(count, mode):
    """In an open chain robot n-1's force does not depend on robot 0's state
    (link_next = 0), nor robot 0's on robot n-1's (link_prev = 0); in a ring
    both do, and in the chain robot 1 still depends on robot 0."""
    last = count - 1

    def forces_after_moving(topology, moved):
        built = build_diagram(
            _scenario(
                count, f"controller.topology={topology}", f"controller.mode={mode}"
            )
        )
        context, _, _ = _set_states(built)
        before = [_force(built, context, i) for i in (0, 1, last)]
        _perturb(built, context, moved)
        after = [_force(built, context, i) for i in (0, 1, last)]
        return dict(zip((0, 1, last), zip(before, after, strict=True), strict=True))

    chain = forces_after_moving("chain", 0)
    np.testing.assert_allclose(chain[last][1], chain[last][0], atol=ATOL)
    assert np.max(np.abs(chain[1][1] - chain[1][0])) > 1.0
    chain = forces_after_moving("chain", last)
    np.testing.assert_allclose(chain[0][1], chain[0][0], atol=ATOL)

    ring = forces_after_moving("ring", 0)
    assert np.max(np.abs(ring[last][1] - ring[last][0])) > 1.0
    ring = forces_after_moving("ring", last)
    assert np.max(np.abs(ring[0][1] - ring[0][0])) > 1.0


@pytest.mark.parametrize("mode", ["continuous", "sampled"])
def test_differential_drive_diagram_simulates(mode):
    """The differential-drive closed loop builds and a short run moves it."""
    built = build_diagram(
        _scenario(
            3,
            "robots.drive=differential_drive",
            f"controller.mode={mode}",
        )
    )
    context, x0, _ = _set_states(built)
    simulator = Simulator(built.diagram, context)
    simulator.get_mutable_integrator().set_maximum_step_size(0.005)
    simulator.AdvanceTo(0.02)
    for i, robot in enumerate(built.robots):
        x = robot.GetOutputPort("state").Eval(robot.GetMyContextFromRoot(context))
        assert np.all(np.isfinite(x)), i
        assert np.max(np.abs(x - x0[i])) > 1e-4, i
        telemetry = robot.GetOutputPort("telemetry").Eval(
            robot.GetMyContextFromRoot(context)
        )
        np.testing.assert_allclose(telemetry[: layout.STATE_SIZE], x, atol=0.0)


def test_fleet_plant_accelerations_hold_over_an_integration_step():
    # A point mass's accelerations depend on its inputs only, which change
    # at the control updates: the integrator's stages (new times, new
    # states) must reuse them. The zero external force used to depend on
    # time (a ConstantVectorSource), which recomputed them at every stage.
    built = build_diagram(load_scenario(name="paper_study"), copies=2)
    context = built.diagram.CreateDefaultContext()
    zero = built.diagram.GetSubsystemByName("no_external_force")
    zero_context = zero.GetMyContextFromRoot(context)
    zero.get_output_port().Eval(zero_context)
    plant = built.plants[0]
    plant_context = plant.GetMyContextFromRoot(context)
    entry = plant._input_accelerations
    before = np.array(entry.Eval(plant_context), copy=True)
    context.SetTime(0.0025)
    x = plant_context.get_continuous_state_vector().CopyToVector()
    plant_context.SetContinuousState(x + 1e-3)
    assert not zero.get_output_port().cache_entry().is_out_of_date(zero_context)
    assert not entry.is_out_of_date(plant_context)
    # A new force invalidates them.
    controller = built.diagram.GetSubsystemByName("sync_controller")
    controller_context = controller.GetMyMutableContextFromRoot(context)
    state = controller_context.get_mutable_discrete_state(0)
    state.SetFromVector(np.ones(state.size()))
    assert entry.is_out_of_date(plant_context)
    assert not np.array_equal(entry.Eval(plant_context), before)
