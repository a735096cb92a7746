"""Robot plants: the point mass of eq. 1 and its differential-drive variant.

Every plant also has an ``external_force`` input (2 per robot, N): a force
from outside the robot (wind, a push, a tether) added to what its drive
applies; ``build_diagram`` feeds it zeros, ``add_formation`` leaves it to
the user.

:class:`PointMassPlant` and :class:`DifferentialDrivePlant` model a block
of robots in one system: one robot (the per-robot build's ``robot_<i>``),
the whole fleet (the ``fleet`` build) or a batch's copies of it; the
vectors hold the robots' blocks one after the other (state: n blocks of 6,
force: n blocks of 2, ...). The differential drive's wheel torque map is
:class:`drake_formation.systems.wheels.WheelTorqueMap`.
"""

import numpy as np
from pydrake.systems.framework import BasicVector_

from drake_formation.model import drives
from drake_formation.systems import _common
from drake_formation.systems.layout import (
    DRAW_SIZE,
    INERTIA_SCALE,
    MASS_SCALE,
    STATE_SIZE,
    WRENCH_SIZE,
)


def _positive(name, value):
    value = np.atleast_1d(np.asarray(value, dtype=float))
    bad = ~(value > 0.0)
    if np.any(bad):
        raise ValueError(f"robots.{name} must be > 0, got {value[bad][0]!r}")
    return value


