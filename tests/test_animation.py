import base64
import dataclasses
import os
import re
import time

import numpy as np
import pytest
from PIL import Image

from drake_formation.plots import animation, common
from drake_formation.run import simulate
from drake_formation.scenario import load_scenario

SMALL = ["robots.count=4", "robots.mass=1.0", "duration=0.5"]


@pytest.fixture(scope="module")
def result():
    """A 4-robot, 0.5 s run of the paper's scenario (simulated once)."""
    return simulate(load_scenario(name="paper_sync", overrides=SMALL))


@pytest.fixture(scope="module")
def abandoned():
    """The same run with robot 1 abandoned at 0.2 s."""
    scenario = load_scenario(
        name="paper_sync",
        overrides=[*SMALL, "planner.abandon=[{robot: 1, time: 0.2}]"],
    )
    return simulate(scenario)


def _threads() -> int:
    return len(os.listdir("/proc/self/task"))


def _threads_settle_at(count: int, timeout: float = 5.0) -> int:
    """This process's thread count once it is ``count`` again, or after
    ``timeout`` s: a thread that ends may leave /proc/self/task a moment
    after it was joined (a full suite saw one more, once in four runs)."""
    deadline = time.monotonic() + timeout
    while _threads() != count and time.monotonic() < deadline:
        time.sleep(0.05)
    return _threads()


