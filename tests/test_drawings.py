"""Tests of drake_formation.drawings and `drake-formation diagram`: stable
DOT text, the committed diagrams/ being up to date, what each diagram holds,
the files the command writes and its one-line errors."""

import os
import re
import shutil
from pathlib import Path

import pytest
from pydrake.systems.primitives import ConstantVectorSource

from drake_formation import cli, drawings
from drake_formation.scenario import ScenarioError, load_scenario, select_scenarios

REPO = Path(__file__).resolve().parents[1]
COMMITTED = REPO / "diagrams"
REGENERATE = "drake-formation diagram --output-dir diagrams"
SMALL = ["--set", "robots.count=4", "--set", "robots.mass=1.0"]


def _scenario(count, *overrides):
    """paper_sync with ``count`` robots of 1 kg."""
    return load_scenario(
        name="paper_sync",
        overrides=[f"robots.count={count}", "robots.mass=1.0", *overrides],
    )


def _run(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _robot_names(dot):
    return re.findall(r"^name=(robot_\d+)$", dot, flags=re.M)


def _require_dot():
    assert shutil.which("dot"), (
        "Graphviz's `dot` is not installed; `bash scripts/setup.sh` installs it "
        "(apt-get install graphviz)"
    )


@pytest.fixture(scope="module")
def bundled_files():
    """The files `drake-formation diagram` writes for the bundled scenarios."""
    files, shared = drawings.distinct_diagram_files(select_scenarios())
    return files, shared


def test_dot_text_is_the_same_when_made_again_in_one_process(bundled_files):
    # Systems made in between shift Drake's system ids and memory addresses.
    keep = [ConstantVectorSource([1.0]) for _ in range(17)]
    again, _ = drawings.distinct_diagram_files(select_scenarios())
    assert keep
    first, _ = bundled_files
    assert [f.stem for f in again] == [f.stem for f in first]
    for old, new in zip(first, again, strict=True):
        assert old.dot == new.dot, old.stem


def test_committed_diagrams_are_up_to_date(bundled_files):
    # The committed files were made in another process, so this also checks
    # that the text does not depend on the process.
    files, _ = bundled_files
    how = f"regenerate them from the repository root with `{REGENERATE}`"
    expected = {f"{f.stem}.dot": f.dot for f in files}
    committed = {path.name for path in COMMITTED.glob("*.dot")}
    assert committed == set(expected), f"diagrams/ holds other .dot files; {how}"
    for name, text in expected.items():
        path = COMMITTED / name
        assert path.read_text(encoding="utf-8") == text, f"{path} is stale; {how}"
        assert path.with_suffix(".svg").is_file(), f"{path} has no .svg; {how}"
    assert {p.stem for p in COMMITTED.glob("*.svg")} == {p[:-4] for p in expected}


def test_readme_embeds_every_committed_svg():
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    for path in sorted(COMMITTED.glob("*.svg")):
        assert f"](diagrams/{path.name})" in readme, path.name


def test_bundled_scenarios_with_the_same_structure_share_their_files(
    bundled_files,
):
    files, shared = bundled_files
    # Gains and schedules do not show in a diagram: only the 20-robot point
    # masses and the 3-robot differential drives differ in structure.
    assert shared == {
        "paper_nonsync": "paper_sync",
        "paper_malfunction": "paper_sync",
        "paper_triangle_nonsync": "paper_triangle",
        "paper_ellipse_adaptive": "paper_triangle",
    }
    assert sorted(f.stem for f in files) == sorted(
        f"{name}{suffix}"
        for name in ("paper_sync", "paper_triangle")
        for suffix in ("", "_robot", "_full")
    )


def _file(bundled_files, stem):
    return next(f for f in bundled_files[0] if f.stem == stem)


def test_overview_has_one_box_per_robot(bundled_files):
    overview = _file(bundled_files, "paper_sync").dot
    assert _robot_names(overview) == [f"robot_{i}" for i in range(20)]
    # Collapsed: no robot's inside, one cluster for the root diagram.
    assert "sync_controller" not in overview
    assert overview.count("subgraph cluster") == 2
    for name in ("name=planner", "name=telemetry", "name=logger"):
        assert name in overview
    # The ring's edges do not rank the robots (40 of them), so they stack.
    assert overview.count("[constraint=false]") == 40


def test_robot_diagram_holds_plant_and_both_controllers(bundled_files):
    robot = _file(bundled_files, "paper_sync_robot").dot
    assert 'digraph "robot_0"' in robot
    for name in ("plant", "sync_controller", "heading_controller", "telemetry"):
        assert f"name={name}\n" in robot, name
    for port in ("reference", "neighbor_state_prev", "neighbor_state_next"):
        assert f">{port}<" in robot, port


def test_full_depth_draws_three_robots_inside(bundled_files):
    full = _file(bundled_files, "paper_sync_full").dot
    assert _robot_names(full) == ["robot_0", "robot_1", "robot_2"]
    assert full.count("name=sync_controller\n") == 3


def test_full_depth_of_a_small_scenario_is_the_scenario_itself():
    scenario = _scenario(3, "formation.phase_deg=[20, 140, 260]")
    assert drawings.full_depth_dot(scenario).count("name=plant\n") == 3
    chain = _scenario(2, "controller.topology=chain")
    assert _robot_names(drawings.full_depth_dot(chain)) == ["robot_0", "robot_1"]


def test_three_robot_variant_keeps_the_first_robots():
    scenario = load_scenario(
        name="paper_sync",
        overrides=[
            "robots.initial_heading_deg=[" + ", ".join(["5"] * 20) + "]",
            "planner.faults=[{robot: 1, time: 1.0, actuator_gain: 0.5}, "
            "{robot: 7, time: 1.0, actuator_gain: 0.0}]",
            "planner.abandon=[{robot: 12, time: 2.0}]",
        ],
    )
    variant = drawings.three_robot_variant(scenario)
    assert variant.robots.count == 3
    assert list(variant.masses()) == list(scenario.masses()[:3])
    assert variant.robots.initial_heading_deg == [5.0, 5.0, 5.0]
    assert [f.robot for f in variant.planner.faults] == [1]
    assert variant.planner.abandon == []
    assert scenario.robots.count == 20  # the scenario itself is untouched


def test_fleet_build_draws_one_diagram():
    (only,) = drawings.diagram_files("fleet", _scenario(4, "build=fleet"))
    assert only.stem == "fleet"
    assert "name=sync_controller\n" in only.dot
    assert _robot_names(only.dot) == []
    with pytest.raises(ScenarioError, match="no robot sub-Diagrams"):
        drawings.robot_dot(_scenario(4, "build=fleet"))


def test_normalize_dot_renumbers_ids_and_sorts_edges():
    text = "\n".join(
        [
            "digraph _40 {",
            "subgraph cluster40diagram {",
            "s9 [shape=none, border=0, label=<",
            "name=s12",
            ">];",
            "s12 [shape=none, border=0, label=<",
            ">];",
            "s12:y0:e -> s9:u1:w",
            "s9:y0:e -> s12:u0:w",
            "s12:y0:e -> s9:u0:w",
            "}",
            "}",
        ]
    )
    assert drawings.normalize_dot(text) == "\n".join(
        [
            "digraph _1 {",
            "subgraph cluster1diagram {",
            "s2 [shape=none, border=0, label=<",
            "name=s12",  # label text is left alone
            ">];",
            "s3 [shape=none, border=0, label=<",
            ">];",
            "s3:y0:e -> s2:u0:w",
            "s3:y0:e -> s2:u1:w",
            "s2:y0:e -> s3:u0:w",
            "}",
            "}\n",
        ]
    )


def test_render_svg_reports_a_graphviz_failure():
    _require_dot()
    assert drawings.render_svg("digraph g { a -> b }").lstrip().startswith(b"<?xml")
    with pytest.raises(drawings.GraphvizError, match="Graphviz `dot` failed"):
        drawings.render_svg("digraph g { a -> ")


def test_cli_writes_dot_and_svg(capsys, tmp_path):
    _require_dot()
    out_dir = tmp_path / "new"  # created: its parent exists
    code, out, err = _run(
        capsys, "diagram", "paper_sync", *SMALL, "--output-dir", str(out_dir)
    )
    assert code == 0, err
    stems = ["paper_sync", "paper_sync_robot", "paper_sync_full"]
    names = [f"{s}.dot" for s in stems] + [f"{s}.svg" for s in stems]
    assert [line.split(" (")[0] for line in out.splitlines()] == [
        f"wrote {out_dir / name}" for name in names
    ]
    assert out.splitlines()[2].endswith("(paper_sync: full depth, 3 of its 4 robots)")
    assert sorted(os.listdir(out_dir)) == sorted(names)
    assert len(_robot_names((out_dir / "paper_sync.dot").read_text())) == 4
    svg = (out_dir / "paper_sync_robot.svg").read_text()
    assert svg.lstrip().startswith("<?xml") and "sync_controller" in svg


def test_cli_reads_a_file_and_skips_repeated_structures(capsys, tmp_path):
    _require_dot()
    scenarios = tmp_path / "mine.yaml"
    scenarios.write_text(
        "a: {robots: {count: 4, mass: 1.0}}\n"
        "b: {robots: {count: 4, mass: 2.0}}\n"
        "c: {robots: {count: 4, mass: 1.0, drive: differential_drive}}\n"
    )
    code, out, err = _run(
        capsys, "diagram", str(scenarios), "--output-dir", str(tmp_path)
    )
    assert code == 0, err
    assert out.splitlines()[0] == "b: same diagrams as a, not written again"
    assert (tmp_path / "c_robot.svg").is_file() and not (tmp_path / "b.dot").exists()
    assert "name=wheel_torque_map\n" in (tmp_path / "c_robot.dot").read_text()
    code, out, err = _run(
        capsys,
        "diagram",
        str(scenarios),
        "--scenario",
        "b",
        "--output-dir",
        str(tmp_path / "b"),
    )
    assert code == 0, err
    assert (tmp_path / "b" / "b_full.svg").is_file()


@pytest.mark.parametrize(
    ("where", "message"),
    [
        ("missing/deeper", "--output-dir's parent folder does not exist"),
        ("a_file", "--output-dir is not a folder"),
    ],
)
def test_cli_bad_output_dir_is_one_line_and_exit_2(capsys, tmp_path, where, message):
    (tmp_path / "a_file").write_text("")
    code, out, err = _run(
        capsys, "diagram", "paper_sync", "--output-dir", str(tmp_path / where)
    )
    assert code == cli.EXIT_BAD_INPUT
    assert out == ""
    assert len(err.splitlines()) == 1 and message in err, err
    assert not (tmp_path / "missing").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["paper_snyc"], "did you mean 'paper_sync'"),
        (["paper_sync", "--scenario", "paper_nonsync"], "not both"),
        (["nowhere.yaml"], "cannot read scenario file"),
        (["--set", "robots.count=0"], "robots.count"),
    ],
)
def test_cli_bad_scenario_is_one_line_and_exit_2(capsys, tmp_path, argv, message):
    code, out, err = _run(capsys, "diagram", *argv, "--output-dir", str(tmp_path))
    assert code == cli.EXIT_BAD_INPUT
    assert out == ""
    assert len(err.splitlines()) == 1 and message in err, err
    assert os.listdir(tmp_path) == []


def test_cli_without_graphviz_writes_dot_then_fails_in_one_line(
    capsys, tmp_path, monkeypatch
):
    empty = tmp_path / "bin"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    out_dir = tmp_path / "out"
    code, out, err = _run(
        capsys, "diagram", "paper_sync", *SMALL, "--output-dir", str(out_dir)
    )
    assert code == cli.EXIT_BAD_INPUT
    assert len(err.splitlines()) == 1, err
    assert "Graphviz" in err and "apt-get install graphviz" in err
    assert sorted(os.listdir(out_dir)) == [
        "paper_sync.dot",
        "paper_sync_full.dot",
        "paper_sync_robot.dot",
    ]
    assert len(out.splitlines()) == 3
