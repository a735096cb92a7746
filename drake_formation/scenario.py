"""Scenarios: typed dataclasses, YAML loading, overrides and validation.

A scenario file is YAML whose top-level keys are scenario names; each value
is one scenario, loaded into :class:`Scenario` with
``pydrake.common.yaml.yaml_load_typed`` (unknown keys are errors). Root keys
that begin with an underscore are private (YAML anchors to share parts) and
are not scenarios. A file whose top-level keys are the fields of
:class:`Scenario` (``duration``, ``robots``, ...) holds one unnamed scenario,
named after the file's stem; this is what :func:`scenario_to_yaml` writes
without a name.

Loading runs in three steps, so that every error names the dotted path of the
field and the bad value in one line (:class:`ScenarioError`):

1. the raw YAML (after ``KEY=VALUE`` overrides) is checked against the
   dataclass type hints: unknown keys, wrong types, null and non-finite
   numbers; integers written for real-valued fields become floats;
2. ``yaml_load_typed`` builds the dataclasses, starting from a
   ``SimulatorConfig`` whose defaults depend on ``controller.mode``;
3. schedules written as bare numbers become constant :class:`Schedule`
   instances, and :func:`validate` checks ranges and sizes.

Robot indices are zero-based. Angles in the files are in degrees; the
accessors on :class:`Scenario` return radians.
"""

import copy
import dataclasses
import difflib
import importlib.resources
import math
import os
import re
import reprlib
import typing
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.schema import (
    Deterministic,
    Gaussian,
    Uniform,
    UniformDiscrete,
)
from pydrake.common.yaml import (
    yaml_dump,
    yaml_dump_typed,
    yaml_load_data,
    yaml_load_typed,
)
from pydrake.systems.analysis import GetIntegrationSchemes, SimulatorConfig

from drake_formation.schedules import PROFILES, Schedule, degrees

DRIVES = ("point_mass", "differential_drive")
COUPLINGS = ("inverse_shape", "curve_frame")
MODES = ("sampled", "continuous")
BUILDS = ("per_robot", "fleet")
TOPOLOGIES = ("ring", "chain")
HEADING_TARGETS = ("goal", "velocity")

# Relative tolerance for "log_period is an integer multiple of period".
_MULTIPLE_RTOL = 1e-9

# Limits that keep a run computable; they are not physical limits, and every
# scenario of interest lies far inside them. Every real number is at most
# _LARGEST in magnitude and a quantity that must be > 0 is at least _SMALLEST
# (in its unit), so that products, squares and reciprocals of a few of them
# (M c^-1 u', 1/m, a^2 + b^2, rate^2) stay finite. A run has at most
# _MAX_ROBOTS robots, at most _MAX_STEPS control periods, integration steps
# (duration / max_step_size) or log samples, and at most _MAX_ROBOT_STEPS
# robots x steps (what the logger holds: about 100 bytes per robot-step).
# A run paced by simulator_config.target_realtime_rate must finish within
# _MAX_PACED_WALL_TIME seconds of wall time.
_LARGEST = 1e9
_SMALLEST = 1e-9
_MAX_ROBOTS = 100_000
_MAX_STEPS = 10_000_000
_MAX_ROBOT_STEPS = 100_000_000
_MAX_PACED_WALL_TIME = 86_400.0
# The longest scenario file, YAML text or --set VALUE: PyYAML's pure-Python
# parser takes about 5 s per MB, twice (reading, then loading the typed data).
_MAX_DOCUMENT_CHARS = 1_000_000

# Error messages show at most this much of a value (YAML aliases can nest a
# list that would print as gigabytes).
_SHOW = reprlib.Repr()
_SHOW.maxlevel, _SHOW.maxlist, _SHOW.maxdict = 3, 12, 8
_SHOW.maxstring = _SHOW.maxlong = _SHOW.maxother = 80

# PyYAML reads YAML 1.1, where `1e-3` (no dot) is a string, not a float; such
# strings are accepted wherever a number is expected.
_EXPONENT_NUMBER = re.compile(r"[-+]?(\d+(\.\d*)?|\.\d+)[eE][-+]?\d+")


class ScenarioError(ValueError):
    """A scenario is malformed; the message names the field path and value."""


def _required():
    """Marks a dataclass field that a YAML mapping must spell out."""
    return {"required": True}


@dataclasses.dataclass
class Robots:
    """The robots: how many, their dynamics and how they start."""

    # Number of robots n.
    count: int = 20
    # Dynamics: point_mass (eq. 1) or differential_drive (eqs. 44-48).
    drive: str = "point_mass"
    # Mass m_i, kg; one number or one per robot; M_i = m_i I.
    mass: list[float] | float = 1.0
    # Rotational inertia I_i, kg m^2; one number or one per robot.
    rotational_inertia: list[float] | float = 0.1
    # Wheel radius r, m (differential_drive; a Pioneer 3-DX wheel).
    wheel_radius: float = 0.0975
    # Half the wheel base R, m (differential_drive; a Pioneer 3-DX).
    half_wheel_base: float = 0.165
    # differential_drive: whether the wheels roll without slipping sideways
    # (true: a real robot, it moves along its heading; pair it with
    # controller.heading_target: velocity. false: eq. 1 literally, as the paper
    # models it; nothing resists a sideways velocity).
    no_slip: bool = False
    # Initial positions [[x, y], ...], m; empty: the desired position at t = 0.
    initial_position: list[list[float]] = dataclasses.field(default_factory=list)
    # Initial heading, deg; one number or one per robot. Robots start at rest.
    initial_heading_deg: list[float] | float = 0.0
    # Actuator saturation: the largest |force| a robot's actuators deliver, N;
    # one number or one per robot; empty: no limit.
    max_force: list[float] | float = dataclasses.field(default_factory=list)
    # The largest |heading torque|, N m; one number or one per robot; empty:
    # no limit.
    max_heading_torque: list[float] | float = dataclasses.field(default_factory=list)


