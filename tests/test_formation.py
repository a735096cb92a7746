import numpy as np
import pytest

from drake_formation.model import jet
from drake_formation.model.formation import (
    FormationError,
    Reference,
    SuperellipseFormation,
)
from drake_formation.model.schedules import Schedule


def _paper_formation(coupling="inverse_shape", n=20):
    phases = [Schedule(np.radians(360 * (i + 0.5) / n)) for i in range(n)]
    return SuperellipseFormation(
        a=Schedule(2.0),
        b=Schedule(1.0),
        m=Schedule(1.0, 0.125, "exponential"),
        phases=phases,
        coupling=coupling,
    )


def _moving_formation(coupling):
    """Every parameter time-varying, angles kept off the axes."""
    phases = [
        Schedule(np.radians(d0), np.radians(d1), "rational", 0.7)
        for d0, d1 in ((20, 70), (100, 160), (200, 250), (290, 340))
    ]
    return SuperellipseFormation(
        a=Schedule(3.0, 5.0, "rational"),
        b=Schedule(1.0, 3.0, "exponential", 0.5),
        m=Schedule(1.0, 0.4, "exponential"),
        phases=phases,
        center_x=Schedule(0.0, 1.0, "exponential"),
        center_y=Schedule(0.5, -1.0, "rational", 2.0),
        coupling=coupling,
    )


def test_signed_power_matches_closed_form():
    x = jet.Jet(np.array([-0.5, 0.3]))
    p = jet.signed_power(x, jet.Jet(0.125))
    np.testing.assert_allclose(p.v, [-(0.5**0.125), 0.3**0.125])


