"""The network between the robots: a transport delay of whole control periods."""

import numpy as np

from drake_formation.systems import _common, layout


class _NetworkDelay:
    """A signal received ``steps`` control periods late (sampled mode).

    .. pydrake_system::

        name: NetworkDelay
        input_ports:
        - u
        - draws (with drawn)
        output_ports:
        - delayed_u

    A periodic update every ``period`` h, at t_k = k h (k = 0 included),
    appends the input to a buffer of ``steps`` samples and drops the oldest;
    ``delayed_u`` is the oldest, u(t_{k-steps+1}) over [t_k, t_{k+1}). A
    controller that reads it at t_k sees the pre-update buffer, so it reads
    u(t_{k-steps}): the delay of docs/equations.md section 11.8. This is
    Drake's ``DiscreteTimeDelay(period, steps - 1, size)``, whose buffer
    starts as zeros, with a buffer that starts full of ``initial`` (the
    signal as it was before t = 0: robots at rest at their start), so that
    the default Context is the scenario's start.

    The buffer is ``steps`` discrete-state groups, oldest first;
    ``delayed_u`` is the first group's state port (no Python per read).
    With ``drawn`` (a delay of robot states), a ``draws`` input
    (systems.uncertainty) moves every buffered state by its initial
    offsets when a Simulator initializes, as the plants move.
    Scalar types: double, AutoDiffXd, Expression.

    Args:
        period: h, s.
        steps: the delay in control periods, >= 1.
        initial: the buffer's initial samples, (size,).
        drawn: whether a ``draws`` input moves the buffered states.
    """

    def _declare(self, *, period: float, steps: int, initial, drawn: bool = False):
        if not steps >= 1:
            raise ValueError(f"network.delay_steps must be >= 1 here, got {steps!r}")
        initial = np.asarray(initial, dtype=float)
        self._steps = int(steps)
        self._ops = _common.ops(self._T, one_robot=True)
        self._input_port = self.DeclareVectorInputPort("u", initial.size)
        groups = [self.DeclareDiscreteState(initial) for _ in range(self._steps)]
        self._output_port = self.DeclareStateOutputPort("delayed_u", groups[0])
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self._draws_port = None
        if drawn:
            robots = initial.size // layout.STATE_SIZE
            self._draws_port = self.DeclareVectorInputPort(
                "draws", layout.DRAW_SIZE * robots
            )
            self.DeclareInitializationUnrestrictedUpdateEvent(self._offset_start)

    def get_draws_input_port(self):
        """The ``draws`` input, or None (not ``drawn``)."""
        return self._draws_port

    def state_names(self) -> dict:
        """The names of the state (for linearization): the buffer's
        groups, ``buffer_0`` the one ``delayed_u`` gives."""
        return {"discrete": [f"buffer_{k}" for k in range(self._steps)]}

    def _offset_start(self, context, state):
        draws = _common.as_float(self._draws_port.Eval(context))
        draws = draws.reshape(-1, layout.DRAW_SIZE)
        buffer, group = context.get_discrete_state(), self._ops.group
        values = state.get_mutable_discrete_state()
        for k in range(self._steps):
            x = np.asarray(group(buffer, k)).reshape(-1, layout.STATE_SIZE)
            values.set_value(k, _common.drawn_start(x, draws).ravel())

    def set_numbers(self, context, *, initial) -> None:
        """Fills the buffer in ``context`` (this system's) with ``initial``
        (size,), as the constructor's."""
        initial = np.asarray(initial, dtype=float).ravel()
        for k in range(self._steps):
            context.SetDiscreteState(k, initial)

    @property
    def steps(self) -> int:
        return self._steps

    def get_input_port(self):
        return self._input_port

    def get_output_port(self):
        return self._output_port

    def _update(self, context, discrete_state):
        buffer, group = context.get_discrete_state(), self._ops.group
        for k in range(1, self._steps):
            discrete_state.set_value(k - 1, group(buffer, k))
        discrete_state.set_value(self._steps - 1, self._input_port.Eval(context))


NetworkDelay_ = _common.scalar_template(_NetworkDelay)
NetworkDelay = NetworkDelay_[None]
