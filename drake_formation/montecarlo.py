"""Monte Carlo studies: randomized runs through Drake's Simulator on Dask.

A study draws ``samples`` scenarios from a base scenario's ``uncertainty``
section, simulates each (and each ``--compare`` variant on the same draws,
so that variants are paired) in Dask worker processes, and appends one row
per finished sample to a Parquet dataset. Every sample is drawn from a
generator seeded by (``random_seed``, sample index): any sample can be re-run
alone (:func:`run_sample`) and gives the same numbers.

Layout of a study folder::

    study.yaml            the base scenario, variants, samples (for --resume)
    results/              Parquet dataset: one file per finished batch
    summary.json, summary.md, plots/*.png    written by :func:`summarize`
"""

import contextlib
import ctypes
import ctypes.util
import dataclasses
import itertools
import json
import logging
import math
import os
import signal
import sys
import threading
import time
import traceback
import typing

import numpy as np

from drake_formation.analysis import metrics
from drake_formation.io import atomic_write, write_bytes, write_text
from drake_formation.scenario import (
    GAIN_DRAWS,
    PER_ROBOT_DRAWS,
    Fault,
    ScenarioError,
    Uncertainty,
    draw_uncertainty,
    load_scenario,
    scenario_to_yaml,
    validate,
)

BASELINE = "baseline"
METRICS = (
    "max_position_error",
    "rms_position_error",
    "final_position_error",
    "max_sync_error",
    "rms_sync_error",
    "final_sync_error",
    "settling_time",
    "min_distance",
)


class StudyError(ValueError):
    """A study that cannot be run or resumed as asked (one line)."""


def sample_seed(random_seed: int, index: int) -> int:
    """Returns the generator seed of sample ``index`` (a 32-bit integer)."""
    sequence = np.random.SeedSequence([int(random_seed), int(index)])
    return int(sequence.generate_state(1, dtype=np.uint32)[0])


def sample_scenario(scenario, index: int):
    """Returns (the concrete scenario of sample ``index``, what was drawn):
    :func:`scenario_of_seed` with the sample's seed (:func:`sample_seed`)."""
    return scenario_of_seed(scenario, sample_seed(scenario.random_seed, index))


def scenario_of_seed(scenario, seed: int):
    """Returns (the concrete scenario drawn from ``scenario.uncertainty`` by
    a generator seeded with ``seed``, what was drawn).

    Draws as :func:`drake_formation.scenario.draw_uncertainty` says. The
    controller keeps the nominal mass and inertia (unless the scenario sets
    their estimates). The result has no uncertainty left and takes ``seed``
    as its ``random_seed`` (so ``measurement`` noise differs between
    samples); ScenarioError if a draw is invalid (e.g. a mass of zero).
    """
    from pydrake.common import RandomGenerator

    from drake_formation.model.formation import make_formation

    n = scenario.robots.count
    drawn = draw_uncertainty(scenario.uncertainty, n, RandomGenerator(seed))
    gains = drawn.pop("gains")

    out = dataclasses.replace(
        scenario,
        robots=dataclasses.replace(scenario.robots),
        controller=dataclasses.replace(scenario.controller, **gains),
        planner=dataclasses.replace(scenario.planner),
        uncertainty=Uncertainty(),
        # Each sample's measurement noise is its own realization.
        random_seed=seed,
    )
    if not (
        isinstance(scenario.controller.initial_mass_estimate, list)
        and scenario.controller.initial_mass_estimate
    ):
        out.controller.initial_mass_estimate = (
            scenario.initial_mass_estimates().tolist()
        )
    if not (
        isinstance(scenario.controller.rotational_inertia_estimate, list)
        and scenario.controller.rotational_inertia_estimate
    ):
        out.controller.rotational_inertia_estimate = (
            scenario.rotational_inertia_estimates().tolist()
        )
    out.robots.mass = (scenario.masses() * drawn["mass_scale"]).tolist()
    out.robots.rotational_inertia = (
        scenario.rotational_inertias() * drawn["rotational_inertia_scale"]
    ).tolist()
    q0 = scenario.initial_positions()
    if q0 is None:
        q0 = (
            make_formation(scenario.formation, scenario.robots.count)
            .reference(0.0)
            .q_desired
        )
    offset = np.reshape(drawn["initial_position_offset"], (n, 2))
    out.robots.initial_position = (q0 + offset).tolist()
    out.robots.initial_heading_deg = (
        np.degrees(scenario.initial_headings_rad())
        + drawn["initial_heading_offset_deg"]
    ).tolist()
    # A drawn actuator gain is a fault at t = 0, which a scheduled fault of
    # the robot at t = 0 overrides.
    faulted = {f.robot for f in scenario.planner.faults if f.time <= 0.0}
    if any(g != 1.0 for g in drawn["actuator_gain"]):
        out.planner.faults = [
            Fault(robot=i, time=0.0, actuator_gain=g)
            for i, g in enumerate(drawn["actuator_gain"])
            if i not in faulted
        ] + list(scenario.planner.faults)
    drawn.update(gains)
    validate(out)
    return out, {"seed": seed, **drawn}


