"""The warm-start table: interpolation, files, and bending a trajectory onto another start."""

from __future__ import annotations

import numpy as np
import pytest

from throwopt.planner.warmstart import (
    WarmStartTable,
    adapt_to_start,
    load_default_warmstart,
    merge_azimuths,
)


def _table(seed: int = 0, azimuths=(-30.0, 0.0, 30.0)) -> WarmStartTable:
    rng = np.random.default_rng(seed)
    az = np.asarray(azimuths)
    el = np.array([0.0, 20.0])
    frac = np.array([0.5, 1.0])
    acc = rng.normal(size=(len(az), 2, 2, 6, 4))
    reach = 6.0 + rng.uniform(size=(len(az), 2))
    return WarmStartTable(
        az, el, frac, reach, acc, np.array([2.0, 0.0, 0.0, 2.4]), 3, 3, "urdf", "settings"
    )


def test_lookup_reproduces_the_grid_and_interpolates_between() -> None:
    table = _table()
    for i, az in enumerate(table.azimuth_deg):
        for j, el in enumerate(table.elevation_deg):
            for k, frac in enumerate(table.speed_fraction):
                speed = frac * table.reach_mps[i, j]
                got = table.lookup(az, el, speed)
                np.testing.assert_allclose(got, table.accelerations[i, j, k], atol=1e-12)
    # halfway in azimuth at a grid elevation and fraction: the mean of the two neighbours
    reach = table.reach(-15.0, 0.0)
    np.testing.assert_allclose(reach, table.reach_mps[:2, 0].mean())
    got = table.lookup(-15.0, 0.0, 0.5 * reach)
    np.testing.assert_allclose(got, table.accelerations[:2, 0, 0].mean(axis=0), atol=1e-12)
    # clamped outside the grid
    np.testing.assert_allclose(
        table.lookup(-90.0, -40.0, 0.1), table.accelerations[0, 0, 0], atol=1e-12
    )


def test_missing_corners_are_left_out_and_none_only_when_all_are() -> None:
    table = _table()
    table.accelerations[1, 0, 0] = np.nan
    # halfway between azimuth -30 and 0: only the -30 corner is left
    got = table.lookup(-15.0, 0.0, 0.5 * table.reach(-15.0, 0.0))
    np.testing.assert_allclose(got, table.accelerations[0, 0, 0], atol=1e-12)
    table.accelerations[0, 0, 0] = np.nan
    assert table.lookup(-15.0, 0.0, 0.5 * table.reach(-15.0, 0.0)) is None
    # a grid point whose neighbours are fine still works
    assert table.lookup(30.0, 20.0, table.reach_mps[2, 1]) is not None


def test_files_round_trip_and_mismatches_are_ignored(tmp_path) -> None:
    table = _table()
    path = tmp_path / "ws.npz"
    table.save(path)
    loaded = load_default_warmstart("urdf", "settings", path)
    assert loaded is not None
    np.testing.assert_allclose(loaded.accelerations, table.accelerations, rtol=1e-6)  # float32
    assert (loaded.n_throw, loaded.n_brake) == (3, 3)
    assert load_default_warmstart("other urdf", "settings", path) is None
    assert load_default_warmstart("urdf", "other settings", path) is None
    assert load_default_warmstart("urdf", "settings", tmp_path / "missing.npz") is None
    (tmp_path / "bad.npz").write_bytes(b"not a table")
    assert load_default_warmstart("urdf", "settings", tmp_path / "bad.npz") is None


def test_parts_merge_along_azimuth() -> None:
    a, b = _table(1, (-30.0, 0.0)), _table(2, (30.0,))
    merged = merge_azimuths([a, b])
    assert merged.azimuth_deg.tolist() == [-30.0, 0.0, 30.0]
    np.testing.assert_allclose(merged.accelerations[2], b.accelerations[0])
    other = _table(3, (60.0,))
    other = WarmStartTable(
        other.azimuth_deg,
        other.elevation_deg,
        other.speed_fraction,
        other.reach_mps,
        other.accelerations,
        other.start_q_rad,
        other.n_throw,
        other.n_brake,
        other.urdf_sha256,
        "other settings",
    )
    with pytest.raises(ValueError, match="differ"):
        merge_azimuths([a, other])


