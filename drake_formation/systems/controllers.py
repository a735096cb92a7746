"""Synchronous translational controllers and heading controllers.

:class:`SyncController` is robot i's controller in the per-robot build; it
reads its two ring neighbours. :class:`FleetSyncController` evaluates every
robot's law at once for the ``fleet`` build. Both call the same NumPy law
(:func:`drake_formation.model.law.synchronous_control`) and share the timing
mechanism of :class:`_SyncControllerBase`. :class:`HeadingController`
(in :mod:`drake_formation.systems.heading_controller`) serves one robot or,
with a ``count``, a whole fleet.
"""

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from drake_formation.model import law
from drake_formation.model.events import TIME_SLACK
from drake_formation.systems import _common, layout, sensors

# Numeric parameter entries of the sync controllers; K_r follows, per robot.
_BETA, _LAMBDA, _K_EPS, _GAMMA, _K_R = range(5)


def _matrices(ref, part):
    return ref[..., part].reshape((*ref.shape[:-1], 2, 2))


def _coupled_error(reference, state):
    """z = c e and z' of robots given their reference and state rows."""
    e = reference[..., layout.Q_DESIRED] - state[..., layout.POSITION]
    e_dot = reference[..., layout.V_DESIRED] - state[..., layout.VELOCITY]
    return law.coupled_error(
        _matrices(reference, layout.COUPLING),
        _matrices(reference, layout.COUPLING_DOT),
        e,
        e_dot,
    )


def _velocity_block(terms):
    """[v, v'] per robot, raveled: ``terms``' reference velocity and rate."""
    return np.concatenate([terms.velocity, terms.velocity_rate], axis=-1).ravel()


def _control(
    ref,
    x,
    ref_prev,
    x_prev,
    ref_next,
    x_next,
    w,
    mass_estimate,
    link_next,
    link_prev,
    gains,
):
    """The law at one robot's (or every robot's) readings of itself and of
    its neighbours i-1 and i+1: vectors (..., 20) and (..., 6).

    A neighbour whose reference says inactive is virtual (c e = 0, Remark 3);
    an inactive robot computes its own law with its own c e = 0.
    """
    active = ref[..., layout.ACTIVE, None]
    z_prev, z_dot_prev = _coupled_error(ref_prev, x_prev)
    z_next, z_dot_next = _coupled_error(ref_next, x_next)
    active_prev = ref_prev[..., layout.ACTIVE, None]
    active_next = ref_next[..., layout.ACTIVE, None]
    return law.synchronous_control(
        e=active * (ref[..., layout.Q_DESIRED] - x[..., layout.POSITION]),
        e_dot=active * (ref[..., layout.V_DESIRED] - x[..., layout.VELOCITY]),
        v_desired=ref[..., layout.V_DESIRED],
        a_desired=ref[..., layout.A_DESIRED],
        v=x[..., layout.VELOCITY],
        c=_matrices(ref, layout.COUPLING),
        c_dot=_matrices(ref, layout.COUPLING_DOT),
        c_ddot=_matrices(ref, layout.COUPLING_DDOT),
        w=w,
        mass_estimate=mass_estimate,
        z_next=active_next * z_next,
        z_dot_next=active_next * z_dot_next,
        z_prev=active_prev * z_prev,
        z_dot_prev=active_prev * z_dot_prev,
        link_next=link_next,
        link_prev=link_prev,
        **gains,
    )


