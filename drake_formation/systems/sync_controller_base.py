"""The synchronous controller's law, timing and state
(:class:`_SyncControllerBase`): the law's parameters, its timing (sampled
or continuous), its state and outputs, the network's hold of dropped links
and the anti-windup; :class:`drake_formation.systems.controllers.SyncController`
declares the inputs."""

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import BasicVector_, ValueProducer

from drake_formation.model import law, saturation
from drake_formation.model.events import TIME_SLACK
from drake_formation.systems import _common, layout

# The sync controllers' numeric parameter vector, field by field: (name,
# size in robots or 1). See _SyncControllerBase.parameter_slices.
SYNC_PARAMETERS = (
    ("beta", "n"),
    ("Lambda", "n"),
    ("K_eps", "n"),
    ("adaptation_gain", "n"),
    ("K_r", "n"),
    ("max_force", "n"),
    ("link_timeout", 1),
    ("anti_windup_gain", "n"),
)


def _parameter_values(*, link_timeout, **gains) -> dict:
    """The SYNC_PARAMETERS of the constructor's numbers: a link timeout of
    None (none) is inf."""
    timeout = np.inf if link_timeout is None else float(link_timeout)
    return dict(gains, link_timeout=timeout)


def _pair(fields, part):
    return fields[part.start], fields[part.start + 1]


def _matrix(fields, part):
    k = part.start
    return fields[k], fields[k + 1], fields[k + 2], fields[k + 3]


def _neighbor_error(ref, x):
    """A neighbour's z = c e and z', times its ``active`` (0: virtual)."""
    e, e_dot = _common.errors(ref, x)
    z, z_dot = law.coupled_error_terms(
        _matrix(ref, layout.COUPLING), _matrix(ref, layout.COUPLING_DOT), e, e_dot
    )
    active = ref[layout.ACTIVE]
    return [active * v for v in z], [active * v for v in z_dot]


def _control(ref, x, neighbors, links, owned, w, mass_estimate, gains, slot_w=None):
    """The law at one robot's (or every robot's) readings of itself and,
    per neighbour slot, (reference, state reading) of the neighbour:
    field-indexed references (20) and state readings (6), each field a float
    or an (n,) array; ``links`` and ``owned`` per slot (law.sync_error_terms).
    Returns law.ControlTerms of pairs, and with ``slot_w`` (the slots'
    integrals, 2 fields per slot; planner.repair) (w, the slots' terms):
    then w = sum_k link_k W_k replaces ``w``.

    A neighbour whose reference says inactive is virtual (c e = 0, Remark 3);
    an inactive robot computes its own law with its own c e = 0.
    """
    e, e_dot = _common.errors(ref, x, ref[layout.ACTIVE])
    c, c_dot = _matrix(ref, layout.COUPLING), _matrix(ref, layout.COUPLING_DOT)
    z, z_dot = law.coupled_error_terms(c, c_dot, e, e_dot)
    slots = [
        (*_neighbor_error(ref_k, x_k), link)
        for (ref_k, x_k), link in zip(neighbors, links, strict=True)
    ]
    repaired = None
    if slot_w is not None:
        w = law.slot_weighted_sum(slot_w, links)
        repaired = (w, law.slot_terms(z, slots))
    terms = law.control_terms(
        e,
        e_dot,
        _pair(ref, layout.V_DESIRED),
        _pair(ref, layout.A_DESIRED),
        _pair(x, layout.VELOCITY),
        _matrix(ref, layout.COUPLING),
        _matrix(ref, layout.COUPLING_DOT),
        _matrix(ref, layout.COUPLING_DDOT),
        w,
        mass_estimate,
        slots,
        owned,
        **gains,
        z=z,
        z_dot=z_dot,
    )
    return terms if repaired is None else (terms, repaired)


