"""Robot plants: the point mass of eq. 1 and its differential-drive variant.

Every plant also has an ``external_force`` input (2 per robot, N): a force
from outside the robot (wind, a push, a tether) added to what its drive
applies; ``build_diagram`` feeds it zeros, ``add_formation`` leaves it to
the user.

:class:`PointMassPlant` is one robot, a Diagram of Drake's C++ primitives
(the double integrator is linear). :class:`FleetPointMassPlant` and
:class:`DifferentialDrivePlant` model one robot or, with array parameters,
a whole fleet of n robots in one system (the ``fleet`` build); the vectors
then hold the robots' blocks one after the other (state: n blocks of 6,
force: n blocks of 2, ...). The differential drive's wheel torque map is
:class:`drake_formation.systems.wheels.WheelTorqueMap`.
"""

import numpy as np
from pydrake.symbolic import MakeVectorVariable
from pydrake.systems.framework import BasicVector_, Diagram, DiagramBuilder
from pydrake.systems.primitives import (
    AffineSystem,
    ConstantVectorSource,
    Multiplexer,
    SymbolicVectorSystem,
)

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


def _inverse_mass(mass, rotational_inertia) -> np.ndarray:
    """[1/m, 1/I] of one robot, checked (ValueError: not one positive number)."""
    mass = _one(_positive("mass", mass), "mass")
    inertia = _one(
        _positive("rotational_inertia", rotational_inertia), "rotational_inertia"
    )
    return np.array([1.0 / mass, 1.0 / inertia])


def _one(value, name):
    if value.size != 1:
        raise ValueError(
            f"robots.{name}: PointMassPlant is one robot, got {value.size} values "
            "(FleetPointMassPlant takes one per robot)"
        )
    return float(value[0])


