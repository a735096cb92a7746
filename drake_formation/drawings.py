"""System diagrams of a scenario: DOT text (Graphviz) and SVG rendering.

For a per-robot scenario (``build: per_robot``) three diagrams are drawn:

- ``<name>``: the whole closed loop with every robot collapsed to one box
  (``GetGraphvizString(max_depth=1)``), readable for 20 robots;
- ``<name>_robot``: the inside of ``robot_0`` (plant, synchronous and heading
  controllers, telemetry multiplexer);
- ``<name>_full``: the closed loop at full depth, drawn for the scenario
  itself if it has at most :data:`FULL_DEPTH_ROBOTS` robots, otherwise for its
  3-robot variant (:func:`three_robot_variant`), as 20 expanded robots do not
  fit on a page.

A fleet scenario (``build: fleet``) has no sub-Diagrams; only ``<name>`` is
drawn, and it is already at full depth.

Drake numbers its graph nodes by system id, which depends on how many
systems the process created before, and lists edges in the order of the
systems' memory addresses; :func:`normalize_dot` renumbers the ids in order
of declaration and sorts the edges, so the same scenario gives the same text
in any process. Functions here return text or bytes and print nothing;
rendering needs Graphviz's ``dot`` program.
"""

import copy
import dataclasses
import os
import re
import shutil
import tempfile

import pydot

from drake_formation.build import build_diagram
from drake_formation.model.schedules import Schedule
from drake_formation.scenario import (
    ScenarioError,
    validate,
)

# Largest robot count drawn at full depth as is; larger scenarios are drawn
# at full depth through their 3-robot variant.
FULL_DEPTH_ROBOTS = 3
# The 3-robot variant's constant angles, deg: evenly spaced and 15 deg or
# more off the axes (the default 60, 180, 300 puts robot 1 on the x axis,
# where the inverse_shape coupling is singular).
VARIANT_PHASES_DEG = (15.0, 135.0, 255.0)
# The Graphviz program that lays out and renders the diagrams.
LAYOUT_PROGRAM = "dot"
# First line of every DOT file written.
HEADER = "// Written by `drake-formation diagram`; regenerate it, do not edit."

# Graph, cluster, node and edge identifiers that carry a Drake system id:
# `digraph _26`, `cluster26diagram`, `clusters7in`, `s7`, `s7in`, `s7out`.
_ID = re.compile(r"(?<![\w.])(_|clusters|cluster|s)(\d+)(diagram|subsystems|in|out)?\b")
# Lines that hold identifiers (the rest is label text, left alone).
_STRUCTURAL = re.compile(r"^(digraph |subgraph |\S+ \[shape=|\S+ -> \S+)")
_EDGE_STATEMENT = re.compile(r"^(\S+) -> (\S+)(.*)$")
_NODE = re.compile(r"^(\S+) \[shape=")
_NAME = re.compile(r"^name=(.*)$")
_EDGE = re.compile(r"^(\w+):\w+:e -> (\w+):\w+:w$")
_ROBOT_NAME = re.compile(r"robot_\d+")
# What a file name may hold; other characters of a scenario name become `_`.
_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]")


class GraphvizNotFoundError(Exception):
    """Graphviz's layout program is not installed (not on PATH)."""


class GraphvizError(Exception):
    """Graphviz failed to render a diagram."""


@dataclasses.dataclass(frozen=True)
class DiagramFile:
    """One diagram to write: ``<stem>.dot`` holds ``dot``, ``<stem>.svg`` its
    rendering."""

    stem: str
    dot: str
    description: str


def normalize_dot(text: str) -> str:
    """Returns Drake's DOT text made independent of process state.

    Drake names graph nodes by system id, which depends on how many systems
    the process made before, and lists a diagram's edges in the order of the
    systems' addresses in memory. Here the ids are renumbered 1, 2, ... in
    order of declaration, and each run of edges of one kind (connections,
    exported inputs, exported outputs) is sorted by destination, then source.
    Only identifier lines (graph, subgraph, node and edge statements) are
    rewritten; labels are left as they are.
    """
    lines = text.splitlines()
    numbers: dict[str, int] = {}

    def renumber(match: re.Match) -> str:
        prefix, number, suffix = match.groups()
        return f"{prefix}{numbers[number]}{suffix or ''}"

    edges = [k for k, line in enumerate(lines) if _EDGE_STATEMENT.match(line)]
    declarations = [
        k
        for k, line in enumerate(lines)
        if _STRUCTURAL.match(line) and not _EDGE_STATEMENT.match(line)
    ]
    # Ids in declaration order; any id that only an edge names comes after,
    # in the order of the raw ids (the order the systems were made in).
    for k in declarations:
        for match in _ID.finditer(lines[k]):
            numbers.setdefault(match.group(2), len(numbers) + 1)
    rest = {m.group(2) for k in edges for m in _ID.finditer(lines[k])}
    for number in sorted(rest - set(numbers), key=int):
        numbers[number] = len(numbers) + 1
    for k in declarations + edges:
        lines[k] = _ID.sub(renumber, lines[k])
    # Sort each run of consecutive edge lines of the same kind.
    runs: list[list[int]] = []
    for k in edges:
        kind = _EDGE_STATEMENT.match(lines[k]).group(3)
        last = runs[-1][-1] if runs else None
        if (
            last is not None
            and last == k - 1
            and _EDGE_STATEMENT.match(lines[last]).group(3) == kind
        ):
            runs[-1].append(k)
        else:
            runs.append([k])
    for run in runs:
        ordered = sorted((lines[k] for k in run), key=_edge_key)
        for k, line in zip(run, ordered, strict=True):
            lines[k] = line
    return "\n".join(lines) + "\n"


