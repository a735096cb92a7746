"""The scenario schema: typed dataclasses with units, loaded from YAML by
``pydrake.common.yaml.yaml_load_typed`` (see :mod:`.load`).

Robot indices are zero-based. Angles in the files are in degrees; the
accessors on :class:`Scenario` return radians.
"""

import dataclasses

import numpy as np
from pydrake.common.schema import Deterministic, Gaussian, Uniform, UniformDiscrete
from pydrake.systems.analysis import SimulatorConfig

from drake_formation.model.drives import DRIVES
from drake_formation.model.events import NEIGHBORS, Abandonment, Fault, LinkDrop
from drake_formation.model.formation import COUPLINGS
from drake_formation.model.graphs import TOPOLOGIES, Graph, neighbor_graph
from drake_formation.model.law import MODES
from drake_formation.model.saturation import ANTI_WINDUP
from drake_formation.model.schedules import Schedule
from drake_formation.model.steering import HEADING_TARGETS
from drake_formation.scenario._common import (
    DISTRIBUTIONS,
    ScenarioError,
    is_sequence,
    per_robot,
    plain,
    show,
)

# How the diagram is built (drake_formation.build).
BUILDS = ("per_robot", "fleet")

# The per-robot fields: a list of robots.count entries or, as written
# here, one number for all robots (a scalar broadcasts) and/or an empty list
# that means the default named.
PER_ROBOT_FIELDS = {
    "robots.mass": "one number",
    "robots.rotational_inertia": "one number",
    "robots.initial_position": "[]: the desired positions at t = 0",
    "robots.initial_heading_deg": "one number",
    "robots.max_force": "one number, or []: no limit",
    "robots.max_heading_torque": "one number, or []: no limit",
    "formation.phase_deg": "[]: evenly spaced",
    "controller.K_r": "one number",
    "controller.initial_mass_estimate": "one number, or []: the true masses",
    "controller.rotational_inertia_estimate": "one number, or []: the true inertias",
}

__all__ = [
    "ANTI_WINDUP",
    "BUILDS",
    "COUPLINGS",
    "DISTRIBUTIONS",
    "DRIVES",
    "HEADING_TARGETS",
    "MODES",
    "NEIGHBORS",
    "PER_ROBOT_FIELDS",
    "TOPOLOGIES",
    "Abandonment",
    "Controller",
    "ControllerUncertainty",
    "Distribution",
    "Fault",
    "Formation",
    "LinkDrop",
    "Measurement",
    "Network",
    "Planner",
    "Robots",
    "Safety",
    "Scenario",
    "Uncertainty",
    "default_simulator_config",
]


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

    Every shape parameter is a schedule (see ``drake_formation.model.schedules``);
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
    # Neighbour graph: ring, chain (Remark 2: eps_n = 0), or graph (the
    # edges below).
    topology: str = "ring"
    # The graph's undirected edges [[i, j], ...] (robot indices, each pair
    # once; connected), read with topology graph only; edge [i, j]'s sync
    # error is z_i - z_j (docs/equations.md section 11.13).
    edges: list[list[int]] = dataclasses.field(default_factory=list)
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
    # the synchronous law steers it to; see steering.velocity_heading_law).
    heading_target: str = "goal"
    # Below this position error the desired heading is held, m (goal).
    heading_deadband: float = 0.001
    # Below this |c^{-1} u| the desired heading is held, m/s (velocity).
    heading_velocity_deadband: float = 0.001
    # Adaptation gain Gamma, kg s^2 / m^2 (times I); > 0 turns on eqs. 28-29.
    adaptation_gain: float = 0.0
    # Initial mass estimate, kg; one number or one per robot;
    # empty: the true mass.
    initial_mass_estimate: list[float] | float = dataclasses.field(default_factory=list)
    # The rotational inertia the heading controller uses, kg m^2; one number
    # or one per robot; empty: the true inertia.
    rotational_inertia_estimate: list[float] | float = dataclasses.field(
        default_factory=list
    )
    # What the integral w (eq. 8) does while robots.max_force clips the
    # command: none (the paper's law: it winds up), conditional (it stops
    # where integrating would push the command further out) or
    # back_calculation (the clipped excess flows back into w).
    anti_windup: str = "none"
    # 1/s: how fast back-calculation returns a clipped excess through w, and
    # how fast both methods return what they held back once unclipped.
    anti_windup_gain: float = 10.0


@dataclasses.dataclass
class Planner:
    """Events the high-level planner injects or decides."""

    # Actuator faults.
    faults: list[Fault] = dataclasses.field(default_factory=list)
    # Abandoned robots; each robot at most once.
    abandon: list[Abandonment] = dataclasses.field(default_factory=list)
    # Automatic malfunction detection: a robot whose position error stays
    # above detect_position_error (m) for detect_dwell (s) is abandoned
    # (Remark 3) from the next control sample on; 0 turns detection off.
    detect_position_error: float = 0.0
    detect_dwell: float = 0.1
    # When a robot is abandoned, its neighbours link to each other (the
    # ring closes around the gap) instead of keeping it as a virtual robot
    # (docs/equations.md section 11.14).
    repair: bool = False


# A number, or a pydrake schema distribution written with its YAML tag:
# !Deterministic {value}, !Gaussian {mean, stddev}, !Uniform {min, max},


