"""The guard of a Monte Carlo batch: freezes a copy of the robots that diverged."""

import numpy as np

from drake_formation.systems import _common, layout


def runaway(x, q_desired, bound: float) -> np.ndarray:
    """Returns (B,) whether each of B copies of n robots went wrong: a
    non-finite state, or a robot farther than ``bound`` (m) from its
    desired position. x is (B, n, 6) (m, rad, m/s, rad/s), q_desired
    (n, 2) or (B, n, 2), m."""
    # By components and squared: a norm over an axis of 2 costs 7x more,
    # and this runs at every step.
    x_, y_ = layout.POSITION.start, layout.POSITION.start + 1
    dx, dy = q_desired[..., 0] - x[:, :, x_], q_desired[..., 1] - x[:, :, y_]
    # Not "> bound ** 2": a NaN error counts as a runaway.
    far = ~((dx * dx + dy * dy).max(axis=1, initial=0.0) <= bound * bound)
    # A NaN or an infinity makes the sum non-finite: where it is finite (the
    # rule), the state is (a sum is 2x faster than the test of each entry).
    with np.errstate(over="ignore", invalid="ignore"):
        total = np.sum(x)
    if np.isfinite(total):
        return far
    return far | ~np.isfinite(x).all(axis=(1, 2))


class _BatchGuard:
    """Freezes each copy of a batch (``build_diagram(..., copies=B)``) that
    diverges, so that it can neither slow nor stop the others.

    .. pydrake_system::

        name: BatchGuard
        input_ports:
        - state
        - reference
        output_ports:
        - frozen

    A periodic update every ``period`` (s), at t_k = k h, checks each of
    the ``copies`` copies of ``count`` robots (``state``: B n x 6,
    ``reference``: B n x 20, copy after copy) with :func:`runaway`, the
    check the run's monitor makes: a copy that fails it is frozen from t_k
    on, for good. Its discrete state holds, per copy, the time it was
    frozen (inf: running); ``frozen`` is 1 for every robot of a frozen copy
    and 0 for the others (B n), a state output (no Python per read), into
    the plant's ``frozen`` input, which holds those robots still. The other
    copies' numbers do not change. Scalar types: double, AutoDiffXd (it
    compares the values), Expression (it cannot be evaluated: it compares
    numbers).

    Args:
        count: n robots per copy. copies: B.
        period: h, s (the control period; the log period in continuous
            mode).
        bound: the largest position error, m (runaway_position_error).
    """

    def _declare(self, *, count: int, copies: int, period: float, bound: float):
        self._count, self._copies, self._bound = int(count), int(copies), float(bound)
        self._period = float(period)
        self._ops = _common.ops(self._T, one_robot=False)
        size = self._count * self._copies
        self._state_port = self.DeclareVectorInputPort(
            "state", layout.STATE_SIZE * size
        )
        self._reference_port = self.DeclareVectorInputPort(
            "reference", layout.REFERENCE_SIZE * size
        )
        # Group 0, per copy, when it was frozen; group 1, per robot, whether
        # (derivable from group 0, but a state output costs no Python per
        # read, and the plant reads it at every integrator stage).
        self.DeclareDiscreteState(np.full(self._copies, np.inf))
        frozen = self.DeclareDiscreteState(np.zeros(size))
        self._frozen_port = self.DeclareStateOutputPort("frozen", frozen)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def get_state_input_port(self):
        return self._state_port

    def get_reference_input_port(self):
        return self._reference_port

    def get_frozen_output_port(self):
        return self._frozen_port

    def period(self) -> float:
        """h, s: the checks are at t_k = k h."""
        return self._period

    def at_check(self, t: float) -> bool:
        """Whether t (s) is one of the check times t_k = k h (to rounding)."""
        return _common.sample_index(t, self._period) is not None

    def frozen_times(self, context) -> np.ndarray:
        """Returns (B,): when each copy was frozen, s (inf: never)."""
        state = self._ops.group(context.get_discrete_state(), 0)
        return _common.as_float(state).copy()

    def _update(self, context, discrete_state):
        as_float, evaluate = _common.as_float, self._ops.evaluate
        times = as_float(self._ops.group(context.get_discrete_state(), 0))
        shape = (self._copies, self._count, -1)
        x = as_float(evaluate(self._state_port, context)).reshape(shape)
        reference = as_float(evaluate(self._reference_port, context))
        q_desired = reference.reshape(shape)[:, :, layout.Q_DESIRED]
        wrong = runaway(x, q_desired, self._bound) & np.isinf(times)
        if np.any(wrong):
            times = np.where(wrong, _common.time(context), times)
            discrete_state.set_value(0, times)
            frozen = np.repeat(np.isfinite(times), self._count).astype(float)
            discrete_state.set_value(1, frozen)


BatchGuard_ = _common.scalar_template(_BatchGuard)
BatchGuard = BatchGuard_[None]
