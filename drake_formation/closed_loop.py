"""The closed loop's handle (:class:`ClosedLoop`): its systems and ports in
a DiagramBuilder, what its Contexts hold (parameters by name, the robots'
start) and how its log reads (the telemetry's fields, TELEMETRY_FIELDS);
:class:`ClosedLoopDiagram` is the same with its built Diagram.
"""

import dataclasses

import numpy as np
from pydrake.systems.framework import Diagram
from pydrake.systems.primitives import VectorLogSink

from drake_formation.numbers import at_rest
from drake_formation.scenario import GAIN_DRAWS
from drake_formation.scenario._common import SMALLEST
from drake_formation.systems import layout
from drake_formation.systems.guard import BatchGuard
from drake_formation.systems.planner import FormationPlanner
from drake_formation.systems.safety import SafetyFilter
from drake_formation.systems.uncertainty import UncertaintySource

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

# Each Context parameter that ClosedLoop.set_parameter sets: its scenario
# field and the values the scenario's checks allow (scenario/validate.py);
# "or inf" where inf means none (a limit, a timeout).
PARAMETER_FIELDS = {
    "beta": ("controller.beta", ">= 0"),
    "Lambda": ("controller.Lambda", "> 0"),
    "K_eps": ("controller.K_eps", ">= 0"),
    "K_r": ("controller.K_r", "> 0"),
    "adaptation_gain": ("controller.adaptation_gain", "0 or >= 1e-09"),
    "anti_windup_gain": ("controller.anti_windup_gain", "> 0"),
    "k_p": ("controller.k_p", ">= 0"),
    "k_v": ("controller.k_v", ">= 0"),
    "deadband": ("controller.heading_deadband", "> 0"),
    "velocity_deadband": ("controller.heading_velocity_deadband", "> 0"),
    "rotational_inertia_estimate": ("controller.rotational_inertia_estimate", "> 0"),
    "mass": ("robots.mass", "> 0"),
    "rotational_inertia": ("robots.rotational_inertia", "> 0"),
    # The masses the safety filter assumes (the controllers' estimates at
    # the start; the controllers' own are their state).
    "mass_estimate": ("controller.initial_mass_estimate", "> 0"),
    "max_force": ("robots.max_force", "> 0 or inf"),
    "max_torque": ("robots.max_heading_torque", "> 0 or inf"),
    "link_timeout": ("network.link_timeout", "> 0 or inf"),
    "wheel_radius": ("robots.wheel_radius", "> 0"),
    "half_wheel_base": ("robots.half_wheel_base", "> 0"),
    "min_distance": ("safety.min_distance", "> 0"),
    "safety_gain": ("safety.gain", "> 0"),
}
_RULES = {
    ">= 0": lambda v: np.isfinite(v) & (v >= 0.0),
    "> 0": lambda v: np.isfinite(v) & (v > 0.0),
    "> 0 or inf": lambda v: ~np.isnan(v) & (v > 0.0),
    # V divides by it (eq. 29): 0 (off) or not so small that it overflows.
    "0 or >= 1e-09": lambda v: (v == 0.0) | (np.isfinite(v) & (v >= SMALLEST)),
}


def checked_values(name: str, value, count: int, shared: bool) -> np.ndarray:
    """Returns ``value`` of Context parameter ``name`` (a number, or one
    per robot) as (count,) floats, checked as the scenario's field is
    (:data:`PARAMETER_FIELDS`); ``shared``: one number for all robots.
    Raises ValueError (one line, naming the parameter and its field)."""
    field, rule = PARAMETER_FIELDS[name]
    what = f"{name} ({field})"
    try:
        values = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a number, got {value!r}") from None
    if values.ndim > 1 or values.size not in (1, count):
        raise ValueError(
            f"{what} takes a number or {count} (one per robot), got shape "
            f"{values.shape}"
        )
    values = np.broadcast_to(values.ravel(), (count,))
    bad = np.nonzero(~_RULES[rule](values))[0]
    if bad.size:
        index = "" if np.ndim(value) == 0 else f"[{bad[0]}]"
        raise ValueError(f"{name}{index} ({field}) must be {rule}, got {value!r}")
    if shared and np.any(values != values[0]):
        raise ValueError(f"{what} is one number for all robots, got {value!r}")
    return values


