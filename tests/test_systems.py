"""Tests of the LeafSystems in drake_formation.systems against closed forms.

Each system: port names and sizes (by name and by accessor), derivatives or
discrete updates against the NumPy law it wraps (or a hand closed form), and
a short simulation that changes state.
"""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, InputPort, OutputPort

from drake_formation.model import drives, law, steering
from drake_formation.model.formation import SuperellipseFormation
from drake_formation.model.schedules import Schedule
from drake_formation.systems import layout
from drake_formation.systems.controllers import SyncController
from drake_formation.systems.heading_controller import HeadingController
from drake_formation.systems.planner import (
    Abandonment,
    Fault,
    FormationPlanner,
    fleet_status,
)
from drake_formation.systems.plant import (
    DifferentialDrivePlant,
    PointMassPlant,
)
from drake_formation.systems.wheels import WheelTorqueMap

# Tolerances: the systems call the same NumPy code as the expected values, so
# they agree to rounding; closed forms by hand agree to a few ulps of O(10^3).
ATOL = 1e-12
ATOL_LARGE = 1e-9

PERIOD = 0.005  # s
SYNC_GAINS = dict(beta=15.0, Lambda=35.0, K_eps=10.0, K_r=120.0)
HEADING_GAINS = dict(rotational_inertia_estimate=0.2, k_p=10.0, k_v=7.0, deadband=1e-3)
MODES = ("continuous", "sampled")


# ---------------------------------------------------------------------------
# Helpers.


def _assert_ports(system, inputs, outputs):
    """Checks the ports' names (in order) and sizes, looked up by name."""
    assert [
        system.get_input_port(k).get_name() for k in range(system.num_input_ports())
    ] == list(inputs)
    assert [
        system.get_output_port(k).get_name() for k in range(system.num_output_ports())
    ] == list(outputs)
    for name, size in inputs.items():
        assert system.GetInputPort(name).size() == size, name
    for name, size in outputs.items():
        assert system.GetOutputPort(name).size() == size, name


def _assert_accessor(port, name):
    """Checks that an accessor returns the system's port of that name."""
    assert port.get_name() == name
    system = port.get_system()
    if isinstance(port, InputPort):
        assert system.GetInputPort(name).get_index() == port.get_index()
    else:
        assert isinstance(port, OutputPort)
        assert system.GetOutputPort(name).get_index() == port.get_index()


def _formation():
    """Three robots off the axes; m varies, so c' and c'' are not zero."""
    return SuperellipseFormation(
        a=Schedule(2.0),
        b=Schedule(1.0),
        m=Schedule(1.0, 0.5, "exponential"),
        phases=[Schedule(np.radians(deg)) for deg in (20.0, 140.0, 260.0)],
    )


def _references(t, active=(1.0, 1.0, 1.0), gain=(1.0, 1.0, 1.0)):
    """Returns (3, 20): the three robots' reference vectors at t (s)."""
    return np.column_stack([_formation().reference(t).to_vectors(), active, gain])


def _states(references):
    """Returns (3, 6): hand-made robot states near their desired positions."""
    offsets = np.array(
        [
            [0.05, -0.02, 0.3, 0.1, -0.2, 0.05],
            [-0.03, 0.04, -1.2, -0.15, 0.1, -0.3],
            [0.02, 0.06, 2.5, 0.05, 0.25, 0.2],
        ]
    )
    x = offsets.copy()
    x[:, layout.POSITION] += references[:, layout.Q_DESIRED]
    x[:, layout.VELOCITY] += references[:, layout.V_DESIRED]
    return x


def _sync(mode, *, link_next=1.0, link_prev=1.0, adaptation_gain=0.4):
    return SyncController(
        mode=mode,
        period=PERIOD,
        neighbors=(("prev", link_prev, False), ("next", link_next, True)),
        adaptation_gain=adaptation_gain,
        initial_mass_estimate=1.3,
        **SYNC_GAINS,
    )


def _fix_sync_inputs(system, context, x, refs, i=1):
    """Robot i of three with neighbours i - 1 and i + 1 (mod 3)."""
    prev, next_ = (i - 1) % 3, (i + 1) % 3
    system.get_state_input_port().FixValue(context, x[i])
    system.get_reference_input_port().FixValue(context, refs[i])
    system.get_neighbor_state_prev_input_port().FixValue(context, x[prev])
    system.get_neighbor_state_next_input_port().FixValue(context, x[next_])
    system.get_neighbor_reference_prev_input_port().FixValue(context, refs[prev])
    system.get_neighbor_reference_next_input_port().FixValue(context, refs[next_])
    system.get_measurement_noise_input_port().FixValue(context, np.zeros(12))


def _expected_terms(x, refs, *, w, mass, i=1, link_next=1.0, link_prev=1.0):
    """law.synchronous_control called directly for robot i of three."""

    def z_of(k):
        ref = refs[k]
        z, z_dot = law.coupled_error(
            ref[layout.COUPLING].reshape(2, 2),
            ref[layout.COUPLING_DOT].reshape(2, 2),
            ref[layout.Q_DESIRED] - x[k, layout.POSITION],
            ref[layout.V_DESIRED] - x[k, layout.VELOCITY],
        )
        return ref[layout.ACTIVE] * z, ref[layout.ACTIVE] * z_dot

    ref = refs[i]
    active = ref[layout.ACTIVE]
    z_next, z_dot_next = z_of((i + 1) % 3)
    z_prev, z_dot_prev = z_of((i - 1) % 3)
    return law.synchronous_control(
        e=active * (ref[layout.Q_DESIRED] - x[i, layout.POSITION]),
        e_dot=active * (ref[layout.V_DESIRED] - x[i, layout.VELOCITY]),
        v_desired=ref[layout.V_DESIRED],
        a_desired=ref[layout.A_DESIRED],
        v=x[i, layout.VELOCITY],
        c=ref[layout.COUPLING].reshape(2, 2),
        c_dot=ref[layout.COUPLING_DOT].reshape(2, 2),
        c_ddot=ref[layout.COUPLING_DDOT].reshape(2, 2),
        w=np.asarray(w, dtype=float),
        mass_estimate=np.asarray(mass, dtype=float),
        neighbors=[(z_prev, z_dot_prev, link_prev), (z_next, z_dot_next, link_next)],
        owned=(False, True),
        adaptation_gain=0.4,
        **SYNC_GAINS,
    )