@dataclasses.dataclass
class Formation:
    """The generalized superellipse (eqs. 33-34) and the coupling c_i.

    Every shape parameter is a schedule (see ``drake_formation.schedules``);
    a bare number is a constant schedule.
    """

    # Radius along x, m.
    a: Schedule | float = dataclasses.field(
        default_factory=lambda: Schedule(initial=2.0)
    )
    # Radius along y, m.
    b: Schedule | float = dataclasses.field(
        default_factory=lambda: Schedule(initial=1.0)
    )
    # Exponent m, dimensionless: 1 ellipse, < 1 rounded rectangle, > 1 diamond.
    m: Schedule | float = dataclasses.field(
        default_factory=lambda: Schedule(
            initial=1.0, final=0.125, profile="exponential", rate=1.0
        )
    )
    # Each robot's angle phi_i, deg, one schedule per robot;
    # empty: 360 (i + 0.5) / count: evenly spaced, off the axes when count is a
    # multiple of 4 (other counts put a robot on an axis, which inverse_shape
    # refuses).
    phase_deg: list[Schedule | float] = dataclasses.field(default_factory=list)
    # Centre x, m.
    center_x: Schedule | float = dataclasses.field(default_factory=Schedule)
    # Centre y, m.
    center_y: Schedule | float = dataclasses.field(default_factory=Schedule)
    # Coupling c_i: inverse_shape (eq. 37, singular on the axes) or
    # curve_frame (unit tangent and normal of the curve, never singular).
    coupling: str = "inverse_shape"
    # Closest an angle may come to an axis under inverse_shape, deg.
    axis_tolerance_deg: float = 1.0


@dataclasses.dataclass
class Controller:
    """The synchronous controller (eqs. 8-13), heading (23), adaptation (28-29)."""

    # sampled (zero-order hold at `period`) or continuous.
    mode: str = "sampled"
    # Sampling period, s (sampled).
    period: float = 0.005
    # Neighbour graph: ring, or chain (Remark 2: eps_n = 0).
    topology: str = "ring"
    # Synchronization integral gain beta, 1/s.
    beta: float = 15.0
    # Lambda, 1/s.
    Lambda: float = 35.0
    # Synchronization gain K_eps, N/m (times I).
    K_eps: float = 10.0
    # K_r, N s/m (times I); one number or one per robot.
    K_r: list[float] | float = 120.0
    # Heading proportional gain k_p, 1/s^2.
    k_p: float = 10.0
    # Heading derivative gain k_v, 1/s.
    k_v: float = 10.0
    # What the heading controller turns each robot toward: goal (its desired
    # position, eq. 23) or velocity (the velocity c^{-1} u of eq. 10 that
    # the synchronous law steers it to; see law.velocity_heading_law).
    heading_target: str = "goal"
    # Below this position error the desired heading is held, m (goal).
    heading_deadband: float = 0.001
    # Below this |c^{-1} u| the desired heading is held, m/s (velocity).
    heading_velocity_deadband: float = 0.001
    # Adaptation gain Gamma, kg^2 s / m^2 (times I); > 0 turns on eqs. 28-29.
    adaptation_gain: float = 0.0
    # Initial mass estimate, kg; one number or one per robot;
    # empty: the true mass.
    initial_mass_estimate: list[float] | float = dataclasses.field(default_factory=list)
    # The rotational inertia the heading controller uses, kg m^2; one number
    # or one per robot; empty: the true inertia.
    rotational_inertia_estimate: list[float] | float = dataclasses.field(
        default_factory=list
    )


@dataclasses.dataclass
class Fault:
    """From ``time`` on, robot ``robot``'s actuators deliver ``actuator_gain``
    times the commanded force and torque."""

    # Robot index, zero-based.
    robot: int = dataclasses.field(default=0, metadata=_required())
    # Start of the fault, s.
    time: float = dataclasses.field(default=0.0, metadata=_required())
    # Factor on the commanded force and torque, dimensionless (0: dead).
    actuator_gain: float = dataclasses.field(default=0.0, metadata=_required())


@dataclasses.dataclass
class Abandon:
    """From ``time`` on, the planner abandons robot ``robot`` (Remark 3): its
    neighbours treat it as a virtual robot with zero position error."""

    # Robot index, zero-based.
    robot: int = dataclasses.field(default=0, metadata=_required())
    # Time of abandonment, s.
    time: float = dataclasses.field(default=0.0, metadata=_required())


@dataclasses.dataclass
class Planner:
    """Events the high-level planner injects or decides."""

    # Actuator faults.
    faults: list[Fault] = dataclasses.field(default_factory=list)
    # Abandoned robots; each robot at most once.
    abandon: list[Abandon] = dataclasses.field(default_factory=list)
    # Automatic malfunction detection: a robot whose position error stays
    # above detect_position_error (m) for detect_dwell (s) is abandoned
    # (Remark 3) from the next control sample on; 0 turns detection off.
    detect_position_error: float = 0.0
    detect_dwell: float = 0.1


# A number, or a pydrake schema distribution written with its YAML tag:
# !Deterministic {value}, !Gaussian {mean, stddev}, !Uniform {min, max},
# !UniformDiscrete {values}. A bare number is deterministic.
Distribution = float | Deterministic | Gaussian | Uniform | UniformDiscrete
DISTRIBUTIONS = (Deterministic, Gaussian, Uniform, UniformDiscrete)


