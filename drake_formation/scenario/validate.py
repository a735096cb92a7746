"""Range and consistency checks of a loaded Scenario; every error names the
field's dotted path and the bad value in one line."""

import dataclasses
import math
import typing

import numpy as np
from pydrake.common.schema import Deterministic, Gaussian, Uniform, UniformDiscrete
from pydrake.systems.analysis import GetIntegrationSchemes, SimulatorConfig

from drake_formation.model.schedules import PROFILES
from drake_formation.scenario._common import (
    LARGEST,
    MAX_PACED_WALL_TIME,
    MAX_ROBOT_STEPS,
    MAX_ROBOTS,
    MAX_STEPS,
    SMALLEST,
    ScenarioError,
    as_schedule,
    count_message,
    is_number,
    is_sequence,
    show,
)
from drake_formation.scenario.schema import (
    ANTI_WINDUP,
    BUILDS,
    COUPLINGS,
    DRIVES,
    HEADING_TARGETS,
    MODES,
    NEIGHBORS,
    PER_ROBOT_FIELDS,
    TOPOLOGIES,
    Controller,
    Formation,
    Planner,
    Robots,
    Scenario,
    Uncertainty,
)

# Relative tolerance for "log_period is an integer multiple of period".
_MULTIPLE_RTOL = 1e-9


def _fail(path: str, rule: str, value) -> typing.NoReturn:
    raise ScenarioError(f"{path} must be {rule}, got {show(value)}")


def _finite(value) -> bool:
    return is_number(value) and math.isfinite(value)


def _check_positive(path: str, value) -> None:
    if not (_finite(value) and value > 0):
        _fail(path, "> 0", value)
    if not SMALLEST <= value <= LARGEST:
        _fail(path, f"in [{SMALLEST:g}, {LARGEST:g}]", value)


def _check_nonnegative(path: str, value) -> None:
    if not (_finite(value) and value >= 0):
        _fail(path, ">= 0", value)
    if value > LARGEST:
        _fail(path, f"<= {LARGEST:g}", value)


def _check_finite(path: str, value) -> None:
    if not _finite(value):
        _fail(path, "a finite number", value)
    if abs(value) > LARGEST:
        _fail(path, f"in [-{LARGEST:g}, {LARGEST:g}]", value)


def _check_choice(path: str, value, choices) -> None:
    if value not in choices:
        _fail(path, f"one of {', '.join(choices)}", value)


def _check_integer(path: str, value, low: int, high: int | None = None) -> None:
    """Checks low <= value (< high if given) for an integer value."""
    is_int = isinstance(value, int | np.integer) and not isinstance(value, bool)
    if high is None:
        if not (is_int and value >= low):
            _fail(path, f"an integer >= {low}", value)
    elif not (is_int and low <= value < high):
        _fail(path, f"in [{low}, {high}) (robots.count = {high})", value)


def _entries(path: str, value, count: int, *, allow_empty: bool = False):
    """Returns [(path, number)] of a one-number-or-one-per-robot field."""
    if is_sequence(value):
        if allow_empty and len(value) == 0:
            return []
        if len(value) != count:
            raise ScenarioError(count_message(path, value, count))
        return [(f"{path}[{i}]", item) for i, item in enumerate(value)]
    return [(path, value)]


def _check_schedule(path: str, value, *, positive: bool) -> None:
    """Checks a schedule; ``positive``: initial and final must be > 0."""
    schedule = as_schedule(value)
    _check_choice(f"{path}.profile", schedule.profile, PROFILES)
    values = [("initial", schedule.initial)]
    if schedule.final is not None:
        values.append(("final", schedule.final))
    for key, number in values:
        if positive:
            _check_positive(f"{path}.{key}", number)
        else:
            _check_finite(f"{path}.{key}", number)
    if schedule.profile != "constant":
        _check_positive(f"{path}.rate", schedule.rate)
    elif schedule.final_value() != schedule.initial:
        _fail(
            f"{path}.profile",
            f"exponential or rational when final ({schedule.final!r}) differs "
            f"from initial ({schedule.initial!r})",
            schedule.profile,
        )