def _natural(text: str) -> tuple:
    """Returns a sort key that orders the numbers in ``text`` by value."""
    return tuple(
        (0, int(part), "") if part.isdigit() else (1, 0, part)
        for part in re.split(r"(\d+)", text)
        if part
    )


def _edge_key(line: str) -> tuple:
    source, destination, rest = _EDGE_STATEMENT.match(line).groups()
    return _natural(destination), _natural(source), rest


def _node_names(text: str) -> dict[str, str]:
    """Returns {node id: system name} of the node statements of DOT text."""
    names, node = {}, None
    for line in text.splitlines():
        match = _NODE.match(line)
        if match:
            node = match.group(1)
        elif line.startswith(("subgraph ", "label=")):
            node = None  # a cluster's label names the cluster, not a node
        elif node is not None and (match := _NAME.match(line)):
            names[node] = match.group(1)
            node = None
    return names


def _ring_layout(text: str) -> str:
    """Returns DOT text whose robot-to-robot edges do not constrain the
    ranking, so that ``dot`` stacks the robots in one column between the
    planner and the telemetry instead of a staircase around the ring."""
    robots = {
        node for node, name in _node_names(text).items() if _ROBOT_NAME.fullmatch(name)
    }
    lines = text.splitlines()
    for k, line in enumerate(lines):
        match = _EDGE.match(line)
        if match and match.group(1) in robots and match.group(2) in robots:
            lines[k] = f"{line} [constraint=false]"
    return "\n".join(lines) + "\n"


def _finish(text: str, name: str) -> str:
    """Returns DOT text with the header line and the graph named ``name``
    (the title of the SVG) instead of by number."""
    first, rest = text.split("\n", 1)
    if re.fullmatch(r"digraph _\d+ \{", first):
        first = f'digraph "{name}" {{'
    return f"{HEADER}\n{first}\n{rest}"


def _per_robot(scenario):
    """Returns the scenario drawn with robots as sub-Diagrams."""
    return scenario.build != "fleet"


def overview_dot(scenario) -> str:
    """Returns the DOT text of the whole diagram, robots collapsed to one box
    each (``max_depth=1``)."""
    diagram = build_diagram(scenario).diagram
    text = normalize_dot(diagram.GetGraphvizString(max_depth=1))
    if _per_robot(scenario):
        text = _ring_layout(text)
    return _finish(text, diagram.get_name())


def robot_dot(scenario, robot: int = 0) -> str:
    """Returns the DOT text of the inside of ``robot_<robot>``."""
    if not _per_robot(scenario):
        raise ScenarioError(
            "build = fleet has no robot sub-Diagrams; use build = per_robot"
        )
    count = scenario.robots.count
    if not (isinstance(robot, int) and 0 <= robot < count):
        raise ValueError(f"robot must be in [0, {count}), got {robot!r}")
    diagram = build_diagram(scenario).robots[robot]
    return _finish(normalize_dot(diagram.GetGraphvizString()), diagram.get_name())


def three_robot_variant(scenario):
    """Returns a copy of ``scenario`` with 3 robots: the first three robots'
    values of every per-robot field, constant angles
    :data:`VARIANT_PHASES_DEG` and the planner events of those robots.

    The structure of the diagram (systems, ports, wiring) is that of the
    scenario; only the ring is shorter.
    """
    n = FULL_DEPTH_ROBOTS
    variant = copy.deepcopy(scenario)
    robots, controller = variant.robots, variant.controller
    robots.count = n
    robots.mass = [float(m) for m in scenario.masses()[:n]]
    robots.rotational_inertia = [float(i) for i in scenario.rotational_inertias()[:n]]
    robots.initial_position = [list(p) for p in robots.initial_position[:n]]
    if isinstance(robots.initial_heading_deg, list):
        robots.initial_heading_deg = robots.initial_heading_deg[:n]
    controller.K_r = [float(k) for k in scenario.K_r_values()[:n]]
    if isinstance(controller.initial_mass_estimate, list):
        controller.initial_mass_estimate = controller.initial_mass_estimate[:n]
    variant.formation.phase_deg = [Schedule(initial=p) for p in VARIANT_PHASES_DEG]
    variant.planner.faults = [f for f in variant.planner.faults if f.robot < n]
    variant.planner.abandon = [a for a in variant.planner.abandon if a.robot < n]
    try:
        validate(variant)
    except ScenarioError as error:
        raise ScenarioError(
            f"cannot make the {n}-robot variant for the full-depth diagram: {error}"
        ) from error
    return variant