@dataclasses.dataclass
class ControllerUncertainty:
    """Controller gains drawn once per Monte Carlo sample (null: the gain in
    ``controller``)."""

    beta: Distribution | None = None  # 1/s
    Lambda: Distribution | None = None  # 1/s
    K_eps: Distribution | None = None  # N/m
    K_r: Distribution | None = None  # N s/m, all robots
    k_p: Distribution | None = None  # 1/s^2
    k_v: Distribution | None = None  # 1/s
    adaptation_gain: Distribution | None = None


NEIGHBORS = ("prev", "next")


@dataclasses.dataclass
class LinkDrop:
    """Robot ``robot`` receives nothing from its neighbour ``neighbor``
    (``prev``: robot i-1, ``next``: robot i+1) over [start, end)."""

    robot: int = dataclasses.field(default=0, metadata={"required": True})
    neighbor: str = dataclasses.field(default="next", metadata={"required": True})
    start: float = dataclasses.field(default=0.0, metadata={"required": True})  # s
    end: float = dataclasses.field(default=0.0, metadata={"required": True})  # s


@dataclasses.dataclass
class Network:
    """How neighbour measurements travel between robots (sampled mode).

    A robot whose link is down uses the last measurement it received (a
    hold); once the link has been down longer than ``link_timeout`` (or if
    nothing was ever received) it treats that neighbour as virtual
    (c e = 0, Remark 3) until the link returns.
    """

    # Neighbour measurements arrive this many control periods late; a robot
    # pairs them with the neighbour's reference of the same (past) time.
    delay_steps: int = 0
    # Interrupted links.
    drops: list[LinkDrop] = dataclasses.field(default_factory=list)
    # Longest hold, s; null: hold as long as the link is down.
    link_timeout: float | None = None


@dataclasses.dataclass
class Measurement:
    """What each robot reads of itself and of its two ring neighbours.

    Every reading (own and neighbours' positions and velocities, each robot
    separately) gets independent Gaussian noise at every control sample,
    drawn from a generator seeded by ``random_seed``. Sampled mode only.
    """

    # Standard deviation of the noise on each position coordinate read, m.
    position_noise: float = 0.0
    # Standard deviation of the noise on each velocity coordinate read, m/s.
    velocity_noise: float = 0.0


@dataclasses.dataclass
class Uncertainty:
    """What a Monte Carlo study draws for each sample (drake_formation.montecarlo).

    Per-robot quantities are drawn independently for every robot. A plain
    simulation ignores this section.
    """

    # True mass = robots.mass x this factor, per robot; the controller keeps
    # the nominal mass (unless adaptive or initial_mass_estimate says else).
    mass_scale: Distribution = 1.0
    # True rotational inertia = robots.rotational_inertia x this, per robot.
    rotational_inertia_scale: Distribution = 1.0
    # Offset added to each robot's initial x and y (each drawn), m.
    initial_position_offset: Distribution = 0.0
    # Offset added to each robot's initial heading, deg.
    initial_heading_offset_deg: Distribution = 0.0
    # Each robot's actuator gain from t = 0 (scheduled faults still apply).
    actuator_gain: Distribution = 1.0
    # Controller gains.
    controller: ControllerUncertainty = dataclasses.field(
        default_factory=ControllerUncertainty
    )


def default_simulator_config(*, mode: str, period: float) -> SimulatorConfig:
    """Returns the SimulatorConfig used when the scenario does not say.

    ``sampled``: second-order Runge-Kutta at a fixed step of ``period`` (s),
    exact for a point mass under a held command. ``continuous``: third-order
    Runge-Kutta with error control, accuracy 1e-6, steps of at most 0.01 s.
    """
    if mode == "sampled":
        return SimulatorConfig(
            integration_scheme="runge_kutta2",
            max_step_size=period,
            use_error_control=False,
        )
    if mode == "continuous":
        return SimulatorConfig(
            integration_scheme="runge_kutta3",
            max_step_size=0.01,
            accuracy=1e-6,
            use_error_control=True,
        )
    raise ScenarioError(
        f"controller.mode must be one of {', '.join(MODES)}, got {_show(mode)}"
    )


def _default_scenario_simulator_config() -> SimulatorConfig:
    controller = Controller()
    return default_simulator_config(mode=controller.mode, period=controller.period)


