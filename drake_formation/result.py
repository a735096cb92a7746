"""A run's Result: the arrays of RESULT_ARRAYS, .npz in and out, and
:func:`analyze`, which builds one from the systems' logged telemetry."""

import dataclasses

import numpy as np

from drake_formation.closed_loop import (
    TELEMETRY_FIELDS,
    TELEMETRY_SIZE,
    TELEMETRY_SLICES,
)
from drake_formation.io import atomic_write
from drake_formation.model import drives, law, stability
from drake_formation.model.events import Abandonment, fleet_status, with_drawn_gain
from drake_formation.systems import layout

# What a Result's file holds besides RESULT_ARRAYS.
_FLAGS = ("scenario", "complete", "stop_reason")
# The arrays a Result holds, with their shapes (T log times, n robots).
RESULT_ARRAYS = {
    "t": "(T,) s",
    "q": "(T, n, 2) m",
    "v": "(T, n, 2) m/s",
    "theta": "(T, n) rad",
    "omega": "(T, n) rad/s",
    "q_desired": "(T, n, 2) m",
    "v_desired": "(T, n, 2) m/s",
    "position_error": "(T, n, 2) m, q_desired - q",
    "sync_error": "(T, m, 2) m, eps of eq. 7 from the true states, per edge "
    "of the graph (the ring: m = n, edge i from robot i to i+1; see edges)",
    "measured_sync_error": "(T, n, 2) m, eps_i as the synchronous controller "
    "computed it, from its readings (noise, delays, held links): the sum over "
    "the edges robot i is the first robot of (the ring: its one edge)",
    "force": "(T, n, 2) N, applied",
    "force_command": "(T, n, 2) N, the synchronous controller's command "
    "(times the actuator gain; a differential drive applies its part along "
    "the heading)",
    "heading_torque": "(T, n) N m, applied",
    "reference_velocity": "(T, n, 2) m/s, c^-1 u of eq. 10 as the synchronous "
    "controller computed it (from its readings): the velocity it steers the "
    "robot to, the heading controller's target with heading_target velocity",
    "integral": "(T, n, 2) w_i = int s_i",
    "mass_estimate": "(T, n, 2) kg",
    "mass": "(n,) kg, true",
    "active": "(T, n) 1 active, 0 abandoned",
    "actuator_gain": "(T, n)",
    "lyapunov": "(T,) V of Theorem 1",
    "abandon_time": "(n,) s, when each robot was abandoned (inf: never)",
    "theorem1_margin": "(T, n) N s/m, min eig of sym(K_r - M (c^-1)' c); >= 0 needed",
    "safety_correction": "(T, n, 2) N, what the safety filter added to the "
    "command (0 without one; force is the command plus this)",
    "safety_status": "(T,) the safety filter's sample: 0 unchanged, 1 adjusted, "
    "2 force limits relaxed to keep the distance (0 without a filter)",
    "edges": "(m, 2) the robots (i, j) of each sync error's edge: eps = z_i - z_j",
    "edge_active": "(T, m) 1 where a sync error counts in the metrics: its edge's "
    "first robot is active (with planner.repair, and the edge is linked)",
}


# Robot-times handled at once where a whole run's arrays would be large
# (checking the formation, copying the log, analyze's intermediates).
BLOCK = 250_000


