"""The commands that run or draw one thing: simulate, list, diagram,
figures, animate."""

import os
import sys

from drake_formation.analysis import metrics
from drake_formation.cli.common import (
    EXIT_STOPPED,
    PROG,
    InputError,
    Progress,
    one_scenario,
    output_file,
    output_folder,
)
from drake_formation.io import write_bytes, write_text
from drake_formation.scenario import (
    load_scenarios,
    select_scenarios,
)


def safety_report(result, radius: float) -> None:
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


def command_simulate(args) -> int:
    from drake_formation.run import simulate

    name, scenario = one_scenario(args)
    output_file(args.output, "--output")
    if not args.output.endswith(".npz"):
        raise InputError(f"--output must end in .npz, got {args.output!r}")
    if os.path.exists(args.output) and not args.overwrite:
        raise InputError(
            f"{args.output} exists: pass --overwrite to replace it, or another --output"
        )
    progress = Progress(name, scenario.duration, enabled=not args.quiet)
    result = simulate(scenario, progress=progress)
    result.save(args.output)
    if len(result.t):
        print(metrics.format_summary(metrics.summary(result)))
        if scenario.safety.min_distance > 0:
            safety_report(result, scenario.safety.min_distance)
    print(f"wrote {args.output}")
    if not result.complete:
        print(
            f"{PROG}: run stopped early, {result.stop_reason}; "
            f"{args.output} holds the run until then",
            file=sys.stderr,
        )
        return EXIT_STOPPED
    return 0


def command_list(args) -> int:
    scenarios = load_scenarios(args.file)
    width = max(map(len, scenarios), default=0)
    for name in sorted(scenarios):
        print(f"{name:{width}}  {scenarios[name].description}".rstrip())
    return 0


def command_diagram(args) -> int:
    from drake_formation import drawings

    if args.output_dir is None:  # the default once overwrote the tracked drawings
        raise InputError("the following arguments are required: --output-dir")
    scenarios = select_scenarios(
        args.source, name=args.scenario, overrides=args.overrides
    )
    files, shared = drawings.distinct_diagram_files(scenarios)
    folder = output_folder(args.output_dir, "--output-dir")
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


def command_figures(args) -> int:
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
    folder = output_folder(args.output_dir, "--output-dir")

    def progress(name, duration):
        return Progress(name, duration, enabled=not args.quiet)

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


def command_animate(args) -> int:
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
    except ValueError as error:
        raise InputError(str(error)) from None
    except OSError as error:
        raise InputError(f"cannot read {args.run}: {error}") from None
    stem = os.path.splitext(args.run)[0]
    if args.output_dir is not None:
        folder = output_folder(args.output_dir, "--output-dir")
        stem = os.path.join(folder, os.path.basename(stem))
    outputs = [
        (write, output_file(path or stem + extension, option))
        for write, path, skip, extension, option in (
            (animation.animate_html, args.html, args.no_html, ".html", "--html"),
            (animation.animate_gif, args.gif, args.no_gif, ".gif", "--gif"),
        )
        if not skip
    ]
    for write, path in outputs:
        print(f"wrote {write(result, path, fps=args.fps)}")
    return 0
