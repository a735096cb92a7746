import numpy as np
import pytest

from drake_formation.model.schedules import (
    Schedule,
    ScheduleBank,
    degrees,
    evaluate_schedule,
    rational_profile,
)


def _finite_difference(schedule, t, h=1e-5):
    x_plus, d_plus, _ = schedule.evaluate(t + h)
    x_minus, d_minus, _ = schedule.evaluate(t - h)
    return (x_plus - x_minus) / (2 * h), (d_plus - d_minus) / (2 * h)


@pytest.mark.parametrize("profile", ["exponential", "rational"])
@pytest.mark.parametrize("rate", [0.5, 1.0, 3.0])
def test_derivatives_match_finite_differences(profile, rate):
    schedule = Schedule(initial=2.4, final=4.8, profile=profile, rate=rate)
    t = np.linspace(0.01, 6.0, 50)
    _, d1, d2 = schedule.evaluate(t)
    fd1, fd2 = _finite_difference(schedule, t)
    np.testing.assert_allclose(d1, fd1, atol=1e-7)
    np.testing.assert_allclose(d2, fd2, atol=1e-6)


def test_exponential_closed_form():
    # Eq. 35 with the paper's m0 = 1, mf = 1/8.
    x, d1, d2 = Schedule(1.0, 0.125, "exponential").evaluate(np.array([0.0, 1.0]))
    np.testing.assert_allclose(x, [1.0, 1.0 - 0.875 * (1 - np.exp(-1.0))])
    np.testing.assert_allclose(d1, [-0.875, -0.875 * np.exp(-1.0)])
    np.testing.assert_allclose(d2, [0.875, 0.875 * np.exp(-1.0)])


def test_rational_closed_form_and_limits():
    g, _, _ = rational_profile(np.array([0.0, 1.0, 2.0, 60.0]))
    np.testing.assert_allclose(
        g, [0.0, 0.5, 2.0 / (2.0 + np.exp(-1.0)), 1.0], atol=1e-12
    )
    x, _, _ = Schedule(2.4, 4.8, "rational").evaluate(np.array([0.0, 60.0]))
    np.testing.assert_allclose(x, [2.4, 4.8], atol=1e-12)


def test_constant_and_none_final():
    for schedule in (
        Schedule(3.0),
        Schedule(3.0, None, "exponential"),
        Schedule(3.0, 3.0, "rational"),
    ):
        x, d1, d2 = schedule.evaluate(np.array([0.0, 2.0]))
        np.testing.assert_array_equal(x, [3.0, 3.0])
        np.testing.assert_array_equal(d1, [0.0, 0.0])
        np.testing.assert_array_equal(d2, [0.0, 0.0])
        assert schedule.is_constant()


def test_degrees_converts_initial_and_final():
    s = degrees(Schedule(30.0, 75.0, "rational"))
    assert s.initial == pytest.approx(np.pi / 6)
    assert s.final == pytest.approx(np.radians(75.0))
    assert degrees(Schedule(90.0)).final is None


def test_unknown_profile_raises():
    with pytest.raises(ValueError, match=r"profile.*'linear'"):
        evaluate_schedule(profile="linear", initial=0, final=1, rate=1, t=0.0)


def _mixed_schedules():
    return [
        Schedule(1.0, 0.125, "exponential"),
        Schedule(2.4, 4.8, "rational"),
        Schedule(3.0),
        Schedule(-0.5, 0.7, "exponential", 2.5),
        Schedule(3.0, 3.0, "rational"),
        Schedule(0.2, -1.1, "rational", 0.3),
        Schedule(7.0, None, "exponential"),
    ]


def test_bank_equals_each_schedule_bit_for_bit():
    schedules = _mixed_schedules()
    bank = ScheduleBank(schedules)
    assert bank.is_constant == [s.is_constant() for s in schedules]
    times = np.array([0.0, 0.01, 0.5, 1.0, 3.7, 40.0])
    for t in (times, times.reshape(2, 3), 0.37, np.float64(2.0)):
        got = bank.evaluate(t)
        for k, schedule in enumerate(schedules):
            for order in range(3):
                np.testing.assert_array_equal(
                    got[order][..., k], schedule.evaluate(t)[order]
                )


def test_bank_stacked_scalar_and_array_times_agree():
    bank = ScheduleBank(_mixed_schedules())
    times = np.linspace(0.0, 5.0, 11)
    together = bank.evaluate_stacked(times)
    assert together.shape == (3, 11, 7)
    for k, t in enumerate(times):
        np.testing.assert_array_equal(bank.evaluate_stacked(t), together[:, k])
    assert bank.evaluate_stacked(np.zeros(0)).shape == (3, 0, 7)
    only_constants = ScheduleBank([Schedule(1.0), Schedule(2.0, 2.0, "rational")])
    np.testing.assert_array_equal(
        only_constants.evaluate_stacked(times[:2]),
        [[[1, 2]] * 2, np.zeros((2, 2)), np.zeros((2, 2))],
    )


def test_bank_refuses_an_unknown_profile():
    with pytest.raises(ValueError, match=r"profile.*'linear'"):
        ScheduleBank([Schedule(0.0, 1.0, "linear")])
