"""``throwopt bench detect``: the detector's per-frame cost.

``ThrowDetector.update`` timed per frame with ``time.perf_counter_ns`` (wall) and
``time.thread_time_ns`` (the thread's CPU time: a stall of the machine or a switch to another
process is not the code's cost, and it shows in the wall figure only) on a synthetic 240 Hz
recording (p50/p99/max over all frames, over the frames without a forecast, and the cost of the
frames that ran a forecast, which are few: the first forecast and ``max_refits`` refits per
throw, also split into first-forecast and refit frames, and the frames that warmed the kernel
just before a first forecast). The detectors in a row see the same frames, so each frame's
median thread time over them (``cpu_frame_median_*``) is that frame's cost with the VM's
stalls and the other processes' interruptions left out (they hit one repeat of a frame, not
all of them).

:func:`measure_family_cost` times every frame of one throw of each operator family the same
way, three detectors in a row (their forecasts take other paths: the hand path, the
swing-twist fallback), and counts the frames whose median is over the budget by what they ran
(:func:`frame_kind`: a first forecast, a refit, a pending start's wait for its first forecast,
a warm frame, the rules alone) and by the numpy fallback they ran.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from throwopt.operator.config import DetectorConfig
from throwopt.operator.events import ForecastUpdated, ThrowStarted
from throwopt.operator.forecast import forecaster as forecaster_module
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.synthetic import OperatorSpec, ThrowSpec, synthesize_throw
from throwopt.operator.synthetic_families import FAMILIES, family_set

__all__ = ["BUDGET_US", "frame_kind", "measure_cost", "measure_family_cost"]

#: The per-frame budget [us] (a 240 Hz stream leaves 4.2 ms a frame; the detector gets 50 us).
BUDGET_US = 50.0


def measure_cost(config: DetectorConfig, *, repeats: int = 5) -> dict[str, Any]:
    """Per-frame cost of ``update`` [µs] at 240 Hz (noise and dropouts on)."""
    operator = OperatorSpec(rate_hz=240.0, noise_m=0.001, noise_deg=0.5, dropout_probability=0.02)
    sample = synthesize_throw(ThrowSpec(peak_speed_mps=15.0), operator, np.random.default_rng(0))
    frames = list(sample.recording.frames())
    all_ns: list[int] = []
    cpu_ns: list[int] = []
    forecast_cpu_ns: list[int] = []
    forecast_ns: list[int] = []
    first_ns: list[int] = []
    other_ns: list[int] = []
    warm_ns: list[int] = []
    is_compiled = False
    kinds: list[str] = []  # frame_kind of each frame (of the first detector)
    for repeat in range(repeats):
        detector = ThrowDetector(config)
        is_compiled = detector.is_forecast_compiled
        is_started = False  # the current throw's ThrowStarted came
        for frame in frames:
            last_warm_s = detector.last_warm_s
            was_pending = detector.is_throwing and not is_started
            start = time.perf_counter_ns()
            start_cpu = time.thread_time_ns()
            events = detector.update(frame)
            elapsed_cpu = time.thread_time_ns() - start_cpu
            elapsed = time.perf_counter_ns() - start
            all_ns.append(elapsed)
            cpu_ns.append(elapsed_cpu)
            is_started = detector.is_throwing and (
                is_started or any(isinstance(e, ThrowStarted) for e in events)
            )
            if repeat == 0:
                is_pending = detector.is_throwing and not is_started
                warmed = detector.last_warm_s != last_warm_s
                kinds.append(frame_kind(events, was_pending, is_pending, warmed))
            if any(isinstance(e, (ThrowStarted, ForecastUpdated)) for e in events):
                forecast_ns.append(elapsed)
                forecast_cpu_ns.append(elapsed_cpu)
                if any(isinstance(e, ThrowStarted) for e in events):
                    first_ns.append(elapsed)
            else:
                other_ns.append(elapsed)
                if detector.last_warm_s != last_warm_s:
                    warm_ns.append(elapsed)
    us = np.asarray(all_ns) / 1000.0
    fus = np.asarray(forecast_ns) / 1000.0 if forecast_ns else np.zeros(1)
    first_us = np.asarray(first_ns) / 1000.0 if first_ns else np.zeros(1)
    rule_us = np.asarray(other_ns) / 1000.0
    cpu_us = np.asarray(cpu_ns) / 1000.0
    # per frame, the median over the repeats (the frames are the same in every repeat)
    frame_median_us = np.median(cpu_us.reshape(repeats, len(frames)), axis=0)
    forecast_cpu_us = np.asarray(forecast_cpu_ns) / 1000.0 if forecast_cpu_ns else np.zeros(1)
    over_by_kind: dict[str, int] = {}
    for slow in np.flatnonzero(frame_median_us > BUDGET_US).tolist():
        over_by_kind[kinds[slow]] = over_by_kind.get(kinds[slow], 0) + 1
    return {
        "rate_hz": 240.0,
        "forecast_method": config.forecast_method,
        "compiled_forecast": is_compiled,
        "n_frames": int(us.size),
        "p50_us": float(np.percentile(us, 50)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(np.max(us)),
        "mean_us": float(np.mean(us)),
        "rules_only_p50_us": float(np.percentile(rule_us, 50)) if rule_us.size else math.nan,
        "rules_only_p99_us": float(np.percentile(rule_us, 99)) if rule_us.size else math.nan,
        "rules_only_max_us": float(np.max(rule_us)) if rule_us.size else math.nan,
        "forecast_frames": len(forecast_ns),
        "forecast_frame_share": len(forecast_ns) / max(int(us.size), 1),
        "forecast_frame_p50_us": float(np.percentile(fus, 50)),
        "forecast_frame_p99_us": float(np.percentile(fus, 99)),
        "forecast_frame_max_us": float(np.max(fus)),
        "first_forecast_frame_p50_us": float(np.percentile(first_us, 50)),
        "first_forecast_frame_max_us": float(np.max(first_us)),
        # frames without a forecast that warmed the kernel before a first forecast (among
        # the rules-only frames above)
        "warm_frames": len(warm_ns),
        "warm_frame_p50_us": float(np.percentile(warm_ns, 50)) / 1000.0 if warm_ns else math.nan,
        "warm_frame_max_us": float(np.max(warm_ns)) / 1000.0 if warm_ns else math.nan,
        # the thread's CPU time per frame (stalls and other processes left out)
        "cpu_p50_us": float(np.percentile(cpu_us, 50)),
        "cpu_p99_us": float(np.percentile(cpu_us, 99)),
        "cpu_max_us": float(np.max(cpu_us)),
        "cpu_frames_over_budget": int(np.count_nonzero(cpu_us > BUDGET_US)),
        "forecast_frame_cpu_p50_us": float(np.percentile(forecast_cpu_us, 50)),
        "forecast_frame_cpu_p99_us": float(np.percentile(forecast_cpu_us, 99)),
        "forecast_frame_cpu_max_us": float(np.max(forecast_cpu_us)),
        "cpu_frame_median_p99_us": float(np.percentile(frame_median_us, 99)),
        "cpu_frame_median_max_us": float(np.max(frame_median_us)),
        "cpu_frame_median_over_budget": int(np.count_nonzero(frame_median_us > BUDGET_US)),
        # those frames by what they ran (frame_kind)
        "cpu_frame_median_over_budget_by_kind": over_by_kind,
        "budget_us": BUDGET_US,
        "meets_budget_p99": bool(np.percentile(us, 99) <= BUDGET_US),
        "meets_budget_every_frame": bool(np.max(us) <= BUDGET_US),
        "meets_budget_every_frame_cpu": bool(np.max(cpu_us) <= BUDGET_US),
    }


def frame_kind(events: list, was_pending: bool, is_pending: bool, warmed: bool) -> str:
    """What a frame of ``update`` ran, for the cost report: ``"first"`` (it issued a throw's
    first forecast), ``"refit"`` (a refined forecast), ``"first_wait"`` (a throw's start is
    pending: its first forecast was tried and not yet due, or the start was dropped),
    ``"warm"`` (it warmed the compiled forecast before a possible throw) or ``"rules"``."""
    if any(isinstance(e, ThrowStarted) for e in events):
        return "first"
    if any(isinstance(e, ForecastUpdated) for e in events):
        return "refit"
    if was_pending or is_pending:
        return "first_wait"
    return "warm" if warmed else "rules"


def measure_family_cost(
    config: DetectorConfig,
    *,
    seed: int = 9000,
    families: tuple[str, ...] = FAMILIES,
    repeats: int = 3,
) -> dict[str, Any]:
    """Per-frame thread CPU time of ``update`` [us] on every frame of one throw of operator 0
    of each family of ``seed`` (their own rates, noise and styles), ``repeats`` detectors in a
    row on the same frames; per family, of each frame's median over the repeats (the VM's
    stalls, which hit one repeat of a frame, left out): p50, p99, max and the frames over
    :data:`BUDGET_US` (``frames_over_budget``; over it in at least one repeat:
    ``frames_over_budget_any_repeat``), counted by what they ran (``over_budget_by_kind``,
    :func:`frame_kind`) and by which of the forecaster's numpy fallbacks ran on them
    (``over_budget_by_fallback``: ``"hand_path"``, ``"arm"``, ``"grid"``; ``"none"``: the
    rules, the kernel's calls and the Python around them)."""
    fallbacks = {"line_forecast": "hand_path", "arm_forecast": "arm", "grid_forecast": "grid"}
    calls = dict.fromkeys(fallbacks.values(), 0)
    originals = {name: getattr(forecaster_module, name) for name in fallbacks}

    def counted(name: str) -> Any:
        function = originals[name]

        def call(*args: Any, **kwargs: Any) -> Any:
            calls[fallbacks[name]] += 1
            return function(*args, **kwargs)

        return call

    out: dict[str, Any] = {
        "budget_us": BUDGET_US,
        "seed": seed,
        "repeats": repeats,
        "families": {},
    }
    try:
        for name in fallbacks:
            setattr(forecaster_module, name, counted(name))
        for family in families:
            (person, throws) = family_set(family, seed, n_operators=1, n_throws_each=1)[0]
            frames = list(throws[0].recording.frames())
            cpu = np.zeros((repeats, len(frames)))
            ran: list[str] = []
            kinds: list[str] = []
            for repeat in range(repeats):
                detector = ThrowDetector(config)
                is_started = False  # the current throw's ThrowStarted came
                for index, frame in enumerate(frames):
                    before = dict(calls)
                    was_pending = detector.is_throwing and not is_started
                    last_warm_s = detector.last_warm_s
                    start = time.thread_time_ns()
                    events = detector.update(frame)
                    cpu[repeat, index] = (time.thread_time_ns() - start) / 1000.0
                    if any(isinstance(e, ThrowStarted) for e in events):
                        is_started = True
                    if not detector.is_throwing:
                        is_started = False
                    if repeat == 0:
                        ran.append("+".join(k for k in calls if calls[k] != before[k]) or "none")
                        is_pending = detector.is_throwing and not is_started
                        warmed = detector.last_warm_s != last_warm_s
                        kinds.append(frame_kind(events, was_pending, is_pending, warmed))
            values = np.median(cpu, axis=0)
            over_kind: dict[str, int] = {}
            over: dict[str, int] = {}
            for slow in np.flatnonzero(values > BUDGET_US).tolist():
                over_kind[kinds[slow]] = over_kind.get(kinds[slow], 0) + 1
                over[ran[slow]] = over.get(ran[slow], 0) + 1
            out["families"][family] = {
                "rate_hz": person.operator.rate_hz,
                "n_frames": int(values.size),
                "cpu_p50_us": float(np.percentile(values, 50)),
                "cpu_p99_us": float(np.percentile(values, 99)),
                "cpu_max_us": float(np.max(values)),
                "frames_over_budget": int(np.count_nonzero(values > BUDGET_US)),
                "frames_over_budget_any_repeat": int(
                    np.count_nonzero(np.max(cpu, axis=0) > BUDGET_US)
                ),
                "over_budget_by_kind": over_kind,
                "over_budget_by_fallback": over,
                "max_by_kind_us": {
                    kind: float(max(v for v, k in zip(values, kinds, strict=True) if k == kind))
                    for kind in sorted(set(kinds))
                },
            }
    finally:
        for name, function in originals.items():
            setattr(forecaster_module, name, function)
    return out
