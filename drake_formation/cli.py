"""The ``drake-formation`` command: argument parsing and error reporting only.

Exit codes: 0 success, 2 bad input (one line on stderr, no traceback),
3 a run stopped early (its partial result is written), 130 interrupted.
"""

import argparse
import os
import sys
import time

from drake_formation.analysis import metrics
from drake_formation.io import write_bytes, write_text
from drake_formation.model.formation import FormationError
from drake_formation.montecarlo import StudyError
from drake_formation.scenario import (
    ScenarioError,
    list_bundled_scenarios,
    list_scenarios,
    load_scenario,
    select_scenarios,
)

EXIT_BAD_INPUT = 2
EXIT_STOPPED = 3  # the run stopped early (non-finite state or runaway)
EXIT_INTERRUPTED = 130


class InputError(Exception):
    """Bad input found by the command itself (e.g. an unwritable output)."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line and exit 2."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def _add_overrides(parser, help_text: str) -> None:
    """Adds the repeatable ``--set KEY=VALUE`` option (VALUE is YAML)."""
    parser.add_argument(
        "--set",
        dest="overrides",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help=help_text,
    )


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="drake-formation",
        description="Synchronized formation control of mobile robots "
        "(Sun et al., IEEE T-RO 2009) in Drake.",
    )
    commands = parser.add_subparsers(dest="command", required=True)

    sim = commands.add_parser(
        "simulate",
        help="simulate a scenario and write its result (.npz)",
        description="Simulate a scenario file or a bundled scenario, write the "
        "result as .npz and print a summary of its errors.",
    )
    sim.add_argument(
        "file",
        nargs="?",
        help="scenario YAML file; omitted: the bundled scenarios "
        "(see `drake-formation list`)",
    )
    sim.add_argument(
        "--scenario", metavar="NAME", help="which scenario of the file to run"
    )
    _add_overrides(
        sim,
        "override a field, e.g. --set controller.beta=0 (repeatable; VALUE is YAML)",
    )
    sim.add_argument(
        "--output",
        metavar="PATH",
        default="run.npz",
        help="where to write the result (default: run.npz)",
    )
    sim.add_argument("--quiet", action="store_true", help="no progress line")

    ls = commands.add_parser("list", help="list the scenarios of a file or bundled")
    ls.add_argument("file", nargs="?", help="scenario YAML file; omitted: bundled")

    dg = commands.add_parser(
        "diagram",
        help="draw a scenario's system diagrams (.dot and .svg)",
        description="Write the system diagrams of a scenario as Graphviz .dot "
        "and .svg: NAME (robots collapsed to one box each), NAME_robot "
        "(robot_0 inside) and NAME_full (full depth; a 3-robot variant if the "
        "scenario has more robots). Scenarios whose diagrams equal an earlier "
        "one's are not written again. Rendering needs Graphviz's `dot`.",
    )
    dg.add_argument(
        "source",
        nargs="?",
        metavar="SCENARIO",
        help="a bundled scenario's name or a scenario YAML file; omitted: "
        "every bundled scenario (see `drake-formation list`)",
    )
    dg.add_argument(
        "--scenario", metavar="NAME", help="which scenario of the file to draw"
    )
    _add_overrides(
        dg, "override a field, e.g. --set robots.count=6 (repeatable; VALUE is YAML)"
    )
    dg.add_argument(
        "--output-dir",
        metavar="DIR",
        default="diagrams",
        help="folder to write into, created if its parent exists (default: diagrams)",
    )
    fg = commands.add_parser(
        "figures",
        help="regenerate the paper's figures (PNG, SVG) and the measured table",
        description="Simulate the bundled paper scenarios and write every "
        "figure as PNG and SVG, and the table of measured figures as CSV and "
        "Markdown (also printed).",
    )
    fg.add_argument(
        "--output-dir",
        metavar="DIR",
        default="figures",
        help="folder to write into (default: figures)",
    )
    fg.add_argument(
        "--only",
        nargs="+",
        metavar="NAME",
        default=None,
        help="only these figures (see --list)",
    )
    _add_overrides(fg, "override a field of every scenario, e.g. --set build=fleet")
    fg.add_argument("--list", action="store_true", help="list the figure names")
    fg.add_argument("--quiet", action="store_true", help="no progress lines")

    an = commands.add_parser(
        "animate",
        help="animate a result: self-contained HTML (Meshcat) and a GIF",
        description="Write a Meshcat animation of RUN.npz as one self-contained "
        "HTML file and a top-down GIF, next to RUN.npz unless --html/--gif say.",
    )
    an.add_argument("run", metavar="RUN.npz", help="a result written by simulate")
    an.add_argument("--html", metavar="PATH", help="HTML output (default RUN.html)")
    an.add_argument("--gif", metavar="PATH", help="GIF output (default RUN.gif)")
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
        "dataset in DIR/results as samples finish, and write a summary "
        "(DIR/summary.json, summary.md, plots/).",
    )
    mc.add_argument(
        "source",
        metavar="SCENARIO",
        help="a bundled scenario's name or a scenario YAML file",
    )
    mc.add_argument("--scenario", metavar="NAME", help="which scenario of the file")
    _add_overrides(mc, "override a field of the base scenario")
    mc.add_argument("--samples", type=int, required=True, metavar="N")
    mc.add_argument(
        "--output",
        required=True,
        metavar="DIR",
        help="study folder (created if its parent exists)",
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
    mc.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def _check_output(path: str) -> None:
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise InputError(f"--output folder does not exist: {folder}")
    if not os.access(folder, os.W_OK):
        raise InputError(f"--output folder is not writable: {folder}")
    if os.path.isdir(path):
        raise InputError(f"--output is a folder, expected a file: {path}")
    if not path.endswith(".npz"):
        raise InputError(f"--output must end in .npz, got {path!r}")


class _Progress:
    """A one-line progress report on stderr: simulated time and wall time."""

    def __init__(self, name: str, duration: float, enabled: bool):
        self._name, self._duration = name, duration
        self._enabled = enabled
        self._tty = sys.stderr.isatty()
        self._start = time.perf_counter()
        self._last = -1.0

    def __call__(self, t: float) -> None:
        if not self._enabled or t <= 0.0:
            return
        now = time.perf_counter()
        # On a terminal redraw often; in a log, write a line every 10 s.
        interval = 0.2 if self._tty else 10.0
        if now - self._last < interval and t < self._duration:
            return
        self._last = now
        elapsed = now - self._start
        fraction = t / self._duration if self._duration > 0 else 1.0
        eta = elapsed / fraction * (1.0 - fraction) if fraction > 0 else float("nan")
        line = (
            f"{self._name}: {t:.2f} / {self._duration:g} s simulated, "
            f"{elapsed:.1f} s elapsed, ~{eta:.0f} s left"
        )
        end = "\r" if self._tty and t < self._duration else "\n"
        print(line.ljust(78), end=end, file=sys.stderr, flush=True)


def _simulate(args) -> int:
    from drake_formation.run import simulate

    scenario = load_scenario(args.file, name=args.scenario, overrides=args.overrides)
    _check_output(args.output)
    name = args.scenario or (os.path.basename(args.file) if args.file else "scenario")
    progress = _Progress(name, scenario.duration, enabled=not args.quiet)
    result = simulate(scenario, progress=progress)
    result.save(args.output)
    if len(result.t):
        print(metrics.format_summary(metrics.summary(result)))
    print(f"wrote {args.output}")
    if not result.complete:
        print(
            f"drake-formation: run stopped early, {result.stop_reason}; "
            f"{args.output} holds the run until then",
            file=sys.stderr,
        )
        return EXIT_STOPPED
    return 0


def _list(args) -> int:
    names = list_scenarios(args.file) if args.file else list_bundled_scenarios()
    print("\n".join(names))
    return 0


def _diagram(args) -> int:
    from drake_formation import drawings

    scenarios = select_scenarios(
        args.source, name=args.scenario, overrides=args.overrides
    )
    files, shared = drawings.distinct_diagram_files(scenarios)
    folder = args.output_dir
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise InputError(f"--output-dir is not a folder: {folder}")
    if not os.path.isdir(folder):
        parent = os.path.dirname(os.path.abspath(folder))
        if not os.path.isdir(parent):
            raise InputError(f"--output-dir's parent folder does not exist: {parent}")
        os.mkdir(folder)
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"--output-dir is not writable: {folder}")
    for name, first in shared.items():
        print(f"{name}: same diagrams as {first}, not written again")
    # The .dot files first: they need no Graphviz.
    for file in files:
        path = os.path.join(folder, f"{file.stem}.dot")
        write_text(path, file.dot)
        print(f"wrote {path} ({file.description})")
    if not drawings.graphviz_available():
        raise InputError(drawings.graphviz_missing_message())
    for file in files:
        try:
            svg = drawings.render_svg(file.dot)
        except (drawings.GraphvizNotFoundError, drawings.GraphvizError) as error:
            raise InputError(str(error)) from error
        path = os.path.join(folder, f"{file.stem}.svg")
        write_bytes(path, svg)
        print(f"wrote {path} ({file.description})")
    return 0


def _figures(args) -> int:
    from drake_formation.plots import figures

    if args.list:
        for name, description in figures.FIGURES.items():
            print(f"{name:32} {description}")
        return 0
    if args.only:
        unknown = [name for name in args.only if name not in figures.FIGURES]
        if unknown:
            raise InputError(
                f"--only: unknown figure {unknown[0]!r}; valid: "
                f"{', '.join(figures.FIGURES)}"
            )
    parent = os.path.dirname(os.path.abspath(args.output_dir))
    if not os.path.isdir(parent):
        raise InputError(f"--output-dir's parent folder does not exist: {parent}")

    def progress(name, duration):
        return _Progress(name, duration, enabled=not args.quiet)

    paths = figures.generate(
        args.output_dir, only=args.only, progress=progress, overrides=args.overrides
    )
    for path in paths:
        print(f"wrote {path}")
    table = os.path.join(args.output_dir, "measured.md")
    if os.path.exists(table) and (args.only is None or "table" in args.only):
        with open(table) as f:
            print(f.read())
    return 0


def _animate(args) -> int:
    from drake_formation.plots import animation
    from drake_formation.run import Result

    if not os.path.isfile(args.run):
        raise InputError(f"RUN.npz not found: {args.run}")
    if not args.fps > 0:
        raise InputError(f"--fps must be > 0, got {args.fps}")
    try:
        result = Result.load(args.run)
    except (OSError, KeyError, ValueError) as error:
        raise InputError(f"cannot read {args.run} as a result: {error}") from error
    stem = os.path.splitext(args.run)[0]
    outputs = []
    if not args.no_html:
        outputs.append((animation.animate_html, args.html or stem + ".html"))
    if not args.no_gif:
        outputs.append((animation.animate_gif, args.gif or stem + ".gif"))
    for _, path in outputs:
        _check_folder(path, "--html/--gif")
    for write, path in outputs:
        print(f"wrote {write(result, path, fps=args.fps)}")
    return 0


def _check_folder(path: str, option: str) -> None:
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise InputError(f"{option} folder does not exist: {folder}")
    if not os.access(folder, os.W_OK):
        raise InputError(f"{option} folder is not writable: {folder}")


def _montecarlo(args) -> int:
    from drake_formation import montecarlo

    scenarios = select_scenarios(
        args.source, name=args.scenario, overrides=args.overrides
    )
    if len(scenarios) != 1:
        raise InputError(
            f"{args.source} holds several scenarios "
            f"({', '.join(scenarios)}); choose one with --scenario"
        )
    (scenario,) = scenarios.values()
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    if not args.band > 0:
        raise InputError(f"--band must be > 0, got {args.band}")
    folder = args.output
    parent = os.path.dirname(os.path.abspath(folder))
    if not os.path.isdir(parent):
        raise InputError(f"--output's parent folder does not exist: {parent}")
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise InputError(f"--output is not a folder: {folder}")
    study = montecarlo.make_study(
        scenario,
        samples=args.samples,
        compare=args.compare,
        build=args.build,
        band=args.band,
    )
    bar = _StudyProgress(enabled=not args.quiet)
    try:
        if args.serial:
            montecarlo.run_serial(study, folder, resume=args.resume, on_row=bar)
        else:
            montecarlo.run_study(
                study,
                folder,
                resume=args.resume,
                workers=args.workers,
                scheduler=args.scheduler,
                on_row=bar,
            )
    except KeyboardInterrupt:
        bar.close()
        print(
            f"drake-formation: interrupted; finished samples are in {folder}; "
            "run again with --resume to continue",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    bar.close()
    _, markdown = montecarlo.write_summary(folder)
    print(markdown)
    print(f"wrote {os.path.join(folder, 'summary.md')}, summary.json, plots/")
    return 0


class _StudyProgress:
    """A tqdm bar on stderr: samples done, failed, time left."""

    def __init__(self, enabled: bool):
        self._enabled = enabled
        self._bar = None
        self._failed = 0

    def __call__(self, row, done, total):
        if not self._enabled:
            return
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(
                total=total,
                initial=done - 1,
                unit="sample",
                file=sys.stderr,
                dynamic_ncols=True,
            )
        self._failed += row.get("status") != "ok"
        self._bar.set_postfix(failed=self._failed, refresh=False)
        self._bar.update(1)

    def close(self):
        if self._bar is not None:
            self._bar.close()


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "simulate":
            return _simulate(args)
        if args.command == "diagram":
            return _diagram(args)
        if args.command == "montecarlo":
            return _montecarlo(args)
        if args.command == "animate":
            return _animate(args)
        if args.command == "figures":
            return _figures(args)
        return _list(args)
    except (ScenarioError, FormationError, InputError, StudyError) as error:
        print(f"drake-formation: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as error:
        # E.g. the output disappearing or filling up while being written.
        print(f"drake-formation: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("\ndrake-formation: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