# !UniformDiscrete {values}. A bare number is deterministic.
Distribution = float | Deterministic | Gaussian | Uniform | UniformDiscrete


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
class Safety:
    """A collision-safety filter between the synchronous controllers and
    the plants (drake_formation.model.safety): the smallest change of the
    commanded forces that keeps every pair of active robots at least
    ``min_distance`` apart. Point masses, sampled mode."""

    # The smallest distance between two robots' centres, m; 0 turns the
    # filter off.
    min_distance: float = 0.0
    # lambda of the barrier h'' + 2 lambda h' + lambda^2 h >= 0, 1/s: how
    # fast robots may close in on the radius (high: the barrier binds late;
    # low: it brakes early, from afar).
    gain: float = 20.0


@dataclasses.dataclass
class Uncertainty:
    """What a Monte Carlo study draws for each sample (drake_formation.montecarlo).

    Per-robot quantities are drawn independently for every robot. A plain
    simulation runs the nominal scenario; a random Context of its diagram
    (``SetRandomContext``, drake_formation.systems.uncertainty) draws a
    sample as the study does.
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
        f"controller.mode must be one of {', '.join(MODES)}, got {show(mode)}"
    )


def _default_scenario_simulator_config() -> SimulatorConfig:
    controller = Controller()
    return default_simulator_config(mode=controller.mode, period=controller.period)


@dataclasses.dataclass
class Scenario:
    """One run: robots, formation, controller, planner events and simulator."""

    # One line on what the run shows (`drake-formation list` prints it).
    description: str = ""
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
    # The collision-safety filter (off unless safety.min_distance > 0).
    safety: Safety = dataclasses.field(default_factory=Safety)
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
    # How the diagram is built: fleet (one system each for all plants, all
    # sync controllers and all heading controllers; the default: the same
    # numbers, bit for bit, 5x faster) or per_robot (a sub-Diagram per
    # robot, the readable form that `drake-formation diagram` draws).
    build: str = "fleet"

    def __eq__(self, other):
        # SimulatorConfig compares by identity; compare its fields instead.
        if other.__class__ is not self.__class__:
            return NotImplemented
        return all(
            plain(getattr(self, field.name)) == plain(getattr(other, field.name))
            for field in dataclasses.fields(self)
        )

    def graph(self) -> Graph:
        """Returns who reads whom: the graphs.Graph of ``controller.topology``
        (and ``controller.edges``) for ``robots.count`` robots."""
        ctrl, planner, n = self.controller, self.planner, self.robots.count
        repairable = None
        if planner.repair:
            # Detection may abandon any robot; otherwise only the listed.
            detected = planner.detect_position_error > 0
            repairable = range(n) if detected else [a.robot for a in planner.abandon]
        return neighbor_graph(n, ctrl.topology, ctrl.edges, repairable)

    def masses(self) -> np.ndarray:
        """Returns each robot's mass m_i (kg), shape (n,); M_i = m_i I."""
        return per_robot("robots.mass", self.robots.mass, self.robots.count)

    def rotational_inertias(self) -> np.ndarray:
        """Returns each robot's rotational inertia I_i (kg m^2), shape (n,)."""
        return per_robot(
            "robots.rotational_inertia",
            self.robots.rotational_inertia,
            self.robots.count,
        )

    def K_r_values(self) -> np.ndarray:
        """Returns each robot's gain K_r,i (N s/m, times I), shape (n,)."""
        return per_robot("controller.K_r", self.controller.K_r, self.robots.count)

    def initial_mass_estimates(self) -> np.ndarray:
        """Returns each robot's initial mass estimate (kg), shape (n,).

        An empty ``controller.initial_mass_estimate`` means the true masses.
        """
        value = self.controller.initial_mass_estimate
        if is_sequence(value) and len(value) == 0:
            return self.masses()
        return per_robot("controller.initial_mass_estimate", value, self.robots.count)

    def max_forces(self) -> np.ndarray:
        """Returns each robot's force limit (N), shape (n,); inf: none."""
        return self._limit("max_force")

    def max_heading_torques(self) -> np.ndarray:
        """Returns each robot's heading torque limit (N m), (n,); inf: none."""
        return self._limit("max_heading_torque")

    def _limit(self, name) -> np.ndarray:
        value = getattr(self.robots, name)
        if is_sequence(value) and len(value) == 0:
            return np.full(self.robots.count, np.inf)
        return per_robot(f"robots.{name}", value, self.robots.count)

    def rotational_inertia_estimates(self) -> np.ndarray:
        """Returns the inertia each heading controller uses (kg m^2), (n,).

        An empty ``controller.rotational_inertia_estimate`` means the true ones.
        """
        value = self.controller.rotational_inertia_estimate
        if is_sequence(value) and len(value) == 0:
            return self.rotational_inertias()
        return per_robot(
            "controller.rotational_inertia_estimate", value, self.robots.count
        )

    def initial_headings_rad(self) -> np.ndarray:
        """Returns each robot's initial heading theta_i(0) (rad), shape (n,)."""
        return np.radians(
            per_robot(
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
                f"{self.robots.count} entries [x, y], got {show(value)}"
            )
        return positions
