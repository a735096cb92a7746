"""A notebook's sweep in one process: simulate paper_sync (0.12 s) 60 times
over gains, formation radii, masses and a fault's time, and print how much
the process grew and how long a call took.

    python scripts/simulate_loop.py [--calls 60]

The scenarios share one structure, so ``simulate`` builds one diagram and
runs each from a new Context (drake_formation.cache); a build per call
grew the process by about 3.5 MiB a call (pydrake never frees a Diagram
that holds a Python system). tests/test_cache.py asserts the bound.
"""

import argparse
import gc
import time

import psutil

from drake_formation import load_scenario, simulate


def sweep(k: int) -> list[str]:
    """The overrides of the k-th scenario of the sweep."""
    return [
        "duration=0.12",
        f"controller.beta={15 + 0.5 * k}",
        f"formation.a={{initial: {2.0 + 0.01 * k}}}",
        f"robots.mass={1.0 + 0.02 * k}",
        f"planner.faults=[{{robot: 3, time: {0.01 * (k % 10)}, actuator_gain: 0.5}}]",
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=60)
    calls = parser.parse_args().calls
    scenarios = [
        load_scenario(name="paper_sync", overrides=sweep(k)) for k in range(calls)
    ]
    process = psutil.Process()
    simulate(scenarios[0])
    gc.collect()
    start = process.memory_info().rss
    begin = time.perf_counter()
    for scenario in scenarios[1:]:
        simulate(scenario)
    per_call = (time.perf_counter() - begin) / max(calls - 1, 1)
    gc.collect()
    grown = (process.memory_info().rss - start) / 2**20
    print(
        f"{calls - 1} calls after the first: the process grew by {grown:.1f} MiB, "
        f"{per_call * 1e3:.1f} ms per call"
    )


if __name__ == "__main__":
    main()
