"""Tests of drake_formation.plots.figures: files, selection, the measured table."""

import csv
import dataclasses
import io

import numpy as np
import pytest

from drake_formation.model import law
from drake_formation.plots import figures
from drake_formation.run import simulate
from drake_formation.scenario import load_scenario

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# Long enough for paper_malfunction (abandonment at 0.75 s), short enough to
# draw every figure in about 15 s.
QUICK = ("duration=0.8",)


def _check_image(path):
    data = path.read_bytes()
    assert len(data) > 1000, path
    if path.suffix == ".png":
        assert data.startswith(PNG_MAGIC), path
    else:
        assert path.suffix == ".svg"
        assert b"<svg" in data[:2000], path
        assert data.rstrip().endswith(b"</svg>"), path


def test_generate_writes_every_figure_once_per_scenario(tmp_path, monkeypatch):
    simulated = []

    def counting_simulate(scenario, progress=None):
        simulated.append(scenario.robots.count)
        return simulate(scenario, progress=progress)

    monkeypatch.setattr(figures, "simulate", counting_simulate)
    calls = []

    def progress(name, duration):
        calls.append((name, duration))
        return lambda t: None

    out = tmp_path / "new" / "figures"  # created by generate
    paths = figures.generate(out, progress=progress, overrides=QUICK)
    # Every scenario simulated once, although several figures share them.
    assert [name for name, _ in calls] == list(figures.TABLE_RUNS)
    assert all(duration == 0.8 for _, duration in calls)
    assert len(simulated) == len(figures.TABLE_RUNS)
    expected = [
        out / f"{name}.{fmt}"
        for name in figures.FIGURES
        if name != "table"
        for fmt in ("png", "svg")
    ] + [out / name for name in figures.TABLE_FILES]
    assert paths == expected
    # Nothing else written: no temporary files left behind.
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in expected)
    for path in paths[:-2]:
        _check_image(path)
    markdown = (out / "measured.md").read_text(encoding="utf-8")
    for run in figures.TABLE_RUNS:
        assert f"| {run} |" in markdown
    rows = list(csv.DictReader(io.StringIO((out / "measured.csv").read_text())))
    assert [row["run"] for row in rows][: len(figures.TABLE_RUNS)] == list(
        figures.TABLE_RUNS
    )


def test_only_selects_and_regenerates(tmp_path):
    paths = figures.generate(
        tmp_path, only=["fig13_triangle_wheel_torques"], overrides=["duration=0.4"]
    )
    assert paths == [
        tmp_path / "fig13_triangle_wheel_torques.png",
        tmp_path / "fig13_triangle_wheel_torques.svg",
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in paths)
    for path in paths:
        _check_image(path)
    # A second call replaces the files in place.
    again = figures.generate(
        tmp_path, only="fig13_triangle_wheel_torques", overrides=["duration=0.4"]
    )
    assert again == paths
    assert len(list(tmp_path.iterdir())) == 2


def test_unknown_figure_is_refused_before_simulating(tmp_path):
    with pytest.raises(ValueError, match=r"unknown figure 'fig99'.*fig4_formation"):
        figures.generate(tmp_path, only=["fig4_formation", "fig99"])
    assert list(tmp_path.iterdir()) == []


def test_figures_lists_descriptions():
    assert "table" in figures.FIGURES
    assert all(isinstance(text, str) and text for text in figures.FIGURES.values())
    assert list(figures.FIGURES)[:3] == [
        "fig4_formation",
        "fig5_sync_errors",
        "fig6_nonsync_errors",
    ]


# ---------------------------------------------------------------------------
# The measured table on hand-made errors.


@pytest.fixture(scope="module")
def base_result():
    """A 4-robot, 0.5-s point-mass run (the arrays are replaced below)."""
    return simulate(
        load_scenario(
            name="paper_sync",
            overrides=["robots.count=4", "robots.mass=1.0", "duration=0.5"],
        )
    )


def _synthetic(base, *, scale, seed, abandon_robot=None, abandon_index=None):
    """base with position and sync errors of known statistics: random
    directions, norms scale * exp(-10 t) * u with u uniform in [0.5, 1]."""
    rng = np.random.default_rng(seed)
    T, n = base.position_error.shape[:2]
    active = np.ones((T, n))
    if abandon_robot is not None:
        active[abandon_index:, abandon_robot] = 0.0

    def errors():
        angle = rng.uniform(0, 2 * np.pi, (T, n))
        norm = scale * np.exp(-10 * base.t)[:, None] * rng.uniform(0.5, 1.0, (T, n))
        return np.stack([norm * np.cos(angle), norm * np.sin(angle)], axis=-1)

    return dataclasses.replace(
        base, position_error=errors(), sync_error=errors(), active=active
    )


