"""Writes the safety filter's table of docs/equations.md (section 11.12):
the crossing without and with the filter, and variants of the filtered run:
closest robots, time below 0.3 m, final and largest position error, largest
force. docs/equations.md quotes docs/figures/safety.md, which this writes
(tests/test_docs_numbers.py checks that the text matches it).

    python scripts/safety_table.py [--output docs/figures/safety.md]

The filtered runs' transients depend on the last digits of the filter's QP
solution, which differ between machines; see docs/equations.md 11.12.
"""

import argparse
import sys

import numpy as np

from drake_formation.analysis import metrics
from drake_formation.io import atomic_write
from drake_formation.run import simulate
from drake_formation.scenario import load_scenario

RADIUS = 0.3  # m, the filtered run's safety.min_distance
# (what, scenario, overrides)
RUNS = [
    ("crossing (no filter)", "crossing", []),
    (
        "crossing_safe ($D$ = 0.3 m, $\\lambda$ = 20/s, conditional anti-windup)",
        "crossing_safe",
        [],
    ),
    (
        "... `controller.anti_windup=none`",
        "crossing_safe",
        ["controller.anti_windup=none"],
    ),
    (
        "... non-synchronous gains",
        "crossing_safe",
        ["controller.beta=0", "controller.K_eps=0"],
    ),
    ("... `safety.gain=50`", "crossing_safe", ["safety.gain=50"]),
    ("... `safety.gain=5`", "crossing_safe", ["safety.gain=5"]),
    (
        "... `safety.gain=5`, `controller.anti_windup=none`",
        "crossing_safe",
        ["safety.gain=5", "controller.anti_windup=none"],
    ),
    ("... `robots.max_force=20`", "crossing_safe", ["robots.max_force=20"]),
    (
        "... `robots.max_force=20`, `controller.anti_windup_gain=100`",
        "crossing_safe",
        ["robots.max_force=20", "controller.anti_windup_gain=100"],
    ),
    (
        "... `robots.max_force=20`, `controller.anti_windup=back_calculation`",
        "crossing_safe",
        ["robots.max_force=20", "controller.anti_windup=back_calculation"],
    ),
]
HEADER = (
    "| run | closest robots (m) | below (s) | final ‖e‖ (m) | largest ‖e‖ (m) "
    "| largest force (N) |\n| --- | --- | --- | --- | --- | --- |\n"
)


def row(what, name, overrides) -> str:
    """The table's row of one run."""
    result = simulate(load_scenario(name=name, overrides=overrides))
    if not result.complete:
        runaway = result.stop_reason.split(":")[0]
        return f"| {what} | stopped: {runaway} | | | | |"
    error = np.linalg.norm(result.position_error, axis=-1)
    below = metrics.time_below(result.t, result.q, RADIUS, result.active)
    return (
        f"| {what} | {metrics.min_distance(result.q, result.active):.7g} "
        f"| {below:.3g} | {error[-1].max():.2g} | {error.max():.2g} "
        f"| {np.linalg.norm(result.force, axis=-1).max():.0f} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", default="docs/figures/safety.md", help="file")
    args = parser.parse_args()
    rows = []
    for what, name, overrides in RUNS:
        rows.append(row(what, name, overrides))
        print(rows[-1], file=sys.stderr, flush=True)
    with atomic_write(args.output) as temporary, open(temporary, "w") as f:
        f.write(HEADER + "\n".join(rows) + "\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