class _Plant(_common.Parameterized):
    """Planar rigid bodies M q'' = tau_q, I theta'' = tau_theta (eq. 1).

    Numeric parameters: ``mass`` (n, kg), ``rotational_inertia`` (n,
    kg m^2), then the geometry's (``wheel_radius``, ``half_wheel_base``, m,
    one for all robots) with a differential drive.
    ``initial_state`` ((n, 6) or (n * 6,); zeros if None) is the default
    Context's state. With ``drawn``, a ``draws`` input (layout.DRAW_SIZE per
    robot, from systems.uncertainty) scales the masses and inertias, and an
    initialization event adds its offsets to the positions and headings when
    a Simulator is initialized (so a random Context starts where it drew).
    With ``freezable``, a ``frozen`` input (one per robot, from
    systems.guard) holds still the robots it marks with 1: their state
    derivatives are zero (a Monte Carlo batch's diverged copies).
    Scalar types: double, AutoDiffXd, Expression.
    """

    def _declare_plant(
        self,
        mass,
        rotational_inertia,
        geometry=None,
        initial_state=None,
        drawn=False,
        freezable=False,
    ):
        self._count = n = np.size(mass)
        self._drawn, self._freezable = bool(drawn), bool(freezable)
        self._ops = _common.ops(self._T, one_robot=False)
        vector = BasicVector_[self._T]
        self.DeclareNumericParameter(
            vector(self._parameter_vector(mass, rotational_inertia, geometry))
        )
        names = ("mass", "rotational_inertia")
        self._declare_layout(
            [*((name, "n") for name in names), *((g, 1) for g in geometry or {})], n
        )
        x0 = vector(_initial_state(initial_state, n))
        if n == 1:
            state_index = self.DeclareContinuousState(x0, 3, 3, 0)
        else:
            state_index = self.DeclareContinuousState(x0)
        self._state_port = self.DeclareStateOutputPort("state", state_index)
        self._wrench_port = self.DeclareVectorOutputPort(
            "applied_wrench",
            WRENCH_SIZE * n,
            self._calc_wrench,
            prerequisites_of_calc={
                self.all_input_ports_ticket(),
                self.xc_ticket(),
                self.all_parameters_ticket(),
            },
        )

    def _parameter_vector(self, mass, rotational_inertia, geometry=None):
        """[masses (n), rotational inertias (n), geometry...] (``geometry``:
        {name: value}), checked."""
        geometry = geometry or {}
        for name, value in geometry.items():
            _positive(name, value)
        mass = _positive("mass", mass)
        inertia = _positive("rotational_inertia", rotational_inertia)
        if mass.shape != inertia.shape or mass.size != self._count:
            raise ValueError(
                f"robots.mass and robots.rotational_inertia have {mass.size} and "
                f"{inertia.size} entries, expected {self._count} (one per robot)"
            )
        return np.concatenate([mass, inertia, np.array(list(geometry.values()))])

    def _set_numbers(self, context, mass, rotational_inertia, geometry, initial_state):
        context.get_mutable_numeric_parameter(0).SetFromVector(
            self._parameter_vector(mass, rotational_inertia, geometry)
        )
        context.SetContinuousState(_initial_state(initial_state, self._count))

    @property
    def count(self) -> int:
        return self._count

    def _declare_external_force(self):
        # After the subclass's own inputs (and the draws), so that it is the
        # last input.
        if self._drawn:
            self._draws_port = self.DeclareVectorInputPort(
                "draws", DRAW_SIZE * self._count
            )
            # Each Initialize adds the offsets to the state it finds.
            self.DeclareInitializationUnrestrictedUpdateEvent(self._offset_start)
            self._physical = _common.declare_cache(
                self,
                "physical_parameters",
                self._calc_physical,
                {self._draws_port.ticket(), self.all_parameters_ticket()},
            )
        if self._freezable:
            self._frozen_port = self.DeclareVectorInputPort("frozen", self._count)
        self._external_port = self.DeclareVectorInputPort(
            "external_force", 2 * self._count
        )

    def get_draws_input_port(self):
        """The ``draws`` input, or None (not ``drawn``)."""
        return getattr(self, "_draws_port", None)

    def get_frozen_input_port(self):
        """The ``frozen`` input, or None (not ``freezable``)."""
        return getattr(self, "_frozen_port", None)

    def _draws(self, context):
        return _common.as_float(self._draws_port.Eval(context)).reshape(-1, DRAW_SIZE)

    def state_names(self) -> dict:
        """The names of the state's entries (for linearization)."""
        fields = ("x", "y", "theta", "x_dot", "y_dot", "theta_dot")
        if self._count == 1:
            return {"continuous": list(fields)}
        return {"continuous": [f"{f}[{i}]" for i in range(self._count) for f in fields]}

    def parameter_values(self, context) -> dict:
        """Returns {name: (size,) float array}: the parameters this plant
        computes with in ``context`` (its own, double), drawn scales in."""
        p = np.array(self._parameters(context), dtype=float)
        return {name: p[part] for name, part in self._slices.items()}

    def _parameters(self, context):
        """The numeric parameters, with the drawn masses and inertias."""
        if not self._drawn:
            return self._ops.parameters(context)
        return self._physical.Eval(context)

    def _calc_physical(self, context, value):
        n, draws = self._count, self._draws(context)
        p = np.array(self._ops.parameters(context), copy=True)
        p[0:n] = p[0:n] * draws[:, MASS_SCALE]
        p[n : 2 * n] = p[n : 2 * n] * draws[:, INERTIA_SCALE]
        p.flags.writeable = False
        value.set_value(p)

    def _offset_start(self, context, state):
        x = context.get_continuous_state_vector().CopyToVector()
        x = _common.drawn_start(
            x.reshape(self._count, STATE_SIZE), self._draws(context)
        )
        state.get_mutable_continuous_state().SetFromVector(x.ravel())

    def get_external_force_input_port(self):
        return self._external_port

    def get_state_output_port(self):
        return self._state_port

    def get_applied_wrench_output_port(self):
        return self._wrench_port

    def _wrench(self, context, x, p):
        """Returns (n, 3): each robot's applied [tau_qx, tau_qy, tau_theta]."""
        raise NotImplementedError

    def _reaction(self, x, p):
        """Returns (n, 2): the ground's force on each robot besides the
        applied wrench, N (none for a point mass)."""
        return 0.0

    def _external(self, context):
        """Returns (n, 2): the external force on each robot, N."""
        return self._external_port.Eval(context).reshape(-1, 2)

    def _calc_wrench(self, context, output):
        x = context.get_continuous_state_vector().CopyToVector()
        p = self._parameters(context)
        output.SetFromVector(
            self._wrench(context, x.reshape(-1, STATE_SIZE), p).ravel()
        )

    def DoCalcTimeDerivatives(self, context, derivatives):
        n = self._count
        x = self._ops.values(context.get_continuous_state_vector())
        x = x.reshape(n, STATE_SIZE)
        xdot = _common.side_by_side(x[:, 3:6], self._state_accelerations(context, x))
        if self._freezable:
            frozen = self._ops.evaluate(self._frozen_port, context)
            frozen = _common.as_float(frozen) > 0.0
            if frozen.any():
                # np.where, not a product: a frozen robot's state may be NaN.
                xdot = np.where(frozen[:, None], 0.0, xdot)
        derivatives.get_mutable_vector().SetFromVector(xdot.ravel())

    def _state_accelerations(self, context, x):
        """Returns (n, 3): q'' and theta'' in ``context`` at the state x."""
        p = self._parameters(context)
        wrench = self._wrench(context, x, p)
        return self._accelerations(wrench, self._external(context), x, p)

    def _accelerations(self, wrench, external, x, p):
        """Returns (n, 3): q'' (m/s^2) and theta'' (rad/s^2) under the
        applied ``wrench`` (n, 3) and the ``external`` force (n, 2)."""
        n = self._count
        out = np.empty((n, 3), dtype=self._ops.dtype)
        out[:, 0:2] = (wrench[:, 0:2] + external + self._reaction(x, p)) / p[0:n, None]
        out[:, 2] = wrench[:, 2] / p[n : 2 * n]
        return out


