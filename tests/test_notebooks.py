"""notebooks/*.ipynb run headless with the venv's kernel, outputs stripped, and their figures
hold what they say: each notebook is executed once with a last cell added that dumps every
figure's content (images, lines, bars, 3D points) as JSON, and the test checks that content
against its own computation (Pinocchio's RNEA and kinematics, the planner's own probes,
TOPP-RA)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import nbformat
import numpy as np
import pinocchio as pin
import pytest

from throwopt.planner.envelope_search import SearchSettings, search_direction, search_planner
from throwopt.robot.config import ACTUATOR_FIGURES, GRAVITY_MPS2
from throwopt.robot.model import load_model

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))

pytestmark = [pytest.mark.timeout(240)]  # a Jupyter kernel process

#: The last cell added to each run: every figure's content, as JSON on one line.
_DUMP = r"""
import json as _json
import matplotlib.pyplot as _plt
import numpy as _np

def _floats(values):
    return _np.asarray(values, dtype=float).tolist()

def _axes(ax):
    lines = []
    for line in ax.get_lines():
        entry = {"label": line.get_label(), "x": _floats(line.get_xdata()), "y": _floats(line.get_ydata())}
        if hasattr(line, "get_data_3d"):
            entry["z"] = _floats(line.get_data_3d()[2])
        lines.append(entry)
    points = [_floats(_np.column_stack(c._offsets3d)) for c in ax.collections if hasattr(c, "_offsets3d")]
    return {
        "title": ax.get_title(),
        "xlabel": ax.get_xlabel(),
        "ylabel": ax.get_ylabel(),
        "images": [_floats(image.get_array()) for image in ax.get_images()],
        "lines": lines,
        "bars": [float(p.get_height()) for p in ax.patches],
        "xticklabels": [t.get_text() for t in ax.get_xticklabels()],
        "yticklabels": [t.get_text() for t in ax.get_yticklabels()],
        "points3d": points,
    }

