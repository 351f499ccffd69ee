"""A recording of several throws cut into one window per throw, for the lock-step simulation.

:func:`throwopt.sim.lockstep.simulate` runs one throw: one ball goes into the head, and its
payload reports one intent, one plan and one flight. A session recording (a practice session,
``throwopt synthesize``, a recorded operator) holds several. :func:`throw_windows` finds them
with the throw detector (the same rules and settings as the client's) and cuts the recording
into one window per detected throw:

* a window opens ``before_s`` before the start rules held (room for the ball to be loaded,
  ``simulate``'s ``ball_load_s``, and for the arm to follow the operator), but not before the
  previous throw ended plus ``gap_s``;
* it closes ``after_s`` after the throw ended (the follow-through and the braking), but not
  after the next window opens.

A recording with one detected throw or none is one window: the whole recording.
"""

from __future__ import annotations

from dataclasses import dataclass

from throwopt.operator.config import DetectorConfig
from throwopt.operator.events import ThrowEnded, ThrowStarted
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.recording import Recording

__all__ = ["ThrowWindow", "throw_windows"]


@dataclass(frozen=True, slots=True)
class ThrowWindow:
    """One throw's part of a recording [s, the recording's time]: ``start_s <= t < stop_s``;
    ``t_rules_s`` when its start rules held (NaN for the whole-recording window of a recording
    without a detected throw)."""

    start_s: float
    stop_s: float
    t_rules_s: float


def throw_windows(
    recording: Recording,
    detector_config: DetectorConfig | None = None,
    *,
    before_s: float = 1.2,
    after_s: float = 0.6,
    gap_s: float = 0.05,
) -> list[ThrowWindow]:
    """One window per throw the detector finds in ``recording`` (the module docstring says
    where each opens and closes); the whole recording as one window with one throw or none."""
    if len(recording) < 2:
        return [ThrowWindow(float(recording.t_s[0]) if len(recording) else 0.0, 0.0, float("nan"))]
    detector = ThrowDetector(detector_config)
    throws: list[tuple[float, float]] = []  # (t_rules_s, t_end_s)
    rules_s = float("nan")
    for frame in recording.frames():
        for event in detector.update(frame):
            if isinstance(event, ThrowStarted):
                rules_s = event.t_detected_s
            elif isinstance(event, ThrowEnded) and rules_s == rules_s:
                throws.append((rules_s, event.t_s))
                rules_s = float("nan")
    first_s = float(recording.t_s[0])
    last_s = float(recording.t_s[-1])
    if rules_s == rules_s:  # a throw under way at the recording's end
        throws.append((rules_s, last_s))
    if len(throws) <= 1:
        rules = throws[0][0] if throws else float("nan")
        return [ThrowWindow(first_s, last_s + 1.0, rules)]
    opens = []
    for k, (t_rules, _) in enumerate(throws):
        earliest = first_s if k == 0 else throws[k - 1][1] + gap_s
        opens.append(max(earliest, t_rules - before_s))
    windows = []
    for k, (t_rules, t_end) in enumerate(throws):
        stop = t_end + after_s
        if k + 1 < len(throws):
            stop = min(stop, opens[k + 1])
        else:
            stop = min(stop, last_s + 1.0)
        windows.append(ThrowWindow(opens[k], stop, t_rules))
    return windows
