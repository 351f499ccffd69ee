"""``throwopt bench detect``: the detector's per-frame cost.

``ThrowDetector.update`` timed per frame with ``time.perf_counter_ns`` on a synthetic 240 Hz
recording (p50/p99/max over all frames, over the frames without a forecast, and the cost of the
frames that ran a forecast, which are few: the first forecast and ``max_refits`` refits per
throw, also split into first-forecast and refit frames, and the frames that warmed the kernel
just before a first forecast).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from throwopt.operator.config import DetectorConfig
from throwopt.operator.events import ForecastUpdated, ThrowStarted
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.synthetic import OperatorSpec, ThrowSpec, synthesize_throw

__all__ = ["measure_cost"]


def measure_cost(config: DetectorConfig, *, repeats: int = 5) -> dict[str, Any]:
    """Per-frame cost of ``update`` [µs] at 240 Hz (noise and dropouts on)."""
    operator = OperatorSpec(rate_hz=240.0, noise_m=0.001, noise_deg=0.5, dropout_probability=0.02)
    sample = synthesize_throw(ThrowSpec(peak_speed_mps=15.0), operator, np.random.default_rng(0))
    frames = list(sample.recording.frames())
    all_ns: list[int] = []
    forecast_ns: list[int] = []
    first_ns: list[int] = []
    other_ns: list[int] = []
    warm_ns: list[int] = []
    is_compiled = False
    for _ in range(repeats):
        detector = ThrowDetector(config)
        is_compiled = detector.is_forecast_compiled
        for frame in frames:
            last_warm_s = detector.last_warm_s
            start = time.perf_counter_ns()
            events = detector.update(frame)
            elapsed = time.perf_counter_ns() - start
            all_ns.append(elapsed)
            if any(isinstance(e, (ThrowStarted, ForecastUpdated)) for e in events):
                forecast_ns.append(elapsed)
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
        "budget_us": 50.0,
        "meets_budget_p99": bool(np.percentile(us, 99) <= 50.0),
        "meets_budget_every_frame": bool(np.max(us) <= 50.0),
    }
