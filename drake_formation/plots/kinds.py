"""The three kinds of figure the paper's figures are drawn as, one routine
each; :mod:`~drake_formation.plots.figures` says which figure is which.

- :func:`formation_figure`: the desired curve at a few times, the desired
  points and the robots there, and the trajectories (Figs. 4, 9, 15).
- :func:`error_figure`: x and y position errors e_i (m) and the two
  components of the synchronization errors eps_i (m, eq. 7) of every robot
  against time, optionally with the mass estimates (Figs. 5-7, 10, 11, 16).
- :func:`series_figure`: per-robot signals stacked against time: heading
  errors and turn rates (Fig. 12), wheel torques (Fig. 13).

Each takes a Result (and what the figure's spec says) and returns a
:class:`matplotlib.figure.Figure`, built inside :data:`STYLE` without
pyplot. Robot indices are zero-based; abandoned robots are left out from
their abandonment on.
"""

import dataclasses

import matplotlib
import numpy as np
from matplotlib.cm import ScalarMappable
from matplotlib.colors import BoundaryNorm
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from drake_formation.analysis import experiments, metrics
from drake_formation.analysis.metrics import scenario_of
from drake_formation.plots.common import (
    FEW_ROBOTS,
    MANY_COLORMAP,
    active_only,
    desired_curves,
    nearest_rows,
    robot_colors,
)

# Matplotlib settings of every figure: serif text as in the paper, thin
# lines, deterministic SVG ids.
STYLE = {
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
WIDTH = 7.0  # in, every figure
# A symlog time axis is linear up to this time (s), then logarithmic: the
# Section IV errors rise and fall within 0.1 s and settle over 10 s.
LINEAR_TIME = 0.1
# Points of each drawn desired curve.
CURVE_POINTS = 720


def new_figure(rows: int, cols: int, *, height: float, **kwargs):
    """Returns (Figure, (rows, cols) axes) of width :data:`WIDTH` and
    ``height`` (in), constrained layout, in :data:`STYLE`."""
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(WIDTH, height), layout="constrained")
        axes = fig.subplots(rows, cols, squeeze=False, **kwargs)
    return fig, axes


def _robot_handles(colors) -> list:
    return [
        Line2D([], [], color=color, label=f"robot {i}")
        for i, color in enumerate(colors)
    ]


