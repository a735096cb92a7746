"""Wires each robot's sub-Diagram into the ring with the planner.

:func:`add_formation` adds the closed loop to a user's DiagramBuilder and
returns its systems and ports; :func:`build_diagram` builds it alone, with
no external force, as one Diagram.
"""

import dataclasses

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import (
    AffineSystem,
    Multiplexer,
    Selector,
    SelectorParams,
    VectorLogSink,
)

from drake_formation.model import graphs
from drake_formation.model.events import links_down
from drake_formation.numbers import (
    SYSTEM_NUMBERS,
    RobotValues,
    at_rest,
    initial_state,
    planner_numbers,
    structure_key,
)
from drake_formation.scenario import GAIN_DRAWS, has_uncertainty
from drake_formation.systems import layout
from drake_formation.systems.controllers import FleetSyncController, SyncController
from drake_formation.systems.guard import BatchGuard
from drake_formation.systems.heading_controller import HeadingController
from drake_formation.systems.network import NetworkDelay
from drake_formation.systems.planner import FormationPlanner
from drake_formation.systems.plant import (
    DifferentialDrivePlant,
    FleetPointMassPlant,
    PointMassPlant,
)
from drake_formation.systems.safety import SafetyFilter
from drake_formation.systems.sensors import MeasurementNoise, noise_size
from drake_formation.systems.uncertainty import UncertaintySource
from drake_formation.systems.wheels import WheelTorqueMap

# What each robot's ``telemetry`` output carries, in order, with sizes.
TELEMETRY_FIELDS = (
    ("state", layout.STATE_SIZE),
    # The sync controller's command (times the actuator gain, saturated).
    ("force_command", 2),
    ("heading_torque_command", 1),  # the heading controller's
    ("integral", 2),
    ("mass_estimate", 2),
    # The sync controller's c^-1 u (eq. 10) and its rate, and its eps_i
    # (eq. 7), from its own readings.
    ("reference_velocity", 4),
    ("measured_sync_error", 2),
)
# Fields held between samples in sampled mode (see run.simulate).
HELD_FIELDS = tuple(name for name, _ in TELEMETRY_FIELDS if name != "state")
TELEMETRY_SIZE = sum(size for _, size in TELEMETRY_FIELDS)


def _slices(fields):
    out, start = {}, 0
    for name, size in fields:
        out[name] = slice(start, start + size)
        start += size
    return out


TELEMETRY_SLICES = _slices(TELEMETRY_FIELDS)

# The systems whose Context parameters are the law's knobs.
_CONTROLLERS = ("sync_controller", "heading_controller", "wheel_torque_map")
# The source of build_diagram's zero external forces.
NO_EXTERNAL_FORCE = "no_external_force"


ROBOT_INPUTS = (
    "reference",
    "neighbor_reference_prev",
    "neighbor_reference_next",
    "neighbor_state_prev",
    "neighbor_state_next",
    "measurement_noise",
    "external_force",
)


