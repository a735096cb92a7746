"""One built diagram per structure: reused by simulate, bounded, and a loop
of runs that does not grow the process."""

import gc
import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import psutil
import pytest

from drake_formation import cache, simulate
from drake_formation.result import RESULT_ARRAYS, Result
from drake_formation.scenario import load_scenario


def _script(name: str):
    path = Path(__file__).resolve().parent.parent / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# The k-th scenario of scripts/simulate_loop.py's sweep over gains,
# formation radii, masses and a fault's time, all of one structure.
_sweep = _script("simulate_loop").sweep


def _same(a: Result, b: Result) -> bool:
    return all(
        np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True)
        for name in RESULT_ARRAYS
    )


def test_scenarios_of_one_structure_share_one_diagram():
    cache.clear()
    a = load_scenario(name="paper_sync", overrides=_sweep(0))
    b = load_scenario(name="paper_sync", overrides=_sweep(1))
    assert cache.diagram_for(a) is cache.diagram_for(b)
    assert cache.cached() == 1
    other = load_scenario(
        name="paper_sync", overrides=["robots.count=5", "robots.mass=1.0"]
    )
    assert cache.diagram_for(other) is not cache.diagram_for(a)
    assert cache.cached() == 2
    assert cache.diagram_for(a, copies=2) is not cache.diagram_for(a)
    cache.clear()
    assert cache.cached() == 0


def test_the_cache_keeps_the_most_recently_used(monkeypatch):
    monkeypatch.setattr(cache, "CACHE_SIZE", 2)
    cache.clear()
    scenarios = [
        load_scenario(
            name="paper_sync", overrides=[f"robots.count={n}", "robots.mass=1"]
        )
        for n in (3, 4, 5)
    ]
    first = cache.diagram_for(scenarios[0])
    cache.diagram_for(scenarios[1])
    assert cache.diagram_for(scenarios[0]) is first  # now the most recent
    cache.diagram_for(scenarios[2])  # evicts scenarios[1]'s
    assert cache.cached() == 2
    assert cache.diagram_for(scenarios[0]) is first
    cache.clear()


@pytest.mark.slow
def test_a_loop_of_simulate_calls_does_not_grow_the_process(tmp_path):
    """60 runs of one structure grow the process by at most 25 MiB (a
    diagram built per run grew it by 3.5 MiB a run), and each Result is
    the scenario's simulated alone in a fresh process, bit for bit."""
    cache.clear()
    process = psutil.Process()
    results = {}
    for k in range(60):
        results[k] = simulate(load_scenario(name="paper_sync", overrides=_sweep(k)))
        if k == 0:
            gc.collect()
            start = process.memory_info().rss
        elif k not in (7, 33, 59):
            del results[k]
    gc.collect()
    grown = (process.memory_info().rss - start) / 2**20
    assert grown <= 25.0, f"the process grew by {grown:.1f} MiB"
    assert cache.cached() == 1
    for k in (7, 33, 59):
        path = tmp_path / f"run_{k}.npz"
        command = [sys.executable, "-m", "drake_formation.cli", "simulate"]
        command += ["--scenario", "paper_sync", "--quiet", "--output", str(path)]
        for override in _sweep(k):
            command += ["--set", override]
        subprocess.run(command, check=True, capture_output=True)
        assert _same(results[k], Result.load(path)), k
