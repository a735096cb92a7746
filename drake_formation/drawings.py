"""System diagrams of a scenario: DOT text (Graphviz) and SVG rendering.

Whatever the scenario's ``build``, four diagrams are drawn: three of the
per-robot build (the readable form, one sub-Diagram per robot) and one of
the fleet build (the default for running; the same law, one system each
for all robots):

- ``<name>``: the whole closed loop drawn as a ring
  (:func:`drake_formation.ring_drawing.ring_dot`):
  one box per robot where the formation puts it, the planner at the
  centre, readable for 20 robots at about 800 px wide;
- ``<name>_robot``: the inside of ``robot_0`` (plant, synchronous and heading
  controllers, telemetry multiplexer);
- ``<name>_full``: the closed loop at full depth, drawn for the scenario
  itself if it has at most :data:`FULL_DEPTH_ROBOTS` robots, otherwise for its
  3-robot variant (:func:`three_robot_variant`), as 20 expanded robots do not
  fit on a page;
- ``<name>_fleet``: the fleet build, which has no sub-Diagrams and so is
  drawn at full depth for any number of robots.

Every drawing but the ring is Drake's own (with each class named without
its module path, for narrower boxes). Drake numbers its graph nodes by
system id, which depends on how many systems the process created before,
and lists edges in the order of the systems' memory addresses;
:func:`normalize_dot` renumbers the ids in order of declaration and sorts
the edges, so the same scenario gives the same text in any process. The
ring is written from system and port names with whole-point positions, so
it is the same text everywhere too. Functions here return text or bytes and
print nothing; rendering needs Graphviz's ``dot`` program.
"""

import copy
import dataclasses
import os
import re
import shutil
import tempfile

import pydot

from drake_formation.build import build_diagram
from drake_formation.model import graphs
from drake_formation.model.schedules import Schedule
from drake_formation.ring_drawing import HEADER, natural_key, quote_id, ring_dot
from drake_formation.scenario import ScenarioError, validate
from drake_formation.scenario.schema import PER_ROBOT_FIELDS

# Largest robot count drawn at full depth as is; larger scenarios are drawn
# at full depth through their 3-robot variant.
FULL_DEPTH_ROBOTS = 3
# The 3-robot variant's constant angles, deg: evenly spaced and 15 deg or
# more off the axes (the default 60, 180, 300 puts robot 1 on the x axis,
# where the inverse_shape coupling is singular).
VARIANT_PHASES_DEG = (15.0, 135.0, 255.0)
# The Graphviz program run to render the diagrams. The ring's DOT names its
# own engine (`layout=nop`: the positions it gives, as `neato -n`), which
# Graphviz takes over the program's.
LAYOUT_PROGRAM = "dot"

# Graph, cluster, node and edge identifiers that carry a Drake system id:
# `digraph _26`, `cluster26diagram`, `clusters7in`, `s7`, `s7in`, `s7out`.
_ID = re.compile(r"(?<![\w.])(_|clusters|cluster|s)(\d+)(diagram|subsystems|in|out)?\b")
# Lines that hold identifiers (the rest is label text, left alone).
_STRUCTURAL = re.compile(r"^(digraph |subgraph |\S+ \[shape=|\S+ -> \S+)")
_EDGE_STATEMENT = re.compile(r"^(\S+) -> (\S+)(.*)$")
# A system's class in Drake's labels, with its module path and, for a
# scalar-type template's instantiation, its type:
# `<B>drake_formation.systems.planner.FormationPlanner_[float]</B>`.
_CLASS = re.compile(r"<B>(?:\w+\.)+(\w+?)(?:_\[float\])?</B>")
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


def _edge_key(line: str) -> tuple:
    source, destination, rest = _EDGE_STATEMENT.match(line).groups()
    return natural_key(destination), natural_key(source), rest


def drake_dot(diagram, max_depth: int | None = None) -> str:
    """Returns Drake's DOT text of ``diagram`` (``GetGraphvizString``, to
    ``max_depth`` levels of sub-Diagrams if given) made independent of the
    process (:func:`normalize_dot`), the graph named after the diagram (the
    title of the SVG) instead of by number, each system's class without its
    module path (narrower boxes), and the header line first."""
    depth = {} if max_depth is None else {"max_depth": max_depth}
    text = _CLASS.sub(r"<B>\1</B>", normalize_dot(diagram.GetGraphvizString(**depth)))
    first, rest = text.split("\n", 1)
    if re.fullmatch(r"digraph _\d+ \{", first):
        first = f"digraph {quote_id(diagram.get_name())} {{"
    return f"{HEADER}\n{first}\n{rest}"


