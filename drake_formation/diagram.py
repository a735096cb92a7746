"""Wires each robot's sub-Diagram into the ring with the planner."""

import dataclasses

from pydrake.systems.framework import Diagram, DiagramBuilder, TriggerType
from pydrake.systems.primitives import Multiplexer, VectorLogSink

from drake_formation import law
from drake_formation.formation import SuperellipseFormation
from drake_formation.systems import layout
from drake_formation.systems.controllers import HeadingController, SyncController
from drake_formation.systems.planner import Abandonment, Fault, FormationPlanner
from drake_formation.systems.plant import (
    DifferentialDrivePlant,
    PointMassPlant,
    WheelTorqueMap,
)

# What each robot's ``telemetry`` output carries, in order, with sizes.
TELEMETRY_FIELDS = (
    ("state", layout.STATE_SIZE),
    ("applied_wrench", layout.WRENCH_SIZE),
    ("integral", 2),
    ("mass_estimate", 2),
)
TELEMETRY_SIZE = sum(size for _, size in TELEMETRY_FIELDS)


def _slices(fields):
    out, start = {}, 0
    for name, size in fields:
        out[name] = slice(start, start + size)
        start += size
    return out


TELEMETRY_SLICES = _slices(TELEMETRY_FIELDS)

ROBOT_INPUTS = (
    "reference",
    "neighbor_reference_prev",
    "neighbor_reference_next",
    "neighbor_state_prev",
    "neighbor_state_next",
)


def make_formation(scenario) -> SuperellipseFormation:
    """Returns the scenario's superellipse formation (angles in radians)."""
    f = scenario.formation
    return SuperellipseFormation(
        a=f.a,
        b=f.b,
        m=f.m,
        phases=scenario.phase_schedules_rad(),
        center_x=f.center_x,
        center_y=f.center_y,
        coupling=f.coupling,
    )


def make_robot(scenario, i: int) -> Diagram:
    """Returns robot i's Diagram ``robot_<i>``: plant and its two controllers.

    Exported inputs: ``reference``, ``neighbor_reference_prev``,
    ``neighbor_reference_next``, ``neighbor_state_prev``,
    ``neighbor_state_next``. Exported outputs: ``state`` and ``telemetry``
    (state, applied wrench, integral, mass estimate; see TELEMETRY_FIELDS).
    """
    robots, ctrl = scenario.robots, scenario.controller
    mass = scenario.masses()[i]
    inertia = scenario.rotational_inertias()[i]
    links = law.ring_links(robots.count, ctrl.topology)
    builder = DiagramBuilder()
    sync = builder.AddNamedSystem(
        "sync_controller",
        SyncController(
            mode=ctrl.mode,
            period=ctrl.period,
            link_next=links[i],
            link_prev=links[i - 1],
            beta=ctrl.beta,
            Lambda=ctrl.Lambda,
            K_eps=ctrl.K_eps,
            K_r=scenario.K_r_values()[i],
            adaptation_gain=ctrl.adaptation_gain,
            initial_mass_estimate=scenario.initial_mass_estimates()[i],
        ),
    )
    heading = builder.AddNamedSystem(
        "heading_controller",
        HeadingController(
            mode=ctrl.mode,
            period=ctrl.period,
            rotational_inertia=inertia,
            k_p=ctrl.k_p,
            k_v=ctrl.k_v,
            deadband=ctrl.heading_deadband,
        ),
    )
    if robots.drive == "differential_drive":
        geometry = dict(
            wheel_radius=robots.wheel_radius, half_wheel_base=robots.half_wheel_base
        )
        plant = builder.AddNamedSystem(
            "plant",
            DifferentialDrivePlant(mass=mass, rotational_inertia=inertia, **geometry),
        )
        wheels = builder.AddNamedSystem("wheel_torque_map", WheelTorqueMap(**geometry))
        builder.Connect(sync.get_force_output_port(), wheels.get_force_input_port())
        builder.Connect(
            heading.get_heading_torque_output_port(),
            wheels.get_heading_torque_input_port(),
        )
        builder.Connect(plant.get_state_output_port(), wheels.get_state_input_port())
        builder.Connect(
            wheels.get_wheel_torques_output_port(), plant.get_wheel_torques_input_port()
        )
    else:
        plant = builder.AddNamedSystem(
            "plant", PointMassPlant(mass=mass, rotational_inertia=inertia)
        )
        builder.Connect(sync.get_force_output_port(), plant.get_force_input_port())
        builder.Connect(
            heading.get_heading_torque_output_port(),
            plant.get_heading_torque_input_port(),
        )
    state = plant.get_state_output_port()
    builder.Connect(state, sync.get_state_input_port())
    builder.Connect(state, heading.get_state_input_port())
    builder.Connect(sync.get_force_output_port(), heading.get_force_input_port())
    builder.Connect(
        sync.get_mass_estimate_output_port(), heading.get_mass_estimate_input_port()
    )

    reference = builder.ExportInput(sync.get_reference_input_port(), "reference")
    builder.ConnectInput(reference, heading.get_reference_input_port())
    builder.ExportInput(
        sync.get_neighbor_reference_prev_input_port(), "neighbor_reference_prev"
    )
    builder.ExportInput(
        sync.get_neighbor_reference_next_input_port(), "neighbor_reference_next"
    )
    builder.ExportInput(
        sync.get_neighbor_state_prev_input_port(), "neighbor_state_prev"
    )
    builder.ExportInput(
        sync.get_neighbor_state_next_input_port(), "neighbor_state_next"
    )
    builder.ExportOutput(state, "state")

    telemetry = builder.AddNamedSystem(
        "telemetry", Multiplexer([size for _, size in TELEMETRY_FIELDS])
    )
    for k, port in enumerate(
        (
            state,
            plant.get_applied_wrench_output_port(),
            sync.get_integral_output_port(),
            sync.get_mass_estimate_output_port(),
        )
    ):
        builder.Connect(port, telemetry.get_input_port(k))
    builder.ExportOutput(telemetry.get_output_port(0), "telemetry")
    diagram = builder.Build()
    diagram.set_name(f"robot_{i}")
    return diagram


