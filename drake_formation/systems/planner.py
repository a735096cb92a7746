"""The high-level planner: desired trajectories, couplings, faults, abandonment."""

import typing

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import AbstractParameterIndex, ValueProducer

from drake_formation.model.events import (
    TIME_SLACK,
    Abandonment,
    Fault,
    fleet_status,
    with_drawn_gain,
)
from drake_formation.model.formation import SuperellipseFormation
from drake_formation.systems import _common, layout

# Sample times whose references are computed together (see FormationPlanner),
# at most; fewer for a large fleet, so that a memo holds at most
# REFERENCE_MEMO_SIZE numbers (each Context has its own).
REFERENCE_BLOCK = 256
REFERENCE_MEMO_SIZE = 4_000_000
# Other times whose references are remembered (the most recent ones): an
# integrator evaluates the same time more than once (a step's last stage and
# the next step's start, a retried step, the monitor and the logger).
RECENT_TIMES = 8


class _Memo:
    """What one Context remembers of the references, a pure function of time
    and of its plan: the plan they are of, the block of sample times last
    computed and the most recent other times."""

    def __init__(self):
        self.reset(None)

    def reset(self, plan):
        self.plan = plan
        self.block, self.block_references = None, None
        self.recent = {}  # time -> references, the most recent last


class Plan:
    """The planner's numbers, the Context's abstract parameter ``plan``:
    the formation and the scheduled events, with what the planner derives
    from them once (the status table, each robot's first fault time).

    Args:
        formation: the superellipse formation of all robots.
        faults: scheduled actuator faults.
        abandon: scheduled abandonments.
        detect_position_error: detection threshold, m (read with detection).
        detect_dwell: how long the error must stay above it, s.
        copies: the planner's B copies of the robots (the drawn first-fault
            table holds B n robots).
    """

    def __init__(
        self,
        *,
        formation: SuperellipseFormation,
        faults: typing.Sequence[Fault] = (),
        abandon: typing.Sequence[Abandonment] = (),
        detect_position_error: float = 0.0,
        detect_dwell: float = 0.0,
        copies: int = 1,
    ):
        self.formation = formation
        self.faults, self.abandon = tuple(faults), tuple(abandon)
        self.count = n = formation.count
        self.threshold, self.dwell = detect_position_error, detect_dwell
        # fleet_status changes only at the events' times (less the slack):
        # row j of the table holds it from the j-th of these times on (row 0
        # before the first).
        self.status_times = np.unique(
            [event.time - TIME_SLACK for event in (*self.faults, *self.abandon)]
        )
        self.status = np.stack(
            fleet_status(
                np.concatenate([[-np.inf], self.status_times]),
                n,
                self.faults,
                self.abandon,
            ),
            axis=-1,
        )
        # A drawn actuator gain holds until the robot's first fault.
        first = np.full(n, np.inf)
        for fault in self.faults:
            first[fault.robot] = min(first[fault.robot], fault.time - TIME_SLACK)
        self.first_fault = np.tile(first, int(copies))

    def references(self, t) -> np.ndarray:
        """Returns every robot's reference vector at time(s) t (s): shape
        t.shape + (n, 20)."""
        t = np.asarray(t, dtype=float)
        out = self.formation.reference_vectors(t, extra=2)
        status = out[..., layout.ACTIVE :]
        if self.status_times.size == 0:
            status[...] = 1.0
        else:
            row = np.searchsorted(self.status_times, t, side="right")
            # A NaN time, like fleet_status, is before every event.
            status[...] = self.status[np.where(np.isnan(t), 0, row)]
        return out


