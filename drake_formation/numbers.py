"""A scenario's numbers and its structure.

A scenario's *numbers* are the values a built diagram holds in its Context:
gains and limits, masses and inertias, the formation and the scheduled
events (the planner's ``plan``), the robots' start. Its *structure* is the
rest: what decides which systems and ports the diagram has (robot count,
topology, drive, build, mode, which features are on). One built diagram
serves every scenario of its structure (:func:`structure_key`), each run
from a new Context with its numbers written into it (:func:`write_numbers`),
so that a loop of runs neither rebuilds nor leaks (pydrake never frees a
Diagram that holds a Python system).

This module is the one owner of the map from a scenario to each system's
numbers: the build passes the same dictionaries (:data:`SYSTEM_NUMBERS`) to
the systems' constructors that :func:`write_numbers` writes into a Context
(each system's ``set_numbers``), so that a written Context equals a fresh
build's default Context bit for bit.
"""

import dataclasses

import numpy as np

from drake_formation.model.formation import make_formation
from drake_formation.systems import layout

# The scenario fields that are numbers (dotted paths; a section's path
# covers all its fields): written into a Context by write_numbers, or read
# by the run itself (duration, simulator_config, runaway_position_error,
# formation.axis_tolerance_deg), never by the build. Every other field is
# structure. Three structural facts depend on numbers, and stay in the key:
# whether safety.min_distance and planner.detect_position_error are > 0,
# and whether there is measurement noise.
NUMBER_FIELDS = (
    "description",
    "duration",
    "runaway_position_error",
    "simulator_config",
    "robots.mass",
    "robots.rotational_inertia",
    "robots.wheel_radius",
    "robots.half_wheel_base",
    "robots.initial_position",
    "robots.initial_heading_deg",
    "robots.max_force",
    "robots.max_heading_torque",
    "formation",
    "controller.beta",
    "controller.Lambda",
    "controller.K_eps",
    "controller.K_r",
    "controller.k_p",
    "controller.k_v",
    "controller.heading_deadband",
    "controller.heading_velocity_deadband",
    "controller.adaptation_gain",
    "controller.initial_mass_estimate",
    "controller.rotational_inertia_estimate",
    "controller.anti_windup_gain",
    "planner.faults",
    "planner.abandon",
    "planner.detect_position_error",
    "planner.detect_dwell",
    "network.link_timeout",
    "safety.min_distance",
    "safety.gain",
    "measurement.position_noise",
    "measurement.velocity_noise",
    "random_seed",
)
# A batch's guard holds its runaway bound at construction.
_BATCH_STRUCTURE = ("runaway_position_error",)


@dataclasses.dataclass(frozen=True)
class RobotValues:
    """The per-robot numbers of a scenario, each of shape (n,) (or a float
    for one robot, see :meth:`row`): true mass (kg) and rotational inertia
    (kg m^2), the heading controller's inertia estimate (kg m^2), K_r
    (N s/m), the initial mass estimate (kg) and the actuator limits (N, N m;
    inf: none)."""

    mass: np.ndarray
    inertia: np.ndarray
    inertia_estimate: np.ndarray
    K_r: np.ndarray
    initial_mass_estimate: np.ndarray
    max_force: np.ndarray
    max_torque: np.ndarray

    @staticmethod
    def of(scenario, copies: int = 1) -> "RobotValues":
        """Returns a scenario's per-robot values (one-number fields
        broadcast), repeated for ``copies`` copies of the robots."""
        return RobotValues(
            mass=np.tile(scenario.masses(), copies),
            inertia=np.tile(scenario.rotational_inertias(), copies),
            inertia_estimate=np.tile(scenario.rotational_inertia_estimates(), copies),
            K_r=np.tile(scenario.K_r_values(), copies),
            initial_mass_estimate=np.tile(scenario.initial_mass_estimates(), copies),
            max_force=np.tile(scenario.max_forces(), copies),
            max_torque=np.tile(scenario.max_heading_torques(), copies),
        )

    def row(self, i: int) -> "RobotValues":
        """Returns robot i's values as floats."""
        return RobotValues(
            **{
                field.name: float(getattr(self, field.name)[i])
                for field in dataclasses.fields(self)
            }
        )


def at_rest(positions, headings) -> np.ndarray:
    """Returns (n, 6): robots at rest at ``positions`` (n, 2) m with
    ``headings`` (n,) rad."""
    x = np.zeros((len(headings), layout.STATE_SIZE))
    x[:, layout.POSITION] = positions
    x[:, layout.HEADING] = headings
    return x


def initial_state(scenario, references) -> np.ndarray:
    """Returns (n, 6): every robot's state at t = 0, at rest at
    ``robots.initial_position`` or, where the scenario gives none, at its
    desired position in ``references`` ((n, 20), the planner's at t = 0),
    with ``robots.initial_heading_deg``."""
    q0 = scenario.initial_positions()
    if q0 is None:
        q0 = references[:, layout.Q_DESIRED]
    return at_rest(q0, scenario.initial_headings_rad())


def planner_numbers(scenario) -> dict:
    """The FormationPlanner's numbers (its ``plan``)."""
    events = scenario.planner
    return dict(
        formation=make_formation(scenario.formation, scenario.robots.count),
        faults=events.faults,
        abandon=events.abandon,
        detect_position_error=events.detect_position_error,
        detect_dwell=events.detect_dwell,
    )


def _fields(section, **names) -> dict:
    """{keyword: the section's field of that name}."""
    return {keyword: getattr(section, name) for keyword, name in names.items()}


