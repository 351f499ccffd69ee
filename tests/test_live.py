"""The demo's live run check and headline: the share of detected throws assisted."""

from __future__ import annotations

import pytest

from throwopt.experiment.live import (
    LIVE_CHECK,
    MIN_LIVE_ASSISTED_SHARE,
    live_check,
    live_headline,
    live_outcome,
)


@pytest.mark.parametrize(
    ("throws", "accepted", "holds"),
    [(10, 9, True), (10, 8, False), (2, 0, False), (3, 3, True), (1, 2, True)],
)
def test_the_live_check_holds_from_nine_in_ten_throws_assisted(throws, accepted, holds) -> None:
    check = live_check({"throws_detected": throws, "plans_accepted": accepted})
    assert check["bound"] == MIN_LIVE_ASSISTED_SHARE == 0.9
    assert check["holds"] is holds
    # a throw's retry can bring a second accepted plan only if the first was lost: never more
    # than one per throw
    assert check["value"] == pytest.approx(min(accepted, throws) / throws, abs=1e-12)


def test_a_live_run_without_a_throw_assisted_nothing() -> None:
    check = live_check({"throws_detected": 0, "plans_accepted": 0})
    assert check == {"value": None, "bound": 0.9, "holds": False}
    assert live_headline({}) == "live run: no throw detected, none assisted"


def test_the_headline_and_the_report_say_the_share_and_the_verdict() -> None:
    counters = {"throws_detected": 4, "plans_accepted": 1, "plans_late": 5, "plans_rejected": 1}
    assert live_headline(counters) == (
        "live run: 1 of 4 detected throws assisted (25 %; the check wants 90 %); plans not "
        "taken: 5 late, 1 rejected"
    )
    text = live_outcome(counters)
    assert f"({LIVE_CHECK}: at least 90 % of the detected throws assisted) does not hold" in text
    held = live_outcome({"throws_detected": 2, "plans_accepted": 2})
    assert "assisted) holds." in held and "share the machine's cores" not in held


def test_scheduling_says_what_each_program_got() -> None:
    from throwopt.experiment.live import live_scheduling, scheduling

    fifo = {"mode": "auto", "policy": "fifo", "priority": 30, "cpus": [0, 1], "refused": None}
    refused = {"mode": "auto", "policy": "other", "priority": None, "cpus": [0], "refused": "EPERM"}
    off = {"mode": "off", "policy": "other", "priority": None, "cpus": None, "refused": None}
    assert scheduling(fifo) == "SCHED_FIFO priority 30 on cpus 0,1"
    assert scheduling(refused) == "normal priority on cpus 0 (real-time refused: EPERM)"
    assert scheduling(off) == "normal priority (--realtime off)"
    assert scheduling(None) == "scheduling not reported"
    text = live_scheduling(
        {
            "realtime": {"teleop": fifo, "planner": refused},
            "cpu_s": {"teleop": 12.0, "planner": None},
            "live_wall_s": 20.0,
        }
    )
    # 12 CPU-s over 20 s of wall time: 60 % of one core; the planner's time is unknown
    assert (
        "the teleop client ran at SCHED_FIFO priority 30 on cpus 0,1, 12.0 CPU-s in the "
        "20.0 s live run (60 % of a core)" in text
    )
    assert "the planner service ran at normal priority on cpus 0 (real-time refused" in text
    assert text.count("CPU-s") == 1
