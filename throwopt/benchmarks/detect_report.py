"""``throwopt bench detect``: the figures of one run, printed (the JSON holds them all)."""

from __future__ import annotations

import math
from typing import Any

from throwopt.operator.config import DetectorConfig

__all__ = ["print_report"]


def _frame_median_text(cost: dict) -> str:
    """The cost line's tail: each frame's median over the detectors in a row, and what the
    frames over the budget ran (older payloads: nothing)."""
    kinds = cost.get("cpu_frame_median_over_budget_by_kind")
    if kinds is None:
        return ""
    over = ", ".join(f"{k} {v}" for k, v in sorted(kinds.items()))
    return (
        f"; each frame's median over the detectors max {cost['cpu_frame_median_max_us']:.0f} us, "
        f"{cost['cpu_frame_median_over_budget']} frames over 50 us" + (f" ({over})" if over else "")
    )


def print_report(payload: dict[str, Any], config: DetectorConfig, seed: int) -> None:
    """Print the cost, synthetic, re-forecasting, other-method, model-mismatch, rotation and
    real-pitch figures of ``payload`` (``config``: the detector's; ``seed``: the synthetic
    set's)."""
    for key in ("cost", "cost_reference"):
        cost = payload[key]
        kind = "compiled kernel" if cost["compiled_forecast"] else "numpy reference"
        print(
            f"cost at 240 Hz ({config.forecast_method}, {kind}): p50 {cost['p50_us']:.1f} us, "
            f"p99 {cost['p99_us']:.1f} us, max {cost['max_us']:.0f} us; frames without a "
            f"forecast p99 {cost['rules_only_p99_us']:.1f} us, max "
            f"{cost['rules_only_max_us']:.0f} us; forecast frames "
            f"({100 * cost['forecast_frame_share']:.1f} % of frames) p50 "
            f"{cost['forecast_frame_p50_us']:.0f} us, p99 {cost['forecast_frame_p99_us']:.0f} us, "
            f"max {cost['forecast_frame_max_us']:.0f} us (first forecasts p50 "
            f"{cost['first_forecast_frame_p50_us']:.0f} us, max "
            f"{cost['first_forecast_frame_max_us']:.0f} us; {cost['warm_frames']} warm frames p50 "
            f"{cost['warm_frame_p50_us']:.0f} us, max {cost['warm_frame_max_us']:.0f} us) "
            f"(budget 50 us: "
            f"{'met' if cost['meets_budget_every_frame'] else 'NOT met'} on every frame, "
            f"{'met' if cost['meets_budget_p99'] else 'NOT met'} at p99); thread CPU time "
            f"p50 {cost['cpu_p50_us']:.1f} us, p99 {cost['cpu_p99_us']:.1f} us, max "
            f"{cost['cpu_max_us']:.0f} us, forecast frames p50 "
            f"{cost['forecast_frame_cpu_p50_us']:.0f} us, max "
            f"{cost['forecast_frame_cpu_max_us']:.0f} us, {cost['cpu_frames_over_budget']} of "
            f"{cost['n_frames']} frames over 50 us" + _frame_median_text(cost)
        )
    families = payload.get("cost_families")
    if families:
        rows = []
        for family, row in families["families"].items():
            kinds = row.get("over_budget_by_kind", {})
            over = ", ".join(f"{k} {v}" for k, v in sorted(kinds.items()))
            fallbacks = {k: v for k, v in row["over_budget_by_fallback"].items() if k != "none"}
            if fallbacks:
                over += "; numpy " + ", ".join(f"{k} {v}" for k, v in sorted(fallbacks.items()))
            rows.append(
                f"{family} ({row['rate_hz']:g} Hz) p50 {row['cpu_p50_us']:.0f} / p99 "
                f"{row['cpu_p99_us']:.0f} / max {row['cpu_max_us']:.0f} us, "
                f"{row['frames_over_budget']} of {row['n_frames']} over"
                + (f" ({over})" if over else "")
                + f", {row.get('frames_over_budget_any_repeat', row['frames_over_budget'])} in"
                " any repeat"
            )
        print(
            f"cost per family (thread CPU time, one throw each, each frame's median over "
            f"{families.get('repeats', 1)} detectors, seed {families['seed']}; frames over 50 us "
            "by what they ran): " + "; ".join(rows)
        )
    for syn in [payload["synthetic"], *payload["synthetic_validation"]]:
        s, a = syn["speed_error"]["min_jerk"], syn["azimuth_error_deg"]["min_jerk"]
        sb, ab = syn["speed_error"]["baseline"], syn["azimuth_error_deg"]["baseline"]
        print(
            f"synthetic seed {syn['seed']}: detected once {100 * syn['detection_rate']:.0f} %, "
            f"pass {100 * syn['pass_rate_issue']:.0f} % (speed 15 %, azimuth 5 deg; target 90 %), "
            f"with lead >= 30 ms {100 * syn['pass_rate']:.0f} % ({syn['lead_limit']['n']}/"
            f"{syn['n_throws']} cannot be detected 30 ms ahead); false detections "
            f"{syn['false_detections'] or 'none'} on {syn['n_non_throws']} non-throws"
        )
        if s.get("n"):
            print(
                f"  lead median {1000 * syn['lead_s']['median']:.0f} ms, min "
                f"{1000 * syn['lead_s']['min']:.0f} ms, >= 30 ms on "
                f"{100 * syn['lead_s']['share_at_least_30ms']:.0f} %; |speed error| median "
                f"{100 * s['median_abs']:.0f} % p90 {100 * s['p90_abs']:.0f} % (baseline "
                f"{100 * sb['median_abs']:.0f} %); |azimuth error| median {a['median_abs']:.1f} "
                f"p90 {a['p90_abs']:.1f} deg (baseline {ab['median_abs']:.1f})"
            )
    print(f"re-forecasting (synthetic seed {payload['synthetic']['seed']}):")
    for row in payload["synthetic"]["refinement"]:
        print(
            f"  k={row['k']}: n {row['n']}, lead median {1000 * row['lead_median_s']:.0f} ms, "
            f"|speed error| median {100 * row['speed_error_median_abs']:.0f} %, |azimuth error| "
            f"median {row['azimuth_error_median_abs_deg']:.1f} deg, within both "
            f"{100 * row['within_targets']:.0f} %"
        )
    for method, figures in payload["other_methods"].items():
        oc, osyn = figures["cost"], figures["synthetic"]
        real = figures["real_throwaligned"]
        print(
            f"{method} forecast: forecast frames p50 {oc['forecast_frame_p50_us']:.0f} us, p99 "
            f"{oc['forecast_frame_p99_us']:.0f} us (all frames p99 {oc['p99_us']:.1f} us); "
            f"synthetic pass {100 * osyn['pass_rate_issue']:.0f} % (lead "
            f">= 30 ms: {100 * osyn['pass_rate']:.0f} %), |speed error| median "
            f"{100 * osyn['speed_error']['min_jerk'].get('median_abs', math.nan):.0f} %"
            + ("" if real["skipped"] else f"; real {real['n_passed']}/{real['n']}")
        )
    print(
        "model mismatch (yaw and elbow start later than the shoulder; seed "
        f"{seed} operators): first forecast within 15 % / 5 deg"
    )
    for name, rows in payload["model_mismatch"].items():
        cells = ", ".join(
            f"lag {1000 * r['distal_lag_s']:.0f} ms x{r['distal_duration_ratio']:g}: "
            f"{100 * r['pass_rate_issue']:.0f} %"
            for r in rows
        )
        print(f"  {name}: {cells}")
    for method, check in payload["rotation_check"].items():
        if not check["skipped"]:
            print(
                f"rotation check ({method}): pitches turned {check['angle_deg']:.0f} deg, forecast "
                f"azimuth turn error max {check['max_abs_turn_error_deg']:.2f} deg"
            )
    for key in (
        "real_throwaligned",
        "real_body_frame_default_axis",
        "real_body_frame_learned_axis",
    ):
        if key in payload:
            _print_real(key, payload[key])


