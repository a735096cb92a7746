"""Running a study's pending samples: on a Dask cluster (:func:`dask_client`,
:func:`run_study`) or in this process (:func:`run_serial`), appending
rows as batches finish."""

import contextlib
import logging
import math
import os
import threading
import time
import typing
import uuid

from drake_formation.montecarlo.batching import new_row, run_batch
from drake_formation.montecarlo.sampling import Study, StudyError
from drake_formation.montecarlo.storage import prepare_study, row_schema, write_rows
from drake_formation.montecarlo.workarounds import (
    WORKER_ENVIRON,
    quiet_interrupted_gathers,
    restore_environment,
    sigint_ignored,
    skip_forkserver_preload,
    start_worker_server,
)
from drake_formation.scenario import load_scenario


@contextlib.contextmanager
def dask_client(*, workers: int | None = None, scheduler: str | None = None):
    """Yields a Dask Client: on an existing scheduler (``tcp://HOST:PORT``),
    or on an embedded LocalCluster of ``workers`` processes (default: one
    per core), one thread each (Python systems hold the GIL), forked from
    :func:`start_worker_server`'s process where the platform has one. The
    embedded cluster sets back the environment variables its start changed
    (Dask sets its workers' in this process's os.environ), once started and
    once closed: a change the caller makes to those same variables meanwhile
    is undone."""
    from dask.distributed import Client, LocalCluster

    quiet_interrupted_gathers()
    # Closing a cluster makes the client log benign connection errors.
    quiet = logging.getLogger("distributed")
    level = quiet.level
    quiet.setLevel(logging.CRITICAL)
    try:
        yield from _client(Client, LocalCluster, workers, scheduler)
    finally:
        quiet.setLevel(level)


def _client(Client, LocalCluster, workers, scheduler):
    if scheduler:
        try:
            client = Client(scheduler, timeout=10)
        except OSError as error:
            raise StudyError(
                f"--scheduler {scheduler}: cannot connect ({error})"
            ) from error
        with client:
            yield client
        return
    forked = start_worker_server()
    import dask

    saved = dict(os.environ)
    config = dict(WORKER_ENVIRON)
    if forked:
        config["distributed.worker.multiprocessing-method"] = "forkserver"
        skip_forkserver_preload()
    try:
        with sigint_ignored(), dask.config.set(config):
            cluster = LocalCluster(
                n_workers=workers or os.cpu_count() or 1,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.CRITICAL,
            )
    finally:
        # Dask's nanny sets its pre-spawn variables (OMP_NUM_THREADS=1,
        # MALLOC_ARENA_MAX=1, PYTHONHASHSEED, ...) in this process's
        # environment to spawn a worker, and leaves them: every subprocess
        # this process started later would inherit them.
        changed = {
            k for k in {*saved, *os.environ} if saved.get(k) != os.environ.get(k)
        }
        restore_environment(saved, changed)
    try:
        with cluster, Client(cluster) as client:
            yield client
    finally:
        restore_environment(saved, changed)  # a worker restarted sets them again


# How often a worker reports a running batch's progress, s of wall time.
PROGRESS_INTERVAL = 0.5


def run_batch_reporting(jobs: list, topic: str, batch: int, interval: float):
    """:func:`run_batch` in a Dask worker, reporting the batch's progress to
    the client now and then (every ``interval`` s of wall time at most) as
    Dask events {"batch": batch, "fraction": done} of ``topic``."""
    from distributed import get_worker

    worker, last = get_worker(), -math.inf

    def report(fraction):
        nonlocal last
        now = time.monotonic()
        if now - last >= interval:
            last = now
            # A lost report loses nothing but a bar's motion.
            with contextlib.suppress(Exception):
                worker.log_event(topic, {"batch": batch, "fraction": float(fraction)})

    return run_batch(jobs, progress=report)


class _Progress:
    """The samples done, finished batches' and running batches' parts, for
    ``on_progress(done, total)``: rows count when written, a running batch
    its reported fraction of its samples (Dask events arrive on the
    client's thread, rows on the caller's)."""

    def __init__(self, on_progress, done: int, total: int, sizes: list):
        self._report, self._total, self._sizes = on_progress, total, sizes
        self._done, self._running = done, {}
        self._lock = threading.Lock()

    def running(self, batch: int, fraction: float) -> None:
        with self._lock:
            self._running[batch] = min(max(fraction, 0.0), 1.0) * self._sizes[batch]
            value = self._done + sum(self._running.values())
        self._report(value, self._total)

    def finished(self, batch: int, rows: int) -> None:
        with self._lock:
            self._running.pop(batch, None)
            self._done += rows
            value = self._done + sum(self._running.values())
        self._report(value, self._total)

    def event(self, event) -> None:
        """A Dask event (timestamp, {"batch", "fraction"})."""
        _, message = event
        self.running(int(message["batch"]), float(message["fraction"]))


