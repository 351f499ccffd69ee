"""The thrown ball: its flight, camera-like samples of it, and the throw measured as the study did.

Everything here is a pure function of values. Frames and units: the arm's base frame
(origin at the shoulder centre, x forward, y left, z up), metres, seconds.

The measurement follows the original experiment (its section IV-A): the ball was filmed at 140 FPS,
triangulated, and

- the **direction** is "the slope of the ball trajectory projected onto the xy-plane ...
  approximated by a linear equation using the least squares method". We fit the line by total
  least squares (the principal axis of the xy points, so that a throw at 90 deg is as well
  conditioned as one at 0 deg) and orient it along the motion; ``azimuth_deg`` is measured from
  +x towards +y.
- the **speed** is "the average velocity from the start of the ball throw to the time the ball
  fell". We read this literally as the magnitude of the average *velocity*: the displacement from
  the first to the last sample divided by the time between them (``speed_mps``). Unlike the path
  length it does not grow with camera noise. The average speed along the path
  (``path_speed_mps``) is given too, and so is the **launch** speed and elevation, estimated from
  the first samples by a least-squares fit of a ballistic (constant gravity) arc.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from throwopt.arrays import readonly
from throwopt.errors import ThrowoptError
from throwopt.robot.config import DEFAULT_ARM, GRAVITY_MPS2, ArmConfig

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = [
    "DEFAULT_DRAG",
    "BallDrag",
    "CameraSamples",
    "Flight",
    "MeasurementError",
    "ThrowMeasurement",
    "camera_samples",
    "fly",
    "measure_throw",
    "predict_measurement",
]

#: Fewest camera samples a throw can be measured from (a line and a ballistic arc need a margin).
MIN_SAMPLES = 5


class MeasurementError(ThrowoptError, ValueError):
    """Ball samples that cannot be measured (too few, not finite, time not increasing...)."""


def _frozen(values: object, ndim: int) -> np.ndarray:
    return readonly(values, (-1, 3) if ndim == 2 else None)


@dataclass(frozen=True, slots=True)
class BallDrag:
    """Quadratic air drag on a sphere: ``a_drag = -factor |v| v``.

    Attributes:
        mass_kg: Ball mass [kg] (assumed 60 g).
        radius_m: Ball radius [m] (paper: 68 mm diameter).
        drag_coefficient: Drag coefficient of a smooth rubber ball [-] (about 0.5 below the drag
            crisis, Re ~ 5e4 at 10 m/s).
        air_density_kg_m3: Air density [kg/m^3].
    """

    mass_kg: float = DEFAULT_ARM.ball_mass_kg
    radius_m: float = DEFAULT_ARM.ball_radius_m
    drag_coefficient: float = 0.5
    air_density_kg_m3: float = 1.2

    def __post_init__(self) -> None:
        for name in ("mass_kg", "radius_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"BallDrag.{name}={value} must be finite and > 0")
        for name in ("drag_coefficient", "air_density_kg_m3"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"BallDrag.{name}={value} must be finite and >= 0")

    @classmethod
    def for_arm(cls, arm: ArmConfig, **overrides: float) -> BallDrag:
        """The drag of the ball named in an :class:`ArmConfig` (mass and radius from it)."""
        values = {"mass_kg": arm.ball_mass_kg, "radius_m": arm.ball_radius_m, **overrides}
        return cls(**values)

    @property
    def factor_per_m(self) -> float:
        """``0.5 rho Cd A / m`` [1/m]: the drag deceleration is ``factor |v|^2``."""
        area_m2 = math.pi * self.radius_m**2
        return 0.5 * self.air_density_kg_m3 * self.drag_coefficient * area_m2 / self.mass_kg


DEFAULT_DRAG = BallDrag()
"""The study's ball: rubber, 68 mm, 60 g, Cd 0.5 in air of 1.2 kg/m^3."""