class _SyncControllerBase(LeafSystem):
    """Timing, state and outputs shared by the synchronous controllers.

    ``continuous``: the law is evaluated continuously; the integral w = int s
    and the mass estimate are continuous states integrated by the simulator.
    ``sampled``: a periodic discrete update at t_k = k h (k = 0 included)
    computes the force from the inputs at t_k and holds it over
    [t_k, t_k + h); w_{k+1} = w_k + h s_k and M hat likewise. The discrete
    state is that sample: [force, w_k, s_k, M hat_k, M hat'_k], each block
    2 per robot, then the network's hold: the last neighbour readings
    received (i-1, then i+1; 6 per robot each) and how long ago (2 per
    robot, s; inf: never), then the reference velocity (4 per robot).

    ``reference_velocity`` is [v, v'] per robot: the velocity c^{-1} u the
    law steers the robot to (eq. 10), m/s, and its rate, m/s^2
    (``law.LawTerms``), for a heading controller that faces it.

    Links (sampled mode): while robot i's link from a neighbour is down
    (``links_down``), it uses the last reading received; once that is older
    than ``link_timeout`` (or was never received) the neighbour is virtual.

    Subclasses declare the inputs and implement ``_readings``.
    """

    def __init__(
        self,
        *,
        count,
        mode,
        period,
        beta,
        Lambda,
        K_eps,
        K_r,
        adaptation_gain,
        initial_mass_estimate,
        link_next,
        link_prev,
        max_force=np.inf,
        links_down=(),
        link_timeout=None,
    ):
        super().__init__()
        _common.check_timing(mode, period)
        self._count = n = count
        self._link_next = np.broadcast_to(np.asarray(link_next, dtype=float), (n,))
        self._link_prev = np.broadcast_to(np.asarray(link_prev, dtype=float), (n,))
        self._mode = mode
        self._period = period
        # (robot row, 0 for i-1 or 1 for i+1, start s, end s) of each drop.
        self._links_down = tuple(links_down)
        self._timeout = np.inf if link_timeout is None else float(link_timeout)
        self._max_force = np.broadcast_to(np.asarray(max_force, dtype=float), (n,))
        K_r = np.broadcast_to(np.asarray(K_r, dtype=float), (n,))
        self.DeclareNumericParameter(
            BasicVector(np.concatenate([[beta, Lambda, K_eps, adaptation_gain], K_r]))
        )
        mass0 = np.repeat(
            np.broadcast_to(np.asarray(initial_mass_estimate, dtype=float), (n,)), 2
        )
        self._blocks = [slice(2 * n * k, 2 * n * (k + 1)) for k in range(5)]
        self._held = (slice(10 * n, 16 * n), slice(16 * n, 22 * n))
        self._age = slice(22 * n, 24 * n)
        self._velocity = slice(24 * n, 28 * n)
        force, w, _, mass, _ = self._blocks
        if mode == "continuous":
            self.DeclareContinuousState(
                BasicVector(np.concatenate([np.zeros(2 * n), mass0]))
            )
            self._terms = self.DeclareCacheEntry(
                "control_terms",
                ValueProducer(allocate=Value(object()).Clone, calc=self._calc_terms),
                {self.all_sources_ticket()},
            )
            self._force_port = self.DeclareVectorOutputPort(
                "force",
                2 * n,
                self._calc_continuous_force,
                prerequisites_of_calc={self._terms.ticket()},
            )
            state_slice = self._continuous_slice_port
            self._integral_port = state_slice("integral", slice(0, 2 * n))
            self._mass_port = state_slice("mass_estimate", slice(2 * n, 4 * n))
            self._velocity_port = self.DeclareVectorOutputPort(
                "reference_velocity",
                4 * n,
                lambda c, o: o.SetFromVector(_velocity_block(self._terms.Eval(c)[0])),
                prerequisites_of_calc={self._terms.ticket()},
            )
        else:
            sample0 = np.zeros(28 * n)
            sample0[mass] = mass0
            sample0[self._age] = np.inf
            self.DeclareDiscreteState(sample0)
            self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
            self._force_port = self._discrete_slice_port("force", force)
            self._integral_port = self._discrete_slice_port("integral", w)
            self._mass_port = self._discrete_slice_port("mass_estimate", mass)
            self._velocity_port = self._discrete_slice_port(
                "reference_velocity", self._velocity
            )

    def _continuous_slice_port(self, name, index):
        return self.DeclareVectorOutputPort(
            name,
            index.stop - index.start,
            lambda c, o: o.SetFromVector(
                c.get_continuous_state_vector().CopyToVector()[index]
            ),
            prerequisites_of_calc={self.xc_ticket()},
        )

    def _discrete_slice_port(self, name, index):
        return self.DeclareVectorOutputPort(
            name,
            index.stop - index.start,
            lambda c, o: o.SetFromVector(c.get_discrete_state_vector().value()[index]),
            prerequisites_of_calc={self.xd_ticket()},
        )

    def get_force_output_port(self):
        return self._force_port

    def get_integral_output_port(self):
        return self._integral_port

    def get_mass_estimate_output_port(self):
        return self._mass_port

    def get_reference_velocity_output_port(self):
        return self._velocity_port

    def _gains(self, context):
        p = context.get_numeric_parameter(0).value()
        return dict(
            beta=p[_BETA],
            Lambda=p[_LAMBDA],
            K_eps=p[_K_EPS],
            adaptation_gain=p[_GAMMA],
            K_r=p[_K_R:],
        )

    def _readings(self, context):
        """Returns (ref, x, ref_prev, x_prev, ref_next, x_next): the robots'
        references (n, 20) and state readings (n, 6), noise included, of
        themselves and of their neighbours i-1 and i+1."""
        raise NotImplementedError

    def _evaluate(self, context, w, mass_estimate, previous=None):
        """Returns (law.ControlTerms with (n, 2) arrays, actuator gains (n,),
        the network's new hold state or None). ``previous`` is the last
        discrete state (sampled mode), whose hold the links update."""
        ref, x, ref_prev, x_prev, ref_next, x_next = self._readings(context)
        hold = None
        if previous is not None and self._links_down:
            (x_prev, x_next), (ref_prev, ref_next), hold = self._hold(
                context.get_time(), previous, (x_prev, x_next), (ref_prev, ref_next)
            )
        terms = _control(
            ref,
            x,
            ref_prev,
            x_prev,
            ref_next,
            x_next,
            w,
            mass_estimate,
            self._link_next,
            self._link_prev,
            self._gains(context),
        )
        return terms, ref[:, layout.ACTUATOR_GAIN], hold

    def _hold(self, t, previous, readings, references):
        """Applies dropped links at t: held readings, virtual neighbours."""
        n = self._count
        up = np.ones((n, 2), dtype=bool)
        for row, side, start, end in self._links_down:
            if start - TIME_SLACK <= t < end - TIME_SLACK:
                up[row, side] = False
        age = np.where(up, 0.0, previous[self._age].reshape(n, 2) + self._period)
        virtual = (age > self._timeout) | np.isinf(age)
        used, refs, held = [], [], []
        for side in (0, 1):
            last = previous[self._held[side]].reshape(n, 6)
            reading = np.where(up[:, side, None], readings[side], last)
            used.append(reading)
            held.append(reading.ravel())
            ref = references[side].copy()
            ref[:, layout.ACTIVE] *= ~virtual[:, side]
            refs.append(ref)
        return used, refs, np.concatenate([*held, age.ravel()])

    def _applied(self, gain, force):
        """The force the actuators deliver: the law's, times the actuator
        gain, saturated at ``max_force``."""
        return law.saturate(gain[:, None] * force, self._max_force)

    # Continuous mode.
    def _calc_terms(self, context, value):
        xc = context.get_continuous_state_vector().CopyToVector()
        n = self._count
        terms, gain, _ = self._evaluate(
            context, xc[0 : 2 * n].reshape(n, 2), xc[2 * n :].reshape(n, 2)
        )
        value.set_value((terms, gain))

    def _calc_continuous_force(self, context, output):
        terms, gain = self._terms.Eval(context)
        output.SetFromVector(self._applied(gain, terms.force).ravel())

    def DoCalcTimeDerivatives(self, context, derivatives):
        if self._mode != "continuous":
            return  # Drake calls this for the empty state of a sampled system.
        terms, _ = self._terms.Eval(context)
        derivatives.get_mutable_vector().SetFromVector(
            np.concatenate([terms.integral_rate.ravel(), terms.mass_rate.ravel()])
        )

    # Sampled mode.
    def _update(self, context, discrete_state):
        previous = context.get_discrete_state_vector().value()
        _, w_block, s_block, mass_block, rate_block = self._blocks
        h, n = self._period, self._count
        w = previous[w_block] + h * previous[s_block]
        mass = previous[mass_block] + h * previous[rate_block]
        terms, gain, hold = self._evaluate(
            context, w.reshape(n, 2), mass.reshape(n, 2), previous
        )
        if hold is None:
            hold = previous[10 * n : 24 * n]
        discrete_state.get_mutable_vector().SetFromVector(
            np.concatenate(
                [
                    self._applied(gain, terms.force).ravel(),
                    w,
                    terms.integral_rate.ravel(),
                    mass,
                    terms.mass_rate.ravel(),
                    hold,
                    _velocity_block(terms),
                ]
            )
        )


