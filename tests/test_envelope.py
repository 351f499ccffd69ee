"""The envelope: the search against a threshold, the shipped table against the model, and the
limits as a parameter (a derated joint's plans checked with Pinocchio's RNEA on every sample)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from throwopt.cli import main
from throwopt.planner.config import PlannerConfig
from throwopt.planner.envelope import (
    DEFAULT_ENVELOPE_PATH,
    envelope_of,
    load_default_envelope,
    load_envelope,
    model_digest,
    urdf_digest,
)
from throwopt.planner.envelope_search import (
    QUICK_TIMEOUT_MS,
    SearchSettings,
    _bisect,
    _bracket,
    _forget_plans,
    search_direction,
    search_planner,
    snake,
)
from throwopt.planner.factory import default_warmstart_settings
from throwopt.planner.request import PlanRequest
from throwopt.planner.warmstart import load_default_warmstart
from throwopt.robot.model import RobotModel, load_model

#: How far above each node of the shipped table the search's planner must have no plan [m/s]
#: (the table is found to 0.05 m/s) and how far below it must have one.
SHIPPED_ABOVE_MPS = 0.15
SHIPPED_BELOW_MPS = 0.05
#: Where the probes of a node start, from the table alone [m/s below the node].
SHIPPED_START_MPS = 0.2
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
def test_the_shipped_envelope_is_the_searchs_reach(planner, shipped, az, el) -> None:
    """Fails when the table or the planner changes alone: probing as the search does (the
    direction's first probe from the warm-start table alone, the next ones from it or from the
    direction's last plan), the search's planner has a plan just below each node and none
    above it."""
    speed = _node(shipped, az, el)
    _forget_plans(planner)
    probes = ((-SHIPPED_START_MPS, True), (-SHIPPED_BELOW_MPS, True), (SHIPPED_ABOVE_MPS, False))
    for offset, expected in probes:
        request = PlanRequest(az, el, speed + offset, timeout_ms=QUICK_TIMEOUT_MS)
        plan = planner.solve(request)
        assert plan.status.is_usable is expected, (
            f"az {az} el {el}: the table says {speed} m/s, at {speed + offset:.2f} m/s the "
            f"search's planner says {plan.status.value} ({plan.message[:120]})"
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


def test_a_derated_joint_is_respected_on_every_sample(model, planner, derated, shipped) -> None:
    """A plan with the third joint at 9 N m keeps 9 N m on every 1 ms sample (Pinocchio's RNEA),
    and that direction's reach is smaller than with the URDF's 18 N m."""
    request = PlanRequest(0.0, 20.0, 6.5, timeout_ms=QUICK_TIMEOUT_MS)
    nominal = planner.solve(request)
    assert nominal.status.is_usable, nominal.message
    # at this speed the URDF's arm uses more than 9 N m on the third joint: the limit binds
    assert np.max(np.abs(_rnea_torques(model, nominal)[:, 2])) > DERATED_NM[2] + 0.5
    derated_planner = search_planner(derated)
    plan = derated_planner.solve(request)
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
    # and the envelope is smaller: searched as `throwopt envelope` searches, where the 9 N m
    # cost the most reach there (straight ahead, 20 deg up: 0.15 m/s), against the shipped node
    # (checked above)
    settings = SearchSettings()
    node = _node(shipped, 0.0, 20.0)
    reach_derated, _ = search_direction(derated_planner, 0.0, 20.0, node, settings)
    assert reach_derated < node - settings.tol_mps, (reach_derated, node)


def test_tables_of_one_set_of_limits_are_not_used_for_another(model, derated) -> None:
    """The shipped envelope and warm-start tables are the URDF's: a model with other limits or
    other actuators gets neither from the factory, and its envelope carries its own key."""
    other = model.with_limits(actuators=("AK80-9",) * 4)
    digests = {model_digest(m) for m in (model, derated, other)}
    assert len(digests) == 3 and urdf_digest(model.urdf_path) == model_digest(model)
    settings = default_warmstart_settings(PlannerConfig())
    assert load_default_warmstart(model_digest(model), settings) is not None
    for limited in (derated, other):
        assert load_default_envelope(model.urdf_path, model=limited) is None
        assert load_default_warmstart(model_digest(limited), settings) is None
        table = envelope_of(limited, [0.0], [20.0], [(7.0,)])
        assert table.urdf_sha256 == model_digest(limited)
        assert table.max_tau_nm == tuple(limited.max_tau_nm)
    # the compiled dynamics carry the rotor inertia: another actuator is another function
    from throwopt.planner.condensed import point_function

    assert point_function(model).serialize() != point_function(other).serialize()


def test_the_notebooks_table_is_the_shipped_one_only_where_it_holds(
    model: RobotModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``envelope_table`` takes the shipped cells for the model's own limits on a grid the table
    has, and searches otherwise: other limits, or a direction the table lacks."""
    import json

    import throwopt.experiment.assignment as assignment

    shipped = json.loads(DEFAULT_ENVELOPE_PATH.read_text())
    table, source = assignment.envelope_table(model, (60.0, -60.0), (35.0, -10.0))
    assert source == "shipped"
    az, el = shipped["azimuth_deg"], shipped["elevation_deg"]
    expected = [
        [shipped["max_speed_mps"][az.index(a)][el.index(e)] for e in (35.0, -10.0)]
        for a in (60.0, -60.0)
    ]
    assert [list(row) for row in table] == expected
    searched: list[tuple] = []

    def search(limited, azimuths, elevations, settings=None):
        searched.append((limited.max_tau_nm.tolist(), list(azimuths), list(elevations)))
        rows = [tuple([1.0] * len(elevations))] * len(azimuths)
        return envelope_of(limited, list(azimuths), list(elevations), rows)

    monkeypatch.setattr(assignment, "search_envelope", search)
    derated = model.with_limits(max_tau_nm=(18.0, 18.0, 9.0, 12.0))
    assert assignment.envelope_table(derated, (0.0,), (20.0,))[1] == "searched"
    assert assignment.envelope_table(model, (10.0,), (20.0,))[1] == "searched"  # not on the grid
    assert searched == [
        ([18.0, 18.0, 9.0, 12.0], [0.0], [20.0]),
        ([18.0, 18.0, 18.0, 12.0], [10.0], [20.0]),
    ]