@dataclass(frozen=True, slots=True)
class Flight:
    """A ball's free flight, sampled every ``dt_s`` and ending exactly on the floor.

    Attributes:
        t_s: Times [s], shape (N,); ``t_s[0]`` is the start (the release), ``t_s[-1]`` the landing.
        position_m: Ball centre in the base frame [m], shape (N, 3).
        velocity_mps: Ball velocity in the base frame [m/s], shape (N, 3).
        floor_z_m: Height of the floor in the base frame [m].
        has_landed: ``False`` if ``max_duration_s`` ran out before the floor was reached.
    """

    t_s: np.ndarray
    position_m: np.ndarray = field(repr=False)
    velocity_mps: np.ndarray = field(repr=False)
    floor_z_m: float
    has_landed: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "t_s", _frozen(self.t_s, 1))
        object.__setattr__(self, "position_m", _frozen(self.position_m, 2))
        object.__setattr__(self, "velocity_mps", _frozen(self.velocity_mps, 2))

    @property
    def duration_s(self) -> float:
        """Time from the start to the landing [s]."""
        return float(self.t_s[-1] - self.t_s[0])

    @property
    def landing_position_m(self) -> np.ndarray:
        """Where the ball's centre reaches the floor height [m]."""
        return self.position_m[-1]

    def position_at(self, t_s: np.ndarray) -> np.ndarray:
        """Positions at times inside the flight [m], shape (len(t_s), 3).

        Cubic Hermite interpolation between the stored samples (positions and velocities), exact
        for a drag-free parabola.
        """
        times = np.asarray(t_s, dtype=float).reshape(-1)
        if times.size and (times[0] < self.t_s[0] - 1e-12 or times[-1] > self.t_s[-1] + 1e-12):
            raise ValueError(
                f"times [{times.min():.4f}, {times.max():.4f}] s are outside the flight "
                f"[{self.t_s[0]:.4f}, {self.t_s[-1]:.4f}] s"
            )
        index = np.clip(np.searchsorted(self.t_s, times, side="right") - 1, 0, self.t_s.size - 2)
        t0 = self.t_s[index]
        h = self.t_s[index + 1] - t0
        u = ((times - t0) / h)[:, None]
        h = h[:, None]
        p0, p1 = self.position_m[index], self.position_m[index + 1]
        v0, v1 = self.velocity_mps[index], self.velocity_mps[index + 1]
        h00 = 2 * u**3 - 3 * u**2 + 1
        h10 = u**3 - 2 * u**2 + u
        h01 = -2 * u**3 + 3 * u**2
        h11 = u**3 - u**2
        return h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1


def _vector3(values: object, what: str) -> np.ndarray:
    array = np.asarray(values, dtype=float).reshape(-1)
    if array.size != 3 or not np.all(np.isfinite(array)):
        raise ValueError(f"{what} must be 3 finite numbers [base frame], got {values!r}")
    return array


#: Relative and absolute tolerances of the flight's integration [-], [m and m/s]: positions
#: within 1e-9 m of a solve 100 times tighter, so that the measured direction and speed of a throw
#: move by less than 1e-12 deg and 1e-10 relative.
FLIGHT_RTOL = 1e-11
FLIGHT_ATOL = 1e-13


