"""The viewer's page in a real headless Chromium: the arm, the ball and the operator are drawn
where Pinocchio's kinematics put them (the browser's render, projected back through the same
pinhole camera), and ``throwopt view DIR --screenshot`` writes a picture of the arm.

Skipped when no Chromium is found (:func:`throwopt.services.browser.find_chromium`) or viser
(the ``view`` extra) is not installed: CI's fresh machine has only what pip installs.
"""

from __future__ import annotations

import numpy as np
import pytest

from throwopt.cli import main
from throwopt.robot.model import RobotModel, load_model
from throwopt.services.browser import find_chromium
from throwopt.sim.scene import DEFAULT_OPERATOR_OFFSET_M, chain_points

pytest.importorskip("viser", reason="the viewer needs viser: pip install 'throwopt[view]'")
if find_chromium() is None:
    pytest.skip(
        "no Chromium on this machine (chromium, chromium-browser, google-chrome or "
        "$THROWOPT_CHROMIUM): the viewer's page cannot be rendered",
        allow_module_level=True,
    )

from throwopt.services.viewer import DEFAULT_CAMERA, DEFAULT_FOV_RAD, look_at_wxyz

#: The viewer's port in these tests (the viewer's range, 7940-7959).
CLI_PORT = 7956
WIDTH, HEIGHT = 480, 360
#: The arm raised forward, turned and bent: its links and the ball apart in the picture.
POSE_Q_RAD = np.array([1.5, 0.2, -0.5, 1.5])


def project(point_m: np.ndarray) -> np.ndarray:
    """Pixel (column, row) of a base-frame point in the render: a pinhole camera of vertical
    field of view DEFAULT_FOV_RAD at DEFAULT_CAMERA, in viser's convention (z forward, x
    right, y down)."""
    position = np.asarray(DEFAULT_CAMERA[0], dtype=float)
    w, x, y, z = look_at_wxyz(*DEFAULT_CAMERA)
    rotation = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    camera = rotation.T @ (np.asarray(point_m, dtype=float) - position)
    assert camera[2] > 0.0, "behind the camera"
    focal = 0.5 * HEIGHT / np.tan(0.5 * DEFAULT_FOV_RAD)
    return np.array(
        [WIDTH / 2 + focal * camera[0] / camera[2], HEIGHT / 2 + focal * camera[1] / camera[2]]
    )


@pytest.fixture(scope="module")
def arm() -> RobotModel:
    return load_model()


@pytest.fixture(scope="module")
def shot(arm, tmp_path_factory):
    """``throwopt view DIR --screenshot PNG`` of a recorded session in which the arm holds
    POSE_Q_RAD and the operator stands beside it: the user's command, headless Chromium's
    render of the page."""
    from matplotlib import image

    from throwopt.net.wire import Telemetry
    from throwopt.operator.recording import ArmFrame, Recording
    from throwopt.services.session import SessionRecorder
    from throwopt.teleop.source import RecordingSource

    folder = tmp_path_factory.mktemp("view") / "session"
    recorder = SessionRecorder(folder)
    frames = [ArmFrame(0.01 * k, (0, 0, 0), (0.05, 0, -0.3), (0.3, 0, -0.35)) for k in range(5)]
    source = recorder.tap(RecordingSource(Recording.from_frames(frames), start_s=0.0))
    for k in range(5):
        source.poll(0.01 * k)
        recorder.tick(Telemetry("c", 0.01 * k, 0.0, tuple(POSE_Q_RAD), "manual"), POSE_Q_RAD)
    recorder.close()
    out = folder.parent / "shot.png"
    argv = ["view", str(folder), "--port", str(CLI_PORT), "--screenshot", str(out)]
    argv += ["--size", f"{WIDTH}x{HEIGHT}", "--at", "0.04"]
    code = main(argv)
    picture = (255 * image.imread(out)[:, :, :3]).round().astype(int)
    operator_elbow = np.array([0.05, 0.0, -0.3]) + DEFAULT_OPERATOR_OFFSET_M
    return code, picture, operator_elbow


def _near(mask: np.ndarray, pixel: np.ndarray, radius: int) -> int:
    column, row = np.rint(pixel).astype(int)
    window = mask[
        max(row - radius, 0) : row + radius + 1, max(column - radius, 0) : column + radius + 1
    ]
    return int(window.sum())


def test_the_screenshot_command_writes_the_page(shot, capsys) -> None:
    code, picture, _ = shot
    assert code == 0
    assert picture.shape == (HEIGHT, WIDTH, 3)
    assert np.all(picture[:8, :8] > 240)  # the page's white background, not a blank black


def test_the_page_draws_the_ball_where_the_kinematics_put_it(arm, shot) -> None:
    _, picture, _ = shot
    r, g, b = picture[:, :, 0], picture[:, :, 1], picture[:, :, 2]
    yellow = (r > 150) & (g > 130) & (b < 90) & (r - b > 90)
    assert yellow.sum() > 10, "no yellow ball in the render"
    rows, columns = np.nonzero(yellow)
    centroid = np.array([columns.mean(), rows.mean()])
    expected = project(arm.frame_position(POSE_Q_RAD))
    assert np.linalg.norm(centroid - expected) < 3.0, (centroid, expected)
    assert _near(yellow, expected, 1) >= 1  # the ball's centre is drawn yellow


def test_the_page_draws_the_arm_along_its_links(arm, shot) -> None:
    _, picture, _ = shot
    dark = np.all(picture < 90, axis=2)  # the carbon tubes (rgb 38), shaded
    chain = chain_points(arm, POSE_Q_RAD)
    shoulder, elbow, fingertip = chain[0], chain[4], chain[-2]
    for name, point in (
        ("upper arm", 0.5 * (shoulder + elbow)),
        ("forearm", 0.5 * (elbow + fingertip)),
    ):
        assert _near(dark, project(point), 2) >= 3, name
    # the arm is not everywhere: away from it the page is its background
    assert dark.mean() < 0.03
    assert _near(dark, project(np.array([0.0, 0.0, -0.6])), 3) == 0  # where it hangs: not


def test_the_page_draws_the_operator_beside_the_arm(shot) -> None:
    _, picture, operator_elbow = shot
    r, b = picture[:, :, 0], picture[:, :, 2]
    blue = (b > 120) & (b - r > 60)
    assert _near(blue, project(operator_elbow), 3) >= 3
    assert _near(blue, project(operator_elbow - DEFAULT_OPERATOR_OFFSET_M), 3) == 0