class _FormationPlanner:
    """Every robot's reference: desired motion, coupling, status.

    .. pydrake_system::

        name: FormationPlanner
        input_ports:
        - robot_states (with detection)
        - draws (with drawn)
        output_ports:
        - reference_0
        - ...
        - reference_{n-1}
        - fleet_reference

    ``reference_i`` (20, layout in :mod:`drake_formation.systems.layout`) is
    robot i's q^d, q^d', q^d'', c, c', c'' from the formation, then
    ``active`` and ``actuator_gain`` from the scheduled faults and
    abandonments. All robots are evaluated together once per time (a cache
    entry); each port slices its robot; ``fleet_reference`` is all of them,
    robot after robot (n x 20), for the fleet build.

    With ``drawn``, a ``draws`` input (n x layout.DRAW_SIZE, from
    systems.uncertainty) multiplies each robot's actuator gain by its drawn
    one until its first scheduled fault (from then on the fault's gain
    holds), as a fault at t = 0 would.

    With ``detect_position_error`` > 0 the planner also watches the robots
    (input ``robot_states``, n x 6): a periodic update every ``period`` h
    abandons a robot whose position error has stayed above the threshold for
    ``detect_dwell`` (s), from the next sample on. Its discrete state is each
    robot's time above the threshold and the time its abandonment took
    effect (inf: never); ``abandon_times`` reads them.

    Its numbers, the formation and the events (and detection's threshold
    and dwell), are the Context's abstract parameter ``plan`` (a
    :class:`Plan`; :meth:`set_plan`), so that one diagram serves every
    formation of its robots: the constructor's are the default Context's.

    The desired motion is a pure function of time. With a ``sample_period`` h,
    those at the sample times k h are computed a block at a time (up to
    REFERENCE_BLOCK) in one vectorized call and memoized (the controllers
    read them only there);
    other times are evaluated directly, and the RECENT_TIMES most recent
    remembered. The memo lives in each Context (a cache entry that nothing
    invalidates; it starts again when the Context's plan changes), so
    Contexts of one diagram do not evict each other's.
    The status (``active``, ``actuator_gain``) is piecewise constant in
    time: it is tabulated once, between the events' times.

    Args:
        formation: the superellipse formation of all robots.
        faults: scheduled actuator faults.
        abandon: scheduled abandonments.
        sample_period: the controllers' period h (s), or None.
        detect_position_error: detection threshold, m; 0: no detection.
        detect_dwell: how long the error must stay above it, s.
        period: detection's update period, s (with detection).
        drawn: whether the ``draws`` input changes the actuator gains.
        copies: B copies of the robots side by side (the Monte Carlo batch):
            ``fleet_reference`` and ``draws`` hold B n robots, copy after
            copy (no detection then).

    Scalar types: double, AutoDiffXd, Expression. The references are a
    function of time alone, computed in floats from the Context's time (a
    symbolic time must be a constant); detection compares the float values
    of the robots' states.
    """

    def _declare(
        self,
        *,
        formation: SuperellipseFormation,
        faults: typing.Sequence[Fault] = (),
        abandon: typing.Sequence[Abandonment] = (),
        sample_period: float | None = None,
        detect_position_error: float = 0.0,
        detect_dwell: float = 0.0,
        period: float | None = None,
        drawn: bool = False,
        copies: int = 1,
    ):
        if copies > 1 and detect_position_error > 0.0:
            raise ValueError(
                "planner.detect_position_error cannot be batched: run its "
                "samples one by one (--batch 1)"
            )
        self._copies = int(copies)
        self._period = sample_period
        self._count = formation.count
        size = self._count * layout.REFERENCE_SIZE
        self._block = int(np.clip(REFERENCE_MEMO_SIZE // size, 1, REFERENCE_BLOCK))
        self._default_plan = self.make_plan(
            formation=formation,
            faults=faults,
            abandon=abandon,
            detect_position_error=detect_position_error,
            detect_dwell=detect_dwell,
        )
        self._plan = self.DeclareAbstractParameter(Value[object](self._default_plan))
        prerequisites = {
            self.time_ticket(),
            self.xd_ticket(),
            self.abstract_parameter_ticket(AbstractParameterIndex(self._plan)),
        }
        self._detect = detect_position_error > 0.0
        if self._detect:
            self._update_period = period
            self._states_port = self.DeclareVectorInputPort(
                "robot_states", layout.STATE_SIZE * self._count
            )
            n = self._count
            self.DeclareDiscreteState(np.concatenate([np.zeros(n), np.full(n, np.inf)]))
            self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._watch)
        self._drawn = bool(drawn)
        if self._drawn:
            self._draws_port = self.DeclareVectorInputPort(
                "draws", layout.DRAW_SIZE * self._count * self._copies
            )
            prerequisites.add(self._draws_port.ticket())
        self._memo = _common.declare_memo(self, _Memo)
        self._fleet = self.DeclareCacheEntry(
            "fleet_reference",
            ValueProducer(
                allocate=Value(
                    np.zeros((self._count * self._copies, layout.REFERENCE_SIZE))
                ).Clone,
                calc=self._calc_fleet,
            ),
            prerequisites,
        )
        self._ports = [
            self.DeclareVectorOutputPort(
                f"reference_{i}",
                layout.REFERENCE_SIZE,
                lambda context, output, i=i: output.SetFromVector(
                    self._fleet.Eval(context)[i]
                ),
                prerequisites_of_calc={self._fleet.ticket()},
            )
            for i in range(self._count)
        ]

        self._fleet_port = self.DeclareVectorOutputPort(
            "fleet_reference",
            layout.REFERENCE_SIZE * self._count * self._copies,
            self._calc_fleet_port,
            prerequisites_of_calc=prerequisites,
        )

    def make_plan(self, **numbers) -> Plan:
        """Returns the :class:`Plan` of ``numbers`` (its keyword arguments
        but ``copies``) for this planner's robots and copies; raises
        ValueError if its formation has another robot count."""
        plan = Plan(**numbers, copies=self._copies)
        if plan.count != self._count:
            raise ValueError(
                f"the plan's formation has {plan.count} robots, the planner "
                f"{self._count}"
            )
        return plan

    def plan(self, context=None) -> Plan:
        """The plan in ``context`` (this system's Context), or the default
        one (the planner's construction's) without."""
        if context is None:
            return self._default_plan
        return context.get_abstract_parameter(self._plan).get_value()

    def set_numbers(self, context, **numbers) -> None:
        """Writes the plan of ``numbers`` (:meth:`make_plan`'s, the
        constructor's but its structure) into ``context`` (this system's)."""
        self.set_plan(context, self.make_plan(**numbers))

    def set_plan(self, context, plan: Plan) -> None:
        """Writes ``plan`` (:meth:`make_plan`) into ``context`` (this
        system's Context)."""
        if not isinstance(plan, Plan) or plan.count != self._count:
            raise ValueError(f"set_plan takes a Plan of {self._count} robots")
        context.get_mutable_abstract_parameter(self._plan).set_value(plan)

    def get_reference_output_port(self, robot: int):
        return self._ports[robot]

    def get_fleet_reference_output_port(self):
        return self._fleet_port

    def references(self, t, context=None) -> np.ndarray:
        """Returns every robot's reference vector at time(s) t (s), of the
        plan in ``context`` (default: the default plan): shape t.shape +
        (n, 20)."""
        return self.plan(context).references(t)

    def fleet_reference(self, t: float, context=None) -> np.ndarray:
        """Returns (n, 20): every robot's reference vector at time t (s),
        through the memo of ``context`` (this system's Context) if given
        (then read-only: it is the memo's)."""
        t = float(t)
        plan = self.plan(context)
        if context is None:
            return plan.references(t)
        memo = self._memo.Eval(context)
        if memo.plan is not plan:
            memo.reset(plan)
        k = _common.sample_index(t, self._period) if self._period else None
        if k is not None:
            block, offset = divmod(k, self._block)
            if memo.block != block:
                first = block * self._block
                times = (first + np.arange(self._block)) * self._period
                references = plan.references(times)
                references.flags.writeable = False
                memo.block, memo.block_references = block, references
            return memo.block_references[offset]
        recent = memo.recent.get(t)
        if recent is None:
            recent = memo.recent[t] = plan.references(t)
            recent.flags.writeable = False
            if len(memo.recent) > RECENT_TIMES:
                del memo.recent[next(iter(memo.recent))]
        return recent

    def _calc_fleet(self, context, value):
        reference = self.fleet_reference(_common.time(context), context)
        if self._copies > 1 or self._drawn or self._detect:
            # The memo's is read-only.
            reference = self._write_fleet(
                context,
                np.empty((len(reference) * self._copies, layout.REFERENCE_SIZE)),
            )
        value.set_value(reference)

    def _calc_fleet_port(self, context, output):
        if self._T is not float:  # pydrake gives other scalars' vectors as copies
            output.SetFromVector(self._fleet.Eval(context).ravel())
            return
        # Straight into the port: a batch's references copied once per
        # sample, not three times.
        self._write_fleet(
            context, output.get_mutable_value().reshape(-1, layout.REFERENCE_SIZE)
        )

    def _write_fleet(self, context, out):
        """Writes every copy's robots' reference vectors at the Context's
        time into ``out`` (B n, 20), with the drawn actuator gains and the
        detected abandonments, and returns it."""
        t = _common.time(context)
        out.reshape(self._copies, self._count, -1)[:] = self.fleet_reference(t, context)
        if self._drawn:
            gain = _common.as_float(self._draws_port.Eval(context))[
                layout.DRAWN_GAIN :: layout.DRAW_SIZE
            ]
            out[:, layout.ACTUATOR_GAIN] = with_drawn_gain(
                t, out[:, layout.ACTUATOR_GAIN], gain, self.plan(context).first_fault
            )
        if self._detect:
            detected = np.isfinite(self.abandon_times(context))
            if np.any(detected):
                out[detected, layout.ACTIVE] = 0.0
                out[detected, layout.ACTUATOR_GAIN] = 0.0
        return out

    def get_robot_states_input_port(self):
        return self._states_port

    def state_names(self) -> dict:
        """The names of the state (for linearization): with detection, per
        robot how long its error has been above the threshold, then when
        it was abandoned."""
        return {"discrete": ["detection"]}

    def abandon_times(self, context) -> np.ndarray:
        """Returns (n,): when detection abandoned each robot, s (inf: never)."""
        if not self._detect:
            return np.full(self._count, np.inf)
        state = context.get_discrete_state_vector().CopyToVector()
        return _common.as_float(state[self._count :])

    def _watch(self, context, discrete_state):
        n, h, t = self._count, self._update_period, _common.time(context)
        plan = self.plan(context)
        state = _common.as_float(context.get_discrete_state_vector().CopyToVector())
        above, abandoned = state[:n], state[n:]
        x = _common.as_float(self._states_port.Eval(context)).reshape(
            n, layout.STATE_SIZE
        )
        q_desired = self.fleet_reference(t, context)[:, layout.Q_DESIRED]
        error = np.linalg.norm(q_desired - x[:, layout.POSITION], axis=1)
        over = (error > plan.threshold) & np.isinf(abandoned)
        above = np.where(over, above + h, 0.0)
        # The error has been above the threshold at (dwell / h) samples.
        now = np.isinf(abandoned) & (above >= plan.dwell - 1e-9 * h)
        abandoned = np.where(now, t + h, abandoned)
        discrete_state.get_mutable_vector().SetFromVector(
            np.concatenate([above, abandoned])
        )


FormationPlanner_ = _common.scalar_template(_FormationPlanner)
FormationPlanner = FormationPlanner_[None]