def _robot_key(fig: Figure, axes, n: int, handles=None, *, loc="outside lower center"):
    """Adds a legend (few robots: ``handles``, default one line per robot)
    or a colour bar of robot indices (many)."""
    if n <= FEW_ROBOTS:
        handles = _robot_handles(robot_colors(n)) if handles is None else handles
        fig.legend(
            handles=handles,
            loc=loc,
            ncol=min(len(handles), 6) if "center" in loc else 1,
            frameon=False,
        )
        return
    cmap = matplotlib.colormaps[MANY_COLORMAP]
    norm = BoundaryNorm(np.arange(n + 1) - 0.5, cmap.N)
    bar = fig.colorbar(
        ScalarMappable(norm=norm, cmap=cmap),
        ax=axes,
        ticks=range(0, n, max(1, n // 10)),
        fraction=0.04,
        pad=0.02,
    )
    bar.set_label("robot index")


def _limit(*arrays) -> float:
    """Returns a symmetric axis limit 5 % above the largest finite |value|."""
    largest = max(
        (float(np.nanmax(np.abs(a))) for a in arrays if np.any(np.isfinite(a))),
        default=0.0,
    )
    return 1.05 * largest if largest > 0 else 1.0


def _set_time_axis(ax, t, time_scale: str) -> None:
    """Limits a time axis to the run; ``symlog``: linear to
    :data:`LINEAR_TIME`, then logarithmic, so that a fast transient and a
    long tail both show."""
    if time_scale == "symlog":
        ax.set_xscale("symlog", linthresh=LINEAR_TIME)
    ax.set_xlim(t[0], t[-1])


def _time_label(time_scale: str) -> str:
    if time_scale == "symlog":
        return f"time (s; linear to {LINEAR_TIME:g} s, then logarithmic)"
    return "time (s)"


# ---------------------------------------------------------------------------
# Formation snapshots.


def snapshot_times(duration: float, preferred) -> list[float]:
    """Returns the preferred snapshot times (s) within a run of
    ``duration`` (s), and its end."""
    return [*(t for t in preferred if t < duration - 1e-9), duration]


def _marker_handles() -> list:
    return [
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


def formation_figure(
    result, title: str, snapshots, *, connect: bool, curve_label: str, height: float
) -> Figure:
    """The desired curve (m) at the ``snapshots`` times (s) within the run
    (dashed grey, darker later), the desired points on it (hollow; with
    ``connect``, joined as a polygon), the robots there (filled squares) and
    their trajectories (lines); axis equal."""
    scenario = scenario_of(result)
    n = scenario.robots.count
    colors = robot_colors(n)
    fig, axes = new_figure(1, 1, height=height)
    ax = axes[0, 0]
    times = snapshot_times(float(result.t[-1]), snapshots)
    rows = nearest_rows(result.t, times)
    curves = desired_curves(scenario, result.t[rows], points=CURVE_POINTS)
    shades = np.linspace(0.75, 0.15, len(times))
    curve_handles = []
    for shade, k, curve in zip(shades, rows, curves, strict=True):
        gray = str(round(float(shade), 3))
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
    q = active_only(result.q, result.active)
    for i in range(n):
        ax.plot(q[:, i, 0], q[:, i, 1], color=colors[i], linewidth=0.9)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.suptitle(title)
    fig.legend(
        handles=curve_handles + _marker_handles(),
        title=curve_label,
        # Beside a colour bar (many robots) the figure is wide and its title
        # reaches the right column: start the legend below the title there.
        loc="outside right upper" if n <= FEW_ROBOTS else "outside right center",
        frameon=False,
    )
    _robot_key(fig, ax, n, loc="outside right lower")
    return fig


# ---------------------------------------------------------------------------
# Error grids.


def _sync_components(scenario) -> tuple[tuple[str, str], ...]:
    """Returns (name, subscript) of the two components of eps_i: x and y
    under inverse_shape, tangential and normal under curve_frame."""
    if scenario.formation.coupling == "curve_frame":
        return (("tangential", "t"), ("normal", "n"))
    return (("x", "x"), ("y", "y"))


def error_limits(*results) -> tuple[float, float]:
    """Returns (position, sync) axis limits (m) covering every run given."""
    return (
        _limit(*(active_only(r.position_error, r.active) for r in results)),
        _limit(*(active_only(r.sync_error, r.sync_active()) for r in results)),
    )


def _event_lines(ax, scenario) -> None:
    """Marks faults (dotted) and abandonments (dashed) on a time axis."""
    for fault in scenario.planner.faults:
        ax.axvline(fault.time, color="0.4", linestyle=":", linewidth=0.8)
    for abandon in scenario.planner.abandon:
        ax.axvline(abandon.time, color="k", linestyle="--", linewidth=0.8)


def _event_handles(scenario) -> list:
    """Legend entries of :func:`_event_lines`."""
    faults = [
        Line2D(
            [],
            [],
            color="0.4",
            linestyle=":",
            label=f"robot {fault.robot}: actuator gain {fault.actuator_gain:g} "
            f"from {fault.time:g} s",
        )
        for fault in scenario.planner.faults
    ]
    abandons = [
        Line2D(
            [],
            [],
            color="k",
            linestyle="--",
            label=f"robot {abandon.robot} abandoned at {abandon.time:g} s",
        )
        for abandon in scenario.planner.abandon
    ]
    return faults + abandons


def _mass_row(axes, result, colors) -> None:
    """The x and y mass estimates (kg) of every robot against time, dashed
    the true masses (one black line if all robots have the same mass)."""
    estimate = active_only(result.mass_estimate, result.active)
    top = 1.1 * max(float(np.max(result.mass)), float(np.nanmax(estimate)))
    same_mass = bool(np.all(result.mass == result.mass[0]))
    for k, (ax, label) in enumerate(zip(axes, ("x", "y"), strict=True)):
        for i, color in enumerate(colors):
            ax.plot(result.t, estimate[:, i, k], color=color)
            if not same_mass:
                ax.axhline(result.mass[i], color=color, linestyle="--")
        if same_mass:
            ax.axhline(result.mass[0], color="k", linestyle="--", linewidth=0.8)
        ax.set_ylim(0.0, top)
        ax.set_ylabel(f"$\\hat m_{{{label}}}$ (kg)")
        ax.set_title(f"(c) mass estimates, {label} (dashed: true mass)")


def error_figure(
    result,
    title: str,
    limits=None,
    *,
    time_scale: str = "linear",
    mass_estimates: bool = False,
    height: float = 5.0,
) -> Figure:
    """Position errors e_i (m, top row) and synchronization errors eps_i (m,
    eq. 7; x and y, or tangential and normal, components) of every robot
    against time (s), on the symmetric ``limits`` (position, sync) in m or
    on the run's own; with ``mass_estimates`` a third row of the mass
    estimates (kg, eqs. 28-29). Faults and abandonments are marked."""
    scenario = scenario_of(result)
    n = scenario.robots.count
    colors = robot_colors(n)
    fig, axes = new_figure(3 if mass_estimates else 2, 2, height=height, sharex=True)
    # Three rows leave too little height for the long axis labels.
    prefix = ("", "") if mass_estimates else ("position error ", "sync. error ")
    # A sync error per edge of the graph, in its first robot's colour (the
    # ring's edge i is robot i's).
    rows = (
        (
            active_only(result.position_error, result.active),
            colors,
            (("x", "x"), ("y", "y")),
            prefix[0] + "$e_{%s}$ (m)",
            "(a) position errors",
        ),
        (
            active_only(result.sync_error, result.sync_active()),
            colors[result.edges[:, 0]],
            _sync_components(scenario),
            prefix[1] + "$\\varepsilon_{%s}$ (m)",
            "(b) sync. errors",
        ),
    )
    for r, (values, line_colors, components, ylabel, heading) in enumerate(rows):
        limit = limits[r] if limits is not None else _limit(values)
        for k, (name, subscript) in enumerate(components):
            ax = axes[r, k]
            for i, color in enumerate(line_colors):
                ax.plot(result.t, values[:, i, k], color=color)
            ax.set_ylabel(ylabel % subscript)
            ax.set_ylim(-limit, limit)
            ax.set_title(f"{heading}, {name}")
            _event_lines(ax, scenario)
    if mass_estimates:
        _mass_row(axes[2], result, colors)
    for ax in axes.flat:
        _set_time_axis(ax, result.t, time_scale)
    for ax in axes[-1]:
        ax.set_xlabel(_time_label(time_scale))
    fig.suptitle(title)
    events = _event_handles(scenario)
    if n <= FEW_ROBOTS:
        _robot_key(fig, axes, n, _robot_handles(colors) + events)
        return fig
    if events:
        fig.legend(handles=events, loc="outside lower center", frameon=False)
    _robot_key(fig, axes, n)
    return fig


# ---------------------------------------------------------------------------
# Per-robot series.


@dataclasses.dataclass(frozen=True)
class Panel:
    """One axes of a :func:`series_figure`: ``values`` (T, n) against time,
    with its labels and optional y limits and ticks."""

    values: np.ndarray
    ylabel: str
    title: str
    ylim: tuple[float, float] | None = None
    yticks: tuple[float, ...] | None = None


def heading_panels(result) -> list[Panel]:
    """The heading errors (deg, :func:`experiments.heading_errors`) and turn
    rates (rad/s) of every robot (cf. Fig. 12)."""
    velocity = scenario_of(result).controller.heading_target == "velocity"
    toward = "$c^{-1}u$" if velocity else "$e$"
    return [
        Panel(
            np.degrees(experiments.heading_errors(result)),
            "heading error (deg)",
            f"(a) heading error, wrap(atan2({toward}) $-\\ \\theta$), "
            "0 in the dead band",
            ylim=(-185, 185),
            yticks=(-180, -90, 0, 90, 180),
        ),
        Panel(
            active_only(result.omega, result.active),
            "turn rate $\\dot\\theta$ (rad/s)",
            "(b) turn rate",
        ),
    ]


def wheel_torque_panels(result) -> list[Panel]:
    """The left and right wheel torques (N m, eqs. 47-48) of every robot,
    on the same symmetric limits (cf. Fig. 13)."""
    torques = active_only(experiments.wheel_torques(result), result.active)
    limit = _limit(torques)
    return [
        Panel(
            torques[:, :, k],
            f"$\\tau_{{{wheel[0]}}}$ (N m)",
            f"({'ab'[k]}) {wheel} wheel",
            ylim=(-limit, limit),
        )
        for k, wheel in enumerate(("left", "right"))
    ]


# The series a figure spec can name.
SERIES = {"heading": heading_panels, "wheel_torques": wheel_torque_panels}


def series_figure(result, title: str, series: str, *, height: float = 4.6) -> Figure:
    """The panels of :data:`SERIES` ``[series]`` stacked, every robot's
    line against time (s) in each."""
    panels = SERIES[series](result)
    n = result.q.shape[1]
    colors = robot_colors(n)
    fig, axes = new_figure(len(panels), 1, height=height, sharex=True)
    for ax, panel in zip(axes[:, 0], panels, strict=True):
        for i, color in enumerate(colors):
            ax.plot(result.t, panel.values[:, i], color=color)
        if panel.ylim is not None:
            ax.set_ylim(*panel.ylim)
        if panel.yticks is not None:
            ax.set_yticks(panel.yticks)
        ax.set_ylabel(panel.ylabel)
        ax.set_title(panel.title)
        ax.set_xlim(result.t[0], result.t[-1])
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(title)
    _robot_key(fig, axes, n)
    return fig


# What a comparison figure draws of each run against time: (y label, the
# (T,) values of a Result, log scale).
COMPARED = {
    "position_error": (
        "largest $|e_i|$, active robots (m)",
        lambda r: metrics.largest_errors(r.position_error, r.active),
        True,
    ),
    "sync_error": (
        r"largest $|\varepsilon|$, counted edges (m)",
        lambda r: metrics.largest_errors(r.sync_error, r.sync_active()),
        True,
    ),
    "min_distance": (
        "closest two robots (m)",
        lambda r: metrics.closest_distances(r.q, r.active),
        False,
    ),
}


def comparison_figure(
    runs, title: str, quantity: str, *, radius: float = 0.0, height: float = 3.6
) -> Figure:
    """One line per run of ``runs`` ((label, Result) pairs): the
    :data:`COMPARED` ``[quantity]`` against time (s), on a log axis where it
    is an error; a dashed line at ``radius`` (m) if given (the safety
    filter's)."""
    ylabel, values, log = COMPARED[quantity]
    fig, axes = new_figure(1, 1, height=height)
    ax = axes[0, 0]
    for label, result in runs:
        y = values(result)
        start = 1 if log else 0  # the errors are 0 at t = 0 for some runs
        plot = ax.semilogy if log else ax.plot
        plot(result.t[start:], y[start:], label=label)
    if radius > 0:
        ax.axhline(radius, color="k", ls="--", lw=1, label=f"{radius:g} m")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.set_xlim(0.0, max(result.t[-1] for _, result in runs))
    ax.legend()
    fig.suptitle(title)
    return fig


__all__ = [
    "COMPARED",
    "CURVE_POINTS",
    "LINEAR_TIME",
    "SERIES",
    "STYLE",
    "WIDTH",
    "Panel",
    "comparison_figure",
    "error_figure",
    "error_limits",
    "formation_figure",
    "heading_panels",
    "new_figure",
    "series_figure",
    "snapshot_times",
    "wheel_torque_panels",
]
