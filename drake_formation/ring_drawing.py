"""The closed loop drawn as a ring (DOT): one box per robot where the
formation puts it, the planner at the centre, the wires between them as
Drake's per-robot diagram has them (:func:`wires`), positions in whole
points so that the text is the same in every process."""

import dataclasses
import html
import math
import re

from drake_formation.systems.network import NetworkDelay
from drake_formation.wiring import NO_EXTERNAL_FORCE

# The first line of every DOT file written.
HEADER = "// Written by `drake-formation diagram`; regenerate it, do not edit."


def natural_key(text: str) -> tuple:
    """Returns a sort key that orders the numbers in ``text`` by value."""
    return tuple(
        (0, int(part), "") if part.isdigit() else (1, 0, part)
        for part in re.split(r"(\d+)", text)
        if part
    )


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
    return sorted(found, key=lambda w: (natural_key(w.destination), w.input_index))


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


def quote_id(text: str) -> str:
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
    names = sorted(set(names), key=natural_key)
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
        f"digraph {quote_id(diagram.get_name())} {{",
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
            f"{quote_id(name)} [label={_label(name, notes)}, "
            f'pos="{x},{y}", fillcolor="{fills.get(name, OTHER_FILL)}"]'
        )
    for name in dict.fromkeys(w.destination for w in spokes):
        lines.append(f"{quote_id(planner)} -> {quote_id(name)}")
    for (a, b), group in ring.items():
        lines.append(_ring_edge(a, b, group, index, links))
    for source, destination in dict.fromkeys((w.source, w.destination) for w in drawn):
        lines.append(f"{quote_id(source)} -> {quote_id(destination)}")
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
    return f"{quote_id(a)} -> {quote_id(b)} [{', '.join(style)}]"
