"""Synchronous translational controllers and heading controllers.

:class:`SyncController` is robot i's controller in the per-robot build; it
reads its neighbours (the ring's two, or a graph's).
:class:`FleetSyncController` evaluates every robot's law at once for the
``fleet`` build. Both call the same NumPy law
(:func:`drake_formation.model.law.synchronous_control`) and share the timing
mechanism of :class:`_SyncControllerBase`
(:mod:`drake_formation.systems.sync_controller_base`). :class:`HeadingController`
(in :mod:`drake_formation.systems.heading_controller`) serves one robot or,
with a ``count``, a whole fleet.
"""

import numpy as np

from drake_formation.systems import _common, layout, sensors
from drake_formation.systems.sync_controller_base import _SyncControllerBase


class _SyncController(_SyncControllerBase):
    """Robot i's synchronous formation controller (eqs. 7-12; 28-29 adaptive).

    .. pydrake_system::

        name: SyncController
        input_ports:
        - state
        - reference
        - neighbor_state_prev (per neighbour slot)
        - neighbor_state_next
        - neighbor_reference_prev (per neighbour slot)
        - neighbor_reference_next
        - measurement_noise
        - draws (with drawn_gains)
        - applied_force (with filtered)
        output_ports:
        - force
        - integral
        - mass_estimate
        - reference_velocity
        - sync_error

    Reads its own and its neighbours' states and references (layouts in
    :mod:`drake_formation.systems.layout`), each reading plus its
    ``measurement_noise`` (:mod:`drake_formation.systems.sensors`), and
    outputs the force applied to the robot: the law's tau_q times the
    reference's actuator gain, saturated at ``max_force``. Each neighbour
    slot has the inputs ``neighbor_state_<name>`` and
    ``neighbor_reference_<name>``: the ring's ``prev`` (robot i-1) and
    ``next`` (robot i+1), a graph's the neighbours' indices (``3``, ...).
    ``sync_error`` is eps_i: the sum of the sync errors of the edges robot i
    is the first robot of (the ring: its edge to i+1, eq. 7).
    A neighbour whose reference says inactive is virtual (c e = 0, Remark 3);
    an inactive robot computes its own law with its own c e = 0.
    Timing (``continuous`` or ``sampled``): see :class:`_SyncControllerBase`.

    Args:
        mode: ``continuous`` or ``sampled``.
        period: h, s (sampled mode).
        neighbors: per neighbour slot (name, link, owned), in slot order
            (``graphs.Graph.row``): link 1 if it exists, 0 where an open chain
            cuts it (Remark 2); owned if robot i is the first robot of the
            edge. Default: the ring's (prev, 1, False), (next, 1, True).
        beta, Lambda, K_eps, K_r: gains (1/s, 1/s, N/m, N s/m).
        adaptation_gain: Gamma of eq. 29; 0 keeps M hat fixed.
        initial_mass_estimate: M hat(0) (one number, kg, both axes).
        max_force: the actuators' largest |force|, N (saturation; inf: none).
        anti_windup: how the integral w treats a clipped command: ``none``
            (the paper's law), ``conditional`` or ``back_calculation``
            (``saturation.integral_rate_terms``).
        anti_windup_gain: k_a, 1/s: the back-calculation's rate, and the
            rate at which both methods return what they held back.
        links_down: (0, side, start, end) per dropped link, side 0 for robot
            i-1 and 1 for i+1, times in s (sampled mode).
        link_timeout: longest hold of a dropped link's last reading, s;
            None: no limit.
        drawn_gains: whether a ``draws`` input (systems.uncertainty)
            replaces the gains it draws.
        filtered: whether an ``applied_force`` input (a safety filter's
            output) tells the anti-windup what reached the robots.
        repair: None, or (graphs.Graph, i): robot i of that graph, whose slots
            (``neighbors``, the graph's row i) relink as robots are
            abandoned (planner.repair, docs/equations.md section 11.14).

    Every argument is keyword-only; ``options`` are those of
    :class:`_SyncControllerBase` (unknown names raise TypeError).
    """

    _one_robot = True

    def _declare(
        self,
        *,
        neighbors=(("prev", 1.0, False), ("next", 1.0, True)),
        noise_size=sensors.NOISE_SIZE,
        drawn_gains=False,
        filtered=False,
        repair=None,
        **options,
    ):
        names = [str(name) for name, _, _ in neighbors]
        self._declare_base(
            count=1,
            links=[[float(link) for _, link, _ in neighbors]],
            owned=[bool(mine) for _, _, mine in neighbors],
            repair=None if repair is None else (repair[0], [repair[1]]),
            **options,
        )
        state, reference = layout.STATE_SIZE, layout.REFERENCE_SIZE
        self._state_port = self.DeclareVectorInputPort("state", state)
        self._reference_port = self.DeclareVectorInputPort("reference", reference)
        self._neighbor_state_ports = {
            name: self.DeclareVectorInputPort(f"neighbor_state_{name}", state)
            for name in names
        }
        self._neighbor_reference_ports = {
            name: self.DeclareVectorInputPort(f"neighbor_reference_{name}", reference)
            for name in names
        }
        self._noise_port = self.DeclareVectorInputPort("measurement_noise", noise_size)
        if drawn_gains:
            self._declare_draws(self._count)
        if filtered:
            self._declare_applied(self._count)

    def get_state_input_port(self):
        return self._state_port

    def get_reference_input_port(self):
        return self._reference_port

    def get_measurement_noise_input_port(self):
        return self._noise_port

    def neighbor_names(self):
        """The neighbour slots' names, in slot order."""
        return list(self._neighbor_state_ports)

    def get_neighbor_state_input_port(self, name):
        """Slot ``name``'s ``neighbor_state_<name>`` input."""
        return self._neighbor_state_ports[str(name)]

    def get_neighbor_reference_input_port(self, name):
        """Slot ``name``'s ``neighbor_reference_<name>`` input."""
        return self._neighbor_reference_ports[str(name)]

    def get_neighbor_state_prev_input_port(self):
        return self.get_neighbor_state_input_port("prev")

    def get_neighbor_state_next_input_port(self):
        return self.get_neighbor_state_input_port("next")

    def get_neighbor_reference_prev_input_port(self):
        return self.get_neighbor_reference_input_port("prev")

    def get_neighbor_reference_next_input_port(self):
        return self.get_neighbor_reference_input_port("next")

    def _readings(self, context):
        noise = self._noise_port.Eval(context).tolist()
        state = self._state_port.Eval(context).tolist()
        neighbors = [
            (
                reference.Eval(context).tolist(),
                _common.read(
                    state_port.Eval(context).tolist(),
                    noise,
                    sensors.neighbor_slice(k).start,
                ),
            )
            for k, (state_port, reference) in enumerate(
                zip(
                    self._neighbor_state_ports.values(),
                    self._neighbor_reference_ports.values(),
                    strict=True,
                )
            )
        ]
        return (
            self._reference_port.Eval(context).tolist(),
            _common.read(state, noise, sensors.SELF.start),
            neighbors,
        )


