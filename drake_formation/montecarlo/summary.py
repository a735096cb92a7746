"""A study's summary: per variant each metric's statistics and the paired
differences against the baseline, as JSON, Markdown and figures."""

import json
import math
import os

import numpy as np

from drake_formation.io import write_bytes, write_text
from drake_formation.montecarlo.sampling import BASELINE, METRICS
from drake_formation.montecarlo.storage import read_columns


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
    columns = read_columns(folder, SUMMARY_COLUMNS)
    return {name: _column(name, values) for name, values in columns.items()}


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
    side (faster than this process alone). They draw with their own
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