def _add_vehicle(
    builder,
    sync,
    scenario,
    values: RobotValues,
    x0,
    count=1,
    drawn=False,
    drawn_gains=False,
    filtered=False,
    noise_width=12,
    freezable=False,
):
    """Adds the plant (starting at ``x0``, (count, 6)) and the heading
    controller of one robot or a fleet that ``sync`` drives and wires them.
    ``values`` are the robots' numbers (numbers.RobotValues); with
    ``filtered`` the plant's and the heading controller's force inputs are
    left for a safety filter's output; ``noise_width`` is each robot's
    measurement noise size (sensors.noise_size); with ``freezable`` the
    plant has a ``frozen`` input (a batch's guard). Returns (plant, heading
    controller, wheel torque map or None)."""
    robots, ctrl = scenario.robots, scenario.controller

    def numbers(name):
        return SYSTEM_NUMBERS[name](scenario, values, x0)

    heading = builder.AddNamedSystem(
        "heading_controller",
        HeadingController(
            mode=ctrl.mode,
            period=ctrl.period,
            count=count,
            target=ctrl.heading_target,
            drawn_gains=drawn_gains,
            noise_size=noise_width,
            **numbers("heading_controller"),
        ),
    )
    wheels = None
    if robots.drive == "differential_drive":
        plant = builder.AddNamedSystem(
            "plant",
            DifferentialDrivePlant(
                no_slip=robots.no_slip,
                drawn=drawn,
                freezable=freezable,
                **numbers("plant"),
            ),
        )
        wheels = builder.AddNamedSystem(
            "wheel_torque_map",
            WheelTorqueMap(count=count, **numbers("wheel_torque_map")),
        )
        builder.Connect(sync.get_force_output_port(), wheels.get_force_input_port())
        builder.Connect(
            heading.get_heading_torque_output_port(),
            wheels.get_heading_torque_input_port(),
        )
        builder.Connect(plant.get_state_output_port(), wheels.get_state_input_port())
        builder.Connect(
            wheels.get_wheel_torques_output_port(),
            plant.get_wheel_torques_input_port(),
        )
    else:
        # A drawn plant is the Python one: Drake's primitives cannot take
        # a scale of the mass from an input.
        if count == 1 and not drawn:
            plant = builder.AddNamedSystem("plant", PointMassPlant(**numbers("plant")))
        else:
            plant = builder.AddNamedSystem(
                "plant",
                FleetPointMassPlant(
                    drawn=drawn, freezable=freezable, **numbers("plant")
                ),
            )
        if not filtered:
            builder.Connect(sync.get_force_output_port(), plant.get_force_input_port())
        builder.Connect(
            heading.get_heading_torque_output_port(),
            plant.get_heading_torque_input_port(),
        )
    state = plant.get_state_output_port()
    builder.Connect(state, sync.get_state_input_port())
    builder.Connect(state, heading.get_state_input_port())
    if not filtered:
        builder.Connect(sync.get_force_output_port(), heading.get_force_input_port())
    builder.Connect(
        sync.get_reference_velocity_output_port(),
        heading.get_reference_velocity_input_port(),
    )
    builder.Connect(
        sync.get_mass_estimate_output_port(), heading.get_mass_estimate_input_port()
    )
    return plant, heading, wheels


def _telemetry_ports(plant, sync, heading):
    return (
        plant.get_state_output_port(),
        sync.get_force_output_port(),
        heading.get_heading_torque_output_port(),
        sync.get_integral_output_port(),
        sync.get_mass_estimate_output_port(),
        sync.get_reference_velocity_output_port(),
        sync.get_sync_error_output_port(),
    )