def _validate_robots(robots: Robots) -> None:
    _check_integer("robots.count", robots.count, 1)
    n = robots.count
    if n > MAX_ROBOTS:
        _fail("robots.count", f"<= {MAX_ROBOTS}", n)
    _check_choice("robots.drive", robots.drive, DRIVES)
    for path, value in _entries("robots.mass", robots.mass, n):
        _check_positive(path, value)
    for path, value in _entries(
        "robots.rotational_inertia", robots.rotational_inertia, n
    ):
        _check_positive(path, value)
    _check_positive("robots.wheel_radius", robots.wheel_radius)
    _check_positive("robots.half_wheel_base", robots.half_wheel_base)
    positions = robots.initial_position
    if len(positions) != 0:
        if len(positions) != n:
            raise ScenarioError(count_message("robots.initial_position", positions, n))
        for i, position in enumerate(positions):
            path = f"robots.initial_position[{i}]"
            if not (is_sequence(position) and len(position) == 2):
                _fail(path, "a pair [x, y]", position)
            for k, coordinate in enumerate(position):
                _check_finite(f"{path}[{k}]", coordinate)
    for path, value in _entries(
        "robots.initial_heading_deg", robots.initial_heading_deg, n
    ):
        _check_finite(path, value)
    for name in ("max_force", "max_heading_torque"):
        for path, value in _entries(
            f"robots.{name}", getattr(robots, name), n, allow_empty=True
        ):
            _check_positive(path, value)


def _validate_formation(formation: Formation, count: int) -> None:
    _check_schedule("formation.a", formation.a, positive=True)
    _check_schedule("formation.b", formation.b, positive=True)
    _check_schedule("formation.m", formation.m, positive=True)
    phases = formation.phase_deg
    if len(phases) != 0 and len(phases) != count:
        raise ScenarioError(count_message("formation.phase_deg", phases, count))
    for i, phase in enumerate(phases):
        _check_schedule(f"formation.phase_deg[{i}]", phase, positive=False)
    _check_schedule("formation.center_x", formation.center_x, positive=False)
    _check_schedule("formation.center_y", formation.center_y, positive=False)
    _check_choice("formation.coupling", formation.coupling, COUPLINGS)
    tolerance = formation.axis_tolerance_deg
    if not (_finite(tolerance) and 0 < tolerance < 45):
        _fail("formation.axis_tolerance_deg", "in (0, 45)", tolerance)


def _validate_controller(controller: Controller, count: int, duration) -> None:
    _check_choice("controller.mode", controller.mode, MODES)
    _check_positive("controller.period", controller.period)
    if controller.period > duration:
        _fail("controller.period", f"<= duration = {duration!r}", controller.period)
    _check_choice("controller.topology", controller.topology, TOPOLOGIES)
    least = 3 if controller.topology == "ring" else 2
    if count < least:
        _fail(
            "robots.count",
            f">= {least} for controller.topology = {controller.topology}",
            count,
        )
    _validate_edges(controller, count)
    _check_nonnegative("controller.beta", controller.beta)
    _check_positive("controller.Lambda", controller.Lambda)
    _check_nonnegative("controller.K_eps", controller.K_eps)
    for path, value in _entries("controller.K_r", controller.K_r, count):
        _check_positive(path, value)
    _check_nonnegative("controller.k_p", controller.k_p)
    _check_nonnegative("controller.k_v", controller.k_v)
    _check_choice(
        "controller.heading_target", controller.heading_target, HEADING_TARGETS
    )
    _check_positive("controller.heading_deadband", controller.heading_deadband)
    _check_positive(
        "controller.heading_velocity_deadband", controller.heading_velocity_deadband
    )
    # 0 turns adaptation off; V divides by it (eq. 29), so a positive gain
    # must not be so small that the division overflows.
    gain = controller.adaptation_gain
    if not (gain == 0 or (_finite(gain) and SMALLEST <= gain <= LARGEST)):
        _fail(
            "controller.adaptation_gain", f"0 or in [{SMALLEST:g}, {LARGEST:g}]", gain
        )
    for path, value in _entries(
        "controller.initial_mass_estimate",
        controller.initial_mass_estimate,
        count,
        allow_empty=True,
    ):
        _check_nonnegative(path, value)
    for path, value in _entries(
        "controller.rotational_inertia_estimate",
        controller.rotational_inertia_estimate,
        count,
        allow_empty=True,
    ):
        _check_positive(path, value)


def _validate_anti_windup(scenario) -> None:
    controller = scenario.controller
    _check_choice("controller.anti_windup", controller.anti_windup, ANTI_WINDUP)
    _check_positive("controller.anti_windup_gain", controller.anti_windup_gain)
    clipped = np.any(np.isfinite(scenario.max_forces()))
    if controller.anti_windup != "none" and not clipped:
        if not scenario.safety.min_distance > 0:
            raise ScenarioError(
                f"controller.anti_windup = {controller.anti_windup} needs "
                "robots.max_force or safety.min_distance (without either "
                "nothing is clipped), got robots.max_force = "
                f"{show(scenario.robots.max_force)}"
            )