@dataclasses.dataclass
class Result:
    """A simulated run: every array of RESULT_ARRAYS plus the scenario text."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    q_desired: np.ndarray
    v_desired: np.ndarray
    position_error: np.ndarray
    sync_error: np.ndarray
    measured_sync_error: np.ndarray
    force: np.ndarray
    force_command: np.ndarray
    heading_torque: np.ndarray
    reference_velocity: np.ndarray
    integral: np.ndarray
    mass_estimate: np.ndarray
    mass: np.ndarray
    active: np.ndarray
    actuator_gain: np.ndarray
    lyapunov: np.ndarray
    abandon_time: np.ndarray
    theorem1_margin: np.ndarray
    safety_correction: np.ndarray
    safety_status: np.ndarray
    edges: np.ndarray
    edge_active: np.ndarray
    scenario: str = ""
    # False when the run stopped early (a non-finite state or a runaway);
    # ``stop_reason`` then says when, which robot and which quantity.
    complete: bool = True
    stop_reason: str = ""

    def sync_active(self) -> np.ndarray:
        """(T, m): whether each sync error counts in the metrics
        (``edge_active``; the ring: whether robot i is active)."""
        return self.edge_active

    def save(self, path) -> None:
        """Writes the result as .npz atomically (a temporary file renamed)."""
        with atomic_write(path) as temporary, open(temporary, "wb") as f:
            np.savez_compressed(
                f,
                **{k: getattr(self, k) for k in RESULT_ARRAYS},
                scenario=np.array(self.scenario),
                complete=np.array(self.complete),
                stop_reason=np.array(self.stop_reason),
            )

    @staticmethod
    def load(path) -> "Result":
        """Reads a Result written by :meth:`save`; raises ValueError (one
        line) for a file that is not one, OSError if it cannot be read."""
        try:
            data = np.load(path, allow_pickle=False)
        except ValueError:  # neither .npz nor .npy (NumPy then talks of pickles)
            raise ValueError(
                f"{path} is not a result written by simulate (a .npz file)"
            ) from None
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise ValueError(
                f"{path} is a NumPy array, not a result written by simulate"
            )
        # Files written before the safety filter and graphs existed lack
        # these: no filter, the ring's edges.
        newer = ("safety_correction", "safety_status", "edges", "edge_active")
        needed = [*(k for k in RESULT_ARRAYS if k not in newer), *_FLAGS]
        missing = [k for k in needed if k not in data.files]
        if missing:
            data.close()
            raise ValueError(
                f"{path} is not a result written by simulate: it lacks "
                f"{', '.join(missing[:4])}{' ...' if len(missing) > 4 else ''}"
            )
        with data:
            fields = {
                k: data[k] for k in RESULT_ARRAYS if k in data.files or k not in newer
            }
            fields.setdefault("safety_correction", np.zeros_like(fields["q"]))
            fields.setdefault("safety_status", np.zeros_like(fields["t"]))
            robots = np.arange(fields["q"].shape[1])
            ring = np.stack([robots, np.roll(robots, -1)], axis=1)
            fields.setdefault("edges", ring)
            fields.setdefault("edge_active", fields["active"][:, fields["edges"][:, 0]])
            return Result(
                **fields,
                scenario=str(data["scenario"]),
                complete=bool(data["complete"]),
                stop_reason=str(data["stop_reason"]),
            )


def edge_active(active, graph):
    """Whether each sync error counts (..., m): its edge's first robot is
    active and, for a repaired graph, the edge is linked or cut by the
    topology (the chain's, counted as without a repair)."""
    first = np.asarray(active, dtype=float)[..., graph.edges[:, 0]]
    if not graph.repair:
        return first
    return first * ((graph.edge_link > 0) | graph.edge_cut)


@dataclasses.dataclass(frozen=True)
class RunNumbers:
    """The numbers a run's analysis reads (:func:`analyze`), as the
    Context it ran from held them (a drawn value in, a value changed with
    ``ClosedLoop.set_parameter`` in): the planner's ``plan`` (formation,
    faults, abandonments) and ``first_fault`` (n,), s, each robot's first
    fault time less the slack (inf: none); per robot (n,): the plants'
    ``mass`` (kg), the synchronous controllers' ``beta`` (1/s), ``Lambda``
    (1/s), ``K_eps`` (N/m), ``adaptation_gain``, ``K_r`` (N s/m) and
    ``max_force`` (N; inf: none), and ``drawn_gain``, the drawn actuator
    gains (None: no uncertainty source); the wheel torque map's
    ``wheel_radius`` and ``half_wheel_base`` (m) with a differential drive
    (else None)."""

    plan: object
    first_fault: np.ndarray
    mass: np.ndarray
    beta: np.ndarray
    Lambda: np.ndarray
    K_eps: np.ndarray
    adaptation_gain: np.ndarray
    K_r: np.ndarray
    max_force: np.ndarray
    drawn_gain: np.ndarray | None = None
    wheel_radius: float | None = None
    half_wheel_base: float | None = None

    @staticmethod
    def read(built, root_context) -> list:
        """Returns each copy's RunNumbers (one without copies) in
        ``root_context``, a Context of ``built`` (closed_loop.ClosedLoop)."""
        plan = built.planner.plan(built.planner.GetMyContextFromRoot(root_context))
        per_robot = {
            name: built.parameter_values(root_context, name) for name in _SYNC_NUMBERS
        }
        per_robot["mass"] = built.parameter_values(root_context, "mass")
        if built.uncertainty is not None:
            draws = built.uncertainty.sample(root_context)[1]
            per_robot["drawn_gain"] = draws[:, layout.DRAWN_GAIN]
        geometry = {}
        if "wheel_radius" in built.parameter_names():
            geometry = {
                name: float(built.parameter_values(root_context, name)[0])
                for name in ("wheel_radius", "half_wheel_base")
            }
        n = built.count // built.copies
        return [
            RunNumbers(
                plan=plan,
                first_fault=plan.first_fault[rows],
                **{name: value[rows] for name, value in per_robot.items()},
                **geometry,
            )
            for rows in (slice(b * n, (b + 1) * n) for b in range(built.copies))
        ]

    def actuator_gains(self, t, abandon=None) -> tuple:
        """Returns (active, actuator_gain) at the times t (s), t.shape + (n,):
        the plan's (``fleet_status``; ``abandon``, if given, instead of
        the plan's abandonments), drawn actuator gains in."""
        abandon = self.plan.abandon if abandon is None else abandon
        active, gain = fleet_status(t, len(self.mass), self.plan.faults, abandon)
        if self.drawn_gain is not None:
            gain = with_drawn_gain(t, gain, self.drawn_gain, self.first_fault)
        return active, gain


# The synchronous controllers' parameters that RunNumbers reads.
_SYNC_NUMBERS = ("beta", "Lambda", "K_eps", "adaptation_gain", "K_r", "max_force")


def _uniform(values):
    """A float where every robot's value is one (the law's scalar path),
    else the (n,) values."""
    values = np.asarray(values, dtype=float)
    return float(values[0]) if np.all(values == values[0]) else values


def analyze(scenario, numbers, t, telemetry, detected=None, record=True) -> Result:
    """Builds a Result from logged telemetry (T, n, TELEMETRY_SIZE).

    ``numbers`` (:class:`RunNumbers`) are the values the run computed
    with; ``scenario`` gives the structure (robot count, drive, graph) and,
    with ``record``, the Result's ``scenario`` text (else empty). Desired
    trajectories and the planner's status are pure functions of time and
    are re-evaluated; the true sync errors and V are computed from the
    logged true states with the same law functions the controllers use;
    what the controllers computed from their readings (commands, reference
    velocity, their sync errors) is read from the telemetry. ``detected``
    (n,) holds when the planner's detection abandoned each robot (inf:
    never). Every quantity at a time depends only on that time's row, so
    the rows are computed a block at a time (a large fleet's intermediate
    arrays stay small).
    """
    from drake_formation.scenario import scenario_to_yaml

    n = scenario.robots.count
    abandon = list(numbers.plan.abandon)
    if detected is not None:
        abandon += [
            Abandonment(int(i), float(detected[i]))
            for i in np.nonzero(np.isfinite(detected))[0]
        ]
    abandon_time = np.full(n, np.inf)
    for item in abandon:
        abandon_time[item.robot] = min(abandon_time[item.robot], item.time)
    x, force, heading_torque, w, mass_estimate, velocity, sync_error = (
        telemetry[..., TELEMETRY_SLICES[name]] for name, _ in TELEMETRY_FIELDS
    )
    computed = _Rows(scenario, numbers, abandon)
    step = max(1, BLOCK // (2 * max(n, 1)))
    blocks = [slice(k, k + step) for k in range(0, len(t), step)] or [slice(0, 0)]
    out = {}
    for block in blocks:
        part = computed(t[block], telemetry[block])
        for name, value in part.items():
            if name not in out:
                out[name] = np.empty((len(t), *value.shape[1:]), value.dtype)
            out[name][block] = value
    # The safety filter's columns, after TELEMETRY_SIZE, when it ran.
    safety = telemetry[..., TELEMETRY_SIZE:]
    correction = np.zeros_like(force)
    status = np.zeros(len(t))
    if safety.shape[-1]:
        correction = safety[..., 0:2]
        status = safety[..., 2].max(axis=1, initial=0.0)
    if scenario.robots.drive != "differential_drive":
        out["force"] = force + correction if safety.shape[-1] else force
        out["heading_torque"] = heading_torque[..., 0]
    return Result(
        t=t,
        q=x[..., layout.POSITION],
        v=x[..., layout.VELOCITY],
        theta=x[..., layout.HEADING],
        omega=x[..., layout.HEADING_RATE],
        force_command=force,
        reference_velocity=velocity[..., 0:2],
        measured_sync_error=sync_error,
        integral=w,
        mass_estimate=mass_estimate,
        mass=numbers.mass,
        abandon_time=abandon_time,
        safety_correction=correction,
        safety_status=status,
        edges=computed.graph.edges,
        scenario=scenario_to_yaml(scenario) if record else "",
        **out,
    )


class _Rows:
    """The Result's computed quantities at some log times: a callable
    (t (T,), telemetry (T, n, TELEMETRY_SIZE)) -> {name: (T, ...)}."""

    def __init__(self, scenario, numbers, abandon):
        self.numbers, self.abandon = numbers, abandon
        self.differential = scenario.robots.drive == "differential_drive"
        self.graph = scenario.graph()
        self.gains = {
            name: _uniform(getattr(numbers, name))
            for name in ("beta", "Lambda", "K_eps", "adaptation_gain")
        }
        K_eps = self.gains["K_eps"]
        # Each edge weighed by its first robot's K_eps (one number: Theorem 1's).
        self.edge_K_eps = (
            K_eps if np.ndim(K_eps) == 0 else K_eps[self.graph.edges[:, 0]]
        )

    def __call__(self, t, telemetry):
        numbers, gains = self.numbers, self.gains
        ref = numbers.plan.formation.reference(t)
        active, gain = numbers.actuator_gains(t, self.abandon)
        x, force, heading_torque, w, mass_estimate, _, _ = (
            telemetry[..., TELEMETRY_SLICES[name]] for name, _ in TELEMETRY_FIELDS
        )
        q, v = x[..., layout.POSITION], x[..., layout.VELOCITY]
        out = {}
        if self.differential:
            # Only what the wheels deliver reaches the robot (eqs. 45-48).
            geometry = dict(
                wheel_radius=numbers.wheel_radius,
                half_wheel_base=numbers.half_wheel_base,
            )
            theta = x[..., layout.HEADING]
            wheels = drives.wheel_torques(
                force,
                heading_torque[..., 0],
                theta,
                max_force=numbers.max_force,
                **geometry,
            )
            out["force"], out["heading_torque"] = drives.body_wrench(
                wheels, theta, **geometry
            )
        e = ref.q_desired - q
        graph = self.graph.repaired(active) if self.graph.repair else self.graph
        sync_error, _, rho = law.fleet_velocity_terms(
            e=e,
            e_dot=ref.v_desired - v,
            v_desired=ref.v_desired,
            v=v,
            c=ref.c,
            c_dot=ref.c_dot,
            w=w,
            active=active,
            graph=graph,
            beta=gains["beta"],
            Lambda=gains["Lambda"],
        )
        mass2 = np.repeat(numbers.mass[:, None], 2, axis=1)
        out["lyapunov"] = stability.lyapunov(
            rho=rho,
            mass=mass2,
            eps=sync_error,
            w=w,
            beta=gains["beta"],
            Lambda=gains["Lambda"],
            K_eps=gains["K_eps"],
            edge_K_eps=self.edge_K_eps,
            active=active,
            mass_error=mass2 - mass_estimate,
            adaptation_gain=gains["adaptation_gain"],
        )
        return dict(
            out,
            q_desired=ref.q_desired,
            v_desired=ref.v_desired,
            position_error=e,
            sync_error=sync_error,
            edge_active=edge_active(active, graph),
            active=active,
            actuator_gain=gain,
            theorem1_margin=stability.theorem1_margin(
                ref.c, ref.c_dot, numbers.mass, numbers.K_r
            ),
        )
