"""Tests of throwopt.sim.ball: the flight against closed forms and a fine implicit ODE solve, the
camera, and the study's measurement recovering known directions and speeds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from throwopt.robot.config import GRAVITY_MPS2
from throwopt.sim.ball import (
    DEFAULT_DRAG,
    BallDrag,
    MeasurementError,
    camera_samples,
    fly,
    measure_throw,
    predict_measurement,
)

FLOOR_Z_M = -1.2
START_M = np.array([0.3, -0.1, 0.4])


def _velocity(speed_mps: float, azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    return speed_mps * np.array(
        [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
    )


def _parabola(p0: np.ndarray, v0: np.ndarray, t: object) -> np.ndarray:
    times = np.asarray(t, dtype=float)[:, None]
    return p0 + v0 * times + 0.5 * np.array([0.0, 0.0, -GRAVITY_MPS2]) * times**2


def test_drag_free_flight_is_the_analytic_parabola() -> None:
    v0 = _velocity(6.0, 20.0, 35.0)
    flight = fly(START_M, v0, floor_z_m=FLOOR_Z_M, drag=None, dt_s=1e-3)
    np.testing.assert_allclose(flight.position_m, _parabola(START_M, v0, flight.t_s), atol=1e-10)
    # Landing: the later root of z0 + vz t - g t^2 / 2 = floor.
    a, b, c = -0.5 * GRAVITY_MPS2, v0[2], START_M[2] - FLOOR_Z_M
    t_land = (-b - math.sqrt(b * b - 4 * a * c)) / (2 * a)
    assert flight.has_landed
    assert flight.t_s[-1] == pytest.approx(t_land, abs=1e-9)
    assert flight.landing_position_m[2] == FLOOR_Z_M
    np.testing.assert_allclose(
        flight.landing_position_m, _parabola(START_M, v0, [t_land])[0], atol=1e-9
    )
    # Interpolation between samples is exact for the parabola too.
    times = np.linspace(0.0, t_land, 37)
    np.testing.assert_allclose(flight.position_at(times), _parabola(START_M, v0, times), atol=1e-10)


def test_drag_flight_matches_a_fine_ode_solve_and_slows_the_ball() -> None:
    v0 = _velocity(10.0, -30.0, 25.0)
    factor = DEFAULT_DRAG.factor_per_m
    # factor = rho Cd pi r^2 / (2 m), computed by hand: 1.2 * 0.5 * pi * 0.034^2 / (2 * 0.06).
    assert factor == pytest.approx(1.2 * 0.5 * math.pi * 0.034**2 / 0.12, rel=1e-12)
    flight = fly(START_M, v0, floor_z_m=FLOOR_Z_M, dt_s=1e-3)

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        v = y[3:]
        return np.concatenate([v, [0.0, 0.0, -GRAVITY_MPS2] - factor * np.linalg.norm(v) * v])

    def floor(_t: float, y: np.ndarray) -> float:
        return float(y[2] - FLOOR_Z_M)

    floor.terminal = True  # type: ignore[attr-defined]
    floor.direction = -1  # type: ignore[attr-defined]
    # An implicit method, independent of the flight's explicit DOP853.
    reference = solve_ivp(
        rhs,
        (0.0, 5.0),
        np.concatenate([START_M, v0]),
        method="Radau",
        rtol=1e-12,
        atol=1e-12,
        events=floor,
        dense_output=True,
    )
    t_land = float(reference.t_events[0][0])
    assert flight.t_s[-1] == pytest.approx(t_land, abs=1e-8)
    inner = flight.t_s[:-1]
    np.testing.assert_allclose(flight.position_m[:-1], reference.sol(inner)[:3].T, atol=1e-8)
    np.testing.assert_allclose(flight.landing_position_m, reference.y_events[0][0][:3], atol=1e-8)
    # Filmed and measured, the throw is the reference's to 1e-9 deg and 1e-9 relative.
    samples = camera_samples(flight)
    measured = measure_throw(samples.t_s, samples.position_m)
    exact = measure_throw(samples.t_s, reference.sol(samples.t_s)[:3].T)
    assert abs(measured.azimuth_deg - exact.azimuth_deg) < 1e-9, (measured, exact)
    assert measured.speed_mps == pytest.approx(exact.speed_mps, rel=1e-9)
    drag_free = fly(START_M, v0, floor_z_m=FLOOR_Z_M, drag=None)
    horizontal = np.linalg.norm(flight.landing_position_m[:2] - START_M[:2])
    horizontal_free = np.linalg.norm(drag_free.landing_position_m[:2] - START_M[:2])
    assert horizontal < 0.97 * horizontal_free, (horizontal, horizontal_free)
    assert np.linalg.norm(flight.velocity_mps[-1]) < np.linalg.norm(drag_free.velocity_mps[-1])


def test_camera_samples_are_at_the_frame_rate_on_the_flight() -> None:
    flight = fly(START_M, _velocity(5.0, 10.0, 30.0), floor_z_m=FLOOR_Z_M, drag=None)
    samples = camera_samples(flight, rate_hz=140.0, phase_s=0.003)
    assert samples.t_s[0] == pytest.approx(0.003, abs=1e-12)
    np.testing.assert_allclose(np.diff(samples.t_s), 1 / 140.0, atol=1e-12)
    assert samples.t_s[-1] <= flight.t_s[-1] < samples.t_s[-1] + 1 / 140.0
    np.testing.assert_allclose(
        samples.position_m, _parabola(START_M, flight.velocity_mps[0], samples.t_s), atol=1e-10
    )
    noisy = camera_samples(flight, noise_m=0.002, rng=np.random.default_rng(7))
    clean = camera_samples(flight)
    error = noisy.position_m - clean.position_m
    assert 0.0015 < float(np.std(error)) < 0.0025
    with pytest.raises(ValueError, match="phase_s"):
        camera_samples(flight, phase_s=0.01)


@pytest.mark.parametrize("azimuth_deg", [0.0, 25.0, 90.0, -135.0, 180.0])
def test_measurement_recovers_direction_and_speed_noise_free(azimuth_deg: float) -> None:
    v0 = _velocity(7.0, azimuth_deg, 30.0)
    flight = fly(START_M, v0, floor_z_m=FLOOR_Z_M, drag=None)
    samples = camera_samples(flight)
    result = measure_throw(samples.t_s, samples.position_m)
    wrapped = (result.azimuth_deg - azimuth_deg + 180.0) % 360.0 - 180.0
    assert abs(wrapped) < 1e-9
    # The study's speed: |p(last) - p(first)| / (t_last - t_first), here from the closed form.
    t0, t1 = samples.t_s[0], samples.t_s[-1]
    p0, p1 = _parabola(START_M, v0, np.array([t0, t1]))
    assert result.speed_mps == pytest.approx(np.linalg.norm(p1 - p0) / (t1 - t0), rel=1e-9)
    assert result.launch_speed_mps == pytest.approx(7.0, rel=1e-9)
    assert result.launch_elevation_deg == pytest.approx(30.0, abs=1e-8)
    assert result.path_speed_mps >= result.speed_mps
    assert result.line_rms_m < 1e-9


def test_measurement_with_camera_noise() -> None:
    rng = np.random.default_rng(2024)
    for azimuth_deg in (-20.0, 5.0, 40.0):
        v0 = _velocity(8.0, azimuth_deg, 20.0)
        flight = fly(START_M, v0, floor_z_m=FLOOR_Z_M)
        clean = camera_samples(flight)
        exact = measure_throw(clean.t_s, clean.position_m)
        noisy = camera_samples(flight, noise_m=0.003, rng=rng)
        result = measure_throw(noisy.t_s, noisy.position_m)
        assert abs(result.azimuth_deg - azimuth_deg) < 0.5, result
        assert result.speed_mps == pytest.approx(exact.speed_mps, rel=0.01)
        assert result.launch_speed_mps == pytest.approx(8.0, rel=0.05)
        assert result.line_rms_m == pytest.approx(0.003, rel=0.5)


def test_launch_fit_with_drag_is_close_to_the_true_launch() -> None:
    flight = fly(START_M, _velocity(10.0, 0.0, 30.0), floor_z_m=FLOOR_Z_M)
    samples = camera_samples(flight)
    result = measure_throw(samples.t_s, samples.position_m)
    assert result.launch_speed_mps == pytest.approx(10.0, rel=0.02)
    assert result.launch_elevation_deg == pytest.approx(30.0, abs=1.0)
    assert result.speed_mps < result.launch_speed_mps  # gravity and drag slow the average


def test_few_samples_and_bad_input_raise_clear_errors() -> None:
    t = np.arange(4) / 140.0
    p = np.column_stack([t, 0 * t, 0 * t])
    with pytest.raises(MeasurementError, match="at least 5"):
        measure_throw(t, p)
    t = np.arange(8) / 140.0
    p = np.column_stack([t, 0 * t, -t])
    with pytest.raises(MeasurementError, match="increase"):
        measure_throw(t[::-1], p)
    with pytest.raises(MeasurementError, match="shape"):
        measure_throw(t, p[:, :2])
    with pytest.raises(MeasurementError, match="positions"):
        measure_throw(t[:-1], p)
    p_nan = p.copy()
    p_nan[3, 1] = np.nan
    with pytest.raises(MeasurementError, match="NaN"):
        measure_throw(t, p_nan)
    vertical = np.column_stack([0 * t, 0 * t, -t])
    with pytest.raises(MeasurementError, match="horizontally"):
        measure_throw(t, vertical)


def test_landing_extrapolated_to_the_floor() -> None:
    v0 = _velocity(6.0, 15.0, 40.0)
    flight = fly(START_M, v0, floor_z_m=FLOOR_Z_M, drag=None)
    samples = camera_samples(flight, phase_s=0.002)
    last = measure_throw(samples.t_s, samples.position_m)
    landed = measure_throw(samples.t_s, samples.position_m, floor_z_m=FLOOR_Z_M)
    np.testing.assert_allclose(landed.landing_position_m, flight.landing_position_m, atol=1e-9)
    assert np.linalg.norm(last.landing_position_m - flight.landing_position_m) > 1e-3


def test_predict_measurement_is_fly_film_measure() -> None:
    v0 = _velocity(9.0, 12.0, 28.0)
    predicted = predict_measurement(START_M, v0, FLOOR_Z_M)
    flight = fly(START_M, v0, floor_z_m=FLOOR_Z_M, drag=DEFAULT_DRAG)
    samples = camera_samples(flight)
    measured = measure_throw(samples.t_s, samples.position_m, floor_z_m=FLOOR_Z_M)
    assert predicted.azimuth_deg == measured.azimuth_deg
    assert predicted.speed_mps == measured.speed_mps
    np.testing.assert_array_equal(predicted.landing_position_m, measured.landing_position_m)
    assert predicted.azimuth_deg == pytest.approx(
        12.0, abs=1e-9
    )  # drag stays in the vertical plane
    heavier = predict_measurement(START_M, v0, FLOOR_Z_M, drag=BallDrag(mass_kg=0.6))
    assert heavier.speed_mps > predicted.speed_mps  # less drag deceleration per unit mass