@dataclasses.dataclass
class Study:
    """What a study runs: the base scenario (YAML text), the variants and
    their overrides, the number of samples, the build and the settling band
    (m)."""

    scenario: str
    samples: int
    variants: dict = dataclasses.field(default_factory=lambda: {BASELINE: []})
    build: str = "fleet"
    band: float = 1e-3

    def jobs(self, skip=frozenset()):
        """Yields each (variant, index) job not in ``skip``, sample by sample."""
        for index in range(self.samples):
            for variant, overrides in self.variants.items():
                if (variant, index) not in skip:
                    yield {
                        "scenario": self.scenario,
                        "variant": variant,
                        "overrides": list(overrides),
                        "index": index,
                        "build": self.build,
                        "band": self.band,
                    }

    def batches(self, size: int, skip=frozenset()):
        """Yields the pending jobs in lists of up to ``size``, each of one
        variant (a batch shares one scenario), the variants' batches in
        turn (so that what finishes first is paired)."""
        pending = list(self.jobs(skip))
        chunks = []
        for variant in self.variants:
            mine = [job for job in pending if job["variant"] == variant]
            chunks.append([mine[k : k + size] for k in range(0, len(mine), size)])
        for group in itertools.zip_longest(*chunks):
            yield from (chunk for chunk in group if chunk)


def _new_row(job: dict) -> dict:
    return {
        "variant": job["variant"],
        "sample": int(job["index"]),
        "seed": -1,
        "status": "ok",
        "error": "",
    }


def _base_scenario(job: dict):
    return load_scenario(
        data=job["scenario"], overrides=[*job["overrides"], f"build={job['build']}"]
    )


def _drawn(row: dict, base, index: int):
    """Draws sample ``index`` of ``base`` into ``row``; returns its scenario."""
    row["seed"] = sample_seed(base.random_seed, index)
    scenario, drawn = scenario_of_seed(base, row["seed"])
    row.update({f"drawn_{k}": v for k, v in drawn.items() if k != "seed"})
    return scenario


def _measured(row: dict, figures: dict, stop_reason: str) -> None:
    row.update(figures)
    if stop_reason:
        row["status"] = "diverged"
        row["error"] = stop_reason
        row["converged"] = False


def _failed(row: dict, error: Exception) -> None:
    row["status"] = "failed"
    row["error"] = " ".join(f"{type(error).__name__}: {error}".split())[:500]
    if not isinstance(error, ScenarioError | ValueError):
        row["error"] += " | " + traceback.format_exc(limit=1).splitlines()[-1]


def run_sample(job: dict) -> dict:
    """Runs one sample in this process and returns its result row.

    ``job`` is a plain dict (see :meth:`Study.jobs`), so a Dask worker can
    receive it. Never raises for a failing sample: the row then has
    ``status`` "failed" and the one-line ``error``.
    """
    from drake_formation.run import simulate

    start = time.perf_counter()
    row = _new_row(job)
    try:
        base = _base_scenario(job)
        result = simulate(_drawn(row, base, job["index"]))
        figures = metrics.sample_metrics(result, job["band"]) if len(result.t) else {}
        _measured(row, figures, result.stop_reason)
    except Exception as error:  # recorded, the study goes on
        _failed(row, error)
    row["wall_time"] = time.perf_counter() - start
    return row


def batch_problem(scenario) -> str:
    """Returns why ``scenario``'s samples cannot run side by side in one
    Simulator ("" if they can): :func:`drake_formation.build.batch_problem`."""
    from drake_formation.build import batch_problem

    return batch_problem(scenario)


def _batch_diagram(jobs: list, base):
    from drake_formation import cache
    from drake_formation.run import check_scenario

    check_scenario(base)
    return cache.diagram_for(base, copies=len(jobs), log="positions")


# glibc's malloc maps every array above its mmap threshold (128 kB at
# first, adapting) anew and unmaps it when freed, and returns the top of its
# heap to the system past its trim threshold. A batch of 100 samples
# allocates and frees arrays of 0.1 to 200 MB at every step, noise block and
# measurement: 250,000 to 300,000 page faults per batch, 10 to 20 % of its
# time (measured on the 2-core machine; README). Above these thresholds the
# freed memory stays in the process for the next array.
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
_KEEP_FREED = ((M_MMAP_THRESHOLD, 512 * 2**20), (M_TRIM_THRESHOLD, 1024 * 2**20))
# glibc before 2.35 takes an mmap threshold of at most 32 MiB.
_OLD_GLIBC_MMAP_THRESHOLD = 32 * 2**20
_freed_kept = None