W0 = np.array([0.01, -0.02])  # m s, the integral held in the state
MASS0 = np.array([1.2, 1.45])  # kg, the mass estimate held in the state
S0 = np.array([0.3, -0.1])  # s_k held in the sampled state
MASS_RATE0 = np.array([0.5, -0.4])  # kg/s, M hat'_k held in the sampled state
FORCE0 = np.array([7.0, -3.0])  # N, the previously held force
VELOCITY0 = np.array([0.4, -0.2, 0.05, 0.1])  # the held [v, v'] (m/s, m/s^2)


def set_sample(context, sample):
    """Sets a sampled sync controller's state from one vector in the order
    [force, w, s, M hat, M hat', hold, reference velocity] (one robot). A
    controller without links down holds nothing: the hold is left out."""
    force, w, s, mass, rate, hold, velocity = np.split(
        np.asarray(sample, dtype=float), [2, 4, 6, 8, 10, len(sample) - 4]
    )
    if context.get_discrete_state(4).size() == 4:
        hold = []
    for k, value in enumerate(
        (force, w, mass, velocity, np.concatenate([s, rate, hold]))
    ):
        context.SetDiscreteState(k, value)


def sample_of(values):
    """The inverse of :func:`set_sample`: a DiscreteValues as one vector."""
    force, w, mass, velocity, rest = (
        values.get_vector(k).CopyToVector() for k in range(5)
    )
    return np.concatenate([force, w, rest[0:2], mass, rest[2:4], rest[4:], velocity])


def _sync_context(system, mode, x, refs):
    """A context with fixed inputs and a non-trivial (w, M hat) state."""
    context = system.CreateDefaultContext()
    _fix_sync_inputs(system, context, x, refs)
    if mode == "continuous":
        context.SetContinuousState(np.concatenate([W0, MASS0]))
    else:
        set_sample(
            context,
            np.concatenate([FORCE0, W0, S0, MASS0, MASS_RATE0, HOLD0, VELOCITY0]),
        )
    return context


def _sync_force(system, mode, context):
    """The force the controller applies from this context on."""
    if mode == "continuous":
        return system.get_force_output_port().Eval(context)
    return system.EvalUniquePeriodicDiscreteUpdate(context).get_vector(0).value()


def _sync_law_inputs(mode):
    """(w, M hat) the law sees: the state, or its sampled propagation."""
    if mode == "continuous":
        return W0, MASS0
    return W0 + PERIOD * S0, MASS0 + PERIOD * MASS_RATE0


# ---------------------------------------------------------------------------
# Plants.


def test_point_mass_plant_ports():
    plant = PointMassPlant(mass=1.5, rotational_inertia=0.2)
    _assert_ports(
        plant,
        {"force": 2, "heading_torque": 1, "external_force": 2},
        {"state": layout.STATE_SIZE, "applied_wrench": layout.WRENCH_SIZE},
    )
    _assert_accessor(plant.get_force_input_port(), "force")
    _assert_accessor(plant.get_heading_torque_input_port(), "heading_torque")
    _assert_accessor(plant.get_external_force_input_port(), "external_force")
    _assert_accessor(plant.get_state_output_port(), "state")
    _assert_accessor(plant.get_applied_wrench_output_port(), "applied_wrench")
    assert plant.num_continuous_states() == layout.STATE_SIZE