def _validate_safety(scenario) -> None:
    safety = scenario.safety
    _check_nonnegative("safety.min_distance", safety.min_distance)
    _check_positive("safety.gain", safety.gain)
    radius = safety.min_distance
    if radius == 0:
        return
    for path, value, needed in (
        ("robots.drive", scenario.robots.drive, "point_mass"),
        ("controller.mode", scenario.controller.mode, "sampled"),
    ):
        if value != needed:
            raise ScenarioError(
                f"safety.min_distance > 0 needs {path}: {needed}, got {value!r}"
            )
    from drake_formation.model.formation import make_formation

    n = scenario.robots.count
    # Only the positions: a coupling singular at t = 0 is check_scenario's.
    with np.errstate(all="ignore"):
        desired = make_formation(scenario.formation, n).reference(0.0).q_desired
    starts = {"the desired positions at t = 0": desired}
    if scenario.initial_positions() is not None:
        starts["robots.initial_position"] = scenario.initial_positions()
    for what, q in starts.items():
        i, j = np.triu_indices(n, k=1)
        distance = np.linalg.norm(q[i] - q[j], axis=1)
        if len(distance) and distance.min() < radius:
            k = int(np.argmin(distance))
            raise ScenarioError(
                f"safety.min_distance must be <= {distance[k]:.6g} m, the "
                f"distance of robots {i[k]} and {j[k]} in {what}, got {radius!r}"
            )


def _validate_edges(controller: Controller, count: int) -> None:
    """controller.edges: with topology graph, pairs of distinct robot
    indices, each pair once, joining every robot; otherwise empty."""
    edges = controller.edges
    if controller.topology != "graph":
        if edges:
            raise ScenarioError(
                "controller.edges is read only with controller.topology: graph, "
                f"got topology {controller.topology!r} and edges {show(edges)}"
            )
        return
    if not edges:
        _fail("controller.edges", "a list of [i, j] for topology graph", edges)
    seen = {}
    for k, edge in enumerate(edges):
        path = f"controller.edges[{k}]"
        if len(edge) != 2:
            _fail(path, "a pair [i, j] of robot indices", edge)
        for m, robot in enumerate(edge):
            _check_integer(f"{path}[{m}]", robot, 0, count)
        if edge[0] == edge[1]:
            _fail(path, "two different robots", edge)
        key = frozenset(edge)
        if key in seen:
            _fail(
                path, f"a pair not already given (controller.edges[{seen[key]}])", edge
            )
        seen[key] = k
    # Connected: a breadth-first search from robot 0 reaches every robot.
    reached, frontier = {0}, [0]
    while frontier:
        i = frontier.pop()
        for edge in edges:
            for a, b in (edge, edge[::-1]):
                if a == i and b not in reached:
                    reached.add(b)
                    frontier.append(b)
    if len(reached) < count:
        missing = sorted(set(range(count)) - reached)
        raise ScenarioError(
            "controller.edges must connect every robot (Theorem 1 needs a "
            f"connected graph), got robots {show(missing)} not reached from "
            "robot 0"
        )


def _validate_network(scenario) -> None:
    network, n = scenario.network, scenario.robots.count
    _check_integer("network.delay_steps", network.delay_steps, 0)
    if network.link_timeout is not None:
        _check_positive("network.link_timeout", network.link_timeout)
    for k, drop in enumerate(network.drops):
        path = f"network.drops[{k}]"
        _check_integer(f"{path}.robot", drop.robot, 0, n)
        _check_choice(f"{path}.neighbor", drop.neighbor, NEIGHBORS)
        _check_time(f"{path}.start", drop.start, scenario.duration)
        if not (_finite(drop.end) and drop.end > drop.start):
            _fail(f"{path}.end", f"> start = {drop.start!r}", drop.end)
    if network.drops and scenario.controller.topology == "graph":
        raise ScenarioError(
            "network.drops name the ring's neighbours (prev, next): they need "
            "controller.topology ring or chain, got graph"
        )
    uses_network = network.delay_steps > 0 or network.drops
    if uses_network and scenario.controller.mode != "sampled":
        raise ScenarioError(
            "network delays and drops need controller.mode: sampled, got "
            f"{scenario.controller.mode!r}"
        )


def _check_time(path: str, value, duration) -> None:
    if not (_finite(value) and 0 <= value <= duration):
        _fail(path, f"in [0, duration = {duration!r}]", value)


