"""One operator's profile: what :func:`throwopt.operator.calibrate.calibrate` learned from their
recordings, as a frozen value and a versioned JSON file (``docs/calibration.md`` documents each
field).

A profile holds the segment calibration (the hanging arm's segment orientations and the segment
lengths), the forward direction, the person's range of peak hand speeds, how they throw
(:class:`ThrowStyle`) and the detector settings fitted to them (``detector``: DetectorConfig
field names and values, the person's forecast correction among them:
``forecast_speed_scale``, ``forecast_azimuth_offset_deg``, ``forecast_elevation_offset_deg``,
``forecast_correction_lead_s``; a profile without them forecasts uncorrected). :meth:`OperatorProfile.detector_config` lays those settings over a base
:class:`~throwopt.operator.config.DetectorConfig`; a field the running code does not have is
skipped with a warning (the detector's fields change between versions, the profile file does
not).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from throwopt.errors import ConfigError
from throwopt.operator.config import DetectorConfig
from throwopt.operator.retarget import Calibration, is_rotation

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = [
    "PROFILE_FORMAT",
    "PROFILE_VERSION",
    "OperatorProfile",
    "ThrowStyle",
    "read_profile",
    "write_profile",
]

#: The ``"format"`` entry of every profile file.
PROFILE_FORMAT = "throwopt-operator-profile"
#: The profile file's version; a file of another version is refused.
PROFILE_VERSION = 1


@dataclass(frozen=True, slots=True)
class ThrowStyle:
    """How the person throws, measured on their practice throws (medians over the throws).

    Attributes:
        duration_s: Geometric mean of the fast phase's duration ``T`` [s]: the width of the
            hand's speed bell at half its peak divided by 0.541 (the half-peak width of a
            minimum-jerk speed profile, in units of its duration).
        log_duration_sd: Standard deviation of ``ln T`` over the throws.
        elbow_end_deg: The elbow flexion the extension ends at [deg] (0 = straight): its
            smallest flexion from the hand's peak to ``0.6 T`` after it.
        elbow_end_sd_deg: Its standard deviation over the throws [deg].
        distal_lag_s: How much later the elbow's extension rate peaks than the upper arm's
            swing rate [s] (0: the joints move on one clock; proximal-to-distal throws 10-50 ms).
        path_turn_deg: The turn of the hand's velocity over the fast phase [deg] (a straight
            path: near 0).
        speed_gain: Peak hand speed over the speed when the fitted start rules first hold: how
            much the throw still grows after the detector can see it.
    """

    duration_s: float
    log_duration_sd: float
    elbow_end_deg: float
    elbow_end_sd_deg: float
    distal_lag_s: float
    path_turn_deg: float
    speed_gain: float


@dataclass(frozen=True, slots=True)
class OperatorProfile:
    """One operator, calibrated (SI units; the recording frame of the calibration recordings).

    Attributes:
        upper_arm_m, forearm_m: Segment lengths [m] (median shoulder-elbow and elbow-hand
            distances over every recording).
        ua_quat_wxyz, fa_quat_wxyz: The upper-arm and forearm orientations with the arm hanging
            still (unit quaternions w, x, y, z): the retargeting's
            :class:`~throwopt.operator.retarget.Calibration`.
        forward_azimuth_deg: The operator's forward direction in the recording frame [deg]
            (:func:`~throwopt.operator.retarget.learn_forward_azimuth_deg` on the still arm).
        min_hand_speed_mps, max_hand_speed_mps: The slowest and fastest practice throw's peak
            hand speed [m/s] (:func:`~throwopt.operator.handpeak.hand_motion`): the speed map's
            range in enhanced mode.
        throw_count: How many practice throws the profile was fitted on.
        style: How the person throws.
        detector: The detector settings fitted to the person, by
            :class:`~throwopt.operator.config.DetectorConfig` field name.
        sources: The recordings it was calibrated from (for the record).
    """

    upper_arm_m: float
    forearm_m: float
    ua_quat_wxyz: tuple[float, float, float, float]
    fa_quat_wxyz: tuple[float, float, float, float]
    forward_azimuth_deg: float
    min_hand_speed_mps: float
    max_hand_speed_mps: float
    throw_count: int
    style: ThrowStyle
    detector: Mapping[str, float | int | bool | str] = field(default_factory=dict)
    sources: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in (
            "upper_arm_m",
            "forearm_m",
            "forward_azimuth_deg",
            "min_hand_speed_mps",
            "max_hand_speed_mps",
        ):
            _finite(name, getattr(self, name))
        for name in ("upper_arm_m", "forearm_m", "min_hand_speed_mps"):
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"profile {name}={getattr(self, name)} must be > 0")
        if self.max_hand_speed_mps < self.min_hand_speed_mps:
            raise ConfigError(
                f"profile max_hand_speed_mps={self.max_hand_speed_mps} is below "
                f"min_hand_speed_mps={self.min_hand_speed_mps}"
            )
        if not (isinstance(self.throw_count, int) and self.throw_count >= 1):
            raise ConfigError(f"profile throw_count={self.throw_count!r} must be an int >= 1")
        for name in ("ua_quat_wxyz", "fa_quat_wxyz"):
            quat = np.asarray(getattr(self, name), dtype=float)
            if quat.shape != (4,) or not bool(is_rotation(quat[None, :])[0]):
                raise ConfigError(f"profile {name}={getattr(self, name)} is not a quaternion")
            unit = quat / np.linalg.norm(quat)
            object.__setattr__(self, name, tuple(float(v) for v in unit))
        for item in dataclasses.fields(ThrowStyle):
            _finite(f"style.{item.name}", getattr(self.style, item.name))
        detector = dict(self.detector)
        for key, value in detector.items():
            if isinstance(value, float):
                _finite(f"detector.{key}", value)
        object.__setattr__(self, "detector", detector)
        object.__setattr__(self, "sources", tuple(str(s) for s in self.sources))

    def calibration(self) -> Calibration:
        """The retargeting's calibration (the hanging arm's segment orientations)."""
        return Calibration.from_quaternions(self.ua_quat_wxyz, self.fa_quat_wxyz)

    def detector_config(self, base: DetectorConfig | None = None) -> DetectorConfig:
        """``base`` (default: the defaults) with the profile's fitted settings
        (``dataclasses.replace``); the forward direction is ``detector["forward_azimuth_deg"]``
        where calibration chose one, else :attr:`forward_azimuth_deg`. A setting
        ``DetectorConfig`` has no field for is skipped with a warning.

        Raises:
            ConfigError: a fitted value the configuration refuses.
        """
        config = base if base is not None else DetectorConfig()
        known = {item.name for item in dataclasses.fields(DetectorConfig)}
        changes: dict[str, Any] = {}
        for key, value in self.detector.items():
            if key in known:
                changes[key] = value
            else:
                logger.warning("profile setting detector.%s: DetectorConfig has no such field", key)
        if "forward_azimuth_deg" in known and "forward_azimuth_deg" not in self.detector:
            changes["forward_azimuth_deg"] = self.forward_azimuth_deg
        return dataclasses.replace(config, **changes)

    def to_json(self) -> dict[str, Any]:
        """The profile file's content (see ``docs/calibration.md``)."""
        return {
            "format": PROFILE_FORMAT,
            "version": PROFILE_VERSION,
            "segments": {
                "upper_arm_m": self.upper_arm_m,
                "forearm_m": self.forearm_m,
                "ua_quat_wxyz": list(self.ua_quat_wxyz),
                "fa_quat_wxyz": list(self.fa_quat_wxyz),
            },
            "forward_azimuth_deg": self.forward_azimuth_deg,
            "hand_speed_mps": {"min": self.min_hand_speed_mps, "max": self.max_hand_speed_mps},
            "throw_count": self.throw_count,
            "style": dataclasses.asdict(self.style),
            "detector": dict(self.detector),
            "sources": list(self.sources),
        }

    @classmethod
    def from_json(cls, payload: Any, *, source: str = "profile") -> OperatorProfile:
        """Read :meth:`to_json`'s content.

        Raises:
            ConfigError: not a profile, another version, a missing or non-finite entry.
        """
        if not isinstance(payload, dict) or payload.get("format") != PROFILE_FORMAT:
            raise ConfigError(
                f'{source}: not an operator profile (no "format": {PROFILE_FORMAT!r})'
            )
        version = payload.get("version")
        if version != PROFILE_VERSION:
            raise ConfigError(
                f"{source}: profile version {version!r} is unknown; this throwopt reads version "
                f"{PROFILE_VERSION} (calibrate again)"
            )
        try:
            segments = payload["segments"]
            speeds = payload["hand_speed_mps"]
            style_entries = payload["style"]
            style = ThrowStyle(
                **{
                    item.name: float(style_entries[item.name])
                    for item in dataclasses.fields(ThrowStyle)
                }
            )
            detector = payload.get("detector", {})
            if not isinstance(detector, dict):
                raise TypeError("detector is not an object")
            return cls(
                upper_arm_m=float(segments["upper_arm_m"]),
                forearm_m=float(segments["forearm_m"]),
                ua_quat_wxyz=tuple(float(v) for v in segments["ua_quat_wxyz"]),  # type: ignore[arg-type]
                fa_quat_wxyz=tuple(float(v) for v in segments["fa_quat_wxyz"]),  # type: ignore[arg-type]
                forward_azimuth_deg=float(payload["forward_azimuth_deg"]),
                min_hand_speed_mps=float(speeds["min"]),
                max_hand_speed_mps=float(speeds["max"]),
                throw_count=int(payload["throw_count"]),
                style=style,
                detector=detector,
                sources=tuple(payload.get("sources", ())),
            )
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from exc
        except KeyError as exc:
            raise ConfigError(f"{source}: the profile has no entry {exc.args[0]!r}") from exc
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{source}: a profile entry has the wrong type ({exc})") from exc


def _finite(name: str, value: object) -> None:
    if not (isinstance(value, int | float) and math.isfinite(float(value))):
        raise ConfigError(f"profile {name}={value!r} must be a finite number")


def write_profile(path: str | Path, profile: OperatorProfile) -> None:
    """Write ``profile`` as JSON to ``path`` (its folder is made)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(profile.to_json(), indent=2) + "\n", encoding="utf-8")


def read_profile(path: str | Path) -> OperatorProfile:
    """Read a profile file written by :func:`write_profile`.

    Raises:
        ConfigError: a missing or unreadable file, not JSON, not a profile, another version, a
            missing or non-finite entry (the message names the file and the entry).
    """
    target = Path(path)
    try:
        text = target.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise ConfigError(f"{path}: no such profile file") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read the profile ({exc})") from exc

    def refuse(constant: str) -> float:
        raise ConfigError(f"{path}: {constant} in the profile; every number must be finite")

    try:
        payload = json.loads(text, parse_constant=refuse)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: not JSON (line {exc.lineno}: {exc.msg})") from exc
    return OperatorProfile.from_json(payload, source=str(path))
