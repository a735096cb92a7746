"""The command line's grammar: one parser, a subcommand per command."""

import argparse
import sys

from drake_formation import __version__
from drake_formation.cli.common import EXIT_BAD_INPUT, PROG


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line and exit 2."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"{PROG}: error: {message}\n")


class Deprecated(argparse.Action):
    """An old spelling of an option, kept for one release: it stores into the
    new option's destination and prints one warning line on stderr."""

    def __init__(self, option_strings, dest, *, command, new, **kwargs):
        super().__init__(option_strings, dest, help=argparse.SUPPRESS, **kwargs)
        self.command, self.new = command, new

    def __call__(self, parser, namespace, values, option_string=None):
        print(
            f"{PROG}: warning: {self.command} {option_string} {self.metavar} is "
            f"deprecated; use {self.new} {self.metavar}",
            file=sys.stderr,
        )
        setattr(namespace, self.dest, values)


def add_overrides(parser, help_text: str) -> None:
    """Adds the repeatable ``--set KEY=VALUE`` option (VALUE is YAML)."""
    parser.add_argument(
        "--set",
        dest="overrides",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help=help_text,
    )


def add_scenario(parser, omitted: str, example: str) -> None:
    """Adds ``[SCENARIO] [--scenario NAME] [--set KEY=VALUE ...]``."""
    parser.add_argument(
        "source",
        nargs="?",
        metavar="SCENARIO",
        help=f"a bundled scenario's name or a scenario YAML file; omitted: "
        f"{omitted} (see `{PROG} list`)",
    )
    parser.add_argument(
        "--scenario",
        metavar="NAME",
        help="which scenario of the file (or, without SCENARIO, of the bundled ones)",
    )
    add_overrides(
        parser, f"override a field, e.g. --set {example} (repeatable; VALUE is YAML)"
    )


def add_output_dir(parser, default: str | None, help_text: str) -> None:
    parser.add_argument(
        "--output-dir",
        metavar="DIR",
        default=default,
        help=f"{help_text}, created if its parent exists"
        + (f" (default: {default})" if default else ""),
    )


