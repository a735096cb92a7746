"""The ``drake-formation`` command: argument parsing and error reporting only.

One grammar: ``drake-formation COMMAND [SCENARIO] [--set KEY=VALUE ...]``,
where SCENARIO is a bundled scenario's name or a YAML file (``--scenario
NAME`` picks one of the file, or of the bundled ones if SCENARIO is omitted).
``--output`` is always a file, ``--output-dir`` always a folder.

Exit codes: 0 success, 2 bad input (one line on stderr, no traceback),
3 a run stopped early (its partial result is written), 130 interrupted.
"""

import argparse
import contextlib
import os
import sys
import time

from drake_formation import __version__
from drake_formation.analysis import metrics
from drake_formation.io import write_bytes, write_text
from drake_formation.model.formation import FormationError
from drake_formation.montecarlo import StudyError
from drake_formation.scenario import (
    ScenarioError,
    has_uncertainty,
    load_scenario,
    load_scenarios,
    select_scenarios,
)

PROG = "drake-formation"
EXIT_BAD_INPUT = 2
EXIT_STOPPED = 3  # the run stopped early (non-finite state or runaway)
EXIT_INTERRUPTED = 130


class InputError(Exception):
    """Bad input found by the command itself (e.g. an unwritable output)."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line and exit 2."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"{PROG}: error: {message}\n")


class _Deprecated(argparse.Action):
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


def _add_scenario(parser, omitted: str, example: str) -> None:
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
    _add_overrides(
        parser, f"override a field, e.g. --set {example} (repeatable; VALUE is YAML)"
    )


def _add_output_dir(parser, default: str | None, help_text: str) -> None:
    parser.add_argument(
        "--output-dir",
        metavar="DIR",
        default=default,
        help=f"{help_text}, created if its parent exists"
        + (f" (default: {default})" if default else ""),
    )


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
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
    _add_scenario(sim, "the bundled one named by --scenario", "controller.beta=0")
    sim.add_argument(
        "--output",
        metavar="FILE",
        default="run.npz",
        help="the result file to write (default: run.npz)",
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
    _add_scenario(dg, "every bundled scenario", "robots.count=6")
    _add_output_dir(dg, "diagrams", "folder to write into")

    fg = commands.add_parser(
        "figures",
        help="regenerate the paper's figures (PNG, SVG) and the measured table",
        description="Simulate the bundled paper scenarios and write every "
        "figure as PNG and SVG, and the table of measured figures as CSV and "
        "Markdown (also printed).",
    )
    _add_output_dir(fg, "figures", "folder to write into")
    fg.add_argument(
        "--only",
        nargs="+",
        metavar="NAME",
        default=None,
        help="only these figures (see --list)",
    )
    _add_overrides(fg, "override a field of every scenario, e.g. --set build=per_robot")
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
    _add_output_dir(an, None, "folder of RUN.html and RUN.gif (default: RUN.npz's)")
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
    _add_scenario(mc, "the bundled one named by --scenario", "robots.count=6")
    mc.add_argument(
        "--samples", type=int, required=True, metavar="N", help="number of draws"
    )
    _add_output_dir(mc, None, "study folder (required)")
    mc.add_argument(
        "--output",
        dest="output_dir",
        metavar="DIR",
        action=_Deprecated,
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


def _output_folder(path: str, option: str) -> str:
    """Checks the output folder ``path`` given by ``option``, creating it if
    its parent exists; returns ``path``."""
    if os.path.exists(path) and not os.path.isdir(path):
        raise InputError(f"{option} is not a folder: {path}")
    if not os.path.isdir(path):
        parent = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(parent):
            raise InputError(f"{option}'s parent folder does not exist: {parent}")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise InputError(f"{option}'s parent folder is not writable: {parent}")
        os.mkdir(path)
    if not os.access(path, os.W_OK | os.X_OK):
        raise InputError(f"{option} is not writable: {path}")
    return path


def _output_file(path: str, option: str) -> str:
    """Checks that the output file ``path`` given by ``option`` can be
    written: its folder exists and is writable; returns ``path``."""
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise InputError(f"{option} folder does not exist: {folder}")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"{option} folder is not writable: {folder}")
    if os.path.isdir(path):
        raise InputError(f"{option} is a folder, expected a file: {path}")
    return path


def _one_scenario(args):
    """Returns (name, Scenario): the one scenario SCENARIO/--scenario name."""
    scenarios = select_scenarios(
        args.source, name=args.scenario, overrides=args.overrides
    )
    if len(scenarios) > 1:
        where = args.source or "the bundled files"
        raise InputError(
            f"{args.command} needs one scenario, found {len(scenarios)} in "
            f"{where} ({', '.join(scenarios)}); choose one with --scenario NAME"
        )
    (item,) = scenarios.items()
    return item


class _Progress:
    """A one-line progress report on stderr: simulated time and wall time."""

    def __init__(self, name: str, duration: float, enabled: bool):
        self._name, self._duration = name, duration
        self._enabled = enabled
        self._tty = sys.stderr.isatty()
        self._start = time.perf_counter()
        self._last = -1.0
        self._last_t = 0.0

    def __call__(self, t: float) -> None:
        if not self._enabled or t <= self._last_t:
            return
        now = time.perf_counter()
        # On a terminal redraw often; in a log, write a line every 10 s.
        interval = 0.2 if self._tty else 10.0
        if now - self._last < interval and t < self._duration:
            return
        self._last, self._last_t = now, t
        elapsed = now - self._start
        fraction = t / self._duration if self._duration > 0 else 1.0
        eta = elapsed / fraction * (1.0 - fraction) if fraction > 0 else float("nan")
        line = (
            f"{self._name}: {t:.2f} / {self._duration:g} s simulated, "
            f"{elapsed:.1f} s elapsed, ~{eta:.0f} s left"
        )
        end = "\r" if self._tty and t < self._duration else "\n"
        print(line.ljust(78), end=end, file=sys.stderr, flush=True)


def _safety_report(result, radius: float) -> None:
    # Every robot counts: to the filter an abandoned one is an obstacle.
    activity = metrics.safety_activity(result)
    print(
        f"safety filter: changed the commands for "
        f"{activity['safety_active_time']:.4g} s (largest change "
        f"{activity['max_safety_correction']:.4g} N); closest robots "
        f"{metrics.min_distance(result.q):.4g} m, closer than "
        f"safety.min_distance = {radius:g} m for "
        f"{metrics.time_below(result.t, result.q, radius):.4g} s"
    )
    if activity["safety_relaxed_time"] > 0:
        status = zip(result.t, result.safety_status, strict=True)
        first = next(t for t, k in status if k > 1)
        print(
            f"{PROG}: the safety filter could not keep the distance within "
            f"robots.max_force for {activity['safety_relaxed_time']:.4g} s "
            f"(first at t = {first:.4g} s) and exceeded the limit there",
            file=sys.stderr,
        )


def _simulate(args) -> int:
    from drake_formation.run import simulate

    name, scenario = _one_scenario(args)
    _output_file(args.output, "--output")
    if not args.output.endswith(".npz"):
        raise InputError(f"--output must end in .npz, got {args.output!r}")
    progress = _Progress(name, scenario.duration, enabled=not args.quiet)
    result = simulate(scenario, progress=progress)
    result.save(args.output)
    if len(result.t):
        print(metrics.format_summary(metrics.summary(result)))
        if scenario.safety.min_distance > 0:
            _safety_report(result, scenario.safety.min_distance)
    print(f"wrote {args.output}")
    if not result.complete:
        print(
            f"{PROG}: run stopped early, {result.stop_reason}; "
            f"{args.output} holds the run until then",
            file=sys.stderr,
        )
        return EXIT_STOPPED
    return 0


def _list(args) -> int:
    scenarios = load_scenarios(args.file)
    width = max(map(len, scenarios), default=0)
    for name in sorted(scenarios):
        print(f"{name:{width}}  {scenarios[name].description}".rstrip())
    return 0


def _diagram(args) -> int:
    from drake_formation import drawings

    scenarios = select_scenarios(
        args.source, name=args.scenario, overrides=args.overrides
    )
    files, shared = drawings.distinct_diagram_files(scenarios)
    folder = _output_folder(args.output_dir, "--output-dir")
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
    folder = _output_folder(args.output_dir, "--output-dir")

    def progress(name, duration):
        return _Progress(name, duration, enabled=not args.quiet)

    paths = figures.generate(
        folder, only=args.only, progress=progress, overrides=args.overrides
    )
    for path in paths:
        print(f"wrote {path}")
    table = os.path.join(folder, "measured.md")
    if os.path.exists(table) and (args.only is None or "table" in args.only):
        with open(table) as f:
            print(f.read())
    return 0


def _animate(args) -> int:
    from drake_formation.plots import animation
    from drake_formation.result import Result

    if args.no_html and args.no_gif:
        raise InputError("nothing to write: --no-html and --no-gif both given")
    if not os.path.isfile(args.run):
        raise InputError(f"RUN.npz not found: {args.run}")
    if not args.fps > 0:
        raise InputError(f"--fps must be > 0, got {args.fps}")
    try:
        result = Result.load(args.run)
    except (OSError, KeyError, ValueError) as error:
        raise InputError(f"cannot read {args.run} as a result: {error}") from error
    stem = os.path.splitext(args.run)[0]
    if args.output_dir is not None:
        folder = _output_folder(args.output_dir, "--output-dir")
        stem = os.path.join(folder, os.path.basename(stem))
    outputs = [
        (write, _output_file(path or stem + extension, option))
        for write, path, skip, extension, option in (
            (animation.animate_html, args.html, args.no_html, ".html", "--html"),
            (animation.animate_gif, args.gif, args.no_gif, ".gif", "--gif"),
        )
        if not skip
    ]
    for write, path in outputs:
        print(f"wrote {write(result, path, fps=args.fps)}")
    return 0


def _montecarlo(args) -> int:
    from drake_formation import montecarlo

    _, scenario = _one_scenario(args)
    if args.output_dir is None:
        raise InputError("the following arguments are required: --output-dir")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    if not args.band > 0:
        raise InputError(f"--band must be > 0, got {args.band}")
    study = montecarlo.make_study(
        scenario,
        samples=args.samples,
        compare=args.compare,
        build=args.build,
        band=args.band,
    )
    if args.batch is not None and args.batch < 1:
        raise InputError(f"--batch must be >= 1, got {args.batch}")
    noise = scenario.measurement.position_noise or scenario.measurement.velocity_noise
    if (
        args.samples > 1
        and not args.allow_identical
        and not noise
        and not has_uncertainty(scenario.uncertainty)
    ):
        raise InputError(
            "the scenario has no uncertainty section and no measurement noise, so "
            "every sample would be the same run; set uncertainty.* (e.g. --set "
            '"uncertainty.mass_scale=!Uniform {min: 0.8, max: 1.2}") or pass '
            "--allow-identical"
        )
    folder = _output_folder(args.output_dir, "--output-dir")
    done = montecarlo.prepare_study(study, folder, resume=args.resume)
    # The folder may hold samples beyond --samples (a study resumed with
    # fewer): what is pending is what the jobs skip.
    pending = sum(1 for _ in study.jobs(skip=done))
    serial = args.serial
    if not pending:
        print(
            f"{PROG}: nothing to run: {folder} holds every one of the "
            f"{study.samples * len(study.variants)} runs asked for; the summary "
            "is written again",
            file=sys.stderr,
        )
        serial = True
    elif not (serial or args.workers or args.scheduler):
        batch = args.batch or montecarlo.choose_batch(study, pending, 1)
        estimate = montecarlo.serial_estimate(study, pending, batch)
        if estimate < montecarlo.SERIAL_BREAK_EVEN:
            serial = True
            print(
                f"{PROG}: running in this process: {pending} runs of about "
                f"{estimate:.1f} s in all are below the break-even of a local "
                f"cluster (~{montecarlo.SERIAL_BREAK_EVEN:g} s); --workers K "
                "forces one",
                file=sys.stderr,
            )
    workers = 1 if serial else args.workers or os.cpu_count() or 1
    if not (serial or args.scheduler):
        # Its imports run beside the check below and the cluster's start.
        montecarlo.start_worker_server()
    batch = args.batch
    problem = montecarlo.batch_problem(
        load_scenario(data=study.scenario, overrides=[f"build={study.build}"])
    )
    if not pending:
        batch = batch or 1
        note = ""
    elif batch is None:
        batch = montecarlo.choose_batch(study, pending, workers)
        note = (
            f"{PROG}: --batch {batch}"
            + (f" ({problem} cannot be batched)" if problem else "")
            + f": {batch} sample(s) per Simulator, for {pending} runs on "
            f"{'the scheduler' if args.scheduler else f'{workers} worker(s)'}"
        )
    elif batch > 1 and problem:
        note = (
            f"{PROG}: --batch {batch}: {problem} cannot be batched; running "
            "one sample per Simulator"
        )
        batch = 1
    else:
        note = ""

    def started():
        if note:
            print(note, file=sys.stderr)

    bar = _StudyProgress(enabled=not args.quiet)
    start = time.perf_counter()
    try:
        with contextlib.ExitStack() as stack:
            client = None
            if not serial:
                # Held open for the summary too: its workers draw the figures.
                client = stack.enter_context(
                    montecarlo.dask_client(
                        workers=args.workers, scheduler=args.scheduler
                    )
                )
            options = dict(on_row=bar, batch=batch, done=done)
            if serial:
                written = montecarlo.run_serial(
                    study, folder, on_start=started, **options
                )
            else:
                written = montecarlo.run_study(
                    study,
                    folder,
                    on_start=started,
                    client=client,
                    workers=args.workers,
                    scheduler=args.scheduler,
                    **options,
                )
            bar.close()
            wall = time.perf_counter() - start
            summary, markdown = montecarlo.write_summary(
                folder,
                run={
                    "rows": written,
                    "rows_before": len(done),
                    "wall_time_s": wall,
                    "samples_per_second": written / wall if written else None,
                    "batch": batch,
                    "workers": "scheduler" if args.scheduler else workers,
                },
                # Workers elsewhere draw with their own matplotlib and fonts.
                client=None if args.scheduler else client,
            )
    except KeyboardInterrupt:
        bar.close()
        print(
            f"{PROG}: interrupted; finished samples are in {folder}; "
            "run again with --resume to continue",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    print(markdown)
    print(f"wrote {os.path.join(folder, 'summary.md')}, summary.json, plots/")
    counts = summary["variants"].values()
    if counts and all(v["failed"] == v["samples"] for v in counts):
        print(
            f"{PROG}: error: every sample failed; their errors are in the rows "
            f"(pandas.read_parquet({os.path.join(folder, 'results')!r})['error'])",
            file=sys.stderr,
        )
        return 1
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


COMMANDS = {
    "simulate": _simulate,
    "list": _list,
    "diagram": _diagram,
    "figures": _figures,
    "animate": _animate,
    "montecarlo": _montecarlo,
}


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except (ScenarioError, FormationError, InputError, StudyError) as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        # The reader went away (`drake-formation list | head`): not an error.
        # Python would report the pipe again when it flushes stdout at exit.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as error:
        # E.g. the output disappearing or filling up while being written.
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"\n{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