class _Plant:
    """Planar rigid bodies M q'' = tau_q, I theta'' = tau_theta (eq. 1).

    Numeric parameters: [masses (n), rotational inertias (n), geometry...].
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


def _velocity_dynamics():
    """A SymbolicVectorSystem of one robot's velocity (eq. 1): state [x',
    y', theta'] (m/s, rad/s; zero by default, at rest), input [tau_qx,
    tau_qy, tau_theta, f_x, f_y, 1/m, 1/I] (the applied wrench, the
    external force, the inverse mass and inertia), derivatives [tau_q / m +
    f / m, tau_theta / I], output the state. Times 1/m, and the external
    force's part added after, as FleetPointMassPlant rounds them, so that
    both builds agree to the last bit."""
    v = MakeVectorVariable(3, "v")
    u = MakeVectorVariable(WRENCH_SIZE + 4, "u")
    inverse_mass, inverse_inertia = u[5], u[6]
    return SymbolicVectorSystem(
        state=v,
        input=u,
        dynamics=[
            u[0] * inverse_mass + u[3] * inverse_mass,
            u[1] * inverse_mass + u[4] * inverse_mass,
            u[2] * inverse_inertia,
        ],
        output=v,
    )


class PointMassPlant(Diagram):
    """One robot driven directly by a planar force and a heading torque (eq. 1).

    .. pydrake_system::

        name: PointMassPlant
        input_ports:
        - force
        - heading_torque
        - external_force
        output_ports:
        - state
        - applied_wrench

    ``state`` is [x, y, theta, x', y', theta'] (m, rad, m/s, rad/s);
    ``applied_wrench`` is [tau_qx, tau_qy, tau_theta] (N, N m) as applied by
    the robot; ``external_force`` (N) acts besides it.
    Inside, all Drake's C++ primitives, so that no Python runs when the
    integrator evaluates it: a ConstantVectorSource ``inverse_mass`` [1/m,
    1/I], whose value is the Context's parameter (:meth:`set_numbers`);
    a Multiplexer ``inputs`` of the three inputs and it into the
    SymbolicVectorSystem ``velocity`` (its state [x', y', theta']), which
    an AffineSystem ``position`` integrates (its state [x, y, theta]); a
    Multiplexer ``state`` of both and a Multiplexer ``applied_wrench``. It
    converts to AutoDiffXd and Expression, and clones, like any Diagram of
    Drake's primitives, default Context included.

    Args:
        mass: m_i, kg (M_i = m_i I).
        rotational_inertia: I_i, kg m^2.
        initial_state: the default Context's state (6,), at rest (zero
            velocities); zeros if None.
    """

    def __init__(self, *, mass: float, rotational_inertia: float, initial_state=None):
        super().__init__()
        x0 = _initial_state(initial_state, 1)
        if np.any(x0[3:6] != 0.0):
            raise ValueError(
                "PointMassPlant starts at rest: initial_state's velocities must "
                f"be 0, got {x0[3:6].tolist()}"
            )
        builder = DiagramBuilder()
        source = builder.AddNamedSystem(
            "inverse_mass",
            ConstantVectorSource(_inverse_mass(mass, rotational_inertia)),
        )
        inputs = builder.AddNamedSystem("inputs", Multiplexer([2, 1, 2, 2]))
        # The position first: the Diagram's state is its systems' states in
        # the order they were added, [x, y, theta, x', y', theta'].
        position = builder.AddNamedSystem(
            "position",
            AffineSystem(
                np.zeros((3, 3)),
                np.eye(3),
                np.zeros(3),
                np.eye(3),
                np.zeros((3, 3)),
                np.zeros(3),
            ),
        )
        position.configure_default_state(x0[0:3])
        velocity = builder.AddNamedSystem("velocity", _velocity_dynamics())
        state = builder.AddNamedSystem("state", Multiplexer([3, 3]))
        wrench = builder.AddNamedSystem("applied_wrench", Multiplexer([2, 1]))
        builder.Connect(source.get_output_port(), inputs.get_input_port(3))
        builder.Connect(inputs.get_output_port(0), velocity.get_input_port())
        builder.Connect(velocity.get_output_port(), position.get_input_port())
        builder.Connect(position.get_output_port(), state.get_input_port(0))
        builder.Connect(velocity.get_output_port(), state.get_input_port(1))
        for k, name in enumerate(("force", "heading_torque", "external_force")):
            exported = builder.ExportInput(inputs.get_input_port(k), name)
            if k < 2:
                builder.ConnectInput(exported, wrench.get_input_port(k))
        builder.ExportOutput(state.get_output_port(0), "state")
        builder.ExportOutput(wrench.get_output_port(0), "applied_wrench")
        builder.BuildInto(self)

    def set_numbers(self, context, *, mass, rotational_inertia, initial_state=None):
        """Writes the constructor's numbers (units as there) into ``context``
        (this plant's): the inverse mass and inertia, and the state."""
        source = self.GetSubsystemByName("inverse_mass")
        source.get_mutable_source_value(
            self.GetMutableSubsystemContext(source, context)
        ).SetFromVector(_inverse_mass(mass, rotational_inertia))
        context.SetContinuousState(_initial_state(initial_state, 1))

    def get_force_input_port(self):
        return self.GetInputPort("force")

    def get_heading_torque_input_port(self):
        return self.GetInputPort("heading_torque")

    def get_external_force_input_port(self):
        return self.GetInputPort("external_force")

    def get_state_output_port(self):
        return self.GetOutputPort("state")

    def get_applied_wrench_output_port(self):
        return self.GetOutputPort("applied_wrench")


class _FleetPointMassPlant(_Plant):
    """Every robot of the ``fleet`` build driven by its planar force and
    heading torque (eq. 1), in one system.

    .. pydrake_system::

        name: FleetPointMassPlant
        input_ports:
        - force
        - heading_torque
        - draws (with drawn)
        - frozen (with freezable)
        - external_force
        output_ports:
        - state
        - applied_wrench

    The vectors hold the robots' blocks one after the other; per robot as
    :class:`PointMassPlant`. (A LinearSystem of n robots would be dense:
    36 n^2 entries.) Scalar types: double, AutoDiffXd, Expression.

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
        # rounding of PointMassPlant's B matrix, so that both builds agree to
        # the last bit.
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
        drawn, freezable: as for :class:`FleetPointMassPlant`.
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
FleetPointMassPlant_ = _common.scalar_template(_FleetPointMassPlant)
FleetPointMassPlant = FleetPointMassPlant_[None]
DifferentialDrivePlant_ = _common.scalar_template(_DifferentialDrivePlant)
DifferentialDrivePlant = DifferentialDrivePlant_[None]
