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
