"""Tests of drake_formation.drawings and `drake-formation diagram`: stable
DOT text, the committed diagrams/ being up to date, what each diagram holds,
the files the command writes and its one-line errors."""

import dataclasses
import itertools
import math
import os
import re
import shutil
import typing
from pathlib import Path

import pytest
from pydrake.systems.primitives import ConstantVectorSource

from drake_formation import cli, drawings, ring_drawing
from drake_formation.build import build_diagram
from drake_formation.scenario import (
    PER_ROBOT_FIELDS,
    Scenario,
    load_scenario,
    select_scenarios,
    validate,
)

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


def test_the_docs_embed_every_committed_svg():
    page = (REPO / "docs" / "diagrams.md").read_text(encoding="utf-8")
    for path in sorted(COMMITTED.glob("*.svg")):
        assert f"](../diagrams/{path.name})" in page, path.name
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    assert "](diagrams/paper_sync.svg)" in readme


def test_bundled_scenarios_with_the_same_structure_share_their_files(
    bundled_files,
):
    files, shared = bundled_files
    # Gains, limits and schedules do not show in a diagram: only the 20-robot
    # point masses, the same with drawn masses, on a graph with chords and
    # with a repair's wires, the 3-robot differential drives, the 4-robot
    # crossing and the same with the safety filter differ in structure.
    assert shared == {
        "paper_nonsync": "paper_sync",
        "paper_malfunction": "paper_sync",
        "paper_triangle_nonsync": "paper_triangle",
        "paper_ellipse_adaptive": "paper_triangle",
        "saturated": "paper_sync",
        "saturated_nonsync": "paper_sync",
        "saturated_anti_windup": "paper_sync",
    }
    assert sorted(f.stem for f in files) == sorted(
        f"{name}{suffix}"
        for name in (
            "paper_sync",
            "paper_study",
            "paper_triangle",
            "crossing",
            "crossing_safe",
            "chords",
            "malfunction_repaired",
        )
        for suffix in ("", "_robot", "_full", "_fleet")
    )


def _file(bundled_files, stem):
    return next(f for f in bundled_files[0] if f.stem == stem)


def _ring_robots(dot):
    """{robot name: (x, y)} of the robot boxes of a ring drawing."""
    return {
        name: (int(x), int(y))
        for name, x, y in re.findall(
            r'^"(robot_\d+)" \[label=.*pos="(-?\d+),(-?\d+)"', dot, flags=re.M
        )
    }


def _edges(dot):
    """[(source, destination, attributes)] of the edge statements."""
    return re.findall(r'^"(\w+)" -> "(\w+)"(?: \[(.*)\])?$', dot, flags=re.M)


def _svg_size(svg):
    width, height = re.search(r'<svg width="(\d+)pt" height="(\d+)pt"', svg).groups()
    return int(width), int(height)


def test_overview_draws_the_ring_with_the_planner_at_the_centre(bundled_files):
    overview = _file(bundled_files, "paper_sync").dot
    positions = _ring_robots(overview)
    assert list(positions) == [f"robot_{i}" for i in range(20)]
    assert "layout=nop" in overview  # fixed positions, whatever program draws it
    assert '"planner" [label=<<B>planner</B>' in overview
    assert 'pos="0,0"' in overview.split('"planner" [', 1)[1].split("\n", 1)[0]
    # Collapsed: no robot's inside.
    assert "sync_controller" not in overview
    edges = _edges(overview)
    ring = [(a, b) for a, b, style in edges if "dir=both" in style]
    assert sorted(ring) == sorted(
        tuple(sorted((f"robot_{i}", f"robot_{(i + 1) % 20}"), key=_number))
        for i in range(20)
    )
    spokes = [b for a, b, _ in edges if a == "planner"]
    assert spokes == [f"robot_{i}" for i in range(20)]
    # The logger and the multiplexer feeding it sit in the row below, with
    # the per-robot wires listed in their boxes rather than drawn.
    assert ("telemetry", "logger", "") in edges
    assert len(edges) == 41
    assert "telemetry of every robot" in overview
    assert "measurement_noise of every robot" in overview
    assert "neighbor_state_prev, neighbor_state_next of its neighbours" in overview
    low = min(y for _, y in positions.values())
    for name in ("sensors", "telemetry", "logger"):
        y = re.search(rf'^"{name}" \[label=.*pos="-?\d+,(-?\d+)"', overview, re.M)
        assert int(y.group(1)) < low, name


def _number(name):
    return int(name.split("_")[1])


def test_overview_boxes_of_neighbours_do_not_overlap(bundled_files):
    # A robot box is about 70 x 22 points at fontsize 12.
    positions = list(_ring_robots(_file(bundled_files, "paper_sync").dot).values())
    for (x0, y0), (x1, y1) in zip(
        positions, positions[1:] + positions[:1], strict=True
    ):
        assert abs(x1 - x0) >= 75 or abs(y1 - y0) >= 30, ((x0, y0), (x1, y1))