class SyncController(_SyncControllerBase):
    """Robot i's synchronous formation controller (eqs. 7-12; 28-29 adaptive).

    .. pydrake_system::

        name: SyncController
        input_ports:
        - state
        - reference
        - neighbor_state_prev
        - neighbor_state_next
        - neighbor_reference_prev
        - neighbor_reference_next
        - measurement_noise
        output_ports:
        - force
        - integral
        - mass_estimate
        - reference_velocity

    Reads its own and its ring neighbours' (i-1, i+1) states and references
    (layouts in :mod:`drake_formation.systems.layout`), each reading plus
    its ``measurement_noise`` (:mod:`drake_formation.systems.sensors`), and
    outputs the force applied to the robot: the law's tau_q times the
    reference's actuator gain, saturated at ``max_force``.
    A neighbour whose reference says inactive is virtual (c e = 0, Remark 3);
    an inactive robot computes its own law with its own c e = 0.
    Timing (``continuous`` or ``sampled``): see :class:`_SyncControllerBase`.

    Args:
        mode: ``continuous`` or ``sampled``.
        period: h, s (sampled mode).
        link_next, link_prev: 1 if the ring link to robot i+1 (from i-1)
            exists, 0 where an open chain cuts it (Remark 2).
        beta, Lambda, K_eps, K_r: gains (1/s, 1/s, N/m, N s/m).
        adaptation_gain: Gamma of eq. 29; 0 keeps M hat fixed.
        initial_mass_estimate: M hat(0) (one number, kg, both axes).
        max_force: the actuators' largest |force|, N (saturation; inf: none).
        links_down: (0, side, start, end) per dropped link, side 0 for robot
            i-1 and 1 for i+1, times in s (sampled mode).
        link_timeout: longest hold of a dropped link's last reading, s;
            None: no limit.

    Every argument is keyword-only; ``options`` are those of
    :class:`_SyncControllerBase` (unknown names raise TypeError).
    """

    def __init__(self, *, link_next: float, link_prev: float, **options):
        super().__init__(
            count=1, link_next=[link_next], link_prev=[link_prev], **options
        )
        state, reference = layout.STATE_SIZE, layout.REFERENCE_SIZE
        self._state_port = self.DeclareVectorInputPort("state", state)
        self._reference_port = self.DeclareVectorInputPort("reference", reference)
        self._prev_state_port = self.DeclareVectorInputPort(
            "neighbor_state_prev", state
        )
        self._next_state_port = self.DeclareVectorInputPort(
            "neighbor_state_next", state
        )
        self._prev_reference_port = self.DeclareVectorInputPort(
            "neighbor_reference_prev", reference
        )
        self._next_reference_port = self.DeclareVectorInputPort(
            "neighbor_reference_next", reference
        )
        self._noise_port = self.DeclareVectorInputPort(
            "measurement_noise", sensors.NOISE_SIZE
        )

    def get_state_input_port(self):
        return self._state_port

    def get_reference_input_port(self):
        return self._reference_port

    def get_measurement_noise_input_port(self):
        return self._noise_port

    def get_neighbor_state_prev_input_port(self):
        return self._prev_state_port

    def get_neighbor_state_next_input_port(self):
        return self._next_state_port

    def get_neighbor_reference_prev_input_port(self):
        return self._prev_reference_port

    def get_neighbor_reference_next_input_port(self):
        return self._next_reference_port

    def _readings(self, context):
        noise = self._noise_port.Eval(context)
        return tuple(
            value[None, :]
            for value in (
                self._reference_port.Eval(context),
                _common.read(self._state_port.Eval(context), noise[sensors.SELF]),
                self._prev_reference_port.Eval(context),
                _common.read(self._prev_state_port.Eval(context), noise[sensors.PREV]),
                self._next_reference_port.Eval(context),
                _common.read(self._next_state_port.Eval(context), noise[sensors.NEXT]),
            )
        )