@dataclasses.dataclass
class ClosedLoop:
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
    system) or [robot indices] (a block's))]. ``parameterized`` are those of
    them whose Context parameters have names (:data:`PARAMETER_FIELDS`),
    each with the robots it serves: [(system, [robot indices])]; see
    :meth:`set_parameter`.
    ``uncertainty`` is the UncertaintySource of a scenario with an
    ``uncertainty`` section or of a batch (None without either): see
    :meth:`sample`. ``copies`` is the batch's B (1: no batch; ``count`` is
    then B n robots, copy after copy). ``logged`` says what ``logger`` logs:
    ``"telemetry"``, ``"state"`` (the fleet's state vector alone),
    ``"positions"`` (the fleet's positions alone, [x, y] robot after robot:
    what a Monte Carlo batch measures) or ``""`` (no logger). ``safety`` is
    the SafetyFilter between the synchronous controllers and the plants
    (with ``safety.min_distance`` > 0), whose ``safety_telemetry`` the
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
    # The prefix of its systems' names in the builder ("": none).
    name: str = ""
    # The controllers' mode ("sampled" or "continuous") and period h, s.
    mode: str = "sampled"
    period: float = 0.0

    @property
    def parameterized(self) -> list:
        """The numbered systems with named parameters (set_parameter: the
        plants, the controllers, the wheel torque maps, the safety filter),
        each with the robots it serves: [(system, [robot indices])]."""
        return [
            (system, [robots] if isinstance(robots, int) else list(robots))
            for system, robots in self.numbered
            if hasattr(system, "parameter_slices")
        ]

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
        """Sets Context parameter ``name`` (:data:`PARAMETER_FIELDS`: the
        plants', the controllers', the wheel torque maps' and the safety
        filter's) of every system that has it to ``value`` (a number, or one
        per robot) in ``root_context``, so that a run from it is the run of
        the scenario with that value in the parameter's field. Raises
        ValueError (one line) for an unknown name, or a value the field's
        checks refuse. In a random Context a value that the uncertainty
        draws is the drawn one, whatever the parameter holds."""
        values = None
        for system, robots in self.parameterized:
            slices = system.parameter_slices()
            if name not in slices:
                continue
            part = slices[name]
            size = part.stop - part.start
            if values is None:  # every system of the name has one layout
                shared = name in system.shared_parameters()
                values = checked_values(name, value, self.count, shared=shared)
            picked = values[robots] if size == len(robots) else values[:size]
            parameters = system.GetMyMutableContextFromRoot(
                root_context
            ).get_mutable_numeric_parameter(0)
            vector = parameters.CopyToVector()
            vector[part] = picked
            parameters.SetFromVector(vector)
        if values is None:
            raise self._unknown(name)

    def parameter_values(self, root_context, name: str) -> np.ndarray:
        """Returns (count,): Context parameter ``name`` (as
        :meth:`set_parameter` names them) of each robot, as the systems
        compute with it in ``root_context`` (drawn values in; a robot's first
        system that has it: set_parameter sets them all alike); NaN for a
        robot that no system with it serves. Raises ValueError for an
        unknown name."""
        out = np.full(self.count, np.nan)
        found = False
        for system, robots in self.parameterized:
            if name not in system.parameter_slices():
                continue
            context = system.GetMyContextFromRoot(root_context)
            value = system.parameter_values(context)[name]
            rows = np.asarray(robots)
            value = np.broadcast_to(
                value if value.size == rows.size else value[0], rows.shape
            )
            unset = np.isnan(out[rows])
            out[rows[unset]] = value[unset]
            found = True
        if not found:
            raise self._unknown(name)
        return out

    def parameter_names(self) -> set:
        """The names :meth:`set_parameter` takes in this diagram."""
        return {
            n for system, _ in self.parameterized for n in system.parameter_slices()
        }

    def _unknown(self, name: str) -> ValueError:
        known = ", ".join(sorted(self.parameter_names()))
        return ValueError(f"unknown parameter {name!r}; known: {known}")

    def set_initial_state(self, root_context, positions, headings) -> None:
        """Puts robots at rest at ``positions`` (n, 2) m and ``headings`` (n,)
        rad in the diagram's root context (the default Context already holds
        the scenario's start, :func:`initial_state`); ValueError for other
        shapes or values that are not finite."""
        positions = np.asarray(positions, dtype=float)
        headings = np.asarray(headings, dtype=float)
        for what, value, shape in (
            ("positions", positions, (self.count, 2)),
            ("headings", headings, (self.count,)),
        ):
            if value.shape != shape:
                raise ValueError(
                    f"set_initial_state: {what} must have shape {shape} (m, rad), "
                    f"got {value.shape}"
                )
            if not np.all(np.isfinite(value)):
                raise ValueError(f"set_initial_state: {what} must be finite")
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
class ClosedLoopDiagram(ClosedLoop):
    """The closed loop built alone (:func:`build_diagram`): its ``diagram``
    and the handles of :class:`ClosedLoop`, whose external force inputs are
    fed zeros."""

    diagram: Diagram = dataclasses.field(kw_only=True)