def _validate_repair(scenario) -> None:
    """planner.repair keeps per-link integrals, updated at the samples."""
    if not scenario.planner.repair:
        return
    ctrl = scenario.controller
    if ctrl.mode != "sampled":
        raise ScenarioError(
            f"planner.repair needs controller.mode: sampled, got {ctrl.mode!r}"
        )
    if ctrl.anti_windup != "none":
        raise ScenarioError(
            "planner.repair cannot be combined with controller.anti_windup, got "
            f"{ctrl.anti_windup!r}"
        )


def _validate_planner(planner: Planner, count: int, duration) -> None:
    scheduled = {}
    for k, fault in enumerate(planner.faults):
        path = f"planner.faults[{k}]"
        _check_integer(f"{path}.robot", fault.robot, 0, count)
        _check_time(f"{path}.time", fault.time, duration)
        _check_nonnegative(f"{path}.actuator_gain", fault.actuator_gain)
        # Two faults of one robot at one time would contradict each other.
        first = scheduled.setdefault((fault.robot, fault.time), k)
        if first != k:
            _fail(
                f"{path}.time",
                f"other than that of planner.faults[{first}] of the same robot "
                f"{fault.robot}",
                fault.time,
            )
    abandoned = set()
    for k, abandon in enumerate(planner.abandon):
        path = f"planner.abandon[{k}]"
        _check_integer(f"{path}.robot", abandon.robot, 0, count)
        if abandon.robot in abandoned:
            _fail(
                f"{path}.robot",
                "a robot not abandoned before (each at most once)",
                abandon.robot,
            )
        abandoned.add(abandon.robot)
        _check_time(f"{path}.time", abandon.time, duration)
    _check_nonnegative("planner.detect_position_error", planner.detect_position_error)
    _check_nonnegative("planner.detect_dwell", planner.detect_dwell)


def _validate_simulator_config(config: SimulatorConfig) -> None:
    _check_choice(
        "simulator_config.integration_scheme",
        config.integration_scheme,
        GetIntegrationSchemes(),
    )
    _check_positive("simulator_config.max_step_size", config.max_step_size)
    _check_positive("simulator_config.accuracy", config.accuracy)
    if config.start_time != 0:
        # simulate() starts every run at t = 0; another start would be ignored.
        _fail(
            "simulator_config.start_time", "0 (runs start at t = 0)", config.start_time
        )
    _check_nonnegative(
        "simulator_config.target_realtime_rate", config.target_realtime_rate
    )


def _validate_run_size(scenario: Scenario) -> None:
    """Raises ScenarioError for a run too long or too big to compute (the
    limits MAX_STEPS, MAX_ROBOT_STEPS and MAX_PACED_WALL_TIME)."""
    duration, count = scenario.duration, scenario.robots.count
    config = scenario.simulator_config
    steps = [
        ("simulator_config.max_step_size", config.max_step_size, "integration steps"),
        ("log_period", scenario.log_period, "log samples"),
    ]
    if scenario.controller.mode == "sampled":
        steps.insert(0, ("controller.period", scenario.controller.period, "periods"))
    for path, step, what in steps:
        if duration / step > MAX_STEPS:
            _fail(
                path,
                f">= duration / {MAX_STEPS:g} = {duration / MAX_STEPS:g} s (at "
                f"most {MAX_STEPS:g} {what} in duration = {duration!r} s)",
                step,
            )
    if scenario.controller.mode == "sampled":
        # Each robot holds delay_steps samples of its neighbours; a delay
        # longer than the run would deliver nothing.
        periods = math.floor(duration / scenario.controller.period + 1e-9)
        if scenario.network.delay_steps > periods:
            _fail(
                "network.delay_steps",
                f"<= duration / controller.period = {periods} (the run's "
                "control periods)",
                scenario.network.delay_steps,
            )
    path, step, _ = min(steps, key=lambda entry: entry[1])
    robot_steps = count * duration / step
    if robot_steps > MAX_ROBOT_STEPS:
        raise ScenarioError(
            f"robots.count x duration / {path} must be <= {MAX_ROBOT_STEPS:g} "
            f"(robot-steps), got {count} x {duration!r} / {step!r} = {robot_steps:g}"
        )
    rate = config.target_realtime_rate
    if rate > 0 and duration / rate > MAX_PACED_WALL_TIME:
        _fail(
            "simulator_config.target_realtime_rate",
            f"0 (unpaced) or >= duration / {MAX_PACED_WALL_TIME:g} s = "
            f"{duration / MAX_PACED_WALL_TIME:g} (a paced run must end within "
            "a day)",
            rate,
        )