@dataclasses.dataclass
class Scenario:
    """One run: robots, formation, controller, planner events and simulator."""

    # Simulated time, s.
    duration: float = 10.0
    # The robots (units per field of Robots).
    robots: Robots = dataclasses.field(default_factory=Robots)
    # The desired formation (units per field of Formation).
    formation: Formation = dataclasses.field(default_factory=Formation)
    # Gains and sampling (units per field of Controller).
    controller: Controller = dataclasses.field(default_factory=Controller)
    # Faults and abandonment (robot indices, times in s).
    planner: Planner = dataclasses.field(default_factory=Planner)
    # What Monte Carlo studies draw per sample (ignored by a plain run).
    uncertainty: Uncertainty = dataclasses.field(default_factory=Uncertainty)
    # Measurement noise on what the controllers read.
    measurement: Measurement = dataclasses.field(default_factory=Measurement)
    # Delays and dropped links between neighbours.
    network: Network = dataclasses.field(default_factory=Network)
    # A robot farther than this from its desired position stops the run as a
    # runaway (the result is written, marked incomplete), m.
    runaway_position_error: float = 100.0
    # Integrator settings (pydrake SimulatorConfig; step sizes in s). Unwritten
    # fields take the defaults of `default_simulator_config` for the mode.
    simulator_config: SimulatorConfig = dataclasses.field(
        default_factory=_default_scenario_simulator_config
    )
    # Period of the logged samples, s.
    log_period: float = 0.005
    # Seed for Monte Carlo studies (reserved), non-negative integer.
    random_seed: int = 0
    # How the diagram is built: per_robot (a sub-Diagram per robot, the
    # readable form) or fleet (one system each for all plants, all sync
    # controllers and all heading controllers; the same law, faster).
    build: str = "per_robot"

    def __eq__(self, other):
        # SimulatorConfig compares by identity; compare its fields instead.
        if other.__class__ is not self.__class__:
            return NotImplemented
        return all(
            _plain(getattr(self, field.name)) == _plain(getattr(other, field.name))
            for field in dataclasses.fields(self)
        )

    def masses(self) -> np.ndarray:
        """Returns each robot's mass m_i (kg), shape (n,); M_i = m_i I."""
        return _per_robot("robots.mass", self.robots.mass, self.robots.count)

    def rotational_inertias(self) -> np.ndarray:
        """Returns each robot's rotational inertia I_i (kg m^2), shape (n,)."""
        return _per_robot(
            "robots.rotational_inertia",
            self.robots.rotational_inertia,
            self.robots.count,
        )

    def K_r_values(self) -> np.ndarray:
        """Returns each robot's gain K_r,i (N s/m, times I), shape (n,)."""
        return _per_robot("controller.K_r", self.controller.K_r, self.robots.count)

    def initial_mass_estimates(self) -> np.ndarray:
        """Returns each robot's initial mass estimate (kg), shape (n,).

        An empty ``controller.initial_mass_estimate`` means the true masses.
        """
        value = self.controller.initial_mass_estimate
        if _is_sequence(value) and len(value) == 0:
            return self.masses()
        return _per_robot("controller.initial_mass_estimate", value, self.robots.count)

    def max_forces(self) -> np.ndarray:
        """Returns each robot's force limit (N), shape (n,); inf: none."""
        return self._limit("max_force")

    def max_heading_torques(self) -> np.ndarray:
        """Returns each robot's heading torque limit (N m), (n,); inf: none."""
        return self._limit("max_heading_torque")

    def _limit(self, name) -> np.ndarray:
        value = getattr(self.robots, name)
        if _is_sequence(value) and len(value) == 0:
            return np.full(self.robots.count, np.inf)
        return _per_robot(f"robots.{name}", value, self.robots.count)

    def rotational_inertia_estimates(self) -> np.ndarray:
        """Returns the inertia each heading controller uses (kg m^2), (n,).

        An empty ``controller.rotational_inertia_estimate`` means the true ones.
        """
        value = self.controller.rotational_inertia_estimate
        if _is_sequence(value) and len(value) == 0:
            return self.rotational_inertias()
        return _per_robot(
            "controller.rotational_inertia_estimate", value, self.robots.count
        )

    def initial_headings_rad(self) -> np.ndarray:
        """Returns each robot's initial heading theta_i(0) (rad), shape (n,)."""
        return np.radians(
            _per_robot(
                "robots.initial_heading_deg",
                self.robots.initial_heading_deg,
                self.robots.count,
            )
        )

    def initial_positions(self) -> np.ndarray | None:
        """Returns the initial positions (m), shape (n, 2), or None if the
        scenario starts every robot at its desired position."""
        value = self.robots.initial_position
        if len(value) == 0:
            return None
        positions = np.array(value, dtype=float)
        if positions.shape != (self.robots.count, 2):
            raise ScenarioError(
                f"robots.initial_position must hold robots.count = "
                f"{self.robots.count} entries [x, y], got {_show(value)}"
            )
        return positions

    def phase_schedules_rad(self) -> list[Schedule]:
        """Returns each robot's angle schedule phi_i(t) in radians (n entries).

        An empty ``formation.phase_deg`` means constant angles of
        360 (i + 0.5) / n degrees.
        """
        count = self.robots.count
        phases = self.formation.phase_deg
        if len(phases) == 0:
            return [
                degrees(Schedule(initial=360.0 * (i + 0.5) / count))
                for i in range(count)
            ]
        if len(phases) != count:
            raise ScenarioError(_count_message("formation.phase_deg", phases, count))
        return [degrees(_as_schedule(phase)) for phase in phases]


# ---------------------------------------------------------------------------
# Small helpers.


