"""Where a plan query's round trip goes, step by step: the ``stages`` of ``bench plan --via
zenoh``.

Each answered query's stamps (:class:`~throwopt.net.planclient.ReplyStages`, the service's
:class:`~throwopt.net.wire.stages.ServiceStages` among them; one ``CLOCK_MONOTONIC`` on one
host) give its steps' wall times (:data:`~throwopt.net.planclient.STEPS`), in order:

===============  ===========================================================================
step             from -> to
===============  ===========================================================================
encode_request   the query began -> its request encoded and handed to Zenoh (client)
to_service       handed to Zenoh -> the service's callback has it (both Zenoh sessions)
intake           the callback has it -> decoded and queued for a worker (service)
queue            queued -> a worker starts the solve (service)
solve            the solve (service)
encode           the solve's end -> the plan reply's payload encoded (service)
to_client        encoded -> the querying thread has the reply (``query.reply``, Zenoh, the
                 querier's wake-up)
decode           the reply's payload -> a plan (client)
hand             decoded -> handed to the caller (client)
===============  ===========================================================================

and the thread CPU time of the steps that compute: ``intake``, ``solve``, ``encode`` (service)
and ``decode`` (client). Their wall time less their CPU time is time the thread waited: for the
GIL, for a CPU, or through a stall of the machine.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from throwopt.net.planclient import CPU_STEPS, STEPS, ReplyStages

__all__ = ["stage_summary"]


def _percentiles(values: Sequence[float]) -> dict[str, float | None]:
    finite = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
    if finite.size == 0:
        return {"p50": None, "p99": None, "max": None}
    return {
        "p50": float(np.percentile(finite, 50)),
        "p99": float(np.percentile(finite, 99)),
        "max": float(finite.max()),
    }


def stage_summary(stages: Sequence[ReplyStages]) -> dict[str, Any]:
    """``{"n", "with_service", "wall_ms": {step: {"p50", "p99", "max"}}, "cpu_ms": {...}}``
    over the queries' ``stages``."""
    wall = [s.wall_ms() for s in stages]
    cpu = [s.cpu_ms() for s in stages]
    return {
        "n": len(stages),
        "with_service": sum(s.service is not None for s in stages),
        "wall_ms": {name: _percentiles([row[name] for row in wall]) for name in STEPS},
        "cpu_ms": {name: _percentiles([row[name] for row in cpu]) for name in CPU_STEPS},
    }
