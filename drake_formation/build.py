"""The closed loop of a scenario, assembled from the pieces of
:mod:`drake_formation.wiring`: per robot (each robot a sub-Diagram
``robot_<i>``, wired into the ring with the planner) or as a fleet (one
system of each kind for all robots, or B copies of them).

:func:`add_formation` adds the closed loop to a user's DiagramBuilder and
returns its handle (:class:`~drake_formation.closed_loop.ClosedLoop`);
:func:`build_diagram` builds it alone, with no external force, as one
Diagram.
"""

import collections
import dataclasses

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import (
    Multiplexer,
)

from drake_formation.closed_loop import (
    ClosedLoop,
    ClosedLoopDiagram,
)
from drake_formation.model import graphs
from drake_formation.numbers import (
    RobotValues,
    initial_state,
    structure_key,
)
from drake_formation.systems import layout
from drake_formation.systems.controllers import SyncController
from drake_formation.systems.guard import BatchGuard
from drake_formation.systems.sensors import noise_size
from drake_formation.wiring import (
    CONTROLLERS,
    NO_EXTERNAL_FORCE,
    add_logger,
    add_mux,
    add_positions,
    add_safety,
    add_shared,
    add_vehicle,
    draws_gains,
    logger_period,
    sync_options,
    telemetry_ports,
    zero_source,
)

ROBOT_INPUTS = (
    "reference",
    "neighbor_reference_prev",
    "neighbor_reference_next",
    "neighbor_state_prev",
    "neighbor_state_next",
    "measurement_noise",
    "external_force",
)


def make_robot(
    i: int,
    scenario,
    *,
    values: RobotValues,
    x0,
    drawn: bool = False,
    drawn_gains: bool = False,
    filtered: bool = False,
    graph=None,
) -> Diagram:
    """Returns robot i's Diagram ``robot_<i>`` of ``scenario``: plant and
    its two controllers.

    ``values`` are robot i's numbers (:meth:`numbers.RobotValues.row`);
    ``x0`` its plant's default state (6,); ``graph`` the robots' graphs.Graph
    (``Scenario.graph``; None: the controller section's topology, without
    a repair).

    Exported inputs: ``reference``, per neighbour slot
    ``neighbor_reference_<name>`` and ``neighbor_state_<name>`` (the ring's
    ``prev`` and ``next``, a graph's neighbour indices; see
    :func:`neighbor_slots`), ``measurement_noise``, with ``drawn`` the
    plant's ``draws`` (systems.uncertainty; with ``drawn_gains`` the
    controllers' too), and ``external_force`` (N, on the plant).
    Exported outputs: ``state`` and ``telemetry`` (state, commands,
    integral, mass estimate; see TELEMETRY_FIELDS). With ``filtered`` the
    synchronous controller's ``force_command`` is exported and the plant's
    ``force`` input too, for a safety filter between them.
    """
    controller = scenario.controller
    if graph is None:
        graph = graphs.neighbor_graph(
            scenario.robots.count, controller.topology, controller.edges
        )
    slots = neighbor_slots(graph, i, controller.topology)
    noise_width = noise_size(graph.neighbor.shape[1])
    builder = DiagramBuilder()
    sync = builder.AddNamedSystem(
        "sync_controller",
        SyncController(
            neighbors=[(name, link, mine) for name, _, link, mine in slots],
            noise_size=noise_width,
            repair=(graph, i) if graph.repair else None,
            **sync_options(scenario, values, x0, robots=[i]),
            drawn_gains=drawn_gains,
            filtered=filtered,
        ),
    )
    plant, heading, _ = add_vehicle(
        builder,
        sync,
        scenario,
        values,
        x0,
        drawn=drawn,
        drawn_gains=drawn_gains,
        filtered=filtered,
        noise_width=noise_width,
    )
    if filtered:
        builder.ExportOutput(sync.get_force_output_port(), "force_command")
        force = builder.ExportInput(plant.get_force_input_port(), "force")
        builder.ConnectInput(force, sync.get_applied_force_input_port())
        builder.ConnectInput(force, heading.get_force_input_port())
    reference = builder.ExportInput(sync.get_reference_input_port(), "reference")
    builder.ConnectInput(reference, heading.get_reference_input_port())
    for kind in ("reference", "state"):
        for name, _, _, _ in slots:
            port = getattr(sync, f"get_neighbor_{kind}_input_port")(name)
            builder.ExportInput(port, port.get_name())
    noise = builder.ExportInput(
        sync.get_measurement_noise_input_port(), "measurement_noise"
    )
    builder.ConnectInput(noise, heading.get_measurement_noise_input_port())
    if drawn:
        draws = builder.ExportInput(plant.get_draws_input_port(), "draws")
        if drawn_gains:
            for system in (sync, heading):
                builder.ConnectInput(draws, system.get_draws_input_port())
    builder.ExportInput(plant.get_external_force_input_port(), "external_force")
    builder.ExportOutput(plant.get_state_output_port(), "state")

    builder.ExportOutput(
        add_mux(builder, telemetry_ports(plant, sync, heading), "telemetry"),
        "telemetry",
    )
    diagram = builder.Build()
    diagram.set_name(f"robot_{i}")
    return diagram


