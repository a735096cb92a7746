"""The events a run can hold: actuator faults, abandonments (Remark 3) and
dropped network links, with the fleet's status they imply. One type each:
the scenario schema loads these dataclasses from YAML and the systems take
them as they are. No Drake here.
"""

import dataclasses

import numpy as np

# Events scheduled at a time take effect from that time on; this slack (s)
# keeps a sample time computed as k * period from missing an event by a
# rounding error.
TIME_SLACK = 1e-9

# Which ring neighbour a link brings: robot i-1 or robot i+1.
NEIGHBORS = ("prev", "next")


def _required():
    """Marks a field that a YAML mapping must spell out (scenario loading
    checks it)."""
    return {"required": True}


@dataclasses.dataclass
class Fault:
    """From ``time`` on, robot ``robot``'s actuators deliver ``actuator_gain``
    times the commanded force and torque."""

    # Robot index, zero-based.
    robot: int = dataclasses.field(default=0, metadata=_required())
    # Start of the fault, s.
    time: float = dataclasses.field(default=0.0, metadata=_required())
    # Factor on the commanded force and torque, dimensionless (0: dead).
    actuator_gain: float = dataclasses.field(default=0.0, metadata=_required())


@dataclasses.dataclass
class Abandonment:
    """From ``time`` on, the planner abandons robot ``robot`` (Remark 3): its
    neighbours treat it as a virtual robot with zero position error."""

    # Robot index, zero-based.
    robot: int = dataclasses.field(default=0, metadata=_required())
    # Time of abandonment, s.
    time: float = dataclasses.field(default=0.0, metadata=_required())


@dataclasses.dataclass
class LinkDrop:
    """Robot ``robot`` receives nothing from its neighbour ``neighbor``
    (``prev``: robot i-1, ``next``: robot i+1) over [start, end)."""

    # Robot index, zero-based.
    robot: int = dataclasses.field(default=0, metadata=_required())
    # prev or next.
    neighbor: str = dataclasses.field(default="next", metadata=_required())
    # Start of the drop, s.
    start: float = dataclasses.field(default=0.0, metadata=_required())
    # End of the drop (the link is back from then on), s.
    end: float = dataclasses.field(default=0.0, metadata=_required())


def fleet_status(t, count, faults=(), abandon=()):
    """Returns (active, actuator_gain) at time(s) t (s), shape t.shape + (n,).

    A fault sets robot k's actuator gain from its time on (the latest fault
    that has begun wins); an abandoned robot is inactive (virtual, Remark 3)
    and its gain is 0 from the abandonment time on.
    """
    t = np.asarray(t, dtype=float)
    active = np.ones((*t.shape, count))
    gain = np.ones((*t.shape, count))
    for fault in sorted(faults, key=lambda f: f.time):
        started = t >= fault.time - TIME_SLACK
        gain[..., fault.robot] = np.where(
            started, fault.actuator_gain, gain[..., fault.robot]
        )
    for item in abandon:
        started = t >= item.time - TIME_SLACK
        active[..., item.robot] = np.where(started, 0.0, active[..., item.robot])
        gain[..., item.robot] = np.where(started, 0.0, gain[..., item.robot])
    return active, gain


def with_drawn_gain(t, gain, drawn, first_fault):
    """Returns the actuator gains ``gain`` (t.shape + (n,), fleet_status's)
    times each robot's drawn actuator gain ``drawn`` (n,) before its first
    fault ``first_fault`` (n,), s, slack included; a fault's gain replaces
    the drawn one, as in a sample's scenario (a drawn gain is a fault at
    t = 0)."""
    before = np.asarray(t, dtype=float)[..., None] < first_fault
    return np.where(before, gain * drawn, gain)


def links_down(drops, robots):
    """Returns (row, side, start, end) of the dropped links into ``robots``
    (row: the robot's position in ``robots``; side 0 is robot i-1, 1 is
    i+1; times in s)."""
    rows = {robot: row for row, robot in enumerate(robots)}
    return [
        (rows[d.robot], NEIGHBORS.index(d.neighbor), d.start, d.end)
        for d in drops
        if d.robot in rows
    ]
