"""Who reads whom: the neighbour graph of the law (a ring, an open chain or
any connected undirected graph; docs/equations.md section 11.13), its
edges and slots, and its repair when robots are abandoned. No Drake here.
"""

import typing

import numpy as np

# The choices the law offers; the scenario schema and the systems check
# against these.
# Neighbour graph: a ring, an open chain (Remark 2), or any connected
# undirected graph given by its edges (docs/equations.md section 11.13).
TOPOLOGIES = ("ring", "chain", "graph")


class Graph(typing.NamedTuple):
    """Who reads whom (docs/equations.md section 11.13), for n robots.

    neighbor: (n, D) int, the robot robot i's k-th neighbour slot reads
        (padding slots: robot i itself, with link 0).
    link: (n, D) 1 where the slot's link exists, 0 where it is cut (the
        chain's ends, Remark 2), where it waits for a repair, or where the
        slot pads robot i's row to D; (..., n, D) from :meth:`repaired`.
    owned: (n, D) bool, whether robot i is the first robot of the slot's
        edge (its eps is z_i - z_j).
    edges: (m, 2) int, each edge's (first, second) robot: the topology's,
        sorted by the first (stably), then the repair's (section 11.14):
        the order of :func:`fleet_sync_errors`.
    edge_link: (m,) the edges' links; (..., m) from :meth:`repaired`.
    edge_slot: (m,) int, the edge's slot in its first robot's row.
    repair_slot: (n, D) bool, whether the slot waits for a repair (the
        repair's, and with a repair the chain's cut link).
    edge_cut: (m,) bool, whether the topology cuts the edge (the chain's
        link from robot n-1 to robot 0; a repair may link it).
    adjacency: per robot, the robots its linked edges join it to (the
        topology's, not the repair's).
    repair: whether the links follow :meth:`repaired` (planner.repair).

    A robot's slots hold the edges it is the second robot of, then those it
    is the first of, each in edge order, then the repair's: the ring's are
    robot i-1, then i+1, and a ring given as the edges [i, i+1] gets the
    same slots.
    """

    neighbor: np.ndarray
    link: np.ndarray
    owned: np.ndarray
    edges: np.ndarray
    edge_link: np.ndarray
    edge_slot: np.ndarray
    repair_slot: np.ndarray
    edge_cut: np.ndarray
    adjacency: tuple
    repair: bool = False

    def slot_owned(self):
        """``owned`` as :func:`sync_error_terms` takes it: a bool per slot
        where every robot agrees, else the slot's (n,) 0/1 floats."""
        out = []
        for column in self.owned.T:
            if column.all() or not column.any():
                out.append(bool(column.all()))
            else:
                out.append(column.astype(float))
        return tuple(out)

    def row(self, i: int):
        """Robot i's real slots (padding dropped): (neighbour, link, owned)
        per slot, in slot order."""
        return [
            (int(j), float(link), bool(mine))
            for j, link, mine, later in zip(
                self.neighbor[i],
                self.link[i],
                self.owned[i],
                self.repair_slot[i],
                strict=True,
            )
            if not (j == i and link == 0.0 and not mine and not later)
        ]

    def repaired_row(self, i: int, active) -> list:
        """Robot i's slot links (floats) when it sees the robots' ``active``
        flags (n,) (1 active): 0 for every slot if robot i is inactive,
        else 1 for a slot whose robot is active and joined to robot i by a
        linked path whose inner robots are all inactive (the graph with the
        inactive robots removed and their neighbours linked to each other;
        the ring closes around a gap), 0 for the others (section 11.14)."""
        if not active[i]:
            return [0.0] * self.link.shape[1]
        inactive = {j for j, flag in enumerate(active) if not flag}
        reached = _reachable(i, self.adjacency, inactive) - inactive
        return [
            1.0 if j in reached and (link > 0.0 or later) else 0.0
            for j, link, later in zip(
                self.neighbor[i], self.link[i], self.repair_slot[i], strict=True
            )
        ]

    def repaired(self, active) -> "Graph":
        """This graph with the links of :meth:`repaired_row` for every robot
        at the flags ``active`` (..., n) that all robots see: ``link``
        (..., n, D) and ``edge_link`` (..., m)."""
        active = np.asarray(active, dtype=float)
        flat = active.reshape(-1, active.shape[-1])
        link = np.empty((len(flat), *self.link.shape))
        known = {}
        for k, flags in enumerate(flat):
            key = flags.tobytes()
            if key not in known:
                known[key] = [self.repaired_row(i, flags) for i in range(len(flags))]
            link[k] = known[key]
        edge_link = link[:, self.edges[:, 0], self.edge_slot]
        shape = active.shape[:-1]
        return self._replace(
            link=link.reshape(*shape, *self.link.shape),
            edge_link=edge_link.reshape(*shape, len(self.edges)),
        )

    def tile(self, copies: int, block: int) -> "Graph":
        """Returns ``copies`` copies of this graph of ``block`` robots side
        by side (robots copy after copy; no edge across copies)."""
        offsets = block * np.arange(copies)
        return Graph(
            neighbor=(self.neighbor[None] + offsets[:, None, None]).reshape(
                -1, self.neighbor.shape[1]
            ),
            link=np.tile(self.link, (copies, 1)),
            owned=np.tile(self.owned, (copies, 1)),
            edges=(self.edges[None] + offsets[:, None, None]).reshape(-1, 2),
            edge_link=np.tile(self.edge_link, copies),
            edge_slot=np.tile(self.edge_slot, copies),
            repair_slot=np.tile(self.repair_slot, (copies, 1)),
            edge_cut=np.tile(self.edge_cut, copies),
            adjacency=tuple(
                tuple(j + offset for j in row)
                for offset in offsets
                for row in self.adjacency
            ),
            repair=self.repair,
        )


