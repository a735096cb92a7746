"""The heading controller (eq. 23, or along the reference velocity c^-1 u of
eq. 10) of one robot or, with a ``count``, a whole fleet."""

import numpy as np

from drake_formation.model import steering
from drake_formation.systems import _common, layout, sensors

# The heading controller's numeric parameter vector, field by field (see
# HeadingController.parameter_slices).
HEADING_PARAMETERS = (
    ("k_p", "n"),
    ("k_v", "n"),
    ("deadband", 1),
    ("rotational_inertia_estimate", "n"),
    ("velocity_deadband", 1),
    ("max_torque", "n"),
)


class _HeadingController(_common.Parameterized):
    """The heading controller (eq. 23) with its dead band, of one or n robots.

    .. pydrake_system::

        name: HeadingController
        input_ports:
        - state
        - reference
        - force
        - mass_estimate
        - reference_velocity
        - measurement_noise
        - draws (with drawn_gains)
        output_ports:
        - heading_torque

    With ``target`` "goal" (eq. 23) it turns each robot toward its desired
    position, theta^d = atan2(e_y, e_x); with "velocity" along the velocity
    its synchronous controller steers it to (``reference_velocity``,
    ``steering.velocity_heading_law``), whose dead band is ``velocity_deadband``
    (m/s); in sampled mode that is the velocity computed at t_{k-1}.
    It outputs tau_theta times the reference's actuator gain. The desired
    heading's second derivative needs e'' = q^d'' - q''; q'' is taken as
    ``force`` / ``mass_estimate`` (zero where the estimate is not positive).
    In ``sampled`` mode the torque is computed at t_k and held; ``force`` is
    then the command held over [t_{k-1}, t_k), the acceleration the robot has
    just before t_k. Below ``deadband`` (m) of position error the desired
    heading is the actual one (``steering.heading_law``).

    Args:
        mode, period: as for :class:`SyncController`.
        rotational_inertia_estimate: the inertia the law assumes, kg m^2; one
            number, or one per robot.
        k_p: 1/s^2. k_v: 1/s. deadband: m.
        max_torque: the largest |heading torque|, N m (one number, or one per
            robot; inf: none).
        count: how many robots (1 per robot; n for a fleet).
        target: "goal" or "velocity" (see above). velocity_deadband: m/s.
        drawn_gains: whether a ``draws`` input (systems.uncertainty)
            replaces k_p and k_v where it draws them.
        noise_size: each robot's ``measurement_noise`` size
            (sensors.noise_size; the ring's 12).

    Scalar types: double, AutoDiffXd, Expression (a symbolic Expression
    cannot be evaluated: the dead band and atan2's branch).
    """

    def _declare(
        self,
        *,
        mode: str,
        period: float,
        rotational_inertia_estimate,
        k_p: float,
        k_v: float,
        deadband: float,
        count: int = 1,
        max_torque=np.inf,
        target: str = "goal",
        velocity_deadband: float = 0.001,
        drawn_gains: bool = False,
        noise_size: int = sensors.NOISE_SIZE,
    ):
        _common.check_timing(mode, period)
        if target not in steering.HEADING_TARGETS:
            raise ValueError(
                f"controller.heading_target must be one of {steering.HEADING_TARGETS}, "
                f"got {target!r}"
            )
        self._target = target
        # A hard switch is harmless at samples; integrated, it makes an
        # error-controlled integrator creep across each crossing.
        self._band_edge = steering.BAND_EDGE if mode == "continuous" else 0.0
        self._count = n = count
        # One robot's law runs on floats, a fleet's on (n,) arrays.
        self._as = _common.ops(self._T, one_robot=n == 1)
        self._declare_parameters(
            HEADING_PARAMETERS,
            n,
            k_p=k_p,
            k_v=k_v,
            deadband=deadband,
            rotational_inertia_estimate=rotational_inertia_estimate,
            velocity_deadband=velocity_deadband,
            max_torque=max_torque,
        )
        self._state_port = self.DeclareVectorInputPort("state", layout.STATE_SIZE * n)
        self._reference_port = self.DeclareVectorInputPort(
            "reference", layout.REFERENCE_SIZE * n
        )
        self._force_port = self.DeclareVectorInputPort("force", 2 * n)
        self._mass_port = self.DeclareVectorInputPort("mass_estimate", 2 * n)
        self._velocity_port = self.DeclareVectorInputPort("reference_velocity", 4 * n)
        self._noise_size = noise_size
        self._noise_port = self.DeclareVectorInputPort(
            "measurement_noise", noise_size * n
        )
        if drawn_gains:
            self._declare_draws(n)
        if mode == "continuous":
            # Explicit prerequisites: Drake would otherwise probe the
            # feedthrough symbolically, which the dead band cannot take.
            self._torque_port = self.DeclareVectorOutputPort(
                "heading_torque",
                n,
                lambda c, o: o.SetFromVector(self._torque(c)),
                prerequisites_of_calc={
                    self.all_input_ports_ticket(),
                    self.all_parameters_ticket(),
                },
            )
        else:
            index = self.DeclareDiscreteState(n)
            self.DeclarePeriodicDiscreteUpdateEvent(
                period,
                0.0,
                lambda c, s: s.set_value(0, self._torque(c)),
            )
            self._torque_port = self.DeclareStateOutputPort("heading_torque", index)

    def state_names(self) -> dict:
        """The names of the state (for linearization)."""
        return {"discrete": ["heading_torque"]}

    def get_state_input_port(self):
        return self._state_port

    def get_reference_input_port(self):
        return self._reference_port

    def get_force_input_port(self):
        return self._force_port

    def get_mass_estimate_input_port(self):
        return self._mass_port

    def get_reference_velocity_input_port(self):
        return self._velocity_port

    def get_measurement_noise_input_port(self):
        return self._noise_port

    def get_heading_torque_output_port(self):
        return self._torque_port

    def _torque(self, context):
        fields, evaluate = self._as.fields, self._as.evaluate
        p = self._with_drawn_gains(context, self._as.parameters(context))
        part = self._slices
        k_p, k_v, inertia = (
            fields(p[part[name]], 1)[0]
            for name in ("k_p", "k_v", "rotational_inertia_estimate")
        )
        deadband = p[part["deadband"]].tolist()[0]
        noise = fields(evaluate(self._noise_port, context), self._noise_size)
        x = _common.read(
            fields(evaluate(self._state_port, context), layout.STATE_SIZE),
            noise,
            sensors.SELF.start,
        )
        ref = fields(evaluate(self._reference_port, context), layout.REFERENCE_SIZE)
        theta, omega = x[layout.HEADING], x[layout.HEADING_RATE]
        if self._target == "velocity":
            v = fields(evaluate(self._velocity_port, context), 4)
            torque = steering.velocity_heading_terms(
                (v[0], v[1]),
                (v[2], v[3]),
                theta,
                omega,
                inertia,
                k_p,
                k_v,
                p[part["velocity_deadband"]].tolist()[0],
                self._band_edge,
            )
        else:
            force = fields(evaluate(self._force_port, context), 2)
            mass = fields(evaluate(self._mass_port, context), 2)
            divide = self._as.divide
            acceleration = (divide(force[0], mass[0]), divide(force[1], mass[1]))
            torque = steering.heading_terms(
                *_common.errors(ref, x),
                _common.acceleration_error(ref, acceleration),
                theta,
                omega,
                inertia,
                k_p,
                k_v,
                deadband,
                self._band_edge,
            )
        torque = ref[layout.ACTUATOR_GAIN] * torque
        limit = p[part["max_torque"]]
        if self._as.any_finite(limit):
            torque = self._as.clip(torque, fields(limit, 1)[0])
        return self._as.pack(torque)


HeadingController_ = _common.scalar_template(_HeadingController)
HeadingController = HeadingController_[None]