def _initial_state(value, count):
    if value is None:
        return np.zeros(STATE_SIZE * count)
    value = np.asarray(value, dtype=float).ravel()
    if value.size != STATE_SIZE * count:
        raise ValueError(
            f"initial_state has {value.size} entries, expected {STATE_SIZE * count} "
            f"({STATE_SIZE} per robot)"
        )
    return value


class _PointMassPlant(_Plant):
    """Robots driven directly by a planar force and a heading torque (eq.
    1), one robot or a block of n in one system.

    .. pydrake_system::

        name: PointMassPlant
        input_ports:
        - force
        - heading_torque
        - draws (with drawn)
        - frozen (with freezable)
        - external_force
        output_ports:
        - state
        - applied_wrench

    ``state`` is [x, y, theta, x', y', theta'] per robot (m, rad, m/s,
    rad/s); ``applied_wrench`` is [tau_qx, tau_qy, tau_theta] per robot (N,
    N m) as applied by the robot; ``external_force`` (N) acts besides it.
    (A LinearSystem of n robots would be dense: 36 n^2 entries.) Scalar
    types: double, AutoDiffXd, Expression.

    Args:
        mass: m_i, kg; one number, or one per robot.
        rotational_inertia: I_i, kg m^2, shaped like ``mass``.
        initial_state: the default Context's state, (n, 6); zeros if None.
        drawn: whether a ``draws`` input (before ``external_force``) changes
            masses, inertias and the start (see :class:`_Plant`).
        freezable: whether a ``frozen`` input holds robots still (see
            :class:`_Plant`).
    """

    def _declare(
        self,
        *,
        mass,
        rotational_inertia,
        initial_state=None,
        drawn=False,
        freezable=False,
    ):
        self._declare_plant(
            mass,
            rotational_inertia,
            initial_state=initial_state,
            drawn=drawn,
            freezable=freezable,
        )
        self._force_port = self.DeclareVectorInputPort("force", 2 * self.count)
        self._torque_port = self.DeclareVectorInputPort("heading_torque", self.count)
        self._declare_external_force()
        # A point mass's accelerations do not depend on its state, and its
        # inputs hold over a control step: computed once per step, not at
        # every stage of the integrator.
        self._input_accelerations = _common.declare_cache(
            self,
            "accelerations",
            self._calc_accelerations,
            {self.all_input_ports_ticket(), self.all_parameters_ticket()},
        )

    def set_numbers(self, context, *, mass, rotational_inertia, initial_state=None):
        """Writes the constructor's numbers (units as there) into ``context``
        (this system's): its parameters and state."""
        self._set_numbers(context, mass, rotational_inertia, None, initial_state)

    def _state_accelerations(self, context, x):
        return self._input_accelerations.Eval(context)

    def _calc_accelerations(self, context, value):
        # By components: NumPy's loops over the short rows of (n, 2) and
        # (n, 3) arrays cost more than the copies (benchmarks/RESULTS.md,
        # "Measurements behind the code").
        n, evaluate = self._count, self._ops.evaluate
        p = self._parameters(context)
        force = evaluate(self._force_port, context)
        external = evaluate(self._external_port, context)
        # Times 1/m, not / m, and the external force's part added after: the
        # rounding of the C++ plant that the per-robot build once used, kept
        # so that today's results equal the earlier ones to the last bit.
        inverse_mass = 1.0 / p[0:n]
        out = np.empty((n, 3), dtype=self._ops.dtype)
        for k in (0, 1):
            out[:, k] = force[k::2] * inverse_mass + external[k::2] * inverse_mass
        out[:, 2] = evaluate(self._torque_port, context) * (1.0 / p[n : 2 * n])
        out.flags.writeable = False
        value.set_value(out)

    def get_force_input_port(self):
        return self._force_port

    def get_heading_torque_input_port(self):
        return self._torque_port

    def _wrench(self, context, x, p):
        wrench = np.empty((self.count, 3), dtype=self._ops.dtype)
        wrench[:, 0:2] = self._force_port.Eval(context).reshape(-1, 2)
        wrench[:, 2] = self._torque_port.Eval(context)
        return wrench