def ring_links(count: int, topology: str):
    """Returns link_next (count,): 1 where robot i is linked to robot i+1.

    A ring links every robot to the next modulo n; an open chain (Remark 2)
    drops the link from robot n-1 back to robot 0.
    """
    if topology not in ("ring", "chain"):
        raise ValueError(
            f"controller.topology must be ring or chain here, got {topology!r}"
        )
    links = np.ones(count)
    if topology == "chain":
        links[-1] = 0.0
    return links


def neighbor_graph(count: int, topology: str, edges=(), repairable=None) -> Graph:
    """Returns the :class:`Graph` of ``count`` robots linked by
    ``topology``: ``ring`` (robot i to i+1 modulo n), ``chain`` (the ring
    with the link from robot n-1 to robot 0 cut, Remark 2: its eps held at
    0) or ``graph``, whose ``edges`` [[i, j], ...] (undirected, each once,
    i != j; validated by the scenario) are oriented as given: the edge's
    eps is z_i - z_j.

    ``repairable``: None, no repair; else the robots that may be abandoned
    (planner.repair, section 11.14). Every robot then also gets a slot,
    with link 0 until a repair, for each robot a linked path through
    repairable robots joins it to (the repair's edges [i, j], i < j, after
    the topology's)."""
    if topology not in TOPOLOGIES:
        raise ValueError(
            f"controller.topology must be one of {TOPOLOGIES}, got {topology!r}"
        )
    if topology == "graph":
        edges = np.asarray(edges, dtype=int).reshape(-1, 2)
        edges = edges[np.argsort(edges[:, 0], kind="stable")]
        links = np.ones(len(edges))
    else:
        robots = np.arange(count)
        edges = np.stack([robots, (robots + 1) % count], axis=1)
        links = ring_links(count, topology)
    adjacency = [[] for _ in range(count)]
    for (first, second), link in zip(edges, links, strict=True):
        if link > 0.0:
            adjacency[first].append(int(second))
            adjacency[second].append(int(first))
    extra = []
    if repairable is not None:
        passable, known = set(repairable), {frozenset(e) for e in edges.tolist()}
        for i in range(count):
            for j in sorted(_reachable(i, adjacency, passable)):
                if j > i and frozenset((i, j)) not in known:
                    extra.append((i, j))
    slots = [[] for _ in range(count)]
    edge_slot = []
    for block, later in ((edges.tolist(), False), (extra, True)):
        for first, second in block:
            slots[second].append((first, False, later))
        for first, second in block:
            edge_slot.append(len(slots[first]))
            slots[first].append((second, True, later))
    # Links of the topology's slots, by edge.
    link_of = {}
    for (first, second), link in zip(edges.tolist(), links, strict=True):
        link_of[(first, second, True)] = link_of[(second, first, False)] = link
    width = max(len(row) for row in slots)
    neighbor = np.tile(np.arange(count)[:, None], (1, width))
    link = np.zeros((count, width))
    owned = np.zeros((count, width), dtype=bool)
    repair_slot = np.zeros((count, width), dtype=bool)
    for i, row in enumerate(slots):
        for k, (j, mine, later) in enumerate(row):
            neighbor[i, k], owned[i, k] = j, mine
            link[i, k] = 0.0 if later else link_of[(i, j, mine)]
            # A cut link (the chain's) may be linked by a repair too.
            cut = not later and link[i, k] == 0.0 and repairable is not None
            repair_slot[i, k] = later or cut
    all_edges = np.concatenate([edges, np.asarray(extra, dtype=int).reshape(-1, 2)])
    return Graph(
        neighbor=neighbor,
        link=link,
        owned=owned,
        edges=all_edges,
        edge_link=np.concatenate([links, np.zeros(len(extra))]),
        edge_slot=np.asarray(edge_slot, dtype=int),
        repair_slot=repair_slot,
        edge_cut=np.concatenate([links == 0.0, np.zeros(len(extra), dtype=bool)]),
        adjacency=tuple(tuple(row) for row in adjacency),
        repair=repairable is not None,
    )


def _reachable(i: int, adjacency, passable) -> set:
    """The robots other than i that a path from robot i reaches whose inner
    robots are all in ``passable``."""
    reached, frontier = set(), [i]
    seen = {i}
    while frontier:
        for j in adjacency[frontier.pop()]:
            if j not in seen:
                seen.add(j)
                reached.add(j)
                if j in passable:
                    frontier.append(j)
    return reached