def _show(value) -> str:
    """Returns ``value`` as the user would recognize it from YAML, one line."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    text = _SHOW.repr(value.tolist() if isinstance(value, np.ndarray) else value)
    text = " ".join(text.split())
    return text if len(text) <= 80 else text[:77] + "..."


def _join(path: str, key) -> str:
    """Returns the dotted path of ``key`` inside ``path``."""
    return str(key) if not path else f"{path}.{key}"


def _one_line(error: Exception) -> str:
    return " ".join(str(error).split())


def _is_sequence(value) -> bool:
    return isinstance(value, list | tuple | np.ndarray)


def _is_number(value) -> bool:
    return isinstance(value, int | float | np.floating | np.integer) and not (
        isinstance(value, bool | np.bool_)
    )


def _plain(value):
    """Returns ``value`` comparable by ==: bound Drake structs (SimulatorConfig,
    distributions) and dataclasses holding them become tuples of fields."""
    if isinstance(value, (SimulatorConfig, *DISTRIBUTIONS)):
        fields = type(value).__fields__
        return (type(value).__name__, *(_plain(getattr(value, f.name)) for f in fields))
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return tuple(_plain(getattr(value, f.name)) for f in dataclasses.fields(value))
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value


def _as_schedule(value) -> Schedule:
    """Returns ``value`` as a Schedule; a bare number is a constant."""
    if isinstance(value, Schedule):
        return value
    return Schedule(initial=float(value))


def _count_message(path: str, value, count: int) -> str:
    return f"{path} has {len(value)} entries, expected robots.count = {count}"


def _per_robot(path: str, value, count: int) -> np.ndarray:
    """Returns a float array of shape (count,) from one number or a list."""
    if _is_sequence(value):
        if len(value) != count:
            raise ScenarioError(_count_message(path, value, count))
        return np.array(value, dtype=float)
    return np.full(count, float(value))


def _suggestion(path: str, key, known) -> str:
    close = difflib.get_close_matches(str(key), list(known), n=1)
    return f"; did you mean {_join(path, close[0])!r}?" if close else ""


# ---------------------------------------------------------------------------
# Step 1: the raw YAML against the dataclass type hints.


_UnionType = type(int | str)


def _struct_fields(schema) -> dict | None:
    """Returns {name: type} of a dataclass or a bound Drake struct, else None."""
    if dataclasses.is_dataclass(schema) and isinstance(schema, type):
        return typing.get_type_hints(schema)
    fields = getattr(schema, "__fields__", None)
    if isinstance(schema, type) and fields is not None:
        return {field.name: field.type for field in fields}
    return None


def _required_fields(schema) -> list[str]:
    if not dataclasses.is_dataclass(schema):
        return []
    return [f.name for f in dataclasses.fields(schema) if f.metadata.get("required")]


def _describe(schema) -> str:
    """Returns what a value of ``schema`` looks like in YAML, in words."""
    if schema is float:
        return "a number"
    if schema is int:
        return "an integer"
    if schema is str:
        return "a string"
    if schema is bool:
        return "true or false"
    if schema is type(None):
        return "null"
    if typing.get_origin(schema) is list:
        return "a list"
    if typing.get_origin(schema) in (typing.Union, _UnionType):
        return " or ".join(_describe(alt) for alt in typing.get_args(schema))
    if schema is Schedule:
        return "a schedule mapping {initial, final, profile, rate}"
    if schema in DISTRIBUTIONS:
        return f"!{schema.__name__} {{{', '.join(f.name for f in schema.__fields__)}}}"
    return "a mapping"


def _tag(value):
    """Returns a raw mapping's YAML tag without the '!', or None."""
    return value.get("_tag", "!")[1:] or None if isinstance(value, dict) else None


def _shape_matches(schema, value) -> bool:
    """Returns whether ``value`` has the YAML shape of ``schema``."""
    if isinstance(value, dict) and _tag(value) is not None:
        return getattr(schema, "__name__", None) == _tag(value)
    if schema is float:
        return _is_number(value) or (
            isinstance(value, str) and _EXPONENT_NUMBER.fullmatch(value) is not None
        )
    if schema is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if schema is str:
        return isinstance(value, str)
    if schema is bool:
        return isinstance(value, bool)
    if schema is type(None):
        return value is None
    if typing.get_origin(schema) is list:
        return isinstance(value, list)
    return isinstance(value, dict)


def _check_raw(value, schema, path: str):
    """Checks raw YAML data against ``schema`` and returns a normalized copy.

    Raises ScenarioError naming ``path`` for unknown or missing keys, wrong
    types, null and non-finite numbers. Integers for float fields become
    floats, and number strings such as ``1e-3`` become numbers.
    """
    where = path or "scenario"
    origin = typing.get_origin(schema)
    if origin in (typing.Union, _UnionType):
        for alternative in typing.get_args(schema):
            if _shape_matches(alternative, value):
                return _check_raw(value, alternative, path)
        raise ScenarioError(f"{where} must be {_describe(schema)}, got {_show(value)}")
    if not _shape_matches(schema, value):
        raise ScenarioError(f"{where} must be {_describe(schema)}, got {_show(value)}")
    if schema is float:
        try:
            number = float(value)
        except OverflowError:  # an integer beyond the float range
            number = math.inf
        if not math.isfinite(number):
            raise ScenarioError(f"{where} must be finite, got {_show(value)}")
        if abs(number) > _LARGEST:
            raise ScenarioError(
                f"{where} must be in [-{_LARGEST:g}, {_LARGEST:g}], got {_show(number)}"
            )
        return number
    if schema in (int, str, bool, type(None)):
        return value
    if origin is list:
        (item_schema,) = typing.get_args(schema)
        return [
            _check_raw(item, item_schema, f"{path}[{k}]")
            for k, item in enumerate(value)
        ]
    fields = _struct_fields(schema)
    if fields is None:
        raise NotImplementedError(f"unsupported schema type {schema!r} at {where}")
    result = {}
    if "_tag" in value:
        result["_tag"] = value["_tag"]
    for key, item in value.items():
        if key == "_tag":
            continue
        if key not in fields:
            raise ScenarioError(
                f"unknown key {_join(path, key)!r}{_suggestion(path, key, fields)}"
            )
        result[key] = _check_raw(item, fields[key], _join(path, key))
    for key in _required_fields(schema):
        if key not in value:
            raise ScenarioError(f"{_join(path, key)} is required")
    if schema is Schedule:
        # A schedule mapping is complete: unwritten keys take the Schedule
        # defaults, not those of the field's default schedule.
        result = {**dataclasses.asdict(Schedule()), **result}
    return result


# ---------------------------------------------------------------------------
# Overrides.


def _struct_alternative(schema):
    """Returns the struct type inside ``schema`` (itself or a Union member)."""
    if typing.get_origin(schema) in (typing.Union, _UnionType):
        for alternative in typing.get_args(schema):
            if _struct_fields(alternative) is not None:
                return alternative
        return None
    return schema if _struct_fields(schema) is not None else None