def _meshcat_commands(html: str) -> list[bytes]:
    """The msgpack-encoded Meshcat commands embedded in a StaticHtml page."""
    payloads = re.findall(r"octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return [base64.b64decode(p) for p in payloads]


# ---------------------------------------------------------------------------
# Frames and curves.


def test_frame_times_every_frame_or_spread_when_capped():
    t = np.linspace(0.0, 0.5, 101)
    np.testing.assert_allclose(
        animation.frame_times(t, fps=20.0), np.arange(11) / 20.0, atol=1e-12
    )
    np.testing.assert_allclose(
        animation.frame_times(t, fps=20.0, max_frames=5),
        [0.0, 0.125, 0.25, 0.375, 0.5],
        atol=1e-12,
    )
    # 0.5 s at 3 fps: 0, 1/3 (0.5 is not a whole frame).
    np.testing.assert_allclose(animation.frame_times(t, fps=3.0), [0.0, 1 / 3])
    np.testing.assert_array_equal(animation.frame_times([2.0], fps=30.0), [2.0])


def test_gif_curves_are_the_desired_curves(result):
    times = np.array([0.0, 0.25])
    curves = animation._scenario_curves(result, times)
    assert curves.shape == (2, animation.CURVE_POINTS + 1, 2)
    scenario = load_scenario(data=result.scenario)
    expected = common.desired_curves(scenario, times, points=animation.CURVE_POINTS)
    np.testing.assert_array_equal(curves, expected)
    assert (
        animation._scenario_curves(dataclasses.replace(result, scenario=""), times)
        is None
    )


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"fps": 0.0}, "fps must be a finite number > 0, got 0.0"),
        ({"fps": float("nan")}, "fps must be a finite number > 0"),
        ({"max_frames": 1}, "max_frames must be an integer >= 2, got 1"),
        ({"max_frames": 2.5}, "max_frames must be an integer >= 2, got 2.5"),
        ({"width": 10}, "width must be an integer >= 50 pixels, got 10"),
        ({"trail": -1.0}, "trail must be a finite number >= 0 s, got -1.0"),
    ],
)
def test_gif_bad_arguments_raise(result, tmp_path, kwargs, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        animation.animate_gif(result, tmp_path / "run.gif", **kwargs)
    assert os.listdir(tmp_path) == []


def test_html_bad_arguments_raise(result, tmp_path):
    with pytest.raises(ValueError, match="curves must be an integer >= 0, got -1"):
        animation.animate_html(result, tmp_path / "run.html", curves=-1)
    with pytest.raises(ValueError, match="fps must be a finite number > 0"):
        animation.animate_html(result, tmp_path / "run.html", fps=-5.0)
    bad = dataclasses.replace(result, theta=result.theta[:, :2])
    with pytest.raises(ValueError, match=r"result.theta must have shape \(101, 4\)"):
        animation.animate_html(bad, tmp_path / "run.html")
    assert os.listdir(tmp_path) == []


# ---------------------------------------------------------------------------
# HTML.


def test_html_is_a_self_contained_recording(result, tmp_path):
    threads = _threads()
    path = animation.animate_html(result, tmp_path / "run.html", fps=30.0)
    assert path == tmp_path / "run.html"
    assert os.listdir(tmp_path) == ["run.html"]  # no temporary file left behind
    assert _threads_settle_at(threads) == threads  # the Meshcat server thread is gone
    html = path.read_text(encoding="utf-8")
    assert 1e6 < path.stat().st_size < 4e6
    assert "<title>drake-formation: 4 robots, 0.5 s</title>" in html
    # Nothing is loaded from elsewhere: no external scripts, styles or fetches.
    assert not re.search(r"""<script[^>]*\ssrc=["']?https?:""", html)
    assert not re.search(r"""<link[^>]*\shref=["']?https?:""", html)
    assert not re.search(r"""fetch\(\s*["']https?:""", html)
    commands = _meshcat_commands(html)
    (recording,) = [c for c in commands if b"set_animation" in c]
    for i in range(4):
        assert f"/drake_formation/robots/robot_{i}".encode() in recording
        assert f"/drake_formation/desired/robot_{i}".encode() in recording
    assert b"/drake_formation/curve/20" in recording  # 21 desired curves
    assert b".quaternion" in recording and b".visible" in recording
    objects = [c for c in commands if b"set_object" in c]
    assert any(b"/drake_formation/robots/robot_3/body" in c for c in objects)


def test_html_without_scenario_or_curves(result, tmp_path):
    bare = dataclasses.replace(result, scenario="")
    path = animation.animate_html(bare, tmp_path / "bare.html")
    assert b"/drake_formation/curve/" not in path.read_bytes()
    path = animation.animate_html(result, tmp_path / "none.html", curves=0)
    assert b"/drake_formation/curve/" not in path.read_bytes()


def test_html_replaces_an_existing_file(result, tmp_path):
    path = tmp_path / "run.html"
    path.write_text("old")
    animation.animate_html(result, path, max_frames=2)
    assert path.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")


def test_html_error_leaves_no_thread_or_file(result, tmp_path, monkeypatch):
    def fail(*args):
        raise RuntimeError("recording failed")

    threads = _threads()
    monkeypatch.setattr(animation, "_record", fail)
    with pytest.raises(RuntimeError, match="recording failed"):
        animation.animate_html(result, tmp_path / "run.html")
    assert _threads_settle_at(threads) == threads
    assert os.listdir(tmp_path) == []


# ---------------------------------------------------------------------------
# GIF.


def test_gif_frames_size_and_timing(result, tmp_path):
    path = animation.animate_gif(result, tmp_path / "run.gif", fps=20.0)
    assert path == tmp_path / "run.gif"
    assert os.listdir(tmp_path) == ["run.gif"]
    assert path.read_bytes()[:4] == b"GIF8"
    assert path.stat().st_size < 2e6
    with Image.open(path) as image:
        assert image.n_frames == 11  # 0, 0.05, ..., 0.5 s
        assert image.width == 400
        assert image.info["duration"] == 50  # ms, 20 fps
        assert image.info["loop"] == 0


def test_gif_max_frames_spreads_the_run(result, tmp_path):
    path = animation.animate_gif(
        result, tmp_path / "run.gif", fps=20.0, max_frames=4, width=200, trail=0.0
    )
    with Image.open(path) as image:
        assert image.n_frames == 4
        assert image.width == 200


# ---------------------------------------------------------------------------
# Abandoned robots.


def _last_frame_pixels(path) -> np.ndarray:
    with Image.open(path) as image:
        image.seek(image.n_frames - 1)
        return np.array(image.convert("RGB")).reshape(-1, 3).astype(int)


def test_abandoned_robot_is_greyed(result, abandoned, tmp_path):
    assert abandoned.active[-1, 1] == 0 and abandoned.active[0, 1] == 1
    html = animation.animate_html(abandoned, tmp_path / "run.html", fps=20.0)
    (recording,) = [
        c for c in _meshcat_commands(html.read_text()) if b"set_animation" in c
    ]
    assert b"/drake_formation/robots/robot_1/abandoned" in recording
    gif = animation.animate_gif(abandoned, tmp_path / "run.gif", fps=20.0)
    with Image.open(gif) as image:
        assert image.n_frames == 11
    # Robot 1's colour is in the last frame of the normal run only.
    color = np.round(255 * common.robot_colors(4)[1, :3]).astype(int)
    normal = animation.animate_gif(result, tmp_path / "normal.gif", fps=20.0)

    def count(path):
        pixels = _last_frame_pixels(path)
        return np.sum(np.all(np.abs(pixels - color) <= 30, axis=1))

    assert count(normal) > 10
    assert count(gif) == 0