def keep_freed_memory() -> bool:
    """Tells this process's C allocator (glibc's) to keep freed memory for
    reuse rather than return it to the system at once: arrays up to 512 MiB
    (32 MiB before glibc 2.35) come from its heap, and up to 1 GiB of freed
    heap stays in the process. In a thread other than the main one (a Dask
    worker's task) glibc's heaps grow 64 MiB at a time, and a larger array
    is still mapped anew: there a warm batch of 100 took 63,000 page faults
    (109,000 without; 400 in the main thread), unless the process has one
    heap for all threads (environment variable MALLOC_ARENA_MAX=1, which
    :func:`dask_client`'s local cluster sets: 250). :func:`run_batch` calls it;
    the process's resident memory then stays near its peak. Returns whether
    the allocator took both settings (False off glibc, where nothing
    changes)."""
    global _freed_kept
    if _freed_kept is None:
        try:
            mallopt = ctypes.CDLL(ctypes.util.find_library("c")).mallopt
        except (OSError, AttributeError, TypeError):
            _freed_kept = False  # not glibc
        else:
            taken = [mallopt(option, value) == 1 for option, value in _KEEP_FREED]
            if not taken[0]:
                taken[0] = mallopt(M_MMAP_THRESHOLD, _OLD_GLIBC_MMAP_THRESHOLD) == 1
            _freed_kept = all(taken)
    return _freed_kept


def run_batch(jobs: list) -> list:
    """Runs samples of one variant side by side in one Drake Simulator
    (:func:`drake_formation.run.simulate_batch`) and returns their rows, in
    order; each row equals its :func:`run_sample` row (the copies share no
    signal; in continuous mode they share the integrator's step size, so
    rows agree to its accuracy). A sample whose draw is invalid gets its failed
    row and stays out of the batch; a batch of one, a scenario that cannot
    be batched (:func:`batch_problem`) or a batch that raises runs sample
    by sample (the last says so on stderr, one line). ``wall_time`` is the
    batch's wall time shared equally. Never raises for a failing sample.
    """
    from drake_formation.run import simulate_batch_metrics

    keep_freed_memory()
    if len(jobs) == 1:
        return [run_sample(jobs[0])]
    start = time.perf_counter()
    try:
        base = _base_scenario(jobs[0])
    except Exception:  # every sample reports the error itself
        return [run_sample(job) for job in jobs]
    if batch_problem(base):
        return [run_sample(job) for job in jobs]
    rows, ready = [], []
    for job in jobs:
        row = _new_row(job)
        try:
            ready.append((row, _drawn(row, base, job["index"])))
        except Exception as error:
            _failed(row, error)
        rows.append(row)
    if ready:
        try:
            built = None
            if len(ready) == len(jobs):
                built = _batch_diagram(jobs, base)
            measured = simulate_batch_metrics(
                base,
                [row["seed"] for row, _ in ready],
                [s for _, s in ready],
                jobs[0]["band"],
                built=built,
            )
        except Exception as error:
            # Each sample then reports its own error, if it has one; say
            # that the batch did not run, or the fallback hides a bug.
            message = " ".join(str(error).split())[:200]
            print(
                f"drake-formation: a batch of {len(jobs)} samples failed "
                f"({type(error).__name__}: {message}); running them one by one",
                file=sys.stderr,
                flush=True,
            )
            return [run_sample(job) for job in jobs]
        for (row, _), (figures, stop_reason) in zip(ready, measured, strict=True):
            _measured(row, figures, stop_reason)
    share = (time.perf_counter() - start) / len(jobs)
    for row in rows:
        row["wall_time"] = share
    return rows


def _schema(n: int):
    import pyarrow as pa

    floats = pa.list_(pa.float64())
    fields = [
        ("variant", pa.string()),
        ("sample", pa.int64()),
        ("seed", pa.int64()),
        ("status", pa.string()),
        ("error", pa.string()),
        *(
            (f"drawn_{k}", floats)
            for k in (*PER_ROBOT_DRAWS, "initial_position_offset")
        ),
        *((f"drawn_{k}", pa.float64()) for k in GAIN_DRAWS),
        *((k, pa.float64()) for k in METRICS),
        ("theorem1_margin", pa.float64()),
        ("converged", pa.bool_()),
        ("wall_time", pa.float64()),
    ]
    return pa.schema(fields)