def _print_real(key: str, real: dict) -> None:
    if real["skipped"]:
        print(f"{key}: skipped: {real['why']}")
        return
    print(
        f"{key}: {real['n_passed']}/{real['n']} meet the targets (10 % / 5 deg, lead >= 30 ms); "
        f"{real.get('n_within_25pct_10deg_30ms', 0)}/{real['n']} within 25 % / 10 deg"
    )
    for name, r in real["recordings"].items():
        if r.get("skipped"):
            print(f"  {name}: skipped: {r['why']}")
            continue
        f = r.get("forecast")
        b = r.get("baseline")
        if f is None or b is None:
            print(f"  {name}: {r['why']}")
            continue
        refits = r.get("refinements", [])
        later = ""
        if refits:
            last = refits[-1]
            later = (
                f"; last refit (lead {1000 * last['lead_s']:.0f} ms): speed "
                f"{100 * last['speed_error']:+.0f} %, azimuth {last['azimuth_error_deg']:+.1f} deg"
            )
        print(
            f"  {name}: lead {1000 * f['lead_s']:.0f} ms, speed {100 * f['speed_error']:+.0f} %"
            f" (baseline {100 * b['speed_error']:+.0f} %), azimuth "
            f"{f['azimuth_error_deg']:+.1f} deg (baseline {b['azimuth_error_deg']:+.1f}){later}: "
            f"{r['why']}"
        )