class FleetSyncController(_SyncControllerBase):
    """Every robot's synchronous controller at once (the ``fleet`` build).

    .. pydrake_system::

        name: FleetSyncController
        input_ports:
        - state
        - neighbor_state
        - reference
        - neighbor_reference
        - measurement_noise
        output_ports:
        - force
        - integral
        - mass_estimate
        - reference_velocity

    ``state`` and ``reference`` are all robots' vectors one after the other
    (n x 6 and n x 20); ``neighbor_state`` and ``neighbor_reference`` are
    what the robots know of each other (the same, or delayed); robot i's
    neighbours are i-1 and i+1 modulo n. The
    law and its timing are those of :class:`SyncController`, robot by robot
    (:func:`drake_formation.model.law.fleet_synchronous_control`).

    Args:
        count: n robots.
        link_next: (n,) 1 where robot i is linked to i+1 (``law.ring_links``).
        K_r, initial_mass_estimate, max_force: one number or one per robot.
        links_down: (robot, side, start, end) per dropped link.
        Others: as for :class:`SyncController`.
    """

    def __init__(self, *, count: int, link_next, **options):
        link_next = np.asarray(link_next, dtype=float)
        super().__init__(
            count=count,
            link_next=link_next,
            link_prev=np.roll(link_next, 1),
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
        self._noise_port = self.DeclareVectorInputPort(
            "measurement_noise", sensors.NOISE_SIZE * count
        )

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
        n = self._count
        x = _common.fields(self._state_port.Eval(context), n)
        neighbors = _common.fields(self._neighbor_state_port.Eval(context), n)
        ref = _common.fields(self._reference_port.Eval(context), n)
        heard = _common.fields(self._neighbor_reference_port.Eval(context), n)
        noise = _common.fields(self._noise_port.Eval(context), n)
        return (
            ref,
            _common.read(x, noise[:, sensors.SELF]),
            law.ring_shift(heard, 1),
            _common.read(law.ring_shift(neighbors, 1), noise[:, sensors.PREV]),
            law.ring_shift(heard, -1),
            _common.read(law.ring_shift(neighbors, -1), noise[:, sensors.NEXT]),
        )
