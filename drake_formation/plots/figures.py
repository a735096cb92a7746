"""The paper's figures and a table of measured figures, from fresh simulations.

:func:`generate` simulates the bundled scenarios a selection of figures needs
(each scenario once per call), draws every figure in the style of the
paper's and writes it as PNG and SVG; with ``table`` selected it also writes
the measured figures as CSV and Markdown. Nothing is read from an earlier
call: one call regenerates everything from scratch. Every file is written
atomically (a temporary file in the same folder, then ``os.replace``).
Nothing is printed; functions return the paths they wrote.

Figures (names as :data:`FIGURES` lists them; numbers are the paper's):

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

Synchronization errors eps_i = c_i e_i - c_{i+1} e_{i+1} (eq. 7) are in
metres for both couplings; under ``inverse_shape`` their components are x
and y scaled by c_i, under ``curve_frame`` they are along the tangent and
the outward normal of the desired curve, and the axes say which. Robot
indices are zero-based, as everywhere in the package. Abandoned robots are
left out of the plots and the figures from their abandonment on.

Matplotlib is used through :class:`matplotlib.figure.Figure` objects, which
render with the Agg (PNG) and SVG canvases without touching pyplot or the
global backend.
"""

import csv
import dataclasses
import io
import math
import typing
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.cm import ScalarMappable
from matplotlib.colors import BoundaryNorm
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from drake_formation.analysis import metrics
from drake_formation.io import atomic_write, write_text
from drake_formation.model import law
from drake_formation.model.formation import SuperellipseFormation
from drake_formation.model.schedules import Schedule
from drake_formation.run import Result, simulate
from drake_formation.scenario import Scenario, load_scenario

# Settling bands of the table, m: the simulations of Section IV track to
# micrometres, the experiments of Section V to centimetres.
SIMULATION_BAND = 1e-3
EXPERIMENT_BAND = 0.05

