"""The viewer's scene maths (:mod:`throwopt.sim.scene`) against an independent forward
kinematics of the URDF, a recorded session read back into the track it draws
(:mod:`throwopt.services.viewsource`), the live track over loopback Zenoh, the plan path the
teleop client publishes, the report's image sequence and ``throwopt view``'s bad input."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from service_doubles import endpoint, poll, session

from throwopt.cli import main
from throwopt.net.planclient import PlanReplyInfo
from throwopt.net.transport import mocap_key, telemetry_key
from throwopt.net.wire import Telemetry, encode_arm_frame, encode_telemetry
from throwopt.operator.recording import ArmFrame, Recording
from throwopt.planner.result import Frames, Plan, PlanStatus, Release
from throwopt.robot.config import GRAVITY_MPS2
from throwopt.robot.model import RobotModel, load_model
from throwopt.services.session import SessionRecorder
from throwopt.services.telemetry import ReportingPlanner, TelemetryPublisher, plan_path
from throwopt.services.viewsource import LiveTrack, planned_path, read_session_track
from throwopt.sim.scene import (
    ArmGeometry,
    PlannedPath,
    SceneTrack,
    ballistic_flight,
    chain_points,
    executed_plan,
    frame_path,
)
from throwopt.sim.sceneplot import plot_throw_frames
from throwopt.teleop.source import RecordingSource

#: Zenoh ports of these tests (the viewer's range, 7940-7959).
LIVE_PORT = 7953
VIEWER_PORT = 7957


@pytest.fixture(scope="module")
def arm() -> RobotModel:
    return load_model()


@pytest.fixture(scope="module")
def geometry(arm: RobotModel) -> ArmGeometry:
    return ArmGeometry(arm)


# ---------------------------------------------------------------- independent URDF kinematics
def _transform(xyz: str | None, rpy: str | None) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = Rotation.from_euler(
        "xyz", [float(v) for v in (rpy or "0 0 0").split()]
    ).as_matrix()
    out[:3, 3] = [float(v) for v in (xyz or "0 0 0").split()]
    return out


def _origin(element: ET.Element) -> np.ndarray:
    origin = element.find("origin")
    return np.eye(4) if origin is None else _transform(origin.get("xyz"), origin.get("rpy"))


def urdf_link_poses(model: RobotModel, q_rad: np.ndarray) -> dict[str, np.ndarray]:
    """Each link's pose in the base frame, composed from the URDF's joints by hand (the
    joint's origin, then its rotation about its axis: URDF's own definition)."""
    root = ET.parse(model.urdf_path).getroot()
    joints = {j.find("child").get("link"): j for j in root.findall("joint")}
    index = {name: i for i, name in enumerate(model.joint_names)}
    poses: dict[str, np.ndarray] = {}

    def pose(link: str) -> np.ndarray:
        if link in poses:
            return poses[link]
        joint = joints.get(link)
        if joint is None:
            poses[link] = np.eye(4)
            return poses[link]
        local = _origin(joint)
        if joint.get("type") in ("revolute", "continuous"):
            axis = np.array([float(v) for v in joint.find("axis").get("xyz").split()])
            turn = np.eye(4)
            turn[:3, :3] = Rotation.from_rotvec(axis * q_rad[index[joint.get("name")]]).as_matrix()
            local = local @ turn
        poses[link] = pose(joint.find("parent").get("link")) @ local
        return poses[link]

    for link in root.findall("link"):
        pose(link.get("name"))
    return poses


def _random_q(model: RobotModel, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(model.min_q_rad, model.max_q_rad)


def test_the_drawn_arm_is_the_urdfs_kinematics(arm, geometry) -> None:
    """Every drawn shape sits where the URDF puts its visual, and the chain's elbow, fingertip
    and ball where the URDF puts those links, at random joint positions."""
    root = ET.parse(arm.urdf_path).getroot()
    visuals = []  # (link, the visual's origin), in Pinocchio's naming order <link>_<i>
    for link in root.findall("link"):
        for i, visual in enumerate(link.findall("visual")):
            visuals.append((f"{link.get('name')}_{i}", link.get("name"), _origin(visual)))
    by_name = {name: (link, origin) for name, link, origin in visuals}
    assert {s.name for s in geometry.shapes} == set(by_name)
    rng = np.random.default_rng(22)
    for _ in range(5):
        q = _random_q(arm, rng)
        links = urdf_link_poses(arm, q)
        for shape, placed in zip(geometry.shapes, geometry.placements(q), strict=True):
            link, origin = by_name[shape.name]
            np.testing.assert_allclose(placed, links[link] @ origin, atol=1e-9, err_msg=shape.name)
        chain = chain_points(arm, q)
        np.testing.assert_allclose(chain[0], 0.0, atol=1e-12)
        np.testing.assert_allclose(chain[4], links["forearm"][:3, 3], atol=1e-9)  # the elbow
        np.testing.assert_allclose(chain[-2], links["fingertip"][:3, 3], atol=1e-9)
        np.testing.assert_allclose(chain[-1], links["ball"][:3, 3], atol=1e-9)


def test_the_shapes_carry_the_urdfs_sizes_and_colours(geometry) -> None:
    shapes = {s.name: s for s in geometry.shapes}
    assert shapes["upper_arm_0"].kind == "cylinder"
    assert shapes["upper_arm_0"].size_m == pytest.approx((0.02, 0.3375))
    assert shapes["forearm_1"].kind == "box"
    assert shapes["forearm_1"].size_m == pytest.approx((0.02, 0.12, 0.10))
    assert shapes["upper_arm_0"].colour_rgb == (38, 38, 38)  # carbon, rgba 0.15
    ball = [s for s in geometry.shapes if s.is_ball]
    assert [s.name for s in ball] == ["ball_0"] and ball[0].size_m == pytest.approx((0.034,))


def test_a_frame_path_is_the_kinematics_row_by_row(arm) -> None:
    rng = np.random.default_rng(5)
    rows = np.array([_random_q(arm, rng) for _ in range(6)])
    rows[3, 1] = math.nan  # a tick without a command
    path = frame_path(arm, rows)
    for k, q in enumerate(rows):
        if k == 3:
            assert np.all(np.isnan(path[k]))
        else:
            np.testing.assert_allclose(path[k], urdf_link_poses(arm, q)["ball"][:3, 3], atol=1e-9)
    tips = frame_path(arm, rows[:2], arm.fingertip_frame_id)
    np.testing.assert_allclose(
        tips[1], urdf_link_poses(arm, rows[1])["fingertip"][:3, 3], atol=1e-9
    )


def test_a_ballistic_flight_falls_with_gravity_to_the_floor() -> None:
    p0, v0 = np.array([0.2, 0.0, -0.3]), np.array([4.0, 1.0, 3.0])
    flight = ballistic_flight(p0, v0, floor_z_m=-1.2, step_s=0.01)
    np.testing.assert_allclose(flight[0], p0)
    assert flight[-1, 2] == pytest.approx(-1.2, abs=1e-9)
    # constant velocity across, constant acceleration -g down: second differences
    second = np.diff(flight[:-1], n=2, axis=0) / 0.01**2
    np.testing.assert_allclose(second[:, :2], 0.0, atol=1e-8)
    np.testing.assert_allclose(second[:, 2], -GRAVITY_MPS2, rtol=1e-9)
    np.testing.assert_allclose(
        (flight[1] - flight[0]) / 0.01, v0 + np.array([0.0, 0.0, -GRAVITY_MPS2 * 0.005])
    )
    # the time to the floor solves z0 + vz t - g t^2 / 2 = floor
    t_floor = (3.0 + math.sqrt(9.0 + 2 * GRAVITY_MPS2 * 0.9)) / GRAVITY_MPS2
    assert flight[-1, 0] == pytest.approx(0.2 + 4.0 * t_floor)
    assert ballistic_flight(p0, v0, floor_z_m=0.0).shape == (0, 3)  # starts below the floor


def _track(arm: RobotModel, **extra) -> tuple[SceneTrack, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(9)
    t = 0.01 * np.arange(50)
    q_cmd = np.array([_random_q(arm, rng) for _ in t])
    measured = q_cmd + 0.01
    measured[10] = math.nan  # no reply that tick
    track = SceneTrack.build(
        arm, t, q_cmd, measured_q_rad=measured, alpha=np.linspace(0, 1, t.size), **extra
    )
    return track, q_cmd, measured


def test_the_track_executes_the_measurement_where_there_is_one(arm, geometry) -> None:
    operator = Recording.from_frames(
        [ArmFrame(0.1 * k, (0, 0, 0), (0, 0, -0.3), (0.1 * k, 0, -0.5)) for k in range(5)]
    )
    track, q_cmd, measured = _track(arm, operator=operator, operator_clock_offset_s=0.05)
    np.testing.assert_array_equal(track.q_rad[11:], measured[11:])
    np.testing.assert_array_equal(track.q_rad[10], q_cmd[10])
    np.testing.assert_allclose(track.ball_m[20], arm.frame_position(measured[20]), atol=1e-12)
    frame = track.frame_at(geometry, 0.255)
    assert frame.index == 25 and frame.alpha == pytest.approx(25 / 49)
    assert frame.trail_m.shape == (26, 3)  # the whole run so far: shorter than the trail
    np.testing.assert_allclose(frame.trail_m, track.ball_m[:26])
    np.testing.assert_allclose(frame.placements, geometry.placements(measured[25]))
    # the mocap frame of t = 0.2 (0.15 + 0.05 on the ticks' clock), beside the arm
    np.testing.assert_allclose(frame.operator_m[2], [0.2, 0.8, -0.5])
    assert np.all(np.isnan(track.operator_at(0.01)))  # before the first frame
    assert track.frame_at(geometry, -1.0).index == 0
    with pytest.raises(ValueError, match="increasing"):
        SceneTrack.build(arm, [0.0, 0.0], np.zeros((2, 4)))


def _plan(arm: RobotModel) -> Plan:
    rng = np.random.default_rng(3)
    q = np.array([_random_q(arm, rng) for _ in range(8)])
    k = q.shape[0]
    frames = Frames(
        0.01, 0.01 * np.arange(k), q, np.zeros_like(q), np.zeros_like(q), np.ones(4), np.ones(4), 5
    )
    release = Release(0.05, q[5], np.zeros(4), arm.frame_position(q[5]), np.array([5.0, 0.5, 2.0]))
    return Plan(
        PlanStatus.OK, "", 3.0, None, arm.joint_names, "", "ball", frames=frames, release=release
    )


def test_a_plans_path_is_its_frames_ball_path_and_its_flight(arm) -> None:
    plan = _plan(arm)
    message = json.loads(json.dumps(plan_path(plan)))
    drawn = planned_path(arm, message, 1.5)
    np.testing.assert_allclose(drawn.ball_m, frame_path(arm, plan.frames.q_rad), atol=1e-5)
    assert drawn.release_index == 5 and drawn.shown_from_s == 1.5 and drawn.status == "ok"
    np.testing.assert_allclose(drawn.flight_m[0], plan.release.ball_position_m)
    assert drawn.flight_m[-1, 2] == pytest.approx(-arm.arm.shoulder_height_m)
    failed = Plan(PlanStatus.TIMEOUT, "late", 9.0, None, arm.joint_names, "", "ball")
    assert plan_path(failed) is None
    with pytest.raises(ValueError, match="q_rad"):
        planned_path(arm, {**message, "q_rad": [[0.0, 1.0]]}, 0.0)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, arm):
    """A session written by the recorder itself: ticks, a plan query with its path, mocap."""
    folder = tmp_path_factory.mktemp("view") / "session"
    recorder = SessionRecorder(folder, argv=["teleop"])
    frames = [ArmFrame(5.0 + 0.01 * k, (0, 0, 0), (0, 0, -0.3), (0, 0, -0.6)) for k in range(40)]
    source = recorder.tap(RecordingSource(Recording.from_frames(frames), start_s=100.0))
    rng = np.random.default_rng(11)
    q_cmd = np.array([_random_q(arm, rng) for _ in range(30)])
    measured = q_cmd - 0.02
    plan = _plan(arm)
    for k in range(30):
        t = 100.0 + 0.01 * k
        source.poll(t)
        sample = Telemetry("c", t, 0.5, tuple(q_cmd[k]), "manual", (), ())
        recorder.tick(sample, None if k == 7 else measured[k])
        if k == 12:
            recorder.query({"status": "ok", "path": plan_path(plan)})
    recorder.close()
    return folder, q_cmd, measured, plan


def test_a_recorded_session_is_drawn_as_recorded(arm, recorded) -> None:
    folder, q_cmd, measured, plan = recorded
    track = read_session_track(folder, arm)
    np.testing.assert_allclose(track.t_s, 100.0 + 0.01 * np.arange(30), atol=1e-9)
    np.testing.assert_array_equal(np.delete(track.q_rad, 7, axis=0), np.delete(measured, 7, axis=0))
    np.testing.assert_array_equal(track.q_rad[7], q_cmd[7])  # no reply: the command
    np.testing.assert_allclose(track.ball_m, frame_path(arm, track.q_rad), atol=1e-12)
    np.testing.assert_array_equal(track.alpha, 0.5)
    (drawn,) = track.plans
    assert 100.12 - 1e-9 <= drawn.shown_from_s <= 100.13 + 1e-9  # written after tick 12
    np.testing.assert_allclose(drawn.ball_m, frame_path(arm, plan.frames.q_rad), atol=1e-5)
    # the mocap frames on the ticks' clock: frame k arrived at 100 + 0.01 k
    summary = json.loads((folder / "session.json").read_text())
    assert summary["mocap_arrival_offset_s"] == pytest.approx(95.0)
    np.testing.assert_allclose(track.operator_t_s[:30], 100.0 + 0.01 * np.arange(30), atol=1e-6)


class _AnsweringPlanner:
    """The Zenoh planner's interface, answering every query with one plan."""

    def __init__(self, plan: Plan) -> None:
        self.answer = plan

    def plan_with_info(self, request, *, timeout_s):
        return self.answer, PlanReplyInfo(2.0, "planner-x", False, True)