def neighbor_slots(graph, i: int, topology: str) -> list:
    """Robot i's neighbour slots in ``graph`` (graphs.Graph of ``topology``):
    (name, neighbour, link, owned) each, in slot order. A ring's or chain's
    are named ``prev`` and ``next``, a graph's by the neighbour's index."""
    row = graph.row(i)
    names = [str(j) for j, _, _ in row]
    if topology != "graph":
        names[:2] = ("prev", "next")  # then a repair's slots, by index
    return [(name, *slot) for name, slot in zip(names, row, strict=True)]


def build_diagram(
    scenario, *, log: bool | str = True, extend=None, copies: int = 1
) -> ClosedLoopDiagram:
    """Builds the closed loop of a scenario as one Diagram ``formation``:
    :func:`add_formation`, then ``extend(builder, formation)`` if given
    (systems of one's own: a view such as
    ``plots.meshcat_view.meshcat_view``, forces on the robots), then zeros
    (``no_external_force``) into the external force inputs left unconnected.
    The Diagram exports the state outputs (``state_<i>`` per robot, or
    ``state``) and the telemetry outputs (``telemetry_<i>``, or
    ``telemetry``), so it can sit in a user's own Diagram. ``log`` as for
    :func:`add_formation`.

    The diagram's default Context is the scenario's start: the robots at
    :func:`initial_state`, network delays full of the start. So
    ``Simulator(diagram)`` with ``ApplySimulatorConfig(
    scenario.simulator_config, simulator)`` runs what :func:`simulate` runs.
    """
    builder = DiagramBuilder()
    formation = add_formation(builder, scenario, log=log, copies=copies)
    if extend is not None:
        extend(builder, formation)
    free = [
        port
        for port in formation.external_force_inputs
        if not builder.IsConnectedOrExported(port)
    ]
    if free:
        zero = builder.AddNamedSystem(NO_EXTERNAL_FORCE, zero_source(free[0].size()))
        for port in free:
            builder.Connect(zero.get_output_port(), port)
    for kind, ports in (
        ("state", formation.state_outputs),
        ("telemetry", formation.telemetry_outputs),
    ):
        for i, port in enumerate(ports):
            builder.ExportOutput(port, kind if len(ports) == 1 else f"{kind}_{i}")
    diagram = builder.Build()
    diagram.set_name("formation")
    return ClosedLoopDiagram(
        **{f.name: getattr(formation, f.name) for f in dataclasses.fields(formation)},
        diagram=diagram,
    )


