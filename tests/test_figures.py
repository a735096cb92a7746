"""Tests of drake_formation.plots.figures: the figure specs, the files
generate writes, selection."""

import csv
import io

import pytest

from drake_formation.analysis import tables
from drake_formation.plots import figures, kinds
from drake_formation.run import simulate
from drake_formation.scenario import list_bundled_scenarios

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
    needed = [run for spec in figures.SPECS.values() for run in spec.scenarios]
    assert [name for name, _ in calls] == list(dict.fromkeys(needed))
    assert all(duration == 0.8 for _, duration in calls)
    assert len(simulated) == len(calls)
    files = {"table": tables.TABLE_FILES, "beyond_table": tables.BEYOND_FILES}
    expected = []
    for name in figures.FIGURES:
        names = files.get(name, [f"{name}.{fmt}" for fmt in ("png", "svg")])
        expected += [out / file for file in names]
    assert paths == expected
    # Nothing else written: no temporary files left behind.
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in expected)
    for path in paths:
        if path.suffix in (".png", ".svg"):
            _check_image(path)
    markdown = (out / "measured.md").read_text(encoding="utf-8")
    for run in tables.TABLE_RUNS:
        assert f"| {run} |" in markdown
    rows = list(csv.DictReader(io.StringIO((out / "measured.csv").read_text())))
    assert [row["run"] for row in rows][: len(tables.TABLE_RUNS)] == list(
        tables.TABLE_RUNS
    )
    rows = list(csv.DictReader(io.StringIO((out / "beyond.csv").read_text())))
    assert [row["run"] for row in rows] == [name for name, _ in tables.BEYOND_RUNS]
    # The time below the radius belongs to the crossing's runs only.
    assert {row["run"] for row in rows if row["time_below"]} == set(
        tables.CROSSING_RUNS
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


def test_every_spec_is_a_known_kind_of_bundled_runs():
    bundled = set(list_bundled_scenarios())
    for name, spec in figures.SPECS.items():
        kinds_known = ("formation", "errors", "series", "compare", "table")
        assert spec.kind in (*kinds_known, "beyond_table"), name
        assert set(spec.scenarios) <= bundled, name
        if spec.kind in ("table", "beyond_table"):
            continue
        if spec.kind == "compare":
            assert spec.title and spec.runs and spec.quantity in kinds.COMPARED
            continue
        assert spec.title and spec.run in spec.scenarios, name
        if spec.limits_from:
            assert spec.run in spec.limits_from, name
        if spec.kind == "series":
            assert spec.series in kinds.SERIES, name
        if spec.kind == "formation":
            assert spec.snapshots and spec.curve_label, name
    # Figs. 5 and 6 (and 10 and 11) share their limits, so need both runs.
    assert figures.SPECS["fig6_nonsync_errors"].scenarios == (
        "paper_sync",
        "paper_nonsync",
    )
    assert figures.SPECS["table"].scenarios == tables.TABLE_RUNS
    # Simulating what all figures need, in order, is simulating the table's
    # runs, then those of the table beyond the paper.
    needed = [run for spec in figures.SPECS.values() for run in spec.scenarios]
    beyond = [name for name, _ in tables.BEYOND_RUNS]
    assert list(dict.fromkeys(needed)) == list(
        dict.fromkeys([*tables.TABLE_RUNS, *beyond])
    )


def test_a_spec_of_an_unknown_kind_is_refused():
    spec = figures.FigureSpec("nothing", "pie", "paper_sync", "t")
    with pytest.raises(ValueError, match="'pie' is not a kind of figure"):
        spec.draw({"paper_sync": None})