def _rollout(a: np.ndarray, x0: np.ndarray, h: float) -> np.ndarray:
    nq = a.shape[1]
    q, dq = x0[:nq].copy(), x0[nq:].copy()
    states = [np.concatenate([q, dq])]
    for ak in a:
        q = q + h * dq + 0.5 * h * h * ak
        dq = dq + h * ak
        states.append(np.concatenate([q, dq]))
    return np.array(states)


def test_adapting_to_another_start_rejoins_the_original() -> None:
    rng = np.random.default_rng(7)
    h, frames = 0.01, 8
    a = rng.normal(scale=50.0, size=(20, 4))
    original_start = np.array([2.0, 0.0, 0.0, 2.4, 0.0, 0.0, 0.0, 0.0])
    new_start = original_start + np.concatenate([rng.normal(scale=0.1, size=4), rng.normal(size=4)])
    bent = adapt_to_start(a, original_start, new_start, h, frames)
    original = _rollout(a, original_start, h)
    adapted = _rollout(bent, new_start, h)
    np.testing.assert_allclose(adapted[0], new_start)
    np.testing.assert_allclose(adapted[frames:], original[frames:], atol=1e-9)
    np.testing.assert_allclose(bent[frames:], a[frames:])
    assert not np.allclose(bent[:frames], a[:frames])


def test_a_moving_start_is_kept_in_the_file(tmp_path) -> None:
    table = _table()
    moving = WarmStartTable(
        table.azimuth_deg,
        table.elevation_deg,
        table.speed_fraction,
        table.reach_mps,
        table.accelerations,
        table.start_q_rad,
        table.n_throw,
        table.n_brake,
        table.urdf_sha256,
        table.settings,
        start_dq_rad_s=np.array([-3.0, 0.2, -2.4, -4.3]),
    )
    np.testing.assert_allclose(table.start_state[4:], 0.0)  # no velocity given: from rest
    path = tmp_path / "moving.npz"
    moving.save(path)
    loaded = WarmStartTable.load(path)
    np.testing.assert_allclose(loaded.start_state, moving.start_state)


def test_the_shipped_tables_match_the_arm_and_the_planner() -> None:
    # fails when the URDF or the OCP settings change without `throwopt envelope --write-warmstart`
    from throwopt.planner.factory import default_planner

    config = default_planner().config
    rest, moving = config.warmstart, config.warmstart_moving
    assert rest is not None, "throwopt/data/warmstart.npz is missing or stale"
    assert moving is not None, "throwopt/data/warmstart_moving.npz is missing or stale"
    assert rest.n_throw == 24 and np.all(rest.start_state[4:] == 0.0)
    assert moving.n_throw == config.n_throw_moving
    assert np.max(np.abs(moving.start_state[4:])) > config.moving_start_rad_s
    # from rest every grid point has a throw but a few at 97 % of the envelope's reach (the
    # envelope was made before the pull-away was bounded inside the frames: 3 of 780 in 2026-12)
    missing = np.isnan(rest.accelerations[..., 0, 0])
    assert missing.mean() < 0.01, f"{missing.sum()} grid points from rest have no solution"
    assert not missing[:, :, :-1].any(), "below 97 % of the reach every grid point has a throw"
    # from the mid-throw start some far corners have no throw: a third, not most (214 of 810
    # before the pull-away was bounded inside the frames, 276 since)
    assert np.isnan(moving.accelerations[..., 0, 0]).mean() < 0.4