def _sync_options(scenario, values: RobotValues, x0, robots) -> dict:
    """The options both synchronous controllers take: the structure of the
    scenario's ``controller`` and ``network`` sections for ``robots``, and
    the numbers of ``values`` (numbers.RobotValues of the robots)."""
    controller = scenario.controller
    return dict(
        mode=controller.mode,
        period=controller.period,
        links_down=links_down(scenario.network.drops, robots=robots),
        anti_windup=controller.anti_windup,
        **SYSTEM_NUMBERS["sync_controller"](scenario, values, x0),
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
            **_sync_options(scenario, values, x0, robots=[i]),
            drawn_gains=drawn_gains,
            filtered=filtered,
        ),
    )
    plant, heading, _ = _add_vehicle(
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
        _mux(builder, _telemetry_ports(plant, sync, heading), "telemetry"), "telemetry"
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


@dataclasses.dataclass
class Formation:
    """The closed loop's systems in a DiagramBuilder, and its ports.

    ``robots`` holds the per-robot sub-Diagrams (empty in the fleet build);
    ``plants`` one plant per robot, or the one fleet plant; ``build`` says
    which. The port lists are per robot in the per-robot build and hold one
    port for all robots (robot after robot) in the fleet build:

    - ``state_outputs``: [x, y, theta, x', y', theta'] (m, rad, m/s, rad/s),
      6 per robot;
    - ``external_force_inputs``: a force on the robot besides its drive's
      (N), 2 per robot; each must be connected (or fixed) before the
      Diagram is simulated;
    - ``telemetry_outputs``: TELEMETRY_FIELDS; per robot in the per-robot
      build, field after field (each for all robots) in the fleet build:
      read them with :meth:`telemetry_field`.

    ``delays`` holds the network's NetworkDelay systems, of states
    (``"state"``) and of references (``"reference"``), one per robot or one
    (none without a delay). ``numbered`` holds the systems whose numbers
    ``numbers.write_numbers`` writes (the planner and the delays aside),
    each with the robots it serves: [(system, robot index (one robot's
    system) or [robot indices] (a block's))].
    ``controllers`` holds the systems whose Context parameters are the law's
    knobs (sync and heading controllers, wheel torque maps), each with the
    robots it serves: [(system, [robot indices])]; see
    :meth:`set_parameter`. ``uncertainty`` is the UncertaintySource of a
    scenario with an ``uncertainty`` section or of a batch (None without
    either): see :meth:`sample`. ``copies`` is the batch's B (1: no batch;
    ``count`` is then B n robots, copy after copy). ``logged`` says what
    ``logger`` logs: ``"telemetry"``, ``"state"`` (the fleet's state
    vector alone), ``"positions"`` (the fleet's positions alone, [x, y]
    robot after robot: what a Monte Carlo batch measures) or ``""`` (no
    logger). ``safety`` is the
    SafetyFilter between the synchronous controllers and the plants (with
    ``safety.min_distance`` > 0), whose ``safety_telemetry`` the
    ``safety_logger`` logs.
    """

    planner: FormationPlanner
    robots: list
    plants: list
    logger: VectorLogSink | None
    build: str
    count: int
    state_outputs: list
    external_force_inputs: list
    telemetry_outputs: list
    delays: dict
    controllers: list
    uncertainty: UncertaintySource | None
    copies: int
    logged: str
    # The collision-safety filter and its logger (None without
    # safety.min_distance).
    safety: SafetyFilter | None = None
    safety_logger: VectorLogSink | None = None
    # A batch's BatchGuard, which freezes the copies that diverge (None
    # without copies).
    guard: BatchGuard | None = None
    numbered: list = dataclasses.field(default_factory=list)
    # The numbers.structure_key of the scenario built.
    structure: str = ""

    def sample(self, root_context) -> tuple:
        """Returns (the generator seed, (n, 6) draws, {gain: value}) of the
        sample that ``root_context`` holds: after ``SetRandomContext``, a
        draw of the scenario's ``uncertainty`` section (the seed's sample is
        the Monte Carlo study's ``scenario_of_seed``); in the default
        Context (None, nominal draws, {}). The draws' columns are the first
        six of layout's DRAW_SIZE: mass and inertia scales, x, y (m) and
        heading (deg) offsets, actuator gain; the gains are the drawn ones
        of ``uncertainty.controller``."""
        if self.uncertainty is None:
            raise ValueError(
                "the scenario has no uncertainty section: nothing is drawn"
            )
        seeds, draws = self.uncertainty.sample(root_context)
        gains = draws[0, layout.DRAWN_GAINS]
        drawn = {
            name: float(value)
            for name, value in zip(GAIN_DRAWS, gains, strict=True)
            if not np.isnan(value)
        }
        return seeds[0], draws[:, : layout.DRAWN_GAINS.start], drawn

    def set_parameter(self, root_context, name: str, value) -> None:
        """Sets Context parameter ``name`` of every controller that has it
        (``SYNC_PARAMETERS`` of sync_controller_base.py, ``HEADING_PARAMETERS``,
        ``WHEEL_PARAMETERS`` of wheels.py, the safety filter's ``SAFETY_PARAMETERS``) to
        ``value`` (a number, or one per robot) in
        ``root_context``; raises ValueError for an unknown name. In a random
        Context a gain that the uncertainty draws is the drawn one, whatever
        its parameter holds."""
        found = False
        for system, robots in self.controllers:
            slices = system.parameter_slices()
            if name not in slices:
                continue
            found = True
            part = slices[name]
            size = part.stop - part.start
            values = np.broadcast_to(np.asarray(value, dtype=float), (self.count,))
            picked = values[robots] if size == len(robots) else values[:size]
            parameters = system.GetMyMutableContextFromRoot(
                root_context
            ).get_mutable_numeric_parameter(0)
            vector = parameters.CopyToVector()
            vector[part] = picked
            parameters.SetFromVector(vector)
        if not found:
            known = sorted(
                {n for system, _ in self.controllers for n in system.parameter_slices()}
            )
            raise ValueError(f"unknown parameter {name!r}; known: {', '.join(known)}")

    def set_initial_state(self, root_context, positions, headings) -> None:
        """Puts robots at rest at ``positions`` (n, 2) m and ``headings`` (n,)
        rad in the diagram's root context (the default Context already holds
        the scenario's start, :func:`initial_state`)."""
        x = at_rest(positions, headings)
        for plant, block in zip(self.plants, self._blocks(x), strict=True):
            plant.GetMyMutableContextFromRoot(root_context).SetContinuousState(
                block.ravel()
            )
        planner_context = self.planner.GetMyContextFromRoot(root_context)
        self.set_delayed_start(
            root_context, x, self.planner.references(0.0, planner_context)
        )

    def _blocks(self, rows) -> list:
        """``rows`` (one per robot) as the blocks of the robots' systems:
        all in the fleet build, one by one in the per-robot build."""
        return [rows] if self.build == "fleet" else list(rows[:, None])

    def set_delayed_start(self, root_context, x0, references) -> None:
        """Fills the network's buffers in ``root_context`` as if the robots
        had been at rest at their start ``x0`` (count, 6) with the
        planner's ``references`` (count, 20) before t = 0 (the default
        Context's are the scenario's)."""
        for kind, rows in (("state", x0), ("reference", references)):
            delays = self.delays[kind]
            for delay, block in zip(
                delays, self._blocks(rows) if delays else [], strict=True
            ):
                delay.set_numbers(
                    delay.GetMyMutableContextFromRoot(root_context),
                    initial=block,
                )

    def positions(self, data, rows=slice(None)) -> np.ndarray:
        """Returns the robots' positions in the logger's samples
        ``data[rows]`` ((T, width) samples) as (len(rows), n, 2), m, whatever
        the logger logs (a view of ``data`` for a log of the positions and a
        slice of rows, else a copy)."""
        if self.logged != "positions":
            return self.telemetry_field(data, "state", rows, layout.POSITION)
        data = np.asarray(data)
        return data.reshape(len(data), self.count, 2)[rows]

    def telemetry(self, data) -> np.ndarray:
        """Returns the logger's (T, width) samples as (T, n, TELEMETRY_SIZE)."""
        return np.concatenate(
            [self.telemetry_field(data, name) for name, _ in TELEMETRY_FIELDS], axis=2
        )

    def telemetry_field(
        self, data, name: str, rows=slice(None), part=slice(None)
    ) -> np.ndarray:
        """Returns one TELEMETRY_FIELDS entry of the logger's samples
        ``data[rows]`` ((T, width) samples) as (len(rows), n, size), or its
        entries ``part`` alone (a slice of the field's size; a copy of those
        only)."""
        data = np.asarray(data)
        n = self.count
        if self.logged == "state" and name != "state":
            raise ValueError(f"the logger logs the state alone, not {name}")
        if self.logged == "positions":
            raise ValueError(
                f"the logger logs the positions alone, not {name}: use positions()"
            )
        if self.build != "fleet":
            field = TELEMETRY_SLICES[name]
            picked = data.reshape(len(data), n, TELEMETRY_SIZE)[:, :, field]
            return picked[:, :, part][rows]
        # The fleet logger holds each field for all robots, field after field.
        start = TELEMETRY_SLICES[name].start * n
        size = dict(TELEMETRY_FIELDS)[name]
        picked = data[:, start : start + size * n].reshape(len(data), n, size)
        return picked[:, :, part][rows]


@dataclasses.dataclass
class FormationDiagram(Formation):
    """The closed loop built alone (:func:`build_diagram`): its ``diagram``
    and the handles of :class:`Formation`, whose external force inputs are
    fed zeros."""

    diagram: Diagram = dataclasses.field(kw_only=True)


def _planner(scenario, *, drawn=False, copies=1) -> FormationPlanner:
    """The planner of a scenario (``drawn``: with a draws input)."""
    controller = scenario.controller
    sampled = controller.mode == "sampled"
    return FormationPlanner(
        sample_period=controller.period if sampled else None,
        period=controller.period if sampled else scenario.log_period,
        drawn=drawn,
        copies=copies,
        **planner_numbers(scenario),
    )


def logger_period(controller, log_period: float) -> float:
    """The logger's publish period, s: every control period when sampled
    (the simulation needs each sample to align held commands), else
    ``log_period``; ``controller`` is the scenario's controller section."""
    return controller.period if controller.mode == "sampled" else log_period


def _delayed(
    builder, port, name, *, steps: int, period: float, initial, delays, draws=None
):
    """Returns ``port``, or a NetworkDelay of it by ``steps`` control periods
    of ``period`` s (the neighbour measurements' transport delay) whose
    buffer starts full of ``initial`` (moved by the initial offsets of the
    ``draws`` output port, if given), appended to the list ``delays``."""
    if steps == 0:
        return port
    delay = builder.AddNamedSystem(
        name,
        NetworkDelay(
            period=period, steps=steps, initial=initial, drawn=draws is not None
        ),
    )
    delays.append(delay)
    builder.Connect(port, delay.get_input_port())
    if draws is not None:
        builder.Connect(draws, delay.get_draws_input_port())
    return delay.get_output_port()


def _sensors(scenario, *, drawn=False, copies=1, slots=2) -> MeasurementNoise:
    """The measurement noise of a scenario (``slots`` neighbour slots per
    robot)."""
    return MeasurementNoise(
        count=scenario.robots.count,
        period=scenario.controller.period,
        drawn=drawn,
        copies=copies,
        slots=slots,
        **SYSTEM_NUMBERS["sensors"](scenario, None, None),
    )


def _mux(builder, ports, name):
    mux = builder.AddNamedSystem(name, Multiplexer([port.size() for port in ports]))
    for k, port in enumerate(ports):
        builder.Connect(port, mux.get_input_port(k))
    return mux.get_output_port(0)


def _positions(builder, state, count: int):
    """Adds a Selector ``positions`` of the [x, y] of ``count`` robots'
    ``state`` vectors (robot after robot), and returns its output: Drake's
    C++ copies them, no Python per step."""
    params = SelectorParams()
    params.inputs = [SelectorParams.InputPortParams(name="state", size=state.size())]
    selections = []
    for i in range(count):
        for k in (layout.POSITION.start, layout.POSITION.start + 1):
            selections.append(
                SelectorParams.OutputSelection(
                    input_port_index=0, input_offset=layout.STATE_SIZE * i + k
                )
            )
    params.outputs = [
        SelectorParams.OutputPortParams(name="positions", selections=selections)
    ]
    selector = builder.AddNamedSystem("positions", Selector(params))
    builder.Connect(state, selector.get_input_port())
    return selector.get_output_port()


def _add_logger(builder, port, period: float):
    logger = builder.AddNamedSystem("logger", VectorLogSink(port.size(), period))
    builder.Connect(port, logger.get_input_port())
    return logger


def _draws_gains(scenario) -> bool:
    """Whether the scenario's uncertainty draws a controller gain."""
    gains = scenario.uncertainty.controller
    return any(getattr(gains, name) is not None for name in GAIN_DRAWS)


def _add_shared(builder, scenario, graph, copies=1):
    """Adds what both builds share, the planner, the sensors and, for a
    scenario with an ``uncertainty`` section or a batch of ``copies`` > 1,
    the UncertaintySource ``uncertainty`` (wired into both); returns them
    (the source or None), a function that delays a port as the network does
    (a delayed signal starts as its value at t = 0) and the delays it adds,
    by kind. ``graph`` is the scenario's graphs.Graph (its slots size the
    sensors' noise)."""
    n, ctrl = scenario.robots.count, scenario.controller
    drawn = has_uncertainty(scenario.uncertainty) or copies > 1
    planner = builder.AddNamedSystem(
        "planner",
        _planner(scenario, drawn=drawn, copies=copies),
    )
    sensors = builder.AddNamedSystem(
        "sensors",
        _sensors(scenario, drawn=drawn, copies=copies, slots=graph.neighbor.shape[1]),
    )
    uncertainty = None
    if drawn:
        uncertainty = builder.AddNamedSystem(
            "uncertainty",
            UncertaintySource(uncertainty=scenario.uncertainty, count=n, copies=copies),
        )
        builder.Connect(
            uncertainty.get_fleet_draws_output_port(), planner.GetInputPort("draws")
        )
        seed = sensors.get_sample_seed_input_port()
        if seed is not None:
            builder.Connect(uncertainty.get_sample_seed_output_port(), seed)

    delays = {"state": [], "reference": []}

    def delayed(port, name, initial, kind, draws=None):
        return _delayed(
            builder,
            port,
            name,
            steps=scenario.network.delay_steps,
            period=ctrl.period,
            initial=initial,
            delays=delays[kind],
            draws=draws,
        )

    return planner, sensors, delayed, delays, uncertainty


def _zeros(size: int):
    """A C++ source of ``size`` zeros whose output does not depend on time:
    a stateless AffineSystem (y = y0). A ConstantVectorSource's output
    would (SingleOutputVectorSource's default prerequisites), and with it
    every cache downstream, such as the plant's accelerations that hold
    over a control step, at every integrator stage."""
    return AffineSystem(
        A=np.zeros((0, 0)),
        B=np.zeros((0, 0)),
        f0=np.zeros(0),
        C=np.zeros((size, 0)),
        D=np.zeros((size, 0)),
        y0=np.zeros(size),
    )


def build_diagram(
    scenario, *, log: bool | str = True, extend=None, copies: int = 1
) -> FormationDiagram:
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
        zero = builder.AddNamedSystem(NO_EXTERNAL_FORCE, _zeros(free[0].size()))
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
    return FormationDiagram(
        **{f.name: getattr(formation, f.name) for f in dataclasses.fields(formation)},
        diagram=diagram,
    )


def add_formation(
    builder, scenario, *, log: bool | str = True, copies: int = 1
) -> Formation:
    """Adds the closed loop of a scenario to ``builder`` and returns its
    systems and ports (:class:`Formation`); connect its external force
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
    ``guard``, ...) must be free in ``builder``.

    ``copies`` > 1 (the fleet build; the Monte Carlo batch) puts B copies
    of the robots side by side in the fleet's systems, each its own ring
    with its own draws (``Formation.uncertainty``; set their samples with
    ``set_sample_seeds``): vectors hold copy after copy, and ``count`` is
    B n. A BatchGuard ``guard`` (``Formation.guard``) freezes each copy
    that diverges.
    """
    if copies != 1:
        _check_batch(scenario, copies)
    if log not in (True, False, "state", "positions"):
        raise ValueError(
            f"log must be True, False, 'state' or 'positions', got {log!r}"
        )
    if scenario.build == "fleet":
        formation = _add_fleet(builder, scenario, log=log, copies=copies)
    elif log in ("state", "positions"):
        raise ValueError(f"log={log!r} needs build=fleet")
    else:
        formation = _add_per_robot(builder, scenario, log=log)
    formation.structure = structure_key(scenario, copies=copies, log=log)
    return formation


def _add_per_robot(builder, scenario, *, log: bool) -> Formation:
    n = scenario.robots.count
    values = RobotValues.of(scenario)
    graph = scenario.graph()
    planner, sensors, delayed, delays, uncertainty = _add_shared(
        builder, scenario, graph
    )
    references = planner.fleet_reference(0.0)
    x0 = initial_state(scenario, references)
    drawn = uncertainty is not None
    drawn_gains = drawn and _draws_gains(scenario)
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
        logger = _add_logger(
            builder,
            _mux(builder, telemetry, "telemetry"),
            logger_period(scenario.controller, scenario.log_period),
        )
    filter_, safety_logger = _add_safety(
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
    return Formation(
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
        controllers=[
            (robot.GetSubsystemByName(name), [i])
            for i, robot in enumerate(robots)
            for name in _CONTROLLERS
            if robot.HasSubsystemNamed(name)
        ]
        + ([] if filter_ is None else [(filter_, list(range(n)))]),
        uncertainty=uncertainty,
        copies=1,
        logged="telemetry" if log else "",
        safety=filter_,
        safety_logger=safety_logger,
        numbered=[
            (robot.GetSubsystemByName(name), i)
            for i, robot in enumerate(robots)
            for name in (*_CONTROLLERS, "plant")
            if robot.HasSubsystemNamed(name)
        ]
        + [
            (system, list(range(n)))
            for system in (sensors, filter_)
            if system is not None
        ],
    )


def _add_safety(builder, scenario, planner, x0, wires, log):
    """With ``safety.min_distance`` > 0, adds the SafetyFilter between each
    (state output, force command output, plant force input) of ``wires()``
    (one per robot, or one for the fleet), and its logger with ``log``;
    returns (filter, logger or None), or (None, None) without a radius."""
    if not scenario.safety.min_distance > 0:
        return None, None
    wires = wires()
    filter_ = builder.AddNamedSystem(
        "safety_filter",
        SafetyFilter(
            count=scenario.robots.count,
            period=scenario.controller.period,
            per_robot=len(wires) > 1,
            **SYSTEM_NUMBERS["safety_filter"](scenario, RobotValues.of(scenario), x0),
        ),
    )
    for k, (state, command, force) in enumerate(wires):
        builder.Connect(state, filter_.get_state_input_port(k))
        builder.Connect(command, filter_.get_force_command_input_port(k))
        builder.Connect(filter_.get_force_output_port(k), force)
    builder.Connect(
        planner.get_fleet_reference_output_port(), filter_.get_reference_input_port()
    )
    logger = None
    if log:
        port = filter_.get_safety_telemetry_output_port()
        logger = builder.AddNamedSystem(
            "safety_logger",
            VectorLogSink(
                port.size(), logger_period(scenario.controller, scenario.log_period)
            ),
        )
        builder.Connect(port, logger.get_input_port())
    return filter_, logger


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


def _add_fleet(builder, scenario, *, log: bool | str, copies: int = 1) -> Formation:
    n = scenario.robots.count
    count = n * copies
    ctrl = scenario.controller
    values = RobotValues.of(scenario, copies)
    graph = scenario.graph()
    planner, sensors, delayed, delays, uncertainty = _add_shared(
        builder, scenario, graph, copies
    )
    references = np.tile(planner.fleet_reference(0.0), (copies, 1))
    x0 = np.tile(initial_state(scenario, planner.fleet_reference(0.0)), (copies, 1))
    drawn_gains = uncertainty is not None and _draws_gains(scenario)
    options = _sync_options(scenario, values, x0, robots=range(n))
    options["links_down"] = [
        (row + b * n, side, start, end)
        for b in range(copies)
        for row, side, start, end in options["links_down"]
    ]
    sync = builder.AddNamedSystem(
        "sync_controller",
        FleetSyncController(
            count=count,
            graph=graph.tile(copies, n),
            **options,
            drawn_gains=drawn_gains,
            filtered=scenario.safety.min_distance > 0,
        ),
    )
    plant, heading, wheels = _add_vehicle(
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
    telemetry = _mux(builder, _telemetry_ports(plant, sync, heading), "telemetry")
    logger = None
    if log:
        logged = telemetry
        if log == "state":
            logged = plant.get_state_output_port()
        elif log == "positions":
            logged = _positions(builder, plant.get_state_output_port(), count)
        logger = _add_logger(builder, logged, logger_period(ctrl, scenario.log_period))
    filter_, safety_logger = _add_safety(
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
    return Formation(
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
        controllers=[
            (system, list(range(count)))
            for system in (sync, heading, wheels, filter_)
            if system is not None
        ],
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