class _FleetSyncController(_SyncControllerBase):
    """Every robot's synchronous controller at once (the ``fleet`` build).

    .. pydrake_system::

        name: FleetSyncController
        input_ports:
        - state
        - neighbor_state
        - reference
        - neighbor_reference
        - measurement_noise
        - draws (with drawn_gains)
        - applied_force (with filtered)
        output_ports:
        - force
        - integral
        - mass_estimate
        - reference_velocity
        - sync_error

    ``state`` and ``reference`` are all robots' vectors one after the other
    (n x 6 and n x 20); ``neighbor_state`` and ``neighbor_reference`` are
    what the robots know of each other (the same, or delayed); robot i's
    neighbours are ``graph``'s (the ring: i-1 and i+1 modulo n). The
    law and its timing are those of :class:`SyncController`, robot by robot
    (:func:`drake_formation.model.law.fleet_synchronous_control`).

    Args:
        count: n robots.
        graph: their ``graphs.Graph`` (``graphs.neighbor_graph``; for the Monte
            Carlo batch, copies side by side, ``graphs.Graph.tile``).
        K_r, initial_mass_estimate, max_force: one number or one per robot.
        links_down: (robot, slot, start, end) per dropped link.
        Others: as for :class:`SyncController`.
    """

    def _declare(
        self,
        *,
        count: int,
        graph,
        drawn_gains=False,
        filtered=False,
        **options,
    ):
        self._neighbor_index = graph.neighbor.T
        self._declare_base(
            count=count,
            links=graph.link,
            owned=graph.slot_owned(),
            repair=(graph, range(count)) if graph.repair else None,
            **options,
        )
        self._state_port = self.DeclareVectorInputPort(
            "state", layout.STATE_SIZE * count
        )
        self._neighbor_state_port = self.DeclareVectorInputPort(
            "neighbor_state", layout.STATE_SIZE * count
        )
        self._reference_port = self.DeclareVectorInputPort(
            "reference", layout.REFERENCE_SIZE * count
        )
        self._neighbor_reference_port = self.DeclareVectorInputPort(
            "neighbor_reference", layout.REFERENCE_SIZE * count
        )
        self._noise_size = sensors.noise_size(graph.neighbor.shape[1])
        self._noise_port = self.DeclareVectorInputPort(
            "measurement_noise", self._noise_size * count
        )
        if drawn_gains:
            self._declare_draws(self._count)
        if filtered:
            self._declare_applied(self._count)

    def get_state_input_port(self):
        return self._state_port

    def get_neighbor_state_input_port(self):
        return self._neighbor_state_port

    def get_neighbor_reference_input_port(self):
        return self._neighbor_reference_port

    def get_reference_input_port(self):
        return self._reference_port

    def get_measurement_noise_input_port(self):
        return self._noise_port

    def _readings(self, context):
        # The fields copied side by side once per update, the neighbours'
        # gathered from them: the law reads every field many times, and a
        # batch's synchronous update takes half the time so
        # (benchmarks/RESULTS.md, "Measurements behind the code").
        fields, evaluate = self._as.copied_fields, self._as.evaluate
        state, reference = layout.STATE_SIZE, layout.REFERENCE_SIZE
        own_state = evaluate(self._state_port, context)
        own_reference = evaluate(self._reference_port, context)
        x, ref = fields(own_state, state), fields(own_reference, reference)
        neighbors = evaluate(self._neighbor_state_port, context)
        heard = evaluate(self._neighbor_reference_port, context)
        # Without delays, the neighbour inputs are views of the robots' own.
        same = _common.same_vector
        neighbors = x if same(neighbors, own_state) else fields(neighbors, state)
        heard = ref if same(heard, own_reference) else fields(heard, reference)
        noise = fields(evaluate(self._noise_port, context), self._noise_size)
        read, take = _common.read, np.take
        return (
            ref,
            read(x, noise, sensors.SELF.start),
            [
                (
                    take(heard, index, axis=1),
                    read(
                        take(neighbors, index, axis=1),
                        noise,
                        sensors.neighbor_slice(k).start,
                    ),
                )
                for k, index in enumerate(self._neighbor_index)
            ],
        )


SyncController_ = _common.scalar_template(_SyncController)
SyncController = SyncController_[None]
FleetSyncController_ = _common.scalar_template(_FleetSyncController)
FleetSyncController = FleetSyncController_[None]
