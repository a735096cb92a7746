"""Speed of the two builds against a plain NumPy loop of the same law.

Usage: python benchmarks/run.py [--sizes 20 100 1000] [--duration 10]
       [--per-robot-max 100] [--output benchmarks/RESULTS.md]

For the bundled paper_sync scenario and for n robots on the same law (the
paper's gains, 5 ms sampling, 10 s simulated), prints and writes as Markdown
the wall time of each build, the real-time factor, the cost per robot per
control step, and the ratio to a plain NumPy loop that a user would
otherwise write: the same law functions, the formation evaluated every step,
and the point mass integrated exactly under the held force, with no Drake.
Each figure is the best of ``--repeat`` runs.
"""

import argparse
import os
import platform
import sys
import time

import numpy as np

from drake_formation.model import law
from drake_formation.model.formation import make_formation
from drake_formation.run import simulate
from drake_formation.scenario import load_scenario


def scenario_for(n, duration, build):
    """paper_sync with n robots (unit masses beyond the paper's 20)."""
    overrides = [f"duration={duration}", f"build={build}"]
    if n != 20:
        # Evenly spaced angles would put robots a fraction of a degree from
        # the axes, where the rounded rectangle moves them very fast; keep
        # each quadrant's robots within 5..85 deg of it instead.
        per_quadrant = n // 4
        phases = [
            90 * q + 5 + 80 * (j + 0.5) / per_quadrant
            for q in range(4)
            for j in range(per_quadrant)
        ]
        overrides += [
            f"robots.count={n}",
            "robots.mass=1.0",
            f"formation.phase_deg={phases}",
        ]
    return load_scenario(name="paper_sync", overrides=overrides)


def numpy_loop(scenario):
    """The same sampled closed loop in plain NumPy: returns final positions."""
    ctrl = scenario.controller
    n, h = scenario.robots.count, ctrl.period
    formation = make_formation(scenario.formation, scenario.robots.count)
    mass = np.repeat(scenario.masses()[:, None], 2, axis=1)
    links = law.ring_links(n, ctrl.topology)
    ref = formation.reference(0.0)
    q, v = ref.q_desired.copy(), np.zeros((n, 2))
    w = np.zeros((n, 2))
    steps = round(scenario.duration / h)
    for k in range(steps):
        ref = formation.reference(k * h)
        terms = law.fleet_synchronous_control(
            e=ref.q_desired - q,
            e_dot=ref.v_desired - v,
            v_desired=ref.v_desired,
            a_desired=ref.a_desired,
            v=v,
            c=ref.c,
            c_dot=ref.c_dot,
            c_ddot=ref.c_ddot,
            w=w,
            mass_estimate=mass,
            active=np.ones(n),
            link_next=links,
            beta=ctrl.beta,
            Lambda=ctrl.Lambda,
            K_eps=ctrl.K_eps,
            K_r=scenario.K_r_values(),
            adaptation_gain=0.0,
        )
        a = terms.force / mass
        q = q + h * v + 0.5 * h * h * a
        v = v + h * a
        w = w + h * terms.integral_rate
    return q


def best_of(repeat, function):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        value = function()
        times.append(time.perf_counter() - start)
    return min(times), value


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--sizes",
        type=int,
        nargs="+",
        default=[20, 100, 1000],
        help="robot counts (20 is paper_sync; others multiples of 4)",
    )
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument(
        "--per-robot-max",
        type=int,
        default=100,
        help="largest n for the per-robot build (it is slow)",
    )
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument(
        "--output",
        default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "RESULTS.md"),
    )
    args = parser.parse_args(argv)

    rows = []
    for n in args.sizes:
        steps = round(args.duration / 0.005)
        baseline, q_numpy = best_of(
            args.repeat, lambda n=n: numpy_loop(scenario_for(n, args.duration, "fleet"))
        )
        for build in ("per_robot", "fleet"):
            label = "paper_sync" if n == 20 else f"{n} robots"
            if build == "per_robot" and n > args.per_robot_max:
                rows.append((label, n, build, None, None, None, None))
                continue
            scenario = scenario_for(n, args.duration, build)
            wall, result = best_of(args.repeat, lambda s=scenario: simulate(s))
            if not result.complete:
                raise SystemExit(f"{label} {build} stopped early: {result.stop_reason}")
            # The plain loop integrates the same law: it must land in the
            # same place (a check that the comparison is fair).
            gap = float(np.max(np.abs(result.q[-1] - q_numpy)))
            rows.append(
                (
                    label,
                    n,
                    build,
                    wall,
                    args.duration / wall,
                    1e6 * wall / (n * steps),
                    wall / baseline,
                )
            )
            print(
                f"{label:>12} {build:>9}: {wall:7.2f} s  "
                f"(numpy loop {baseline:.2f} s, final positions differ by "
                f"{gap:.1e} m)",
                file=sys.stderr,
                flush=True,
            )
        rows.append(
            (
                f"{n} robots" if n != 20 else "paper_sync",
                n,
                "numpy loop",
                baseline,
                args.duration / baseline,
                1e6 * baseline / (n * steps),
                1.0,
            )
        )

    header = (
        "| run | robots | build | wall time (s) | real-time factor | "
        "us per robot per step | / numpy loop |\n"
        "| --- | --- | --- | --- | --- | --- | --- |"
    )
    lines = [header]
    for label, n, build, wall, rtf, cost, ratio in rows:
        if wall is None:
            lines.append(
                f"| {label} | {n} | {build} | not run (> --per-robot-max) | | | |"
            )
            continue
        lines.append(
            f"| {label} | {n} | {build} | {wall:.2f} | {rtf:.1f} | "
            f"{cost:.1f} | {ratio:.2f} |"
        )
    machine = (
        f"{platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()}, "
        f"drake {_drake_version()}"
    )
    text = (
        f"{args.duration:g} s simulated, 5 ms sampling, best of {args.repeat}; "
        f"{machine}.\n\n" + "\n".join(lines) + "\n"
    )
    print(text)
    tmp = args.output + ".tmp"
    with open(tmp, "w") as f:
        f.write("# Benchmarks\n\n`python benchmarks/run.py`: " + text)
    os.replace(tmp, args.output)
    return 0


def _drake_version():
    from importlib.metadata import version

    return version("drake")


if __name__ == "__main__":
    sys.exit(main())