def _apply_override(raw: dict, override: str) -> None:
    """Applies one ``KEY=VALUE`` override (dotted KEY, YAML VALUE) to ``raw``."""
    if not isinstance(override, str):
        raise ScenarioError(
            f"override must be a 'KEY=VALUE' string, got {_show(override)}"
        )
    key, sep, value_text = override.partition("=")
    key = key.strip()
    if len(value_text) > _MAX_DOCUMENT_CHARS:
        raise ScenarioError(
            f"override {key!r}: VALUE must be at most {_MAX_DOCUMENT_CHARS:,} "
            f"characters, got {len(value_text):,}"
        )
    if not sep or not key:
        raise ScenarioError(
            f"override {override!r} must have the form KEY=VALUE, "
            "e.g. controller.beta=0"
        )
    try:
        value = yaml_load_data(value_text, private=True)
    except yaml.YAMLError as error:
        raise ScenarioError(
            f"override {override!r}: VALUE is not valid YAML: {_one_line(error)}"
        ) from error
    parts = key.split(".")
    node, schema, path = raw, Scenario, ""
    default = Scenario()
    for depth, part in enumerate(parts):
        fields = _struct_fields(schema)
        if part not in fields:
            raise ScenarioError(
                f"override {override!r}: unknown key {_join(path, part)!r}"
                f"{_suggestion(path, part, fields)}"
            )
        path = _join(path, part)
        if depth == len(parts) - 1:
            node[part] = value
            return
        sub_schema = _struct_alternative(fields[part])
        if sub_schema is None:
            raise ScenarioError(f"override {override!r}: {path} has no sub-keys")
        default = getattr(default, part, None)
        child = node.get(part, {})
        if sub_schema is Schedule and _is_number(child):
            # A schedule written as a bare number is {initial: number}.
            child = {"initial": child}
        elif sub_schema is Schedule and part not in node:
            # Edit the field's default schedule.
            child = dataclasses.asdict(_as_schedule(default))
        if not isinstance(child, dict):
            raise ScenarioError(
                f"override {override!r}: {path} must be a mapping, got {_show(child)}"
            )
        node[part] = child
        node, schema = child, sub_schema


# ---------------------------------------------------------------------------
# Reading documents.


def _parse_document(text: str, *, origin: str, stem: str) -> dict:
    """Returns {scenario name: raw scenario} of one YAML document."""
    if len(text) > _MAX_DOCUMENT_CHARS:
        raise ScenarioError(
            f"{origin} must be at most {_MAX_DOCUMENT_CHARS:,} characters of "
            f"YAML, got {len(text):,}"
        )
    try:
        document = yaml_load_data(text)
    except yaml.YAMLError as error:
        raise ScenarioError(f"{origin}: invalid YAML: {_one_line(error)}") from error
    if document is None:
        return {}
    if not isinstance(document, dict):
        raise ScenarioError(
            f"{origin}: the top level must map scenario names to scenarios, "
            f"got {_show(document)}"
        )
    scenario_fields = _struct_fields(Scenario)
    if any(key in scenario_fields for key in document):
        return {stem: document}
    for name in document:
        if not isinstance(name, str):
            raise ScenarioError(
                f"{origin}: scenario names must be strings, got {_show(name)}"
            )
    return dict(document)


def _bundled_documents() -> dict:
    """Returns {name: raw scenario} across the bundled YAML files."""
    folder = importlib.resources.files("drake_formation").joinpath("scenarios")
    result = {}
    origins = {}
    for entry in sorted(folder.iterdir(), key=lambda entry: entry.name):
        if not (entry.name.endswith(".yaml") and entry.is_file()):
            continue
        origin = f"bundled {entry.name}"
        stem = entry.name[: -len(".yaml")]
        for name, raw in _parse_document(
            entry.read_text(encoding="utf-8"), origin=origin, stem=stem
        ).items():
            if name in result:
                raise ScenarioError(
                    f"scenario {name!r} is defined in both {origins[name]} and {origin}"
                )
            result[name] = raw
            origins[name] = origin
    return result


def _read(source, data) -> tuple[dict, str]:
    """Returns ({name: raw scenario}, a label of where they came from)."""
    if source is not None and data is not None:
        raise TypeError("pass at most one of source and data")
    if data is not None:
        return _parse_document(data, origin="the YAML data", stem=""), "the YAML data"
    if source is None:
        return _bundled_documents(), "the bundled scenarios"
    if not isinstance(source, str | os.PathLike):
        raise TypeError(f"source must be a path or None, got {type(source).__name__}")
    path = Path(source)
    try:
        size = path.stat().st_size
        if size > _MAX_DOCUMENT_CHARS:
            raise ScenarioError(
                f"scenario file {str(path)!r} must be at most "
                f"{_MAX_DOCUMENT_CHARS:,} bytes, got {size:,}"
            )
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise ScenarioError(
            f"cannot read scenario file {str(path)!r}: {error.strerror or error}"
        ) from error
    except UnicodeDecodeError as error:
        raise ScenarioError(
            f"cannot read scenario file {str(path)!r}: not UTF-8 text ({error.reason} "
            f"at byte {error.start})"
        ) from error
    return _parse_document(text, origin=str(path), stem=path.stem), str(path)


def _check_overrides(overrides) -> None:
    if isinstance(overrides, str):
        raise ScenarioError(
            f"overrides must be a list of 'KEY=VALUE' strings, got the single "
            f"string {overrides!r}"
        )