def fly(
    position_m: object,
    velocity_mps: object,
    *,
    floor_z_m: float,
    drag: BallDrag | None = DEFAULT_DRAG,
    gravity_mps2: float = GRAVITY_MPS2,
    dt_s: float = 1e-3,
    t0_s: float = 0.0,
    max_duration_s: float = 20.0,
) -> Flight:
    """Fly a free ball under gravity and quadratic drag until its centre reaches the floor.

    Integrated by DOP853 (``scipy.integrate.solve_ivp``, tolerances :data:`FLIGHT_RTOL`,
    :data:`FLIGHT_ATOL`; exact for the drag-free parabola) and sampled on its dense output every
    ``dt_s`` from ``t0_s``; the last sample is the floor crossing itself, a terminal event of the
    integration.

    Args:
        position_m: Start position in the base frame [m].
        velocity_mps: Start velocity in the base frame [m/s].
        floor_z_m: Floor height in the base frame [m] (``-shoulder_height_m`` for the arm).
        drag: The ball's drag, or ``None`` for a drag-free flight.
        gravity_mps2: Gravitational acceleration [m/s^2], along -z.
        dt_s: Output step [s].
        t0_s: Time of the start [s].
        max_duration_s: Give up after this long [s] (``Flight.has_landed`` is then ``False``).

    Raises:
        ValueError: non-finite input, ``dt_s <= 0``, or a start below the floor.
    """
    position = _vector3(position_m, "position_m")
    velocity = _vector3(velocity_mps, "velocity_mps")
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"dt_s={dt_s} must be finite and > 0 [s]")
    if not math.isfinite(floor_z_m):
        raise ValueError(f"floor_z_m={floor_z_m} must be finite [m]")
    if position[2] < floor_z_m:
        raise ValueError(f"the ball starts at z={position[2]:.4f} m, below the floor {floor_z_m} m")
    factor = 0.0 if drag is None else drag.factor_per_m
    gravity = np.array([0.0, 0.0, -gravity_mps2])
    steps = max(1, math.ceil(max_duration_s / dt_s))
    times = t0_s + dt_s * np.arange(steps + 1)

    def rate(_t_s: float, state: np.ndarray) -> np.ndarray:
        v = state[3:]
        return np.concatenate((v, gravity - factor * math.sqrt(float(v @ v)) * v))

    def height(_t_s: float, state: np.ndarray) -> float:
        return float(state[2] - floor_z_m)

    height.terminal = True  # type: ignore[attr-defined]
    height.direction = -1  # type: ignore[attr-defined]
    solution = solve_ivp(
        rate,
        (times[0], times[-1]),
        np.concatenate((position, velocity)),
        method="DOP853",
        t_eval=times,
        events=height,
        rtol=FLIGHT_RTOL,
        atol=FLIGHT_ATOL,
    )
    times, states = solution.t, solution.y.T.copy()
    states[0] = np.concatenate((position, velocity))  # the start as given, not interpolated
    has_landed = bool(solution.t_events[0].size)
    if has_landed:
        landing_t_s = float(solution.t_events[0][0])
        landing = np.array(solution.y_events[0][0], dtype=float)
        landing[2] = floor_z_m
        before = times < landing_t_s
        before[0] = True
        times = np.append(times[before], landing_t_s)
        states = np.vstack((states[before], landing))
    else:
        logger.warning(
            "ball did not reach the floor z=%.3f m within %.1f s", floor_z_m, max_duration_s
        )
    return Flight(
        t_s=times,
        position_m=states[:, :3],
        velocity_mps=states[:, 3:],
        floor_z_m=float(floor_z_m),
        has_landed=has_landed,
    )


@dataclass(frozen=True, slots=True)
class CameraSamples:
    """Camera-like samples of a flight: triangulated ball centres at a fixed frame rate.

    Attributes:
        t_s: Sample times [s], shape (M,).
        position_m: Measured ball centres in the base frame [m], shape (M, 3).
        rate_hz: Frame rate [Hz].
    """

    t_s: np.ndarray
    position_m: np.ndarray = field(repr=False)
    rate_hz: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "t_s", _frozen(self.t_s, 1))
        object.__setattr__(self, "position_m", _frozen(self.position_m, 2))


def camera_samples(
    flight: Flight,
    *,
    rate_hz: float = 140.0,
    phase_s: float = 0.0,
    noise_m: float = 0.0,
    rng: np.random.Generator | None = None,
) -> CameraSamples:
    """Sample a flight as the study's cameras did (140 FPS, triangulated 3-D positions).

    Frames are taken at ``flight.t_s[0] + phase_s + k / rate_hz`` up to the landing.

    Args:
        flight: The flight to film.
        rate_hz: Frame rate [Hz].
        phase_s: Delay of the first frame after the start of the flight [s], in ``[0, 1/rate_hz)``.
        noise_m: Standard deviation of independent Gaussian position noise per axis [m].
        rng: Generator for the noise (pass a seeded one for reproducible samples); ``None`` makes
            an unseeded one.

    Raises:
        ValueError: a non-positive rate, a phase outside one frame period, negative noise.
    """
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz={rate_hz} must be finite and > 0 [Hz]")
    period_s = 1.0 / rate_hz
    if not (0.0 <= phase_s < period_s):
        raise ValueError(f"phase_s={phase_s} must be in [0, {period_s:.6f}) s (one frame period)")
    if not (math.isfinite(noise_m) and noise_m >= 0):
        raise ValueError(f"noise_m={noise_m} must be finite and >= 0 [m]")
    start_s = float(flight.t_s[0]) + phase_s
    count = math.floor((float(flight.t_s[-1]) - start_s) * rate_hz + 1e-9) + 1
    times = start_s + period_s * np.arange(max(count, 0))
    positions = flight.position_at(times) if times.size else np.zeros((0, 3))
    if noise_m > 0 and times.size:
        generator = np.random.default_rng() if rng is None else rng
        positions = positions + generator.normal(0.0, noise_m, size=positions.shape)
    return CameraSamples(t_s=times, position_m=positions, rate_hz=float(rate_hz))


