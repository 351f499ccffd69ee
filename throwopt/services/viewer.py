"""``throwopt view``: the arm in 3D in a web page (viser), on a recorded session or live.

What the page shows (base frame: x forward, y left, z up; the floor grid at the floor):

* **the arm**: the URDF's visual shapes in their own colours, placed by Pinocchio's forward
  kinematics at the executed joint position (:class:`~throwopt.sim.scene.ArmGeometry`);
* **the ball** (yellow): in the head, or on its measured flight where the track has one;
* **the executed path** of the ball frame over the last 1.5 s, grey where the operator
  drives it (alpha 0) to red where the plan does (alpha 1);
* **the plan** of that instant: its ball path (green) and its planned flight from the release
  to the floor (green, thinner);
* **the operator's arm** (blue: shoulder, elbow, hand) from the mocap, beside the arm;
* in the side panel: the time, the mode and alpha; on a recorded session a time slider, play /
  pause and the playback speed.

:class:`ArmViewer` owns the viser server; :func:`play_track` plays a recorded track,
:func:`follow_live` follows a :class:`~throwopt.services.viewsource.LiveTrack`. viser is the
``view`` extra (``pip install 'throwopt[view]'``), imported when a viewer is made.
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import socket
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from throwopt.errors import ConfigError
from throwopt.robot.model import RobotModel
from throwopt.sim.scene import DEFAULT_TRAIL_S, ArmGeometry, SceneFrame, SceneTrack, Shape

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = [
    "ASSIST_RGB",
    "DEFAULT_CAMERA",
    "MANUAL_RGB",
    "OPERATOR_RGB",
    "PLAN_RGB",
    "ArmViewer",
    "follow_live",
    "look_at_wxyz",
    "play_track",
]

#: The executed path's colour at alpha 0 and at alpha 1 (the report's manual and assist).
MANUAL_RGB = (140, 140, 140)
ASSIST_RGB = (214, 39, 40)
#: The plan's colour.
PLAN_RGB = (44, 160, 44)
#: The operator's arm.
OPERATOR_RGB = (31, 119, 180)
#: Where the camera starts, and where it looks, base frame [m]: in front of the arm and to its
#: right, a little above the shoulder, so that the arm, the operator beside it and a throw
#: forward are in view.
DEFAULT_CAMERA = ((1.7, -1.9, 0.3), (0.4, 0.4, -0.35))
#: The vertical field of view of the default camera [rad].
DEFAULT_FOV_RAD = 0.9


def _viser() -> Any:
    try:
        import viser
    except ModuleNotFoundError as exc:
        raise ConfigError(
            "the viewer needs viser: install the view extra (pip install 'throwopt[view]')"
        ) from exc
    return viser


def _check_host(host: str) -> None:
    """Refuse a host this machine cannot serve on (viser would try a thousand ports on it and
    never start).

    Raises:
        ConfigError: the name does not resolve or no socket binds to it.
    """
    if not host:
        return  # every interface
    try:
        family, kind, _, _, address = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)[0]
        with socket.socket(family, kind) as probe:
            probe.bind((address[0], 0, *address[2:]))
    except OSError as exc:
        raise ConfigError(f"--host {host}: cannot serve the viewer there ({exc})") from exc


def look_at_wxyz(position_m: Sequence[float], target_m: Sequence[float]) -> np.ndarray:
    """The orientation (unit quaternion w, x, y, z) of a camera at ``position_m`` looking at
    ``target_m`` with z up, in viser's camera convention (the camera's z forward, x to the
    right of the image, y down it).

    Raises:
        ValueError: the two points coincide, or the view is straight up or down.
    """
    position = np.asarray(position_m, dtype=float)
    forward = np.asarray(target_m, dtype=float) - position
    norm = float(np.linalg.norm(forward))
    if norm < 1e-9:
        raise ValueError("the camera's position and target coincide")
    forward /= norm
    right = np.cross(forward, (0.0, 0.0, 1.0))
    if np.linalg.norm(right) < 1e-9:
        raise ValueError("the camera looks straight up or down")
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rotation = np.column_stack([right, down, forward])
    import pinocchio as pin

    quat = pin.Quaternion(rotation)
    return np.array([quat.w, quat.x, quat.y, quat.z])


def _mesh(shape: Shape) -> Any:
    """A trimesh of ``shape`` in its own frame (cylinders along z, as URDF's)."""
    import trimesh

    if shape.kind == "cylinder":
        return trimesh.creation.cylinder(radius=shape.size_m[0], height=shape.size_m[1])
    if shape.kind == "capsule":
        return trimesh.creation.capsule(radius=shape.size_m[0], height=shape.size_m[1])
    if shape.kind == "box":
        return trimesh.creation.box(extents=shape.size_m)
    if shape.kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=2, radius=shape.size_m[0])
    mesh = trimesh.load(shape.mesh_path, force="mesh")
    mesh.apply_scale(shape.size_m)
    return mesh