class _Recorder:
    def __init__(self) -> None:
        self.queries: list[dict] = []

    def query(self, payload: dict) -> None:
        self.queries.append(payload)


def test_live_track_draws_what_the_client_publishes(arm) -> None:
    publisher_session = session(listen=[endpoint(LIVE_PORT)])
    viewer_session = session(connect=[endpoint(LIVE_PORT)])
    live = LiveTrack(viewer_session, arm, client="live-c")
    publisher = TelemetryPublisher(publisher_session, "live-c")
    try:
        telemetry = publisher_session.declare_publisher(telemetry_key("live-c"))
        other = publisher_session.declare_publisher(telemetry_key("someone-else"))
        mocap = publisher_session.declare_publisher(mocap_key("op"))
        rng = np.random.default_rng(4)
        sent = [tuple(_random_q(arm, rng)) for _ in range(20)]

        def heard() -> bool:
            track = live.snapshot()
            return track is not None and track.t_s.size >= 1

        telemetry.put(encode_telemetry(Telemetry("live-c", 0.0, 0.0, sent[0], "manual")))
        assert poll(heard, timeout_s=10.0), "no telemetry heard"
        for k, q in enumerate(sent[1:], start=1):
            telemetry.put(encode_telemetry(Telemetry("live-c", 0.01 * k, 1.0, q, "auto")))
            other.put(encode_telemetry(Telemetry("someone-else", 0.01 * k, 0.0, (0.0,) * 4, "x")))
        assert poll(lambda: live.snapshot().t_s.size == 20, timeout_s=10.0), live.snapshot()
        frame = ArmFrame(1.0, (0, 0, 0), (0.1, 0, -0.3), (0.3, 0, -0.4))
        mocap.put(encode_arm_frame(frame, operator="op"))
        # the client's planner port: the reply's path goes out to the viewer (and a recorder)
        reporting = ReportingPlanner(_AnsweringPlanner(_plan(arm)), publisher)
        assert poll(lambda: publisher.has_plan_viewer, timeout_s=10.0)
        recorder = _Recorder()
        publisher.recorder = recorder
        reporting(None, 0.01)
        assert recorder.queries[0]["path"] == plan_path(_plan(arm))

        def complete() -> SceneTrack | None:
            track = live.snapshot()
            done = track is not None and track.t_s.size == 20 and track.plans
            return track if done and track.operator_t_s.size else None

        track = poll(complete, timeout_s=10.0)
        assert track is not None, live.snapshot()
        np.testing.assert_allclose(track.q_rad, np.array(sent))
        assert track.mode[-1] == "auto" and track.alpha[-1] == 1.0
        np.testing.assert_allclose(track.operator_at(1.0)[2], [0.3, 0.8, -0.4])
        assert track.plans[0].shown_from_s == pytest.approx(0.19)
        recent = live.snapshot(last_s=0.05)  # what a frame draws: the last 50 ms
        np.testing.assert_allclose(recent.t_s, 0.01 * np.arange(14, 20))
        np.testing.assert_allclose(recent.ball_m, track.ball_m[14:])
        assert recent.operator_t_s.size == 1 and len(recent.plans) == 1
        assert live.rejected == 0
        for p in (telemetry, other, mocap):
            p.undeclare()
    finally:
        publisher.close()
        live.close()
        viewer_session.close()
        publisher_session.close()


