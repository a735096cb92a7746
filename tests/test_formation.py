import numpy as np
import pytest

from drake_formation.model import jet
from drake_formation.model.formation import (
    COUPLINGS,
    REFERENCE_SIZE,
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


# ---------------------------------------------------------------------------
# The vectorized evaluation against the plain jet algebra, and its paths.


def _jet_reference(formation, t):
    """The formation at time(s) t by the Jet operators, one schedule at a
    time (the algorithm of eqs. 34-37 and of the curve frame, written out)."""
    t = np.asarray(t, dtype=float)
    column = t[..., None]
    a, b, m, cx, cy = (
        jet.Jet(*s.evaluate(column))
        for s in (
            formation.a,
            formation.b,
            formation.m,
            formation.center_x,
            formation.center_y,
        )
    )
    phi = jet.Jet(*np.stack([p.evaluate(t) for p in formation.phases], axis=-1))
    cos_phi, sin_phi = jet.cos(phi), jet.sin(phi)
    ax, ay = jet.signed_power(cos_phi, m), jet.signed_power(sin_phi, m)
    q = [a * ax + cx, b * ay + cy]
    zero = jet.Jet(np.zeros(phi.v.shape))
    if formation.coupling == "inverse_shape":
        c = [ax.reciprocal(), zero, zero, ay.reciprocal()]
    else:
        tx = -1.0 * a * jet.signed_power(sin_phi, 2.0 - m)
        ty = b * jet.signed_power(cos_phi, 2.0 - m)
        norm = jet.sqrt(tx * tx + ty * ty)
        tx, ty = tx / norm, ty / norm
        c = [tx, ty, ty, -1.0 * tx]
    shape = phi.v.shape

    def parts(entries, k):
        return np.stack(
            [np.broadcast_to(getattr(x, ("v", "d1", "d2")[k]), shape) for x in entries],
            axis=-1,
        )

    return Reference(
        *(parts(q, k) for k in range(3)),
        *(parts(c, k).reshape((*shape, 2, 2)) for k in range(3)),
    )


def _variants():
    """Formations whose parameters move in every combination the evaluation
    distinguishes (angles, exponent, radii, centre each fixed or moving)."""
    r = np.radians
    moving = {
        "a": Schedule(3.0, 5.0, "rational"),
        "b": Schedule(1.0, 3.0, "exponential", 0.5),
        "m": Schedule(1.0, 0.4, "exponential"),
        "center_x": Schedule(0.0, 1.0, "exponential"),
        "center_y": Schedule(0.5, -1.0, "rational", 2.0),
    }
    fixed = {"a": Schedule(3.0), "b": Schedule(1.5), "m": Schedule(0.7)}
    moving_phases = [
        Schedule(r(20), r(70), "rational", 0.7),
        Schedule(r(100), r(160), "exponential", 2.0),
        Schedule(r(200)),
        Schedule(r(290), r(340), "rational", 0.3),
    ]
    fixed_phases = [Schedule(r(d)) for d in (20, 100, 200, 290)]
    for coupling in COUPLINGS:
        for phases in (moving_phases, fixed_phases):
            for moves in ((), ("m",), ("a",), ("center_y",), tuple(moving)):
                kwargs = {
                    name: moving[name] if name in moves else fixed.get(name)
                    for name in moving
                }
                yield SuperellipseFormation(phases=phases, coupling=coupling, **kwargs)


FIELDS = ("q_desired", "v_desired", "a_desired", "c", "c_dot", "c_ddot")


def test_reference_equals_the_jet_algebra_bit_for_bit():
    times = np.array([0.0, 0.013, 0.4, 1.7, 6.0])
    for formation in _variants():
        for t in (*times, times):
            got, want = formation.reference(t), _jet_reference(formation, t)
            for name in FIELDS:
                np.testing.assert_array_equal(
                    getattr(got, name), getattr(want, name), err_msg=name
                )


def test_scalar_and_array_times_agree_bit_for_bit():
    times = np.linspace(0.0, 3.0, 7)
    for formation in _variants():
        together = formation.reference_vectors(times)
        assert together.shape == (7, 4, REFERENCE_SIZE)
        for k, t in enumerate(times):
            np.testing.assert_array_equal(formation.reference_vectors(t), together[k])
            np.testing.assert_array_equal(
                formation.reference_vectors(float(t)), together[k]
            )
        grid = formation.reference_vectors(times[:6].reshape(2, 3))
        np.testing.assert_array_equal(grid.reshape(6, 4, -1), together[:6])
        assert formation.reference_vectors(np.zeros(0)).shape == (0, 4, 18)


def test_reference_vectors_layout_and_extra_columns():
    formation = _moving_formation("curve_frame")
    x = formation.reference_vectors(0.6, extra=2)
    assert x.shape == (4, REFERENCE_SIZE + 2)
    np.testing.assert_array_equal(x[:, REFERENCE_SIZE:], 0.0)
    np.testing.assert_array_equal(
        x[:, :REFERENCE_SIZE], formation.reference(0.6).to_vectors()
    )


@pytest.mark.parametrize("index", range(20))
def test_every_variant_differentiates_like_finite_differences(index):
    formation = list(_variants())[index]
    h = 1e-5
    for t in (0.2, 1.1):
        r, rp, rm = (formation.reference(s) for s in (t, t + h, t - h))
        for value, rate, accel in (
            ("q_desired", "v_desired", "a_desired"),
            ("c", "c_dot", "c_ddot"),
        ):
            fd1 = (getattr(rp, value) - getattr(rm, value)) / (2 * h)
            fd2 = (getattr(rp, rate) - getattr(rm, rate)) / (2 * h)
            np.testing.assert_allclose(getattr(r, rate), fd1, atol=1e-6)
            np.testing.assert_allclose(getattr(r, accel), fd2, atol=1e-5)


def test_a_fixed_formation_has_zero_rates():
    r = _paper_formation().reference(0.0)
    fixed = SuperellipseFormation(
        a=Schedule(2.0),
        b=Schedule(1.0),
        m=Schedule(1.0),
        phases=[Schedule(np.radians(360 * (i + 0.5) / 20)) for i in range(20)],
    )
    for t in (0.0, 5.0, np.array([1.0, 2.0])):
        got = fixed.reference(t)
        np.testing.assert_array_equal(
            got.q_desired, np.broadcast_to(r.q_desired, got.q_desired.shape)
        )
        np.testing.assert_array_equal(got.c, np.broadcast_to(r.c, got.c.shape))
        for name in ("v_desired", "a_desired", "c_dot", "c_ddot"):
            np.testing.assert_array_equal(getattr(got, name), 0.0)


def test_planner_references_are_the_formation_and_the_fleet_status():
    from drake_formation.model.events import Abandonment, Fault, fleet_status
    from drake_formation.systems.planner import FormationPlanner

    formation = _moving_formation("inverse_shape")
    faults = [Fault(1, 0.8, 0.25), Fault(1, 0.5, 0.4), Fault(0, 0.5, 0.9)]
    abandon = [Abandonment(2, 1.0)]
    times = np.array([0.0, 0.5 - 2e-9, 0.5 - 1e-9, 0.5, 0.9, 1.0, 3.0, np.nan])
    for events in (((), ()), (faults, abandon)):
        planner = FormationPlanner(
            formation=formation, faults=events[0], abandon=events[1]
        )
        active, gain = fleet_status(times, 4, *events)
        want = np.concatenate(
            [formation.reference_vectors(times), active[..., None], gain[..., None]],
            axis=-1,
        )
        np.testing.assert_array_equal(planner.references(times), want)
        context = planner.CreateDefaultContext()
        for k, t in enumerate(times[:-1]):
            # Without a memo, then twice through it (the second from the
            # memo of recent times).
            np.testing.assert_array_equal(planner.fleet_reference(t), want[k])
            np.testing.assert_array_equal(planner.fleet_reference(t, context), want[k])
            np.testing.assert_array_equal(planner.fleet_reference(t, context), want[k])