def _built_as(scenario, build):
    """Returns ``scenario`` with ``build`` (the drawings choose their own)."""
    return dataclasses.replace(scenario, build=build)


def overview_dot(scenario) -> str:
    """Returns the DOT text of the per-robot build with every robot
    collapsed to one box: the ring drawing of :func:`ring_dot`."""
    built = build_diagram(_built_as(scenario, "per_robot"))
    n, topology = scenario.robots.count, scenario.controller.topology
    # A graph's robots sit on the closed ring too; its chords are wires
    # between robots like the ring's.
    links = [1.0] * n if topology == "graph" else graphs.ring_links(n, topology)
    return ring_dot(built, links)


def fleet_dot(scenario) -> str:
    """Returns the DOT text of the fleet build: Drake's own drawing, which
    at ``max_depth=1`` is already full depth."""
    return drake_dot(build_diagram(_built_as(scenario, "fleet")).diagram, max_depth=1)


def robot_dot(scenario, robot: int = 0) -> str:
    """Returns the DOT text of the inside of ``robot_<robot>`` of the
    per-robot build."""
    count = scenario.robots.count
    if not (isinstance(robot, int) and 0 <= robot < count):
        raise ValueError(f"robot must be in [0, {count}), got {robot!r}")
    return drake_dot(build_diagram(_built_as(scenario, "per_robot")).robots[robot])


def three_robot_variant(scenario):
    """Returns a copy of ``scenario`` cut to its first
    :data:`FULL_DEPTH_ROBOTS` robots.

    Every per-robot field (``PER_ROBOT_FIELDS`` of the schema) that lists
    robots.count entries keeps its first entries; one number (and an empty
    list) stays as it is. Events (any section's list of items with a
    ``robot``: faults, abandonments, link drops) of the robots cut off are
    dropped. An empty ``formation.phase_deg`` becomes
    :data:`VARIANT_PHASES_DEG`, since the default spacing of 3 robots puts
    one on an axis. A graph keeps its edges among the robots kept, with the
    three robots' ring edges added while fewer than two join them (two
    connect three). Everything else (topology, build, gains) is kept, so
    the structure of the diagram is that of the scenario with a shorter ring.

    Raises:
        ScenarioError: the cut scenario is not valid.
    """
    n, count = FULL_DEPTH_ROBOTS, scenario.robots.count
    variant = copy.deepcopy(scenario)
    variant.robots.count = n
    for path in PER_ROBOT_FIELDS:
        section, name = path.split(".")
        part = getattr(variant, section)
        value = getattr(part, name)
        if isinstance(value, list) and len(value) == count:
            setattr(part, name, value[:n])
    if not variant.formation.phase_deg:
        variant.formation.phase_deg = [Schedule(initial=p) for p in VARIANT_PHASES_DEG]
    if variant.controller.topology == "graph":
        edges = [e for e in variant.controller.edges if max(e) < n]
        for i in range(n):
            pair = [i, (i + 1) % n]
            if len(edges) < 2 and set(pair) not in [set(e) for e in edges]:
                edges.append(pair)
        variant.controller.edges = edges
    for section in dataclasses.fields(variant):
        part = getattr(variant, section.name)
        if not dataclasses.is_dataclass(part):
            continue
        for field in dataclasses.fields(part):
            value = getattr(part, field.name)
            if value and isinstance(value, list) and hasattr(value[0], "robot"):
                setattr(part, field.name, [e for e in value if e.robot < n])
    try:
        validate(variant)
    except ScenarioError as error:
        raise ScenarioError(
            f"cannot make the {n}-robot variant for the full-depth diagram: {error}"
        ) from error
    return variant


def full_depth_dot(scenario) -> str:
    """Returns the DOT text of the per-robot build at full depth, of the
    scenario if it has at most :data:`FULL_DEPTH_ROBOTS` robots, else of its
    :func:`three_robot_variant`."""
    if scenario.robots.count > FULL_DEPTH_ROBOTS:
        scenario = three_robot_variant(scenario)
    return drake_dot(build_diagram(_built_as(scenario, "per_robot")).diagram)


def file_stem(name: str) -> str:
    """Returns a scenario name made safe as a file name."""
    stem = _UNSAFE.sub("_", name).lstrip(".")
    return stem or "scenario"


def diagram_files(name: str, scenario) -> list[DiagramFile]:
    """Returns the diagrams of one scenario, named after ``name``."""
    stem = file_stem(name)
    n = scenario.robots.count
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
        DiagramFile(
            f"{stem}_fleet",
            fleet_dot(scenario),
            f"{name}: the fleet build, {n} robots in each system",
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