def _build(raw, overrides, name: str = "") -> Scenario:
    """Returns the validated Scenario of a raw scenario and overrides."""
    raw = {} if raw is None else copy.deepcopy(raw)
    if not isinstance(raw, dict):
        label = f"scenario {name!r}" if name else "scenario"
        raise ScenarioError(f"{label} must be a mapping, got {_show(raw)}")
    for override in overrides:
        _apply_override(raw, override)
    clean = _check_raw(raw, Scenario, "")
    controller = clean.get("controller", {})
    defaults = Scenario(
        simulator_config=default_simulator_config(
            mode=controller.get("mode", Controller.mode),
            period=controller.get("period", Controller.period),
        )
    )
    try:
        scenario = yaml_load_typed(
            schema=Scenario, data=yaml_dump(clean), defaults=defaults
        )
    except Exception as error:
        raise ScenarioError(f"cannot load scenario: {_one_line(error)}") from error
    formation = scenario.formation
    for name in ("a", "b", "m", "center_x", "center_y"):
        setattr(formation, name, _as_schedule(getattr(formation, name)))
    formation.phase_deg = [_as_schedule(phase) for phase in formation.phase_deg]
    validate(scenario)
    return scenario


# ---------------------------------------------------------------------------
# Public loading API.


def list_scenarios(source=None, *, data: str | None = None) -> list[str]:
    """Returns the sorted scenario names in a file, YAML text, or (with
    neither) the bundled files."""
    documents, _ = _read(source, data)
    return sorted(documents)


def list_bundled_scenarios() -> list[str]:
    """Returns the sorted names of the bundled scenarios."""
    return list_scenarios()