def test_jet_chain_rule_on_a_composite():
    t = 0.7
    x = jet.Jet(np.sin(t), np.cos(t), -np.sin(t))  # x = sin t
    y = jet.sqrt(x * x + 1.0) / (x + 2.0)

    def f(s):
        return np.sqrt(np.sin(s) ** 2 + 1) / (np.sin(s) + 2)

    h = 1e-4
    np.testing.assert_allclose(y.v, f(t))
    np.testing.assert_allclose(y.d1, (f(t + h) - f(t - h)) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(y.d2, (f(t + h) - 2 * f(t) + f(t - h)) / h**2, atol=1e-6)


def test_desired_positions_lie_on_the_superellipse():
    formation = _paper_formation()
    for t in (0.0, 1.0, 5.0):
        q = formation.reference(t).q_desired
        m = 1.0 + (0.125 - 1.0) * (1 - np.exp(-t))
        lhs = np.abs(q[:, 0] / 2.0) ** (2 / m) + np.abs(q[:, 1] / 1.0) ** (2 / m)
        np.testing.assert_allclose(lhs, 1.0, rtol=1e-10)


@pytest.mark.parametrize("coupling", ["inverse_shape", "curve_frame"])
def test_time_derivatives_match_finite_differences(coupling):
    formation = _moving_formation(coupling)
    h = 1e-5
    for t in (0.1, 0.9, 2.5):
        r, rp, rm = (formation.reference(s) for s in (t, t + h, t - h))
        for value, rate, accel in (
            ("q_desired", "v_desired", "a_desired"),
            ("c", "c_dot", "c_ddot"),
        ):
            if value == "q_desired":
                d1, d2 = getattr(r, rate), getattr(r, accel)
                fd1 = (getattr(rp, value) - getattr(rm, value)) / (2 * h)
                fd2 = (getattr(rp, rate) - getattr(rm, rate)) / (2 * h)
            else:
                d1, d2 = r.c_dot, r.c_ddot
                fd1 = (rp.c - rm.c) / (2 * h)
                fd2 = (rp.c_dot - rm.c_dot) / (2 * h)
            np.testing.assert_allclose(d1, fd1, atol=1e-6, err_msg=value)
            np.testing.assert_allclose(d2, fd2, atol=1e-5, err_msg=value)


def test_inverse_shape_coupling_synchronizes_the_desired_positions():
    # Eq. 4: c_i q_i^d is the same [a, b] for every robot.
    r = _paper_formation().reference(1.3)
    cq = np.einsum("nij,nj->ni", r.c, r.q_desired)
    np.testing.assert_allclose(cq, np.tile([2.0, 1.0], (20, 1)), rtol=1e-12)


def test_curve_frame_is_orthonormal_tangent_and_outward_normal():
    formation = _moving_formation("curve_frame")
    h = 1e-6
    r = formation.reference(0.8)
    np.testing.assert_allclose(
        np.einsum("nij,nkj->nik", r.c, r.c), np.tile(np.eye(2), (4, 1, 1)), atol=1e-12
    )
    # The tangent row is parallel to d q^d / d phi (angles frozen at t).
    phases = [Schedule(p.evaluate(0.8)[0] + h) for p in formation.phases]
    moved = SuperellipseFormation(
        a=Schedule(formation.a.evaluate(0.8)[0]),
        b=Schedule(formation.b.evaluate(0.8)[0]),
        m=Schedule(formation.m.evaluate(0.8)[0]),
        phases=phases,
        center_x=Schedule(formation.center_x.evaluate(0.8)[0]),
        center_y=Schedule(formation.center_y.evaluate(0.8)[0]),
    )
    tangent = moved.reference(0.0).q_desired - r.q_desired
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    np.testing.assert_allclose(r.c[:, 0, :], tangent, atol=1e-5)
    centre = np.array(
        [formation.center_x.evaluate(0.8)[0], formation.center_y.evaluate(0.8)[0]]
    )
    outward = np.einsum("ni,ni->n", r.c[:, 1, :], r.q_desired - centre)
    assert np.all(outward > 0)


def test_curve_frame_is_regular_on_the_axes():
    phases = [Schedule(np.radians(d)) for d in (0.0, 90.0, 180.0, 270.0)]
    formation = SuperellipseFormation(
        a=Schedule(2.0),
        b=Schedule(1.0),
        m=Schedule(1.0, 0.125, "exponential"),
        phases=phases,
        coupling="curve_frame",
    )
    formation.check(np.linspace(0, 10, 101), axis_tolerance_deg=1.0)
    r = formation.reference(3.0)
    assert np.all(np.isfinite(r.c)) and np.all(np.isfinite(r.c_ddot))
    np.testing.assert_allclose(np.abs(np.linalg.det(r.c)), 1.0)


def test_inverse_shape_on_an_axis_is_refused_with_robot_time_and_angle():
    phases = [Schedule(np.radians(d)) for d in (30.0, 150.0, 270.0)]
    formation = SuperellipseFormation(
        a=Schedule(1.0), b=Schedule(1.0), m=Schedule(1.0), phases=phases
    )
    with pytest.raises(
        FormationError,
        match=r"robot 2 is at 270 deg at t = 0 s.*"
        r"curve_frame",
    ):
        formation.check([0.0, 1.0], axis_tolerance_deg=1.0)


def test_inverse_shape_refused_when_a_moving_angle_reaches_an_axis():
    phases = [Schedule(np.radians(30.0), np.radians(150.0), "rational")] * 3
    formation = SuperellipseFormation(
        a=Schedule(1.0), b=Schedule(1.0), m=Schedule(1.0), phases=phases
    )
    with pytest.raises(FormationError, match=r"robot 0 .*t = (1\.[0-9]+|0\.9[0-9]*) s"):
        formation.check(np.linspace(0, 10, 1001), axis_tolerance_deg=1.0)


def test_moving_angle_across_an_axis_with_m_below_one_is_refused():
    phases = [Schedule(np.radians(30.0), np.radians(150.0), "rational")]
    formation = SuperellipseFormation(
        a=Schedule(1.0),
        b=Schedule(1.0),
        m=Schedule(0.5),
        phases=phases,
        coupling="curve_frame",
    )
    with pytest.raises(FormationError, match="crosses an axis"):
        formation.check(np.linspace(0, 10, 1001), axis_tolerance_deg=1.0)


def test_reference_vector_round_trip():
    r = _moving_formation("curve_frame").reference(0.4)
    back = Reference.from_vectors(r.to_vectors())
    for name in ("q_desired", "v_desired", "a_desired", "c", "c_dot", "c_ddot"):
        np.testing.assert_array_equal(getattr(back, name), getattr(r, name))
