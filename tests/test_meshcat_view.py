"""The live Meshcat view: what it draws, when, and in a real Meshcat."""

import base64
import re

import numpy as np
import pytest

from drake_formation import load_scenario, simulate
from drake_formation.plots.meshcat_view import ROOT, meshcat_view

SMALL = ["robots.count=4", "robots.mass=1.0", "duration=0.5"]


class _Recorder:
    """Takes a Meshcat's calls and keeps, per path, every (time, value)."""

    def __init__(self):
        self.transforms, self.properties, self.objects = {}, {}, set()

    def SetObject(self, path, shape, rgba):
        self.objects.add(path)

    def SetCamera(self, camera):
        pass

    def SetTransform(self, path, X, time_in_recording=None):
        self.transforms.setdefault(path, []).append((time_in_recording, X))

    def SetProperty(self, path, name, value, time_in_recording=None):
        self.properties.setdefault((path, name), []).append((time_in_recording, value))


@pytest.mark.parametrize("build", ["per_robot", "fleet"])
def test_the_view_draws_the_robots_where_the_run_has_them(build):
    scenario = load_scenario(
        name="paper_sync",
        overrides=[
            *SMALL,
            f"build={build}",
            "robots.initial_heading_deg=[0, 30, 60, 90]",
        ],
    )
    recorder = _Recorder()
    result = simulate(scenario, extend=meshcat_view(recorder, scenario, fps=10.0))
    for i in range(4):
        assert f"{ROOT}/robots/robot_{i}/body" in recorder.objects
        drawn = recorder.transforms[f"{ROOT}/robots/robot_{i}"]
        times = [t for t, _ in drawn]
        # At initialization, then every 0.1 s of simulated time.
        np.testing.assert_allclose(times, [0.0, *np.arange(0.0, 0.51, 0.1)], atol=1e-12)
        for t, X in drawn:
            k = int(np.argmin(np.abs(result.t - t)))
            np.testing.assert_array_equal(X.translation()[:2], result.q[k, i])
            assert X.rotation().ToRollPitchYaw().yaw_angle() == pytest.approx(
                result.theta[k, i], abs=1e-12
            )
        desired = recorder.properties[(f"{ROOT}/desired/robot_{i}", "position")]
        t, position = desired[-1]
        np.testing.assert_array_equal(position[:2], result.q_desired[-1, i])


def test_an_abandoned_robot_turns_grey_in_the_view():
    scenario = load_scenario(
        name="paper_sync", overrides=[*SMALL, "planner.abandon=[{robot: 1, time: 0.2}]"]
    )
    recorder = _Recorder()
    simulate(scenario, extend=meshcat_view(recorder, scenario, fps=10.0))
    shown = recorder.properties[(f"{ROOT}/robots/robot_1/body", "visible")]
    assert [visible for t, visible in shown if t < 0.15] and all(
        visible for t, visible in shown if t < 0.15
    )
    assert not any(visible for t, visible in shown if t > 0.25)
    grey = recorder.properties[(f"{ROOT}/robots/robot_1/abandoned", "visible")]
    assert all(visible for t, visible in grey if t > 0.25)
    assert all(
        visible
        for t, visible in recorder.properties[
            (f"{ROOT}/robots/robot_0/body", "visible")
        ]
    )


def test_a_recorded_live_view_plays_in_a_static_page():
    from pydrake.geometry import Meshcat, MeshcatParams

    scenario = load_scenario(name="paper_sync", overrides=SMALL)
    meshcat = Meshcat(MeshcatParams(host="localhost"))
    meshcat.StartRecording(
        frames_per_second=30.0, set_visualizations_while_recording=False
    )
    simulate(scenario, extend=meshcat_view(meshcat, scenario))
    meshcat.StopRecording()
    meshcat.PublishRecording()
    html = meshcat.StaticHtml()
    del meshcat
    payloads = re.findall(r"octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    commands = [base64.b64decode(p) for p in payloads]
    (recording,) = [c for c in commands if b"set_animation" in c]
    for i in range(4):
        assert f"{ROOT}/robots/robot_{i}".encode() in recording
        assert f"{ROOT}/desired/robot_{i}".encode() in recording


@pytest.mark.parametrize("rate", [-1.0, float("nan"), float("inf")])
def test_a_bad_realtime_rate_is_refused(rate):
    scenario = load_scenario(name="paper_sync", overrides=SMALL)
    with pytest.raises(ValueError, match="realtime_rate must be >= 0"):
        simulate(scenario, realtime_rate=rate)


def test_a_bad_frame_rate_is_refused():
    scenario = load_scenario(name="paper_sync", overrides=SMALL)
    with pytest.raises(ValueError, match="fps must be a finite number > 0"):
        simulate(scenario, extend=meshcat_view(_Recorder(), scenario, fps=0.0))
