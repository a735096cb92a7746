import pytest

from drake_formation.scenario import load_scenario


@pytest.fixture
def small_scenario():
    """A 4-robot version of the paper's run, 0.5 s long (about 0.3 s to run)."""

    def make(*overrides):
        return load_scenario(
            name="paper_sync",
            overrides=["robots.count=4", "robots.mass=1.0", "duration=0.5", *overrides],
        )

    return make


# Modules that build hundreds of diagrams run last: pydrake never frees a
# Diagram that holds a Python system, and a process holding that many runs
# every later test slower (a run of tests/test_properties.py's mutated
# scenarios took 16.5 s alone, 27.5 s after tests/test_numbers.py).
BUILDS_MANY_DIAGRAMS = ("test_numbers.py",)


def pytest_collection_modifyitems(items):
    items.sort(key=lambda item: item.path.name in BUILDS_MANY_DIAGRAMS)
