"""Monte Carlo studies: randomized runs through Drake's Simulator on Dask.

A study draws ``samples`` scenarios from a base scenario's ``uncertainty``
section, simulates each (and each ``--compare`` variant on the same draws,
so that variants are paired) in Dask worker processes, and appends one row
per finished sample to a Parquet dataset. Every sample is drawn from a
generator seeded by (``random_seed``, sample index): any sample can be re-run
alone (:func:`run_sample`) and gives the same numbers.

One module per job:

- :mod:`.sampling`: the Study, each sample's seed and concrete scenario;
- :mod:`.batching`: a sample per Simulator or a batch side by side, the
  default batch size and the serial estimate;
- :mod:`.storage`: the study folder and its Parquet rows;
- :mod:`.runner`: running a study on a Dask cluster or in this process;
- :mod:`.summary`: statistics, Markdown and figures;
- :mod:`.workarounds`: the platform workarounds (glibc, Dask), each with why.

Layout of a study folder::

    study.yaml            the base scenario, variants, samples (for --resume)
    results/              Parquet dataset: one file per finished batch
    summary.json, summary.md, plots/*.png    written by :func:`write_summary`
"""

from drake_formation.montecarlo.batching import (
    BATCH_BYTES,
    COST_PER_ROBOT_STEP,
    MAX_BATCH,
    MEMORY_FRACTION,
    SERIAL_BREAK_EVEN,
    batch_problem,
    choose_batch,
    run_batch,
    run_sample,
    serial_estimate,
)
from drake_formation.montecarlo.runner import dask_client, run_serial, run_study
from drake_formation.montecarlo.sampling import (
    BASELINE,
    METRICS,
    Study,
    StudyError,
    make_study,
    sample_scenario,
    sample_seed,
    scenario_of_seed,
)
from drake_formation.montecarlo.storage import prepare_study, read_results
from drake_formation.montecarlo.summary import (
    metric_figure,
    summarize,
    summary_markdown,
    write_summary,
)
from drake_formation.montecarlo.workarounds import (
    keep_freed_memory,
    start_worker_server,
)

__all__ = [
    "BASELINE",
    "BATCH_BYTES",
    "COST_PER_ROBOT_STEP",
    "MAX_BATCH",
    "MEMORY_FRACTION",
    "METRICS",
    "SERIAL_BREAK_EVEN",
    "Study",
    "StudyError",
    "batch_problem",
    "choose_batch",
    "dask_client",
    "keep_freed_memory",
    "make_study",
    "metric_figure",
    "prepare_study",
    "read_results",
    "run_batch",
    "run_sample",
    "run_serial",
    "run_study",
    "sample_scenario",
    "sample_seed",
    "scenario_of_seed",
    "serial_estimate",
    "start_worker_server",
    "summarize",
    "summary_markdown",
    "write_summary",
]