@dataclass(frozen=True, slots=True)
class ThrowMeasurement:
    """One throw measured from ball samples, as in the study.

    Attributes:
        azimuth_deg: Direction of the flight's least-squares line in the xy-plane, oriented along
            the motion, from +x towards +y [deg], in (-180, 180].
        speed_mps: The study's speed: |last - first sample| / (time between them) [m/s], the
            magnitude of the average velocity from the start of the throw to the fall.
        path_speed_mps: Path length along the samples / time [m/s] (grows with noise).
        launch_speed_mps: Speed at the first sample from a ballistic fit of the first samples [m/s].
        launch_elevation_deg: Elevation of that launch velocity above the xy-plane [deg].
        launch_velocity_mps: The launch velocity itself, base frame [m/s].
        start_position_m: The first sample [m].
        landing_position_m: The last sample, or with ``floor_z_m`` the fitted arc's floor
            crossing [m].
        duration_s: Time from the first to the last sample [s].
        line_rms_m: RMS distance of the xy samples from the fitted line [m] (how straight).
        sample_count: Number of samples used.
    """

    azimuth_deg: float
    speed_mps: float
    path_speed_mps: float
    launch_speed_mps: float
    launch_elevation_deg: float
    launch_velocity_mps: np.ndarray = field(repr=False)
    start_position_m: np.ndarray = field(repr=False)
    landing_position_m: np.ndarray = field(repr=False)
    duration_s: float
    line_rms_m: float
    sample_count: int

    def __post_init__(self) -> None:
        for name in ("launch_velocity_mps", "start_position_m", "landing_position_m"):
            object.__setattr__(self, name, _frozen(getattr(self, name), 1))


def _ballistic_fit(
    times: np.ndarray, positions: np.ndarray, gravity_mps2: float
) -> tuple[np.ndarray, np.ndarray]:
    """Least squares p(t) = p0 + v0 (t - t0) - g/2 (t - t0)^2 e_z; (p0, v0) at t0 = times[0]."""
    tau = times - times[0]
    corrected = positions.copy()
    corrected[:, 2] += 0.5 * gravity_mps2 * tau**2
    design = np.column_stack([np.ones_like(tau), tau])
    coefficients, *_ = np.linalg.lstsq(design, corrected, rcond=None)
    return coefficients[0], coefficients[1]


