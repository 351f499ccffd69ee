"""Per-operator calibration: one person's recordings -> their :class:`OperatorProfile`.

The input is one person's recordings: the first starts with the arm hanging still (at least
``min_still_s``; the others need no still period), and together they hold a handful of practice
throws, thrown as the person means them. :func:`calibrate` then

1. **finds the still arm** at the start of the first recording: the stretch over which the hand
   stays within ``still_tolerance_m`` of where it starts. Over it the segment orientations give
   the retargeting's :class:`~throwopt.operator.retarget.Calibration` (the arm must also hang:
   ``Calibration.from_still``'s tilt check) and the forward direction
   (:func:`~throwopt.operator.retarget.learn_forward_azimuth_deg`);
2. **measures the segment lengths** of every recording (median shoulder-elbow and elbow-hand
   distances). A recording whose lengths differ from the first's by more than
   ``max_length_change_m`` is refused as another person's. On the real pitches the lengths of
   one person's recordings agree within 0.010 m, two persons' differ by 0.042 m (upper arm) and
   more, hence 0.025 m;
3. **finds the practice throws** (:func:`~throwopt.operator.calibrate_measure.throws_of`):
   peaks of hand speed of at least ``min_throw_speed_mps`` (the largest within +-0.4 s) whose
   hand was above the shoulder in the 0.4 s before (overhand), whose elbow extended by at least
   ``min_elbow_extension_deg`` and whose fast-phase displacement points within
   ``max_candidate_azimuth_deg`` of the still arm's forward; of those, the ones within
   ``max_throw_azimuth_deg`` of their centre (the wind-up's backward swing is left out). Other
   motions are left out and listed in the :class:`CalibrationResult`;
4. **measures each throw** in the forward frame (the hand speed is the peak meter's estimator, a
   centred cubic over +-25 ms; :mod:`throwopt.operator.handpeak`): its peak speed, its duration,
   the fastest it moved while the start rules' postures held (hand behind the elbow, raised,
   moving forward), the elbow's end flexion and extension, the lag of the elbow's extension
   behind the upper arm's swing, and the turn of the path;
5. **fits** the detector's settings (:func:`fit_detector_settings`) and the speed range, and
   keeps of the fitted settings only those that forecast the practice throws clearly better
   than the defaults (:mod:`throwopt.operator.calibrate_select`);
6. **picks the person's forecast model** (one clock, two clocks, or the default's choice per
   throw) by the practice throws' held-out score once corrected
   (:mod:`throwopt.operator.calibrate_model`);
7. **fits the person's forecast correction** (a speed scale, an azimuth and an elevation
   offset) on the first forecasts of the practice throws with the kept settings and model,
   each kept only when it helps the throws it was not fitted on (leave-one-out,
   :mod:`throwopt.operator.calibrate_correct`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from throwopt.errors import ConfigError, RecordingError
from throwopt.operator.calibrate_correct import CorrectionFit
from throwopt.operator.calibrate_measure import (
    PracticeThrow,
    first_posture_height_m,
    throws_of,
    wrap_deg,
)
from throwopt.operator.calibrate_model import ModelSelection, select_model
from throwopt.operator.calibrate_select import ThrowTarget, select_settings
from throwopt.operator.config import DetectorConfig
from throwopt.operator.profile import OperatorProfile, ThrowStyle
from throwopt.operator.recording import Recording
from throwopt.operator.retarget import Calibration, learn_forward_azimuth_deg

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = [
    "CalibrationResult",
    "CalibrationSettings",
    "PracticeThrow",
    "calibrate",
    "fit",
    "fit_detector_settings",
    "segment_lengths_m",
    "still_duration_s",
]


@dataclass(frozen=True, slots=True)
class CalibrationSettings:
    """What :func:`calibrate` takes as a throw, a still arm and the same person.

    Attributes:
        min_throws: Fewest practice throws a profile is fitted on.
        min_still_s: Shortest still arm at the start of the first recording [s].
        still_tolerance_m: The still arm's hand stays this close to where it starts [m].
        max_length_change_m: Largest change of a segment length from the first recording's [m]
            before a recording counts as another person's.
        min_throw_speed_mps: A throw's peak hand speed is at least this [m/s] (a slow rehearsal
            of the motion is not a throw).
        min_elbow_extension_deg: A throw extends the elbow by at least this [deg], from its
            largest flexion in the 0.4 s before the peak to its smallest in the
            ``max(0.6 T, 0.1 s)`` after (the real pitches: 50-107 deg; the generator's throws,
            3-18 m/s, every family: 64 deg and more; its waves and head scratches extend up to
            61 deg, so this keeps only what does not extend the elbow at all out).
        max_candidate_azimuth_deg: A throw candidate's direction is within this of the still
            arm's forward direction [deg] (the front half-plane) ...
        max_throw_azimuth_deg: ... and a throw's within this of the centre of the candidates'
            directions [deg] (the wind-up's backward swing is left out).
        start_speed_share: The fitted start speed is this share of the slowest throw's fastest
            speed while the start postures held (the detector's causal velocity lags the
            centred one, and the person's next throw may be slower).
        min_start_speed_mps: The fitted start speed is at least this [m/s].
        hand_height_share: The fitted hand-height rule is this share of the lowest height above
            the shoulder at which a practice throw first met the fitted start rules.
        extension_share: The end rule's hand-elbow distance in the xy-plane, as a share of the
            forearm (the default 0.12 m is 0.44 of a 0.27 m forearm).
        selection_margin: A fitted setting is kept when it lowers the practice throws' mean
            forecast score by at least this much (:mod:`throwopt.operator.calibrate_select`).
        model_margin: Another forecast model is kept when it lowers the practice throws'
            held-out score, corrected, by at least this much
            (:mod:`throwopt.operator.calibrate_model`).
    """

    min_throws: int = 5
    min_still_s: float = 0.5
    still_tolerance_m: float = 0.02
    max_length_change_m: float = 0.025
    min_throw_speed_mps: float = 2.0
    min_elbow_extension_deg: float = 30.0
    max_candidate_azimuth_deg: float = 90.0
    max_throw_azimuth_deg: float = 60.0
    start_speed_share: float = 0.5
    min_start_speed_mps: float = 1.0
    hand_height_share: float = 0.4
    extension_share: float = 0.45
    selection_margin: float = 0.15
    model_margin: float = 0.15

    def __post_init__(self) -> None:
        if not (isinstance(self.min_throws, int) and self.min_throws >= 1):
            raise ConfigError(f"min_throws={self.min_throws!r} must be an int >= 1")
        for item in dataclasses.fields(self):
            value = getattr(self, item.name)
            if item.name != "min_throws" and not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"CalibrationSettings.{item.name}={value!r} must be > 0")


@dataclass(frozen=True, slots=True)
class CalibrationResult:
    """The profile and what it was fitted on (``throwopt calibrate --json``)."""

    profile: OperatorProfile
    throws: tuple[PracticeThrow, ...]
    rejected: tuple[str, ...]
    still_s: float
    segment_lengths_m: tuple[tuple[str, float, float], ...]
    selection: tuple[tuple[str, float, int, bool], ...] = ()
    correction: CorrectionFit | None = None
    model: ModelSelection | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            "profile": self.profile.to_json(),
            "still_s": self.still_s,
            "selection": [
                {"trial": n, "mean_score": s, "within_bar": c, "kept": k}
                for n, s, c, k in self.selection
            ],
            "correction": None if self.correction is None else self.correction.to_json(),
            "model": None if self.model is None else self.model.to_json(),
            "segment_lengths_m": [
                {"source": s, "upper_arm_m": u, "forearm_m": f}
                for s, u, f in self.segment_lengths_m
            ],
            "throws": [dataclasses.asdict(t) for t in self.throws],
            "rejected": list(self.rejected),
        }


# ------------------------------------------------------------------------------ measurements
def still_duration_s(
    recording: Recording, *, tolerance_m: float = 0.02, reference_s: float = 0.1
) -> float:
    """How long the hand stays within ``tolerance_m`` [m] of its mean position over the first
    ``reference_s`` [s] of ``recording`` (occluded hand samples are skipped) [s]; 0 when the
    hand is not seen at the start."""
    t, hand = recording.t_s, recording.hand_m
    if len(recording) == 0:
        return 0.0
    seen = ~np.isnan(hand[:, 0])
    first = seen & (t <= t[0] + reference_s)
    if not np.any(first):
        return 0.0
    distance = np.linalg.norm(hand - hand[first].mean(axis=0), axis=1)
    away = np.flatnonzero(seen & (distance > tolerance_m))
    end = len(t) - 1 if not away.size else int(away[0]) - 1
    return float(t[max(end, 0)] - t[0])


def segment_lengths_m(recording: Recording) -> tuple[float, float]:
    """Median shoulder-elbow and elbow-hand distances over the frames that show all three [m].

    Raises:
        RecordingError: no frame shows the shoulder, the elbow and the hand.
    """
    upper = np.linalg.norm(recording.elbow_m - recording.shoulder_m, axis=1)
    fore = np.linalg.norm(recording.hand_m - recording.elbow_m, axis=1)
    both = np.isfinite(upper) & np.isfinite(fore)
    if not np.any(both):
        raise RecordingError(
            "no frame shows the shoulder, the elbow and the hand: the segment lengths cannot be "
            "measured",
            path=recording.source,
        )
    return float(np.median(upper[both])), float(np.median(fore[both]))


# ----------------------------------------------------------------------------------- fitting
def fit_detector_settings(
    throws: Sequence[PracticeThrow],
    settings: CalibrationSettings,
    base: DetectorConfig,
    lowest_height_m: float = math.nan,
) -> list[tuple[str, dict[str, float | int], float]]:
    """The detector settings measured on a person's practice throws, in the groups
    :func:`~throwopt.operator.calibrate_select.select_settings` tries, each with the margin it
    must lower the practice score by (``settings.selection_margin``; ``docs/calibration.md``):
    ``"start rules"`` (``min_start_speed_mps`` and ``min_hand_height_m``, each only where it is
    above ``base``'s: a lower one would let a fast wave start a throw; a raised one can miss a
    slower next throw, so it too must help), ``"duration"`` and ``"elbow end"``.
    ``lowest_height_m``: the lowest height
    of the hand above the shoulder at which a practice throw first met the start rules [m].
    Only fields ``base`` has are set; a quantity no throw measured is left out."""
    known = {item.name for item in dataclasses.fields(DetectorConfig)}
    margin = settings.selection_margin
    start_rules: dict[str, float | int] = {}
    postures = [t.posture_speed_mps for t in throws if math.isfinite(t.posture_speed_mps)]
    if postures:
        start = max(settings.start_speed_share * min(postures), settings.min_start_speed_mps)
        if start > base.min_start_speed_mps:
            start_rules["min_start_speed_mps"] = round(start, 3)
    height = settings.hand_height_share * lowest_height_m
    if math.isfinite(height) and height > base.min_hand_height_m:
        start_rules["min_hand_height_m"] = round(height, 4)
    log_t = np.log([t.duration_s for t in throws])
    prior = float(np.exp(np.mean(log_t)))
    duration = {
        "arm_prior_duration_s": float(
            np.clip(prior, base.arm_min_duration_s, base.arm_max_duration_s)
        ),
        "arm_log_duration_sigma": max(0.25, 2.0 * float(np.std(log_t))),
        "prior_duration_s": float(np.clip(prior, base.min_duration_s, base.max_duration_s)),
    }
    ends = np.array([t.elbow_end_deg for t in throws])
    elbow = {
        "arm_elbow_end_deg": float(np.median(ends)),
        "arm_elbow_end_sigma_deg": max(10.0, 2.0 * float(np.std(ends))),
    }
    groups: list[tuple[str, dict[str, float | int], float]] = [
        ("start rules", start_rules, margin),
        ("duration", duration, margin),
        ("elbow end", elbow, margin),
    ]
    return [(n, {k: v for k, v in g.items() if k in known}, m) for n, g, m in groups]


def _circular_mean_deg(angles_deg: Sequence[float], weights: Sequence[float]) -> float:
    a = np.radians(np.asarray(angles_deg, dtype=float))
    w = np.asarray(weights, dtype=float)
    return math.degrees(math.atan2(float(w @ np.sin(a)), float(w @ np.cos(a))))


def _throws_about_centre(
    candidates: list[PracticeThrow], settings: CalibrationSettings
) -> tuple[list[PracticeThrow], list[str], float]:
    """The candidates within ``max_throw_azimuth_deg`` of their centre, the others (one line
    each), and the centre [deg] (from the still arm's forward): the candidate whose
    neighbourhood holds the most peak speed, then the speed-weighted mean direction of that
    neighbourhood."""
    if not candidates:
        return [], [], 0.0
    limit = settings.max_throw_azimuth_deg

    def near(centre: float) -> list[PracticeThrow]:
        return [c for c in candidates if abs(wrap_deg(c.azimuth_deg - centre)) <= limit]

    seed = max(candidates, key=lambda c: sum(n.peak_speed_mps for n in near(c.azimuth_deg)))
    group = near(seed.azimuth_deg)
    centre = _circular_mean_deg([c.azimuth_deg for c in group], [c.peak_speed_mps for c in group])
    kept = near(centre)
    left = [
        f"{c.source or 'recording'} at {c.t_peak_s:.3f} s: {c.peak_speed_mps:.1f} m/s towards "
        f"{c.azimuth_deg:+.0f} deg, {limit:g} deg or more off the throws' {centre:+.0f} deg"
        for c in candidates
        if c not in kept
    ]
    return kept, left, centre


def fit(
    recordings: Sequence[Recording],
    *,
    settings: CalibrationSettings | None = None,
    base: DetectorConfig | None = None,
) -> CalibrationResult:
    """Calibrate one person from ``recordings`` (see the module docstring).

    Raises:
        RecordingError: no recordings; no still hanging arm at the start of the first; a
            recording without the three joint centres, or of another person (segment lengths);
            fewer than ``settings.min_throws`` practice throws (the message says how many were
            found).
    """
    settings = settings if settings is not None else CalibrationSettings()
    base = base if base is not None else DetectorConfig()
    if not recordings:
        raise RecordingError("calibration needs at least one recording")
    first = recordings[0]
    name = first.source or "the first recording"
    still = still_duration_s(first, tolerance_m=settings.still_tolerance_m)
    if still < settings.min_still_s:
        raise RecordingError(
            f"no still arm at the start: the hand stays within {settings.still_tolerance_m} m "
            f"for {still:.2f} s, the first recording must start with the arm hanging still for "
            f"at least {settings.min_still_s} s",
            path=name,
        )
    try:
        calibration = Calibration.from_still(
            first, duration_s=still, max_motion_m=2.0 * settings.still_tolerance_m
        )
        forward = learn_forward_azimuth_deg(first, still_s=still)
    except RecordingError as exc:
        raise RecordingError(
            f"no still hanging arm at the start of the first recording: {exc}"
        ) from exc
    lengths = [(r.source, *segment_lengths_m(r)) for r in recordings]
    _, upper0, fore0 = lengths[0]
    for source, upper, fore in lengths[1:]:
        for segment, value, reference in (("upper arm", upper, upper0), ("forearm", fore, fore0)):
            if abs(value - reference) > settings.max_length_change_m:
                raise RecordingError(
                    f"{segment} {value:.3f} m against {reference:.3f} m in {name}: a recording "
                    f"of another person? (one person's segment lengths agree within "
                    f"{settings.max_length_change_m} m)",
                    path=source or "recording",
                )
    candidates: list[PracticeThrow] = []
    recording_of: dict[int, Recording] = {}  # id of a candidate -> its recording
    rejected: list[str] = []
    for recording in recordings:
        try:
            found, left_out = throws_of(
                recording,
                forward,
                base,
                settings.min_throw_speed_mps,
                settings.max_candidate_azimuth_deg,
                settings.min_elbow_extension_deg,
            )
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
            raise RecordingError(
                f"its motions could not be measured ({exc})", path=recording.source or "recording"
            ) from exc
        candidates += found
        recording_of.update((id(c), recording) for c in found)
        rejected += left_out
    throws, off_centre, centre = _throws_about_centre(candidates, settings)
    rejected += off_centre
    if len(throws) < settings.min_throws:
        raise RecordingError(
            f"too few throws: {len(throws)} practice throw(s) found in {len(recordings)} "
            f"recording(s), calibration needs at least {settings.min_throws} (a throw: a "
            f"forward, overhand hand-speed peak of at least {settings.min_throw_speed_mps} m/s "
            f"whose elbow extends by {settings.min_elbow_extension_deg:g} deg or more)"
        )
    all_upper = np.concatenate(
        [np.linalg.norm(r.elbow_m - r.shoulder_m, axis=1) for r in recordings]
    )
    all_fore = np.concatenate([np.linalg.norm(r.hand_m - r.elbow_m, axis=1) for r in recordings])
    both = np.isfinite(all_upper) & np.isfinite(all_fore)
    upper_m, forearm_m = float(np.median(all_upper[both])), float(np.median(all_fore[both]))
    postures = [t.posture_speed_mps for t in throws if math.isfinite(t.posture_speed_mps)]
    start_speed = max(
        base.min_start_speed_mps,
        settings.start_speed_share * min(postures) if postures else 0.0,
    )
    fitted = dataclasses.replace(base, min_start_speed_mps=start_speed)
    heights = [
        first_posture_height_m(recording_of[id(t)], forward, fitted, t.t_peak_s) for t in throws
    ]
    heights = [h for h in heights if math.isfinite(h)]
    groups = fit_detector_settings(throws, settings, base, min(heights) if heights else math.nan)
    targets = [
        ThrowTarget.of(
            recording_of[id(t)],
            t.t_peak_s,
            t.peak_speed_mps,
            forward + t.azimuth_deg,
            t.duration_s,
            t.elevation_deg,
        )
        for t in throws
    ]
    forward_candidates = [forward, wrap_deg(forward + centre)]
    selection = select_settings(targets, base, forward_candidates, groups)
    detector = dict(selection.settings)
    model = select_model(targets, dataclasses.replace(base, **detector), settings.model_margin)
    detector.update(model.settings)
    correction = model.correction
    detector.update(correction.settings)
    if "forward_azimuth_deg" in {item.name for item in dataclasses.fields(DetectorConfig)}:
        # the forward direction the forecast was best with (the defaults' unless one helped)
        detector.setdefault("forward_azimuth_deg", base.forward_azimuth_deg)
    peaks = [t.peak_speed_mps for t in throws]
    start_speed = float(detector.get("min_start_speed_mps", base.min_start_speed_mps))
    lags = [t.distal_lag_s for t in throws if math.isfinite(t.distal_lag_s)]
    log_t = np.log([t.duration_s for t in throws])
    style = ThrowStyle(
        duration_s=float(np.exp(np.mean(log_t))),
        log_duration_sd=float(np.std(log_t)),
        elbow_end_deg=float(np.median([t.elbow_end_deg for t in throws])),
        elbow_end_sd_deg=float(np.std([t.elbow_end_deg for t in throws])),
        distal_lag_s=float(np.median(lags)) if lags else 0.0,
        path_turn_deg=float(np.median([t.path_turn_deg for t in throws])),
        speed_gain=float(np.median(peaks)) / start_speed,
    )
    profile = OperatorProfile(
        upper_arm_m=upper_m,
        forearm_m=forearm_m,
        ua_quat_wxyz=_quaternion(calibration.ua_rotation),
        fa_quat_wxyz=_quaternion(calibration.fa_rotation),
        forward_azimuth_deg=forward,
        min_hand_speed_mps=float(min(peaks)),
        max_hand_speed_mps=float(max(peaks)),
        throw_count=len(throws),
        style=style,
        detector=detector,
        sources=tuple(r.source for r in recordings),
    )
    logger.info("calibrated on %d throws (%d motions left out)", len(throws), len(rejected))
    return CalibrationResult(
        profile,
        tuple(throws),
        tuple(rejected),
        still,
        tuple(lengths),
        selection.trials,
        correction,
        model,
    )


def calibrate(
    recordings: Sequence[Recording],
    *,
    settings: CalibrationSettings | None = None,
    base: DetectorConfig | None = None,
) -> OperatorProfile:
    """The profile of the person in ``recordings`` (:func:`fit`'s, without the measurements)."""
    return fit(recordings, settings=settings, base=base).profile


def _quaternion(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    m = np.asarray(rotation, dtype=float)
    trace = float(np.trace(m))
    candidates = [trace, m[0, 0], m[1, 1], m[2, 2]]
    i = int(np.argmax(candidates))
    if i == 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    elif i == 1:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
    elif i == 2:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
    sign = -1.0 if q[0] < 0.0 else 1.0
    w, x, y, z = (sign * float(v) for v in q)
    return (w, x, y, z)
