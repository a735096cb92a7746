"""Simulates every bundled scenario (both builds) and a few feature variants
through the command line, and compares the results with an earlier snapshot.

    python scripts/check_numbers.py DIR                  # write DIR/*.npz
    python scripts/check_numbers.py DIR --against OLD    # ... and compare

Run it before and after a change that touches the law, the systems or the
builder: every array of every run must agree to --rtol (default 1e-12,
relative to the array's largest magnitude). It drives the installed
``drake-formation`` command so that it survives moves inside the package.
"""

import argparse
import concurrent.futures
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from drake_formation.scenario import list_bundled_scenarios

# The paper's 20 robots on their ring with four chords (a graph run).
GRAPH_EDGES = [[i, (i + 1) % 20] for i in range(20)] + [
    [0, 10],
    [5, 15],
    [3, 12],
    [4, 8],
]
# (run name, scenario, overrides); every bundled scenario in both builds,
# then short variants of the features no bundled scenario turns on.
RUNS = [
    (f"{name}-{build}", name, [f"build={build}"])
    for name in list_bundled_scenarios()
    for build in ("per_robot", "fleet")
] + [
    (
        f"{tag}-{build}",
        "paper_sync",
        ["duration=1.0", f"build={build}", *extra],
    )
    for tag, extra in (
        (
            "noise",
            ["measurement.position_noise=0.002", "measurement.velocity_noise=0.01"],
        ),
        (
            "network",
            [
                "network.delay_steps=2",
                "network.drops=[{robot: 3, neighbor: next, start: 0.2, end: 0.5}]",
                "network.link_timeout=0.1",
            ],
        ),
        ("saturation", ["robots.max_force=5", "robots.initial_heading_deg=30"]),
        ("chain", ["controller.topology=chain", "planner.detect_position_error=0.001"]),
        ("continuous", ["controller.mode=continuous", "duration=0.05"]),
        (
            "graph",
            [
                "controller.topology=graph",
                "controller.edges=" + str(GRAPH_EDGES),
                "measurement.position_noise=0.002",
                "planner.abandon=[{robot: 4, time: 0.3}]",
            ],
        ),
    )
    for build in ("per_robot", "fleet")
]


def _command() -> str:
    here = Path(sys.executable).parent / "drake-formation"
    return str(here) if here.exists() else shutil.which("drake-formation")


def _run(folder: Path, run, command: str) -> str:
    name, scenario, overrides = run
    args = [command, "simulate", "--scenario", scenario, "--quiet", "--overwrite"]
    for override in overrides:
        args += ["--set", override]
    args += ["--output", str(folder / f"{name}.npz")]
    done = subprocess.run(args, capture_output=True, text=True)
    if done.returncode != 0:
        return f"{name}: exit {done.returncode}: {done.stderr.strip()[-300:]}"
    return ""


def _compare(new: Path, old: Path, rtol: float) -> int:
    worst, failures = 0.0, 0
    for path in sorted(old.glob("*.npz")):
        other = new / path.name
        if not other.exists():
            print(f"{path.stem}: missing from {new}")
            failures += 1
            continue
        with np.load(path) as a, np.load(other) as b:
            for key in a.files:
                if key == "scenario":
                    continue
                x, y = a[key], b[key]
                if x.shape != y.shape:
                    print(f"{path.stem}.{key}: shape {x.shape} != {y.shape}")
                    failures += 1
                    continue
                if x.dtype.kind not in "fiu":
                    if not np.array_equal(x, y):
                        print(f"{path.stem}.{key}: {x} != {y}")
                        failures += 1
                    continue
                finite = np.isfinite(x) & np.isfinite(y)
                if not np.array_equal(np.isfinite(x), np.isfinite(y)):
                    print(f"{path.stem}.{key}: non-finite entries differ")
                    failures += 1
                    continue
                scale = max(float(np.max(np.abs(x[finite]), initial=0.0)), 1e-300)
                diff = float(np.max(np.abs(x[finite] - y[finite]), initial=0.0))
                worst = max(worst, diff / scale)
                if diff > rtol * scale:
                    print(
                        f"{path.stem}.{key}: differs by {diff:.3g} "
                        f"({diff / scale:.3g} relative)"
                    )
                    failures += 1
    print(
        f"compared {len(list(old.glob('*.npz')))} runs: worst relative difference "
        f"{worst:.3g}; {failures} failures (rtol {rtol:g})"
    )
    return failures


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--against", type=Path, help="an earlier snapshot")
    parser.add_argument("--rtol", type=float, default=1e-12)
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument(
        "--command",
        default=_command(),
        help="the drake-formation command to drive (default: this Python's), "
        "e.g. a copy of another checkout's",
    )
    args = parser.parse_args()
    args.folder.mkdir(parents=True, exist_ok=True)
    errors = []
    with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
        for message in pool.map(lambda run: _run(args.folder, run, args.command), RUNS):
            if message:
                errors.append(message)
                print(message)
    print(f"{len(RUNS) - len(errors)} of {len(RUNS)} runs written to {args.folder}")
    failures = len(errors)
    if args.against is not None:
        failures += _compare(args.folder, args.against, args.rtol)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