# The comparisons the paper makes (run, its non-synchronous baseline) and
# the runs it shows alone, in the table's order.
PAIRS = (
    ("paper_sync", "paper_nonsync"),
    ("paper_triangle", "paper_triangle_nonsync"),
)
SINGLES = ("paper_malfunction", "paper_ellipse_adaptive")
TABLE_RUNS = (
    "paper_sync",
    "paper_nonsync",
    "paper_malfunction",
    "paper_triangle",
    "paper_triangle_nonsync",
    "paper_ellipse_adaptive",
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

# Matplotlib settings of every figure: serif text as in the paper, thin
# lines, deterministic SVG ids.
_STYLE = {
    "font.family": "serif",
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "lines.linewidth": 1.0,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.5,
    "svg.hashsalt": "drake_formation",
    "svg.fonttype": "path",
}
_DPI = 150
# Robot counts up to this get a legend; more get a colour bar.
_LEGEND_MAX = 10
# The Section IV plots use a time axis linear up to this time (s), then
# logarithmic: their errors rise and fall within 0.1 s and settle over 10 s.
_LINEAR_TIME = 0.1


# ---------------------------------------------------------------------------
# Small helpers.


def _scenario_of(result: Result) -> Scenario:
    """Returns the resolved scenario a Result was simulated from."""
    return load_scenario(data=result.scenario)


def _active_only(values, active):
    """Returns float ``values`` (T, n, ...) with NaN where a robot is
    abandoned (active (T, n) == 0), so plots leave it out."""
    values = np.array(values, dtype=float)
    mask = np.asarray(active) > 0
    mask = mask.reshape(mask.shape + (1,) * (values.ndim - mask.ndim))
    return np.where(mask, values, np.nan)


def _robot_colors(n: int):
    """Returns n colours: tab10 for a few robots, viridis for many."""
    if n <= _LEGEND_MAX:
        return [f"C{i}" for i in range(n)]
    cmap = matplotlib.colormaps["viridis"]
    return [cmap(i / max(n - 1, 1)) for i in range(n)]


def _robot_key(
    fig: Figure, axes, n: int, handles=None, *, loc: str = "outside lower center"
) -> None:
    """Adds a legend (few robots) or a colour bar of robot indices (many)."""
    if n <= _LEGEND_MAX:
        if handles is None:
            handles = [
                Line2D([], [], color=color, label=f"robot {i}")
                for i, color in enumerate(_robot_colors(n))
            ]
        fig.legend(
            handles=handles,
            loc=loc,
            ncol=min(len(handles), 6) if "center" in loc else 1,
            frameon=False,
        )
        return
    cmap = matplotlib.colormaps["viridis"]
    norm = BoundaryNorm(np.arange(n + 1) - 0.5, cmap.N)
    bar = fig.colorbar(
        ScalarMappable(norm=norm, cmap=cmap),
        ax=axes,
        ticks=range(0, n, max(1, n // 10)),
        fraction=0.04,
        pad=0.02,
    )
    bar.set_label("robot index")


def _sync_components(scenario: Scenario) -> tuple[tuple[str, str], ...]:
    """Returns (name, subscript) of the two components of eps_i: x and y
    under inverse_shape, tangential and normal under curve_frame."""
    if scenario.formation.coupling == "curve_frame":
        return (("tangential", "t"), ("normal", "n"))
    return (("x", "x"), ("y", "y"))


def _limit(*arrays) -> float:
    """Returns a symmetric axis limit 5 % above the largest finite |value|."""
    largest = max(
        (float(np.nanmax(np.abs(a))) for a in arrays if np.any(np.isfinite(a))),
        default=0.0,
    )
    return 1.05 * largest if largest > 0 else 1.0


def _event_lines(ax, scenario: Scenario) -> None:
    """Marks faults (dotted) and abandonments (dashed) on a time axis."""
    for fault in scenario.planner.faults:
        ax.axvline(fault.time, color="0.4", linestyle=":", linewidth=0.8)
    for abandon in scenario.planner.abandon:
        ax.axvline(abandon.time, color="k", linestyle="--", linewidth=0.8)


def _event_handles(scenario: Scenario) -> list:
    handles = []
    for fault in scenario.planner.faults:
        handles.append(
            Line2D(
                [],
                [],
                color="0.4",
                linestyle=":",
                label=f"robot {fault.robot}: actuator gain {fault.actuator_gain:g} "
                f"from {fault.time:g} s",
            )
        )
    for abandon in scenario.planner.abandon:
        handles.append(
            Line2D(
                [],
                [],
                color="k",
                linestyle="--",
                label=f"robot {abandon.robot} abandoned at {abandon.time:g} s",
            )
        )
    return handles


def _snapshot_times(duration: float, preferred) -> list[float]:
    """Returns the preferred snapshot times within the run, and its end."""
    times = [t for t in preferred if t < duration - 1e-9]
    return [*times, duration]


def _nearest(t, time: float) -> int:
    return int(np.argmin(np.abs(np.asarray(t) - time)))


def _curve(scenario: Scenario, time: float, points: int = 721) -> np.ndarray:
    """Returns the whole desired curve at ``time`` (s), (points, 2) m.

    Evaluated by the package's own formation with ``points`` robots at fixed,
    evenly spaced angles (the curve does not depend on the robots' angles).
    """
    f = scenario.formation
    curve = SuperellipseFormation(
        a=f.a,
        b=f.b,
        m=f.m,
        phases=[
            Schedule(initial=phi) for phi in np.linspace(0.0, 2.0 * math.pi, points)
        ],
        center_x=f.center_x,
        center_y=f.center_y,
        coupling="inverse_shape",
    )
    # The inverse coupling the reference also computes is not used here; it
    # is infinite on the axes.
    with np.errstate(divide="ignore", invalid="ignore"):
        return curve.reference(time).q_desired


def save_figure(fig: Figure, output_dir, name: str) -> list[Path]:
    """Writes ``fig`` as ``name``.png and ``name``.svg in ``output_dir``
    atomically; returns the two paths."""
    paths = []
    with matplotlib.rc_context(_STYLE):
        # Lay the figure out once, then keep that layout for both formats.
        fig.draw_without_rendering()
        fig.set_layout_engine("none")
    for fmt in ("png", "svg"):
        path = Path(output_dir) / f"{name}.{fmt}"
        metadata = {"Date": None} if fmt == "svg" else {"Software": None}
        with matplotlib.rc_context(_STYLE):
            with atomic_write(path) as temporary:
                fig.savefig(temporary, format=fmt, dpi=_DPI, metadata=metadata)
        paths.append(path)
    return paths


def _new_figure(rows: int, cols: int, *, width: float, height: float, **kwargs):
    with matplotlib.rc_context(_STYLE):
        fig = Figure(figsize=(width, height), layout="constrained")
        axes = fig.subplots(rows, cols, squeeze=False, **kwargs)
    return fig, axes


# ---------------------------------------------------------------------------
# Figures. Each function takes the cached Results by scenario name and
# returns a Figure; they are drawn inside the package's rc settings.


def _set_time_axis(ax, t, time_scale: str) -> None:
    """Limits a time axis to the run; ``symlog``: linear to 0.1 s, then
    logarithmic, so that a fast transient and a long tail both show."""
    if time_scale == "symlog":
        ax.set_xscale("symlog", linthresh=_LINEAR_TIME)
    ax.set_xlim(t[0], t[-1])


def _time_label(time_scale: str) -> str:
    if time_scale == "symlog":
        return f"time (s; linear to {_LINEAR_TIME:g} s, then logarithmic)"
    return "time (s)"


def _error_figure(
    result: Result, title: str, limits=None, *, time_scale: str = "linear"
) -> Figure:
    """Position errors (top) and synchronization errors (bottom), x and y
    (or tangential and normal) components of every robot against time."""
    scenario = _scenario_of(result)
    n = scenario.robots.count
    colors = _robot_colors(n)
    e = _active_only(result.position_error, result.active)
    eps = _active_only(result.sync_error, result.active)
    sync_labels = _sync_components(scenario)
    fig, axes = _new_figure(2, 2, width=7.0, height=5.0, sharex=True)
    rows = (
        (
            e,
            (("x", "x"), ("y", "y")),
            "position error $e_{%s}$ (m)",
            "(a) position errors",
        ),
        (eps, sync_labels, "sync. error $\\varepsilon_{%s}$ (m)", "(b) sync. errors"),
    )
    for r, (values, labels, ylabel, heading) in enumerate(rows):
        limit = limits[r] if limits is not None else _limit(values)
        for k in range(2):
            ax = axes[r, k]
            for i in range(n):
                ax.plot(result.t, values[:, i, k], color=colors[i], label=f"robot {i}")
            ax.set_ylabel(ylabel % labels[k][1])
            ax.set_ylim(-limit, limit)
            _set_time_axis(ax, result.t, time_scale)
            ax.set_title(f"{heading}, {labels[k][0]}")
            _event_lines(ax, scenario)
    for ax in axes[1]:
        ax.set_xlabel(_time_label(time_scale))
    fig.suptitle(title)
    handles = None
    events = _event_handles(scenario)
    if n <= _LEGEND_MAX:
        handles = [
            Line2D([], [], color=color, label=f"robot {i}")
            for i, color in enumerate(colors)
        ] + events
    elif events:
        fig.legend(handles=events, loc="outside lower center", frameon=False)
    _robot_key(fig, axes, n, handles)
    return fig


def _shared_error_limits(*results: Result) -> tuple[float, float]:
    """Returns (position, sync) axis limits covering every run given."""
    return (
        _limit(*(_active_only(r.position_error, r.active) for r in results)),
        _limit(*(_active_only(r.sync_error, r.active) for r in results)),
    )


def _formation_figure(
    result: Result,
    title: str,
    times,
    *,
    connect: bool,
    curve_label: str,
    height: float = 4.8,
) -> Figure:
    """The desired curve at a few times (grey, darker later), the desired
    points on it (hollow), the robots there (filled squares) and their
    trajectories (lines); axis equal."""
    scenario = _scenario_of(result)
    n = scenario.robots.count
    colors = _robot_colors(n)
    fig, axes = _new_figure(1, 1, width=7.0, height=height)
    ax = axes[0, 0]
    shades = np.linspace(0.75, 0.15, len(times))
    curve_handles = []
    for shade, time in zip(shades, times, strict=True):
        k = _nearest(result.t, time)
        gray = str(round(float(shade), 3))
        curve = _curve(scenario, result.t[k])
        (line,) = ax.plot(
            curve[:, 0],
            curve[:, 1],
            color=gray,
            linestyle="--",
            linewidth=0.8,
            label=f"t = {result.t[k]:.3g} s",
        )
        curve_handles.append(line)
        desired = result.q_desired[k]
        active = result.active[k] > 0
        if connect:
            ring = np.vstack([desired, desired[:1]])
            ax.plot(ring[:, 0], ring[:, 1], color=gray, linewidth=0.8)
        ax.scatter(
            desired[active, 0],
            desired[active, 1],
            s=28,
            facecolors="none",
            edgecolors=gray,
            linewidths=0.8,
            zorder=3,
        )
        ax.scatter(
            result.q[k, active, 0],
            result.q[k, active, 1],
            s=14,
            marker="s",
            c=[colors[i] for i in np.nonzero(active)[0]],
            zorder=4,
        )
    q = _active_only(result.q, result.active)
    for i in range(n):
        ax.plot(q[:, i, 0], q[:, i, 1], color=colors[i], linewidth=0.9)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.suptitle(title)
    markers = [
        Line2D(
            [],
            [],
            color="0.3",
            marker="o",
            markerfacecolor="none",
            linestyle="none",
            label="desired position",
        ),
        Line2D([], [], color="0.3", marker="s", linestyle="none", label="robot"),
        Line2D([], [], color="0.3", label="trajectory"),
    ]
    fig.legend(
        handles=curve_handles + markers,
        title=curve_label,
        loc="outside right upper",
        frameon=False,
    )
    _robot_key(fig, ax, n, loc="outside right lower")
    return fig


def fig4_formation(results) -> Figure:
    result = results["paper_sync"]
    duration = float(result.t[-1])
    return _formation_figure(
        result,
        "Ellipse to rounded rectangle, synchronous control (cf. Fig. 4)",
        _snapshot_times(duration, (0.0, 0.5, 1.0, 2.0)),
        connect=False,
        curve_label="desired curve",
        height=3.4,
    )


def fig5_sync_errors(results) -> Figure:
    limits = _shared_error_limits(results["paper_sync"], results["paper_nonsync"])
    return _error_figure(
        results["paper_sync"],
        "Synchronous control (cf. Fig. 5)",
        limits,
        time_scale="symlog",
    )


def fig6_nonsync_errors(results) -> Figure:
    limits = _shared_error_limits(results["paper_sync"], results["paper_nonsync"])
    return _error_figure(
        results["paper_nonsync"],
        "Non-synchronous control (cf. Fig. 6)",
        limits,
        time_scale="symlog",
    )


def fig7_malfunction_errors(results) -> Figure:
    return _error_figure(
        results["paper_malfunction"],
        "A failed robot abandoned, synchronous control (cf. Fig. 7)",
        time_scale="symlog",
    )


def fig9_triangle_formation(results) -> Figure:
    result = results["paper_triangle"]
    return _formation_figure(
        result,
        "Triangle formations, synchronous control (cf. Fig. 9)",
        _snapshot_times(float(result.t[-1]), (0.0, 1.0, 2.0, 3.0)),
        connect=True,
        curve_label="circumcircle",
    )


def fig10_triangle_sync_errors(results) -> Figure:
    limits = _shared_error_limits(
        results["paper_triangle"], results["paper_triangle_nonsync"]
    )
    return _error_figure(
        results["paper_triangle"],
        "Triangle, synchronous control (cf. Fig. 10)",
        limits,
    )


def fig11_triangle_nonsync_errors(results) -> Figure:
    limits = _shared_error_limits(
        results["paper_triangle"], results["paper_triangle_nonsync"]
    )
    return _error_figure(
        results["paper_triangle_nonsync"],
        "Triangle, non-synchronous control (cf. Fig. 11)",
        limits,
    )


def heading_errors(result: Result) -> np.ndarray:
    """Returns the heading controller's error, (T, n) in rad: wrap(theta^d -
    theta), the angle from the robot's heading to its desired heading.

    theta^d is atan2(e_y, e_x), toward the desired position (eq. 23), or
    with ``controller.heading_target: velocity`` the direction of the
    reference velocity c^{-1} u (``law.velocity_heading_law``). 0 inside
    the controller's dead band, where the desired heading is the actual
    one; NaN for abandoned robots."""
    ctrl = _scenario_of(result).controller
    if ctrl.heading_target == "velocity":
        toward = result.reference_velocity
        deadband = ctrl.heading_velocity_deadband
    else:
        toward, deadband = result.position_error, ctrl.heading_deadband
    error = law.wrap_angle(np.arctan2(toward[..., 1], toward[..., 0]) - result.theta)
    error = np.where(metrics.error_norms(toward) < deadband, 0.0, error)
    return np.where(result.active > 0, error, np.nan)


def fig12_triangle_heading_errors(results) -> Figure:
    result = results["paper_triangle"]
    n = result.q.shape[1]
    colors = _robot_colors(n)
    error = heading_errors(result)
    rate = _active_only(result.omega, result.active)
    fig, axes = _new_figure(2, 1, width=7.0, height=4.6, sharex=True)
    for i in range(n):
        axes[0, 0].plot(result.t, np.degrees(error[:, i]), color=colors[i])
        axes[1, 0].plot(result.t, rate[:, i], color=colors[i])
    axes[0, 0].set_ylim(-185, 185)
    axes[0, 0].set_yticks([-180, -90, 0, 90, 180])
    axes[0, 0].set_ylabel("heading error (deg)")
    toward = (
        "$c^{-1}u$"
        if _scenario_of(result).controller.heading_target == "velocity"
        else "$e$"
    )
    axes[0, 0].set_title(
        f"(a) heading error, wrap(atan2({toward}) $-\\ \\theta$), 0 in the dead band"
    )
    axes[1, 0].set_ylabel("turn rate $\\dot\\theta$ (rad/s)")
    axes[1, 0].set_title("(b) turn rate")
    for ax in axes[:, 0]:
        ax.set_xlim(result.t[0], result.t[-1])
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle("Triangle, heading, synchronous control (cf. Fig. 12)")
    _robot_key(fig, axes, n)
    return fig


def wheel_torques(result: Result) -> np.ndarray:
    """Returns the wheel torques (T, n, 2) [tau_l, tau_r] in N m that give
    the logged applied force and heading torque (eqs. 47-48)."""
    scenario = _scenario_of(result)
    return law.wheel_torques(
        result.force,
        result.heading_torque,
        result.theta,
        wheel_radius=scenario.robots.wheel_radius,
        half_wheel_base=scenario.robots.half_wheel_base,
    )


def fig13_triangle_wheel_torques(results) -> Figure:
    result = results["paper_triangle"]
    n = result.q.shape[1]
    colors = _robot_colors(n)
    torques = _active_only(wheel_torques(result), result.active)
    limit = _limit(torques)
    fig, axes = _new_figure(2, 1, width=7.0, height=4.6, sharex=True)
    for k, (ax, wheel) in enumerate(zip(axes[:, 0], ("left", "right"), strict=True)):
        for i in range(n):
            ax.plot(result.t, torques[:, i, k], color=colors[i])
        ax.set_ylabel(f"$\\tau_{{{wheel[0]}}}$ (N m)")
        ax.set_title(f"({'ab'[k]}) {wheel} wheel")
        ax.set_ylim(-limit, limit)
        ax.set_xlim(result.t[0], result.t[-1])
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle("Triangle, wheel torques, synchronous control (cf. Fig. 13)")
    _robot_key(fig, axes, n)
    return fig


def fig15_ellipse_formation(results) -> Figure:
    result = results["paper_ellipse_adaptive"]
    return _formation_figure(
        result,
        "Ellipse formations, adaptive control (cf. Fig. 15)",
        _snapshot_times(float(result.t[-1]), (0.0, 1.0, 2.0, 3.0)),
        connect=False,
        curve_label="desired ellipse",
    )


def fig16_ellipse_adaptive(results) -> Figure:
    result = results["paper_ellipse_adaptive"]
    scenario = _scenario_of(result)
    n = scenario.robots.count
    colors = _robot_colors(n)
    e = _active_only(result.position_error, result.active)
    eps = _active_only(result.sync_error, result.active)
    estimate = _active_only(result.mass_estimate, result.active)
    sync_labels = _sync_components(scenario)
    fig, axes = _new_figure(3, 2, width=7.0, height=6.6, sharex=True)
    rows = (
        (e, (("x", "x"), ("y", "y")), "$e_{%s}$ (m)", "(a) position errors", _limit(e)),
        (eps, sync_labels, "$\\varepsilon_{%s}$ (m)", "(b) sync. errors", _limit(eps)),
    )
    for r, (values, labels, ylabel, heading, limit) in enumerate(rows):
        for k in range(2):
            ax = axes[r, k]
            for i in range(n):
                ax.plot(result.t, values[:, i, k], color=colors[i])
            ax.set_ylabel(ylabel % labels[k][1])
            ax.set_ylim(-limit, limit)
            ax.set_title(f"{heading}, {labels[k][0]}")
    top = 1.1 * max(float(np.max(result.mass)), float(np.nanmax(estimate)))
    same_mass = bool(np.all(result.mass == result.mass[0]))
    for k, label in enumerate(("x", "y")):
        ax = axes[2, k]
        for i in range(n):
            ax.plot(result.t, estimate[:, i, k], color=colors[i])
            if not same_mass:
                ax.axhline(result.mass[i], color=colors[i], linestyle="--")
        if same_mass:
            ax.axhline(result.mass[0], color="k", linestyle="--", linewidth=0.8)
        ax.set_ylim(0.0, top)
        ax.set_ylabel(f"$\\hat m_{{{label}}}$ (kg)")
        ax.set_title(f"(c) mass estimates, {label} (dashed: true mass)")
        ax.set_xlabel("time (s)")
    for ax in axes.flat:
        ax.set_xlim(result.t[0], result.t[-1])
    fig.suptitle("Ellipses, adaptive synchronous control (cf. Fig. 16)")
    _robot_key(fig, axes, n)
    return fig


# ---------------------------------------------------------------------------
# The table of measured figures.


def default_band(result: Result) -> float:
    """Returns the settling band (m) of a run: :data:`EXPERIMENT_BAND` for
    differential-drive robots (Section V), else :data:`SIMULATION_BAND`."""
    scenario = _scenario_of(result)
    if scenario.robots.drive == "differential_drive":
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
    ``metrics.summary`` figures (largest and RMS |e| and |eps| over all
    times and active robots, final values) and the settling times of |e| and
    |eps| within ``band`` (``metrics.settling_time``; nan if never). Then,
    for each pair of :data:`PAIRS` present, a row ``"run / baseline"`` whose
    :data:`RATIO_COLUMNS` are the ratios run over baseline and whose other
    entries are None. ``complete`` is "yes", or "no" for a run that stopped
    early (``Result.complete``).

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
            result.t, result.sync_error, band, result.active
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


def _format(value) -> str:
    if value is None:
        return ""
    if isinstance(value, str):
        return value
    if not math.isfinite(value):
        return "never"
    return f"{value:.3g}"


def table_markdown(rows) -> str:
    """Returns the rows as a Markdown table with a note on the bands."""
    lines = [
        "| " + " | ".join(label for _, label in TABLE_COLUMNS) + " |",
        "| " + " | ".join("---" for _ in TABLE_COLUMNS) + " |",
    ]
    for row in rows:
        lines.append(
            "| " + " | ".join(_format(row[key]) for key, _ in TABLE_COLUMNS) + " |"
        )
    lines += [
        "",
        "Errors are the largest and RMS |e_i| (position) and |eps_i| "
        "(synchronization, eq. 7) over all times and active robots; "
        "'settles' is the first time after which every active robot stays "
        "within the band ('never': not within the run); rows 'run / baseline' "
        "are ratios, synchronous over non-synchronous. Bands: "
        f"{SIMULATION_BAND:g} m for the simulations (Section IV), "
        f"{EXPERIMENT_BAND:g} m for the experiments (Section V).",
    ]
    return "\n".join(lines) + "\n"


def table_csv(rows) -> str:
    """Returns the rows as CSV text (header: the column keys; empty cells
    for None, 'nan' for never settling)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow([key for key, _ in TABLE_COLUMNS])
    for row in rows:
        writer.writerow(
            [
                ""
                if row[key] is None
                else row[key]
                if isinstance(row[key], str)
                else repr(float(row[key]))
                for key, _ in TABLE_COLUMNS
            ]
        )
    return buffer.getvalue()


def write_table(rows, output_dir) -> tuple[list[Path], str]:
    """Writes the rows as ``measured.csv`` and ``measured.md`` in
    ``output_dir`` atomically; returns (the two paths, the Markdown text)."""
    markdown = table_markdown(rows)
    paths = []
    for name, text in zip(TABLE_FILES, (table_csv(rows), markdown), strict=True):
        path = Path(output_dir) / name
        write_text(path, text)
        paths.append(path)
    return paths, markdown


# ---------------------------------------------------------------------------
# The registry and the one entry point.


@dataclasses.dataclass(frozen=True)
class _Spec:
    description: str
    scenarios: tuple[str, ...]
    draw: typing.Callable[[dict], Figure] | None


_SPECS = {
    "fig4_formation": _Spec(
        "Fig. 4: paper_sync, formation snapshots and trajectories",
        ("paper_sync",),
        fig4_formation,
    ),
    "fig5_sync_errors": _Spec(
        "Fig. 5: paper_sync, position and sync errors (limits shared with Fig. 6)",
        ("paper_sync", "paper_nonsync"),
        fig5_sync_errors,
    ),
    "fig6_nonsync_errors": _Spec(
        "Fig. 6: paper_nonsync, position and sync errors (limits as Fig. 5)",
        ("paper_sync", "paper_nonsync"),
        fig6_nonsync_errors,
    ),
    "fig7_malfunction_errors": _Spec(
        "Fig. 7: paper_malfunction, errors with robot 17 failing and abandoned",
        ("paper_malfunction",),
        fig7_malfunction_errors,
    ),
    "fig9_triangle_formation": _Spec(
        "Fig. 9: paper_triangle, triangle formations and trajectories",
        ("paper_triangle",),
        fig9_triangle_formation,
    ),
    "fig10_triangle_sync_errors": _Spec(
        "Fig. 10: paper_triangle, errors (limits shared with Fig. 11)",
        ("paper_triangle", "paper_triangle_nonsync"),
        fig10_triangle_sync_errors,
    ),
    "fig11_triangle_nonsync_errors": _Spec(
        "Fig. 11: paper_triangle_nonsync, errors (limits as Fig. 10)",
        ("paper_triangle", "paper_triangle_nonsync"),
        fig11_triangle_nonsync_errors,
    ),
    "fig12_triangle_heading_errors": _Spec(
        "Fig. 12: paper_triangle, heading errors and turn rates",
        ("paper_triangle",),
        fig12_triangle_heading_errors,
    ),
    "fig13_triangle_wheel_torques": _Spec(
        "Fig. 13: paper_triangle, left and right wheel torques",
        ("paper_triangle",),
        fig13_triangle_wheel_torques,
    ),
    "fig15_ellipse_formation": _Spec(
        "Fig. 15: paper_ellipse_adaptive, ellipse formations and trajectories",
        ("paper_ellipse_adaptive",),
        fig15_ellipse_formation,
    ),
    "fig16_ellipse_adaptive": _Spec(
        "Fig. 16: paper_ellipse_adaptive, errors and mass estimates vs true mass",
        ("paper_ellipse_adaptive",),
        fig16_ellipse_adaptive,
    ),
    "table": _Spec(
        "measured figures of every run and the sync/non-sync ratios "
        "(measured.csv, measured.md)",
        TABLE_RUNS,
        None,
    ),
}

# What ``only`` (and the command line's ``--only NAME``) accepts.
FIGURES = {name: spec.description for name, spec in _SPECS.items()}


def _selection(only) -> list[str]:
    if only is None:
        return list(_SPECS)
    if isinstance(only, str):
        only = [only]
    names = list(dict.fromkeys(only))
    for name in names:
        if name not in _SPECS:
            raise ValueError(f"unknown figure {name!r}; valid: {', '.join(_SPECS)}")
    return [name for name in _SPECS if name in names]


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
        dict.fromkeys(scenario for name in names for scenario in _SPECS[name].scenarios)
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
        spec = _SPECS[name]
        if spec.draw is None:
            written, _ = write_table(
                measured_table({run: results[run] for run in spec.scenarios}),
                output_dir,
            )
            paths += written
            continue
        with matplotlib.rc_context(_STYLE):
            fig = spec.draw(results)
        paths += save_figure(fig, output_dir, name)
    return paths


__all__ = [
    "EXPERIMENT_BAND",
    "FIGURES",
    "PAIRS",
    "RATIO_COLUMNS",
    "SIMULATION_BAND",
    "SINGLES",
    "TABLE_COLUMNS",
    "TABLE_FILES",
    "TABLE_RUNS",
    "default_band",
    "generate",
    "heading_errors",
    "measured_table",
    "save_figure",
    "table_csv",
    "table_markdown",
    "wheel_torques",
    "write_table",
]
