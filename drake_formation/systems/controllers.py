"""The synchronous translational controller of a block of robots.

:class:`SyncController` serves one robot (robot i's controller, the
sub-Diagram ``robot_<i>`` of the per-robot build, one neighbour input per
neighbour slot) or a block of robots (the ``fleet`` build's every robot, or
a Monte Carlo batch's B copies of them, one neighbour input holding every
robot). Both forms call the same NumPy law
(:func:`drake_formation.model.law.synchronous_control`) with the timing of
:class:`_SyncControllerBase`
(:mod:`drake_formation.systems.sync_controller_base`).
:class:`HeadingController`
(:mod:`drake_formation.systems.heading_controller`) serves a block the same
way.
"""

import numpy as np

from drake_formation.systems import _common, layout, sensors
from drake_formation.systems.sync_controller_base import _SyncControllerBase

# The ring's neighbour slots of one robot: (name, link, owned).
RING_SLOTS = (("prev", 1.0, False), ("next", 1.0, True))


class _SyncController(_SyncControllerBase):
    """The synchronous formation controller of a block of robots (eqs.
    7-12; 28-29 adaptive).

    .. pydrake_system::

        name: SyncController
        input_ports:
        - state
        - reference
        - neighbor_state (or neighbor_state_<slot> per slot)
        - neighbor_reference (or neighbor_reference_<slot> per slot)
        - measurement_noise
        - draws (with drawn_gains)
        - applied_force (with filtered)
        output_ports:
        - force
        - integral
        - mass_estimate
        - reference_velocity
        - sync_error

    Reads its robots' states and references (layouts in
    :mod:`drake_formation.systems.layout`; n robots' vectors one after the
    other) and its neighbours', each reading plus its ``measurement_noise``
    (:mod:`drake_formation.systems.sensors`), and outputs the force applied
    to each robot: the law's tau_q times the reference's actuator gain,
    saturated at ``max_force``. ``sync_error`` is eps_i: the sum of the sync
    errors of the edges robot i is the first robot of (the ring: its edge to
    i+1, eq. 7). A neighbour whose reference says inactive is virtual
    (c e = 0, Remark 3); an inactive robot computes its own law with its own
    c e = 0. Timing (``continuous`` or ``sampled``): see
    :class:`_SyncControllerBase`.

    Two forms, by which of ``graph`` and ``neighbors`` is given:

    - ``graph``: the block is every robot of ``graph`` (graphs.Graph;
      ``graphs.neighbor_graph``, for a Monte Carlo batch copies side by
      side, ``graphs.Graph.tile``). ``neighbor_state`` and
      ``neighbor_reference`` hold what the robots know of each other (their
      own vectors, or delayed ones); robot i's neighbours are the graph's.
    - ``neighbors`` (default: the ring's ``RING_SLOTS``): one robot, robot
      i, with per neighbour slot (name, link, owned) in slot order
      (``graphs.Graph.row``): link 1 if it exists, 0 where an open chain
      cuts it (Remark 2); owned if robot i is the first robot of the edge.
      Each slot has the inputs ``neighbor_state_<name>`` and
      ``neighbor_reference_<name>``: the ring's ``prev`` (robot i-1) and
      ``next`` (robot i+1), a graph's the neighbours' indices (``3``, ...).

    Args:
        graph, neighbors: the block's robots and neighbours, see above.
        mode: ``continuous`` or ``sampled``.
        period: h, s (sampled mode).
        beta, Lambda, K_eps, K_r: gains (1/s, 1/s, N/m, N s/m); one number,
            or one per robot.
        adaptation_gain: Gamma of eq. 29; 0 keeps M hat fixed.
        initial_mass_estimate: M hat(0) (kg, both axes; one number, or one
            per robot).
        max_force: the actuators' largest |force|, N (saturation; inf: none).
        anti_windup: how the integral w treats a clipped command: ``none``
            (the paper's law), ``conditional`` or ``back_calculation``
            (``saturation.integral_rate_terms``).
        anti_windup_gain: k_a, 1/s: the back-calculation's rate, and the
            rate at which both methods return what they held back.
        links_down: (robot row in the block, slot, start, end) per dropped
            link (the ring's slot 0 is robot i-1, 1 is i+1), times in s
            (sampled mode).
        link_timeout: longest hold of a dropped link's last reading, s;
            None: no limit.
        noise_size: each robot's measurement noise size (default
            sensors.noise_size of the slots).
        drawn_gains: whether a ``draws`` input (systems.uncertainty)
            replaces the gains it draws.
        filtered: whether an ``applied_force`` input (a safety filter's
            output) tells the anti-windup what reached the robots.
        repair: with ``neighbors``, None or (graphs.Graph, i): robot i of
            that graph, whose slots relink as robots are abandoned
            (planner.repair, docs/equations.md section 11.14); a ``graph``
            relinks if it was made so.

    Every argument is keyword-only; ``options`` are those of
    :class:`_SyncControllerBase` (unknown names raise TypeError).
    """

    def _declare(
        self,
        *,
        graph=None,
        neighbors=None,
        noise_size=None,
        drawn_gains=False,
        filtered=False,
        repair=None,
        **options,
    ):
        if graph is not None:
            if neighbors is not None or repair is not None:
                raise TypeError("SyncController takes graph, or neighbors and repair")
            count, slots = graph.neighbor.shape
            self._declare_base(
                count=count,
                links=graph.link,
                owned=graph.slot_owned(),
                repair=(graph, range(count)) if graph.repair else None,
                **options,
            )
            # One neighbour input of every robot: slot k of robot i reads
            # its row graph.neighbor[i, k].
            names = [""]
            self._neighbor_index = graph.neighbor.T
        else:
            neighbors = RING_SLOTS if neighbors is None else neighbors
            slots = len(neighbors)
            self._declare_base(
                count=1,
                links=[[float(link) for _, link, _ in neighbors]],
                owned=[bool(mine) for _, _, mine in neighbors],
                repair=None if repair is None else (repair[0], [repair[1]]),
                **options,
            )
            names = [f"_{name}" for name, _, _ in neighbors]
            self._neighbor_index = np.arange(slots)[:, None]
        n, state, reference = self._count, layout.STATE_SIZE, layout.REFERENCE_SIZE
        self._noise_size = noise_size or sensors.noise_size(slots)
        self._state_port = self.DeclareVectorInputPort("state", state * n)
        self._reference_port = self.DeclareVectorInputPort("reference", reference * n)
        rows = n if graph is not None else 1
        states = [
            self.DeclareVectorInputPort(f"neighbor_state{name}", state * rows)
            for name in names
        ]
        references = [
            self.DeclareVectorInputPort(f"neighbor_reference{name}", reference * rows)
            for name in names
        ]
        self._neighbor_ports = {
            name[1:]: (states[k], references[k]) for k, name in enumerate(names)
        }
        self._noise_port = self.DeclareVectorInputPort(
            "measurement_noise", self._noise_size * n
        )
        if drawn_gains:
            self._declare_draws(n)
        if filtered:
            self._declare_applied(n)

    def get_state_input_port(self):
        return self._state_port

    def get_reference_input_port(self):
        return self._reference_port

    def get_measurement_noise_input_port(self):
        return self._noise_port

    def neighbor_names(self):
        """The neighbour inputs' names: the slots' (one robot), or [""]
        (``graph``: one input of every robot)."""
        return list(self._neighbor_ports)

    def get_neighbor_state_input_port(self, name=""):
        """``neighbor_state_<name>`` (slot ``name``), or ``neighbor_state``."""
        return self._neighbor_ports[str(name)][0]

    def get_neighbor_reference_input_port(self, name=""):
        """``neighbor_reference_<name>`` (slot ``name``), or
        ``neighbor_reference``."""
        return self._neighbor_ports[str(name)][1]

    def get_neighbor_state_prev_input_port(self):
        return self.get_neighbor_state_input_port("prev")

    def get_neighbor_state_next_input_port(self):
        return self.get_neighbor_state_input_port("next")

    def get_neighbor_reference_prev_input_port(self):
        return self.get_neighbor_reference_input_port("prev")

    def get_neighbor_reference_next_input_port(self):
        return self.get_neighbor_reference_input_port("next")

    def _readings(self, context):
        """(references, own state readings, per slot (neighbour reference,
        neighbour state reading)), field by field: floats for one robot,
        (n,) arrays for a block."""
        if self._count > 1:
            return self._block_readings(context)
        noise = self._noise_port.Eval(context).tolist()
        rows = [
            (state.Eval(context).tolist(), reference.Eval(context).tolist())
            for state, reference in self._neighbor_ports.values()
        ]
        read = _common.read
        return (
            self._reference_port.Eval(context).tolist(),
            read(self._state_port.Eval(context).tolist(), noise, sensors.SELF.start),
            [
                (rows[j][1], read(rows[j][0], noise, sensors.neighbor_slice(k).start))
                for k, (j,) in enumerate(self._neighbor_index)
            ],
        )

    def _block_readings(self, context):
        # The fields copied side by side once per update, the neighbours'
        # gathered from them: the law reads every field many times, and a
        # batch's synchronous update takes half the time so
        # (benchmarks/RESULTS.md, "Measurements behind the code").
        fields, evaluate = self._as.copied_fields, self._as.evaluate
        state, reference = layout.STATE_SIZE, layout.REFERENCE_SIZE
        own_state = evaluate(self._state_port, context)
        own_reference = evaluate(self._reference_port, context)
        x, ref = fields(own_state, state), fields(own_reference, reference)
        ports = list(self._neighbor_ports.values())
        if len(ports) == 1:
            neighbors = evaluate(ports[0][0], context)
            heard = evaluate(ports[0][1], context)
        else:
            neighbors = np.concatenate([evaluate(p, context) for p, _ in ports])
            heard = np.concatenate([evaluate(p, context) for _, p in ports])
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
