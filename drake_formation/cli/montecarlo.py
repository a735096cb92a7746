"""The ``montecarlo`` command: a study on Dask or in this process, its
progress bar, its summary, its Ctrl-C."""

import contextlib
import os
import sys
import threading
import time

from drake_formation.cli.common import (
    EXIT_INTERRUPTED,
    PROG,
    InputError,
    one_scenario,
    output_folder,
)
from drake_formation.scenario import (
    has_uncertainty,
    load_scenario,
)


def command_montecarlo(args) -> int:
    from drake_formation import montecarlo

    # --compare takes KEY=VALUE words: a word after them that is not one is
    # SCENARIO (argparse gives it to --compare).
    if args.source is None and args.compare and "=" not in args.compare[-1]:
        args.source = args.compare.pop()
    _, scenario = one_scenario(args)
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
    folder = output_folder(args.output_dir, "--output-dir")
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

    bar = StudyProgress(enabled=not args.quiet)

    def started():
        if note:
            print(note, file=sys.stderr)
        bar.progress(len(done), study.samples * len(study.variants))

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
            options = dict(on_row=bar, on_progress=bar.progress, batch=batch, done=done)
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


# tqdm's bar with the samples done as a whole number (running batches
# count their part, so the count is a float).
BAR_FORMAT = (
    "{l_bar}{bar}| {n:.0f}/{total_fmt} [{elapsed}<{remaining}, {rate_fmt}{postfix}]"
)


class StudyProgress:
    """A tqdm bar on stderr: samples done (running batches count the part
    they reported, so that it moves at the true rate from the start),
    failed, time left. Its calls may come from two threads (Dask's events,
    the rows)."""

    def __init__(self, enabled: bool):
        self._enabled = enabled
        self._bar = None
        self._failed = 0
        self._lock = threading.Lock()

    def _show(self, done: float, total: int) -> None:
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(
                total=total,
                initial=done,
                unit="sample",
                file=sys.stderr,
                dynamic_ncols=True,
                bar_format=BAR_FORMAT,
            )
        elif done > self._bar.n:
            self._bar.update(done - self._bar.n)

    def progress(self, done: float, total: int) -> None:
        """The samples done, ``done`` (a float) of ``total``."""
        if self._enabled:
            with self._lock:
                self._show(done, total)

    def __call__(self, row, done, total):
        if not self._enabled:
            return
        with self._lock:
            self._failed += row.get("status") != "ok"
            if self._bar is not None:
                self._bar.set_postfix(failed=self._failed, refresh=False)
            self._show(done, total)

    def close(self):
        with self._lock:
            if self._bar is not None:
                self._bar.close()