def _slow_lookup(table: WarmStartTable, az: float, el: float, speed: float) -> np.ndarray | None:
    """The trilinear interpolation written out plainly: each axis' weight from the clamped
    value's position between its two grid neighbours, every corner with a throw in turn."""

    def weights(grid: np.ndarray, value: float) -> dict[int, float]:
        value = float(np.clip(value, grid[0], grid[-1]))
        for i in range(len(grid) - 1):
            if grid[i] <= value <= grid[i + 1]:
                w = (value - grid[i]) / (grid[i + 1] - grid[i])
                return {i: 1.0 - w, i + 1: w}
        return {0: 1.0}

    reach = 0.0
    for i, wi in weights(table.azimuth_deg, az).items():
        for j, wj in weights(table.elevation_deg, el).items():
            reach += wi * wj * table.reach_mps[i, j]
    total, weight = np.zeros(table.accelerations.shape[3:]), 0.0
    for i, wi in weights(table.azimuth_deg, az).items():
        for j, wj in weights(table.elevation_deg, el).items():
            for k, wk in weights(table.speed_fraction, speed / reach).items():
                corner = table.accelerations[i, j, k]
                if wi * wj * wk > 0.0 and np.isfinite(corner).all():
                    total += wi * wj * wk * corner
                    weight += wi * wj * wk
    return total / weight if weight > 1e-9 else None


def test_lookup_is_the_plain_trilinear_interpolation() -> None:
    """On random intents (inside and outside the grid) of a table with holes, the lookup equals
    the interpolation written out plainly (a fast path against a slow obvious one)."""
    table = _table(seed=3, azimuths=(-40.0, -10.0, 0.0, 25.0))
    table.accelerations[1, 0, 1] = np.nan
    table.accelerations[2, 1, 0, 3, 2] = np.inf
    rng = np.random.default_rng(11)
    for _ in range(200):
        az, el = rng.uniform(-50.0, 35.0), rng.uniform(-5.0, 25.0)
        speed = rng.uniform(0.3, 1.1) * 6.5
        got, want = table.lookup(az, el, speed), _slow_lookup(table, az, el, speed)
        assert (got is None) == (want is None)
        if want is not None:
            np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-12 * np.abs(want).max())
        assert table.reach(az, el) == pytest.approx(_reach_bilinear(table, az, el), rel=1e-13)


def _reach_bilinear(table: WarmStartTable, az: float, el: float) -> float:
    """The reach by SciPy's linear grid interpolation, clamped to the grid."""
    from scipy.interpolate import RegularGridInterpolator

    az = float(np.clip(az, table.azimuth_deg[0], table.azimuth_deg[-1]))
    el = float(np.clip(el, table.elevation_deg[0], table.elevation_deg[-1]))
    interpolate = RegularGridInterpolator((table.azimuth_deg, table.elevation_deg), table.reach_mps)
    return float(interpolate([[az, el]])[0])


def test_the_bent_start_is_the_least_norm_change() -> None:
    """The correction added to the first frames is the least-norm solution of the two rejoin
    conditions per joint (by ``lstsq`` on the matrix built from the roll-out itself)."""
    rng = np.random.default_rng(17)
    h, frames = 0.01, 9
    a = rng.normal(scale=40.0, size=(15, 4))
    start0 = np.concatenate([rng.normal(size=4), rng.normal(size=4)])
    start1 = start0 + rng.normal(scale=0.2, size=8)
    bent = adapt_to_start(a, start0, start1, h, frames)
    # the state after `frames` frames per unit acceleration in frame j, from the roll-out
    M = np.zeros((2, frames))
    for j in range(frames):
        unit = np.zeros((frames, 1))
        unit[j] = 1.0
        end = _rollout(unit, np.zeros(2), h)[-1]
        M[:, j] = [end[1], end[0]]  # (velocity, position)
    zero_accel_end = _rollout(np.zeros((frames, 4)), start1 - start0, h)[-1]
    target = -np.vstack([zero_accel_end[4:], zero_accel_end[:4]])
    want, *_ = np.linalg.lstsq(M, target, rcond=None)
    np.testing.assert_allclose(bent[:frames] - a[:frames], want, rtol=0.0, atol=1e-9)
    np.testing.assert_array_equal(bent[frames:], a[frames:])