class _SyncControllerBase(_common.Parameterized):
    """Timing, state and outputs of the synchronous controller.

    ``continuous``: the law is evaluated continuously; the integral w = int s
    and the mass estimate are continuous states integrated by the simulator.
    ``sampled``: a periodic discrete update at t_k = k h (k = 0 included)
    computes the force from the inputs at t_k and holds it over
    [t_k, t_k + h); w_{k+1} = w_k + h s_k and M hat likewise. The discrete
    state is that sample, in six groups: force, w_k, M hat_k (2 per robot
    each), the reference velocity (4 per robot), then [s_k, M hat'_k (2 per
    robot each), and where links drop (``links_down``) the network's hold:
    the last neighbour readings received (slot by slot, the ring's i-1 then
    i+1; 6 per robot each) and how long ago (one per robot and slot, s; inf:
    never)], then eps_k (2 per robot).
    The first four and the last are the outputs of the same names.

    ``reference_velocity`` is [v, v'] per robot: the velocity c^{-1} u the
    law steers the robot to (eq. 10), m/s, and its rate, m/s^2
    (``law.LawTerms``), for a heading controller that faces it.
    ``sync_error`` is eps_i of eq. 7 (m) as the controller computes it: from
    its readings (noise, delays, held links), not the true states.

    Links (sampled mode): while robot i's link from a neighbour is down
    (``links_down``), it uses the last reading received; once that is older
    than ``link_timeout`` (or was never received) the neighbour is virtual.

    With ``anti_windup``, a seventh group [H_k, H'_k] (2 per robot each)
    holds what the integral held back (saturation.integral_rate_terms), and the
    fifth group's first slot holds the rate w'_k actually integrated.
    With ``repair`` (sampled mode, no anti-windup), a seventh group holds
    [W_k, W'_k] (2 per slot and robot each): each slot's integral of its
    term link (z_i - z_j), and w = sum_k link_k W_k, so that a link that
    goes takes its share of w with it (docs/equations.md section 11.14).

    Scalar types: double, AutoDiffXd, Expression. The link drops' timing
    uses the float values of the hold ages; saturation (``max_force``),
    anti-windup and dropped links cannot be evaluated symbolically (their
    branches), and a diagram with a safety filter is double only.

    Neighbour slots: ``links`` (n, D) and ``owned`` (a bool or an (n,) 0/1
    array per slot) of graphs.Graph; slot k's readings get noise fields
    4 (k + 1) .. 4 (k + 2) - 1 (sensors.neighbor_slice).

    The subclass declares the inputs and implements ``_readings``.
    """

    def _declare_base(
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
        links,
        owned,
        repair=None,
        max_force=np.inf,
        links_down=(),
        link_timeout=None,
        anti_windup="none",
        anti_windup_gain=10.0,
    ):
        _common.check_timing(mode, period)
        if anti_windup not in saturation.ANTI_WINDUP:
            raise ValueError(
                f"anti_windup must be one of {saturation.ANTI_WINDUP}, "
                f"got {anti_windup!r}"
            )
        self._anti_windup = anti_windup
        self._count = n = count
        # One robot's law runs on floats, a block's on (n,) arrays.
        self._as = _common.ops(self._T, one_robot=n == 1)
        links = np.asarray(links, dtype=float).reshape(n, -1)
        self._slots = slots = links.shape[1]
        self._links = [self._as.fields(column, 1)[0] for column in links.T]
        self._owned = tuple(owned)
        # (graphs.Graph, the graph's rows of the robots served): the links
        # follow the active flags (planner.repair), memoized by flags.
        self._repair = repair
        self._repaired = {}
        if repair is not None and (mode != "sampled" or anti_windup != "none"):
            raise ValueError(
                "planner.repair needs controller.mode sampled and no anti-windup"
            )
        self._mode = mode
        self._period = period
        # (robot row, slot (the ring: 0 for i-1, 1 for i+1), start s, end s)
        # of each drop.
        self._links_down = tuple(links_down)
        gains = dict(beta=beta, Lambda=Lambda, K_eps=K_eps, K_r=K_r)
        self._declare_parameters(
            SYNC_PARAMETERS,
            n,
            **_parameter_values(
                **gains,
                adaptation_gain=adaptation_gain,
                max_force=max_force,
                link_timeout=link_timeout,
                anti_windup_gain=anti_windup_gain,
            ),
        )
        # The fifth group of the sampled state: s_k, M hat'_k, and where
        # links drop the held readings slot by slot (6 per robot each) and
        # their ages. Without drops nothing is held: a batch of 4,000 robots
        # would copy 56,000 unused numbers twice per update.
        self._rates = (slice(0, 2 * n), slice(2 * n, 4 * n))
        held_slots = slots if self._links_down else 0
        self._held = tuple(
            slice((4 + 6 * k) * n, (10 + 6 * k) * n) for k in range(held_slots)
        )
        held_end = (4 + 6 * held_slots) * n
        self._age = slice(held_end, held_end + held_slots * n)
        mass0 = self._mass_start(initial_mass_estimate)
        # With anti-windup, H: the part of the integral held back (2 per
        # robot; saturation.integral_rate_terms), after the other states.
        held = [np.zeros(2 * n)] if anti_windup != "none" else []
        if mode == "continuous":
            self.DeclareContinuousState(
                BasicVector_[self._T](np.concatenate([np.zeros(2 * n), mass0, *held]))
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
                lambda c, o: o.SetFromVector(self._velocity(self._terms.Eval(c)[0])),
                prerequisites_of_calc={self._terms.ticket()},
            )
            self._sync_error_port = self.DeclareVectorOutputPort(
                "sync_error",
                2 * n,
                lambda c, o: o.SetFromVector(
                    self._as.pack(*self._terms.Eval(c)[0].sync_error)
                ),
                prerequisites_of_calc={self._terms.ticket()},
            )
        else:
            # One discrete-state group per output, so that the outputs are
            # Drake's own state ports (no Python per read); the rest of the
            # sample in the last group.
            groups = [
                self.DeclareDiscreteState(value)
                for value in (
                    np.zeros(2 * n),
                    np.zeros(2 * n),
                    mass0,
                    np.zeros(4 * n),
                    np.concatenate(
                        [np.zeros(held_end), np.full(held_slots * n, np.inf)]
                    ),
                    np.zeros(2 * n),
                    # With anti-windup: [H_k, H'_k] (2 per robot each).
                    *[np.zeros(4 * n) for _ in held],
                    # With a repair: [W_k, W'_k] (2 per slot and robot each).
                    *([np.zeros(4 * slots * n)] if repair is not None else []),
                )
            ]
            self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
            force, w, mass, velocity, _, sync_error = groups[:6]
            self._group_names = [
                "force",
                "integral",
                "mass_estimate",
                "reference_velocity",
                "sample",
                "sync_error",
                *(["anti_windup"] if held else []),
                *(["repair"] if repair is not None else []),
            ]
            self._mass_group = mass
            self._force_port = self.DeclareStateOutputPort("force", force)
            self._integral_port = self.DeclareStateOutputPort("integral", w)
            self._mass_port = self.DeclareStateOutputPort("mass_estimate", mass)
            self._velocity_port = self.DeclareStateOutputPort(
                "reference_velocity", velocity
            )
            self._sync_error_port = self.DeclareStateOutputPort(
                "sync_error", sync_error
            )

    def _mass_start(self, initial_mass_estimate) -> np.ndarray:
        """The mass estimate's start, 2 per robot (kg)."""
        estimate = np.asarray(initial_mass_estimate, dtype=float)
        return np.repeat(np.broadcast_to(estimate, (self._count,)), 2)

    def set_numbers(self, context, *, initial_mass_estimate, **parameters) -> None:
        """Writes the constructor's numbers (units as there) into ``context``
        (this system's, double): its parameters (``SYNC_PARAMETERS``, by
        name: all of them) and the start of its mass estimate."""
        self.set_parameters(context, **_parameter_values(**parameters))
        n, mass0 = self._count, self._mass_start(initial_mass_estimate)
        if self._mode == "continuous":
            x = context.get_continuous_state_vector().CopyToVector()
            x[2 * n : 4 * n] = mass0
            context.SetContinuousState(x)
        else:
            context.SetDiscreteState(self._mass_group, mass0)

    def _declare_applied(self, count: int) -> None:
        """Declares the ``applied_force`` input (2 per robot, N): what a
        safety filter makes of the last sample's ``force`` (sampled mode),
        whose change the anti-windup counts as clipped."""
        if self._mode != "sampled":
            raise ValueError("applied_force (a safety filter) needs mode sampled")
        self._applied_port = self.DeclareVectorInputPort("applied_force", 2 * count)

    def get_applied_force_input_port(self):
        """The ``applied_force`` input, or None (no safety filter)."""
        return getattr(self, "_applied_port", None)

    def _continuous_slice_port(self, name, index):
        return self.DeclareVectorOutputPort(
            name,
            index.stop - index.start,
            lambda c, o: o.SetFromVector(
                c.get_continuous_state_vector().CopyToVector()[index]
            ),
            prerequisites_of_calc={self.xc_ticket()},
        )

    def state_names(self) -> dict:
        """The names of the state (for linearization): the discrete groups'
        in sampled mode, the continuous entries' (integral, mass estimate,
        anti-windup, 2 per robot each) in continuous mode."""
        if hasattr(self, "_group_names"):
            return {"discrete": list(self._group_names)}
        size = self.CreateDefaultContext().num_continuous_states()
        labels = ("integral", "mass_estimate", "anti_windup")
        per = 2 * self._count
        return {"continuous": [f"{labels[k // per]}[{k % per}]" for k in range(size)]}

    def get_force_output_port(self):
        return self._force_port

    def get_integral_output_port(self):
        return self._integral_port

    def get_mass_estimate_output_port(self):
        return self._mass_port

    def get_reference_velocity_output_port(self):
        return self._velocity_port

    def get_sync_error_output_port(self):
        return self._sync_error_port

    def _parameters(self, context):
        """Returns the law's gains (keyword arguments of law.control_terms),
        the force limits (fields; None where none is finite), the link
        timeout (s, a float; read only where links drop) and the anti-windup
        gain (fields, 1/s; read only with anti-windup) in ``context``."""
        p = self._with_drawn_gains(context, self._as.parameters(context))
        part, fields = self._slices, self._as.fields
        gains = {
            name: fields(p[part[name]], 1)[0]
            for name in ("beta", "Lambda", "K_eps", "K_r", "adaptation_gain")
        }
        limit = p[part["max_force"]]
        limit = fields(limit, 1)[0] if self._as.any_finite(limit) else None
        timeout = None
        if self._links_down:
            timeout = _common.as_float(p[part["link_timeout"]])[0]
        anti_windup_gain = None
        if self._anti_windup != "none":
            anti_windup_gain = fields(p[part["anti_windup_gain"]], 1)[0]
        return gains, limit, timeout, anti_windup_gain

    def _readings(self, context):
        """Returns (ref, x, neighbors): the robots' references (20 fields)
        and state readings (6 fields), noise included, and per neighbour
        slot the neighbour's (reference, state reading)."""
        raise NotImplementedError

    def _evaluate(
        self, context, w, mass_estimate, previous=None, held=None, slot_w=None
    ):
        """Returns (law.ControlTerms of pairs, the force the actuators
        deliver (a pair: the law's times the actuator gain, saturated at
        the force limits), the network's new hold state or None, H' (pairs)
        or None, and with ``slot_w`` (the slots' integrals W_k; a repair)
        (w, the slots' terms W'_k) else None). ``previous`` is the last
        sample's fifth state group (sampled mode), whose hold the links
        update; ``held`` is H (pairs) with anti-windup, whose rate is then
        H' and the terms' integral rate w' (saturation.integral_rate_terms)."""
        ref, x, neighbors = self._readings(context)
        gains, limit, timeout, anti_windup_gain = self._parameters(context)
        links = (
            self._links if self._repair is None else self._repair_links(ref, neighbors)
        )
        hold = None
        if previous is not None and self._links_down:
            neighbors, hold = self._hold(
                _common.time(context), previous, neighbors, timeout
            )
        terms = _control(
            ref, x, neighbors, links, self._owned, w, mass_estimate, gains, slot_w
        )
        repaired = None
        if slot_w is not None:
            terms, repaired = terms
        gain = ref[layout.ACTUATOR_GAIN]
        commanded = (gain * terms.force[0], gain * terms.force[1])
        delivered = commanded
        if limit is not None:
            delivered = saturation.saturate_terms(commanded, limit)
        held_rate = None
        if held is not None:
            applied = delivered
            port = getattr(self, "_applied_port", None)
            if port is not None:
                # What the safety filter took off the last sample's force
                # (group 0, before this update) counts as clipped too.
                fields = self._as.fields
                filtered = fields(port.Eval(context), 2)
                last = fields(self._as.group(context.get_discrete_state(), 0), 2)
                applied = tuple(applied[k] + (filtered[k] - last[k]) for k in (0, 1))
            rate, held_rate = saturation.integral_rate_terms(
                terms.integral_rate,
                commanded,
                applied,
                _matrix(ref, layout.COUPLING),
                held,
                method=self._anti_windup,
                gain=anti_windup_gain,
                K_r=gains["K_r"],
                beta=gains["beta"],
                Lambda=gains["Lambda"],
                limited=delivered if limit is not None else None,
            )
            terms = terms._replace(integral_rate=rate)
        return terms, delivered, hold, held_rate, repaired

    def _repair_links(self, ref, neighbors):
        """The slots' links (fields) after the repairs that the active flags
        of the robots' own references and of their neighbours' (as heard)
        imply (graphs.Graph.repaired_row, per robot)."""
        own = _common.as_float(np.atleast_1d(ref[layout.ACTIVE]))
        heard = [
            _common.as_float(np.atleast_1d(reference[layout.ACTIVE]))
            for reference, _ in neighbors
        ]
        key = own.tobytes() + b"".join(flags.tobytes() for flags in heard)
        links = self._repaired.get(key)
        if links is None:
            graph, rows = self._repair
            table = []
            for row, i in enumerate(rows):
                view = np.ones(len(graph.adjacency))
                # A robot's padding slots (on its own index) come last.
                for j, flags in zip(graph.neighbor[i], heard, strict=False):
                    view[j] = flags[row]
                view[i] = own[row]
                table.append(graph.repaired_row(i, view))
            table = np.array(table)[:, : self._slots]
            links = [self._as.fields(column, 1)[0] for column in table.T]
            self._repaired[key] = links
        return links

    def _hold(self, t, previous, neighbors, timeout):
        """Applies dropped links at t: held readings, virtual neighbours.
        Returns the slots' (reference, reading) used and the new hold."""
        n, rows, slots = self._count, self._as.rows, self._slots
        up = np.ones((n, slots), dtype=bool)
        for row, slot, start, end in self._links_down:
            if start - TIME_SLACK <= t < end - TIME_SLACK:
                up[row, slot] = False
        age = np.where(
            up,
            0.0,
            _common.as_float(previous[self._age]).reshape(n, slots) + self._period,
        )
        virtual = (age > timeout) | np.isinf(age)
        used, held = [], []
        for slot, (reference, reading) in enumerate(neighbors):
            last = previous[self._held[slot]].reshape(n, 6)
            reading = np.where(up[:, slot, None], rows(reading), last)
            held.append(reading.ravel())
            ref = rows(reference)
            ref[:, layout.ACTIVE] *= ~virtual[:, slot]
            used.append((self._as.unrows(ref), self._as.unrows(reading)))
        return used, np.concatenate([*held, age.ravel()])

    def _velocity(self, terms):
        return self._as.pack(*terms.velocity, *terms.velocity_rate)

    # Continuous mode.
    def _calc_terms(self, context, value):
        xc = context.get_continuous_state_vector().CopyToVector()
        n, fields = self._count, self._as.fields
        held = fields(xc[4 * n :], 2) if self._anti_windup != "none" else None
        terms, delivered, _, held_rate, _ = self._evaluate(
            context, fields(xc[0 : 2 * n], 2), fields(xc[2 * n : 4 * n], 2), held=held
        )
        value.set_value((terms, delivered, held_rate))

    def _calc_continuous_force(self, context, output):
        output.SetFromVector(self._as.pack(*self._terms.Eval(context)[1]))

    def DoCalcTimeDerivatives(self, context, derivatives):
        if self._mode != "continuous":
            return  # Drake calls this for the empty state of a sampled system.
        terms, _, held_rate = self._terms.Eval(context)
        pack = self._as.pack
        held = [] if held_rate is None else [pack(*held_rate)]
        derivatives.get_mutable_vector().SetFromVector(
            np.concatenate([pack(*terms.integral_rate), pack(*terms.mass_rate), *held])
        )

    # Sampled mode.
    def _update(self, context, discrete_state):
        values = context.get_discrete_state()
        fields, group = self._as.fields, self._as.group
        w, mass = fields(group(values, 1), 2), fields(group(values, 2), 2)
        rest = group(values, 4)
        s, rate = (fields(rest[part], 2) for part in self._rates)
        h = self._period
        w = [w[0] + h * s[0], w[1] + h * s[1]]
        mass = [mass[0] + h * rate[0], mass[1] + h * rate[1]]
        held = None
        if self._anti_windup != "none":
            n = self._count
            last = group(values, 6)
            held, held_rate = fields(last[: 2 * n], 2), fields(last[2 * n :], 2)
            held = [held[0] + h * held_rate[0], held[1] + h * held_rate[1]]
        slot_w = None
        if self._repair is not None:
            width, last = 2 * self._slots, group(values, 6)
            half = width * self._count
            slot_w, slot_rate = fields(last[:half], width), fields(last[half:], width)
            slot_w = [slot_w[j] + h * slot_rate[j] for j in range(width)]
        terms, delivered, hold, held_rate, repaired = self._evaluate(
            context, w, mass, rest, held, slot_w
        )
        if hold is None:
            hold = rest[self._rates[1].stop :]  # unchanged (or none held)
        pack = self._as.pack
        if held is not None:
            discrete_state.set_value(6, np.concatenate([pack(*held), pack(*held_rate)]))
        if repaired is not None:
            w, slot_rates = repaired
            rates = [v for term in slot_rates for v in term]
            discrete_state.set_value(6, np.concatenate([pack(*slot_w), pack(*rates)]))
        for k, value in enumerate(
            (
                pack(*delivered),
                pack(*w),
                pack(*mass),
                self._velocity(terms),
                np.concatenate(
                    [pack(*terms.integral_rate), pack(*terms.mass_rate), hold]
                ),
                pack(*terms.sync_error),
            )
        ):
            discrete_state.set_value(k, value)
