"""A robot's synchronous translational controller and its heading controller."""

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from drake_formation import law
from drake_formation.systems import layout

MODES = ("continuous", "sampled")


def _check_timing(mode, period):
    if mode not in MODES:
        raise ValueError(f"controller.mode must be one of {MODES}, got {mode!r}")
    if mode == "sampled" and not period > 0.0:
        raise ValueError(f"controller.period must be > 0, got {period!r}")


# Sync controller parameter entries.
_BETA, _LAMBDA, _K_EPS, _K_R, _GAMMA = range(5)
# Sampled sync controller discrete state: the sample taken at t_k.
_FORCE, _W, _S, _MASS, _MASS_RATE = (slice(2 * k, 2 * k + 2) for k in range(5))
_SAMPLE_SIZE = 10


def _coupled_error(reference, state):
    """z = c e and z' of one robot from its reference and state vectors."""
    e = reference[layout.Q_DESIRED] - state[layout.POSITION]
    e_dot = reference[layout.V_DESIRED] - state[layout.VELOCITY]
    return law.coupled_error(
        reference[layout.COUPLING].reshape(2, 2),
        reference[layout.COUPLING_DOT].reshape(2, 2),
        e,
        e_dot,
    )


class SyncController(LeafSystem):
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
        output_ports:
        - force
        - integral
        - mass_estimate

    Reads its own and its ring neighbours' (i-1, i+1) states and references
    (layouts in :mod:`drake_formation.systems.layout`) and outputs the force
    applied to the robot: the law's tau_q times the reference's actuator gain.
    A neighbour whose reference says inactive is virtual (c e = 0, Remark 3).

    ``continuous``: the law is evaluated continuously; the integral w = int s
    and the mass estimate are continuous states integrated by the simulator.
    ``sampled``: a periodic discrete update at t_k = k h (k = 0 included)
    computes the force from the inputs at t_k and holds it over
    [t_k, t_k + h); w_{k+1} = w_k + h s_k and M hat likewise. The discrete
    state is that sample: [force, w_k, s_k, M hat_k, M hat'_k].

    Args:
        mode: ``continuous`` or ``sampled``.
        period: h, s (sampled mode).
        link_next, link_prev: 1 if the ring link to robot i+1 (from i-1)
            exists, 0 where an open chain cuts it (Remark 2).
        beta, Lambda, K_eps, K_r: gains (1/s, 1/s, N/m, N s/m).
        adaptation_gain: Gamma of eq. 29; 0 keeps M hat fixed.
        initial_mass_estimate: M hat(0) (one number, kg, both axes).
    """

    def __init__(
        self,
        *,
        mode: str,
        period: float,
        link_next: float,
        link_prev: float,
        beta: float,
        Lambda: float,
        K_eps: float,
        K_r: float,
        adaptation_gain: float,
        initial_mass_estimate: float,
    ):
        super().__init__()
        _check_timing(mode, period)
        self._mode = mode
        self._period = period
        self._links = (float(link_next), float(link_prev))
        self.DeclareNumericParameter(
            BasicVector([beta, Lambda, K_eps, K_r, adaptation_gain])
        )
        self._state_port = self.DeclareVectorInputPort("state", layout.STATE_SIZE)
        self._reference_port = self.DeclareVectorInputPort(
            "reference", layout.REFERENCE_SIZE
        )
        self._prev_state_port = self.DeclareVectorInputPort(
            "neighbor_state_prev", layout.STATE_SIZE
        )
        self._next_state_port = self.DeclareVectorInputPort(
            "neighbor_state_next", layout.STATE_SIZE
        )
        self._prev_reference_port = self.DeclareVectorInputPort(
            "neighbor_reference_prev", layout.REFERENCE_SIZE
        )
        self._next_reference_port = self.DeclareVectorInputPort(
            "neighbor_reference_next", layout.REFERENCE_SIZE
        )
        mass0 = np.full(2, float(initial_mass_estimate))
        if mode == "continuous":
            self.DeclareContinuousState(
                BasicVector(np.concatenate([np.zeros(2), mass0]))
            )
            self._terms = self.DeclareCacheEntry(
                "control_terms",
                ValueProducer(allocate=Value(object()).Clone, calc=self._calc_terms),
                {self.all_sources_ticket()},
            )
            self._force_port = self.DeclareVectorOutputPort(
                "force",
                2,
                self._calc_continuous_force,
                prerequisites_of_calc={self._terms.ticket()},
            )
            self._integral_port = self.DeclareVectorOutputPort(
                "integral",
                2,
                lambda c, o: o.SetFromVector(
                    c.get_continuous_state_vector().CopyToVector()[0:2]
                ),
                prerequisites_of_calc={self.xc_ticket()},
            )
            self._mass_port = self.DeclareVectorOutputPort(
                "mass_estimate",
                2,
                lambda c, o: o.SetFromVector(
                    c.get_continuous_state_vector().CopyToVector()[2:4]
                ),
                prerequisites_of_calc={self.xc_ticket()},
            )
        else:
            sample0 = np.zeros(_SAMPLE_SIZE)
            sample0[_MASS] = mass0
            self.DeclareDiscreteState(sample0)
            self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
            self._force_port = self._discrete_slice_port("force", _FORCE)
            self._integral_port = self._discrete_slice_port("integral", _W)
            self._mass_port = self._discrete_slice_port("mass_estimate", _MASS)

    def _discrete_slice_port(self, name, index):
        return self.DeclareVectorOutputPort(
            name,
            2,
            lambda c, o: o.SetFromVector(c.get_discrete_state_vector().value()[index]),
            prerequisites_of_calc={self.xd_ticket()},
        )

    def get_state_input_port(self):
        return self._state_port

    def get_reference_input_port(self):
        return self._reference_port

    def get_neighbor_state_prev_input_port(self):
        return self._prev_state_port

    def get_neighbor_state_next_input_port(self):
        return self._next_state_port

    def get_neighbor_reference_prev_input_port(self):
        return self._prev_reference_port

    def get_neighbor_reference_next_input_port(self):
        return self._next_reference_port

    def get_force_output_port(self):
        return self._force_port

    def get_integral_output_port(self):
        return self._integral_port

    def get_mass_estimate_output_port(self):
        return self._mass_port

    def _evaluate(self, context, w, mass_estimate):
        """Returns (law.ControlTerms, actuator gain) at the context's inputs."""
        p = context.get_numeric_parameter(0).value()
        x = self._state_port.Eval(context)
        ref = self._reference_port.Eval(context)
        ref_prev = self._prev_reference_port.Eval(context)
        ref_next = self._next_reference_port.Eval(context)
        z_prev, z_dot_prev = _coupled_error(
            ref_prev, self._prev_state_port.Eval(context)
        )
        z_next, z_dot_next = _coupled_error(
            ref_next, self._next_state_port.Eval(context)
        )
        active_prev = ref_prev[layout.ACTIVE]
        active_next = ref_next[layout.ACTIVE]
        active = ref[layout.ACTIVE]
        terms = law.synchronous_control(
            e=active * (ref[layout.Q_DESIRED] - x[layout.POSITION]),
            e_dot=active * (ref[layout.V_DESIRED] - x[layout.VELOCITY]),
            v_desired=ref[layout.V_DESIRED],
            a_desired=ref[layout.A_DESIRED],
            v=x[layout.VELOCITY],
            c=ref[layout.COUPLING].reshape(2, 2),
            c_dot=ref[layout.COUPLING_DOT].reshape(2, 2),
            c_ddot=ref[layout.COUPLING_DDOT].reshape(2, 2),
            w=w,
            mass_estimate=mass_estimate,
            z_next=active_next * z_next,
            z_dot_next=active_next * z_dot_next,
            z_prev=active_prev * z_prev,
            z_dot_prev=active_prev * z_dot_prev,
            link_next=self._links[0],
            link_prev=self._links[1],
            beta=p[_BETA],
            Lambda=p[_LAMBDA],
            K_eps=p[_K_EPS],
            K_r=p[_K_R],
            adaptation_gain=p[_GAMMA],
        )
        return terms, ref[layout.ACTUATOR_GAIN]

    # Continuous mode.
    def _calc_terms(self, context, value):
        xc = context.get_continuous_state_vector().CopyToVector()
        value.set_value(self._evaluate(context, xc[0:2], xc[2:4]))

    def _calc_continuous_force(self, context, output):
        terms, gain = self._terms.Eval(context)
        output.SetFromVector(gain * terms.force)

    def DoCalcTimeDerivatives(self, context, derivatives):
        if self._mode != "continuous":
            return  # Drake calls this for the empty state of a sampled system.
        terms, _ = self._terms.Eval(context)
        derivatives.get_mutable_vector().SetFromVector(
            np.concatenate([terms.integral_rate, terms.mass_rate])
        )

    # Sampled mode.
    def _update(self, context, discrete_state):
        previous = context.get_discrete_state_vector().value()
        h = self._period
        w = previous[_W] + h * previous[_S]
        mass = previous[_MASS] + h * previous[_MASS_RATE]
        terms, gain = self._evaluate(context, w, mass)
        discrete_state.get_mutable_vector().SetFromVector(
            np.concatenate(
                [gain * terms.force, w, terms.integral_rate, mass, terms.mass_rate]
            )
        )


class HeadingController(LeafSystem):
    """Robot i's heading controller (eq. 23) with its dead band.

    .. pydrake_system::

        name: HeadingController
        input_ports:
        - state
        - reference
        - force
        - mass_estimate
        output_ports:
        - heading_torque

    Turns the robot toward its desired position, theta^d = atan2(e_y, e_x),
    and outputs tau_theta times the reference's actuator gain. The desired
    heading's second derivative needs e'' = q^d'' - q''; q'' is taken as
    ``force`` / ``mass_estimate`` (zero where the estimate is not positive).
    In ``sampled`` mode the torque is computed at t_k and held; ``force`` is
    then the command held over [t_{k-1}, t_k), the acceleration the robot has
    just before t_k. Below ``deadband`` (m) of position error the desired
    heading is the actual one (``law.heading_law``).

    Args:
        mode, period: as for :class:`SyncController`.
        rotational_inertia: I_i, kg m^2. k_p: 1/s^2. k_v: 1/s.
        deadband: m.
    """

    def __init__(
        self,
        *,
        mode: str,
        period: float,
        rotational_inertia: float,
        k_p: float,
        k_v: float,
        deadband: float,
    ):
        super().__init__()
        _check_timing(mode, period)
        self.DeclareNumericParameter(
            BasicVector([rotational_inertia, k_p, k_v, deadband])
        )
        self._state_port = self.DeclareVectorInputPort("state", layout.STATE_SIZE)
        self._reference_port = self.DeclareVectorInputPort(
            "reference", layout.REFERENCE_SIZE
        )
        self._force_port = self.DeclareVectorInputPort("force", 2)
        self._mass_port = self.DeclareVectorInputPort("mass_estimate", 2)
        if mode == "continuous":
            self._torque_port = self.DeclareVectorOutputPort(
                "heading_torque", 1, lambda c, o: o.SetFromVector([self._torque(c)])
            )
        else:
            index = self.DeclareDiscreteState(1)
            self.DeclarePeriodicDiscreteUpdateEvent(
                period,
                0.0,
                lambda c, s: s.get_mutable_vector().SetFromVector([self._torque(c)]),
            )
            self._torque_port = self.DeclareStateOutputPort("heading_torque", index)

    def get_state_input_port(self):
        return self._state_port

    def get_reference_input_port(self):
        return self._reference_port

    def get_force_input_port(self):
        return self._force_port

    def get_mass_estimate_input_port(self):
        return self._mass_port

    def get_heading_torque_output_port(self):
        return self._torque_port

    def _torque(self, context):
        p = context.get_numeric_parameter(0).value()
        x = self._state_port.Eval(context)
        ref = self._reference_port.Eval(context)
        mass = self._mass_port.Eval(context)
        acceleration = np.divide(
            self._force_port.Eval(context), mass, out=np.zeros(2), where=mass > 0.0
        )
        torque = law.heading_law(
            e=ref[layout.Q_DESIRED] - x[layout.POSITION],
            e_dot=ref[layout.V_DESIRED] - x[layout.VELOCITY],
            e_ddot=ref[layout.A_DESIRED] - acceleration,
            theta=x[layout.HEADING],
            omega=x[layout.HEADING_RATE],
            inertia=p[0],
            k_p=p[1],
            k_v=p[2],
            deadband=p[3],
        )
        return ref[layout.ACTUATOR_GAIN] * float(torque)