def full_depth_dot(scenario) -> str:
    """Returns the DOT text of the whole diagram at full depth, of the
    scenario if it has at most :data:`FULL_DEPTH_ROBOTS` robots, else of its
    :func:`three_robot_variant`."""
    if scenario.robots.count > FULL_DEPTH_ROBOTS:
        scenario = three_robot_variant(scenario)
    diagram = build_diagram(scenario).diagram
    return _finish(normalize_dot(diagram.GetGraphvizString()), diagram.get_name())


def file_stem(name: str) -> str:
    """Returns a scenario name made safe as a file name."""
    stem = _UNSAFE.sub("_", name).lstrip(".")
    return stem or "scenario"


def diagram_files(name: str, scenario) -> list[DiagramFile]:
    """Returns the diagrams of one scenario, named after ``name``."""
    stem = file_stem(name)
    n = scenario.robots.count
    if not _per_robot(scenario):
        return [
            DiagramFile(
                stem,
                overview_dot(scenario),
                f"{name}: the fleet build, {n} robots in each system",
            )
        ]
    full = (
        f"{n} robots"
        if n <= FULL_DEPTH_ROBOTS
        else f"{FULL_DEPTH_ROBOTS} of its {n} robots"
    )
    return [
        DiagramFile(stem, overview_dot(scenario), f"{name}: {n} robots, collapsed"),
        DiagramFile(f"{stem}_robot", robot_dot(scenario), f"{name}: inside robot_0"),
        DiagramFile(
            f"{stem}_full", full_depth_dot(scenario), f"{name}: full depth, {full}"
        ),
    ]


def distinct_diagram_files(scenarios: dict) -> tuple[list[DiagramFile], dict]:
    """Returns (the files of every scenario whose diagrams differ from those
    of every scenario before it, {skipped name: name whose diagrams it
    shares}).

    The drawings show structure, not gains, so scenarios that differ only
    in numbers (e.g. paper_sync and paper_nonsync) share theirs.
    """
    files, skipped, seen = [], {}, {}
    for name, scenario in scenarios.items():
        mine = diagram_files(name, scenario)
        key = tuple(f.dot for f in mine)
        if key in seen:
            skipped[name] = seen[key]
            continue
        seen[key] = name
        files.extend(mine)
    stems = [f.stem for f in files]
    for stem in stems:
        if stems.count(stem) > 1:
            raise ScenarioError(f"two scenarios give the same file name {stem!r}")
    return files, skipped


def graphviz_missing_message(program: str = LAYOUT_PROGRAM) -> str:
    """Returns the one-line message for a missing Graphviz program."""
    return (
        f"Graphviz's `{program}` program is not on PATH, so no .svg was written; "
        f"install Graphviz (Debian/Ubuntu: `apt-get install graphviz`, or run "
        f"`bash scripts/setup.sh` as root; macOS: `brew install graphviz`)"
    )


def graphviz_available(program: str = LAYOUT_PROGRAM) -> bool:
    """Returns whether Graphviz's ``program`` is on PATH."""
    return shutil.which(program) is not None


def render_svg(dot: str, *, program: str = LAYOUT_PROGRAM) -> bytes:
    """Returns the SVG rendering of DOT text by Graphviz's ``program``.

    The text goes to Graphviz as it is (through a temporary file and
    ``pydot.call_graphviz``), not parsed and rewritten by pydot.

    Raises:
        GraphvizNotFoundError: ``program`` is not installed.
        GraphvizError: Graphviz failed; the message is its first error line.
    """
    if not graphviz_available(program):
        raise GraphvizNotFoundError(graphviz_missing_message(program))
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "diagram.dot")
        with open(path, "w", encoding="utf-8") as file:
            file.write(dot)
        stdout, stderr, process = pydot.call_graphviz(
            program=program, arguments=["-Tsvg", path], working_dir=folder
        )
    if process.returncode != 0:
        lines = (stderr or b"").decode("utf-8", "replace").strip().splitlines()
        detail = lines[0] if lines else f"exit code {process.returncode}"
        raise GraphvizError(f"Graphviz `{program}` failed: {detail}")
    return stdout
