"""The robots in Meshcat, seen from above: live during a simulation, or
recorded (the HTML animation of :mod:`drake_formation.plots.animation` draws
with the same scene).

:class:`FormationScene` draws: each robot a box elongated along its heading
with a dark nose (grey once abandoned), its desired point a translucent
sphere. :class:`MeshcatFormationView` is a LeafSystem that draws the scene
from the closed loop's state and references every 1/fps s of simulated
time; :func:`meshcat_view` returns what ``simulate(scenario, extend=...)``
(or ``build_diagram``) needs to add it::

    from pydrake.geometry import StartMeshcat
    meshcat = StartMeshcat()
    simulate(scenario, extend=meshcat_view(meshcat, scenario), realtime_rate=1.0)

While the Meshcat records (``meshcat.StartRecording()``), each drawing is
also a frame of the recording at its simulated time
(``meshcat.PublishRecording()`` then plays it back).
"""

import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_formation.plots.common import desired_curves, robot_colors
from drake_formation.systems import layout

# Colour of an abandoned robot, RGBA.
ABANDONED_RGBA = (0.55, 0.55, 0.55, 1.0)
# Robot length as a fraction of the larger side of the scene's bounding box.
ROBOT_SCALE = 0.03
# Margin around the scene, as a fraction of the larger side.
MARGIN = 0.08
# Points per desired curve.
CURVE_POINTS = 160
ROOT = "/drake_formation"


def scene_bounds(*point_sets) -> tuple[np.ndarray, np.ndarray]:
    """Returns (low, high), each (2,) in m: the box around every finite point
    of the given (..., 2) arrays, grown by :data:`MARGIN` and at least 1 m."""
    points = np.concatenate(
        [np.reshape(p, (-1, 2)) for p in point_sets if p is not None]
    )
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) == 0:
        points = np.zeros((1, 2))
    low, high = points.min(axis=0), points.max(axis=0)
    centre, half = (low + high) / 2, np.maximum((high - low) / 2, 0.5)
    half = half + MARGIN * 2 * half.max()
    return centre - half, centre + half


class FormationScene:
    """n robots and their desired points in a Meshcat, seen from above,
    in a scene box (low, high) (m, see :func:`scene_bounds`)."""

    def __init__(self, count: int, low, high):
        self.count = count
        self.low, self.high = np.asarray(low, float), np.asarray(high, float)
        self.size = ROBOT_SCALE * float(np.max(self.high - self.low))
        self.height = 0.3 * self.size
        self.colors = robot_colors(count)

    def robot(self, i: int) -> str:
        return f"{ROOT}/robots/robot_{i}"

    def desired(self, i: int) -> str:
        return f"{ROOT}/desired/robot_{i}"

    def add_to(self, meshcat) -> None:
        """Sends the camera (perspective, above the scene's centre, +x right,
        +y up) and the objects."""
        from pydrake.geometry import Box, Meshcat, Rgba, Sphere
        from pydrake.math import RigidTransform

        # An orthographic Set2dRenderMode camera would stretch the picture
        # to the window's shape.
        centre, half = (self.low + self.high) / 2, (self.high - self.low) / 2
        fov, aspect = 45.0, 16.0 / 9.0  # the window shape assumed
        distance = max(half[1], half[0] / aspect) / math.tan(math.radians(fov / 2))
        meshcat.SetCamera(
            Meshcat.PerspectiveCamera(fov=fov, near=0.01, far=100 * distance)
        )
        meshcat.SetTransform("/Cameras/default", RigidTransform([*centre, 0.0]))
        # In the camera's y-up frame; a slight tilt keeps the orbit controls
        # well defined.
        meshcat.SetProperty(
            "/Cameras/default/rotated/<object>",
            "position",
            [0.0, distance, 1e-3 * distance],
        )
        size, height = self.size, self.height
        for i in range(self.count):
            robot = self.robot(i)
            rgba = Rgba(*self.colors[i][:3], 1.0)
            for name, color in (("body", rgba), ("abandoned", Rgba(*ABANDONED_RGBA))):
                meshcat.SetObject(
                    f"{robot}/{name}", Box(size, 0.5 * size, height), color
                )
                meshcat.SetTransform(
                    f"{robot}/{name}", RigidTransform([0, 0, height / 2])
                )
            meshcat.SetObject(
                f"{robot}/nose",
                Box(0.3 * size, 0.3 * size, 1.2 * height),
                Rgba(0, 0, 0, 1),
            )
            meshcat.SetTransform(
                f"{robot}/nose", RigidTransform([0.4 * size, 0, height / 2])
            )
            meshcat.SetObject(
                self.desired(i), Sphere(0.2 * size), Rgba(*self.colors[i][:3], 0.5)
            )

    def draw_poses(self, sink, q, theta, q_desired) -> None:
        """Places robot i at q[i] (m) facing theta[i] (rad) and its desired
        point at q_desired[i] (m) through ``sink`` (``SetTransform(path, X)``,
        ``SetProperty(path, name, value)``)."""
        from pydrake.math import RigidTransform, RotationMatrix

        for i in range(self.count):
            sink.SetTransform(
                self.robot(i),
                RigidTransform(
                    RotationMatrix.MakeZRotation(float(theta[i])),
                    [float(q[i, 0]), float(q[i, 1]), 0.0],
                ),
            )
            sink.SetProperty(
                self.desired(i),
                "position",
                [float(q_desired[i, 0]), float(q_desired[i, 1]), self.height / 2],
            )

    def draw_status(self, sink, active) -> None:
        """Shows robot i in its colour (``active[i]``) or grey, and its
        desired point only while active."""
        for i in range(self.count):
            on = bool(active[i])
            sink.SetProperty(f"{self.robot(i)}/body", "visible", on)
            sink.SetProperty(f"{self.robot(i)}/abandoned", "visible", not on)
            sink.SetProperty(self.desired(i), "visible", on)