def add_formation(
    builder, scenario, *, log: bool | str = True, copies: int = 1, name: str = ""
) -> ClosedLoop:
    """Adds the closed loop of a scenario to ``builder`` and returns its
    systems and ports (:class:`ClosedLoop`); connect its external force
    inputs before building.

    ``scenario.build == "per_robot"``: robots are sub-Diagrams ``robot_<i>``;
    robot i's synchronous controller reads robots i-1 and i+1 (modulo n; an
    open chain still wires them and zeroes the missing link in the law) and
    the planner's references of all three. ``"fleet"``: one ``plant``, one
    ``sync_controller`` and one ``heading_controller`` serve all robots with
    the same law. With ``log``, telemetry goes through a Multiplexer
    ``telemetry`` into a ``logger`` publishing every :func:`logger_period`;
    ``log="state"`` (the fleet build) logs the plant's state alone, a
    third of the telemetry; ``log="positions"`` its positions alone,
    through a Selector ``positions`` (what a Monte Carlo batch measures: a
    third of the state).
    The systems' names (``planner``, ``sensors``, ``robot_<i>``, ``logger``,
    ``guard``, ...) must be free in ``builder``: with ``name``, each is
    ``<name>/<system>`` (``ClosedLoop.name``), so that several formations
    share one builder; a clash raises ValueError.

    ``copies`` > 1 (the fleet build; the Monte Carlo batch) puts B copies
    of the robots side by side in the fleet's systems, each its own ring
    with its own draws (``ClosedLoop.uncertainty``; set their samples with
    ``set_sample_seeds``): vectors hold copy after copy, and ``count`` is
    B n. A BatchGuard ``guard`` (``ClosedLoop.guard``) freezes each copy
    that diverges.
    """
    if copies != 1:
        _check_batch(scenario, copies)
    if not isinstance(name, str) or "/" in name:
        raise ValueError(f"name must be a string without '/', got {name!r}")
    if log not in (True, False, "state", "positions"):
        raise ValueError(
            f"log must be True, False, 'state' or 'positions', got {log!r}"
        )
    if scenario.build != "fleet" and log in ("state", "positions"):
        raise ValueError(f"log={log!r} needs build=fleet")
    before = len(builder.GetSystems())
    if scenario.build == "fleet":
        formation = _add_fleet(builder, scenario, log=log, copies=copies)
    else:
        formation = _add_per_robot(builder, scenario, log=log)
    formation.structure = structure_key(scenario, copies=copies, log=log)
    formation.name = name
    formation.mode = scenario.controller.mode
    formation.period = scenario.controller.period
    _name_systems(builder, builder.GetSystems()[before:], name)
    return formation


def _name_systems(builder, added, name: str) -> None:
    """Prefixes the ``added`` systems' names with ``name/`` (if given);
    raises ValueError if two systems of ``builder`` then share a name
    (Drake would abort the process at Build)."""
    if name:
        for system in added:
            system.set_name(f"{name}/{system.get_name()}")
    names = collections.Counter(system.get_name() for system in builder.GetSystems())
    clash = sorted(n for n, count in names.items() if count > 1)
    if clash:
        raise ValueError(
            f"add_formation: the builder already holds systems named "
            f"{', '.join(clash[:3])}: give each formation its own name="
        )