def test_overview_reads_at_the_readme_width(bundled_files):
    # GitHub shows a README at about 830 px (622 pt) wide; a wider SVG is
    # scaled down, and its 12 pt labels with it.
    _require_dot()
    width, height = _svg_size(
        drawings.render_svg(_file(bundled_files, "paper_sync").dot).decode()
    )
    assert width <= 622 and height <= 700, (width, height)
    # The committed rendering too (its size depends on the fonts Graphviz
    # found where it was made, so it is not compared with this one).
    committed = (COMMITTED / "paper_sync.svg").read_text(encoding="utf-8")
    assert _svg_size(committed)[0] <= 622


def test_overview_of_a_chain_leaves_its_ends_apart():
    dot = drawings.overview_dot(_scenario(4, "controller.topology=chain"))
    edges = _edges(dot)
    solid = [(a, b) for a, b, style in edges if "robot" in a and "dashed" not in style]
    assert solid == [
        ("robot_0", "robot_1"),
        ("robot_1", "robot_2"),
        ("robot_2", "robot_3"),
    ]
    (dashed,) = [(a, b) for a, b, style in edges if "dashed" in style]
    assert dashed == ("robot_0", "robot_3")  # wired, but zeroed by the law
    assert "open chain" in dot
    # Five slots for four robots: the empty one, between the ends, shows
    # the chain open; a ring of four has none.
    assert _ends_apart(_ring_robots(dot)) > 1.3
    ring = drawings.overview_dot(_scenario(4))
    assert _ends_apart(_ring_robots(ring)) < 1.0
    assert "dashed" not in ring and "open chain" not in ring


def _ends_apart(positions):
    """Distance between the first and last robot boxes over the largest
    distance between consecutive ones."""
    points = list(positions.values())
    steps = [math.dist(p, q) for p, q in itertools.pairwise(points)]
    return math.dist(points[0], points[-1]) / max(steps)


def test_overview_folds_delays_and_lists_the_planners_inputs():
    scenario = _scenario(
        4, "network.delay_steps=2", "planner.detect_position_error=0.5"
    )
    dot = drawings.overview_dot(scenario)
    assert "delay_" not in dot
    assert "neighbor_state_prev (delayed)" in dot
    assert "neighbor_reference_next (delayed)" in dot
    assert "state of every robot" in dot and "robot_states of planner" in dot
    # robot_states feeds the planner: listed in its box, not an edge across
    # the ring.
    assert not [e for e in _edges(dot) if e[1] == "planner"]
    per_robot = dataclasses.replace(scenario, build="per_robot")
    wires = ring_drawing.wires(build_diagram(per_robot).diagram)
    state = [w for w in wires if w.input == "neighbor_state_next"]
    assert [(w.source, w.output, w.delayed) for w in state[:2]] == [
        ("robot_1", "state", True),
        ("robot_2", "state", True),
    ]
    own = next(
        w for w in wires if w.destination == "robot_0" and w.input == "reference"
    )
    assert (own.source, own.output, own.delayed) == ("planner", "reference_0", False)


def test_robot_diagram_holds_plant_and_both_controllers(bundled_files):
    robot = _file(bundled_files, "paper_sync_robot").dot
    assert 'digraph "robot_0"' in robot
    for name in ("plant", "sync_controller", "heading_controller", "telemetry"):
        assert f"name={name}\n" in robot, name
    for port in ("reference", "neighbor_state_prev", "neighbor_state_next"):
        assert f">{port}<" in robot, port
    # Classes without their module path, to keep the boxes narrow.
    assert "<B>SyncController</B>" in robot
    assert "drake_formation.systems" not in robot


def test_full_depth_draws_three_robots_inside(bundled_files):
    full = _file(bundled_files, "paper_sync_full").dot
    assert _robot_names(full) == ["robot_0", "robot_1", "robot_2"]
    assert full.count("name=sync_controller\n") == 3


def test_full_depth_of_a_small_scenario_is_the_scenario_itself():
    scenario = _scenario(3, "formation.phase_deg=[20, 140, 260]")
    assert drawings.full_depth_dot(scenario).count("name=plant\n") == 3
    chain = _scenario(2, "controller.topology=chain")
    assert _robot_names(drawings.full_depth_dot(chain)) == ["robot_0", "robot_1"]


# Twenty distinct, valid values of every per-robot field.
EVERY_PER_ROBOT_FIELD = {
    "robots.mass": [1.0 + 0.1 * i for i in range(20)],
    "robots.rotational_inertia": [0.1 + 0.01 * i for i in range(20)],
    "robots.initial_position": [[0.1 * i, -0.1 * i] for i in range(20)],
    "robots.initial_heading_deg": [float(i) for i in range(20)],
    "robots.max_force": [50.0 + i for i in range(20)],
    "robots.max_heading_torque": [5.0 + i for i in range(20)],
    "formation.phase_deg": [18.0 * i + 9.0 for i in range(20)],
    "controller.K_r": [100.0 + i for i in range(20)],
    "controller.initial_mass_estimate": [1.5 + 0.1 * i for i in range(20)],
    "controller.rotational_inertia_estimate": [0.2 + 0.01 * i for i in range(20)],
}