def _sync(scenario, values: RobotValues, x0) -> dict:
    gains = ("beta", "Lambda", "K_eps", "adaptation_gain", "anti_windup_gain")
    return dict(
        _fields(scenario.controller, **{name: name for name in gains}),
        K_r=values.K_r,
        initial_mass_estimate=values.initial_mass_estimate,
        max_force=values.max_force,
        link_timeout=scenario.network.link_timeout,
    )


def _heading(scenario, values: RobotValues, x0) -> dict:
    return dict(
        _fields(
            scenario.controller,
            k_p="k_p",
            k_v="k_v",
            deadband="heading_deadband",
            velocity_deadband="heading_velocity_deadband",
        ),
        rotational_inertia_estimate=values.inertia_estimate,
        max_torque=values.max_torque,
    )


def _geometry(scenario) -> dict:
    robots = scenario.robots
    return dict(
        wheel_radius=robots.wheel_radius, half_wheel_base=robots.half_wheel_base
    )


def _wheels(scenario, values: RobotValues, x0) -> dict:
    return dict(_geometry(scenario), max_force=values.max_force)


def _plant(scenario, values: RobotValues, x0) -> dict:
    numbers = dict(mass=values.mass, rotational_inertia=values.inertia)
    if scenario.robots.drive == "differential_drive":
        numbers.update(_geometry(scenario))
    return dict(numbers, initial_state=x0)


def _safety(scenario, values: RobotValues, x0) -> dict:
    return dict(
        mass=values.initial_mass_estimate,
        max_force=values.max_force,
        min_distance=scenario.safety.min_distance,
        gain=scenario.safety.gain,
        initial_state=x0,
    )


def _sensors(scenario, values: RobotValues, x0) -> dict:
    noise = scenario.measurement
    return dict(
        position_noise=noise.position_noise,
        velocity_noise=noise.velocity_noise,
        seed=scenario.random_seed,
    )


# Each numbered system's numbers, by the system's name in the diagram:
# f(scenario, the RobotValues of the robots it serves, their start (6 each))
# -> its constructor's and its set_numbers' keyword arguments.
SYSTEM_NUMBERS = {
    "sync_controller": _sync,
    "heading_controller": _heading,
    "wheel_torque_map": _wheels,
    "plant": _plant,
    "safety_filter": _safety,
    "sensors": _sensors,
}


def write_numbers(formation, root_context, scenario) -> None:
    """Writes every number of ``scenario`` into ``root_context``, a Context
    of the diagram of ``formation`` (closed_loop.ClosedLoop), which must
    have been built for a scenario of the same :func:`structure_key`: the
    planner's plan, each numbered system's parameters and the start of its
    state, the network's buffers. A run from it equals one from a fresh build of
    ``scenario``, bit for bit. Raises ValueError for a scenario of another
    structure."""
    check_structure(formation, scenario)
    planner = formation.planner
    planner_context = planner.GetMyMutableContextFromRoot(root_context)
    planner.set_numbers(planner_context, **planner_numbers(scenario))
    references = planner.references(0.0, planner_context)
    copies = formation.copies
    values = RobotValues.of(scenario, copies)
    x0 = np.tile(initial_state(scenario, references), (copies, 1))
    rows = {}  # a robot's values, for each of its systems
    for system, robots in formation.numbered:
        one = isinstance(robots, int)
        if one and robots not in rows:
            rows[robots] = values.row(robots)
        block = rows[robots] if one else values
        start = x0[robots] if one else x0
        role = system.get_name().removeprefix(f"{formation.name}/")
        numbers = SYSTEM_NUMBERS[role](scenario, block, start)
        system.set_numbers(system.GetMyMutableContextFromRoot(root_context), **numbers)
    formation.set_delayed_start(root_context, x0, np.tile(references, (copies, 1)))


def check_structure(formation, scenario) -> None:
    """Raises ValueError unless ``scenario`` is of the structure that
    ``formation`` (closed_loop.ClosedLoop) was built for."""
    key = structure_key(scenario, copies=formation.copies, log=_log(formation))
    if key != formation.structure:
        raise ValueError(
            "the scenario's structure differs from the diagram's (robot "
            "count, topology, drive, build, mode, features): build a diagram "
            "for it (cache.diagram_for)"
        )


def _log(formation):
    """The ``log`` argument that built ``formation``."""
    return {"telemetry": True, "": False}.get(formation.logged, formation.logged)


def structure_key(scenario, *, copies: int = 1, log=True) -> str:
    """Returns what decides the shape of ``scenario``'s diagram (built
    with ``copies`` and ``log``, as build.build_diagram): the scenario with
    its :data:`NUMBER_FIELDS` blanked, as text. Scenarios of one key are
    served by one built diagram."""
    fields = NUMBER_FIELDS
    if copies > 1:
        fields = tuple(f for f in fields if f not in _BATCH_STRUCTURE)
    blank = _blanked(scenario, [path.split(".") for path in fields])
    noise = scenario.measurement
    facts = (
        scenario.safety.min_distance > 0.0,
        scenario.planner.detect_position_error > 0.0,
        noise.position_noise > 0.0 or noise.velocity_noise > 0.0,
    )
    return repr((blank, facts, copies, log))


def _blanked(section, paths):
    """``section`` (a dataclass) with the fields that ``paths`` (split
    dotted paths, relative to it) name set to None."""
    changes = {}
    for field in dataclasses.fields(section):
        inner = [path[1:] for path in paths if path[0] == field.name]
        if not inner:
            continue
        if any(not path for path in inner):
            changes[field.name] = None
        else:
            changes[field.name] = _blanked(getattr(section, field.name), inner)
    return dataclasses.replace(section, **changes)
