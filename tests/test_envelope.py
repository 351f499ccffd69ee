"""The envelope: the search against a threshold, the shipped table against the model, and the
limits as a parameter (a derated joint's plans checked with Pinocchio's RNEA on every sample)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from throwopt.cli import main
from throwopt.planner.envelope import DEFAULT_ENVELOPE_PATH, load_default_envelope, load_envelope
from throwopt.planner.envelope_search import (
    QUICK_TIMEOUT_MS,
    SearchSettings,
    _bisect,
    _bracket,
    search_planner,
    snake,
)
from throwopt.planner.factory import default_planner
from throwopt.planner.request import PlanRequest
from throwopt.robot.model import RobotModel, load_model

#: How far the shipped table may be from the fast path's reach [m/s]: it is found to 0.05 m/s,
#: so the fast path has a plan 0.15 m/s below each node and none 0.15 m/s above.
SHIPPED_TOL_MPS = 0.15
#: A few directions of the shipped grid: the centre, a low corner and a high one.
CHECKED = ((0.0, 20.0), (-60.0, -10.0), (30.0, 35.0))
DERATED_NM = (18.0, 18.0, 9.0, 12.0)


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return load_model()


@pytest.fixture(scope="module")
def shipped(model):
    envelope = load_default_envelope(model.urdf_path, model=model)
    assert envelope is not None, "the shipped envelope is not for this URDF and its limits"
    return envelope


def _node(envelope, az: float, el: float) -> float:
    return envelope.max_speed_mps[envelope.azimuth_deg.index(az)][envelope.elevation_deg.index(el)]


# ---------------------------------------------------------------------- the search, by itself
@pytest.mark.parametrize("guess", [None, 0.3, 4.0, 7.77, 13.9, 20.0])
@pytest.mark.parametrize("threshold", [0.02, 2.5, 7.8, 13.97])
def test_bracket_and_bisect_find_a_threshold(guess, threshold) -> None:
    settings = SearchSettings(tol_mps=0.05)
    probes: list[float] = []

    def usable(speed: float) -> bool:
        probes.append(speed)
        return speed <= threshold

    lo, hi = _bracket(usable, guess, settings)
    assert (lo == 0.0 or lo <= threshold) and (hi == settings.high_mps or hi > threshold)
    lo, hi = _bisect(usable, lo, hi, settings.tol_mps)
    assert hi - lo <= settings.tol_mps
    assert lo <= threshold < hi or (hi == settings.high_mps and threshold >= lo)
    # from a guess near the answer it takes a few probes, not a search of [0, 14]
    if guess is not None and abs(guess - threshold) < 0.3:
        assert len(probes) <= 6, probes


def test_snake_visits_neighbours() -> None:
    order = snake(5, 4)
    assert sorted(order) == [(i, j) for i in range(5) for j in range(4)]
    for (i0, j0), (i1, j1) in zip(order[:-1], order[1:], strict=True):
        assert abs(i0 - i1) + abs(j0 - j1) == 1


# ---------------------------------------------------------------------- shipped vs model
@pytest.fixture(scope="module")
def planner(model):
    return search_planner(model)


@pytest.mark.parametrize(("az", "el"), CHECKED)
def test_the_shipped_envelope_is_the_fast_paths_reach(planner, shipped, az, el) -> None:
    """Fails when the table or the planner changes alone: the fast path has a plan just below
    each node and none just above."""
    speed = _node(shipped, az, el)
    for offset, expected in ((-SHIPPED_TOL_MPS, True), (SHIPPED_TOL_MPS, False)):
        request = PlanRequest(az, el, speed + offset, timeout_ms=QUICK_TIMEOUT_MS)
        plan = planner.solve(request)
        assert plan.status.is_usable is expected, (
            f"az {az} el {el}: the table says {speed} m/s, at {speed + offset:.2f} m/s the "
            f"fast path says {plan.status.value} ({plan.message[:120]})"
        )


def test_show_prints_the_table_in_use(shipped, capsys) -> None:
    assert main(["envelope", "--show"]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if "az " in line]
    printed = [[float(v) for v in line.split(":", 1)[1].split()] for line in lines]
    np.testing.assert_allclose(printed, shipped.max_speed_mps, atol=0.005)


@pytest.mark.parametrize(
    "argv",
    [
        ["envelope", "--show", "--torque-limit-nm", "18,18,30,12"],
        ["envelope", "--show", "--torque-limit-nm", "18,18,9,12"],
        ["envelope", "--show", "--actuators", "AK80-9,AK80-9,AK80-9,AK70-10"],
        ["plan", "--azimuth-deg", "0", "--elevation-deg", "20", "--speed-mps", "4",
         "--torque-limit-nm", "18,18,9,13"],
    ],
)  # fmt: skip
def test_bad_limits_are_one_line_and_exit_2(argv, capsys) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err and "\n" not in err and "Traceback" not in err


def test_the_shipped_file_records_its_limits(model, shipped) -> None:
    on_disk = load_envelope(DEFAULT_ENVELOPE_PATH)
    assert on_disk == shipped
    np.testing.assert_array_equal(shipped.max_tau_nm, model.max_tau_nm)
    assert shipped.actuators == model.actuators


# ---------------------------------------------------------------------- a derated joint
@pytest.fixture(scope="module")
def derated(model) -> RobotModel:
    return model.with_limits(max_tau_nm=DERATED_NM)


def _rnea_torques(model: RobotModel, plan) -> np.ndarray:
    """Each 1 ms sample's torque by Pinocchio's RNEA, with the ball until the release."""
    loaded = model.loaded_model()
    data_loaded, data_free = loaded.createData(), model.create_data()
    release_s = plan.release.t_s
    torques = []
    for t, q, dq, ddq in zip(plan.t_s, plan.q_rad, plan.dq_rad_s, plan.ddq_rad_s2, strict=True):
        pm, data = (loaded, data_loaded) if t < release_s - 5e-4 else (model.pin_model, data_free)
        torques.append(np.array(pin.rnea(pm, data, q, dq, ddq)))
    return np.array(torques)


def test_a_derated_joint_is_respected_on_every_sample(model, derated, shipped) -> None:
    request = PlanRequest(0.0, 20.0, 6.5)
    nominal = default_planner(model).solve(request)
    assert nominal.status.is_usable, nominal.message
    # at this speed the URDF's arm uses more than 9 N m on the third joint: the limit binds
    assert np.max(np.abs(_rnea_torques(model, nominal)[:, 2])) > DERATED_NM[2] + 0.5
    planner = default_planner(derated)
    plan = planner.solve(request)
    assert plan.status.is_usable, plan.message
    assert plan.t_s.size > 100 and np.allclose(np.diff(plan.t_s), 1e-3)
    # the samples are one trajectory: positions integrate the velocities, and the velocities
    # the accelerations (inside each 10 ms frame; they jump at a frame's boundary)
    np.testing.assert_allclose(
        np.diff(plan.q_rad, axis=0),
        0.5 * (plan.dq_rad_s[1:] + plan.dq_rad_s[:-1]) * 1e-3,
        atol=1e-4,
    )
    inside = (np.arange(plan.t_s.size - 1) % 10) != 9
    np.testing.assert_allclose(
        np.diff(plan.dq_rad_s, axis=0)[inside],
        (0.5 * (plan.ddq_rad_s2[1:] + plan.ddq_rad_s2[:-1]) * 1e-3)[inside],
        atol=1e-3,
    )
    tau = _rnea_torques(derated, plan)
    assert np.all(np.abs(tau) <= np.asarray(DERATED_NM) + 1e-6), np.max(np.abs(tau), axis=0)
    # and the envelope is smaller: the URDF's arm throws 0.1 m/s below its node, the derated
    # one not at all (every solver asked; `throwopt envelope --torque-limit-nm 18,18,9,12
    # --confirm` finds 8.03 m/s there against the URDF's 8.44)
    speed = _node(shipped, 0.0, 20.0) - 0.1
    fast = PlanRequest(0.0, 20.0, speed)
    assert default_planner(model).solve(fast).status.is_usable
    assert not planner.solve(fast).status.is_usable
