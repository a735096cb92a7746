"""Prints the anti-windup table of docs/equations.md (section 11): the
bundled paper run (paper_sync, 20 robots) under a force limit, synchronous
and non-synchronous, with each ``controller.anti_windup`` method: peak and
final position and synchronization errors.

    python scripts/anti_windup.py [--max-force 5] [--duration 5]
"""

import argparse

from drake_formation.analysis import metrics
from drake_formation.model.saturation import ANTI_WINDUP
from drake_formation.run import simulate
from drake_formation.scenario import load_scenario

CONTROLLERS = {
    "synchronous": [],
    "non-synchronous": ["controller.beta=0", "controller.K_eps=0"],
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-force", type=float, default=5.0, help="N")
    parser.add_argument("--duration", type=float, default=5.0, help="s")
    args = parser.parse_args()
    print(
        "| controller | anti_windup | max ‖e‖ (m) | final ‖e‖ (m) "
        "| max ‖ε‖ (m) | final ‖ε‖ (m) |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    for controller, gains in CONTROLLERS.items():
        for method in ANTI_WINDUP:
            scenario = load_scenario(
                name="paper_sync",
                overrides=[
                    f"duration={args.duration}",
                    f"robots.max_force={args.max_force}",
                    f"controller.anti_windup={method}",
                    *gains,
                ],
            )
            s = metrics.summary(simulate(scenario))
            print(
                f"| {controller} | {method} | {s['max_position_error']:.3g} "
                f"| {s['final_position_error']:.3g} | {s['max_sync_error']:.3g} "
                f"| {s['final_sync_error']:.3g} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
