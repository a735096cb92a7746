"""Tests of drake_formation.analysis.tables: the measured table's rows
against NumPy, its bands, its CSV and Markdown."""

import csv
import dataclasses
import io

import numpy as np
import pytest

from drake_formation.analysis import tables
from drake_formation.run import simulate
from drake_formation.scenario import list_bundled_scenarios, load_scenario


def test_table_runs_are_each_sections_pair_then_its_single_run():
    runs = tables.TABLE_RUNS
    assert runs[:3] == (*tables.PAIRS[0], tables.SINGLES[0])
    assert runs[3:] == (*tables.PAIRS[1], tables.SINGLES[1])
    assert set(runs) <= set(list_bundled_scenarios())
    # Section IV simulates point masses, Section V differential-drive robots.
    drives = [load_scenario(name=name).robots.drive for name in runs]
    assert "differential_drive" not in drives[:3]
    assert drives[3:] == ["differential_drive"] * 3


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

    # The ring's edge i counts while robot i is active.
    return dataclasses.replace(
        base,
        position_error=errors(),
        sync_error=errors(),
        active=active,
        edge_active=active,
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
    rows = tables.measured_table(results, bands={"mine": 0.002})
    assert [row["run"] for row in rows] == [
        "paper_sync",
        "paper_nonsync",
        "paper_malfunction",
        "mine",
        "paper_sync / paper_nonsync",
    ]
    by_run = {row["run"]: row for row in rows}
    for name, result in results.items():
        band = 0.002 if name == "mine" else tables.SIMULATION_BAND
        row = by_run[name]
        assert row["band"] == band
        assert row["complete"] == "yes"
        for key, value in _expected(result, band).items():
            np.testing.assert_allclose(row[key], value, rtol=1e-12, err_msg=key)
    ratio = by_run["paper_sync / paper_nonsync"]
    for key in tables.RATIO_COLUMNS:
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
    (row,) = tables.measured_table({"paper_malfunction": result})
    assert row["max_position_error"] < 0.02


def test_table_never_settling_and_writers(base_result, tmp_path):
    result = _synthetic(base_result, scale=1.0, seed=6)
    rows = tables.measured_table({"paper_sync": result}, bands={"paper_sync": 1e-9})
    assert np.isnan(rows[0]["position_settling_time"])
    paths, markdown = tables.write_table(rows, tmp_path)
    assert paths == [tmp_path / "measured.csv", tmp_path / "measured.md"]
    assert (tmp_path / "measured.md").read_text(encoding="utf-8") == markdown
    lines = markdown.splitlines()
    assert lines[0].startswith("| run | max ‖e‖ (m) |")
    assert "never" in lines[2]
    (parsed,) = csv.DictReader(io.StringIO((tmp_path / "measured.csv").read_text()))
    assert parsed["run"] == "paper_sync"
    assert float(parsed["max_position_error"]) == rows[0]["max_position_error"]
    assert parsed["position_settling_time"] == "nan"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(tables.TABLE_FILES)


@pytest.fixture(scope="module")
def triangle_result():
    """The first second of paper_triangle (about 0.3 s to run)."""
    return simulate(load_scenario(name="paper_triangle", overrides=["duration=1"]))


def test_default_bands_follow_the_drive(base_result, triangle_result):
    assert tables.default_band(base_result) == tables.SIMULATION_BAND
    assert tables.default_band(triangle_result) == tables.EXPERIMENT_BAND
