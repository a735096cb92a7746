import numpy as np
import pytest

from drake_formation.analysis import metrics
from drake_formation.run import simulate
from drake_formation.scenario import ScenarioError
from drake_formation.systems.sensors import NOISE_BLOCK, NOISE_SIZE, MeasurementNoise


def _noise(**kwargs):
    args = dict(
        count=5, period=0.01, position_noise=0.002, velocity_noise=0.03, seed=11
    )
    return MeasurementNoise(**{**args, **kwargs})


def test_ports_and_sizes():
    system = _noise()
    assert [system.get_output_port(k).get_name() for k in range(6)] == [
        *(f"noise_{i}" for i in range(5)),
        "fleet_noise",
    ]
    assert system.get_noise_output_port(2).size() == NOISE_SIZE
    assert system.get_fleet_noise_output_port().size() == 5 * NOISE_SIZE


def test_noise_is_a_seeded_function_of_the_sample():
    a, b, c = _noise(), _noise(), _noise(seed=12)
    t = 0.37
    np.testing.assert_array_equal(a.noise(t), b.noise(t))
    assert not np.allclose(a.noise(t), c.noise(t))
    # Constant within a period, new at the next sample, across blocks too.
    np.testing.assert_array_equal(a.noise(0.37), a.noise(0.375))
    assert not np.allclose(a.noise(0.37), a.noise(0.38))
    late = (NOISE_BLOCK + 3) * 0.01
    np.testing.assert_array_equal(a.noise(late), b.noise(late))
    context = a.CreateDefaultContext()
    context.SetTime(t)
    np.testing.assert_array_equal(
        a.get_noise_output_port(3).Eval(context), a.noise(t)[3]
    )
    np.testing.assert_array_equal(
        a.get_fleet_noise_output_port().Eval(context), a.noise(t).ravel()
    )


def test_each_context_keeps_its_own_memo_of_the_draws():
    system = _noise()
    first, second = system.CreateDefaultContext(), system.CreateDefaultContext()
    late = (3 * NOISE_BLOCK + 5) * 0.01
    a = system.noise(0.37, first).copy()
    b = system.noise(late, second).copy()
    # Each Context holds the block it last drew; the other's draw left it.
    assert system._memo.Eval(first)[1] == 0
    assert system._memo.Eval(second)[1] == 3
    np.testing.assert_array_equal(system.noise(0.37, first), a)
    np.testing.assert_array_equal(system.noise(late, second), b)
    np.testing.assert_array_equal(a, system.noise(0.37))  # no memo: the same
    clone = first.Clone()
    np.testing.assert_array_equal(system.noise(0.37, clone), a)


def test_noise_statistics():
    system = _noise(count=50)
    context = system.CreateDefaultContext()
    # Copies: a view of the memo changes when it draws the next block.
    draws = np.stack(
        [system.noise(k * 0.01, context).copy() for k in range(2 * NOISE_BLOCK)]
    )
    assert not np.array_equal(draws[:NOISE_BLOCK], draws[NOISE_BLOCK:])
    positions = draws[..., [0, 1, 4, 5, 8, 9]]
    velocities = draws[..., [2, 3, 6, 7, 10, 11]]
    assert np.std(positions) == pytest.approx(0.002, rel=0.03)
    assert np.std(velocities) == pytest.approx(0.03, rel=0.03)
    assert abs(np.mean(positions)) < 1e-4


def test_zero_noise_is_zero():
    np.testing.assert_array_equal(
        _noise(position_noise=0.0, velocity_noise=0.0).noise(1.0), 0.0
    )


def test_noise_perturbs_a_run_and_the_run_is_reproducible(small_scenario):
    quiet = simulate(small_scenario())
    noisy = [
        simulate(
            small_scenario(
                "measurement.position_noise=0.001", "measurement.velocity_noise=0.01"
            )
        )
        for _ in range(2)
    ]
    np.testing.assert_array_equal(noisy[0].q, noisy[1].q)
    assert not np.allclose(noisy[0].force, quiet.force)
    # Bounded: noise of 1 mm keeps the errors at the scale of the noise.
    assert metrics.peak(noisy[0].position_error[-20:]) < 0.01
    other_seed = simulate(
        small_scenario("measurement.position_noise=0.001", "random_seed=5")
    )
    assert not np.allclose(other_seed.q, noisy[0].q)


def test_noise_needs_sampled_mode(small_scenario):
    with pytest.raises(
        ScenarioError, match=r"measurement noise needs controller\.mode"
    ):
        small_scenario("measurement.position_noise=0.001", "controller.mode=continuous")
