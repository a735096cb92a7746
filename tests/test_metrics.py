"""Per-run and per-sample metrics against values computed by hand."""

import numpy as np
import pytest

from drake_formation.analysis import metrics
from drake_formation.run import simulate
from drake_formation.scenario import load_scenario


def test_peak_and_rms_over_active_robots():
    errors = np.zeros((3, 2, 2))
    errors[:, 0] = [[3.0, 4.0], [0.0, 0.0], [0.0, 1.0]]
    errors[:, 1] = [[0.0, 10.0], [0.0, 0.0], [0.0, 0.0]]
    active = np.array([[1, 0], [1, 0], [1, 0]])
    assert metrics.peak(errors) == 10.0
    assert metrics.peak(errors, active) == 5.0
    assert metrics.rms(errors, active) == pytest.approx(np.sqrt((25 + 0 + 1) / 3))
    assert metrics.rms(errors) == pytest.approx(np.sqrt((25 + 1 + 100) / 6))


def test_settling_time_is_the_first_time_after_which_all_stay_in_band():
    t = np.arange(6) * 0.5
    errors = np.zeros((6, 2, 2))
    errors[:, 0, 0] = [1.0, 0.5, 0.05, 0.2, 0.01, 0.0]
    assert metrics.settling_time(t, errors, 0.1) == 2.0
    assert metrics.settling_time(t, errors, 1.5) == 0.0
    assert np.isnan(metrics.settling_time(t, errors + 1.0, 0.1))


def test_min_distance_between_robots_over_time():
    q = np.array(
        [[[0.0, 0.0], [3.0, 4.0], [10.0, 0.0]], [[0.0, 0.0], [1.0, 0.0], [10.0, 0.0]]]
    )
    assert metrics.min_distance(q) == pytest.approx(1.0)
    # Robot 1 abandoned at the second time: only the first pairs count.
    active = np.array([[1, 1, 1], [1, 0, 1]])
    assert metrics.min_distance(q, active) == pytest.approx(5.0)
    assert metrics.min_distance(q[:, :1]) == np.inf


class _Result:
    def __init__(self):
        self.t = np.array([0.0, 1.0, 2.0])
        self.q = np.array([[[0.0, 0.0], [2.0, 0.0]]] * 3)
        self.position_error = np.array(
            [
                [[0.1, 0.0], [0.0, 0.0]],
                [[0.0, 0.002], [0.0, 0.0]],
                [[0.0, 0.0005], [0.0, 0.0]],
            ]
        )
        self.sync_error = self.position_error * 2
        self.active = np.ones((3, 2))
        self.theorem1_margin = np.full((3, 2), 5.0)

    def sync_active(self):
        return self.active


def test_sample_metrics():
    figures = metrics.sample_metrics(_Result(), band=0.001)
    assert figures["max_position_error"] == pytest.approx(0.1)
    assert figures["final_position_error"] == pytest.approx(0.0005)
    assert figures["final_sync_error"] == pytest.approx(0.001)
    assert figures["settling_time"] == 2.0
    assert figures["min_distance"] == pytest.approx(2.0)
    assert figures["converged"] is True
    assert metrics.sample_metrics(_Result(), band=0.0001)["converged"] is False


def test_scenario_of_and_format_summary_in_metres():
    scenario = load_scenario(
        name="paper_sync",
        overrides=["robots.count=4", "robots.mass=1.0", "duration=0.05"],
    )
    result = simulate(scenario)
    assert metrics.scenario_of(result) == scenario
    text = metrics.format_summary(metrics.summary(result))
    # eps_i is in metres for both couplings, like e_i.
    assert "position error (m)" in text and "sync error (m)" in text


def test_batch_metrics_are_each_samples_own():
    # Samples of different lengths of error and activity, measured together
    # and one by one (sample_metrics), give the same figures.
    rng = np.random.default_rng(4)
    t = np.linspace(0.0, 2.0, 41)
    q = rng.normal(size=(3, len(t), 4, 2))
    errors = rng.normal(size=(3, len(t), 4, 2)) * np.exp(-3 * t)[None, :, None, None]
    sync = 0.5 * errors
    active = np.ones((3, len(t), 4))
    active[1, 20:, 2] = 0.0  # abandoned halfway
    margin = np.array([1.0, -2.0, 3.0])
    together = metrics.batch_metrics(t, q, errors, sync, active, margin, band=0.05)
    for b in range(3):

        class One:
            pass

        one = One()
        one.t, one.q, one.position_error, one.sync_error = t, q[b], errors[b], sync[b]
        one.active = active[b]
        one.sync_active = lambda b=b: active[b]
        one.theorem1_margin = np.full((len(t), 4), margin[b])
        alone = metrics.sample_metrics(one, band=0.05)
        assert alone.keys() == together[b].keys()
        for name, value in alone.items():
            assert together[b][name] == pytest.approx(value, rel=1e-12, nan_ok=True)
        assert alone["min_distance"] == metrics.min_distance(q[b], active[b])
        assert alone["max_position_error"] == metrics.peak(errors[b], active[b])
    assert together[1]["theorem1_margin"] == -2.0
    assert len({row["min_distance"] for row in together}) == 3
