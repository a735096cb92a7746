"""The paper's figures and a table of measured figures, from fresh simulations.

:func:`generate` simulates the bundled scenarios a selection of figures needs
(each scenario once per call), draws every figure in the style of the
paper's and writes it as PNG and SVG; with ``table`` selected it also writes
the measured figures as CSV and Markdown
(:mod:`drake_formation.analysis.tables`). Nothing is read from an earlier
call: one call regenerates everything from scratch. Every file is written
atomically (a temporary file in the same folder, then ``os.replace``).
Nothing is printed; functions return the paths they wrote.

Each figure is one row of data in :data:`SPECS`: which run, which kind of
figure (:mod:`drake_formation.plots.kinds`) and that kind's settings.
Numbers are the paper's:

- Section IV, 20 point masses (``paper_sync``, ``paper_nonsync``,
  ``paper_malfunction``): the formation and trajectories (Fig. 4); x and y
  position and synchronization errors of every robot, synchronous (Fig. 5)
  and non-synchronous (Fig. 6) on the same axes limits, and with robot 17
  (the paper's 18) failing and abandoned (Fig. 7).
- Section V-A, three differential-drive robots on a triangle
  (``paper_triangle``, ``paper_triangle_nonsync``): the formation legend and
  trajectories (Fig. 9), errors synchronous and non-synchronous on the same
  limits (Figs. 10-11), heading errors (Fig. 12) and wheel torques (Fig. 13).
- Section V-B, adaptive control on growing ellipses
  (``paper_ellipse_adaptive``): formation and trajectories (Fig. 15), errors
  and the mass estimates against the true mass (Fig. 16).
- Beyond the paper (``beyond_*``, notebook 08; docs/equations.md sections
  11.11-11.14): windup under a force limit and its cure, the crossing with
  and without the safety filter, the ring with chords, the ring repaired
  after a failure, each a comparison of runs against time, and their
  table (``beyond.csv``, ``beyond.md``).

Synchronization errors eps_i = c_i e_i - c_{i+1} e_{i+1} (eq. 7) are in
metres for both couplings; under ``inverse_shape`` their components are x
and y scaled by c_i, under ``curve_frame`` they are along the tangent and
the outward normal of the desired curve, and the axes say which.

Matplotlib is used through :class:`matplotlib.figure.Figure` objects, which
render with the Agg (PNG) and SVG canvases without touching pyplot or the
global backend.
"""

import dataclasses
import typing
from pathlib import Path

import matplotlib
from matplotlib.figure import Figure

from drake_formation.analysis import tables
from drake_formation.analysis.tables import TABLE_RUNS, measured_table, write_table
from drake_formation.io import atomic_write
from drake_formation.plots import kinds
from drake_formation.run import simulate
from drake_formation.scenario import load_scenario

DPI = 150


@dataclasses.dataclass(frozen=True)
class FigureSpec:
    """One figure, as data: what ``drake-formation figures --list`` says of
    it, its kind (``formation``, ``errors``, ``series``, ``compare``, or
    ``table`` and ``beyond_table`` for the tables) and the run it shows, and
    that kind's settings."""

    description: str
    kind: str
    run: str = ""
    title: str = ""
    height: float = 5.0  # in
    # formation: preferred snapshot times (s; the run's end is added), the
    # desired points joined as a polygon, the legend title of the curves.
    snapshots: tuple[float, ...] = ()
    connect: bool = False
    curve_label: str = ""
    # errors: the runs whose errors set the shared axis limits (empty: the
    # run's own), the time axis, a row of mass estimates.
    limits_from: tuple[str, ...] = ()
    time_scale: str = "linear"
    mass_estimates: bool = False
    # series: a key of kinds.SERIES.
    series: str = ""
    # compare: (run, label) pairs, a key of kinds.COMPARED, a radius (m).
    runs: tuple[tuple[str, str], ...] = ()
    quantity: str = ""
    radius: float = 0.0

    @property
    def scenarios(self) -> tuple[str, ...]:
        """The bundled scenarios this figure needs simulated."""
        if self.kind == "table":
            return TABLE_RUNS
        if self.kind == "beyond_table":
            return tuple(name for name, _ in tables.BEYOND_RUNS)
        if self.kind == "compare":
            return tuple(name for name, _ in self.runs)
        return tuple(dict.fromkeys((*self.limits_from, self.run)))

    def draw(self, results) -> Figure:
        """Returns the figure, drawn from ``results`` ({name: Result})."""
        if self.kind == "compare":
            return kinds.comparison_figure(
                [(label, results[name]) for name, label in self.runs],
                self.title,
                self.quantity,
                radius=self.radius,
                height=self.height,
            )
        result = results[self.run]
        if self.kind == "formation":
            return kinds.formation_figure(
                result,
                self.title,
                self.snapshots,
                connect=self.connect,
                curve_label=self.curve_label,
                height=self.height,
            )
        if self.kind == "errors":
            limits = None
            if self.limits_from:
                limits = kinds.error_limits(*(results[r] for r in self.limits_from))
            return kinds.error_figure(
                result,
                self.title,
                limits,
                time_scale=self.time_scale,
                mass_estimates=self.mass_estimates,
                height=self.height,
            )
        if self.kind == "series":
            return kinds.series_figure(
                result, self.title, self.series, height=self.height
            )
        raise ValueError(f"{self.kind!r} is not a kind of figure")