def test_the_image_sequence_shows_the_arm_and_the_ball(arm, tmp_path) -> None:
    t = 0.01 * np.arange(60)
    q = np.zeros((60, 4))
    q[:, 0] = np.linspace(0.0, 2.0, 60)  # the arm swings forward and up
    q_auto = q.copy()
    phase = ["manual"] * 30 + ["auto"] * 30
    plan = executed_plan(arm, t, q_auto, phase)
    assert isinstance(plan, PlannedPath) and plan.shown_from_s == pytest.approx(0.3)
    np.testing.assert_allclose(plan.ball_m, frame_path(arm, q[30:]))
    track = SceneTrack.build(
        arm, t, q, alpha=np.r_[np.zeros(30), np.ones(30)], mode=phase, plans=[plan]
    )
    out = plot_throw_frames(arm, track, [0.1, 0.3, 0.5], tmp_path / "throw.png")
    from matplotlib import image

    picture = image.imread(out)[:, :, :3]
    yellow = (picture[:, :, 0] > 0.85) & (picture[:, :, 1] > 0.75) & (picture[:, :, 2] < 0.3)
    dark = np.all(picture < 0.25, axis=2)
    green = (picture[:, :, 1] > 0.5) & (picture[:, :, 0] < 0.35) & (picture[:, :, 2] < 0.35)
    width = picture.shape[1]
    for panel in range(3):  # the ball and the arm in every panel
        columns = slice(panel * width // 3, (panel + 1) * width // 3)
        assert yellow[:, columns].sum() > 20, panel
        assert dark[:, columns].sum() > 100, panel
    assert green[:, : width // 3].sum() < green[:, 2 * width // 3 :].sum()  # the plan, once shown


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["view"], "give a recorded session DIR"),
        (["view", "/no/such/session"], "no such folder"),
        (["view", "--connect", "tcp/127.0.0.1:7954", "--operator-offset-m", "1,2"], "X,Y,Z"),
    ],
)
def test_view_bad_input_is_one_line(argv, message, capsys) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_view_of_a_folder_without_a_session_is_one_line(tmp_path, capsys) -> None:
    assert main(["view", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no recorded session" in err[0], err


def test_without_viser_the_viewer_says_how_to_install_it(recorded, monkeypatch, capsys) -> None:
    monkeypatch.setitem(__import__("sys").modules, "viser", None)  # as on a machine without it
    folder = recorded[0]
    assert main(["view", str(folder), "--port", str(VIEWER_PORT)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'throwopt[view]'" in err[0], err


def test_a_session_plays_and_a_live_track_is_followed(arm, recorded) -> None:
    """The page's playback: frames drawn in time order inside the session, looping; a live
    source's latest tick drawn (viser's server, no browser)."""
    import threading

    pytest.importorskip("viser", reason="the viewer needs viser: pip install 'throwopt[view]'")
    from throwopt.services.viewer import ArmViewer, follow_live, play_track

    track = read_session_track(recorded[0], arm)
    viewer = ArmViewer(arm, port=VIEWER_PORT)
    try:
        stop = threading.Event()
        shown: list[float] = []

        def seen(frame) -> None:
            shown.append(frame.t_s)
            if len(shown) >= 6:
                stop.set()

        player = threading.Thread(
            target=play_track, args=(viewer, track), kwargs={"stop": stop, "on_frame": seen}
        )
        player.start()
        player.join(timeout=20.0)
        assert not player.is_alive() and len(shown) >= 6
        assert shown[0] == track.t_s[0]
        assert all(track.t_s[0] <= t <= track.t_s[-1] for t in shown)
        assert "**alpha** 0.50" in viewer.status.content
        assert viewer.status.content.startswith("**t** ")

        class Source:
            def snapshot(self, *, last_s=None):
                return track

        drawn = follow_live(viewer, Source(), stop=threading.Event(), duration_s=0.3)
        assert drawn == 1  # one tick heard: drawn once, not again
        assert viewer.status.content.startswith(f"**t** {track.duration_s:.2f} s")
    finally:
        viewer.close()


def test_view_serves_a_session_until_sigterm(recorded) -> None:
    """``throwopt view DIR`` serves until SIGTERM (or Ctrl-C), then ends with status 0."""
    import signal
    import subprocess
    import sys

    pytest.importorskip("viser", reason="the viewer needs viser: pip install 'throwopt[view]'")
    argv = [sys.executable, "-m", "throwopt.cli", "view", str(recorded[0]), "--port", "7958"]
    process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert process.stdout is not None
        line = process.stdout.readline()  # said once it serves
        assert line.startswith("throwopt view: open http://127.0.0.1:"), line
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=30.0) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=10.0)
    assert "Traceback" not in process.stderr.read()


def test_a_missing_chromium_is_one_line(monkeypatch) -> None:
    from throwopt.errors import ConfigError
    from throwopt.services.browser import HeadlessBrowser

    monkeypatch.setenv("THROWOPT_CHROMIUM", "/no/such/chromium")
    with pytest.raises(ConfigError, match="no Chromium found"):
        HeadlessBrowser("http://127.0.0.1:1/")


def _session_of(folder, arm: RobotModel, q_cmd, measured, query=None):
    """A session written by the recorder: one tick per row of ``q_cmd``, then ``query``."""
    recorder = SessionRecorder(folder, argv=["teleop"])
    for k, (q, m) in enumerate(zip(q_cmd, measured, strict=True)):
        recorder.tick(Telemetry("c", 0.01 * k, 0.0, tuple(q), "manual", (), ()), m)
    if query is not None:
        recorder.query(query)
    recorder.close()
    return folder


def test_a_session_without_a_joint_position_is_one_line(arm, tmp_path, capsys) -> None:
    nan = (math.nan,) * arm.nq
    folder = _session_of(tmp_path / "s", arm, [nan] * 3, [None] * 3)
    assert main(["view", str(folder), "--screenshot", str(tmp_path / "shot.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no tick holds a joint position" in err[0], err
    assert not (tmp_path / "shot.png").exists()


def test_a_plan_path_that_is_not_one_is_left_out(arm, tmp_path) -> None:
    q = [tuple(np.full(arm.nq, 0.1))] * 3
    bad = plan_path(_plan(arm))
    bad["release_ball_position_m"] = {"x": 1.0}  # not a vector: numpy says TypeError
    folder = _session_of(tmp_path / "s", arm, q, [None] * 3, {"status": "ok", "path": bad})
    track = read_session_track(folder, arm)
    assert track.plans == () and track.t_s.size == 3


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--screenshot", "shot.jpeg"], "--screenshot shot.jpeg: give a .png file"),
        (["--host", "192.0.2.1", "--duration", "1"], "--host 192.0.2.1: cannot serve the viewer"),
    ],
)
def test_view_refuses_what_it_cannot_do_in_one_line(recorded, extra, message, capsys) -> None:
    pytest.importorskip("viser", reason="the viewer needs viser: pip install 'throwopt[view]'")
    assert main(["view", str(recorded[0]), "--port", str(VIEWER_PORT), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
