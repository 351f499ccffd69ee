"""A plan query over Zenoh with a deadline: the teleop client's planner port.

:class:`ZenohPlanner` sends a :class:`~throwopt.planner.PlanRequest` to ``throwopt/v1/plan`` and
always returns a :class:`~throwopt.planner.Plan`, never raises for what the network or the service
did:

* a plan reply -> the plan as the service sent it (``ok``, ``ok_fallback``, ``infeasible``);
* an error reply -> a plan with the reply's status (``invalid``, ``failed``, ``timeout``) and the
  message ``"<code>: <what is wrong>"``;
* no reply within the deadline (no planner, a slow planner, a lost link) -> ``timeout``;
* an unreadable reply -> ``failed``.

Only a plan whose ``status.is_usable`` carries a trajectory; the caller stays in manual control
otherwise.

A query asks for the binary plan reply (``throwopt/v1/plan?plan_version=2``; either version is
read), and :attr:`PlanReplyInfo.stages` says where its round trip went: the querier's stamps
and the service's (the reply's ``throwopt.stages`` attachment), one ``CLOCK_MONOTONIC`` on one
host (:data:`STEPS`).

**Hedged queries** (``target="all"``): with two or more planner services on the key, each query
goes to all of them and the first usable plan wins (a service that stalls or fails is covered by
the others; Dean and Barroso, "The Tail at Scale"). The others' replies are dropped. When none
is usable by the deadline, the first plan reply that came (else the first error reply) says
why. Every service then solves every query: it costs their CPU, not the querier's time.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from dataclasses import dataclass

import zenoh

from throwopt.net.transport import PLAN_KEY
from throwopt.net.wire import (
    WireError,
    decode_error,
    decode_plan_reply,
    encode_request,
    plan_server,
)
from throwopt.net.wire.plan import BINARY_PLAN_VERSION, PLAN_VERSION_PARAMETER, PLAN_VERSIONS
from throwopt.net.wire.stages import ServiceStages, decode_stages
from throwopt.planner.config import WARM_UP_REQUEST
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan, PlanStatus

__all__ = ["CPU_STEPS", "STEPS", "PlanReplyInfo", "ReplyStages", "ZenohPlanner"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

#: The control period, the default deadline of a plan query [s].
DEFAULT_TIMEOUT_S = 0.010
#: The payload of the error reply Zenoh itself delivers when a query's timeout expires.
ZENOH_TIMEOUT_PAYLOAD = b"Timeout"
#: Query targets: one service (Zenoh's best match) or all of them (hedged, first usable wins).
TARGETS = {"best": zenoh.QueryTarget.BEST_MATCHING, "all": zenoh.QueryTarget.ALL}


#: The steps of a plan query's round trip, in order (:meth:`ReplyStages.wall_ms`): encoding the
#: request, Zenoh to the service, the service decoding and queueing it, waiting for a worker,
#: the solve, encoding the plan, ``query.reply`` and Zenoh back to the querying thread,
#: decoding the plan, handing it to the caller.
STEPS = (
    "encode_request",
    "to_service",
    "intake",
    "queue",
    "solve",
    "encode",
    "to_client",
    "decode",
    "hand",
)
#: The steps whose thread CPU time is measured (:meth:`ReplyStages.cpu_ms`).
CPU_STEPS = ("intake", "solve", "encode", "decode")


@dataclass(frozen=True, slots=True)
class ReplyStages:
    """When one plan reply passed each step on the querier's side, ``time.monotonic()`` [s]
    (the service's stamps use the same clock on one host), with the service's own stamps.

    Attributes:
        started_s: The query began (before encoding its request) [s].
        sent_s: The request was encoded and handed to Zenoh [s].
        reply_s: The reply reached the querying thread [s] (a hedged query's, ``target="all"``,
            decoded as it came: its decoding counts here).
        decoded_s: Its payload was decoded into a plan [s].
        handed_s: The plan was handed to the caller [s].
        decode_cpu_ms: Thread CPU time of decoding [ms].
        service: The service's stamps (its ``throwopt.stages`` attachment), ``None`` when the
            reply had none or an unreadable one.
    """

    started_s: float
    sent_s: float
    reply_s: float
    decoded_s: float
    handed_s: float
    decode_cpu_ms: float
    service: ServiceStages | None

    def wall_ms(self) -> dict[str, float]:
        """Each of :data:`STEPS`' wall time [ms] (NaN for the service's steps without its
        stamps)."""
        service = self.service
        nan = math.nan
        wall = {
            "encode_request": self.sent_s - self.started_s,
            "to_service": nan,
            "intake": nan,
            "queue": nan,
            "solve": nan,
            "encode": nan,
            "to_client": nan,
            "decode": self.decoded_s - self.reply_s,
            "hand": self.handed_s - self.decoded_s,
        }
        if service is not None:
            wall |= {
                "to_service": service.received_s - self.sent_s,
                "intake": service.queued_s - service.received_s,
                "queue": service.solve_start_s - service.queued_s,
                "solve": service.solve_end_s - service.solve_start_s,
                "encode": service.encoded_s - service.solve_end_s,
                "to_client": self.reply_s - service.encoded_s,
            }
        return {name: 1e3 * wall[name] for name in STEPS}

    def cpu_ms(self) -> dict[str, float]:
        """Each of :data:`CPU_STEPS`' thread CPU time [ms] (NaN without the service's
        stamps)."""
        service = self.service
        return {
            "intake": math.nan if service is None else service.intake_cpu_ms,
            "solve": math.nan if service is None else service.solve_cpu_ms,
            "encode": math.nan if service is None else service.encode_cpu_ms,
            "decode": self.decode_cpu_ms,
        }


@dataclass(frozen=True, slots=True)
class PlanReplyInfo:
    """What the last query saw on the wire.

    Attributes:
        roundtrip_ms: From sending the query to decoding its reply (or giving up) [ms].
        server: The replying service's name ('' when nothing answered).
        is_error_reply: Whether the service answered with an error reply.
        got_reply: Whether anything answered before the deadline.
        stages: Where a plan reply's time went (``None`` for an error reply or none).
    """

    roundtrip_ms: float
    server: str
    is_error_reply: bool
    got_reply: bool
    stages: ReplyStages | None = None


def _plan_without_trajectory(
    status: PlanStatus, message: str, request: PlanRequest | None, elapsed_ms: float
) -> Plan:
    return Plan(
        status=status,
        message=message,
        solve_time_ms=elapsed_ms,
        request=request,
        joint_names=(),
        urdf="",
        ball_frame="",
    )


class ZenohPlanner:
    """Plans through the planner service on a Zenoh session (the session is passed in, not owned).

    Thread-safe: several threads may query at once (each query is its own Zenoh ``get``).

    Args:
        session: An open Zenoh session that reaches the planner service.
        key: The planner's key.
        timeout_s: Default deadline of a query [s] (10 ms, one control period).
        clock: Monotonic time source for the round-trip figures [s].
        target: ``"best"`` (one service, Zenoh's best match) or ``"all"`` (hedged: every
            service on the key, the first usable plan wins; see the module docstring).
        plan_version: The plan reply version asked for (:data:`PLAN_VERSIONS`): 2, binary,
            by default; 1 is JSON. Replies of either version are read.
    """

    def __init__(
        self,
        session: zenoh.Session,
        *,
        key: str = PLAN_KEY,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        clock: object | None = None,
        target: str = "best",
        plan_version: int = BINARY_PLAN_VERSION,
    ) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0.0):
            raise ValueError(f"timeout_s={timeout_s} must be a finite number > 0 s")
        if target not in TARGETS:
            raise ValueError(f"target={target!r} must be one of {sorted(TARGETS)}")
        if plan_version not in PLAN_VERSIONS:
            raise ValueError(f"plan_version={plan_version!r} must be one of {PLAN_VERSIONS}")
        self.target = target
        self.plan_version = plan_version
        self._selector = f"{key}?{PLAN_VERSION_PARAMETER}={plan_version}"
        self._session = session
        self.key = key
        self.timeout_s = float(timeout_s)
        self._now_s = getattr(clock, "now_s", time.perf_counter)
        self._lock = threading.Lock()
        self._last = PlanReplyInfo(math.nan, "", False, False)

    @property
    def last_reply(self) -> PlanReplyInfo:
        """What the most recent query (of any thread) saw."""
        with self._lock:
            return self._last

    def warm_up(self, *, timeout_s: float = 2.0) -> PlanReplyInfo:
        """Ask for one throwaway plan (:data:`WARM_UP_REQUEST`) and wait up to ``timeout_s``
        [s] for it: at a client's start, before the operator moves. It says in the log whether
        a planner answers (a client without one still starts, stays manual and asks again at
        each throw), and the first throw's query is then not the querier's first: measured on
        loopback, a client's first query took 4.5-11 ms more than its solve, later ones
        1.5-2.5 ms more (``docs/handover.md``). Returns what it saw; never raises."""
        _, info = self.plan_with_info(WARM_UP_REQUEST, timeout_s=timeout_s)
        if info.got_reply:
            logger.info(
                "planner %s answered the warm-up in %.1f ms", info.server, info.roundtrip_ms
            )
        else:
            logger.warning(
                "no planner on %s answered the warm-up (waited up to %.1f s): throws stay "
                "manual until one answers",
                self.key,
                timeout_s,
            )
        return info

    def __call__(self, request: PlanRequest, deadline_s: float | None = None) -> Plan:
        """The planner port: ``deadline_s`` is the time the caller can wait [s] from now."""
        return self.plan(request, timeout_s=deadline_s)

    def plan(self, request: PlanRequest, *, timeout_s: float | None = None) -> Plan:
        """Query the planner; returns within about ``timeout_s`` [s] (default :attr:`timeout_s`)."""
        return self.plan_with_info(request, timeout_s=timeout_s)[0]

    def plan_with_info(
        self, request: PlanRequest, *, timeout_s: float | None = None
    ) -> tuple[Plan, PlanReplyInfo]:
        """Like :meth:`plan`, with what this query saw on the wire (round trip, server)."""
        budget_s = self.timeout_s if timeout_s is None else float(timeout_s)
        start_s = self._now_s()
        started_s = time.monotonic()
        if not (math.isfinite(budget_s) and budget_s > 0.0):
            return self._finish(
                _plan_without_trajectory(
                    PlanStatus.TIMEOUT, f"deadline {budget_s} s has already passed", request, 0.0
                ),
                start_s,
                "",
                False,
                False,
            )
        if request.timeout_ms is None:
            # the query's budget is the request's deadline: the service solves no longer than
            # this querier waits (the planner's own default is 10 s)
            request = dataclasses.replace(request, timeout_ms=1e3 * budget_s)
        try:
            payload = encode_request(request)
        except WireError as exc:
            return self._finish(
                _plan_without_trajectory(
                    PlanStatus.INVALID, f"{exc.code.value}: {exc}", request, 0.0
                ),
                start_s,
                "",
                False,
                False,
            )
        sent_s = time.monotonic()
        try:
            replies = self._session.get(
                self._selector,
                payload=payload,
                encoding=zenoh.Encoding.APPLICATION_JSON,
                target=TARGETS[self.target],
                consolidation=zenoh.ConsolidationMode.NONE,
                timeout=budget_s,
            )
            # the hedged path decodes the plans as they come
            decoded: tuple[Plan, str] | None = None
            if self.target == "best":
                reply = next(iter(replies), None)
            else:
                reply, decoded = _first_usable(replies)
        except Exception as exc:  # a closed session or a zenoh ZError: report, never raise
            logger.warning("plan query on %s failed: %s", self.key, exc)
            elapsed_ms = 1e3 * (self._now_s() - start_s)
            return self._finish(
                _plan_without_trajectory(
                    PlanStatus.FAILED, f"zenoh query failed: {exc}", request, elapsed_ms
                ),
                start_s,
                "",
                False,
                False,
            )
        reply_s = time.monotonic()
        elapsed_ms = 1e3 * (self._now_s() - start_s)
        if reply is not None and _is_zenoh_timeout(reply):
            reply = None  # Zenoh's own error reply when the query's timeout expires
        if reply is None:
            message = f"no reply on {self.key} within {1e3 * budget_s:.1f} ms"
            if elapsed_ms < 0.5 * 1e3 * budget_s:
                # Zenoh ends a query at once when no queryable matches its key
                message = (
                    f"no planner answered on {self.key}: the query ended after "
                    f"{elapsed_ms:.1f} ms of its {1e3 * budget_s:.1f} ms (no planner service "
                    "reachable?)"
                )
            return self._finish(
                _plan_without_trajectory(PlanStatus.TIMEOUT, message, request, elapsed_ms),
                start_s,
                "",
                False,
                False,
            )
        ok = reply.ok
        if ok is not None:
            decode_cpu_s = time.thread_time()
            raw = ok.payload.to_bytes()
            try:
                plan, server = decoded if decoded is not None else decode_plan_reply(raw)
            except WireError as exc:
                logger.warning("unreadable plan reply: %s", exc)
                plan = _plan_without_trajectory(
                    PlanStatus.FAILED, f"unreadable plan reply: {exc}", request, elapsed_ms
                )
                server = plan_server(raw)
            decoded_s = time.monotonic()
            stages = ReplyStages(
                started_s,
                sent_s,
                reply_s,
                decoded_s,
                math.nan,
                1e3 * (time.thread_time() - decode_cpu_s),
                _service_stages(ok.attachment),
            )
            return self._finish(plan, start_s, server, False, True, stages)
        err = reply.err
        raw_err = b"" if err is None else err.payload.to_bytes()
        error = decode_error(raw_err)
        status = error.status if error.status is not None else PlanStatus.FAILED
        plan = _plan_without_trajectory(
            status, f"{error.code.value}: {error.message}", request, elapsed_ms
        )
        return self._finish(plan, start_s, error.server, True, True)

    def _finish(
        self,
        plan: Plan,
        start_s: float,
        server: str,
        is_error: bool,
        got_reply: bool,
        stages: ReplyStages | None = None,
    ) -> tuple[Plan, PlanReplyInfo]:
        roundtrip_ms = 1e3 * (self._now_s() - start_s)
        if stages is not None:
            stages = dataclasses.replace(stages, handed_s=time.monotonic())
            if logger.isEnabledFor(logging.DEBUG):
                logger.debug(
                    "plan reply in %.2f ms: %s",
                    roundtrip_ms,
                    ", ".join(f"{k} {v:.2f}" for k, v in stages.wall_ms().items()),
                )
        info = PlanReplyInfo(roundtrip_ms, server, is_error, got_reply, stages)
        with self._lock:
            self._last = info
        if not plan.status.is_usable:
            logger.info("plan %s: %s", plan.status.value, plan.message)
        return plan, info


def _first_usable(
    replies: object,
) -> tuple[zenoh.Reply | None, tuple[Plan, str] | None]:
    """Of a hedged query's replies, as they come: the first usable plan (and its decoding).
    When none came before the query ended (every service answered, or its timeout): the first
    plan reply, else the first error reply, Zenoh's own timeout reply only if nothing else came
    (with the plan and its server decoded when it was readable)."""
    first_plan: tuple[zenoh.Reply, tuple[Plan, str] | None] | None = None
    first_error: zenoh.Reply | None = None
    for reply in replies:  # type: ignore[attr-defined]
        ok = reply.ok
        if ok is not None:
            try:
                decoded: tuple[Plan, str] | None = decode_plan_reply(ok.payload.to_bytes())
            except WireError:
                decoded = None  # unreadable: decoded (and reported) again by the caller
            if decoded is not None and decoded[0].status.is_usable:
                return reply, decoded
            first_plan = first_plan or (reply, decoded)
        elif first_error is None or _is_zenoh_timeout(first_error):
            first_error = reply
    if first_plan is not None:
        return first_plan
    return first_error, None


def _service_stages(attachment: zenoh.ZBytes | None) -> ServiceStages | None:
    """The service's stamps from a plan reply's attachment (``None``: none, or unreadable)."""
    if attachment is None:
        return None
    try:
        return decode_stages(attachment.to_bytes())
    except WireError as exc:
        logger.debug("plan reply's stages attachment not read: %s", exc)
        return None


def _is_zenoh_timeout(reply: zenoh.Reply) -> bool:
    """Whether ``reply`` is the error reply Zenoh itself delivers when a query times out."""
    return reply.err is not None and reply.err.payload.to_bytes().strip() == ZENOH_TIMEOUT_PAYLOAD