_SECTION_IV = ("paper_sync", "paper_nonsync")
_TRIANGLES = ("paper_triangle", "paper_triangle_nonsync")

SPECS = {
    "fig4_formation": FigureSpec(
        "Fig. 4: paper_sync, formation snapshots and trajectories",
        "formation",
        "paper_sync",
        "Ellipse to rounded rectangle, synchronous control (cf. Fig. 4)",
        height=3.4,
        snapshots=(0.0, 0.5, 1.0, 2.0),
        curve_label="desired curve",
    ),
    "fig5_sync_errors": FigureSpec(
        "Fig. 5: paper_sync, position and sync errors (limits shared with Fig. 6)",
        "errors",
        "paper_sync",
        "Synchronous control (cf. Fig. 5)",
        limits_from=_SECTION_IV,
        time_scale="symlog",
    ),
    "fig6_nonsync_errors": FigureSpec(
        "Fig. 6: paper_nonsync, position and sync errors (limits as Fig. 5)",
        "errors",
        "paper_nonsync",
        "Non-synchronous control (cf. Fig. 6)",
        limits_from=_SECTION_IV,
        time_scale="symlog",
    ),
    "fig7_malfunction_errors": FigureSpec(
        "Fig. 7: paper_malfunction, errors with robot 17 failing and abandoned",
        "errors",
        "paper_malfunction",
        "A failed robot abandoned, synchronous control (cf. Fig. 7)",
        time_scale="symlog",
    ),
    "fig9_triangle_formation": FigureSpec(
        "Fig. 9: paper_triangle, triangle formations and trajectories",
        "formation",
        "paper_triangle",
        "Triangle formations, synchronous control (cf. Fig. 9)",
        height=4.8,
        snapshots=(0.0, 1.0, 2.0, 3.0),
        connect=True,
        curve_label="circumcircle",
    ),
    "fig10_triangle_sync_errors": FigureSpec(
        "Fig. 10: paper_triangle, errors (limits shared with Fig. 11)",
        "errors",
        "paper_triangle",
        "Triangle, synchronous control (cf. Fig. 10)",
        limits_from=_TRIANGLES,
    ),
    "fig11_triangle_nonsync_errors": FigureSpec(
        "Fig. 11: paper_triangle_nonsync, errors (limits as Fig. 10)",
        "errors",
        "paper_triangle_nonsync",
        "Triangle, non-synchronous control (cf. Fig. 11)",
        limits_from=_TRIANGLES,
    ),
    "fig12_triangle_heading_errors": FigureSpec(
        "Fig. 12: paper_triangle, heading errors and turn rates",
        "series",
        "paper_triangle",
        "Triangle, heading, synchronous control (cf. Fig. 12)",
        height=4.6,
        series="heading",
    ),
    "fig13_triangle_wheel_torques": FigureSpec(
        "Fig. 13: paper_triangle, left and right wheel torques",
        "series",
        "paper_triangle",
        "Triangle, wheel torques, synchronous control (cf. Fig. 13)",
        height=4.6,
        series="wheel_torques",
    ),
    "fig15_ellipse_formation": FigureSpec(
        "Fig. 15: paper_ellipse_adaptive, ellipse formations and trajectories",
        "formation",
        "paper_ellipse_adaptive",
        "Ellipse formations, adaptive control (cf. Fig. 15)",
        height=4.8,
        snapshots=(0.0, 1.0, 2.0, 3.0),
        curve_label="desired ellipse",
    ),
    "fig16_ellipse_adaptive": FigureSpec(
        "Fig. 16: paper_ellipse_adaptive, errors and mass estimates vs true mass",
        "errors",
        "paper_ellipse_adaptive",
        "Ellipses, adaptive synchronous control (cf. Fig. 16)",
        height=6.6,
        mass_estimates=True,
    ),
    "table": FigureSpec(
        "measured figures of every run and the sync/non-sync ratios "
        "(measured.csv, measured.md)",
        "table",
    ),
    "beyond_windup": FigureSpec(
        "beyond the paper: saturated, 5-N limit, windup and anti-windup",
        "compare",
        title="Under a 5-N force limit (section 11.11)",
        runs=(
            ("saturated", "synchronous (the paper's law)"),
            ("saturated_nonsync", "non-synchronous"),
            ("saturated_anti_windup", "synchronous, conditional anti-windup"),
        ),
        quantity="position_error",
    ),
    "beyond_crossing": FigureSpec(
        "beyond the paper: crossing, closest robots without and with the filter",
        "compare",
        title="Two halves swap sides (section 11.12)",
        runs=(("crossing", "no filter"), ("crossing_safe", "safety filter")),
        quantity="min_distance",
        radius=tables.BEYOND_RADIUS,
    ),
    "beyond_graph": FigureSpec(
        "beyond the paper: chords, sync errors on the ring and with chords",
        "compare",
        title="The paper's ring and the ring with four chords (section 11.13)",
        runs=(("paper_sync", "ring"), ("chords", "ring and chords")),
        quantity="sync_error",
    ),
    "beyond_repair": FigureSpec(
        "beyond the paper: malfunction_repaired, virtual robot vs repaired ring",
        "compare",
        title="Robot 17 abandoned at 0.75 s (section 11.14)",
        runs=(
            ("paper_malfunction", "virtual robot (Remark 3)"),
            ("malfunction_repaired", "ring repaired"),
        ),
        quantity="position_error",
    ),
    "beyond_table": FigureSpec(
        "measured figures of the runs beyond the paper (beyond.csv, beyond.md)",
        "beyond_table",
    ),
}

