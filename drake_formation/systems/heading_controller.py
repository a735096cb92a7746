"""The heading controller (eq. 23, or along the reference velocity c^-1 u of
eq. 10) of one robot or, with a ``count``, a whole fleet."""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_formation.model import law
from drake_formation.systems import _common, layout, sensors


class HeadingController(LeafSystem):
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
        output_ports:
        - heading_torque

    With ``target`` "goal" (eq. 23) it turns each robot toward its desired
    position, theta^d = atan2(e_y, e_x); with "velocity" along the velocity
    its synchronous controller steers it to (``reference_velocity``,
    ``law.velocity_heading_law``), whose dead band is ``velocity_deadband``
    (m/s); in sampled mode that is the velocity computed at t_{k-1}.
    It outputs tau_theta times the reference's actuator gain. The desired
    heading's second derivative needs e'' = q^d'' - q''; q'' is taken as
    ``force`` / ``mass_estimate`` (zero where the estimate is not positive).
    In ``sampled`` mode the torque is computed at t_k and held; ``force`` is
    then the command held over [t_{k-1}, t_k), the acceleration the robot has
    just before t_k. Below ``deadband`` (m) of position error the desired
    heading is the actual one (``law.heading_law``).

    Args:
        mode, period: as for :class:`SyncController`.
        rotational_inertia: I_i, kg m^2; one number, or one per robot.
        k_p: 1/s^2. k_v: 1/s. deadband: m.
        max_torque: the largest |heading torque|, N m (one number, or one per
            robot; inf: none).
        count: how many robots (1 per robot; n for a fleet).
        target: "goal" or "velocity" (see above). velocity_deadband: m/s.
    """

    def __init__(
        self,
        *,
        mode: str,
        period: float,
        rotational_inertia,
        k_p: float,
        k_v: float,
        deadband: float,
        count: int = 1,
        max_torque=np.inf,
        target: str = "goal",
        velocity_deadband: float = 0.001,
    ):
        super().__init__()
        _common.check_timing(mode, period)
        if target not in law.HEADING_TARGETS:
            raise ValueError(
                f"controller.heading_target must be one of {law.HEADING_TARGETS}, "
                f"got {target!r}"
            )
        self._target = target
        self._velocity_deadband = float(velocity_deadband)
        self._count = n = count
        self._max_torque = np.broadcast_to(np.asarray(max_torque, dtype=float), (n,))
        inertia = np.broadcast_to(np.asarray(rotational_inertia, dtype=float), (n,))
        self.DeclareNumericParameter(
            BasicVector(np.concatenate([[k_p, k_v, deadband], inertia]))
        )
        self._state_port = self.DeclareVectorInputPort("state", layout.STATE_SIZE * n)
        self._reference_port = self.DeclareVectorInputPort(
            "reference", layout.REFERENCE_SIZE * n
        )
        self._force_port = self.DeclareVectorInputPort("force", 2 * n)
        self._mass_port = self.DeclareVectorInputPort("mass_estimate", 2 * n)
        self._velocity_port = self.DeclareVectorInputPort("reference_velocity", 4 * n)
        self._noise_port = self.DeclareVectorInputPort(
            "measurement_noise", sensors.NOISE_SIZE * n
        )
        if mode == "continuous":
            self._torque_port = self.DeclareVectorOutputPort(
                "heading_torque", n, lambda c, o: o.SetFromVector(self._torque(c))
            )
        else:
            index = self.DeclareDiscreteState(n)
            self.DeclarePeriodicDiscreteUpdateEvent(
                period,
                0.0,
                lambda c, s: s.get_mutable_vector().SetFromVector(self._torque(c)),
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

    def get_reference_velocity_input_port(self):
        return self._velocity_port

    def get_measurement_noise_input_port(self):
        return self._noise_port

    def get_heading_torque_output_port(self):
        return self._torque_port

    def _torque(self, context):
        n = self._count
        p = context.get_numeric_parameter(0).value()
        noise = _common.fields(self._noise_port.Eval(context), n)
        x = _common.read(
            _common.fields(self._state_port.Eval(context), n), noise[:, sensors.SELF]
        )
        ref = _common.fields(self._reference_port.Eval(context), n)
        if self._target == "velocity":
            velocity = self._velocity_port.Eval(context).reshape(n, 4)
            torque = law.velocity_heading_law(
                velocity=velocity[:, 0:2],
                velocity_rate=velocity[:, 2:4],
                theta=x[:, layout.HEADING],
                omega=x[:, layout.HEADING_RATE],
                inertia=p[3:],
                k_p=p[0],
                k_v=p[1],
                deadband=self._velocity_deadband,
            )
            return self._scaled(ref, torque)
        mass = self._mass_port.Eval(context)
        acceleration = np.divide(
            self._force_port.Eval(context), mass, out=np.zeros(2 * n), where=mass > 0.0
        ).reshape(n, 2)
        torque = law.heading_law(
            e=ref[:, layout.Q_DESIRED] - x[:, layout.POSITION],
            e_dot=ref[:, layout.V_DESIRED] - x[:, layout.VELOCITY],
            e_ddot=ref[:, layout.A_DESIRED] - acceleration,
            theta=x[:, layout.HEADING],
            omega=x[:, layout.HEADING_RATE],
            inertia=p[3:],
            k_p=p[0],
            k_v=p[1],
            deadband=p[2],
        )
        return self._scaled(ref, torque)

    def _scaled(self, ref, torque):
        torque = ref[:, layout.ACTUATOR_GAIN] * torque
        return np.clip(torque, -self._max_torque, self._max_torque)
