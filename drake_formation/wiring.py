"""The pieces of the closed loop, each a scenario's system added to a
DiagramBuilder and wired: the planner, the sensors, the network's delays,
a robot's (or the fleet's) plant and heading controller, the logger and the
safety filter. :mod:`drake_formation.build` assembles the two builds from
them."""

import numpy as np
from pydrake.systems.primitives import (
    AffineSystem,
    Multiplexer,
    Selector,
    SelectorParams,
    VectorLogSink,
)

from drake_formation.model.events import links_down
from drake_formation.numbers import (
    SYSTEM_NUMBERS,
    RobotValues,
    planner_numbers,
)
from drake_formation.scenario import GAIN_DRAWS, has_uncertainty
from drake_formation.systems import layout
from drake_formation.systems.heading_controller import HeadingController
from drake_formation.systems.network import NetworkDelay
from drake_formation.systems.planner import FormationPlanner
from drake_formation.systems.plant import DifferentialDrivePlant, PointMassPlant
from drake_formation.systems.safety import SafetyFilter
from drake_formation.systems.sensors import MeasurementNoise
from drake_formation.systems.uncertainty import UncertaintySource
from drake_formation.systems.wheels import WheelTorqueMap

# The systems whose Context parameters are the law's knobs.
CONTROLLERS = ("sync_controller", "heading_controller", "wheel_torque_map")


# The source of build_diagram's zero external forces.
NO_EXTERNAL_FORCE = "no_external_force"


def add_vehicle(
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
        plant = builder.AddNamedSystem(
            "plant",
            PointMassPlant(drawn=drawn, freezable=freezable, **numbers("plant")),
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


def telemetry_ports(plant, sync, heading):
    return (
        plant.get_state_output_port(),
        sync.get_force_output_port(),
        heading.get_heading_torque_output_port(),
        sync.get_integral_output_port(),
        sync.get_mass_estimate_output_port(),
        sync.get_reference_velocity_output_port(),
        sync.get_sync_error_output_port(),
    )


def sync_options(scenario, values: RobotValues, x0, robots) -> dict:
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


def make_planner(scenario, *, drawn=False, copies=1) -> FormationPlanner:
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


def add_delay(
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


def make_sensors(scenario, *, drawn=False, copies=1, slots=2) -> MeasurementNoise:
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


def add_mux(builder, ports, name):
    mux = builder.AddNamedSystem(name, Multiplexer([port.size() for port in ports]))
    for k, port in enumerate(ports):
        builder.Connect(port, mux.get_input_port(k))
    return mux.get_output_port(0)


def add_positions(builder, state, count: int):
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


def add_logger(builder, port, period: float):
    logger = builder.AddNamedSystem("logger", VectorLogSink(port.size(), period))
    builder.Connect(port, logger.get_input_port())
    return logger


def draws_gains(scenario) -> bool:
    """Whether the scenario's uncertainty draws a controller gain."""
    gains = scenario.uncertainty.controller
    return any(getattr(gains, name) is not None for name in GAIN_DRAWS)


def add_shared(builder, scenario, graph, copies=1):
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
        make_planner(scenario, drawn=drawn, copies=copies),
    )
    sensors = builder.AddNamedSystem(
        "sensors",
        make_sensors(
            scenario, drawn=drawn, copies=copies, slots=graph.neighbor.shape[1]
        ),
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
        return add_delay(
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


def zero_source(size: int):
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


def add_safety(builder, scenario, planner, x0, wires, log):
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