def measure_throw(
    samples_t_s: object,
    samples_position_m: object,
    *,
    launch_window_s: float = 0.06,
    floor_z_m: float | None = None,
    gravity_mps2: float = GRAVITY_MPS2,
) -> ThrowMeasurement:
    """Measure a throw from camera samples of the ball's flight, as the study did.

    Args:
        samples_t_s: Sample times [s], strictly increasing, from the release to the fall.
        samples_position_m: Ball centres in the base frame [m], shape (M, 3).
        launch_window_s: Length of the start of the flight used for the launch fit [s] (at least
            the first 3 samples are used).
        floor_z_m: If given, the landing point is extrapolated from the last samples to this floor
            height [m]; otherwise it is the last sample.
        gravity_mps2: Gravity used in the ballistic fits [m/s^2].

    Raises:
        MeasurementError: fewer than 5 samples, shapes that disagree, non-finite values, times not
            strictly increasing, or no horizontal motion (the direction is undefined).
    """
    times = np.asarray(samples_t_s, dtype=float).reshape(-1)
    positions = np.asarray(samples_position_m, dtype=float)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise MeasurementError(f"samples_position_m must have shape (M, 3), got {positions.shape}")
    if positions.shape[0] != times.size:
        raise MeasurementError(
            f"{times.size} sample times but {positions.shape[0]} positions: "
            "give one time per sample"
        )
    if times.size < MIN_SAMPLES:
        raise MeasurementError(
            f"only {times.size} ball samples; measuring a throw needs at least {MIN_SAMPLES} "
            f"(a flight of at least {(MIN_SAMPLES - 1) / 140.0 * 1e3:.0f} ms at 140 Hz)"
        )
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(positions))):
        raise MeasurementError(
            "ball samples contain NaN or infinite values; drop those frames first"
        )
    steps = np.diff(times)
    if np.any(steps <= 0):
        bad = int(np.flatnonzero(steps <= 0)[0])
        raise MeasurementError(
            f"sample times must increase: t[{bad + 1}]={times[bad + 1]:.6f} s "
            f"<= t[{bad}]={times[bad]:.6f} s"
        )
    # Direction: total least squares line through the xy points, oriented along the motion.
    xy = positions[:, :2]
    centred = xy - xy.mean(axis=0)
    _, singular, vt = np.linalg.svd(centred, full_matrices=False)
    axis = vt[0]
    travel = xy[-1] - xy[0]
    if singular[0] < 1e-9 or float(np.linalg.norm(travel)) < 1e-6:
        raise MeasurementError(
            "the ball did not move horizontally (xy travel "
            f"{float(np.linalg.norm(travel)):.2e} m): the throw direction is undefined"
        )
    if float(axis @ travel) < 0:
        axis = -axis
    azimuth_deg = math.degrees(math.atan2(axis[1], axis[0]))
    line_rms_m = float(singular[1] / math.sqrt(times.size)) if singular.size > 1 else 0.0
    # Speed: average velocity from the first to the last sample, and the average path speed.
    duration_s = float(times[-1] - times[0])
    speed_mps = float(np.linalg.norm(positions[-1] - positions[0])) / duration_s
    path_speed_mps = float(np.sum(np.linalg.norm(np.diff(positions, axis=0), axis=1))) / duration_s
    # Launch: ballistic fit of the first samples.
    count = max(3, int(np.searchsorted(times, times[0] + launch_window_s, side="right")))
    _, launch_velocity = _ballistic_fit(times[:count], positions[:count], gravity_mps2)
    launch_speed = float(np.linalg.norm(launch_velocity))
    horizontal = float(np.linalg.norm(launch_velocity[:2]))
    launch_elevation_deg = math.degrees(math.atan2(float(launch_velocity[2]), horizontal))
    landing = positions[-1].copy()
    if floor_z_m is not None:
        landing = _extrapolate_to_floor(times, positions, float(floor_z_m), gravity_mps2)
    return ThrowMeasurement(
        azimuth_deg=azimuth_deg,
        speed_mps=speed_mps,
        path_speed_mps=path_speed_mps,
        launch_speed_mps=launch_speed,
        launch_elevation_deg=launch_elevation_deg,
        launch_velocity_mps=launch_velocity,
        start_position_m=positions[0],
        landing_position_m=landing,
        duration_s=duration_s,
        line_rms_m=line_rms_m,
        sample_count=int(times.size),
    )


def _extrapolate_to_floor(
    times: np.ndarray, positions: np.ndarray, floor_z_m: float, gravity_mps2: float
) -> np.ndarray:
    """Fit a ballistic arc to the last samples and follow it down to the floor height."""
    count = min(times.size, 5)
    tail_t, tail_p = times[-count:], positions[-count:]
    p0, v0 = _ballistic_fit(tail_t, tail_p, gravity_mps2)
    # z(tau) = p0z + v0z tau - g/2 tau^2 = floor, the later root.
    a, b, c = -0.5 * gravity_mps2, float(v0[2]), float(p0[2]) - floor_z_m
    disc = b * b - 4 * a * c
    if gravity_mps2 <= 0 or disc < 0:
        return positions[-1].copy()
    tau = (-b - math.sqrt(disc)) / (2 * a)
    landing = p0 + v0 * tau
    landing[2] = floor_z_m
    return landing


def predict_measurement(
    release_position_m: object,
    release_velocity_mps: object,
    floor_z_m: float,
    *,
    drag: BallDrag | None = DEFAULT_DRAG,
    rate_hz: float = 140.0,
    phase_s: float = 0.0,
    dt_s: float = 1e-3,
) -> ThrowMeasurement:
    """What the cameras would measure for an ideal ball released at a planned state.

    Flies the ball from the release (base frame, [m] and [m/s]) to the floor ``floor_z_m`` [m],
    films it noise-free at ``rate_hz`` and measures it with :func:`measure_throw`: the figure to
    compare an executed throw's measurement with ("where the plan aimed").
    """
    flight = fly(
        release_position_m, release_velocity_mps, floor_z_m=floor_z_m, drag=drag, dt_s=dt_s
    )
    samples = camera_samples(flight, rate_hz=rate_hz, phase_s=phase_s)
    return measure_throw(samples.t_s, samples.position_m, floor_z_m=floor_z_m)
