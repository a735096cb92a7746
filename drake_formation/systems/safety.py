"""The collision-safety filter between the synchronous controllers and the
plants (the filter itself: drake_formation.model.safety)."""

import numpy as np
from pydrake.systems.framework import BasicVector_

from drake_formation.model import safety
from drake_formation.systems import _common, layout

# The filter's telemetry per robot: [F - F_commanded (2, N), status (1)].
SAFETY_TELEMETRY_SIZE = 3
# Its numeric parameter vector, field by field (name, size in robots or 1):
# D (m), lambda (1/s), the force limits (N; inf: none).
SAFETY_PARAMETERS = (
    ("min_distance", 1),
    ("safety_gain", 1),
    ("max_force", "n"),
    ("mass_estimate", "n"),
)


class _SafetyFilter(_common.Parameterized):
    """The smallest change of the commanded forces that keeps every pair of
    active robots ``min_distance`` apart (docs/equations.md, section 11.12).

    .. pydrake_system::

        name: SafetyFilter
        input_ports:
        - state (or state_<i> per robot)
        - force_command (or force_command_<i> per robot)
        - reference
        output_ports:
        - force (or force_<i> per robot)
        - safety_telemetry

    A periodic update at t_k = k h samples the robots' states and which of
    them can move (active in the planner's ``reference`` with an actuator
    gain > 0; layout.REFERENCE_SIZE per robot); at t_k the controllers'
    commands change too, so ``force`` over [t_k, t_k + h) is
    ``model.safety.safe_forces`` of what was sampled and the commands
    computed at t_k, computed once per sample (it depends on nothing else).
    A robot that cannot move keeps its command and is an obstacle to the
    others. A partly failed actuator (0 < gain < 1) gets the filter's change
    in full. The robots' masses are the ones the controllers assume.
    ``safety_telemetry`` is, per robot, the change of the force (N, 2) and
    the sample's status (model.safety: 0 unchanged, 1 adjusted, 2 force
    limits relaxed). It computes on floats only (a QP per sample): its
    AutoDiffXd and symbolic copies exist, so that a diagram holding it can
    be cloned and converted, but raise when evaluated.

    ``min_distance``, ``gain`` (as ``safety_gain``) and ``max_force`` are
    Context parameters (``SAFETY_PARAMETERS``; ``ClosedLoopDiagram
    .set_parameter`` sets ``max_force`` here and in the controllers alike).

    Args:
        count: robots.
        period: h, s.
        mass: the masses the filter assumes, (count,) kg.
        max_force: force limits, (count,) N (inf: none).
        min_distance: D, m.
        gain: lambda, 1/s.
        initial_state: the robots' states until the first sample, (count, 6).
        per_robot: one state, command and force port per robot (the
            per-robot build) or one for all (the fleet build).
    """

    def _declare(
        self,
        *,
        count,
        period,
        mass,
        max_force,
        min_distance,
        gain,
        initial_state,
        per_robot=False,
    ):
        self._count = n = int(count)
        self._declare_parameters(
            SAFETY_PARAMETERS,
            n,
            **self._parameter_values(mass, max_force, min_distance, gain),
        )
        state, force = layout.STATE_SIZE, 2
        if per_robot:
            self._state_ports = [
                self.DeclareVectorInputPort(f"state_{i}", state) for i in range(n)
            ]
            self._command_ports = [
                self.DeclareVectorInputPort(f"force_command_{i}", force)
                for i in range(n)
            ]
        else:
            self._state_ports = [self.DeclareVectorInputPort("state", state * n)]
            self._command_ports = [
                self.DeclareVectorInputPort("force_command", force * n)
            ]
        self._reference_port = self.DeclareVectorInputPort(
            "reference", layout.REFERENCE_SIZE * n
        )
        # The sample: the states, then who can move (1) or not (0).
        self.DeclareDiscreteState(BasicVector_[self._T](self._start(initial_state)))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._sample)
        self._filtered = _common.declare_cache(
            self,
            "filtered_forces",
            self._calc_filtered,
            {
                self.xd_ticket(),
                self.all_parameters_ticket(),
                *(port.ticket() for port in self._command_ports),
            },
        )
        ticket = {self._filtered.ticket()}
        if per_robot:
            self._force_ports = [
                self.DeclareVectorOutputPort(
                    f"force_{i}",
                    force,
                    lambda c, o, i=i: o.SetFromVector(self._filtered.Eval(c).forces[i]),
                    prerequisites_of_calc=ticket,
                )
                for i in range(n)
            ]
        else:
            self._force_ports = [
                self.DeclareVectorOutputPort(
                    "force",
                    force * n,
                    lambda c, o: o.SetFromVector(self._filtered.Eval(c).forces.ravel()),
                    prerequisites_of_calc=ticket,
                )
            ]
        self._telemetry_port = self.DeclareVectorOutputPort(
            "safety_telemetry",
            SAFETY_TELEMETRY_SIZE * n,
            self._calc_telemetry,
            prerequisites_of_calc=ticket,
        )

    def _parameter_values(self, mass, max_force, min_distance, gain) -> dict:
        n = self._count
        return dict(
            min_distance=float(min_distance),
            safety_gain=float(gain),
            max_force=np.broadcast_to(np.asarray(max_force, dtype=float), (n,)),
            mass_estimate=np.broadcast_to(np.asarray(mass, dtype=float), (n,)),
        )

    def _start(self, initial_state) -> np.ndarray:
        x0 = np.asarray(initial_state, dtype=float)
        return np.concatenate(
            [x0.reshape(layout.STATE_SIZE * self._count), np.ones(self._count)]
        )

    def set_numbers(
        self, context, *, mass, max_force, min_distance, gain, initial_state
    ) -> None:
        """Writes the constructor's numbers (units as there) into ``context``
        (this system's): its parameters and the start of its sample."""
        self.set_parameters(
            context, **self._parameter_values(mass, max_force, min_distance, gain)
        )
        context.SetDiscreteState(0, self._start(initial_state))

    def get_state_input_port(self, robot: int = 0):
        return self._state_ports[robot]

    def get_force_command_input_port(self, robot: int = 0):
        return self._command_ports[robot]

    def get_reference_input_port(self):
        return self._reference_port

    def get_force_output_port(self, robot: int = 0):
        return self._force_ports[robot]

    def get_safety_telemetry_output_port(self):
        return self._telemetry_port

    def _sample(self, context, discrete_state):
        states = [port.Eval(context) for port in self._state_ports]
        reference = self._reference_port.Eval(context).reshape(self._count, -1)
        movable = (reference[:, layout.ACTIVE] > 0) & (
            reference[:, layout.ACTUATOR_GAIN] > 0
        )
        discrete_state.set_value(0, np.concatenate([*states, movable.astype(float)]))

    def _commands(self, context) -> np.ndarray:
        return np.concatenate(
            [port.Eval(context) for port in self._command_ports]
        ).reshape(self._count, 2)

    def _calc_filtered(self, context, value):
        if self._T is not float:
            raise RuntimeError(
                "the safety filter (safety.min_distance > 0) computes on floats "
                f"only (a QP per sample), not {self._T.__name__}"
            )
        n, part = self._count, self._slices
        sample = context.get_discrete_state(0).value()
        x = sample[: layout.STATE_SIZE * n].reshape(n, -1)
        p = context.get_numeric_parameter(0).value()
        value.set_value(
            safety.safe_forces(
                x[:, layout.POSITION],
                x[:, layout.VELOCITY],
                self._commands(context),
                p[part["mass_estimate"]],
                sample[layout.STATE_SIZE * n :],
                max_force=p[part["max_force"]],
                min_distance=float(p[part["min_distance"]][0]),
                gain=float(p[part["safety_gain"]][0]),
            )
        )

    def _calc_telemetry(self, context, output):
        filtered = self._filtered.Eval(context)
        change = filtered.forces - self._commands(context)
        status = np.full((self._count, 1), float(filtered.status))
        output.SetFromVector(np.hstack([change, status]).ravel())


SafetyFilter_ = _common.scalar_template(_SafetyFilter)
SafetyFilter = SafetyFilter_[None]