print("FIGURES" + _json.dumps([[_axes(ax) for ax in _plt.figure(n).axes] for n in _plt.get_fignums()]))
"""


def _venv_spec():
    from jupyter_client.kernelspec import KernelSpec

    return KernelSpec(
        argv=[sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        display_name="venv",
        language="python",
    )


def _run(name: str) -> tuple[str, list[list[dict]]]:
    """Execute ``notebooks/<name>``: the last cell's printed text and every figure's content."""
    from jupyter_client.kernelspec import KernelSpecManager
    from nbclient import NotebookClient

    nb = nbformat.read(ROOT / "notebooks" / name, as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell(_DUMP))
    # the venv's own interpreter as the kernel, whatever kernels the machine has installed
    manager = KernelSpecManager()
    manager.get_kernel_spec = lambda name: _venv_spec()  # type: ignore[method-assign]
    client = NotebookClient(
        nb,
        timeout=200,
        kernel_name="python3",
        kernel_spec_manager=manager,
        resources={"metadata": {"path": str(ROOT)}},
    )
    client.execute()
    last = "".join(o.get("text", "") for o in nb.cells[-2].outputs)
    dump = "".join(o.get("text", "") for o in nb.cells[-1].outputs)
    figures = json.loads(dump.split("FIGURES", 1)[1])
    return last, figures


def _axes_titled(figures: list[list[dict]], prefix: str) -> list[dict]:
    return [ax for figure in figures for ax in figure if ax["title"].startswith(prefix)]


def _lines(ax: dict, prefix: str) -> list[dict]:
    return [line for line in ax["lines"] if line["label"].startswith(prefix)]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebooks_are_stripped(path: Path) -> None:
    nb = nbformat.read(path, as_version=4)
    for index, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert not cell.outputs, f"{path.name} cell {index} has outputs: strip them"
            assert cell.execution_count is None, f"{path.name} cell {index} has an execution count"


def test_both_notebooks_exist() -> None:
    assert {p.name for p in NOTEBOOKS} >= {"torque_limits.ipynb", "plan_explorer.ipynb"}


# ---------------------------------------------------------------------- torque_limits
#: The notebook's parameters as shipped (its first code cell).
DERATED_NM = (18.0, 18.0, 9.0, 12.0)
GRID = ((-60.0, 0.0, 60.0), (-10.0, 35.0))
TOL_MPS = 0.1


@pytest.fixture(scope="module")
def torque_limits():
    return _run("torque_limits.ipynb")


def test_torque_limits_heat_maps_are_the_planners_reach(torque_limits) -> None:
    """The maps' cells are the planner's reach: one cell of each searched again here, from
    another start (0.3 m/s above the cell, with a fresh planner for those limits)."""
    text, figures = torque_limits
    assert "nominal" in text and "m/s" in text, text
    model = load_model()
    maps = {}
    for name, limited in (("nominal", model), ("yours", model.with_limits(max_tau_nm=DERATED_NM))):
        (ax,) = _axes_titled(figures, f"envelope, {name}:")
        assert [float(v) for v in ax["yticklabels"]] == list(GRID[0]), ax["yticklabels"]
        assert [float(v) for v in ax["xticklabels"]] == list(GRID[1]), ax["xticklabels"]
        table = maps[name] = np.array(ax["images"][0])
        assert table.shape == (len(GRID[0]), len(GRID[1]))
        assert np.all((table > 4.0) & (table < 12.0)), table
        # the fastest cell of the nominal map, the slowest of yours
        flat = int(np.argmax(table) if name == "nominal" else np.argmin(table))
        i, j = np.unravel_index(flat, table.shape)
        az, el, speed = GRID[0][i], GRID[1][j], float(table[i, j])
        found, _ = search_direction(
            search_planner(limited), az, el, speed + 0.3, SearchSettings(tol_mps=TOL_MPS)
        )
        assert abs(found - speed) <= TOL_MPS + 1e-9, (name, az, el, speed, found)
    # the third joint at 9 N m instead of 18: nowhere faster, somewhere slower
    assert np.all(maps["yours"] <= maps["nominal"] + 2 * TOL_MPS)
    assert np.any(maps["yours"] < maps["nominal"] - 0.02), maps


def test_torque_limits_throws_keep_each_choices_limits(torque_limits) -> None:
    """The torque panels: one per choice (best, worst, yours); the dotted limits are each
    choice's actuators' peaks (or the derated figures), and every 1 ms sample is within them."""
    _, figures = torque_limits
    model = load_model()
    panels = {p: _axes_titled(figures, p) for p in ("best ", "worst ", "yours: ")}
    assert all(len(axes) == 1 for axes in panels.values()), panels.keys()
    for prefix, (ax,) in panels.items():
        if prefix == "yours: ":
            expected = np.array(DERATED_NM)
        else:
            ratios = ax["title"].split()[1].rstrip(":").split("/")
            expected = np.array([ACTUATOR_FIGURES[f"AK80-{r}"].peak_torque_nm for r in ratios])
        taus = _lines(ax, "tau ")
        limits = _lines(ax, "limit ")
        assert len(taus) == len(limits) == model.nv
        np.testing.assert_allclose([line["y"][0] for line in limits], expected, atol=1e-12)
        for j, line in enumerate(taus):
            y = np.array(line["y"])
            assert y.size > 100 and np.allclose(np.diff(line["x"]), 1.0), "1 ms samples"
            assert np.max(np.abs(y)) <= expected[j] + 1e-6, (prefix, j, np.max(np.abs(y)))
            assert np.max(np.abs(y)) > 0.05 * expected[j], "a torque line that stays at zero"


def test_torque_limits_baseline_bars_are_toppra(torque_limits) -> None:
    """The TOPP-RA bar for the URDF's own assignment is TOPP-RA's release speed, computed here."""
    from throwopt.experiment.tuning import limits_for, retime_throw

    _, figures = torque_limits
    model = load_model()
    (ax,) = [a for figure in figures for a in figure if a["ylabel"].startswith("TOPP-RA")]
    assert len(ax["bars"]) == 16 and len(set(ax["xticklabels"])) == 16
    label = "/".join(name[-1] for name in model.actuators)
    speed = retime_throw(model, *limits_for(model.actuators)).release_speed_mps
    assert ax["bars"][ax["xticklabels"].index(label)] == pytest.approx(speed, abs=1e-9)


# ---------------------------------------------------------------------- plan_explorer
@pytest.fixture(scope="module")
def plan_explorer():
    return _run("plan_explorer.ipynb")


def _rows(figures: list[list[dict]]) -> dict[str, dict]:
    (figure,) = [f for f in figures if len(f) == 4 and f[0]["ylabel"].startswith("q ")]
    return {ax["ylabel"].split()[0]: ax for ax in figure}


def test_plan_explorer_torque_is_rnea_of_the_plotted_motion(plan_explorer) -> None:
    text, figures = plan_explorer
    assert "release" in text and "m/s" in text, text
    model = load_model()
    rows = _rows(figures)
    joints = list(model.joint_names)
    series = {}
    for key in ("q", "dq", "ddq", "RNEA"):
        lines = [line for line in rows[key]["lines"] if line["label"] in joints]
        assert [line["label"] for line in lines] == joints
        series[key] = np.array([line["y"] for line in lines]).T
    t_ms = np.array(rows["q"]["lines"][0]["x"])
    assert t_ms.size > 100 and np.allclose(np.diff(t_ms), 1.0)
    (release_ms,) = {
        line["x"][0]
        for line in rows["RNEA"]["lines"]
        if line["label"].startswith("_") and line["x"][0] == line["x"][1]
    }
    loaded = model.loaded_model()
    data_loaded, data_free = loaded.createData(), model.create_data()
    for k in range(t_ms.size):
        pm, data = (
            (loaded, data_loaded) if t_ms[k] < release_ms - 0.5 else (model.pin_model, data_free)
        )
        tau = pin.rnea(pm, data, series["q"][k], series["dq"][k], series["ddq"][k])
        np.testing.assert_allclose(series["RNEA"][k], tau, atol=1e-9, err_msg=f"t={t_ms[k]} ms")
    assert np.all(np.abs(series["RNEA"]) <= model.max_tau_nm + 1e-6)
    # the plotted motion is one trajectory: q integrates dq on every 1 ms step
    np.testing.assert_allclose(
        np.diff(series["q"], axis=0), 0.5 * (series["dq"][1:] + series["dq"][:-1]) * 1e-3, atol=1e-4
    )
    # the dotted bounds are the model's limits
    bounds = sorted(
        {
            round(line["y"][0], 9)
            for line in rows["RNEA"]["lines"]
            if line["label"].startswith("_") and line["y"][0] == line["y"][1]
        }
    )
    assert set(np.round(np.concatenate([model.max_tau_nm, -model.max_tau_nm]), 9)) <= set(bounds)


def test_plan_explorer_release_is_where_the_plotted_arm_puts_the_ball(plan_explorer) -> None:
    _, figures = plan_explorer
    model = load_model()
    rows = _rows(figures)
    q = np.array([line["y"] for line in rows["q"]["lines"] if line["label"] in model.joint_names]).T
    dq = np.array(
        [line["y"] for line in rows["dq"]["lines"] if line["label"] in model.joint_names]
    ).T
    t_ms = np.array(rows["q"]["lines"][0]["x"])
    (ax3,) = [ax for figure in figures for ax in figure if ax["points3d"]]
    release = np.array(ax3["points3d"][0][0])
    (release_ms,) = {
        line["x"][0]
        for line in rows["q"]["lines"]
        if line["label"].startswith("_") and line["x"][0] == line["x"][1]
    }
    k = int(np.flatnonzero(np.isclose(t_ms, release_ms))[0])
    position, velocity, _ = model.ball_state(q[k], dq[k])
    np.testing.assert_allclose(release, position, atol=1e-6)
    # the dashed flight leaves the release point on a parabola under gravity alone
    (flight,) = [line for line in ax3["lines"] if line["label"].startswith("ball flight")]
    path = np.column_stack([flight["x"], flight["y"], flight["z"]])
    np.testing.assert_allclose(path[0], release, atol=1e-9)
    step_s = 0.005
    np.testing.assert_allclose(
        (path[1] - path[0]) / step_s,
        velocity + 0.5 * step_s * np.array([0, 0, -GRAVITY_MPS2]),
        atol=2e-3,
    )
    second = np.diff(path, 2, axis=0) / step_s**2
    np.testing.assert_allclose(
        second, np.tile([0.0, 0.0, -GRAVITY_MPS2], (len(second), 1)), atol=1e-6
    )


def test_plan_explorer_frames_are_100_hz_and_follow_the_samples(plan_explorer) -> None:
    _, figures = plan_explorer
    model = load_model()
    (frames_fig,) = [f for f in figures if len(f) == 3 and f[0]["ylabel"].startswith("p*")]
    rows = _rows(figures)
    q_samples = np.array(
        [line["y"] for line in rows["q"]["lines"] if line["label"] in model.joint_names]
    ).T
    t_ms = np.array(rows["q"]["lines"][0]["x"])
    steps = [line for line in frames_fig[0]["lines"] if line["label"] in model.joint_names]
    frame_ms = np.array(steps[0]["x"])
    assert np.allclose(np.diff(frame_ms), 10.0) and frame_ms[0] == 0.0
    setpoints = np.array([line["y"] for line in steps]).T
    velocities = np.array(
        [line["y"] for line in frames_fig[1]["lines"] if line["label"] in model.joint_names]
    ).T
    # the frames cover the plan, stay inside the joint limits and end where the samples end,
    # at rest (the last row is held once the plan is over)
    assert frame_ms[-1] <= t_ms[-1] < frame_ms[-1] + 10.0 + 1e-9
    assert np.all(setpoints >= model.min_q_rad - 1e-9) and np.all(
        setpoints <= model.max_q_rad + 1e-9
    )
    np.testing.assert_allclose(setpoints[-1], q_samples[-1], atol=1e-9)
    np.testing.assert_allclose(velocities[-1], 0.0, atol=1e-9)
    assert np.max(np.abs(velocities)) > 1.0, "a throw's frames move"