def _add_per_robot(builder, scenario, *, log: bool) -> ClosedLoop:
    n = scenario.robots.count
    values = RobotValues.of(scenario)
    graph = scenario.graph()
    planner, sensors, delayed, delays, uncertainty = add_shared(
        builder, scenario, graph
    )
    references = planner.fleet_reference(0.0)
    x0 = initial_state(scenario, references)
    drawn = uncertainty is not None
    drawn_gains = drawn and draws_gains(scenario)
    robots = [
        builder.AddSystem(
            make_robot(
                i,
                scenario,
                values=values.row(i),
                x0=x0[i],
                drawn=drawn,
                drawn_gains=drawn_gains,
                filtered=scenario.safety.min_distance > 0,
                graph=graph,
            )
        )
        for i in range(n)
    ]
    if drawn:
        for i, robot in enumerate(robots):
            builder.Connect(
                uncertainty.get_draws_output_port(i), robot.GetInputPort("draws")
            )
    received = [
        delayed(
            robot.GetOutputPort("state"),
            f"delay_{i}",
            x0[i],
            "state",
            uncertainty.get_draws_output_port(i) if drawn else None,
        )
        for i, robot in enumerate(robots)
    ]
    # What robot j's neighbours know of it: its state and reference, late.
    received_reference = [
        delayed(
            planner.get_reference_output_port(i),
            f"reference_delay_{i}",
            references[i],
            "reference",
        )
        for i in range(n)
    ]
    if scenario.planner.detect_position_error > 0:
        states = builder.AddNamedSystem(
            "robot_states", Multiplexer([layout.STATE_SIZE] * n)
        )
        for i, robot in enumerate(robots):
            builder.Connect(robot.GetOutputPort("state"), states.get_input_port(i))
        builder.Connect(
            states.get_output_port(0), planner.get_robot_states_input_port()
        )
    for i, robot in enumerate(robots):
        wires = [("reference", planner.get_reference_output_port(i))]
        for name, j, _, _ in neighbor_slots(graph, i, scenario.controller.topology):
            wires += [
                (f"neighbor_reference_{name}", received_reference[j]),
                (f"neighbor_state_{name}", received[j]),
            ]
        wires.append(("measurement_noise", sensors.get_noise_output_port(i)))
        for port, source in wires:
            builder.Connect(source, robot.GetInputPort(port))
    telemetry = [r.GetOutputPort("telemetry") for r in robots]
    logger = None
    if log:
        logger = add_logger(
            builder,
            add_mux(builder, telemetry, "telemetry"),
            logger_period(scenario.controller, scenario.log_period),
        )
    filter_, safety_logger = add_safety(
        builder,
        scenario,
        planner,
        x0,
        lambda: [
            (
                r.GetOutputPort("state"),
                r.GetOutputPort("force_command"),
                r.GetInputPort("force"),
            )
            for r in robots
        ],
        log,
    )
    return ClosedLoop(
        planner=planner,
        robots=robots,
        plants=[r.GetSubsystemByName("plant") for r in robots],
        logger=logger,
        build="per_robot",
        count=n,
        state_outputs=[r.GetOutputPort("state") for r in robots],
        external_force_inputs=[r.GetInputPort("external_force") for r in robots],
        telemetry_outputs=telemetry,
        delays=delays,
        uncertainty=uncertainty,
        copies=1,
        logged="telemetry" if log else "",
        safety=filter_,
        safety_logger=safety_logger,
        numbered=[
            (robot.GetSubsystemByName(name), i)
            for i, robot in enumerate(robots)
            for name in (*CONTROLLERS, "plant")
            if robot.HasSubsystemNamed(name)
        ]
        + [
            (system, list(range(n)))
            for system in (sensors, filter_)
            if system is not None
        ],
    )


def batch_problem(scenario) -> str:
    """Returns why ``scenario``'s samples cannot run side by side as
    copies in one Simulator ("" if they can): a batch needs the fleet
    build, and no fault detection or safety filter."""
    if scenario.build != "fleet":
        return f"--build {scenario.build}"
    if scenario.planner.detect_position_error > 0.0:
        return "planner.detect_position_error"
    if scenario.safety.min_distance > 0.0:
        return "safety.min_distance (the filter couples every pair of robots)"
    return ""


def _check_batch(scenario, copies) -> None:
    """Raises ValueError (one line) if ``scenario`` cannot run as a batch
    of ``copies``."""
    if not (isinstance(copies, int) and copies >= 1):
        raise ValueError(f"copies must be an integer >= 1, got {copies!r}")
    problem = batch_problem(scenario)
    if problem:
        raise ValueError(f"a batch of copies cannot run with {problem}")


