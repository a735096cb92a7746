"""Built diagrams kept for reuse, one per structure.

:func:`diagram_for` returns the diagram that :func:`simulate
<drake_formation.run.simulate>`, a Monte Carlo sample and a batch run: one
per :func:`numbers.structure_key <drake_formation.numbers.structure_key>`,
built the first time a scenario of that structure is asked for. Each run
starts from a new Context of it with its scenario's numbers written in
(:func:`numbers.write_numbers <drake_formation.numbers.write_numbers>`), so
a sweep over gains, formations, masses or event times builds once.

Why: pydrake 1.51 never frees a Diagram that holds a Python LeafSystem (the
bound methods it registers as callbacks keep the system alive through C++,
Drake issues #22515 and #23161), so a loop that built a diagram per run
grew by every diagram it built.

At most :data:`CACHE_SIZE` diagrams are kept, the least recently used going
first. An evicted diagram is not freed either (the same pydrake issue):
a process that cycles through more structures than that rebuilds, and
grows by a diagram, each time one comes back. :func:`clear` empties the
cache.
"""

import collections
import threading

from drake_formation.numbers import structure_key

CACHE_SIZE = 16

_diagrams: collections.OrderedDict = collections.OrderedDict()
_lock = threading.Lock()


def diagram_for(scenario, *, copies: int = 1, log: bool | str = True):
    """Returns the built diagram (closed_loop.ClosedLoopDiagram) that serves
    ``scenario``'s structure with ``copies`` and ``log`` (as
    :func:`build.build_diagram <drake_formation.build.build_diagram>`),
    building it on first use. Its default Context holds the numbers of the
    scenario it was built for, which may be another one of the same
    structure: write ``scenario``'s into a new Context with
    ``numbers.write_numbers`` before running it."""
    from drake_formation.build import build_diagram

    key = structure_key(scenario, copies=copies, log=log)
    with _lock:
        built = _diagrams.get(key)
        if built is not None:
            _diagrams.move_to_end(key)
            return built
    built = build_diagram(scenario, copies=copies, log=log)
    with _lock:
        built = _diagrams.setdefault(key, built)
        _diagrams.move_to_end(key)
        while len(_diagrams) > CACHE_SIZE:
            _diagrams.popitem(last=False)
    return built


def cached() -> int:
    """How many built diagrams the cache holds."""
    return len(_diagrams)


def clear() -> None:
    """Empties the cache (the next run of each structure builds again)."""
    with _lock:
        _diagrams.clear()