@pytest.mark.parametrize(
    "x, force, torque",
    [
        ([0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [1.0, -2.0], 0.5),
        ([1.0, -2.0, 0.7, 0.3, -0.4, 1.1], [-3.0, 0.25], -0.2),
        ([-5.0, 4.0, -3.0, 2.0, 1.0, -0.5], [0.0, 0.0], 0.0),
    ],
)
def test_point_mass_plant_derivatives(x, force, torque):
    mass, inertia = 1.5, 0.2
    external = np.array([0.4, -0.1])
    plant = PointMassPlant(mass=mass, rotational_inertia=inertia)
    context = plant.CreateDefaultContext()
    context.SetContinuousState(x)
    plant.get_force_input_port().FixValue(context, force)
    plant.get_heading_torque_input_port().FixValue(context, [torque])
    plant.get_external_force_input_port().FixValue(context, external)
    x = np.asarray(x)
    expected = np.concatenate(
        [x[3:6], (np.asarray(force) + external) / mass, [torque / inertia]]
    )
    np.testing.assert_allclose(
        plant.EvalTimeDerivatives(context).CopyToVector(), expected, atol=ATOL
    )
    np.testing.assert_allclose(plant.get_state_output_port().Eval(context), x, atol=0.0)
    np.testing.assert_allclose(
        plant.get_applied_wrench_output_port().Eval(context),
        [*force, torque],
        atol=0.0,
    )


def test_point_mass_plant_simulation_under_constant_force():
    """q = q0 + v0 t + F t^2 / (2 m), theta likewise with tau / I."""
    mass, inertia = 1.5, 0.2
    force, torque = np.array([0.6, -0.9]), 0.05
    x0 = np.array([1.0, -2.0, 0.3, 0.2, 0.1, -0.4])
    t = 0.5
    external = np.array([0.1, 0.2])
    plant = PointMassPlant(mass=mass, rotational_inertia=inertia)
    simulator = Simulator(plant)
    context = simulator.get_mutable_context()
    context.SetContinuousState(x0)
    plant.get_force_input_port().FixValue(context, force)
    plant.get_heading_torque_input_port().FixValue(context, [torque])
    plant.get_external_force_input_port().FixValue(context, external)
    simulator.AdvanceTo(t)
    x = context.get_continuous_state_vector().CopyToVector()
    acceleration = np.concatenate([(force + external) / mass, [torque / inertia]])
    # Constant acceleration: every Runge-Kutta step of order >= 2 is exact.
    np.testing.assert_allclose(
        x[0:3], x0[0:3] + x0[3:6] * t + 0.5 * acceleration * t**2, atol=1e-10
    )
    np.testing.assert_allclose(x[3:6], x0[3:6] + acceleration * t, atol=1e-10)


def _diff_drive(**kwargs):
    return DifferentialDrivePlant(
        mass=2.0,
        rotational_inertia=0.3,
        wheel_radius=0.0975,
        half_wheel_base=0.165,
        **kwargs,
    )


def test_differential_drive_plant_ports():
    plant = _diff_drive()
    _assert_ports(
        plant,
        {"wheel_torques": 2, "external_force": 2},
        {"state": layout.STATE_SIZE, "applied_wrench": layout.WRENCH_SIZE},
    )
    _assert_accessor(plant.get_wheel_torques_input_port(), "wheel_torques")
    _assert_accessor(plant.get_external_force_input_port(), "external_force")
    _assert_accessor(plant.get_state_output_port(), "state")
    _assert_accessor(plant.get_applied_wrench_output_port(), "applied_wrench")


@pytest.mark.parametrize("no_slip", [False, True])
@pytest.mark.parametrize("theta", [0.0, 0.4, np.pi / 2, 2.5, -2.0])
def test_differential_drive_plant_derivatives(theta, no_slip):
    """Eqs. 45-46: the force acts along the heading, torque (R/r)(tl - tr);
    with no slip the ground adds its lateral reaction."""
    mass, inertia, r, R = 2.0, 0.3, 0.0975, 0.165
    tau_l, tau_r = 0.7, -0.2
    plant = _diff_drive(no_slip=no_slip)
    assert plant.no_slip == no_slip
    context = plant.CreateDefaultContext()
    x = np.array([0.5, -1.0, theta, 0.3, -0.2, 0.9])
    context.SetContinuousState(x)
    plant.get_wheel_torques_input_port().FixValue(context, [tau_l, tau_r])
    external = np.array([0.3, -0.2])
    plant.get_external_force_input_port().FixValue(context, external)
    force = np.array([np.cos(theta), np.sin(theta)]) * (tau_l + tau_r) / r
    torque = R / r * (tau_l - tau_r)
    ground = drives.no_slip_force(mass, theta, x[3:5], x[5]) if no_slip else 0.0
    np.testing.assert_allclose(
        plant.EvalTimeDerivatives(context).CopyToVector(),
        np.concatenate(
            [x[3:6], (force + external + ground) / mass, [torque / inertia]]
        ),
        atol=ATOL,
    )
    np.testing.assert_allclose(
        plant.get_applied_wrench_output_port().Eval(context),
        [*force, torque],
        atol=ATOL,
    )


@pytest.mark.parametrize("no_slip", [False, True])
def test_differential_drive_plant_turning_under_constant_wheel_torques(no_slip):
    """Unequal wheel torques from rest: with no slip the robot rolls along
    its heading at the speed the wheels' force gives (v' = F / m), and the
    ground removes a sideways start velocity; without it the robot slides."""
    mass, r = 2.0, 0.0975
    tau_l, tau_r = 0.2, 0.0
    plant = _diff_drive(no_slip=no_slip)
    simulator = Simulator(plant)
    context = simulator.get_mutable_context()
    context.SetContinuousState([0.0, 0.0, 0.0, 0.0, 0.05, 0.0])  # sideways
    plant.get_wheel_torques_input_port().FixValue(context, [tau_l, tau_r])
    plant.get_external_force_input_port().FixValue(context, [0.0, 0.0])
    simulator.get_mutable_integrator().set_target_accuracy(1e-10)
    simulator.AdvanceTo(1.0)
    x = context.get_continuous_state_vector().CopyToVector()
    theta = x[2]
    assert theta > 0.5  # it has turned
    lateral = -np.sin(theta) * x[3] + np.cos(theta) * x[4]
    speed = np.cos(theta) * x[3] + np.sin(theta) * x[4]
    if no_slip:
        assert abs(lateral) == pytest.approx(0.05 * np.exp(-10.0), rel=1e-4)
        assert speed == pytest.approx((tau_l + tau_r) / r / mass * 1.0, rel=1e-6)
    else:
        # The velocity keeps its old direction: it now has a sideways part.
        assert abs(lateral) > 0.1


def test_wheel_torque_map_ports():
    wheels = WheelTorqueMap(wheel_radius=0.0975, half_wheel_base=0.165)
    _assert_ports(
        wheels,
        {"force": 2, "heading_torque": 1, "state": layout.STATE_SIZE},
        {"wheel_torques": 2},
    )
    _assert_accessor(wheels.get_wheel_torques_output_port(), "wheel_torques")


def test_wheel_torque_map_input_accessors():
    wheels = WheelTorqueMap(wheel_radius=0.0975, half_wheel_base=0.165)
    _assert_accessor(wheels.get_force_input_port(), "force")
    _assert_accessor(wheels.get_heading_torque_input_port(), "heading_torque")
    _assert_accessor(wheels.get_state_input_port(), "state")


@pytest.mark.parametrize("theta", [0.2, 1.3, -2.9, -1.7])
def test_wheel_torque_map_matches_the_law_and_inverts_the_plant(theta):
    """Output = drives.wheel_torques; a force along the heading goes through the
    differential-drive plant unchanged (both branches, eqs. 47 and 48)."""
    r, R = 0.0975, 0.165
    wheels = WheelTorqueMap(wheel_radius=r, half_wheel_base=R)
    context = wheels.CreateDefaultContext()
    force = 1.7 * np.array([np.cos(theta), np.sin(theta)])
    torque = -0.3
    state = np.array([0.1, 0.2, theta, 0.0, 0.0, 0.0])
    wheels.GetInputPort("force").FixValue(context, force)
    wheels.GetInputPort("heading_torque").FixValue(context, [torque])
    wheels.GetInputPort("state").FixValue(context, state)
    out = wheels.get_wheel_torques_output_port().Eval(context)
    np.testing.assert_allclose(
        out,
        drives.wheel_torques(force, torque, theta, wheel_radius=r, half_wheel_base=R),
        atol=ATOL,
    )
    plant = _diff_drive()
    plant_context = plant.CreateDefaultContext()
    plant_context.SetContinuousState(state)
    plant.get_wheel_torques_input_port().FixValue(plant_context, out)
    np.testing.assert_allclose(
        plant.get_applied_wrench_output_port().Eval(plant_context),
        [*force, torque],
        atol=ATOL,
    )


# ---------------------------------------------------------------------------
# SyncController.


# The network's hold in a sampled controller's state: nothing received yet.
HOLD0 = np.concatenate([np.zeros(12), [np.inf, np.inf]])

SYNC_INPUTS = {
    "state": layout.STATE_SIZE,
    "reference": layout.REFERENCE_SIZE,
    "neighbor_state_prev": layout.STATE_SIZE,
    "neighbor_state_next": layout.STATE_SIZE,
    "neighbor_reference_prev": layout.REFERENCE_SIZE,
    "neighbor_reference_next": layout.REFERENCE_SIZE,
    "measurement_noise": 12,
}
SYNC_OUTPUTS = {
    "force": 2,
    "integral": 2,
    "mass_estimate": 2,
    "reference_velocity": 4,
    "sync_error": 2,
}


@pytest.mark.parametrize("mode", MODES)
def test_sync_controller_ports(mode):
    sync = _sync(mode)
    _assert_ports(sync, SYNC_INPUTS, SYNC_OUTPUTS)
    _assert_accessor(sync.get_state_input_port(), "state")
    _assert_accessor(sync.get_reference_input_port(), "reference")
    _assert_accessor(sync.get_neighbor_state_prev_input_port(), "neighbor_state_prev")
    _assert_accessor(sync.get_neighbor_state_next_input_port(), "neighbor_state_next")
    _assert_accessor(
        sync.get_neighbor_reference_prev_input_port(), "neighbor_reference_prev"
    )
    _assert_accessor(
        sync.get_neighbor_reference_next_input_port(), "neighbor_reference_next"
    )
    _assert_accessor(sync.get_measurement_noise_input_port(), "measurement_noise")
    _assert_accessor(sync.get_force_output_port(), "force")
    _assert_accessor(sync.get_integral_output_port(), "integral")
    _assert_accessor(sync.get_mass_estimate_output_port(), "mass_estimate")
    _assert_accessor(sync.get_reference_velocity_output_port(), "reference_velocity")


def test_sync_controller_rejects_an_unknown_mode():
    with pytest.raises(ValueError, match=r"controller\.mode .*'discrete'"):
        _sync("discrete")


def test_sync_controller_initial_state():
    continuous = _sync("continuous").CreateDefaultContext()
    np.testing.assert_allclose(
        continuous.get_continuous_state_vector().CopyToVector(),
        [0.0, 0.0, 1.3, 1.3],
        atol=0.0,
    )
    sampled = _sync("sampled").CreateDefaultContext()
    force, w, mass, velocity, rest = (
        sampled.get_discrete_state(k).CopyToVector() for k in range(5)
    )
    np.testing.assert_array_equal(force, 0.0)
    np.testing.assert_array_equal(w, 0.0)
    np.testing.assert_array_equal(mass, [1.3, 1.3])
    np.testing.assert_array_equal(velocity, 0.0)
    # [s, M hat'], and no hold: no link drops.
    np.testing.assert_array_equal(rest, np.zeros(4))
    # With links that drop, the hold: nothing received, never.
    dropping = SyncController(
        mode="sampled",
        period=PERIOD,
        adaptation_gain=0.4,
        initial_mass_estimate=1.3,
        links_down=[(0, 1, 0.5, 1.0)],
        link_timeout=0.1,
        **SYNC_GAINS,
    )
    rest = dropping.CreateDefaultContext().get_discrete_state(4).CopyToVector()
    np.testing.assert_array_equal(rest[:16], 0.0)
    np.testing.assert_array_equal(rest[16:], [np.inf, np.inf])


@pytest.mark.parametrize("t", [0.0, 0.7])
def test_sync_controller_continuous_force_and_derivatives(t):
    refs = _references(t)
    x = _states(refs)
    sync = _sync("continuous")
    context = _sync_context(sync, "continuous", x, refs)
    terms = _expected_terms(x, refs, w=W0, mass=MASS0)
    np.testing.assert_allclose(
        sync.get_force_output_port().Eval(context), terms.force, atol=ATOL_LARGE
    )
    # Continuous state [w, M hat]; derivatives [s, M hat'].
    np.testing.assert_allclose(
        sync.EvalTimeDerivatives(context).CopyToVector(),
        np.concatenate([terms.integral_rate, terms.mass_rate]),
        atol=ATOL_LARGE,
    )
    assert np.any(terms.mass_rate != 0.0)
    np.testing.assert_allclose(
        sync.get_integral_output_port().Eval(context), W0, atol=0.0
    )
    np.testing.assert_allclose(
        sync.get_mass_estimate_output_port().Eval(context), MASS0, atol=0.0
    )
    np.testing.assert_allclose(
        sync.get_reference_velocity_output_port().Eval(context),
        np.concatenate([terms.velocity, terms.velocity_rate]),
        atol=ATOL_LARGE,
    )


def test_sync_controller_sampled_period_and_offset():
    timing = _sync("sampled").GetUniquePeriodicDiscreteUpdateAttribute()
    assert timing is not None
    assert timing.period_sec() == PERIOD
    assert timing.offset_sec() == 0.0
    assert _sync("continuous").GetUniquePeriodicDiscreteUpdateAttribute() is None


@pytest.mark.parametrize("t", [0.0, 0.7])
def test_sync_controller_sampled_updates(t):
    """[force, w, s, M hat, M hat'] with w_{k+1} = w_k + h s_k, and again."""
    refs = _references(t)
    x = _states(refs)
    sync = _sync("sampled")
    context = _sync_context(sync, "sampled", x, refs)
    # The outputs read the held sample.
    np.testing.assert_allclose(
        sync.get_force_output_port().Eval(context), FORCE0, atol=0.0
    )
    np.testing.assert_allclose(
        sync.get_reference_velocity_output_port().Eval(context), VELOCITY0, atol=0.0
    )
    np.testing.assert_allclose(
        sync.get_integral_output_port().Eval(context), W0, atol=0.0
    )
    np.testing.assert_allclose(
        sync.get_mass_estimate_output_port().Eval(context), MASS0, atol=0.0
    )

    first = sample_of(sync.EvalUniquePeriodicDiscreteUpdate(context))
    w1, mass1 = W0 + PERIOD * S0, MASS0 + PERIOD * MASS_RATE0
    terms = _expected_terms(x, refs, w=w1, mass=mass1)
    np.testing.assert_allclose(
        first[:10],
        np.concatenate([terms.force, w1, terms.integral_rate, mass1, terms.mass_rate]),
        atol=ATOL_LARGE,
    )
    assert first[10:-4].size == 0  # no drops: nothing held
    np.testing.assert_allclose(
        first[-4:],
        np.concatenate([terms.velocity, terms.velocity_rate]),
        atol=ATOL_LARGE,
    )

    set_sample(context, first)
    second = sample_of(sync.EvalUniquePeriodicDiscreteUpdate(context))
    w2 = w1 + PERIOD * terms.integral_rate
    mass2 = mass1 + PERIOD * terms.mass_rate
    terms2 = _expected_terms(x, refs, w=w2, mass=mass2)
    np.testing.assert_allclose(second[2:4], w2, atol=ATOL)
    np.testing.assert_allclose(second[6:8], mass2, atol=ATOL)
    np.testing.assert_allclose(second[0:2], terms2.force, atol=ATOL_LARGE)


@pytest.mark.parametrize("mode", MODES)
def test_sync_controller_actuator_gain_scales_only_the_force(mode):
    refs = _references(0.3)
    x = _states(refs)
    sync = _sync(mode)
    full = _sync_force(sync, mode, _sync_context(sync, mode, x, refs))
    halved_refs = _references(0.3, gain=(1.0, 0.5, 1.0))
    context = _sync_context(sync, mode, x, halved_refs)
    np.testing.assert_allclose(
        _sync_force(sync, mode, context), 0.5 * full, atol=ATOL_LARGE
    )
    w, mass = _sync_law_inputs(mode)
    terms = _expected_terms(x, refs, w=w, mass=mass)
    np.testing.assert_allclose(full, terms.force, atol=ATOL_LARGE)
    # s and M hat' are those of the commanded force.
    if mode == "continuous":
        rates = sync.EvalTimeDerivatives(context).CopyToVector()
        np.testing.assert_allclose(rates[0:2], terms.integral_rate, atol=ATOL)
        np.testing.assert_allclose(rates[2:4], terms.mass_rate, atol=ATOL_LARGE)


@pytest.mark.parametrize("mode", MODES)
def test_sync_controller_virtual_neighbour_contributes_no_coupled_error(mode):
    """A neighbour whose reference says inactive has c e = 0 (Remark 3)."""
    refs = _references(0.3, active=(1.0, 1.0, 0.0), gain=(1.0, 1.0, 0.0))
    x = _states(refs)
    sync = _sync(mode)
    force = _sync_force(sync, mode, _sync_context(sync, mode, x, refs))
    w, mass = _sync_law_inputs(mode)
    expected = _expected_terms(x, refs, w=w, mass=mass).force
    np.testing.assert_allclose(force, expected, atol=ATOL_LARGE)
    # The same as the law with z_next = 0 written out...
    zeroed = x.copy()
    zeroed[2, layout.POSITION] = refs[2, layout.Q_DESIRED]
    zeroed[2, layout.VELOCITY] = refs[2, layout.V_DESIRED]
    active = _references(0.3)
    np.testing.assert_allclose(
        force,
        _expected_terms(zeroed, active, w=w, mass=mass).force,
        atol=ATOL_LARGE,
    )
    # ... so the virtual neighbour's state does not matter.
    moved = x.copy()
    moved[2] += [0.5, -0.3, 1.0, 0.2, 0.4, -0.1]
    np.testing.assert_allclose(
        _sync_force(sync, mode, _sync_context(sync, mode, moved, refs)),
        force,
        atol=ATOL_LARGE,
    )


@pytest.mark.parametrize("mode", MODES)
def test_sync_controller_abandoned_robot_has_zero_own_error(mode):
    refs = _references(0.3, active=(1.0, 0.0, 1.0), gain=(1.0, 0.0, 1.0))
    x = _states(refs)
    sync = _sync(mode)
    force = _sync_force(sync, mode, _sync_context(sync, mode, x, refs))
    np.testing.assert_allclose(force, 0.0, atol=0.0)  # gain 0
    if mode == "continuous":
        context = _sync_context(sync, mode, x, refs)
        w, mass = _sync_law_inputs(mode)
        terms = _expected_terms(x, refs, w=w, mass=mass)
        np.testing.assert_allclose(
            sync.EvalTimeDerivatives(context).CopyToVector()[0:2],
            terms.integral_rate,
            atol=ATOL,
        )


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("cut", ["next", "prev"])
def test_sync_controller_cut_link_ignores_that_neighbour(mode, cut):
    """link_next = 0 (link_prev = 0): robot i+1's (i-1's) state is unused."""
    links = dict(link_next=0.0) if cut == "next" else dict(link_prev=0.0)
    refs = _references(0.3)
    x = _states(refs)
    sync = _sync(mode, **links)
    force = _sync_force(sync, mode, _sync_context(sync, mode, x, refs))
    w, mass = _sync_law_inputs(mode)
    np.testing.assert_allclose(
        force, _expected_terms(x, refs, w=w, mass=mass, **links).force, atol=ATOL_LARGE
    )
    moved = x.copy()
    moved[2 if cut == "next" else 0] += [0.5, -0.3, 1.0, 0.2, 0.4, -0.1]
    np.testing.assert_allclose(
        _sync_force(sync, mode, _sync_context(sync, mode, moved, refs)),
        force,
        atol=ATOL_LARGE,
    )
    # The other neighbour still matters.
    moved = x.copy()
    moved[0 if cut == "next" else 2] += [0.5, -0.3, 1.0, 0.2, 0.4, -0.1]
    other = _sync_force(sync, mode, _sync_context(sync, mode, moved, refs))
    assert np.max(np.abs(other - force)) > 1.0


def test_sync_controller_continuous_simulation_integrates_s():
    """Fixed inputs and no adaptation: w(t) = w0 + s t, M hat constant."""
    refs = _references(0.3)
    x = _states(refs)
    sync = _sync("continuous", adaptation_gain=0.0)
    simulator = Simulator(sync)
    context = simulator.get_mutable_context()
    _fix_sync_inputs(sync, context, x, refs)
    context.SetContinuousState(np.concatenate([W0, MASS0]))
    s = sync.EvalTimeDerivatives(context).CopyToVector()[0:2]
    simulator.AdvanceTo(0.05)
    np.testing.assert_allclose(
        sync.get_integral_output_port().Eval(context), W0 + 0.05 * s, atol=1e-10
    )
    np.testing.assert_allclose(
        sync.get_mass_estimate_output_port().Eval(context), MASS0, atol=0.0
    )


def test_sync_controller_sampled_simulation_holds_and_integrates():
    """Updates at t = 0, h, 2h from the default state give w = 0, h s, 2 h s
    (s is constant under fixed inputs); the last force is held after 2h."""
    refs = _references(0.3)
    x = _states(refs)
    sync = _sync("sampled", adaptation_gain=0.0)
    simulator = Simulator(sync)
    context = simulator.get_mutable_context()
    _fix_sync_inputs(sync, context, x, refs)
    simulator.AdvanceTo(2.5 * PERIOD)
    s = _expected_terms(x, refs, w=W0, mass=MASS0).integral_rate
    np.testing.assert_allclose(
        sync.get_integral_output_port().Eval(context), 2 * PERIOD * s, atol=ATOL
    )
    terms = _expected_terms(x, refs, w=2 * PERIOD * s, mass=[1.3, 1.3])
    np.testing.assert_allclose(
        sync.get_force_output_port().Eval(context), terms.force, atol=ATOL_LARGE
    )


# ---------------------------------------------------------------------------
# HeadingController.


def _heading(mode):
    return HeadingController(mode=mode, period=PERIOD, **HEADING_GAINS)


def _heading_torque(system, mode, context):
    if mode == "continuous":
        return system.get_heading_torque_output_port().Eval(context)[0]
    update = system.EvalUniquePeriodicDiscreteUpdate(context).get_vector()
    return update.CopyToVector()[0]


def _heading_context(system, x, ref, force, mass):
    context = system.CreateDefaultContext()
    system.get_state_input_port().FixValue(context, x)
    system.get_reference_input_port().FixValue(context, ref)
    system.get_force_input_port().FixValue(context, force)
    system.get_mass_estimate_input_port().FixValue(context, mass)
    system.get_reference_velocity_input_port().FixValue(context, np.zeros(4))
    system.get_measurement_noise_input_port().FixValue(context, np.zeros(12))
    return context


def _expected_heading(x, ref, acceleration):
    return ref[layout.ACTUATOR_GAIN] * steering.heading_law(
        e=ref[layout.Q_DESIRED] - x[layout.POSITION],
        e_dot=ref[layout.V_DESIRED] - x[layout.VELOCITY],
        e_ddot=ref[layout.A_DESIRED] - np.asarray(acceleration),
        theta=x[layout.HEADING],
        omega=x[layout.HEADING_RATE],
        inertia=HEADING_GAINS["rotational_inertia_estimate"],
        k_p=HEADING_GAINS["k_p"],
        k_v=HEADING_GAINS["k_v"],
        deadband=HEADING_GAINS["deadband"],
    )


@pytest.mark.parametrize("mode", MODES)
def test_heading_controller_ports(mode):
    heading = _heading(mode)
    _assert_ports(
        heading,
        {
            "state": layout.STATE_SIZE,
            "reference": layout.REFERENCE_SIZE,
            "force": 2,
            "mass_estimate": 2,
            "reference_velocity": 4,
            "measurement_noise": 12,
        },
        {"heading_torque": 1},
    )
    _assert_accessor(heading.get_measurement_noise_input_port(), "measurement_noise")
    _assert_accessor(heading.get_state_input_port(), "state")
    _assert_accessor(heading.get_reference_input_port(), "reference")
    _assert_accessor(heading.get_force_input_port(), "force")
    _assert_accessor(heading.get_mass_estimate_input_port(), "mass_estimate")
    _assert_accessor(heading.get_reference_velocity_input_port(), "reference_velocity")
    _assert_accessor(heading.get_heading_torque_output_port(), "heading_torque")


def test_heading_controller_rejects_an_unknown_mode():
    with pytest.raises(ValueError, match=r"controller\.mode .*'hybrid'"):
        HeadingController(mode="hybrid", period=PERIOD, **HEADING_GAINS)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("gain", [1.0, 0.5])
@pytest.mark.parametrize("robot", [0, 1, 2])
def test_heading_controller_torque_matches_the_law(mode, gain, robot):
    refs = _references(0.7, gain=(gain,) * 3)
    x = _states(refs)[robot]
    force, mass = np.array([2.0, -1.5]), np.array([1.2, 0.8])
    heading = _heading(mode)
    context = _heading_context(heading, x, refs[robot], force, mass)
    torque = _heading_torque(heading, mode, context)
    np.testing.assert_allclose(
        torque, _expected_heading(x, refs[robot], force / mass), atol=ATOL_LARGE
    )
    if gain != 1.0:
        full = _expected_heading(x, _references(0.7)[robot], force / mass)
        np.testing.assert_allclose(torque, gain * full, atol=ATOL_LARGE)


@pytest.mark.parametrize("mode", MODES)
def test_heading_controller_zero_mass_estimate_means_zero_acceleration(mode):
    refs = _references(0.7)
    x = _states(refs)[1]
    force = np.array([2.0, -1.5])
    heading = _heading(mode)
    with np.errstate(all="raise"):
        zero = _heading_torque(
            heading, mode, _heading_context(heading, x, refs[1], force, [0.0, 0.0])
        )
        half = _heading_torque(
            heading, mode, _heading_context(heading, x, refs[1], force, [0.0, 0.8])
        )
    assert np.isfinite(zero) and np.isfinite(half)
    np.testing.assert_allclose(zero, _expected_heading(x, refs[1], [0.0, 0.0]), atol=0)
    np.testing.assert_allclose(
        half, _expected_heading(x, refs[1], [0.0, -1.5 / 0.8]), atol=ATOL
    )


@pytest.mark.parametrize("mode", MODES)
def test_heading_controller_closed_forms(mode):
    """Hand closed forms of eq. 23: in the dead band only omega is damped;
    with e = [1, 0] and e' = 0, theta^d = 0 and theta^d'' = e''_y."""
    inertia, k_p, k_v = (
        HEADING_GAINS[k] for k in ("rotational_inertia_estimate", "k_p", "k_v")
    )
    heading = _heading(mode)
    ref = _references(0.0)[0]
    theta, omega = 0.4, -0.6
    x = np.zeros(layout.STATE_SIZE)
    x[layout.POSITION] = ref[layout.Q_DESIRED] - [1e-4, 0.0]  # inside 1e-3 m
    x[layout.VELOCITY] = ref[layout.V_DESIRED] + [0.3, 0.1]
    x[layout.HEADING], x[layout.HEADING_RATE] = theta, omega
    context = _heading_context(heading, x, ref, [0.0, 0.0], [1.0, 1.0])
    np.testing.assert_allclose(
        _heading_torque(heading, mode, context), -inertia * k_v * omega, atol=ATOL
    )
    x[layout.POSITION] = ref[layout.Q_DESIRED] - [1.0, 0.0]
    x[layout.VELOCITY] = ref[layout.V_DESIRED]
    force = np.array([0.5, -2.0])
    context = _heading_context(heading, x, ref, force, [1.0, 2.0])
    e_ddot_y = ref[layout.A_DESIRED][1] - force[1] / 2.0
    np.testing.assert_allclose(
        _heading_torque(heading, mode, context),
        inertia * (e_ddot_y - k_v * omega - k_p * theta),
        atol=ATOL,
    )


@pytest.mark.parametrize("mode", MODES)
def test_heading_controller_velocity_target_faces_the_reference_velocity(mode):
    refs = _references(0.7)
    x = _states(refs)[1]
    velocity = np.array([0.0, -2.0, 0.3, 0.1])
    heading = HeadingController(
        mode=mode,
        period=PERIOD,
        target="velocity",
        velocity_deadband=0.05,
        **HEADING_GAINS,
    )
    context = _heading_context(heading, x, refs[1], [1.0, 2.0], [1.0, 1.0])
    heading.get_reference_velocity_input_port().FixValue(context, velocity)
    expected = steering.velocity_heading_law(
        velocity=velocity[0:2],
        velocity_rate=velocity[2:4],
        theta=x[layout.HEADING],
        omega=x[layout.HEADING_RATE],
        inertia=HEADING_GAINS["rotational_inertia_estimate"],
        k_p=HEADING_GAINS["k_p"],
        k_v=HEADING_GAINS["k_v"],
        deadband=0.05,
    )
    torque = _heading_torque(heading, mode, context)
    np.testing.assert_allclose(torque, expected, atol=ATOL)
    # Not the goal: the position error does not enter.
    x[layout.POSITION] += [0.3, -0.2]
    heading.get_state_input_port().FixValue(context, x)
    np.testing.assert_allclose(
        _heading_torque(heading, mode, context), expected, atol=ATOL
    )


def test_heading_controller_rejects_an_unknown_target():
    with pytest.raises(ValueError, match=r"controller\.heading_target .*'north'"):
        HeadingController(
            mode="sampled", period=PERIOD, target="north", **HEADING_GAINS
        )


def test_heading_controller_sampled_holds_the_torque():
    refs = _references(0.7)
    x = _states(refs)[1]
    force, mass = np.array([2.0, -1.5]), np.array([1.2, 0.8])
    heading = _heading("sampled")
    timing = heading.GetUniquePeriodicDiscreteUpdateAttribute()
    assert (timing.period_sec(), timing.offset_sec()) == (PERIOD, 0.0)
    simulator = Simulator(heading)
    context = simulator.get_mutable_context()
    for port, value in (
        (heading.get_state_input_port(), x),
        (heading.get_reference_input_port(), refs[1]),
        (heading.get_force_input_port(), force),
        (heading.get_mass_estimate_input_port(), mass),
        (heading.get_measurement_noise_input_port(), np.zeros(12)),
    ):
        port.FixValue(context, value)
    assert heading.get_heading_torque_output_port().Eval(context)[0] == 0.0
    simulator.AdvanceTo(0.5 * PERIOD)
    np.testing.assert_allclose(
        heading.get_heading_torque_output_port().Eval(context)[0],
        _expected_heading(x, refs[1], force / mass),
        atol=ATOL_LARGE,
    )


# ---------------------------------------------------------------------------
# FormationPlanner.


def _planner(**kwargs):
    return FormationPlanner(formation=_formation(), **kwargs)


def test_formation_planner_ports():
    planner = _planner()
    _assert_ports(
        planner,
        {},
        {
            **{f"reference_{i}": layout.REFERENCE_SIZE for i in range(3)},
            "fleet_reference": 3 * layout.REFERENCE_SIZE,
        },
    )
    for i in range(3):
        _assert_accessor(planner.get_reference_output_port(i), f"reference_{i}")
    _assert_accessor(planner.get_fleet_reference_output_port(), "fleet_reference")


@pytest.mark.parametrize("t", [0.0, 0.35, 2.0])
def test_formation_planner_references(t):
    planner = _planner()
    context = planner.CreateDefaultContext()
    context.SetTime(t)
    vectors = _formation().reference(t).to_vectors()
    for i in range(3):
        np.testing.assert_allclose(
            planner.get_reference_output_port(i).Eval(context),
            np.concatenate([vectors[i], [1.0, 1.0]]),
            atol=ATOL,
        )
    np.testing.assert_allclose(planner.fleet_reference(t), _references(t), atol=ATOL)


def test_each_context_keeps_its_own_memo_of_the_references():
    from drake_formation.systems.planner import REFERENCE_BLOCK

    h = 0.005
    planner = _planner(sample_period=h)
    first, second = planner.CreateDefaultContext(), planner.CreateDefaultContext()
    late = (2 * REFERENCE_BLOCK + 7) * h
    for context, t in ((first, 0.1), (second, late), (first, 0.1 + h)):
        context.SetTime(t)
        np.testing.assert_array_equal(
            planner.get_fleet_reference_output_port().Eval(context),
            planner.references(t).ravel(),
        )
    assert planner._memo.Eval(first).block == 0
    assert planner._memo.Eval(second).block == 2
    # Between samples: remembered per Context too.
    planner.fleet_reference(0.1234, first)
    assert 0.1234 in planner._memo.Eval(first).recent
    assert 0.1234 not in planner._memo.Eval(second).recent


def test_formation_planner_faults_and_abandonment_take_effect_at_their_time():
    faults = [Fault(1, 0.8, 0.25), Fault(1, 0.5, 0.4), Fault(0, 0.5, 0.9)]
    abandon = [Abandonment(2, 1.0)]
    planner = _planner(faults=faults, abandon=abandon)
    context = planner.CreateDefaultContext()
    expected = {
        0.0: ([1, 1, 1], [1.0, 1.0, 1.0]),
        0.5 - 1e-6: ([1, 1, 1], [1.0, 1.0, 1.0]),
        0.5: ([1, 1, 1], [0.9, 0.4, 1.0]),
        0.8: ([1, 1, 1], [0.9, 0.25, 1.0]),  # the latest fault begun wins
        1.0 - 1e-6: ([1, 1, 1], [0.9, 0.25, 1.0]),
        1.0: ([1, 1, 0], [0.9, 0.25, 0.0]),
        3.0: ([1, 1, 0], [0.9, 0.25, 0.0]),
    }
    # The same context at increasing times: the cached fleet follows time.
    for t, (active, gain) in expected.items():
        got_active, got_gain = fleet_status(t, 3, faults, abandon)
        np.testing.assert_allclose(got_active, active, atol=0.0)
        np.testing.assert_allclose(got_gain, gain, atol=0.0)
        context.SetTime(t)
        vectors = _formation().reference(t).to_vectors()
        for i in range(3):
            np.testing.assert_allclose(
                planner.get_reference_output_port(i).Eval(context),
                np.concatenate([vectors[i], [active[i], gain[i]]]),
                atol=ATOL,
            )


def test_formation_planner_abandoned_robot_overrides_its_fault():
    faults = [Fault(2, 1.5, 0.5)]
    abandon = [Abandonment(2, 1.0)]
    active, gain = fleet_status(2.0, 3, faults, abandon)
    np.testing.assert_allclose(active, [1.0, 1.0, 0.0], atol=0.0)
    np.testing.assert_allclose(gain, [1.0, 1.0, 0.0], atol=0.0)


def test_formation_planner_feeds_a_sync_controller():
    """Planner -> SyncController through a Diagram equals the law."""
    builder = DiagramBuilder()
    planner = builder.AddNamedSystem("planner", _planner())
    sync = builder.AddNamedSystem("sync_controller", _sync("continuous"))
    builder.Connect(
        planner.get_reference_output_port(1), sync.get_reference_input_port()
    )
    builder.Connect(
        planner.get_reference_output_port(0),
        sync.get_neighbor_reference_prev_input_port(),
    )
    builder.Connect(
        planner.get_reference_output_port(2),
        sync.get_neighbor_reference_next_input_port(),
    )
    for name in ("state", "neighbor_state_prev", "neighbor_state_next"):
        builder.ExportInput(sync.GetInputPort(name), name)
    builder.ExportOutput(sync.get_force_output_port(), "force")
    diagram = builder.Build()
    t = 0.7
    refs = _references(t)
    x = _states(refs)
    context = diagram.CreateDefaultContext()
    context.SetTime(t)
    diagram.GetInputPort("state").FixValue(context, x[1])
    diagram.GetInputPort("neighbor_state_prev").FixValue(context, x[0])
    diagram.GetInputPort("neighbor_state_next").FixValue(context, x[2])
    sync.get_measurement_noise_input_port().FixValue(
        sync.GetMyMutableContextFromRoot(context), np.zeros(12)
    )
    sync.GetMyMutableContextFromRoot(context).SetContinuousState(
        np.concatenate([W0, MASS0])
    )
    np.testing.assert_allclose(
        diagram.GetOutputPort("force").Eval(context),
        _expected_terms(x, refs, w=W0, mass=MASS0).force,
        atol=ATOL_LARGE,
    )


# ---------------------------------------------------------------------------
# Bad parameters.


@pytest.mark.parametrize("period", [0.0, -0.005])
@pytest.mark.parametrize("make", ["sync", "heading"])
def test_sampled_controllers_reject_a_nonpositive_period(make, period):
    with pytest.raises(ValueError, match="period"):
        if make == "sync":
            SyncController(
                mode="sampled",
                period=period,
                adaptation_gain=0.0,
                initial_mass_estimate=1.0,
                **SYNC_GAINS,
            )
        else:
            HeadingController(mode="sampled", period=period, **HEADING_GAINS)


@pytest.mark.parametrize("field", ["mass", "rotational_inertia"])
def test_plants_reject_a_nonpositive_mass_or_inertia(field):
    values = dict(mass=1.0, rotational_inertia=0.1)
    values[field] = 0.0
    with pytest.raises(ValueError, match=field):
        PointMassPlant(**values)


def test_vector_helpers_of_the_fleet_systems():
    from drake_formation.systems import _common

    a = np.arange(12.0)
    assert _common.same_vector(a, a.view()) and _common.same_vector(a[:], a)
    assert not _common.same_vector(a, a.copy())
    assert not _common.same_vector(a[:6], a) and not _common.same_vector(a[::2], a[:6])
    x = np.arange(24.0).reshape(4, 6)
    b = np.arange(12.0).reshape(4, 3) + 100.0
    joined = np.concatenate([x[:, 3:6], b], axis=1)
    for other in (b, np.asfortranarray(b), b.astype(object)):
        np.testing.assert_array_equal(_common.side_by_side(x[:, 3:6], other), joined)
    fields = _common.Fleet.copied_fields(x.ravel(), 6)
    assert fields.flags.c_contiguous
    np.testing.assert_array_equal(fields, _common.Fleet.fields(x.ravel(), 6))


def test_template_instantiation_leaves_pydrake_as_it_was():
    import sys

    from pydrake.common import cpp_template

    from drake_formation.systems import _common

    original = cpp_template._get_module_from_stack
    with _common._frames_for_modules():
        assert cpp_template._get_module_from_stack is not original
    assert cpp_template._get_module_from_stack is original
    # The module pydrake finds from the frame is the one inspect.stack() gives.
    assert (
        SyncController.ToScalarType._scope
        is sys.modules["pydrake.systems.scalar_conversion"]
    )
