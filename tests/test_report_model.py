"""The report draws the arm the experiment ran: ``throwopt evaluate --robot FILE --out DIR``
gives the file's model to ``write_report``, whose ``throw.png`` shows that arm (each panel's
fingertip is the fingertip of that model's forward kinematics at a measured pose of the throw,
and not the agile arm's)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import matplotlib.figure
import numpy as np
import pinocchio as pin
import pytest
from plan_double import DoubleExperiment

from throwopt.cli import main
from throwopt.robot.config import DEFAULT_URDF
from throwopt.robot.model import RobotModel, load_model
from throwopt.robot.robotfile import default_robot_file, robot_file_text

pytestmark = [pytest.mark.timeout(120)]

#: The upper arm, 0.3375 m in the agile arm's URDF, made this long [m].
LONG_UPPER_ARM_M = 0.40


def _long_arm_file(folder: Path) -> Path:
    """The default robot file on a copy of the URDF with a longer upper arm."""
    text = DEFAULT_URDF.read_text()
    elbow_origin = '<origin xyz="0 0 -0.3375" rpy="0 0 0"/>'
    assert text.count(elbow_origin) == 1
    urdf = folder / "long_arm.urdf"
    urdf.write_text(
        text.replace(elbow_origin, f'<origin xyz="0 0 -{LONG_UPPER_ARM_M}" rpy="0 0 0"/>')
    )
    robot = dataclasses.replace(default_robot_file(), urdf_path=urdf)
    path = folder / "long_arm.toml"
    path.write_text(robot_file_text(robot, folder=folder))
    return path


def _fingertips(model: RobotModel, q_rows: np.ndarray) -> np.ndarray:
    """The fingertip frame's position at each finite row of ``q_rows`` [m], Pinocchio's FK."""
    data = model.pin_model.createData()
    rows = [q for q in np.asarray(q_rows, dtype=float) if np.all(np.isfinite(q))]
    out = []
    for q in rows:
        pin.framesForwardKinematics(model.pin_model, data, q)
        out.append(np.array(data.oMf[model.fingertip_frame_id].translation))
    return np.array(out)


def test_evaluate_draws_the_robot_files_arm(
    tmp_path: Path, double_experiment: DoubleExperiment, monkeypatch: pytest.MonkeyPatch
) -> None:
    import throwopt.experiment.evaluate as evaluate

    ran: dict[str, Any] = {}

    def run_experiment(trials: Any, **options: Any) -> Any:  # the experiment: already run
        ran.update(options)
        return double_experiment.experiment

    drawn: dict[str, matplotlib.figure.Figure] = {}
    savefig = matplotlib.figure.Figure.savefig

    def keep(fig: matplotlib.figure.Figure, fname: Any, *args: Any, **kwargs: Any) -> None:
        drawn[Path(fname).name] = fig
        savefig(fig, fname, *args, **kwargs)

    monkeypatch.setattr(evaluate, "run_experiment", run_experiment)
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", keep)
    path = _long_arm_file(tmp_path)
    out = tmp_path / "report"
    argv = ["evaluate", "--trials", "1", "--recorded", "0", "--robot", str(path), "--out", str(out)]
    assert main(argv) == 0
    assert (out / "throw.png").is_file()
    long_arm, agile = ran["model"], load_model()
    assert Path(long_arm.urdf_path).name == "long_arm.urdf"
    # the throw the figure shows: the first accepted plan's assisted run
    shown = next(
        r
        for r in double_experiment.experiment.results
        if r.assist is not None and r.assist.plan_outcome == "accepted"
    )
    poses = shown.assist.q_measured_rad
    long_tips, agile_tips = _fingertips(long_arm, poses), _fingertips(agile, poses)
    panels = [ax for ax in drawn["throw.png"].axes if ax.name == "3d"]
    assert len(panels) == 4
    for ax in panels:
        chain = np.column_stack(ax.lines[0].get_data_3d())  # base, 4 joints, fingertip
        assert chain.shape == (6, 3)
        tip = chain[-1]
        misses = np.linalg.norm(long_tips - tip, axis=1)
        k = int(np.argmin(misses))
        assert misses[k] < 1e-9, f"the drawn fingertip is {misses[k]:.3g} m off the long arm's FK"
        # at that pose the agile arm's fingertip lies the extra upper arm away: everything past
        # the elbow moves with it
        extra = LONG_UPPER_ARM_M - 0.3375
        assert np.linalg.norm(agile_tips[k] - tip) == pytest.approx(extra, abs=1e-9)