def _is_event(item_type):
    return dataclasses.is_dataclass(item_type) and "robot" in {
        field.name for field in dataclasses.fields(item_type)
    }


def _list_fields_of_the_schema():
    """Dotted paths of the schema's section fields typed as a list (or a
    list or a number) that are not lists of events (items with a robot)."""
    paths = []
    for section in dataclasses.fields(Scenario):
        if not dataclasses.is_dataclass(section.type):
            continue
        for name, hint in typing.get_type_hints(section.type).items():
            lists = [
                t
                for t in (hint, *typing.get_args(hint))
                if typing.get_origin(t) is list
            ]
            if lists and not any(_is_event(typing.get_args(t)[0]) for t in lists):
                paths.append(f"{section.name}.{name}")
    # Pairs of robots, not one entry per robot: three_robot_variant keeps
    # those among the robots it keeps.
    paths.remove("controller.edges")
    return paths


def test_every_per_robot_field_of_the_schema_is_cut():
    assert set(EVERY_PER_ROBOT_FIELD) == set(PER_ROBOT_FIELDS)
    assert set(_list_fields_of_the_schema()) == set(PER_ROBOT_FIELDS)
    scenario = load_scenario(name="paper_sync")
    for path, values in EVERY_PER_ROBOT_FIELD.items():
        section, name = path.split(".")
        setattr(getattr(scenario, section), name, values)
    validate(scenario)
    variant = drawings.three_robot_variant(scenario)
    assert variant.robots.count == 3
    for path, values in EVERY_PER_ROBOT_FIELD.items():
        section, name = path.split(".")
        assert getattr(getattr(variant, section), name) == values[:3], path
    assert scenario.robots.count == 20  # the scenario itself is untouched
    assert len(scenario.robots.max_force) == 20


def test_three_robot_variant_keeps_numbers_and_the_events_of_its_robots():
    scenario = load_scenario(
        name="paper_sync",
        overrides=[
            "controller.topology=chain",
            "robots.max_force=40.0",
            "planner.faults=[{robot: 1, time: 1.0, actuator_gain: 0.5}, "
            "{robot: 7, time: 1.0, actuator_gain: 0.0}]",
            "planner.abandon=[{robot: 12, time: 2.0}, {robot: 2, time: 3.0}]",
            "network.drops=[{robot: 10, neighbor: prev, start: 1.0, end: 2.0}, "
            "{robot: 0, neighbor: next, start: 1.0, end: 2.0}]",
        ],
    )
    variant = drawings.three_robot_variant(scenario)
    assert variant.controller.topology == "chain"
    assert variant.robots.max_force == 40.0
    assert variant.robots.initial_position == []
    assert [f.robot for f in variant.planner.faults] == [1]
    assert [a.robot for a in variant.planner.abandon] == [2]
    assert [d.robot for d in variant.network.drops] == [0]
    # The default spacing of 3 robots would put robot 1 on the x axis.
    assert [p.initial for p in variant.formation.phase_deg] == list(
        drawings.VARIANT_PHASES_DEG
    )


@pytest.mark.parametrize(
    "override",
    [
        "robots.max_force=[" + ", ".join(str(50 + i) for i in range(20)) + "]",
        "network.drops=[{robot: 10, neighbor: next, start: 1.0, end: 2.0}]",
    ],
)
def test_scenarios_the_variant_used_to_refuse_are_drawn(override):
    scenario = load_scenario(name="paper_sync", overrides=[override])
    files = drawings.diagram_files("mine", scenario)
    assert [f.stem for f in files] == ["mine", "mine_robot", "mine_full", "mine_fleet"]
    assert _robot_names(files[2].dot) == ["robot_0", "robot_1", "robot_2"]


def test_every_scenario_draws_both_builds_whatever_its_own():
    drawn = {
        build: [
            (f.stem, f.dot)
            for f in drawings.diagram_files("mine", _scenario(4, f"build={build}"))
        ]
        for build in ("fleet", "per_robot")
    }
    assert drawn["fleet"] == drawn["per_robot"]
    files = dict(drawn["fleet"])
    assert list(files) == ["mine", "mine_robot", "mine_full", "mine_fleet"]
    assert _robot_names(files["mine_full"]) == [f"robot_{i}" for i in range(3)]
    assert "name=sync_controller\n" in files["mine_fleet"]
    assert _robot_names(files["mine_fleet"]) == []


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
    stems = ["paper_sync", "paper_sync_robot", "paper_sync_full", "paper_sync_fleet"]
    names = [f"{s}.dot" for s in stems] + [f"{s}.svg" for s in stems]
    assert [line.split(" (")[0] for line in out.splitlines()] == [
        f"wrote {out_dir / name}" for name in names
    ]
    assert out.splitlines()[2].endswith("(paper_sync: full depth, 3 of its 4 robots)")
    assert sorted(os.listdir(out_dir)) == sorted(names)
    assert len(_ring_robots((out_dir / "paper_sync.dot").read_text())) == 4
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
        "paper_sync_fleet.dot",
        "paper_sync_full.dot",
        "paper_sync_robot.dot",
    ]
    assert len(out.splitlines()) == 4