def load_scenario(
    source=None,
    *,
    data: str | None = None,
    name: str | None = None,
    overrides: typing.Sequence[str] = (),
) -> Scenario:
    """Returns one validated scenario.

    Args:
        source: a YAML file path; None (and no ``data``) means the bundled
            scenarios, looked up across all bundled files.
        data: YAML text instead of a file.
        name: the scenario's name; may be omitted if there is only one.
        overrides: ``KEY=VALUE`` strings with dotted keys and YAML values
            (``controller.beta=0``, ``robots.mass=[1, 2, 3]``), applied in
            order to the raw YAML before loading.

    Raises:
        ScenarioError: one line naming the field path and the bad value.
    """
    _check_overrides(overrides)
    documents, origin = _read(source, data)
    available = ", ".join(sorted(documents))
    if name is None:
        if len(documents) == 1:
            (name,) = documents
        elif not documents:
            raise ScenarioError(f"{origin} holds no scenarios")
        else:
            raise ScenarioError(
                f"{origin} holds several scenarios; choose one by name: {available}"
            )
    if name not in documents:
        close = difflib.get_close_matches(str(name), list(documents), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ScenarioError(
            f"unknown scenario {name!r}; available: {available or 'none'}{hint}"
        )
    return _build(documents[name], overrides, name)


def load_scenarios(
    source=None, *, data: str | None = None, overrides: typing.Sequence[str] = ()
) -> dict[str, Scenario]:
    """Returns {name: validated scenario} of every scenario in a file, YAML
    text, or (with neither) the bundled files, each with ``overrides``.

    Error messages begin with the scenario's name.
    """
    _check_overrides(overrides)
    documents, _ = _read(source, data)
    result = {}
    for name, raw in documents.items():
        try:
            result[name] = _build(raw, overrides, name)
        except ScenarioError as error:
            raise ScenarioError(f"scenario {name!r}: {error}") from error
    return result


def scenario_to_yaml(scenario: Scenario, name: str | None = None) -> str:
    """Returns the YAML text of ``scenario`` with every field written out,
    nested under ``name`` if given; loading it gives an equal Scenario."""
    text = yaml_dump_typed(scenario, schema=Scenario, child_name=name)
    # yaml_dump_typed tags numbers of `list[float] | float` fields as
    # `!!float '0.1'`; re-emit the same data untagged and compact.
    plain = _tagged(yaml_load_data(text, private=True))
    return yaml.dump(plain, Dumper=_TagDumper, sort_keys=False, default_flow_style=None)


class _Tagged(dict):
    """A mapping written with a YAML tag (a schema distribution)."""

    def __init__(self, tag, items):
        super().__init__(items)
        self.tag = tag


class _TagDumper(yaml.SafeDumper):
    pass


_TagDumper.add_representer(
    _Tagged, lambda dumper, data: dumper.represent_mapping(data.tag, dict(data))
)


def _tagged(value):
    """Turns yaml_load_data's {'_tag': ...} mappings back into tagged ones."""
    if isinstance(value, dict):
        items = {k: _tagged(v) for k, v in value.items() if k != "_tag"}
        return _Tagged(value["_tag"], items) if "_tag" in value else items
    if isinstance(value, list):
        return [_tagged(v) for v in value]
    return value


# ---------------------------------------------------------------------------
# Validation.


def _fail(path: str, rule: str, value) -> typing.NoReturn:
    raise ScenarioError(f"{path} must be {rule}, got {_show(value)}")


def _finite(value) -> bool:
    return _is_number(value) and math.isfinite(value)


def _check_positive(path: str, value) -> None:
    if not (_finite(value) and value > 0):
        _fail(path, "> 0", value)
    if not _SMALLEST <= value <= _LARGEST:
        _fail(path, f"in [{_SMALLEST:g}, {_LARGEST:g}]", value)


def _check_nonnegative(path: str, value) -> None:
    if not (_finite(value) and value >= 0):
        _fail(path, ">= 0", value)
    if value > _LARGEST:
        _fail(path, f"<= {_LARGEST:g}", value)


def _check_finite(path: str, value) -> None:
    if not _finite(value):
        _fail(path, "a finite number", value)
    if abs(value) > _LARGEST:
        _fail(path, f"in [-{_LARGEST:g}, {_LARGEST:g}]", value)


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
    if _is_sequence(value):
        if allow_empty and len(value) == 0:
            return []
        if len(value) != count:
            raise ScenarioError(_count_message(path, value, count))
        return [(f"{path}[{i}]", item) for i, item in enumerate(value)]
    return [(path, value)]


def _check_schedule(path: str, value, *, positive: bool) -> None:
    """Checks a schedule; ``positive``: initial and final must be > 0."""
    schedule = _as_schedule(value)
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
    if n > _MAX_ROBOTS:
        _fail("robots.count", f"<= {_MAX_ROBOTS}", n)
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
            raise ScenarioError(_count_message("robots.initial_position", positions, n))
        for i, position in enumerate(positions):
            path = f"robots.initial_position[{i}]"
            if not (_is_sequence(position) and len(position) == 2):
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
        raise ScenarioError(_count_message("formation.phase_deg", phases, count))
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
    _check_nonnegative("controller.adaptation_gain", controller.adaptation_gain)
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
    uses_network = network.delay_steps > 0 or network.drops
    if uses_network and scenario.controller.mode != "sampled":
        raise ScenarioError(
            "network delays and drops need controller.mode: sampled, got "
            f"{scenario.controller.mode!r}"
        )


def _check_time(path: str, value, duration) -> None:
    if not (_finite(value) and 0 <= value <= duration):
        _fail(path, f"in [0, duration = {duration!r}]", value)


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
    limits _MAX_STEPS, _MAX_ROBOT_STEPS and _MAX_PACED_WALL_TIME)."""
    duration, count = scenario.duration, scenario.robots.count
    config = scenario.simulator_config
    steps = [
        ("simulator_config.max_step_size", config.max_step_size, "integration steps"),
        ("log_period", scenario.log_period, "log samples"),
    ]
    if scenario.controller.mode == "sampled":
        steps.insert(0, ("controller.period", scenario.controller.period, "periods"))
    for path, step, what in steps:
        if duration / step > _MAX_STEPS:
            _fail(
                path,
                f">= duration / {_MAX_STEPS:g} = {duration / _MAX_STEPS:g} s (at "
                f"most {_MAX_STEPS:g} {what} in duration = {duration!r} s)",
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
    if robot_steps > _MAX_ROBOT_STEPS:
        raise ScenarioError(
            f"robots.count x duration / {path} must be <= {_MAX_ROBOT_STEPS:g} "
            f"(robot-steps), got {count} x {duration!r} / {step!r} = {robot_steps:g}"
        )
    rate = config.target_realtime_rate
    if rate > 0 and duration / rate > _MAX_PACED_WALL_TIME:
        _fail(
            "simulator_config.target_realtime_rate",
            f"0 (unpaced) or >= duration / {_MAX_PACED_WALL_TIME:g} s = "
            f"{duration / _MAX_PACED_WALL_TIME:g} (a paced run must end within "
            "a day)",
            rate,
        )


def validate(scenario: Scenario) -> None:
    """Raises ScenarioError for the first out-of-range or inconsistent field.

    The message reads ``<path> must be <rule>, got <value>``, or names the
    expected number of entries of a per-robot list. Besides signs, ranges and
    consistency, it enforces the limits that keep a run computable: numbers
    within [-1e9, 1e9], positive ones at least 1e-9, at most 100000 robots,
    10^7 control periods, integration steps or log samples, 10^8
    robot-steps (see ``_LARGEST`` and the other limits above).
    """
    _check_positive("duration", scenario.duration)
    duration = scenario.duration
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
    _validate_run_size(scenario)


__all__ = [
    "COUPLINGS",
    "DRIVES",
    "HEADING_TARGETS",
    "MODES",
    "TOPOLOGIES",
    "Abandon",
    "Controller",
    "Fault",
    "Formation",
    "Planner",
    "Robots",
    "Scenario",
    "ScenarioError",
    "default_simulator_config",
    "list_bundled_scenarios",
    "list_scenarios",
    "load_scenario",
    "load_scenarios",
    "scenario_to_yaml",
    "validate",
]


def select_scenarios(source=None, *, name=None, overrides=()) -> dict:
    """Returns {name: Scenario} that a command's SCENARIO argument names.

    Args:
        source: a scenario YAML file, a bundled scenario's name, or None for
            every bundled scenario (or only ``name``). A value that names an
            existing file, ends in ``.yaml``/``.yml`` or holds a path
            separator is a file.
        name: the scenario to take from the file (or the bundled one).
        overrides: ``KEY=VALUE`` strings applied to each scenario.

    The order is that of the file (bundled: of the bundled files).

    Raises:
        ScenarioError: one line naming the scenario, field or file.
    """
    overrides = list(overrides)
    is_file = source is not None and (
        os.path.exists(source)
        or source.endswith((".yaml", ".yml"))
        or os.sep in source
        or (os.altsep is not None and os.altsep in source)
    )
    if source is not None and not is_file:
        if name is not None:
            raise ScenarioError(
                f"give a bundled scenario either as SCENARIO ({source!r}) or "
                f"with --scenario ({name!r}), not both"
            )
        name, source = source, None
    if name is not None:
        return {name: load_scenario(source, name=name, overrides=overrides)}
    scenarios = load_scenarios(source, overrides=overrides)
    if not scenarios:
        where = source if source is not None else "the bundled files"
        raise ScenarioError(f"{where} holds no scenarios")
    return scenarios
