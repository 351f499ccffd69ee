"""The end of a throw (:mod:`throwopt.operator.intent`, end rules): after the hand's peak, for
gentle and hard throws, whatever the forearm's posture when the start rules held."""

from __future__ import annotations

import dataclasses

import pytest

from throwopt.operator.config import DetectorConfig
from throwopt.operator.events import ForecastUpdated, ThrowEnded, ThrowStarted
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.synthetic_families import session_recording


def _throws(family: str, index: int, config: DetectorConfig) -> tuple[list[tuple], tuple]:
    """(start, end, refits) of each detected throw of operator ``index`` of ``family`` (seed
    4100, 4 throws), and the throws' truths."""
    session = session_recording(family, 4100, index, 4)
    detector = ThrowDetector(config)
    found: list[list] = []
    for frame in session.recording.frames():
        for event in detector.update(frame):
            if isinstance(event, ThrowStarted):
                found.append([event.t_s, None, 0])
            elif isinstance(event, ForecastUpdated) and found:
                found[-1][2] += 1
            elif isinstance(event, ThrowEnded) and found:
                assert event.reason == "rules"
                found[-1][1] = event.t_s
    return [tuple(f) for f in found], session.truths


# operators whose forearm is already out in the xy-plane when the hand passes the start speed
# (below max_end_speed_mps): 360 Hz one-clock throwers and one with its markers off the bone
@pytest.mark.parametrize(
    ("family", "index"), [("one_clock", 1), ("one_clock", 2), ("marker_offset", 1)]
)
def test_a_throw_ends_after_the_hands_peak(family: str, index: int) -> None:
    found, truths = _throws(family, index, DetectorConfig())
    assert len(found) == len(truths) == 4
    for (start, end, refits), truth in zip(found, truths, strict=True):
        assert start < truth.t_peak_s < end, (start, truth.t_peak_s, end)
        assert refits >= 1  # refined while it lasted
    # with the speed rule alone (a fraction so large it never binds) some of these throws
    # ended before their peak: the case the fraction is for
    speed_only = dataclasses.replace(DetectorConfig(), end_speed_fraction=1e9)
    early, _ = _throws(family, index, speed_only)
    assert any(
        end is not None and end < truth.t_peak_s
        for (_, end, _), truth in zip(early, truths, strict=False)
    )