def _segments(points: np.ndarray) -> np.ndarray:
    """A polyline's finite consecutive pairs, (N, 2, 3)."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if p.shape[0] < 2:
        return np.zeros((0, 2, 3))
    pairs = np.stack([p[:-1], p[1:]], axis=1)
    return pairs[np.all(np.isfinite(pairs), axis=(1, 2))]


def _blend_rgb(alpha: np.ndarray) -> np.ndarray:
    a = np.clip(np.nan_to_num(np.asarray(alpha, dtype=float), nan=0.0), 0.0, 1.0)[:, None]
    return (1.0 - a) * np.array(MANUAL_RGB) + a * np.array(ASSIST_RGB)


class ArmViewer:
    """The viser server and the scene's handles; :meth:`show` draws a :class:`SceneFrame`.

    Args:
        model: The robot.
        host, port: Where the page is served (``http://host:port``).
        camera: The starting camera's position and target, base frame [m].

    Raises:
        ConfigError: viser is not installed, or the host or port cannot be had.
    """

    def __init__(
        self,
        model: RobotModel,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        camera: tuple[Sequence[float], Sequence[float]] = DEFAULT_CAMERA,
    ) -> None:
        viser = _viser()
        _check_host(host)
        logging.getLogger("websockets").setLevel(logging.CRITICAL)
        self.model = model
        self.geometry = ArmGeometry(model)
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # viser's banner: we say the URL
                self.server = viser.ViserServer(host=host, port=port, verbose=False)
        except OSError as exc:
            raise ConfigError(f"--port {port}: cannot serve the viewer there ({exc})") from exc
        # viser takes the next free port when this one is taken
        self.port = int(self.server.get_port())
        self.url = f"http://{host}:{self.port}"
        self._lock = threading.Lock()
        scene = self.server.scene
        # no environment map: a browser without a GPU (software WebGL) draws the first frame
        # in about a second instead of twenty
        scene.configure_environment_map(None)
        scene.configure_default_lights(True, cast_shadow=False)
        # light from below as well: a shape's underside keeps its colour
        scene.add_light_hemisphere(
            "/light/sky", sky_color=(255, 255, 255), ground_color=(200, 200, 200), intensity=1.2
        )
        scene.set_up_direction("+z")
        floor_z = -model.arm.shoulder_height_m
        scene.add_grid("/floor", width=6.0, height=6.0, cell_size=0.5, position=(1.5, 0.0, floor_z))
        self.camera = camera
        self.server.initial_camera.position = tuple(float(v) for v in camera[0])
        self.server.initial_camera.look_at = tuple(float(v) for v in camera[1])
        self._shapes: list[Any] = []
        ball_radius = model.arm.ball_radius_m
        ball_rgb = (242, 217, 26)
        for shape in self.geometry.shapes:
            if shape.is_ball:
                ball_radius, ball_rgb = shape.size_m[0], shape.colour_rgb
                self._shapes.append(None)
                continue
            mesh = _mesh(shape)
            self._shapes.append(
                scene.add_mesh_simple(
                    f"/arm/{shape.name}",
                    vertices=np.asarray(mesh.vertices, dtype=np.float32),
                    faces=np.asarray(mesh.faces, dtype=np.uint32),
                    color=shape.colour_rgb,
                    flat_shading=False,
                )
            )
        self._ball = scene.add_icosphere("/ball", radius=ball_radius, color=ball_rgb)
        nothing = np.zeros((1, 2, 3))
        self._trail = scene.add_line_segments(
            "/executed", nothing, colors=MANUAL_RGB, thickness=0.016, visible=False
        )
        self._plan = scene.add_line_segments(
            "/plan/path", nothing, colors=PLAN_RGB, thickness=0.007, visible=False
        )
        self._flight = scene.add_line_segments(
            "/plan/flight", nothing, colors=PLAN_RGB, thickness=0.006, visible=False
        )
        self._operator = scene.add_line_segments(
            "/operator/arm", nothing, colors=OPERATOR_RGB, thickness=0.03, visible=False
        )
        self._operator_joints = [
            scene.add_icosphere(
                f"/operator/{name}", radius=0.035, color=OPERATOR_RGB, visible=False
            )
            for name in ("shoulder", "elbow", "hand")
        ]
        self.status = self.server.gui.add_markdown("waiting for the first tick")
        #: the time the panel counts from (a session's first tick) [s]
        self.time_origin_s = 0.0

    @property
    def clients(self) -> dict[int, Any]:
        """The browsers connected (viser's client handles)."""
        return dict(self.server.get_clients())

    def show(self, frame: SceneFrame) -> None:
        """Draw ``frame``."""
        with self._lock, self.server.atomic():
            for handle, pose in zip(self._shapes, frame.placements, strict=True):
                if handle is None:
                    continue
                handle.position = pose[:3, 3]
                handle.wxyz = _wxyz(pose[:3, :3])
            self._ball.position = frame.ball_m
            trail = _segments(frame.trail_m)
            if trail.shape[0]:
                finite = np.all(np.isfinite(frame.trail_m), axis=1)
                pair_ok = finite[:-1] & finite[1:]
                rgb = _blend_rgb(frame.trail_alpha[1:][pair_ok]).astype(np.uint8)
                self._trail.points = trail.astype(np.float32)
                self._trail.colors = np.repeat(rgb[:, None, :], 2, axis=1)
            self._trail.visible = bool(trail.shape[0])
            plan = frame.plan
            path = _segments(plan.ball_m) if plan is not None else np.zeros((0, 2, 3))
            flight = _segments(plan.flight_m) if plan is not None else np.zeros((0, 2, 3))
            for handle, pairs in ((self._plan, path), (self._flight, flight)):
                if pairs.shape[0]:
                    handle.points = pairs.astype(np.float32)
                handle.visible = bool(pairs.shape[0])
            arm = _segments(frame.operator_m)
            if arm.shape[0]:
                self._operator.points = arm.astype(np.float32)
            self._operator.visible = bool(arm.shape[0])
            for handle, point in zip(self._operator_joints, frame.operator_m, strict=True):
                seen = bool(np.all(np.isfinite(point)))
                if seen:
                    handle.position = point
                handle.visible = seen
            alpha = f"{frame.alpha:.2f}" if math.isfinite(frame.alpha) else "-"
            self.status.content = (
                f"**t** {frame.t_s - self.time_origin_s:.2f} s &nbsp; "
                f"**mode** {frame.mode or '-'} &nbsp; "
                f"**alpha** {alpha}" + ("" if plan is None else f" &nbsp; **plan** {plan.status}")
            )

    def wait_for_browser(self, timeout_s: float) -> Any:
        """The first browser connected within ``timeout_s`` [s], or None."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            clients = self.clients
            if clients:
                return next(iter(clients.values()))
            time.sleep(0.05)
        return None

    def render(
        self,
        client: Any,
        *,
        width: int,
        height: int,
        camera: tuple[Sequence[float], Sequence[float]] | None = None,
        fov_rad: float = DEFAULT_FOV_RAD,
        timeout_s: float = 60.0,
    ) -> np.ndarray:
        """The scene as ``client``'s browser draws it from ``camera`` (default: the viewer's),
        (height, width, 3) uint8 RGB (the 3D canvas, without the side panel)."""
        position, target = camera or self.camera
        image = client.get_render(
            height,
            width,
            position=np.asarray(position, dtype=float),
            wxyz=look_at_wxyz(position, target),
            fov=fov_rad,
            transport_format="png",
            timeout=timeout_s,
        )
        image = np.asarray(image, dtype=float)
        if image.ndim == 3 and image.shape[2] == 4:  # the canvas is transparent: on white
            alpha = image[:, :, 3:] / 255.0
            image = image[:, :, :3] * alpha + 255.0 * (1.0 - alpha)
        return np.clip(np.rint(image), 0, 255).astype(np.uint8)

    def close(self) -> None:
        with contextlib.redirect_stdout(io.StringIO()):
            self.server.stop()


def _wxyz(rotation: np.ndarray) -> np.ndarray:
    import pinocchio as pin

    quat = pin.Quaternion(np.asarray(rotation, dtype=float))
    return np.array([quat.w, quat.x, quat.y, quat.z])


def play_track(
    viewer: ArmViewer,
    track: SceneTrack,
    *,
    stop: threading.Event,
    speed: float = 1.0,
    start_s: float | None = None,
    is_playing: bool = True,
    rate_hz: float = 30.0,
    on_frame: Callable[[SceneFrame], None] | None = None,
) -> None:
    """Play ``track`` in ``viewer`` until ``stop``: a time slider (scrub), play / pause and the
    speed in the side panel; playback loops at the end."""
    gui = viewer.server.gui
    t0, t1 = float(track.t_s[0]), float(track.t_s[-1])
    viewer.time_origin_s = t0
    first = t0 if start_s is None else min(max(float(start_s), t0), t1)
    step = max(round((t1 - t0) / 2000.0, 3), 0.001)
    # the slider counts seconds into the session
    slider = gui.add_slider(
        "time [s]", min=0.0, max=max(t1 - t0, step), step=step, initial_value=first - t0
    )
    playing = gui.add_checkbox("play", initial_value=is_playing)
    rate = gui.add_number("speed", initial_value=float(speed), min=0.05, max=4.0, step=0.05)
    shown = [math.nan]

    def draw(t_s: float) -> None:
        frame = track.frame_at(viewer.geometry, t_s)
        viewer.show(frame)
        shown[0] = t_s
        if on_frame is not None:
            on_frame(frame)

    draw(first)
    period = 1.0 / rate_hz
    last = time.monotonic()
    while not stop.wait(period):
        now = time.monotonic()
        t = t0 + float(slider.value)
        if playing.value:
            t += (now - last) * float(rate.value)
            if t > t1:
                t = t0
            slider.value = t - t0
        last = now
        if t != shown[0]:
            draw(t)


def follow_live(
    viewer: ArmViewer,
    source: Any,
    *,
    stop: threading.Event,
    rate_hz: float = 30.0,
    duration_s: float | None = None,
) -> int:
    """Draw ``source``'s (a :class:`~throwopt.services.viewsource.LiveTrack`) latest tick
    ``rate_hz`` times a second until ``stop`` or ``duration_s``; the frames drawn."""
    drawn = 0
    start = time.monotonic()
    last_t = math.nan
    while not stop.wait(1.0 / rate_hz):
        if duration_s is not None and time.monotonic() - start >= duration_s:
            break
        track = source.snapshot(last_s=DEFAULT_TRAIL_S)
        if track is None or not np.all(np.isfinite(track.q_rad[-1])):
            continue  # nothing heard yet, or no joint position yet to draw the arm at
        if drawn == 0:
            viewer.time_origin_s = float(track.t_s[0])
        t = float(track.t_s[-1])
        if t == last_t:
            continue
        viewer.show(track.frame_at(viewer.geometry, t))
        last_t = t
        drawn += 1
    return drawn
