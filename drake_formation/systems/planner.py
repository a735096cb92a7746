"""The high-level planner: desired trajectories, couplings, faults, abandonment."""

import typing

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import LeafSystem, ValueProducer

from drake_formation.formation import SuperellipseFormation
from drake_formation.systems import layout

# Events scheduled at a time take effect from that time on; this slack (s)
# keeps a sample time computed as k * period from missing an event by a
# rounding error.
TIME_SLACK = 1e-9


class Fault(typing.NamedTuple):
    robot: int
    time: float  # s
    actuator_gain: float


class Abandonment(typing.NamedTuple):
    robot: int
    time: float  # s


# Sample times whose references are computed together (see FormationPlanner).
BLOCK = 256


def fleet_status(t, count, faults=(), abandon=()):
    """Returns (active, actuator_gain) at time(s) t (s), shape t.shape + (n,).

    A fault sets robot k's actuator gain from its time on (the latest fault
    that has begun wins); an abandoned robot is inactive (virtual, Remark 3)
    and its gain is 0 from the abandonment time on.
    """
    t = np.asarray(t, dtype=float)
    active = np.ones((*t.shape, count))
    gain = np.ones((*t.shape, count))
    for fault in sorted(faults, key=lambda f: f.time):
        started = t >= fault.time - TIME_SLACK
        gain[..., fault.robot] = np.where(
            started, fault.actuator_gain, gain[..., fault.robot]
        )
    for item in abandon:
        started = t >= item.time - TIME_SLACK
        active[..., item.robot] = np.where(started, 0.0, active[..., item.robot])
        gain[..., item.robot] = np.where(started, 0.0, gain[..., item.robot])
    return active, gain


class FormationPlanner(LeafSystem):
    """Every robot's reference: desired motion, coupling, status.

    .. pydrake_system::

        name: FormationPlanner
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

    The references are a pure function of time. With a ``sample_period`` h,
    those at the sample times k h are computed BLOCK at a time in one
    vectorized call and memoized (the controllers read them only there);
    other times are evaluated directly.

    Args:
        formation: the superellipse formation of all robots.
        faults: scheduled actuator faults.
        abandon: scheduled abandonments.
        sample_period: the controllers' period h (s), or None.
    """

    def __init__(
        self,
        *,
        formation: SuperellipseFormation,
        faults: typing.Sequence[Fault] = (),
        abandon: typing.Sequence[Abandonment] = (),
        sample_period: float | None = None,
    ):
        super().__init__()
        self._period = sample_period
        self._memo = (None, None)  # (block index, its references)
        self._formation = formation
        self._faults = tuple(faults)
        self._abandon = tuple(abandon)
        self._count = formation.count
        self._fleet = self.DeclareCacheEntry(
            "fleet_reference",
            ValueProducer(
                allocate=Value(np.zeros((self._count, layout.REFERENCE_SIZE))).Clone,
                calc=self._calc_fleet,
            ),
            {self.time_ticket()},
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
            layout.REFERENCE_SIZE * self._count,
            lambda context, output: output.SetFromVector(
                self._fleet.Eval(context).ravel()
            ),
            prerequisites_of_calc={self._fleet.ticket()},
        )

    def get_reference_output_port(self, robot: int):
        return self._ports[robot]

    def get_fleet_reference_output_port(self):
        return self._fleet_port

    def references(self, t) -> np.ndarray:
        """Returns every robot's reference vector at time(s) t (s): shape
        t.shape + (n, 20)."""
        t = np.asarray(t, dtype=float)
        reference = self._formation.reference(t)
        active, gain = fleet_status(t, self._count, self._faults, self._abandon)
        return np.concatenate(
            [reference.to_vectors(), active[..., None], gain[..., None]], axis=-1
        )

    def fleet_reference(self, t: float) -> np.ndarray:
        """Returns (n, 20): every robot's reference vector at time t (s)."""
        if self._period:
            k = round(t / self._period)
            if abs(t - k * self._period) <= 1e-12 * max(1.0, abs(t)):
                block, offset = divmod(k, BLOCK)
                if self._memo[0] != block:
                    times = (block * BLOCK + np.arange(BLOCK)) * self._period
                    self._memo = (block, self.references(times))
                return self._memo[1][offset]
        return self.references(t)

    def _calc_fleet(self, context, value):
        value.set_value(self.fleet_reference(context.get_time()))
