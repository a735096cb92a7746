"""Animations of a run: a self-contained Meshcat HTML file and a GIF.

- :func:`animate_html` records the run in Drake's Meshcat (headless, on
  localhost, for the few tenths of a second it takes) and writes
  ``Meshcat.StaticHtml()``: one file that plays in a browser with no server
  and no network. Seen from above: each robot is a box elongated along its
  heading with a dark nose, its desired point a translucent sphere, the
  desired superellipse drawn at a few times; an abandoned robot turns grey
  and its desired point disappears.
- :func:`animate_gif` draws the same view with matplotlib (Agg) and writes a
  small GIF for the README: robots as dots with a heading tick, short trails,
  desired points and curve, the time.

Robots have the figures' colours and the desired curve is the figures' one
(:mod:`drake_formation.plots.common`). Both take a
:class:`~drake_formation.result.Result` (for a saved run,
``Result.load(path)`` first), write atomically (a temporary file in the same
folder, renamed) and return the path written; neither prints.
"""

import contextlib
import logging
import math
import numbers
import traceback
from pathlib import Path

import numpy as np

from drake_formation.analysis.metrics import scenario_of
from drake_formation.io import atomic_write, write_text
from drake_formation.plots.common import desired_curves, nearest_rows, robot_colors
from drake_formation.plots.meshcat_view import (
    ABANDONED_RGBA,
    CURVE_POINTS,
    ROOT,
    FormationScene,
    scene_bounds,
)

# Colour of the desired curve, RGBA.
CURVE_RGBA = (0.35, 0.35, 0.35, 1.0)


# ---------------------------------------------------------------------------
# Plain NumPy: frames, curves and bounds.


