"""Running samples: one per Simulator (:func:`run_sample`) or a batch of
one variant's samples side by side in one (:func:`run_batch`), and the
default batch size and serial estimate of a study."""

import math
import os
import sys
import time
import traceback

from drake_formation.analysis import metrics
from drake_formation.montecarlo.sampling import Study, sample_seed, scenario_of_seed
from drake_formation.montecarlo.workarounds import keep_freed_memory
from drake_formation.scenario import ScenarioError, load_scenario


def new_row(job: dict) -> dict:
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
    row = new_row(job)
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


def run_batch(jobs: list, progress=None) -> list:
    """Runs samples of one variant side by side in one Drake Simulator
    (:func:`drake_formation.run.simulate_batch`) and returns their rows, in
    order; each row equals its :func:`run_sample` row (the copies share no
    signal; in continuous mode they share the integrator's step size, so
    rows agree to its accuracy). A sample whose draw is invalid gets its failed
    row and stays out of the batch; a batch of one, a scenario that cannot
    be batched (:func:`batch_problem`) or a batch that raises runs sample
    by sample (the last says so on stderr, one line). ``wall_time`` is the
    batch's wall time shared equally. Never raises for a failing sample.
    ``progress(fraction)``, if given, is called now and then with the
    fraction of the batch done (0 to 1: its simulated time, or its samples
    run one by one).
    """
    from drake_formation.run import simulate_batch_metrics

    keep_freed_memory()
    report = progress or (lambda fraction: None)

    def one_by_one():
        rows = []
        for k, job in enumerate(jobs):
            rows.append(run_sample(job))
            report((k + 1) / len(jobs))
        return rows

    if len(jobs) == 1:
        return one_by_one()
    start = time.perf_counter()
    try:
        base = _base_scenario(jobs[0])
    except Exception:  # every sample reports the error itself
        return one_by_one()
    if batch_problem(base):
        return one_by_one()
    rows, ready = [], []
    for job in jobs:
        row = new_row(job)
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
                jobs[0]["band"],
                built=built,
                progress=lambda t: report(t / base.duration),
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
            return one_by_one()
        for (row, _), (figures, stop_reason) in zip(ready, measured, strict=True):
            _measured(row, figures, stop_reason)
    share = (time.perf_counter() - start) / len(jobs)
    for row in rows:
        row["wall_time"] = share
    return rows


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
    from drake_formation.wiring import logger_period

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
    from drake_formation.wiring import logger_period

    scenario = load_scenario(data=study.scenario, overrides=[f"build={study.build}"])
    steps = scenario.duration / logger_period(scenario.controller, scenario.log_period)
    cost = COST_PER_ROBOT_STEP["batched" if batch > 1 else "single"]
    return pending * scenario.robots.count * steps * cost