@dataclasses.dataclass
class FormationDiagram:
    """The built closed loop and the handles a simulation needs."""

    diagram: Diagram
    planner: FormationPlanner
    robots: list
    logger: VectorLogSink | None


def build_diagram(scenario, *, log: bool = True) -> FormationDiagram:
    """Builds the closed loop of a scenario as one Diagram.

    Robots are sub-Diagrams ``robot_<i>``; robot i's synchronous controller
    reads robots i-1 and i+1 (modulo n; an open chain still wires them and
    zeroes the missing link in the law) and the planner's references of all
    three. With ``log``, every robot's telemetry goes through one Multiplexer
    into a ``logger`` that publishes only when forced (the simulation forces
    it at each log time, after the updates due then).
    """
    n = scenario.robots.count
    builder = DiagramBuilder()
    planner = builder.AddNamedSystem(
        "planner",
        FormationPlanner(
            formation=make_formation(scenario),
            faults=[
                Fault(f.robot, f.time, f.actuator_gain) for f in scenario.planner.faults
            ],
            abandon=[Abandonment(a.robot, a.time) for a in scenario.planner.abandon],
        ),
    )
    robots = [builder.AddSystem(make_robot(scenario, i)) for i in range(n)]
    for i, robot in enumerate(robots):
        prev, next_ = (i - 1) % n, (i + 1) % n
        builder.Connect(
            planner.get_reference_output_port(i), robot.GetInputPort("reference")
        )
        builder.Connect(
            planner.get_reference_output_port(prev),
            robot.GetInputPort("neighbor_reference_prev"),
        )
        builder.Connect(
            planner.get_reference_output_port(next_),
            robot.GetInputPort("neighbor_reference_next"),
        )
        builder.Connect(
            robots[prev].GetOutputPort("state"),
            robot.GetInputPort("neighbor_state_prev"),
        )
        builder.Connect(
            robots[next_].GetOutputPort("state"),
            robot.GetInputPort("neighbor_state_next"),
        )
    logger = None
    if log:
        mux = builder.AddNamedSystem("telemetry", Multiplexer([TELEMETRY_SIZE] * n))
        for i, robot in enumerate(robots):
            builder.Connect(robot.GetOutputPort("telemetry"), mux.get_input_port(i))
        logger = builder.AddNamedSystem(
            "logger", VectorLogSink(TELEMETRY_SIZE * n, {TriggerType.kForced})
        )
        builder.Connect(mux.get_output_port(0), logger.get_input_port())
    diagram = builder.Build()
    diagram.set_name("formation")
    return FormationDiagram(diagram, planner, robots, logger)
