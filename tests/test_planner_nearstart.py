"""Warm starts from the nearest known throw for starts further into the swing
(:mod:`throwopt.planner.nearstart`, ``PlannerConfig.warmstart_near``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_planner_horizon import FAST_START

from throwopt.planner import PlanStatus
from throwopt.planner.nearstart import NearStartSet, build_near_starts, load_near_starts
from throwopt.planner.request import PlanRequest
from throwopt.planner.samples import check_samples
from throwopt.planner.solver import Planner


def _random_set(m: int = 40, seed: int = 5) -> NearStartSet:
    rng = np.random.default_rng(seed)
    return NearStartSet(
        rng.normal(0.0, 1.0, (m, 8)),
        rng.normal(0.0, 3.0, (m, 3)),
        rng.normal(0.0, 50.0, (m, 6, 4)),
        n_throw=4,
        n_brake=2,
        urdf_sha256="u",
        settings="s",
    )


def test_the_nearest_entry_is_the_one_of_the_smallest_scaled_distance(tmp_path) -> None:
    near = _random_set()
    rng = np.random.default_rng(9)
    scale = np.array([0.1] * 4 + [1.0] * 4 + [1.0] * 3)
    for _ in range(20):
        start, target = rng.normal(0.0, 1.0, 8), rng.normal(0.0, 3.0, 3)
        index, distance = near.nearest(start, target)
        # brute force, written out
        distances = [
            float(
                np.sqrt(
                    sum(
                        ((a - b) / s) ** 2
                        for a, b, s in zip(
                            np.concatenate([near.starts[i], near.targets_mps[i]]),
                            np.concatenate([start, target]),
                            scale,
                            strict=True,
                        )
                    )
                )
            )
            for i in range(len(near))
        ]
        assert index == int(np.argmin(distances))
        assert distance == pytest.approx(min(distances), rel=1e-12)
    # the requests it answers give back its starts and release velocities
    for request, start, target in zip(near.requests(), near.starts, near.targets_mps, strict=True):
        np.testing.assert_allclose(request.target_velocity_mps(), target, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(
            np.concatenate([request.start_q_rad, request.start_dq_rad_s]), start, rtol=1e-15
        )
    path = tmp_path / "near.npz"
    near.save(path)
    loaded = load_near_starts("u", "s", path)
    assert loaded is not None and len(loaded) == len(near)
    np.testing.assert_allclose(loaded.accelerations, near.accelerations, rtol=1e-6)
    np.testing.assert_array_equal(loaded.starts, near.starts)
    assert load_near_starts("other", "s", path) is None
    assert load_near_starts("u", "other", path) is None
    with pytest.raises(ValueError, match="one of each per entry"):
        NearStartSet(near.starts, near.targets_mps[:-1], near.accelerations, 4, 2)
    with pytest.raises(ValueError, match="not"):  # 3 joints' accelerations for 4 joints' starts
        NearStartSet(near.starts, near.targets_mps, near.accelerations[:, :, :3], 4, 2)
    bad = near.starts.copy()
    bad[3, 5] = np.nan
    with pytest.raises(ValueError, match="starts has a non-finite entry"):
        NearStartSet(bad, near.targets_mps, near.accelerations, 4, 2)


@pytest.fixture(scope="module")
def far_set(planner: Planner) -> NearStartSet:
    """One entry: the fast path's own throw from ``FAST_START`` at the far horizon, without a
    short deadline (the shipped set holds IPOPT's throws; any planner builds one)."""
    far = planner.config.n_throw_moving_far
    assert far is not None
    sqp = Planner(
        planner.model, dataclasses.replace(planner.config, use_fatrop=False, use_fallback=False)
    )
    return build_near_starts(sqp, [FAST_START], n_throw=far, n_brake=planner.config.n_brake)


def test_a_far_start_is_planned_from_its_nearest_known_throw(planner: Planner, far_set) -> None:
    assert len(far_set) == 1
    config = dataclasses.replace(
        planner.config,
        use_fatrop=False,
        use_fallback=False,
        budget_clock="work",
        warmstart_near=far_set,
    )
    near_planner = Planner(planner.model, config)
    # another start of the same kind: 0.02 rad and 0.2 rad/s off, a slightly different throw
    request = dataclasses.replace(
        FAST_START,
        azimuth_deg=FAST_START.azimuth_deg + 1.0,
        start_q_rad=tuple(q + 0.02 for q in FAST_START.start_q_rad),
        start_dq_rad_s=tuple(v - 0.2 for v in FAST_START.start_dq_rad_s),
        timeout_ms=100.0,
    )
    plan = near_planner.solve(request)
    assert plan.status is PlanStatus.OK, plan.message
    assert plan.message.startswith("sqp-near"), plan.message
    assert plan.frames is not None and plan.frames.release_index == far_set.n_throw
    assert check_samples(near_planner.model, plan) is None
    # beyond near_max_distance the set is not used
    strict = Planner(planner.model, dataclasses.replace(config, near_max_distance=0.1))
    assert not strict.solve(request).message.startswith("sqp-near")
    # nor a set made for another braking length: planned without it, not an error
    other_brake = dataclasses.replace(far_set, n_brake=far_set.n_brake + 1)
    other = Planner(planner.model, dataclasses.replace(config, warmstart_near=other_brake))
    plan = other.solve(request)
    assert plan.status.is_usable and not plan.message.startswith("sqp-near"), plan.message


#: A first request recorded in a live run (``throwopt teleop --source synthetic --seed 13``)
#: further into the swing than the mid-throw table reaches: the shoulder yaw turning at
#: -5.7 rad/s, the elbow at -3.9 rad/s.
LIVE_FAR_START = PlanRequest(
    azimuth_deg=24.266246461340845,
    elevation_deg=-14.945590230448499,
    speed_mps=6.397743072261967,
    start_q_rad=(2.5094571692475443, 0.07059254129668267, 0.1990804371760675, 1.5624692588271665),
    start_dq_rad_s=(
        -3.8737307074963385,
        -1.8489645493323235,
        -4.8683273586077584,
        -5.664571126605686,
    ),
)


def test_a_start_that_far_into_the_swing_needs_the_finer_far_basis(planner: Planner) -> None:
    """``PlannerConfig.far_throw_knot_frames``: the fast path alone (no fatrop, no IPOPT, no
    deadline) plans the recorded start with 2-frame knots at the far horizon, not with the 3
    of every other plan; and only that horizon's problem gets them (no later release to fall
    back on: ``n_throw_moving_later`` off)."""
    config = dataclasses.replace(
        planner.config, use_fatrop=False, use_fallback=False, n_throw_moving_later=()
    )
    far = config.n_throw_moving_far
    assert far is not None and config.far_throw_knot_frames == 2
    coarse = Planner(planner.model, dataclasses.replace(config, far_throw_knot_frames=None))
    plan = coarse.solve(LIVE_FAR_START)
    assert plan.status is PlanStatus.FAILED, plan.message
    fine = Planner(planner.model, config)
    plan = fine.solve(LIVE_FAR_START)
    assert plan.status is PlanStatus.OK, plan.message
    assert plan.frames is not None and plan.frames.release_index == far
    assert check_samples(fine.model, plan) is None
    # the far problem's basis is the finer one; the same horizon from rest keeps the default's
    far_disc = fine._discretisation(far, far=True)
    rest_disc = fine._discretisation(far)
    assert far_disc is not rest_disc
    assert far_disc.sqp.options.throw_knot_frames == 2
    assert rest_disc.sqp.options.throw_knot_frames == config.sqp.throw_knot_frames == 3
    assert fine._is_far(far, np.asarray(LIVE_FAR_START.start_dq_rad_s))
    assert not fine._is_far(far, np.zeros(4)) and not fine._is_far(far - 4, np.ones(4) * 5.0)


#: A recorded live first request (seed 13's throw at azimuth 36.5 deg) from further into the
#: swing than any release at the far horizon reaches within the torque limits.
LIVE_TOO_FAR_START = PlanRequest(
    azimuth_deg=36.51722320992434,
    elevation_deg=-15.098437129820493,
    speed_mps=6.669999831025878,
    start_q_rad=(2.328643247029898, -0.07459287388302772, 1.0171966425150412, 1.6078634790240365),
    start_dq_rad_s=(-6.732420568027984, 0.6523024454395812, -8.277549696262065, -6.870354402949002),
)


def test_a_start_too_far_for_the_far_horizon_is_planned_with_a_later_release(
    planner: Planner,
) -> None:
    """``PlannerConfig.n_throw_moving_later``: the fast path alone fails at every horizon of a
    mid-throw start, even without a deadline, and plans at the later release; within a
    deadline too (the work clock: reproducible), because the far horizon's first try leaves it
    its share (``first_attempt_share``)."""
    config = dataclasses.replace(planner.config, use_fatrop=False, use_fallback=False)
    (later,) = config.n_throw_moving_later
    far = config.n_throw_moving_far
    assert far is not None and later > far
    without = dataclasses.replace(config, n_throw_moving_later=())
    plan = Planner(planner.model, without).solve(LIVE_TOO_FAR_START)
    assert plan.status is PlanStatus.FAILED, plan.message
    assert f"sqp-near n_throw={far}: failed" in plan.message
    plan = Planner(planner.model, config).solve(LIVE_TOO_FAR_START)
    assert plan.status is PlanStatus.OK_FALLBACK, plan.message
    assert plan.frames is not None and plan.frames.release_index == later
    assert check_samples(planner.model, plan) is None
    # the same within 18 ms of priced work: without the share the far horizon's first try
    # holds the whole deadline
    timed = dataclasses.replace(LIVE_TOO_FAR_START, timeout_ms=18.0)
    for later_frames, expected in (((), PlanStatus.TIMEOUT), ((later,), PlanStatus.OK_FALLBACK)):
        work = dataclasses.replace(config, budget_clock="work", n_throw_moving_later=later_frames)
        plan = Planner(planner.model, work).solve(timed)
        assert plan.status is expected, plan.message


def test_the_shipped_set_is_for_the_default_planner(planner: Planner) -> None:
    near = planner.config.warmstart_near
    assert near is not None, "throwopt/data/warmstart_near.npz is missing or stale"
    assert near.n_throw == planner.config.n_throw_moving_far
    assert near.n_brake == planner.config.n_brake
    assert len(near) >= 20 and near.accelerations.shape[1:] == (near.n_throw + near.n_brake, 4)
    assert np.all(np.isfinite(near.accelerations))
    # every entry is a mid-throw start, each a valid state of the model
    nq = planner.model.nq
    assert np.all(np.max(np.abs(near.starts[:, nq:]), axis=1) > planner.config.moving_start_rad_s)
    for start in near.starts:
        planner.model.check_state(start[:nq], start[nq:], what="near start")


def _build_script():  # the maintainer's script that remakes the shipped set
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "build_near_starts.py"
    spec = importlib.util.spec_from_file_location("build_near_starts", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_build_script_reads_seed_ranges_and_drops_near_duplicate_starts() -> None:
    from throwopt.planner.request import PlanRequest

    script = _build_script()
    assert script._seeds("100-103,7,20-20") == [100, 101, 102, 103, 7, 20]
    q, dq = (0.1, 0.2, 0.3, 0.4), (1.0, -2.0, 0.5, 6.0)
    base = PlanRequest(0.0, 20.0, 5.0, start_q_rad=q, start_dq_rad_s=dq)
    # 0.01 rad in one joint is 0.1 scaled units; 1 rad/s is one unit
    close = dataclasses.replace(base, start_q_rad=(0.11, 0.2, 0.3, 0.4))
    other = dataclasses.replace(base, start_dq_rad_s=(1.0, -2.0, 0.5, 7.0))
    assert script._spread([base, close, other], 0.3) == [base, other]
    assert script._spread([base, close, other], 0.05) == [base, close, other]


def test_the_build_script_refuses_a_bad_seed_list(tmp_path, capsys) -> None:
    assert _build_script().main(["--out", str(tmp_path / "n.npz"), "--family-seeds", "7-x"]) == 2
    assert "bad seed list" in capsys.readouterr().err