def _check_per_robot_counts(scenario: Scenario) -> None:
    """Raises ScenarioError naming every per-robot list whose length is not
    robots.count (after a ``--set robots.count=N`` on a scenario written for
    another count, all of them need changing, not just the first)."""
    n = scenario.robots.count
    wrong = []
    for path, alternatives in PER_ROBOT_FIELDS.items():
        section, name = path.split(".")
        value = getattr(getattr(scenario, section), name)
        empty_ok = "[]" in alternatives
        if is_sequence(value) and len(value) != n and (len(value) or not empty_ok):
            wrong.append(
                f"{path} has {len(value)} entries (give {n}, or {alternatives})"
            )
    if wrong:
        raise ScenarioError(
            f"robots.count is {n}, but per-robot lists have other lengths: "
            f"{'; '.join(wrong)}"
        )


def _check_distribution(path: str, value) -> None:
    """Checks that a distribution (a number or a pydrake schema one) can be
    drawn from: finite parameters, stddev >= 0, min <= max, values given."""
    if isinstance(value, Gaussian):
        _check_finite(f"{path}.mean", value.mean)
        _check_nonnegative(f"{path}.stddev", value.stddev)
    elif isinstance(value, Uniform):
        _check_finite(f"{path}.min", value.min)
        _check_finite(f"{path}.max", value.max)
        if not value.min <= value.max:
            _fail(f"{path}.max", f">= {path}.min = {value.min!r}", value.max)
    elif isinstance(value, UniformDiscrete):
        if len(value.values) == 0:
            _fail(f"{path}.values", "a non-empty list", list(value.values))
        for k, item in enumerate(value.values):
            _check_finite(f"{path}.values[{k}]", item)
    elif isinstance(value, Deterministic):
        _check_finite(f"{path}.value", value.value)
    else:
        _check_finite(path, value)


def _validate_uncertainty(uncertainty: Uncertainty) -> None:
    for field in dataclasses.fields(uncertainty):
        if field.name != "controller":
            _check_distribution(
                f"uncertainty.{field.name}", getattr(uncertainty, field.name)
            )
    for field in dataclasses.fields(uncertainty.controller):
        value = getattr(uncertainty.controller, field.name)
        if value is not None:
            _check_distribution(f"uncertainty.controller.{field.name}", value)


def validate(scenario: Scenario) -> None:
    """Raises ScenarioError for the first out-of-range or inconsistent field.

    The message reads ``<path> must be <rule>, got <value>``, or names the
    expected number of entries of a per-robot list. Besides signs, ranges and
    consistency, it enforces the limits that keep a run computable: numbers
    within [-1e9, 1e9], positive ones at least 1e-9, at most 100000 robots,
    10^7 control periods, integration steps or log samples, 10^8
    robot-steps (see ``LARGEST`` and the other limits above).
    """
    _check_positive("duration", scenario.duration)
    duration = scenario.duration
    _check_integer("robots.count", scenario.robots.count, 1)
    _check_per_robot_counts(scenario)
    _validate_robots(scenario.robots)
    count = scenario.robots.count
    _validate_formation(scenario.formation, count)
    _validate_controller(scenario.controller, count, duration)
    _validate_planner(scenario.planner, count, duration)
    _validate_simulator_config(scenario.simulator_config)
    _check_positive("log_period", scenario.log_period)
    if scenario.log_period > duration:
        # The log would hold t = 0 only.
        _fail("log_period", f"<= duration = {duration!r}", scenario.log_period)
    _check_choice("build", scenario.build, BUILDS)
    _check_positive("runaway_position_error", scenario.runaway_position_error)
    _validate_network(scenario)
    _validate_safety(scenario)
    _validate_anti_windup(scenario)
    _validate_repair(scenario)
    _check_nonnegative(
        "measurement.position_noise", scenario.measurement.position_noise
    )
    _check_nonnegative(
        "measurement.velocity_noise", scenario.measurement.velocity_noise
    )
    noisy = scenario.measurement.position_noise > 0 or (
        scenario.measurement.velocity_noise > 0
    )
    if noisy and scenario.controller.mode != "sampled":
        raise ScenarioError(
            "measurement noise needs controller.mode: sampled (noise is drawn "
            f"per control sample), got {scenario.controller.mode!r}"
        )
    if scenario.controller.mode == "sampled":
        period = scenario.controller.period
        ratio = round(scenario.log_period / period)
        error = abs(scenario.log_period - ratio * period)
        if ratio < 1 or error > _MULTIPLE_RTOL * scenario.log_period:
            _fail(
                "log_period",
                "a positive integer multiple of controller.period = "
                f"{period!r} in sampled mode",
                scenario.log_period,
            )
    _check_integer("random_seed", scenario.random_seed, 0)
    _validate_uncertainty(scenario.uncertainty)
    _validate_run_size(scenario)