def _is_integer(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _check_rate(fps, max_frames) -> None:
    if not (_is_number(fps) and math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a finite number > 0, got {fps!r}")
    if max_frames is not None and not (_is_integer(max_frames) and max_frames >= 2):
        raise ValueError(f"max_frames must be an integer >= 2, got {max_frames!r}")


def _check_result(result) -> None:
    t = np.asarray(result.t)
    if t.ndim != 1 or len(t) < 1:
        raise ValueError(f"result.t must hold at least one time, got shape {t.shape}")
    n = np.shape(result.q)[1] if np.ndim(result.q) == 3 else None
    if n is None or np.shape(result.q) != (len(t), n, 2):
        raise ValueError(
            f"result.q must have shape (T, n, 2) with T = {len(t)}, "
            f"got {np.shape(result.q)}"
        )
    for name, shape in (
        ("q_desired", (len(t), n, 2)),
        ("theta", (len(t), n)),
        ("active", (len(t), n)),
    ):
        if np.shape(getattr(result, name)) != shape:
            raise ValueError(
                f"result.{name} must have shape {shape}, "
                f"got {np.shape(getattr(result, name))}"
            )


def frame_times(t, *, fps: float, max_frames: int | None = None) -> np.ndarray:
    """Returns the times (s) of an animation of a log with times ``t`` (s).

    Every 1/fps s from t[0] to t[-1]; if that is more than ``max_frames``,
    ``max_frames`` times evenly spread from t[0] to t[-1] instead.
    """
    _check_rate(fps, max_frames)
    t = np.asarray(t, dtype=float)
    max_frames = None if max_frames is None else int(max_frames)
    span = float(t[-1] - t[0])
    count = math.floor(span * fps + 1e-9) + 1
    if max_frames is not None and count > max_frames:
        return np.linspace(t[0], t[-1], max_frames)
    return t[0] + np.arange(count) / fps


def _scenario_curves(result, times):
    """The desired curves (m) of the result's scenario at ``times`` (s),
    :data:`CURVE_POINTS` + 1 points each, or None without a scenario."""
    if not result.scenario:
        return None
    return desired_curves(scenario_of(result), times, points=CURVE_POINTS)


# ---------------------------------------------------------------------------
# Meshcat.


@contextlib.contextmanager
def _quiet_drake_log():
    """Hides Drake's "Meshcat listening for connections" message."""
    logger = logging.getLogger("drake")
    level = logger.level
    logger.setLevel(max(level, logging.WARNING))
    try:
        yield
    finally:
        logger.setLevel(level)


class _Frame:
    """A recording's frame k seen as a sink for FormationScene."""

    def __init__(self, animation, k: int):
        self._animation, self._k = animation, k

    def SetTransform(self, path, X):
        self._animation.SetTransform(self._k, path, X)

    def SetProperty(self, path, name, value):
        self._animation.SetProperty(self._k, path, name, value)


def _record(meshcat, result, times, curve_times, curves, fps) -> None:
    """Sends the scene to ``meshcat`` and publishes its recording."""
    from pydrake.geometry import Rgba

    n = result.q.shape[1]
    rows = nearest_rows(result.t, times)
    q, theta = result.q[rows], result.theta[rows]
    q_desired, active = result.q_desired[rows], result.active[rows] > 0.5
    scene = FormationScene(n, *scene_bounds(result.q, result.q_desired, curves))
    scene.add_to(meshcat)
    for k, curve in enumerate(curves if curves is not None else []):
        # Just above the grid, so that the two do not flicker.
        vertices = np.vstack([curve.T, np.full(len(curve), 0.05 * scene.height)])
        meshcat.SetLine(f"{ROOT}/curve/{k}", vertices, 2.0, Rgba(*CURVE_RGBA))
        meshcat.SetProperty(f"{ROOT}/curve/{k}", "visible", k == 0)
    scene.draw_status(meshcat, active[0])

    meshcat.StartRecording(
        frames_per_second=fps, set_visualizations_while_recording=False
    )
    animation = meshcat.get_mutable_recording()
    for k in range(len(times)):
        scene.draw_poses(_Frame(animation, k), q[k], theta[k], q_desired[k])
    # Visibility: keys at the first frame and wherever it changes.
    changes = np.flatnonzero(np.any(active[1:] != active[:-1], axis=1)) + 1
    for k in [0, *changes]:
        scene.draw_status(_Frame(animation, int(k)), active[k])
    if curves is not None:
        starts = nearest_rows(times, curve_times)
        for k, start in enumerate(starts):
            path = f"{ROOT}/curve/{k}"
            animation.SetProperty(0, path, "visible", k == 0)
            animation.SetProperty(int(start), path, "visible", True)
            if k + 1 < len(starts) and starts[k + 1] > start:
                animation.SetProperty(int(starts[k + 1]), path, "visible", False)
    del animation  # it keeps `meshcat` alive
    meshcat.StopRecording()
    meshcat.PublishRecording()


def animate_html(
    result,
    path,
    *,
    fps: float = 30.0,
    max_frames: int | None = 1000,
    curves: int = 21,
) -> Path:
    """Writes a self-contained HTML animation of a run and returns its path.

    Records the run in a headless Meshcat on localhost (created and deleted
    here; no server thread remains) at ``fps`` frames per simulated second,
    at most ``max_frames`` frames (fewer frames per second for longer runs;
    the browser interpolates between frames, and plays in real time). The
    desired curve is drawn at ``curves`` evenly spaced times, each shown
    until the next (0: none; also none if the result holds no scenario).

    Args:
        result: a :class:`~drake_formation.result.Result`.
        path: the .html file to write (replaced atomically).
        fps: frames per second of simulated time, 1/s.
        max_frames: most frames, >= 2, or None for no limit.
        curves: how many times to draw the desired curve at, >= 0.
    """
    _check_result(result)
    if not (_is_integer(curves) and curves >= 0):
        raise ValueError(f"curves must be an integer >= 0, got {curves!r}")
    times = frame_times(result.t, fps=fps, max_frames=max_frames)
    span = float(times[-1] - times[0])
    rate = (len(times) - 1) / span if span > 0 else float(fps)
    curve_times = np.linspace(times[0], times[-1], curves) if curves else []
    curve_points = _scenario_curves(result, curve_times) if curves else None

    from pydrake.geometry import Meshcat, MeshcatParams

    with _quiet_drake_log():
        meshcat = Meshcat(MeshcatParams(host="localhost"))
    try:
        _record(meshcat, result, times, curve_times, curve_points, rate)
        html = meshcat.StaticHtml()
    except BaseException as error:
        # The traceback's frames would keep the Meshcat (and its thread) alive.
        traceback.clear_frames(error.__traceback__)
        raise
    finally:
        del meshcat  # joins the server thread
    n, duration = result.q.shape[1], float(result.t[-1] - result.t[0])
    html = html.replace(
        "<title>Drake MeshCat</title>",
        f"<title>drake-formation: {n} robots, {duration:g} s</title>",
        1,
    )

    write_text(path, html)
    return Path(path)


# ---------------------------------------------------------------------------
# GIF.


def animate_gif(
    result,
    path,
    *,
    fps: float = 20.0,
    max_frames: int | None = 201,
    width: int = 400,
    trail: float = 1.0,
) -> Path:
    """Writes a GIF of a run, seen from above, and returns its path.

    One frame every 1/fps s of simulated time, played at ``fps``; if that is
    more than ``max_frames`` frames, ``max_frames`` frames spread over the
    run (played faster than real time). Robots are dots coloured by index
    with a tick along their heading and a trail of the last ``trail``
    seconds; desired points are rings, the desired curve dashed; abandoned
    robots grey with a cross.

    Args:
        result: a :class:`~drake_formation.result.Result`.
        path: the .gif file to write (replaced atomically).
        fps: frames per second, 1/s.
        max_frames: most frames, >= 2, or None for no limit.
        width: image width, pixels (the height follows the scene).
        trail: trail length, s (0: none).
    """
    _check_result(result)
    _check_rate(fps, max_frames)
    if not (_is_integer(width) and width >= 50):
        raise ValueError(f"width must be an integer >= 50 pixels, got {width!r}")
    if not (_is_number(trail) and math.isfinite(trail) and trail >= 0):
        raise ValueError(f"trail must be a finite number >= 0 s, got {trail!r}")
    from matplotlib.animation import PillowWriter
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    times = frame_times(result.t, fps=fps, max_frames=max_frames)
    rows = nearest_rows(result.t, times)
    curves = _scenario_curves(result, times)
    n = result.q.shape[1]
    low, high = scene_bounds(result.q, result.q_desired, curves)
    span = high - low
    dpi = 100
    high[1] += 0.08 * span[1]  # room for the time stamp
    span = high - low
    aspect = float(np.clip(span[1] / span[0], 0.4, 1.5))
    width = int(width)
    fig = Figure(figsize=(width / dpi, round(width * aspect) / dpi), dpi=dpi)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_axis_off()
    colors = robot_colors(n)
    grey = np.array(ABANDONED_RGBA)
    tick = 0.035 * float(span.max())
    (curve_line,) = ax.plot([], [], "--", color=CURVE_RGBA, lw=0.8)
    trails = LineCollection([], linewidths=1.0, alpha=0.6)
    ticks = LineCollection([], linewidths=1.5)
    ax.add_collection(trails)
    ax.add_collection(ticks)
    desired = ax.scatter(
        result.q_desired[0, :, 0],
        result.q_desired[0, :, 1],
        s=22,
        facecolors="none",
        edgecolors=colors,
        linewidths=0.8,
    )
    robots = ax.scatter(result.q[0, :, 0], result.q[0, :, 1], s=14, c=colors, zorder=3)
    crosses = ax.scatter([], [], s=30, marker="x", c=[grey], linewidths=1.0, zorder=4)
    stamp = ax.text(
        0.02, 0.97, "", transform=ax.transAxes, va="top", ha="left", fontsize=9
    )
    trail_rows = max(0, round(trail / max(float(np.median(np.diff(result.t))), 1e-12)))
    trail_rows = 0 if len(result.t) < 2 else trail_rows
    stride = max(1, trail_rows // 25)

    def draw(k: int, row: int) -> None:
        q, theta = result.q[row], result.theta[row]
        on = result.active[row] > 0.5
        face = np.where(on[:, None], colors, grey)
        if curves is not None:
            curve_line.set_data(curves[k, :, 0], curves[k, :, 1])
        start = max(0, row - trail_rows)
        path_rows = np.unique(np.r_[np.arange(start, row + 1, stride), row])
        trails.set_segments([result.q[path_rows, i] for i in range(n)])
        trails.set_colors(face)
        heading = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
        ticks.set_segments(np.stack([q, q + tick * heading], axis=1))
        ticks.set_colors(face)
        robots.set_offsets(q)
        robots.set_facecolors(face)
        desired.set_offsets(result.q_desired[row][on] if on.any() else np.empty((0, 2)))
        desired.set_edgecolors(colors[on])
        crosses.set_offsets(q[~on] if (~on).any() else np.empty((0, 2)))
        stamp.set_text(f"t = {times[k]:5.2f} s")

    writer = PillowWriter(fps=fps)
    with atomic_write(path) as temporary, writer.saving(fig, temporary, dpi=dpi):
        for k, row in enumerate(rows):
            draw(k, int(row))
            writer.grab_frame()
    return Path(path)