def _write_rows(folder: str, rows: list, schema) -> None:
    """Writes the rows of one batch (one variant) as one Parquet file,
    atomically, named after its variant and first sample: a sample is in
    one batch only, so that names never collide, and a study of 10,000
    samples reads back 20,000 rows from a hundred files, not 20,000."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not rows:
        return
    full = []
    for row in rows:
        record = {name: row.get(name) for name in schema.names}
        for name, value in record.items():
            kind = schema.field(name).type
            if value is None and name.startswith("drawn_") and pa.types.is_list(kind):
                record[name] = []
            elif value is None and pa.types.is_floating(kind):
                record[name] = math.nan
        full.append(record)
    table = pa.Table.from_pylist(full, schema=schema)
    first = rows[0]
    final = os.path.join(folder, f"{first['variant']}-{first['sample']:07d}.parquet")
    with atomic_write(final) as temporary:
        pq.write_table(table, temporary)


def _result_files(folder: str) -> list:
    """The study's finished Parquet files (a hidden one is being written)."""
    results = os.path.join(folder, "results")
    if not os.path.isdir(results):
        return []
    return sorted(
        os.path.join(results, f)
        for f in os.listdir(results)
        if f.endswith(".parquet") and not f.startswith(".")
    )


def read_results(folder: str):
    """Returns the study's rows as a pandas DataFrame (empty if none)."""
    import pandas as pd

    files = _result_files(folder)
    if not files:
        return pd.DataFrame()
    return pd.read_parquet(files)


def prepare_study(study: Study, folder: str, *, resume: bool = False) -> set:
    """Creates the study folder (``folder``/study.yaml, results/) or, with
    ``resume``, checks that it holds this study; returns the (variant,
    sample index) pairs it already holds. StudyError if ``folder`` holds
    another study, or any study without ``resume``, or, with ``resume``,
    files but no study.yaml."""
    from pydrake.common.yaml import yaml_dump

    path = os.path.join(folder, "study.yaml")
    record = dataclasses.asdict(study)
    if os.path.exists(path):
        if not resume:
            raise StudyError(
                f"--output-dir {folder} already holds a study; use --resume to "
                "continue it or choose another folder"
            )
        from pydrake.common.yaml import yaml_load_data

        with open(path) as f:
            old = yaml_load_data(f.read())
        for key in ("scenario", "variants", "build", "band"):
            if old.get(key) != record[key]:
                raise StudyError(
                    f"--resume: the {key} differ from those of the study in {folder}; "
                    "resume with the same scenario and options"
                )
    elif resume and os.path.isdir(folder) and os.listdir(folder):
        raise StudyError(f"--resume: {folder} holds no study.yaml")
    os.makedirs(os.path.join(folder, "results"), exist_ok=True)
    write_text(path, yaml_dump(record))
    done = _read_columns(folder, ("variant", "sample"))
    if not done:
        return set()
    return set(zip(done["variant"], map(int, done["sample"]), strict=True))


def make_study(
    scenario,
    *,
    samples: int,
    compare=(),
    variants=None,
    build: str = "fleet",
    band: float = 1e-3,
) -> Study:
    """Returns a Study of ``scenario`` with a baseline and, if ``compare``
    overrides are given, one variant named after them; ``variants``
    ({name: [overrides]}) adds more, all on the same draws."""
    if samples < 1:
        raise StudyError(f"--samples must be >= 1, got {samples}")
    all_variants = {BASELINE: []}
    if compare:
        all_variants[" ".join(compare)] = list(compare)
    for name, overrides in (variants or {}).items():
        if name in all_variants:
            raise StudyError(f"variant name {name!r} is used twice")
        all_variants[name] = list(overrides)
    for overrides in all_variants.values():
        # Fail now, not in every worker, if an override is malformed.
        load_scenario(data=scenario_to_yaml(scenario), overrides=overrides)
    variants = all_variants
    return Study(
        scenario=scenario_to_yaml(scenario),
        samples=int(samples),
        variants=variants,
        build=build,
        band=float(band),
    )


# Dask's nanny sets MALLOC_TRIM_THRESHOLD_=65536 in its workers, which also
# fixes glibc's mmap threshold, so every array over 128 kB is mapped and
# unmapped anew: a batch ran 2x slower (measured). A task runs in a thread,
# whose glibc heaps grow 64 MiB at a time; with one heap for every thread, as
# a plain process's main thread has, a warm batch of 100 took 250 page
# faults, not 68,000 (measured).
# The rest are Dask's own defaults (one OpenMP, MKL and OpenBLAS thread),
# named here so that the worker server gets them before Dask is imported.
_WORKER_ENVIRON = {
    f"distributed.nanny.pre-spawn-environ.{name}": value
    for name, value in {
        "MALLOC_TRIM_THRESHOLD_": None,
        "MALLOC_ARENA_MAX": "1",
        "OMP_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
        "OPENBLAS_NUM_THREADS": "1",
    }.items()
}
# What the embedded cluster's worker server imports before it forks them.
_SERVER_MODULES = ["distributed", "drake_formation.montecarlo"]