def _family_line(name: str, calibrated: str, row: dict) -> str:
    if "skipped" in row:
        return f"  {name:<14} {calibrated:<4} {row['skipped']}"
    lead = row["lead_s"]
    failures = row.get("calibration_failures")
    refused = f"; {len(failures)} calibration(s) refused" if failures else ""
    return (
        f"  {name:<14} {calibrated:<4} {row['n_throws']:>4} {100 * row['detected_once']:>5.0f} % "
        f"{100 * row['within_15pct_5deg']:>7.0f} % {100 * row['within_10pct_3deg']:>7.0f} %   "
        f"{1000 * lead['median']:>4.0f} / {1000 * lead['p10']:>3.0f} ms   "
        f"{100 * row['speed_error_median_abs']:>4.0f} % {row['azimuth_error_median_abs_deg']:>5.1f}"
        + refused
    )


def print_families(figures: dict[str, Any]) -> None:
    """Print the per-family table of
    :func:`throwopt.benchmarks.detect_families.evaluate_families`."""
    print(
        f"operator families (seed {figures['seed']}; {figures['n_operators']} operators x "
        f"{figures['n_throws_each']} throws each, {figures['practice_throws']} practice throws "
        "for the calibration). A pass: detected once, the first forecast within the bar and made "
        "at least 30 ms before the peak (half the onset-to-peak time if shorter); target "
        f"{100 * figures['target_share']:.0f} %"
    )
    print(
        "  family         cal.    n   once  15 %/5 deg 10 %/3 deg  lead median / p10  "
        "|speed| |azimuth| (medians)"
    )
    rows = [(name, entry) for name, entry in figures["families"].items()]
    rows.append(("all", figures["all_families"]))
    for name, entry in rows:
        print(_family_line(name, "no", entry["uncalibrated"]))
        print(_family_line(name, "yes", entry["calibrated"]))
    for mode, kinds in figures["non_throws"].items():
        if "skipped" in kinds:
            print(f"  non-throws ({mode}): {kinds['skipped']}")
            continue
        cells = ", ".join(f"{kind} {k['recordings_fired']}/{k['n']}" for kind, k in kinds.items())
        print(f"  non-throws ({mode}), recordings that fired / recordings: {cells}")