def make_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog=PROG,
        description="Synchronized formation control of mobile robots "
        "(Sun et al., IEEE T-RO 2009) in Drake.",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)

    sim = commands.add_parser(
        "simulate",
        help="simulate a scenario and write its result (.npz)",
        description="Simulate one scenario (bundled or of a file), write the "
        "result as .npz and print a summary of its errors.",
    )
    add_scenario(sim, "the bundled one named by --scenario", "controller.beta=0")
    sim.add_argument(
        "--output",
        metavar="FILE",
        default="run.npz",
        help="the result file to write (default: run.npz)",
    )
    sim.add_argument(
        "--overwrite",
        action="store_true",
        help="replace --output if it exists (else an existing file is an error)",
    )
    sim.add_argument("--quiet", action="store_true", help="no progress line")

    ls = commands.add_parser(
        "list", help="list the scenarios (bundled or of a file) with descriptions"
    )
    ls.add_argument(
        "file", nargs="?", metavar="FILE", help="scenario YAML file; omitted: bundled"
    )

    dg = commands.add_parser(
        "diagram",
        help="draw a scenario's system diagrams (.dot and .svg)",
        description="Write the system diagrams of a scenario as Graphviz .dot "
        "and .svg, whatever its build: of the per-robot build NAME (robots "
        "collapsed to one box each), NAME_robot (robot_0 inside) and NAME_full "
        "(full depth; a 3-robot variant if the scenario has more robots), and "
        "NAME_fleet (the fleet build, which runs by default). Scenarios whose "
        "diagrams equal an earlier one's are not written again. Rendering "
        "needs Graphviz's `dot`.",
    )
    add_scenario(dg, "every bundled scenario", "robots.count=6")
    add_output_dir(
        dg, None, "folder to write into (required; the repository's drawings: diagrams)"
    )

    fg = commands.add_parser(
        "figures",
        help="regenerate the paper's figures (PNG, SVG) and the measured table",
        description="Simulate the bundled paper scenarios and write every "
        "figure as PNG and SVG, and the table of measured figures as CSV and "
        "Markdown (also printed).",
    )
    add_output_dir(fg, "figures", "folder to write into")
    fg.add_argument(
        "--only",
        nargs="+",
        metavar="NAME",
        default=None,
        help="only these figures (see --list)",
    )
    add_overrides(fg, "override a field of every scenario, e.g. --set build=per_robot")
    fg.add_argument("--list", action="store_true", help="list the figure names")
    fg.add_argument("--quiet", action="store_true", help="no progress lines")

    an = commands.add_parser(
        "animate",
        help="animate a result: self-contained HTML (Meshcat) and a GIF",
        description="Write a Meshcat animation of RUN.npz as one self-contained "
        "HTML file and a top-down GIF, next to RUN.npz unless --output-dir, "
        "--html or --gif say.",
    )
    an.add_argument("run", metavar="RUN.npz", help="a result written by simulate")
    add_output_dir(an, None, "folder of RUN.html and RUN.gif (default: RUN.npz's)")
    an.add_argument("--html", metavar="FILE", help="HTML output (default RUN.html)")
    an.add_argument("--gif", metavar="FILE", help="GIF output (default RUN.gif)")
    an.add_argument("--no-html", action="store_true", help="skip the HTML")
    an.add_argument("--no-gif", action="store_true", help="skip the GIF")
    an.add_argument(
        "--fps",
        type=float,
        default=20.0,
        help="frames per simulated second (default 20)",
    )

    mc = commands.add_parser(
        "montecarlo",
        help="run a Monte Carlo study on Dask (local cluster or a scheduler)",
        description="Draw --samples scenarios from SCENARIO's uncertainty "
        "section, simulate each (and the --compare variant on the same draws) "
        "in Dask worker processes, append one row per sample to a Parquet "
        "dataset in DIR/results as batches finish, and write a summary "
        "(DIR/summary.json, summary.md, plots/).",
    )
    add_scenario(mc, "the bundled one named by --scenario", "robots.count=6")
    mc.add_argument(
        "--samples", type=int, required=True, metavar="N", help="number of draws"
    )
    add_output_dir(mc, None, "study folder (required)")
    mc.add_argument(
        "--output",
        dest="output_dir",
        metavar="DIR",
        action=Deprecated,
        command="montecarlo",
        new="--output-dir",
    )
    mc.add_argument(
        "--compare",
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help="overrides of a variant run on the same draws, e.g. "
        "--compare controller.beta=0 controller.K_eps=0",
    )
    mc.add_argument(
        "--workers",
        type=int,
        metavar="K",
        help="local worker processes (default: one per core)",
    )
    mc.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler, e.g. tcp://10.0.0.5:8786",
    )
    mc.add_argument(
        "--resume",
        action="store_true",
        help="continue the study in DIR, skipping finished samples",
    )
    mc.add_argument(
        "--build",
        choices=("fleet", "per_robot"),
        default="fleet",
        help="diagram build of every sample (default: fleet)",
    )
    mc.add_argument(
        "--band",
        type=float,
        default=1e-3,
        metavar="M",
        help="settling and convergence band, m (default: 0.001)",
    )
    mc.add_argument(
        "--serial",
        action="store_true",
        help="run in this process, without Dask (for debugging)",
    )
    mc.add_argument(
        "--batch",
        type=int,
        metavar="B",
        help="samples of a variant simulated side by side in one Simulator "
        "(default: chosen from the sample count, the workers and the memory, "
        "and printed; 1: one sample per Simulator)",
    )
    mc.add_argument(
        "--allow-identical",
        action="store_true",
        help="run even if the scenario draws nothing (no uncertainty section, "
        "no measurement noise), so that every sample is the same run",
    )
    mc.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser
