"""The table of measured figures: its rows, as pure functions of Results,
and its CSV and Markdown text and files.

One row per run: largest and RMS |e_i| and |eps_i| (m; eps_i of eq. 7 is in
metres for both couplings), their final values and the times (s) at which
they settle within a band (m); then, for each comparison the paper makes, a
row of ratios synchronous over non-synchronous. ``drake-formation figures``
writes it as ``measured.csv`` and ``measured.md``, and the table of the
runs beyond the paper (:func:`beyond_table`) as ``beyond.csv`` and
``beyond.md``.
"""

import csv
import io
import math
from pathlib import Path

from drake_formation.analysis import metrics
from drake_formation.io import write_text

# Settling bands of the table, m: the simulations of Section IV track to
# micrometres, the experiments of Section V to centimetres.
SIMULATION_BAND = 1e-3
EXPERIMENT_BAND = 0.05

# The comparisons the paper makes (run, its non-synchronous baseline), and
# the run each section shows alone: Section IV, then Section V.
PAIRS = (
    ("paper_sync", "paper_nonsync"),
    ("paper_triangle", "paper_triangle_nonsync"),
)
SINGLES = ("paper_malfunction", "paper_ellipse_adaptive")
# The table's order: per section, its pair, then its single run.
TABLE_RUNS = tuple(
    name
    for pair, single in zip(PAIRS, SINGLES, strict=True)
    for name in (*pair, single)
)

# Table columns: (key, Markdown heading). The CSV uses the keys.
TABLE_COLUMNS = (
    ("run", "run"),
    ("max_position_error", "max ‖e‖ (m)"),
    ("rms_position_error", "RMS ‖e‖ (m)"),
    ("max_sync_error", "max ‖ε‖ (m)"),
    ("rms_sync_error", "RMS ‖ε‖ (m)"),
    ("band", "band (m)"),
    ("position_settling_time", "‖e‖ settles (s)"),
    ("sync_settling_time", "‖ε‖ settles (s)"),
    ("final_position_error", "final ‖e‖ (m)"),
    ("final_sync_error", "final ‖ε‖ (m)"),
    ("complete", "complete"),
)
# The columns a comparison row holds, as ratios run / baseline.
RATIO_COLUMNS = (
    "max_position_error",
    "rms_position_error",
    "max_sync_error",
    "rms_sync_error",
)

TABLE_FILES = ("measured.csv", "measured.md")
TABLE_NOTE = (
    "Errors are the largest and RMS |e_i| (position) and |eps_i| "
    "(synchronization, eq. 7) over all times and active robots; "
    "'settles' is the first time after which every active robot stays "
    "within the band ('never': not within the run); rows 'run / baseline' "
    "are ratios, synchronous over non-synchronous. Bands: "
    f"{SIMULATION_BAND:g} m for the simulations (Section IV), "
    f"{EXPERIMENT_BAND:g} m for the experiments (Section V)."
)

# Beyond the paper (docs/equations.md section 11): (run, what it shows), in
# the order of notebook 08; the crossing's runs also get the time below
# the safety filter's radius, m.
BEYOND_RUNS = (
    ("saturated", "5-N force limit, the paper's law"),
    ("saturated_nonsync", "5-N force limit, non-synchronous"),
    ("saturated_anti_windup", "5-N force limit, conditional anti-windup"),
    ("crossing", "two halves swap sides, no filter"),
    ("crossing_safe", "the same, safety filter 0.3 m"),
    ("paper_sync", "the paper's ring"),
    ("chords", "the ring with four chords"),
    ("paper_malfunction", "robot 17 abandoned, virtual robot"),
    ("malfunction_repaired", "robot 17 abandoned, ring repaired"),
)
BEYOND_RADIUS = 0.3
CROSSING_RUNS = ("crossing", "crossing_safe")
BEYOND_COLUMNS = (
    ("run", "run"),
    ("what", "what"),
    ("max_position_error", "max ‖e‖ (m)"),
    ("final_position_error", "final ‖e‖ (m)"),
    ("max_sync_error", "max ‖ε‖ (m)"),
    ("final_sync_error", "final ‖ε‖ (m)"),
    ("min_distance", "closest robots (m)"),
    ("time_below", f"below {BEYOND_RADIUS:g} m (s)"),
    ("safety_active_time", "filter active (s)"),
    ("complete", "complete"),
)
BEYOND_FILES = ("beyond.csv", "beyond.md")
BEYOND_NOTE = (
    "Errors as in measured.md (active robots; sync errors per edge of the "
    "graph, counted while the edge's first robot is active and, repaired, "
    "linked); 'closest robots' is the smallest distance between two active "
    f"robots, 'below' how long two were closer than {BEYOND_RADIUS:g} m (the "
    "crossing's runs), "
    "'filter active' how long the safety filter changed a force. Runs: "
    "drake_formation/scenarios (docs/equations.md sections 11.11-11.14)."
)


def default_band(result) -> float:
    """Returns the settling band (m) of a run: :data:`EXPERIMENT_BAND` for
    differential-drive robots (Section V), else :data:`SIMULATION_BAND`."""
    if metrics.scenario_of(result).robots.drive == "differential_drive":
        return EXPERIMENT_BAND
    return SIMULATION_BAND


def _ordered(names) -> list[str]:
    names = list(names)
    known = [name for name in TABLE_RUNS if name in names]
    return known + sorted(name for name in names if name not in TABLE_RUNS)


def measured_table(results, *, bands=None) -> list[dict]:
    """Returns the table of measured figures, one dict per row.

    ``results`` maps scenario names to Results. One row per run (in
    :data:`TABLE_RUNS` order, then the others by name) with its
    ``metrics.summary`` figures (largest and RMS |e| and |eps| in m over all
    times and active robots, final values) and the settling times (s) of
    |e| and |eps| within ``band`` (``metrics.settling_time``; nan if
    never). Then, for each pair of :data:`PAIRS` present, a row
    ``"run / baseline"`` whose :data:`RATIO_COLUMNS` are the ratios run over
    baseline and whose other entries are None. ``complete`` is "yes", or
    "no" for a run that stopped early (``Result.complete``).

    Args:
        results: {name: Result}.
        bands: optional {name: band in m}; runs not in it get
            :func:`default_band`.
    """
    bands = {} if bands is None else dict(bands)
    rows = []
    for name in _ordered(results):
        result = results[name]
        band = float(bands[name]) if name in bands else default_band(result)
        figures = metrics.summary(result)
        row = {key: None for key, _ in TABLE_COLUMNS}
        row.update({key: figures[key] for key in row if key in figures})
        row["run"] = name
        row["band"] = band
        row["complete"] = "yes" if getattr(result, "complete", True) else "no"
        row["position_settling_time"] = metrics.settling_time(
            result.t, result.position_error, band, result.active
        )
        row["sync_settling_time"] = metrics.settling_time(
            result.t, result.sync_error, band, result.sync_active()
        )
        rows.append(row)
    by_name = {row["run"]: row for row in rows}
    for run, baseline in PAIRS:
        if run in by_name and baseline in by_name:
            row = {key: None for key, _ in TABLE_COLUMNS}
            row["run"] = f"{run} / {baseline}"
            for key in RATIO_COLUMNS:
                denominator = by_name[baseline][key]
                row[key] = (
                    by_name[run][key] / denominator if denominator else float("nan")
                )
            rows.append(row)
    return rows


def beyond_table(results) -> list[dict]:
    """Returns the rows of the runs beyond the paper: one per run of
    :data:`BEYOND_RUNS` in ``results`` ({name: Result}), with the
    ``metrics.summary`` errors (m), the closest two robots (m), how long
    two were closer than :data:`BEYOND_RADIUS` (s; the crossing's runs,
    :data:`CROSSING_RUNS`), how long the safety
    filter was active (s) and whether the run completed."""
    rows = []
    for name, what in BEYOND_RUNS:
        if name not in results:
            continue
        result = results[name]
        row = {key: None for key, _ in BEYOND_COLUMNS}
        row.update(
            {k: v for k, v in metrics.summary(result).items() if k in row},
            run=name,
            what=what,
            min_distance=metrics.min_distance(result.q, result.active),
            time_below=None
            if name not in CROSSING_RUNS
            else metrics.time_below(result.t, result.q, BEYOND_RADIUS, result.active),
            safety_active_time=metrics.safety_activity(result)["safety_active_time"],
            complete="yes" if getattr(result, "complete", True) else "no",
        )
        rows.append(row)
    return rows


def _format(value) -> str:
    if value is None:
        return ""
    if isinstance(value, str):
        return value
    if not math.isfinite(value):
        return "never"
    return f"{value:.3g}"


def table_markdown(rows, columns=TABLE_COLUMNS, note=TABLE_NOTE) -> str:
    """Returns the rows as a Markdown table of ``columns`` ((key, heading)
    pairs) followed by ``note`` (the measured table's: on the bands)."""
    lines = [
        "| " + " | ".join(label for _, label in columns) + " |",
        "| " + " | ".join("---" for _ in columns) + " |",
    ]
    for row in rows:
        lines.append("| " + " | ".join(_format(row[key]) for key, _ in columns) + " |")
    lines += ["", note]
    return "\n".join(lines) + "\n"


def table_csv(rows, columns=TABLE_COLUMNS) -> str:
    """Returns the rows as CSV text (header: the column keys; empty cells
    for None, 'nan' for never settling; full float precision)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow([key for key, _ in columns])
    for row in rows:
        writer.writerow(
            [
                ""
                if row[key] is None
                else row[key]
                if isinstance(row[key], str)
                else repr(float(row[key]))
                for key, _ in columns
            ]
        )
    return buffer.getvalue()


def write_table(
    rows, output_dir, columns=TABLE_COLUMNS, files=TABLE_FILES, note=TABLE_NOTE
) -> tuple[list[Path], str]:
    """Writes the rows as ``files`` (CSV, Markdown; the measured table's
    ``measured.csv`` and ``measured.md``) in ``output_dir`` atomically;
    returns (the two paths, the Markdown text)."""
    markdown = table_markdown(rows, columns, note)
    paths = []
    for name, text in zip(files, (table_csv(rows, columns), markdown), strict=True):
        path = Path(output_dir) / name
        write_text(path, text)
        paths.append(path)
    return paths, markdown


__all__ = [
    "BEYOND_COLUMNS",
    "BEYOND_FILES",
    "BEYOND_RADIUS",
    "BEYOND_RUNS",
    "CROSSING_RUNS",
    "EXPERIMENT_BAND",
    "PAIRS",
    "RATIO_COLUMNS",
    "SIMULATION_BAND",
    "SINGLES",
    "TABLE_COLUMNS",
    "TABLE_FILES",
    "TABLE_NOTE",
    "TABLE_RUNS",
    "beyond_table",
    "default_band",
    "measured_table",
    "table_csv",
    "table_markdown",
    "write_table",
]