def _expected(result, band):
    """max, RMS, final and settling of the errors, straight from NumPy."""
    keep = result.active > 0
    out = {}
    for name, errors in (
        ("position", result.position_error),
        ("sync", result.sync_error),
    ):
        norms = np.sqrt(errors[..., 0] ** 2 + errors[..., 1] ** 2)
        out[f"max_{name}_error"] = norms[keep].max()
        out[f"rms_{name}_error"] = np.sqrt(np.mean(norms[keep] ** 2))
        out[f"final_{name}_error"] = norms[-1][keep[-1]].max()
        worst = np.where(keep, norms, 0.0).max(axis=1)
        outside = np.nonzero(worst > band)[0]
        out[f"{name}_settling_time"] = result.t[outside[-1] + 1]
    return out


def test_measured_table_matches_numpy(base_result):
    results = {
        "paper_sync": _synthetic(base_result, scale=0.01, seed=1),
        "paper_nonsync": _synthetic(base_result, scale=0.02, seed=2),
        "paper_malfunction": _synthetic(
            base_result, scale=0.05, seed=3, abandon_robot=2, abandon_index=40
        ),
        "mine": _synthetic(base_result, scale=0.03, seed=4),
    }
    rows = figures.measured_table(results, bands={"mine": 0.002})
    assert [row["run"] for row in rows] == [
        "paper_sync",
        "paper_nonsync",
        "paper_malfunction",
        "mine",
        "paper_sync / paper_nonsync",
    ]
    by_run = {row["run"]: row for row in rows}
    for name, result in results.items():
        band = 0.002 if name == "mine" else figures.SIMULATION_BAND
        row = by_run[name]
        assert row["band"] == band
        assert row["complete"] == "yes"
        for key, value in _expected(result, band).items():
            np.testing.assert_allclose(row[key], value, rtol=1e-12, err_msg=key)
    ratio = by_run["paper_sync / paper_nonsync"]
    for key in figures.RATIO_COLUMNS:
        np.testing.assert_allclose(
            ratio[key], by_run["paper_sync"][key] / by_run["paper_nonsync"][key]
        )
    assert ratio["band"] is None and ratio["final_position_error"] is None


def test_abandoned_robot_is_left_out_of_the_table(base_result):
    result = _synthetic(base_result, scale=0.01, seed=5)
    error = result.position_error.copy()
    error[40:, 1] = 10.0  # a huge error, but only once robot 1 is abandoned
    active = np.ones(error.shape[:2])
    active[40:, 1] = 0.0
    result = dataclasses.replace(result, position_error=error, active=active)
    (row,) = figures.measured_table({"paper_malfunction": result})
    assert row["max_position_error"] < 0.02


def test_table_never_settling_and_writers(base_result, tmp_path):
    result = _synthetic(base_result, scale=1.0, seed=6)
    rows = figures.measured_table({"paper_sync": result}, bands={"paper_sync": 1e-9})
    assert np.isnan(rows[0]["position_settling_time"])
    paths, markdown = figures.write_table(rows, tmp_path)
    assert paths == [tmp_path / "measured.csv", tmp_path / "measured.md"]
    assert (tmp_path / "measured.md").read_text(encoding="utf-8") == markdown
    lines = markdown.splitlines()
    assert lines[0].startswith("| run | max ‖e‖ (m) |")
    assert "never" in lines[2]
    (parsed,) = csv.DictReader(io.StringIO((tmp_path / "measured.csv").read_text()))
    assert parsed["run"] == "paper_sync"
    assert float(parsed["max_position_error"]) == rows[0]["max_position_error"]
    assert parsed["position_settling_time"] == "nan"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(figures.TABLE_FILES)


@pytest.fixture(scope="module")
def triangle_result():
    """The first second of paper_triangle (about 0.3 s to run)."""
    return simulate(load_scenario(name="paper_triangle", overrides=["duration=1"]))


def test_default_bands_follow_the_drive(base_result, triangle_result):
    assert figures.default_band(base_result) == figures.SIMULATION_BAND
    assert figures.default_band(triangle_result) == figures.EXPERIMENT_BAND


def test_wheel_torques_reproduce_the_applied_wrench(triangle_result):
    result = triangle_result
    scenario = load_scenario(data=result.scenario)
    torques = figures.wheel_torques(result)
    force, torque = law.body_wrench(
        torques,
        result.theta,
        wheel_radius=scenario.robots.wheel_radius,
        half_wheel_base=scenario.robots.half_wheel_base,
    )
    np.testing.assert_allclose(force, result.force, atol=1e-9)
    np.testing.assert_allclose(torque, result.heading_torque, atol=1e-9)
    assert np.any(np.abs(torques) > 0.01)