def start_worker_server() -> bool:
    """Starts, in the background, the process that the embedded cluster's
    workers are forked from (multiprocessing's forkserver), which imports
    Dask and this package first: a worker then starts in milliseconds, not
    in the second that a new interpreter's imports took (measured, runs
    alternated: 200 paired samples of paper_study took 16.5 and 16.8 s wall
    with spawned workers, 15.6 and 15.7 s with forked ones).
    Called early, its imports run beside the caller's own work;
    :func:`dask_client` calls it otherwise. Returns whether workers will be
    forked: on Linux, if the server starts (elsewhere, or if it cannot,
    the cluster spawns them as Dask does). The server starts once per
    process, with the workers' environment (Dask's
    ``distributed.nanny.pre-spawn-environ`` as its nanny reads it, and its
    PYTHONHASHSEED: OMP_NUM_THREADS=1, MALLOC_ARENA_MAX=1, ...) and
    Ctrl-C ignored (only this process stops; it shuts the workers down); a
    forkserver that this process started before is reused as it is. It
    stays until this process exits (110 MiB resident here, measured), so
    that the next cluster starts as fast."""
    import multiprocessing
    from multiprocessing import forkserver

    # Elsewhere spawned: macOS's system libraries are not safe across a fork.
    linux = sys.platform.startswith("linux")
    if not linux or "forkserver" not in multiprocessing.get_all_start_methods():
        return False
    import dask

    # Without importing Dask's distributed (0.35 s), which the server does.
    with dask.config.set(_WORKER_ENVIRON):  # undone in place on exit: copied
        config = dict(dask.config.get("distributed.nanny.pre-spawn-environ"))
    # As Dask's nanny reads it: a variable set here wins, None sets nothing,
    # and the nanny's hash seed (one for every worker, restarted ones too).
    environ = {k: os.environ.get(k, str(v)) for k, v in config.items() if v is not None}
    if environ.get("PYTHONHASHSEED") in (None, "0"):
        environ["PYTHONHASHSEED"] = "6640"
    saved = dict(os.environ)
    try:
        with _sigint_ignored():
            os.environ.update(environ)
            forkserver.set_forkserver_preload(_SERVER_MODULES)
            forkserver.ensure_running()
    except OSError:
        return False  # the cluster spawns its workers instead
    finally:
        _restore_environment(saved, environ)
    return True


@contextlib.contextmanager
def _sigint_ignored():
    """Ignores Ctrl-C inside (in the main thread, the only one that may set
    a handler): processes started there inherit the ignored SIGINT, so that
    a Ctrl-C, which reaches the whole process group, stops only this
    process, which shuts them down."""
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        yield
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)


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
    config = dict(_WORKER_ENVIRON)
    if forked:
        config["distributed.worker.multiprocessing-method"] = "forkserver"
        # Dask would import its optional packages here (pandas: 0.4 s) to
        # choose what the forkserver preloads; it is running already.
        import distributed.utils

        if hasattr(distributed.utils, "_forkserver_preload_set"):
            distributed.utils._forkserver_preload_set = True
    try:
        with _sigint_ignored(), dask.config.set(config):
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
        _restore_environment(saved, changed)
    try:
        with cluster, Client(cluster) as client:
            yield client
    finally:
        _restore_environment(saved, changed)  # a worker restarted sets them again


def _restore_environment(saved: dict, keys) -> None:
    """Sets ``keys`` of os.environ back to their values in ``saved``
    (removes those it did not hold)."""
    for key in keys:
        if key in saved:
            os.environ[key] = saved[key]
        else:
            os.environ.pop(key, None)


# The largest batch chosen by default (paper_study on the 2-core machine,
# warm: 82.8, 63.2, 54.7 and 61.2 ms per run in batches of 50, 100, 200 and
# 400; `python benchmarks/run.py --sections montecarlo`; since batches log
# their positions alone, 79.7, 67.4, 62.6 and 57.1 ms in a slower hour:
# 400 not yet weighed against 200), and the memory a batch may take (a
# fraction of the machine's, per worker).
MAX_BATCH = 200
MEMORY_FRACTION = 0.25
# Bytes per robot and logged sample that a batch holds at its peak: the
# log of the positions, the arrays they are measured from and the heap kept
# (paper_study: peak resident memory 214, 334, 575 and 1004 MiB in batches
# of 50, 100, 200 and 400, imports included: 2.1 MiB more per sample from
# 200 to 400, that is 56 bytes per robot and logged sample;
# benchmarks/RESULTS.md; 186 when a batch logged the whole state).
BATCH_BYTES = 8 * 7