# What ``only`` (and the command line's ``--only NAME``) accepts.
FIGURES = {name: spec.description for name, spec in SPECS.items()}


def save_figure(fig: Figure, output_dir, name: str) -> list[Path]:
    """Writes ``fig`` as ``name``.png and ``name``.svg in ``output_dir``
    atomically, at :data:`DPI`; returns the two paths."""
    paths = []
    with matplotlib.rc_context(kinds.STYLE):
        # Lay the figure out once, then keep that layout for both formats.
        fig.draw_without_rendering()
        fig.set_layout_engine("none")
    for fmt in ("png", "svg"):
        path = Path(output_dir) / f"{name}.{fmt}"
        # No dates or versions in the files: the same figure, the same bytes.
        metadata = {"Date": None} if fmt == "svg" else {"Software": None}
        with matplotlib.rc_context(kinds.STYLE):
            with atomic_write(path) as temporary:
                fig.savefig(temporary, format=fmt, dpi=DPI, metadata=metadata)
        paths.append(path)
    return paths


def _selection(only) -> list[str]:
    if only is None:
        return list(SPECS)
    if isinstance(only, str):
        only = [only]
    names = list(dict.fromkeys(only))
    for name in names:
        if name not in SPECS:
            raise ValueError(f"unknown figure {name!r}; valid: {', '.join(SPECS)}")
    return [name for name in SPECS if name in names]


def generate(
    output_dir,
    only=None,
    progress: typing.Callable[[str, float], typing.Callable[[float], None]]
    | None = None,
    *,
    overrides: typing.Sequence[str] = (),
) -> list[Path]:
    """Simulates what the selected figures need and writes them; returns the
    paths written (PNG then SVG of each figure, then the table's CSV and
    Markdown), in :data:`FIGURES` order.

    Args:
        output_dir: the folder to write into; created if missing.
        only: figure names (keys of :data:`FIGURES`) or None for all.
        progress: called once per scenario, before it is simulated, with its
            name and duration (s); returns the callback given to
            ``simulate`` (called with the simulated time).
        overrides: ``KEY=VALUE`` overrides applied to every scenario, e.g.
            ``["duration=1"]`` for a quick check (the figures then show only
            that much; ``paper_malfunction`` needs a duration of at least its
            abandonment time, 0.75 s).

    Raises:
        ValueError: an unknown figure name (naming it and the valid ones).
        ScenarioError: a bad override, before anything is simulated.
    """
    names = _selection(only)
    needed = list(
        dict.fromkeys(scenario for name in names for scenario in SPECS[name].scenarios)
    )
    # Load every scenario first, so bad overrides fail before any simulation.
    scenarios = {
        name: load_scenario(name=name, overrides=list(overrides)) for name in needed
    }
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    results = {}
    for name, scenario in scenarios.items():
        callback = None if progress is None else progress(name, scenario.duration)
        results[name] = simulate(scenario, progress=callback)
    paths = []
    for name in names:
        spec = SPECS[name]
        if spec.kind == "table":
            rows = measured_table({run: results[run] for run in spec.scenarios})
            paths += write_table(rows, output_dir)[0]
            continue
        if spec.kind == "beyond_table":
            rows = tables.beyond_table(results)
            paths += write_table(
                rows,
                output_dir,
                tables.BEYOND_COLUMNS,
                tables.BEYOND_FILES,
                tables.BEYOND_NOTE,
            )[0]
            continue
        with matplotlib.rc_context(kinds.STYLE):
            fig = spec.draw(results)
        paths += save_figure(fig, output_dir, name)
    return paths


__all__ = ["DPI", "FIGURES", "SPECS", "FigureSpec", "generate", "save_figure"]