class _AtTime:
    """A Meshcat seen as a sink that draws now and, while it records, at
    simulated time t."""

    def __init__(self, meshcat, t: float):
        self._meshcat, self._t = meshcat, t

    def SetTransform(self, path, X):
        self._meshcat.SetTransform(path, X, self._t)

    def SetProperty(self, path, name, value):
        self._meshcat.SetProperty(path, name, value, self._t)


class MeshcatFormationView(LeafSystem):
    """Draws the robots in a Meshcat while the closed loop runs.

    .. pydrake_system::

        name: MeshcatFormationView
        input_ports:
        - state
        - reference

    ``state`` is every robot's state (n x 6, robot after robot) and
    ``reference`` the planner's ``fleet_reference`` (n x 20). At
    initialization it sends the scene (:meth:`FormationScene.add_to`), then
    every ``1 / fps`` s of simulated time it draws the poses and the status
    at that time. Double only (it draws numbers; add it to a diagram after
    converting the rest, or convert a diagram without it).

    Args:
        meshcat: a ``pydrake.geometry.Meshcat``.
        scene: what to draw (:class:`FormationScene`).
        fps: drawings per second of simulated time, 1/s.
    """

    def __init__(self, meshcat, scene: FormationScene, *, fps: float = 30.0):
        super().__init__()
        if not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be a finite number > 0, got {fps!r}")
        self._meshcat, self._scene = meshcat, scene
        n = scene.count
        self._state_port = self.DeclareVectorInputPort("state", layout.STATE_SIZE * n)
        self._reference_port = self.DeclareVectorInputPort(
            "reference", layout.REFERENCE_SIZE * n
        )
        self.DeclareInitializationPublishEvent(self._start)
        self.DeclarePeriodicPublishEvent(1.0 / fps, 0.0, self._draw)

    def get_state_input_port(self):
        return self._state_port

    def get_reference_input_port(self):
        return self._reference_port

    def _start(self, context):
        self._scene.add_to(self._meshcat)
        self._draw(context)

    def _draw(self, context):
        n = self._scene.count
        x = self._state_port.Eval(context).reshape(n, layout.STATE_SIZE)
        ref = self._reference_port.Eval(context).reshape(n, layout.REFERENCE_SIZE)
        sink = _AtTime(self._meshcat, context.get_time())
        self._scene.draw_poses(
            sink, x[:, layout.POSITION], x[:, layout.HEADING], ref[:, layout.Q_DESIRED]
        )
        self._scene.draw_status(sink, ref[:, layout.ACTIVE] > 0.5)


def meshcat_view(meshcat, scenario, *, fps: float = 30.0):
    """Returns a function ``extend(builder, formation)`` that adds a
    :class:`MeshcatFormationView` of ``scenario``'s robots, drawing in
    ``meshcat``, to the closed loop (for ``simulate`` and ``build_diagram``,
    argument ``extend``). The scene's box holds the desired curve at 21
    times over the run."""
    from pydrake.systems.primitives import Multiplexer

    curves = desired_curves(
        scenario, np.linspace(0.0, scenario.duration, 21), points=CURVE_POINTS
    )
    scene = FormationScene(scenario.robots.count, *scene_bounds(curves))

    def extend(builder, formation):
        view = builder.AddNamedSystem(
            "meshcat_view", MeshcatFormationView(meshcat, scene, fps=fps)
        )
        states = formation.state_outputs
        if len(states) > 1:
            mux = builder.AddNamedSystem(
                "meshcat_view_states", Multiplexer([p.size() for p in states])
            )
            for k, port in enumerate(states):
                builder.Connect(port, mux.get_input_port(k))
            states = [mux.get_output_port(0)]
        builder.Connect(states[0], view.get_state_input_port())
        builder.Connect(
            formation.planner.get_fleet_reference_output_port(),
            view.get_reference_input_port(),
        )
        return view

    return extend
