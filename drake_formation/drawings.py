"""System diagrams of a scenario: DOT text (Graphviz) and SVG rendering.

Whatever the scenario's ``build``, four diagrams are drawn: three of the
per-robot build (the readable form, one sub-Diagram per robot) and one of
the fleet build (the default for running; the same law, one system each
for all robots):

- ``<name>``: the whole closed loop drawn as a ring (:func:`ring_dot`):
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
import html
import math
import os
import re
import shutil
import tempfile

import pydot

from drake_formation.build import NO_EXTERNAL_FORCE, build_diagram
from drake_formation.model import graphs
from drake_formation.model.schedules import Schedule
from drake_formation.scenario import ScenarioError, validate
from drake_formation.scenario.schema import PER_ROBOT_FIELDS
from drake_formation.systems.network import NetworkDelay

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
# The ring drawing (ring_dot), lengths in points: arc length per robot on
# the ring, smallest ring radius, gap from the ring's lowest box to the row
# of other systems and spacing of that row.
RING_SPACING = 76.0
RING_MIN_RADIUS = 130.0
RING_WIDENING = 1.1
ROW_GAP = 80
ROW_SPACING = 190
FONT = "Helvetica"
FONT_SIZE = 12
NOTE_FONT_SIZE = 9
LEGEND_FONT_SIZE = 10
ROBOT_FILL = "#dce8f7"
PLANNER_FILL = "#fbe9c6"
OTHER_FILL = "#eeeeee"
RING_COLOR = "#1f4e99"
SPOKE_COLOR = "#c08a2e"
UNUSED_COLOR = "#999999"
ARROW = "\N{RIGHTWARDS ARROW}"
# First line of every DOT file written.
HEADER = "// Written by `drake-formation diagram`; regenerate it, do not edit."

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


@dataclasses.dataclass(frozen=True)
class Wire:
    """One connection between two direct subsystems of a Diagram, by name.

    A NetworkDelay in between is folded into the wire: ``source`` and
    ``output`` are what feeds the delay, and ``delayed`` is true.
    """

    source: str
    output: str
    destination: str
    input: str
    input_index: int
    delayed: bool


def wires(diagram) -> list[Wire]:
    """Returns the connections among ``diagram``'s direct subsystems, each
    NetworkDelay folded into the wire through it, sorted by destination
    (natural order of names) and input port."""
    feeds = {
        (system.get_name(), int(port)): (source, int(output))
        for (system, port), (source, output) in diagram.connection_map().items()
    }
    delays = {
        system.get_name(): system
        for system in diagram.GetSystems()
        if isinstance(system, NetworkDelay)
    }
    found = []
    for (destination, port), (source, output) in feeds.items():
        if destination in delays:
            continue
        delayed = source.get_name() in delays
        if delayed:
            source, output = feeds[(source.get_name(), 0)]
        system = diagram.GetSubsystemByName(destination)
        found.append(
            Wire(
                source.get_name(),
                source.get_output_port(output).get_name(),
                destination,
                system.get_input_port(port).get_name(),
                port,
                delayed,
            )
        )
    return sorted(found, key=lambda w: (_natural(w.destination), w.input_index))


def _ring_positions(count: int, closed: bool) -> list[tuple[int, int]]:
    """Returns each robot's box centre (points, y up, the ring's centre at
    the origin) on an ellipse RING_WIDENING times wider than tall: robot i
    at 360 (i + 0.5) / count deg counterclockwise from +x, where the default
    formation puts it. An open chain gets one empty slot, at +x, so that
    the gap between its ends shows."""
    slots = count if closed else count + 1
    radius = max(RING_MIN_RADIUS, RING_SPACING * slots / (2 * math.pi))
    offset = 0.5 if closed else 1.0
    angles = [2 * math.pi * (i + offset) / slots for i in range(count)]
    # Whole points: the text must not depend on the last bits of a
    # platform's sin and cos.
    return [
        (round(RING_WIDENING * radius * math.cos(a)), round(radius * math.sin(a)))
        for a in angles
    ]


def _quote(text: str) -> str:
    """Returns ``text`` as a DOT double-quoted string."""
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _ports(group: list[Wire], side: str) -> str:
    """Returns the distinct port names on one ``side`` ("output" or
    "input") of ``group``, in input port order; an input fed through a
    delay is marked."""
    names: dict[str, None] = {}
    for wire in sorted(group, key=lambda w: w.input_index):
        mark = " (delayed)" if wire.delayed and side == "input" else ""
        # A graph's slots are named after the neighbour: one name for all.
        name = re.sub(r"^(neighbor_\w+?)_\d+$", r"\1_<j>", getattr(wire, side))
        names[name + mark] = None
    return ", ".join(names)


def _whom(names, robots: list[str]) -> str:
    """Returns "every robot" if ``names`` are all the ``robots``, else the
    names."""
    names = sorted(set(names), key=_natural)
    return "every robot" if names == robots else ", ".join(names)


def _notes(name: str, group: list[Wire], robots: list[str]) -> list[str]:
    """Returns one line per system that ``group``'s wires join to system
    ``name`` (the robots count as one): "<outputs> of <whom> ->" for what
    ``name`` receives, then "-> <inputs> of <whom>" for what it sends."""
    lines = []
    for sends in (False, True):
        by_other: dict[str, list[Wire]] = {}
        for wire in group:
            if (wire.source == name) == sends:
                other = wire.destination if sends else wire.source
                by_other.setdefault("" if other in robots else other, []).append(wire)
        for part in by_other.values():
            if sends:
                whom = _whom((w.destination for w in part), robots)
                lines.append(f"{ARROW} {_ports(part, 'input')} of {whom}")
            else:
                whom = _whom((w.source for w in part), robots)
                lines.append(f"{_ports(part, 'output')} of {whom} {ARROW}")
    return lines


def _label(name: str, lines: list[str]) -> str:
    """Returns an HTML-like DOT label: ``name`` in bold over small lines."""
    small = "".join(
        f'<BR/><FONT POINT-SIZE="{NOTE_FONT_SIZE}">{html.escape(line)}</FONT>'
        for line in lines
    )
    return f"<<B>{html.escape(name)}</B>{small}>"


def _legend(rows: list[tuple[str, str, str]]) -> str:
    """Returns an HTML-like DOT label: one row per (colour, glyph, text)."""
    cells = "".join(
        f'<TR><TD><FONT COLOR="{color}" POINT-SIZE="{FONT_SIZE}"><B>{glyph}</B>'
        "</FONT></TD>"
        f'<TD ALIGN="LEFT">{html.escape(text)}</TD></TR>'
        for color, glyph, text in rows
    )
    return f'<<TABLE BORDER="0" CELLSPACING="0">{cells}</TABLE>>'


def ring_dot(built, links) -> str:
    """Returns DOT text drawing a per-robot build (``build_diagram``'s
    result ``built``) as a ring: one box per robot sub-Diagram, placed where
    the default formation puts the robot, the planner at the centre, the
    other systems in a row below.

    Edges: one per pair of robots that read each other (both arrowheads;
    dashed grey where ``links``, ``graphs.ring_links``, zeroes the link, as at
    the open end of a chain), one from the planner to each robot, and the
    wires among the systems of the row. The wires between the row and the
    robots or the planner are not drawn (one per robot would cross the
    ring): the row's boxes list them. A legend names the ports that the
    ring's and the planner's edges join. Positions are fixed
    (``layout=nop``, i.e. ``neato -n``), so that any Graphviz program draws
    the same picture.
    """
    diagram = built.diagram
    robots = [robot.get_name() for robot in built.robots]
    index = {name: i for i, name in enumerate(robots)}
    planner = built.planner.get_name()
    # Delays are folded into the wires; the zeros into the robots' external
    # force inputs are left out (they would add a box and n wires).
    systems = [
        system
        for system in diagram.GetSystems()
        if not isinstance(system, NetworkDelay)
        and system.get_name() != NO_EXTERNAL_FORCE
    ]
    # A scalar-type template's instantiation is named Name_[float].
    kinds = {
        system.get_name(): type(system).__name__.split(
            "_\N{MATHEMATICAL BOLD SCRIPT CAPITAL T}"
        )[0]
        for system in systems
    }
    row = [name for name in kinds if name != planner and name not in index]
    ring: dict[tuple[str, str], list[Wire]] = {}
    spokes, drawn = [], []
    listed: dict[str, list[Wire]] = {name: [] for name in [planner, *row]}
    for wire in wires(diagram):
        if wire.source == NO_EXTERNAL_FORCE:
            continue
        if wire.source in index and wire.destination in index:
            pair = tuple(sorted((wire.source, wire.destination), key=index.get))
            ring.setdefault(pair, []).append(wire)
        elif wire.source == planner and wire.destination in index:
            spokes.append(wire)
        elif wire.source in row and wire.destination in row:
            drawn.append(wire)
        elif wire.source in row or wire.destination in row:
            listed[wire.source if wire.source in row else wire.destination].append(wire)
        else:
            listed[planner].append(wire)  # a robot straight into the planner

    positions = dict(zip(robots, _ring_positions(len(robots), all(links)), strict=True))
    row_y = min(y for _, y in positions.values()) - ROW_GAP
    for k, name in enumerate(row):
        positions[name] = (round((k - (len(row) - 1) / 2) * ROW_SPACING), row_y)
    positions[planner] = (0, 0)
    fills = {planner: PLANNER_FILL} | dict.fromkeys(robots, ROBOT_FILL)
    lines = [
        f"digraph {_quote(diagram.get_name())} {{",
        "layout=nop",  # the positions below are final, in points (neato -n)
        "outputorder=edgesfirst",  # edges pass under the boxes
        f"fontname={FONT}",
        f"fontsize={LEGEND_FONT_SIZE}",
        f'node [shape=box, style="rounded,filled", fontname={FONT}, '
        f'fontsize={FONT_SIZE}, margin="0.06,0.03", width=0.5, height=0.3]',
        f'edge [arrowsize=0.6, color="{SPOKE_COLOR}"]',
    ]
    for name in [planner, *robots, *row]:
        notes = (
            [] if name in index else [kinds[name], *_notes(name, listed[name], robots)]
        )
        x, y = positions[name]
        lines.append(
            f"{_quote(name)} [label={_label(name, notes)}, "
            f'pos="{x},{y}", fillcolor="{fills.get(name, OTHER_FILL)}"]'
        )
    for name in dict.fromkeys(w.destination for w in spokes):
        lines.append(f"{_quote(planner)} -> {_quote(name)}")
    for (a, b), group in ring.items():
        lines.append(_ring_edge(a, b, group, index, links))
    for source, destination in dict.fromkeys((w.source, w.destination) for w in drawn):
        lines.append(f"{_quote(source)} -> {_quote(destination)}")
    legend = []
    if ring:
        group = [wire for part in ring.values() for wire in part]
        legend.append(
            (
                RING_COLOR,
                "\N{LEFT RIGHT ARROW}",
                f"{_ports(group, 'output')} of each robot {ARROW} "
                f"{_ports(group, 'input')} of its neighbours",
            )
        )
    if spokes:
        legend.append(
            (
                SPOKE_COLOR,
                ARROW,
                f"{planner} {ARROW} {_ports(spokes, 'input')} of "
                f"{_whom((w.destination for w in spokes), robots)}",
            )
        )
    if not all(links):
        legend.append(
            (UNUSED_COLOR, "- -", "wired, but zeroed by the law: the open chain's ends")
        )
    lines += [f"label={_legend(legend)}", "}"]
    return f"{HEADER}\n" + "\n".join(lines) + "\n"


def _ring_edge(a: str, b: str, group: list[Wire], index: dict, links) -> str:
    """Returns the DOT edge statement of the wires ``group`` between robots
    ``a`` and ``b`` (``index``: robot name to ring position): both
    arrowheads if each reads the other, dashed grey if ``links`` zeroes
    every link between them."""
    i, j, n = index[a], index[b], len(index)
    # Link k joins robots k and k + 1 (mod n).
    between = [links[k] for k, m in ((i, j), (j, i)) if (k + 1) % n == m]
    directions = {(wire.source, wire.destination) for wire in group}
    unused = bool(between) and not any(between)
    style = [f'color="{UNUSED_COLOR if unused else RING_COLOR}"', "penwidth=1.6"]
    if unused:
        style.append("style=dashed")
    if len(directions) == 2:
        style.append("dir=both")
    elif (a, b) not in directions:
        a, b = b, a
    return f"{_quote(a)} -> {_quote(b)} [{', '.join(style)}]"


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
        first = f"digraph {_quote(diagram.get_name())} {{"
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
