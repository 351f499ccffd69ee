"""The demo's live run in numbers and words: its check (the share of detected throws that got
an accepted plan), its headline and its paragraph in the report.

The live run is a check of its own beside the experiment's (:data:`LIVE_CHECK`): it holds when
at least :data:`MIN_LIVE_ASSISTED_SHARE` of the throws the client detected got an accepted plan
(a throw gets at most one: its plan, or the plan asked for again once that one was lost). A run
that detected no throw does not hold: nothing was assisted. The demo says when it does not hold
(``checks not holding: live_throws_assisted``) and still ends with exit status 0: the live run
is a measurement of the machine it runs on, not a failure of the demo.

:func:`live_network` says how the live run's programs talk: plain TCP on loopback, or
(``throwopt demo --secure``) mutual TLS and access control with the shipped role configurations
(:mod:`throwopt.net.security`) and throwaway keys in a temporary directory, removed when the
:class:`LiveNetwork` is collected or the process ends.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "LIVE_CHECK",
    "MIN_LIVE_ASSISTED_SHARE",
    "LiveNetwork",
    "assisted_share",
    "live_check",
    "live_headline",
    "live_network",
    "live_outcome",
    "live_scheduling",
    "scheduling",
]

#: The name of the live run's check among the demo's checks.
LIVE_CHECK = "live_throws_assisted"
#: The share of detected live throws that must get an accepted plan.
MIN_LIVE_ASSISTED_SHARE = 0.9


@dataclass(frozen=True, slots=True)
class LiveNetwork:
    """The live run's endpoints and each role's ``--config``.

    Attributes:
        planner_endpoint: Where the planner service listens.
        teleop_endpoint: Where the teleop client listens (the demo's monitor connects there).
        configs: role -> its Zenoh configuration file (empty: plain TCP, no ``--config``).
    """

    planner_endpoint: str
    teleop_endpoint: str
    configs: dict[str, str] = field(default_factory=dict)
    _keys: Any = None  # the TemporaryDirectory holding the keys, alive as long as this

    def args(self, role: str) -> list[str]:
        """``["--config", FILE]`` of ``role``, or nothing on plain TCP."""
        return ["--config", self.configs[role]] if self.configs else []

    def config(self, role: str) -> str | None:
        """The configuration file of ``role`` (``None`` on plain TCP)."""
        return self.configs.get(role)


def live_network(planner_port: int, teleop_port: int, *, secure: bool = False) -> LiveNetwork:
    """The live run's network on 127.0.0.1: ``tcp/`` endpoints, or with ``secure`` ``tls/``
    ones and a fresh CA and role keys (``throwopt security init`` in a temporary directory)."""
    if not secure:
        return LiveNetwork(f"tcp/127.0.0.1:{planner_port}", f"tcp/127.0.0.1:{teleop_port}")
    from throwopt.net.security import init_security_dir

    keys = tempfile.TemporaryDirectory(prefix="throwopt-demo-keys-")
    files = init_security_dir(keys.name)
    return LiveNetwork(
        f"tls/127.0.0.1:{planner_port}",
        f"tls/127.0.0.1:{teleop_port}",
        {role: str(path) for role, path in files.configs.items()},
        keys,
    )


def assisted_share(counters: Mapping[str, Any]) -> float:
    """Accepted plans over detected throws (NaN when no throw was detected)."""
    throws = int(counters.get("throws_detected", 0))
    accepted = int(counters.get("plans_accepted", 0))
    return math.nan if throws <= 0 else min(accepted, throws) / throws


def live_check(counters: Mapping[str, Any]) -> dict[str, Any]:
    """The live run's check, in the shape of the experiment's checks (value, bound, holds)."""
    share = assisted_share(counters)
    return {
        "value": None if math.isnan(share) else share,
        "bound": MIN_LIVE_ASSISTED_SHARE,
        "holds": bool(share >= MIN_LIVE_ASSISTED_SHARE),
    }


def live_headline(counters: Mapping[str, Any]) -> str:
    """One line: how many of the live run's detected throws were assisted."""
    throws = int(counters.get("throws_detected", 0))
    if throws <= 0:
        return "live run: no throw detected, none assisted"
    accepted = min(int(counters.get("plans_accepted", 0)), throws)
    text = (
        f"live run: {accepted} of {throws} detected throws assisted "
        f"({100.0 * accepted / throws:.0f} %; the check wants "
        f"{100.0 * MIN_LIVE_ASSISTED_SHARE:.0f} %)"
    )
    lost = [
        f"{int(counters.get(f'plans_{kind}', 0))} {kind}"
        for kind in ("late", "failed", "rejected")
        if int(counters.get(f"plans_{kind}", 0))
    ]
    if lost:
        text += "; plans not taken: " + ", ".join(lost)
    return text


def live_outcome(counters: Mapping[str, Any]) -> str:
    """What became of the live run's plan requests, for the report."""
    throws = int(counters.get("throws_detected", 0))
    accepted = int(counters.get("plans_accepted", 0))
    late = int(counters.get("plans_late", 0))
    failed = int(counters.get("plans_failed", 0))
    rejected = int(counters.get("plans_rejected", 0))
    text = (
        f"{throws} throw(s) detected, {accepted} plan(s) accepted. Of the plan requests, "
        f"{late} were not back by the tick the plan was due, {failed} found no plan and "
        f"{rejected} failed the client's check; each of those left the arm in manual control, "
        "as it must."
    )
    replans = int(counters.get("replans_requested", 0))
    if replans:
        taken = int(counters.get("replans_accepted", 0))
        text += (
            f" {replans} running plan(s) were re-planned to the hand's measured peak speed, "
            f"{taken} in time (a re-plan not taken leaves the running plan in charge)."
        )
    check = live_check(counters)
    verdict = "holds" if check["holds"] else "does not hold"
    text += (
        f" The live check ({LIVE_CHECK}: at least {100.0 * MIN_LIVE_ASSISTED_SHARE:.0f} % of the "
        f"detected throws assisted) {verdict}."
    )
    if throws > accepted:
        text += (
            " Here the planner, the teleop client and its simulated arm share the machine's "
            "cores, and a live plan starts from the arm's state a tick later than in the "
            "lock-step experiment above (docs/handover.md measures both)."
        )
    return text


def scheduling(grant: Mapping[str, Any] | None) -> str:
    """What a program's ``realtime`` JSON (:class:`throwopt.services.realtime.RealtimeGrant`)
    says it got, in a few words."""
    if not grant:
        return "scheduling not reported"
    cpus = grant.get("cpus")
    where = "" if not cpus else f" on cpus {','.join(str(c) for c in cpus)}"
    if grant.get("policy") == "fifo":
        return f"SCHED_FIFO priority {grant.get('priority')}{where}"
    if grant.get("refused"):
        return f"normal priority{where} (real-time refused: {grant['refused']})"
    return f"normal priority{where} (--realtime {grant.get('mode')})"


def live_scheduling(live: Mapping[str, Any]) -> str:
    """The live run's scheduling and CPU time, for the report: what each program got and
    its share of one core over the live run."""
    realtime = live.get("realtime") or {}
    cpu_s = live.get("cpu_s") or {}
    wall_s = live.get("live_wall_s")
    parts = []
    for program, label in (("teleop", "the teleop client"), ("planner", "the planner service")):
        text = f"{label} ran at {scheduling(realtime.get(program))}"
        used = cpu_s.get(program)
        if isinstance(used, int | float) and isinstance(wall_s, int | float) and wall_s > 0:
            text += f", {used:.1f} CPU-s in the {wall_s:.1f} s live run"
            text += f" ({100.0 * used / wall_s:.0f} % of a core)"
        parts.append(text)
    return "Scheduling: " + "; ".join(parts) + "."
