"""The differential drive's wheel torque map (eqs. 47-48), of one robot or a
fleet: the wheel torques that realize a wanted force and heading torque."""

import numpy as np

from drake_formation.model import drives
from drake_formation.systems import _common
from drake_formation.systems.layout import STATE_SIZE

WHEEL_PARAMETERS = (("wheel_radius", 1), ("half_wheel_base", 1), ("max_force", "n"))


class _WheelTorqueMap(_common.Parameterized):
    """Wheel torques that realize a wanted force and heading torque (eqs. 47-48).

    .. pydrake_system::

        name: WheelTorqueMap
        input_ports:
        - force
        - heading_torque
        - state
        output_ports:
        - wheel_torques

    Uses (47) where |cos theta| >= |sin theta| and (48) elsewhere, and
    saturates the force along the heading at ``max_force``. Evaluated
    continuously, as a robot's drive electronics would: held commands are
    turned into wheel torques through the current heading.

    Args:
        wheel_radius: r, m. half_wheel_base: R, m.
        count: how many robots (1 per robot; n for a fleet).
        max_force: the largest force along the heading, N (one number or one
            per robot; inf: none).

    Scalar types: double, AutoDiffXd, Expression (a symbolic Expression
    cannot be evaluated: eqs. 47-48 choose a branch).
    """

    def _declare(
        self,
        *,
        wheel_radius: float,
        half_wheel_base: float,
        count: int = 1,
        max_force=np.inf,
    ):
        self._ops = _common.ops(self._T, one_robot=False)
        self._declare_parameters(
            WHEEL_PARAMETERS,
            count,
            wheel_radius=wheel_radius,
            half_wheel_base=half_wheel_base,
            max_force=max_force,
        )
        self._force_port = self.DeclareVectorInputPort("force", 2 * count)
        self._torque_port = self.DeclareVectorInputPort("heading_torque", count)
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE * count)
        # Explicit prerequisites: Drake would otherwise probe the
        # feedthrough symbolically, which eqs. 47-48's branch cannot take.
        self._output_port = self.DeclareVectorOutputPort(
            "wheel_torques",
            2 * count,
            self._calc,
            prerequisites_of_calc={
                self.all_input_ports_ticket(),
                self.all_parameters_ticket(),
            },
        )

    def get_force_input_port(self):
        return self._force_port

    def get_heading_torque_input_port(self):
        return self._torque_port

    def get_state_input_port(self):
        return self._state_port

    def get_wheel_torques_output_port(self):
        return self._output_port

    def _calc(self, context, output):
        p = self._ops.parameters(context)
        theta = self._state_port.Eval(context).reshape(-1, STATE_SIZE)[:, 2]
        output.SetFromVector(
            drives.wheel_torques(
                self._force_port.Eval(context).reshape(-1, 2),
                self._torque_port.Eval(context),
                theta,
                wheel_radius=p[0],
                half_wheel_base=p[1],
                max_force=p[self._slices["max_force"]],
            ).ravel()
        )


WheelTorqueMap_ = _common.scalar_template(_WheelTorqueMap)
WheelTorqueMap = WheelTorqueMap_[None]