class _DifferentialDrivePlant(_Plant):
    """Robots driven by their two wheel torques (eqs. 1, 45, 46).

    .. pydrake_system::

        name: DifferentialDrivePlant
        input_ports:
        - wheel_torques
        - draws (with drawn)
        - frozen (with freezable)
        - external_force
        output_ports:
        - state
        - applied_wrench

    ``wheel_torques`` is [tau_l, tau_r] per robot (N m). The wheels' force
    acts along the heading only: tau_q = [cos theta, sin theta](tau_l +
    tau_r)/r (eq. 45), tau_theta = (R/r)(tau_l - tau_r) (eq. 46);
    ``applied_wrench`` is this drive wrench.

    With ``no_slip`` (a real robot's wheels) the ground adds the lateral
    reaction of ``drives.no_slip_force``, so the robot moves along its heading
    (q' = v [cos theta, sin theta], a unicycle). Without it (the default),
    translation obeys the point-mass model of eq. 1 literally, as the paper
    writes it: nothing resists a sideways velocity, so a robot that turns
    keeps sliding in its old direction. Scalar types: double, AutoDiffXd,
    Expression.

    Args:
        mass: kg; rotational_inertia: kg m^2 (one number, or one per robot).
        wheel_radius: r, m. half_wheel_base: R, m (shared by all robots).
        no_slip: whether the wheels hold the robot against sliding sideways.
        initial_state: the default Context's state, (n, 6); zeros if None.
        drawn, freezable: as for :class:`PointMassPlant`.
    """

    def _declare(
        self,
        *,
        mass,
        rotational_inertia,
        wheel_radius: float,
        half_wheel_base: float,
        no_slip: bool = False,
        initial_state=None,
        drawn: bool = False,
        freezable: bool = False,
    ):
        self._declare_plant(
            mass,
            rotational_inertia,
            dict(wheel_radius=wheel_radius, half_wheel_base=half_wheel_base),
            initial_state=initial_state,
            drawn=drawn,
            freezable=freezable,
        )
        self._no_slip = bool(no_slip)
        self._wheel_port = self.DeclareVectorInputPort("wheel_torques", 2 * self.count)
        self._declare_external_force()

    @property
    def no_slip(self) -> bool:
        return self._no_slip

    def set_numbers(
        self,
        context,
        *,
        mass,
        rotational_inertia,
        wheel_radius,
        half_wheel_base,
        initial_state=None,
    ) -> None:
        """Writes the constructor's numbers (units as there) into ``context``
        (this system's): its parameters and state."""
        geometry = dict(wheel_radius=wheel_radius, half_wheel_base=half_wheel_base)
        self._set_numbers(context, mass, rotational_inertia, geometry, initial_state)

    def _reaction(self, x, p):
        if not self._no_slip:
            return 0.0
        return drives.no_slip_force(p[0 : self.count], x[:, 2], x[:, 3:5], x[:, 5])

    def get_wheel_torques_input_port(self):
        return self._wheel_port

    def _wrench(self, context, x, p):
        force, torque = drives.body_wrench(
            self._wheel_port.Eval(context).reshape(-1, 2),
            x[:, 2],
            wheel_radius=p[-2],
            half_wheel_base=p[-1],
        )
        return np.column_stack([force, torque])


# The wheel torque map's numeric parameter vector (see
# WheelTorqueMap.parameter_slices).
PointMassPlant_ = _common.scalar_template(_PointMassPlant)
PointMassPlant = PointMassPlant_[None]
DifferentialDrivePlant_ = _common.scalar_template(_DifferentialDrivePlant)
DifferentialDrivePlant = DifferentialDrivePlant_[None]