def _add_fleet(builder, scenario, *, log: bool | str, copies: int = 1) -> ClosedLoop:
    n = scenario.robots.count
    count = n * copies
    ctrl = scenario.controller
    values = RobotValues.of(scenario, copies)
    graph = scenario.graph()
    planner, sensors, delayed, delays, uncertainty = add_shared(
        builder, scenario, graph, copies
    )
    references = np.tile(planner.fleet_reference(0.0), (copies, 1))
    x0 = np.tile(initial_state(scenario, planner.fleet_reference(0.0)), (copies, 1))
    drawn_gains = uncertainty is not None and draws_gains(scenario)
    options = sync_options(scenario, values, x0, robots=range(n))
    options["links_down"] = [
        (row + b * n, side, start, end)
        for b in range(copies)
        for row, side, start, end in options["links_down"]
    ]
    sync = builder.AddNamedSystem(
        "sync_controller",
        SyncController(
            graph=graph.tile(copies, n),
            **options,
            drawn_gains=drawn_gains,
            filtered=scenario.safety.min_distance > 0,
        ),
    )
    plant, heading, wheels = add_vehicle(
        builder,
        sync,
        scenario,
        values,
        x0,
        count,
        drawn=uncertainty is not None,
        drawn_gains=drawn_gains,
        filtered=scenario.safety.min_distance > 0,
        noise_width=noise_size(graph.neighbor.shape[1]),
        freezable=copies > 1,
    )
    guard = None
    if copies > 1:
        guard = builder.AddNamedSystem(
            "guard",
            BatchGuard(
                count=n,
                copies=copies,
                period=logger_period(ctrl, scenario.log_period),
                bound=scenario.runaway_position_error,
            ),
        )
        builder.Connect(plant.get_state_output_port(), guard.get_state_input_port())
        builder.Connect(
            planner.get_fleet_reference_output_port(), guard.get_reference_input_port()
        )
        builder.Connect(guard.get_frozen_output_port(), plant.get_frozen_input_port())
    if uncertainty is not None:
        consumers = (plant, sync, heading) if drawn_gains else (plant,)
        for system in consumers:
            builder.Connect(
                uncertainty.get_fleet_draws_output_port(),
                system.get_draws_input_port(),
            )
    builder.Connect(
        delayed(
            plant.get_state_output_port(),
            "delay",
            x0.ravel(),
            "state",
            None if uncertainty is None else uncertainty.get_fleet_draws_output_port(),
        ),
        sync.get_neighbor_state_input_port(),
    )
    if scenario.planner.detect_position_error > 0:
        builder.Connect(
            plant.get_state_output_port(), planner.get_robot_states_input_port()
        )
    reference = planner.get_fleet_reference_output_port()
    builder.Connect(
        delayed(reference, "reference_delay", references.ravel(), "reference"),
        sync.get_neighbor_reference_input_port(),
    )
    builder.Connect(reference, sync.get_reference_input_port())
    builder.Connect(reference, heading.get_reference_input_port())
    noise = sensors.get_fleet_noise_output_port()
    builder.Connect(noise, sync.get_measurement_noise_input_port())
    builder.Connect(noise, heading.get_measurement_noise_input_port())
    telemetry = add_mux(builder, telemetry_ports(plant, sync, heading), "telemetry")
    logger = None
    if log:
        logged = telemetry
        if log == "state":
            logged = plant.get_state_output_port()
        elif log == "positions":
            logged = add_positions(builder, plant.get_state_output_port(), count)
        logger = add_logger(builder, logged, logger_period(ctrl, scenario.log_period))
    filter_, safety_logger = add_safety(
        builder,
        scenario,
        planner,
        x0,
        lambda: [
            (
                plant.get_state_output_port(),
                sync.get_force_output_port(),
                plant.get_force_input_port(),
            )
        ],
        log,
    )
    if filter_ is not None:
        for port in (
            sync.get_applied_force_input_port(),
            heading.get_force_input_port(),
        ):
            builder.Connect(filter_.get_force_output_port(), port)
    return ClosedLoop(
        planner=planner,
        robots=[],
        plants=[plant],
        logger=logger,
        build="fleet",
        count=count,
        state_outputs=[plant.get_state_output_port()],
        external_force_inputs=[plant.get_external_force_input_port()],
        telemetry_outputs=[telemetry],
        delays=delays,
        uncertainty=uncertainty,
        copies=copies,
        logged=log if log in ("state", "positions") else "telemetry" if log else "",
        safety=filter_,
        safety_logger=safety_logger,
        guard=guard,
        numbered=[
            (system, list(range(count)))
            for system in (sync, heading, wheels, plant, filter_, sensors)
            if system is not None
        ],
    )
