"""Robot plants: the point mass of eq. 1 and its differential-drive variant."""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_formation import law
from drake_formation.systems.layout import STATE_SIZE, WRENCH_SIZE

# Parameter vector entries.
_MASS, _INERTIA, _WHEEL_RADIUS, _HALF_WHEEL_BASE = range(4)
_PARAMETER_NAMES = ("mass", "rotational_inertia", "wheel_radius", "half_wheel_base")


class _Plant(LeafSystem):
    """A planar rigid body M q'' = tau_q, I theta'' = tau_theta (eq. 1)."""

    def __init__(self, parameters):
        super().__init__()
        for name, value in zip(_PARAMETER_NAMES, parameters, strict=False):
            if not value > 0.0:
                raise ValueError(f"robots.{name} must be > 0, got {value!r}")
        self.DeclareNumericParameter(BasicVector(np.asarray(parameters, dtype=float)))
        state_index = self.DeclareContinuousState(3, 3, 0)
        self._state_port = self.DeclareStateOutputPort("state", state_index)
        self._wrench_port = self.DeclareVectorOutputPort(
            "applied_wrench",
            WRENCH_SIZE,
            self._calc_wrench,
            prerequisites_of_calc={
                self.all_input_ports_ticket(),
                self.xc_ticket(),
                self.all_parameters_ticket(),
            },
        )

    def get_state_output_port(self):
        return self._state_port

    def get_applied_wrench_output_port(self):
        return self._wrench_port

    def _wrench(self, context, x):
        raise NotImplementedError

    def _calc_wrench(self, context, output):
        x = context.get_continuous_state_vector().CopyToVector()
        output.SetFromVector(self._wrench(context, x))

    def DoCalcTimeDerivatives(self, context, derivatives):
        x = context.get_continuous_state_vector().CopyToVector()
        p = context.get_numeric_parameter(0).value()
        wrench = self._wrench(context, x)
        derivatives.get_mutable_vector().SetFromVector(
            np.array(
                [
                    x[3],
                    x[4],
                    x[5],
                    wrench[0] / p[_MASS],
                    wrench[1] / p[_MASS],
                    wrench[2] / p[_INERTIA],
                ]
            )
        )


class PointMassPlant(_Plant):
    """A robot driven directly by a planar force and a heading torque (eq. 1).

    .. pydrake_system::

        name: PointMassPlant
        input_ports:
        - force
        - heading_torque
        output_ports:
        - state
        - applied_wrench

    ``state`` is [x, y, theta, x', y', theta'] (m, rad, m/s, rad/s);
    ``applied_wrench`` is [tau_qx, tau_qy, tau_theta] (N, N m) as applied.

    Args:
        mass: m_i, kg (M_i = m_i I).
        rotational_inertia: I_i, kg m^2.
    """

    def __init__(self, *, mass: float, rotational_inertia: float):
        super().__init__([mass, rotational_inertia])
        self._force_port = self.DeclareVectorInputPort("force", 2)
        self._torque_port = self.DeclareVectorInputPort("heading_torque", 1)

    def get_force_input_port(self):
        return self._force_port

    def get_heading_torque_input_port(self):
        return self._torque_port

    def _wrench(self, context, x):
        return np.concatenate(
            [self._force_port.Eval(context), self._torque_port.Eval(context)]
        )


class DifferentialDrivePlant(_Plant):
    """A robot driven by its two wheel torques (eqs. 1, 45, 46).

    .. pydrake_system::

        name: DifferentialDrivePlant
        input_ports:
        - wheel_torques
        output_ports:
        - state
        - applied_wrench

    ``wheel_torques`` is [tau_l, tau_r] (N m). The force acts along the heading
    only: tau_q = [cos theta, sin theta](tau_l + tau_r)/r (eq. 45),
    tau_theta = (R/r)(tau_l - tau_r) (eq. 46). Translation otherwise obeys the
    point-mass model of eq. 1, as in the paper.

    Args:
        mass: kg. rotational_inertia: kg m^2.
        wheel_radius: r, m. half_wheel_base: R, m.
    """

    def __init__(
        self,
        *,
        mass: float,
        rotational_inertia: float,
        wheel_radius: float,
        half_wheel_base: float,
    ):
        super().__init__([mass, rotational_inertia, wheel_radius, half_wheel_base])
        self._wheel_port = self.DeclareVectorInputPort("wheel_torques", 2)

    def get_wheel_torques_input_port(self):
        return self._wheel_port

    def _wrench(self, context, x):
        p = context.get_numeric_parameter(0).value()
        force, torque = law.body_wrench(
            self._wheel_port.Eval(context),
            x[2],
            wheel_radius=p[_WHEEL_RADIUS],
            half_wheel_base=p[_HALF_WHEEL_BASE],
        )
        return np.array([force[0], force[1], torque])


class WheelTorqueMap(LeafSystem):
    """Wheel torques that realize a wanted force and heading torque (eqs. 47-48).

    .. pydrake_system::

        name: WheelTorqueMap
        input_ports:
        - force
        - heading_torque
        - state
        output_ports:
        - wheel_torques

    Uses (47) where |cos theta| >= |sin theta| and (48) elsewhere. Evaluated
    continuously, as a robot's drive electronics would: held commands are
    turned into wheel torques through the current heading.

    Args:
        wheel_radius: r, m. half_wheel_base: R, m.
    """

    def __init__(self, *, wheel_radius: float, half_wheel_base: float):
        super().__init__()
        self.DeclareNumericParameter(BasicVector([wheel_radius, half_wheel_base]))
        self._force_port = self.DeclareVectorInputPort("force", 2)
        self._torque_port = self.DeclareVectorInputPort("heading_torque", 1)
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._output_port = self.DeclareVectorOutputPort("wheel_torques", 2, self._calc)

    def get_force_input_port(self):
        return self._force_port

    def get_heading_torque_input_port(self):
        return self._torque_port

    def get_state_input_port(self):
        return self._state_port

    def get_wheel_torques_output_port(self):
        return self._output_port

    def _calc(self, context, output):
        p = context.get_numeric_parameter(0).value()
        theta = self._state_port.Eval(context)[2]
        output.SetFromVector(
            law.wheel_torques(
                self._force_port.Eval(context),
                self._torque_port.Eval(context)[0],
                theta,
                wheel_radius=p[0],
                half_wheel_base=p[1],
            )
        )