def choose_batch(study: Study, pending: int, workers: int) -> int:
    """Returns the default batch size: the fewest batches that give every
    worker one (a batch holds one variant's samples: the pending samples of
    a variant in ceil(workers / variants) batches; with more variants than
    workers, or not a multiple of them, some workers run more batches than
    others), of at most MAX_BATCH, of nearly equal size, and at most what
    keeps one batch's memory (BATCH_BYTES per robot and logged sample)
    within MEMORY_FRACTION of this machine's memory per worker; 1 when the
    scenario cannot be batched (:func:`batch_problem`)."""
    from drake_formation.build import logger_period

    scenario = load_scenario(data=study.scenario, overrides=[f"build={study.build}"])
    if batch_problem(scenario):
        return 1
    variants = max(1, len(study.variants))
    per_variant = math.ceil(pending / variants)
    split = math.ceil(max(1, workers) / variants)
    size = max(1, min(MAX_BATCH, math.ceil(per_variant / split)))
    size = math.ceil(per_variant / math.ceil(per_variant / size))
    period = logger_period(scenario.controller, scenario.log_period)
    per_sample = BATCH_BYTES * scenario.robots.count * (scenario.duration / period + 2)
    memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    return max(1, min(size, int(MEMORY_FRACTION * memory / workers // per_sample)))


# Seconds per robot per control step of a run (paper_study, 20 robots, on
# the 2-core machine of the README: batches of 50, 96 ms per 10-s run, and
# one sample per Simulator), and the serial compute time below which a study runs faster
# in this process than on a 2-worker local cluster (measured, its workers
# forked from start_worker_server's process: paper_study runs of 4 s, 50 in
# 5.4-5.6 s serially and 6.2-6.5 s on the cluster, 100 in 6.8-7.2 s and
# 6.5-8.2 s, 200 in 7.7-8.5 s and 7.2 s; estimated 1.9, 3.8 and 7.7 s).
COST_PER_ROBOT_STEP = {"batched": 2.4e-6, "single": 40e-6}
SERIAL_BREAK_EVEN = 6.0  # s


def serial_estimate(study: Study, pending: int, batch: int) -> float:
    """Returns the estimated compute time (s) of ``pending`` runs of
    ``study`` in this process, in batches of ``batch``."""
    from drake_formation.build import logger_period

    scenario = load_scenario(data=study.scenario, overrides=[f"build={study.build}"])
    steps = scenario.duration / logger_period(scenario.controller, scenario.log_period)
    cost = COST_PER_ROBOT_STEP["batched" if batch > 1 else "single"]
    return pending * scenario.robots.count * steps * cost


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
) -> int:
    """Runs every pending sample of ``study`` on Dask, ``batch`` samples of
    a variant side by side per task (:func:`run_batch`), appending rows to
    ``folder``/results as batches finish. Returns the number of rows
    written.

    The Dask Client is ``client`` if given (``workers`` and ``scheduler``
    are then not used), else one of :func:`dask_client` for this call.
    ``on_row(row, done, total)`` is called after each row is saved,
    ``on_start()`` once the cluster is up. ``done``: what
    :func:`prepare_study` returned, if the caller called it (else it is
    called here). A KeyboardInterrupt cancels what is pending; what
    finished is kept.
    """
    from dask.distributed import as_completed

    if done is None:
        done = prepare_study(study, folder, resume=resume)
    batches = list(study.batches(batch, skip=done))
    total = study.samples * len(study.variants)
    schema = _schema(load_scenario(data=study.scenario).robots.count)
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
        futures = [client.submit(run_batch, jobs, pure=False) for jobs in batches]
        keys = {f.key: jobs for f, jobs in zip(futures, batches, strict=True)}
        try:
            for future in as_completed(futures):
                try:
                    rows = future.result()
                except Exception as error:  # e.g. a worker died
                    rows = []
                    for job in keys[future.key]:
                        row = _new_row(job)
                        row["status"] = "failed"
                        row["error"] = f"{type(error).__name__}: {error}"[:500]
                        rows.append(row)
                _write_rows(results, rows, schema)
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
) -> int:
    """Runs the study in this process (no Dask); same rows as run_study."""
    if done is None:
        done = prepare_study(study, folder, resume=resume)
    if on_start is not None:
        on_start()
    schema = _schema(load_scenario(data=study.scenario).robots.count)
    total = study.samples * len(study.variants)
    written = 0
    for jobs in study.batches(batch, skip=done):
        rows = run_batch(jobs)
        _write_rows(os.path.join(folder, "results"), rows, schema)
        for row in rows:
            written += 1
            if on_row is not None:
                on_row(row, len(done) + written, total)
    return written


def _statistics(values) -> dict:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return {"count": 0}
    mean = float(np.mean(values))
    std = float(np.std(values, ddof=1)) if values.size > 1 else 0.0
    half = 1.96 * std / math.sqrt(values.size)
    q05, q50, q95 = (float(x) for x in np.quantile(values, [0.05, 0.5, 0.95]))
    return {
        "count": int(values.size),
        "mean": mean,
        "std": std,
        "ci95": [mean - half, mean + half],
        "q05": q05,
        "median": q50,
        "q95": q95,
        "min": float(np.min(values)),
        "max": float(np.max(values)),
    }


# The columns of the rows that a summary reads.
SUMMARY_COLUMNS = ("variant", "sample", "status", "converged", *METRICS)


def _column(name: str, values) -> np.ndarray:
    """A summary column as an array: floats for a metric (NaN where
    missing), objects for the others."""
    return np.array(values, dtype=float if name in METRICS else object)


def summarize(frame) -> dict:
    """Returns the study summary of its rows (a DataFrame, as
    :func:`read_results` returns): per variant, each metric's mean, std,
    quantiles and 95% confidence interval of the mean (normal approximation),
    failures and convergence rate; and per variant against the baseline the
    paired differences (variant - baseline, same samples)."""
    if frame.empty:
        return _summary({})
    return _summary({name: _column(name, frame[name]) for name in SUMMARY_COLUMNS})


def _summary(columns: dict) -> dict:
    """:func:`summarize` of the rows' SUMMARY_COLUMNS as arrays (none: no
    rows)."""
    out = {"variants": {}, "paired_differences": {}}
    if not columns or not len(columns["variant"]):
        return out
    variant, status = columns["variant"], columns["status"]
    ok = status == "ok"
    # In the order the variants first appear in the rows (read_results: in
    # the order of the files' names, variant then first sample).
    names = [str(v) for v in dict.fromkeys(variant.tolist())]
    for name in names:
        mine = variant == name
        good = mine & ok
        # Rows without the flag (None, NaN or NA in a frame) do not count.
        flags = columns["converged"][good]
        converged = [bool(x) for x in flags if isinstance(x, bool | np.bool_)]
        out["variants"][name] = {
            "samples": int(mine.sum()),
            "failed": int((mine & (status == "failed")).sum()),
            "diverged": int((mine & (status == "diverged")).sum()),
            "converged": float(np.mean(converged)) if converged else math.nan,
            "metrics": {m: _statistics(columns[m][good]) for m in METRICS},
        }

    def rows_by_sample(name):
        rows = np.flatnonzero(ok & (variant == name))
        return dict(zip(columns["sample"][rows].tolist(), rows.tolist(), strict=True))

    base = rows_by_sample(BASELINE)
    for name in names:
        if name == BASELINE:
            continue
        other = rows_by_sample(name)
        common = [sample for sample in base if sample in other]
        mine, theirs = [other[s] for s in common], [base[s] for s in common]
        out["paired_differences"][name] = {
            m: _statistics(columns[m][mine] - columns[m][theirs]) for m in METRICS
        }
    return out


def _summary_columns(folder: str) -> dict:
    """The SUMMARY_COLUMNS of the study's rows as arrays (:func:`_column`);
    {} if there are none."""
    columns = _read_columns(folder, SUMMARY_COLUMNS)
    return {name: _column(name, values) for name, values in columns.items()}


def _read_columns(folder: str, names) -> dict:
    """{name: list of values} of the study's rows, read with pyarrow (the
    study wrote them with it; pandas takes 0.4 s to import); {} if there are
    none. A column a file lacks (an older study, resumed) is None there."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = _result_files(folder)
    if not files:
        return {}
    tables = []
    for path in files:
        # ParquetFile, not read_table: its datasets import pandas.
        file = pq.ParquetFile(path)
        present = set(file.schema_arrow.names)
        tables.append(file.read(columns=[c for c in names if c in present]))
    table = pa.concat_tables(tables, promote_options="default")
    # Through lists: pyarrow's to_numpy imports pandas too.
    return {
        name: table.column(name).to_pylist()
        if name in table.column_names
        else [None] * table.num_rows
        for name in names
    }


def summary_markdown(summary: dict) -> str:
    """Returns the summary as Markdown tables."""
    lines = []
    run = summary.get("run")
    if run:
        before = run.get("rows_before") or 0
        if run["rows"]:
            line = (
                f"{run['rows']} runs in {run['wall_time_s']:.1f} s "
                f"({run['samples_per_second']:.3g} per second), batch {run['batch']}, "
                f"workers: {run['workers']}"
            )
            if before:
                line += f"; {before} runs were there before (--resume)"
        else:
            line = "no runs" + (
                f": the {before} runs were there before (--resume)" if before else ""
            )
        lines += [line, ""]
    for variant, data in summary["variants"].items():
        lines += [
            f"### {variant}",
            "",
            f"{data['samples']} samples, {data['failed']} failed, "
            f"converged: {data['converged']:.0%}",
            "",
            "| metric | mean | 95% CI | q05 | median | q95 |",
            "| --- | --- | --- | --- | --- | --- |",
        ]
        for name, s in data["metrics"].items():
            if s["count"]:
                lines.append(
                    f"| {name} | {s['mean']:.4g} | [{s['ci95'][0]:.4g}, "
                    f"{s['ci95'][1]:.4g}] | {s['q05']:.4g} | "
                    f"{s['median']:.4g} | {s['q95']:.4g} |"
                )
        lines.append("")
    for variant, data in summary["paired_differences"].items():
        lines += [
            f"### {variant} - {BASELINE} (paired)",
            "",
            "| metric | mean difference | 95% CI | samples |",
            "| --- | --- | --- | --- |",
        ]
        for name, s in data.items():
            if s["count"]:
                lines.append(
                    f"| {name} | {s['mean']:.4g} | [{s['ci95'][0]:.4g}, "
                    f"{s['ci95'][1]:.4g}] | {s['count']} |"
                )
        lines.append("")
    return "\n".join(lines)


def write_summary(
    folder: str, run: dict | None = None, *, client=None
) -> tuple[dict, str]:
    """Reads the study's rows, writes summary.json, summary.md and
    plots/NAME.png (per metric, :func:`metric_figure`), and returns the
    summary and its Markdown. ``run`` (rows written by this run, rows the
    folder held before it, wall time in s, samples per second or None for a
    run that wrote none, batch size, workers), if given, is recorded under
    "run". With a Dask ``client``, its workers draw the figures side by
    side (eight took 1.5 to 1.8 s on the local cluster's two workers, 2.0
    to 2.4 s in this process, measured). They draw with their own
    matplotlib settings (their matplotlibrc and fonts, not this process's
    rcParams): the same bytes as here for workers of this machine's
    installation that this process has not restyled."""
    columns = _summary_columns(folder)
    summary = _summary(columns)
    if run is not None:
        summary["run"] = dict(run)
    markdown = summary_markdown(summary)
    write_text(os.path.join(folder, "summary.json"), json.dumps(summary, indent=2))
    write_text(os.path.join(folder, "summary.md"), markdown)
    if not summary["variants"]:
        return summary, markdown
    ok = columns["status"] == "ok"
    variants = list(summary["variants"])
    names, data = [], []
    for name in METRICS:
        values = [columns[name][ok & (columns["variant"] == v)] for v in variants]
        values = [v[np.isfinite(v)] for v in values]
        if any(len(v) for v in values):
            names.append(name)
            data.append(values)
    plots = os.path.join(folder, "plots")
    os.makedirs(plots, exist_ok=True)
    if not names:
        return summary, markdown
    count = len(names)
    if client is None:
        pngs = list(map(metric_figure, names, [variants] * count, data))
    else:
        futures = client.map(metric_figure, names, [variants] * count, data, pure=False)
        pngs = client.gather(futures)
    for name, png in zip(names, pngs, strict=True):
        write_bytes(os.path.join(plots, f"{name}.png"), png)
    return summary, markdown


def metric_figure(name: str, variants: list, values: list) -> bytes:
    """Returns the PNG (100 dpi) of one metric of a study: per variant the
    histogram of its finite values (``values``: one array per variant, in
    the units of :func:`_label`), 20 bins shared by all variants, and its
    box plot."""
    import io

    from matplotlib.figure import Figure  # no pyplot: the caller's backend stays

    fig = Figure(figsize=(10, 3.6))
    hist, box = fig.subplots(1, 2)
    # A filled outline per variant draws as fast as one bar (not 20).
    bins = np.histogram_bin_edges(np.concatenate(values), bins=20)
    for variant, v in zip(variants, values, strict=True):
        hist.hist(v, bins=bins, alpha=0.6, label=variant, histtype="stepfilled")
    hist.set_xlabel(_label(name))
    hist.set_ylabel("samples")
    hist.legend(fontsize="small")
    box.boxplot(list(values), tick_labels=variants)
    box.set_ylabel(_label(name))
    fig.tight_layout()
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=100)
    return png.getvalue()


def _label(name: str) -> str:
    # Every metric is an error or a distance (m: the sync error is c e with a
    # dimensionless coupling c), but the settling time.
    unit = "s" if name == "settling_time" else "m"
    return f"{name.replace('_', ' ')} ({unit})"