def run_study(
    study: Study,
    folder: str,
    *,
    resume: bool = False,
    workers: int | None = None,
    scheduler: str | None = None,
    on_row: typing.Callable[[dict, int, int], None] | None = None,
    batch: int = 1,
    on_start: typing.Callable[[], None] | None = None,
    client=None,
    done: set | None = None,
    on_progress: typing.Callable[[float, int], None] | None = None,
) -> int:
    """Runs every pending sample of ``study`` on Dask, ``batch`` samples of
    a variant side by side per task (:func:`run_batch`), appending rows to
    ``folder``/results as batches finish. Returns the number of rows
    written.

    The Dask Client is ``client`` if given (``workers`` and ``scheduler``
    are then not used), else one of :func:`dask_client` for this call.
    ``on_row(row, done, total)`` is called after each row is saved,
    ``on_start()`` once the cluster is up, ``on_progress(done, total)``
    now and then with the samples done (a float: a running batch counts its
    reported fraction, see :func:`run_batch_reporting`). ``done``: what
    :func:`prepare_study` returned, if the caller called it (else it is
    called here). A KeyboardInterrupt cancels what is pending; what
    finished is kept.
    """
    from dask.distributed import as_completed

    if done is None:
        done = prepare_study(study, folder, resume=resume)
    batches = list(study.batches(batch, skip=done))
    total = study.samples * len(study.variants)
    schema = row_schema(load_scenario(data=study.scenario).robots.count)
    results = os.path.join(folder, "results")
    written = 0
    if not batches:
        return 0
    with contextlib.ExitStack() as stack:
        if client is None:
            client = stack.enter_context(
                dask_client(workers=workers, scheduler=scheduler)
            )
        if on_start is not None:
            on_start()
        progress = _Progress(
            on_progress or (lambda done, total: None),
            len(done),
            total,
            [len(jobs) for jobs in batches],
        )
        # One topic per study: a shared scheduler may run others.
        topic = f"drake-formation-progress-{uuid.uuid4().hex}"
        if on_progress is not None:
            client.subscribe_topic(topic, progress.event)
            stack.callback(client.unsubscribe_topic, topic)
        futures = [
            client.submit(
                run_batch_reporting, jobs, topic, k, PROGRESS_INTERVAL, pure=False
            )
            for k, jobs in enumerate(batches)
        ]
        keys = {f.key: k for k, f in enumerate(futures)}
        try:
            for future in as_completed(futures):
                try:
                    rows = future.result()
                except Exception as error:  # e.g. a worker died
                    rows = []
                    for job in batches[keys[future.key]]:
                        row = new_row(job)
                        row["status"] = "failed"
                        row["error"] = f"{type(error).__name__}: {error}"[:500]
                        rows.append(row)
                write_rows(results, rows, schema)
                progress.finished(keys[future.key], len(rows))
                for row in rows:
                    written += 1
                    if on_row is not None:
                        on_row(row, len(done) + written, total)
        finally:
            client.cancel(futures)
    return written


def run_serial(
    study: Study,
    folder: str,
    *,
    resume: bool = False,
    on_row=None,
    batch: int = 1,
    on_start=None,
    done: set | None = None,
    on_progress=None,
) -> int:
    """Runs the study in this process (no Dask); same rows and callbacks
    as run_study."""
    if done is None:
        done = prepare_study(study, folder, resume=resume)
    if on_start is not None:
        on_start()
    schema = row_schema(load_scenario(data=study.scenario).robots.count)
    total = study.samples * len(study.variants)
    written = 0
    batches = list(study.batches(batch, skip=done))
    progress = _Progress(
        on_progress or (lambda done, total: None),
        len(done),
        total,
        [len(jobs) for jobs in batches],
    )
    for k, jobs in enumerate(batches):
        rows = run_batch(jobs, progress=lambda f, k=k: progress.running(k, f))
        write_rows(os.path.join(folder, "results"), rows, schema)
        progress.finished(k, len(rows))
        for row in rows:
            written += 1
            if on_row is not None:
                on_row(row, len(done) + written, total)
    return written
