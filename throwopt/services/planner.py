"""The planner service: a Zenoh queryable on ``throwopt/v1/plan`` backed by warm planners.

Every query gets exactly one answer (see :mod:`throwopt.net.wire` for the schema and the status
table): a plan reply or an error reply, never silence and never a crash.

* The Zenoh callback decodes the request (cheap, bounded by ``MAX_REQUEST_BYTES``); a payload
  that cannot be accepted is answered there with an error reply, so garbage never occupies a
  worker.
* A valid request goes to a bounded queue served by ``workers`` threads, each with its own warm
  planner (CasADi function objects and Pinocchio data are per-thread scratch; the model is shared).
  A full queue answers ``busy`` at once instead of letting the query expire.
* Two lanes (:class:`~throwopt.services.lanes.RequestLanes`): a request with a deadline
  longer than ``long_request_ms`` (or none: the planner's 10 s default) is *long*, and at most
  ``workers - 1`` workers solve long requests at a time, short ones first (with one lane, two
  requests without a deadline hold both workers for 6 s each while a teleop client's 10 ms
  requests wait and expire unanswered).
* Concurrency and the GIL: CasADi/IPOPT solves mostly hold the GIL (measured: two threads
  solving at once gain about 1.2x over one), so extra threads give concurrency (a long solve
  does not block the replies of the others) but not CPU parallelism. For parallel throughput run
  several service processes on the same key (Zenoh's ``BEST_MATCHING`` target sends each query to
  one of them; the queryables are declared *complete*); ``tests/test_planner_service.py`` does.
* The reply: the plan in the version the query asks for (``?plan_version=2``: binary; none:
  JSON, version 1), with the query's stamps as its ``throwopt.stages`` attachment
  (:mod:`throwopt.net.wire.stages`: arrival, queued, solve start and end, encoded, and the
  thread CPU time of each step).
* The log (:class:`~throwopt.services.replylog.ReplyLog`): each error reply, with its code and
  message, and each reply sent after its request's deadline, with the time it waited in the
  queue and the solve's, are warnings (the default log level shows them), at most
  ``first_per_kind`` (5) of each kind per ``summary_interval_s`` (10 s); every interval with
  queries ends in a summary: queries, plan replies, error replies by code, late replies, solve
  p50 and max (a warning when the interval had an error or late reply, else info).
* Scheduling (``--realtime``, ``--rt-priority``, ``--cpus``;
  :mod:`throwopt.services.realtime`): :func:`run` asks for ``SCHED_FIFO`` at priority 20 for
  the whole process before the session and the workers start (they inherit it), below the
  teleop program's 30. A worker solves a long request at normal priority
  (:func:`~throwopt.services.realtime.normal_priority`): seconds of solving must not hold a CPU
  at real-time priority. The ``ready`` and ``stopped`` lines say what the process got
  (``realtime``), and ``stopped`` its CPU time (``cpu_s``).
* ``stop()`` (SIGTERM/SIGINT in :func:`run`): queued queries and new ones are answered
  ``shutting_down``, running solves finish and reply; a solve still running when the join times
  out is answered ``shutting_down`` there and its later result dropped. :func:`run` then closes
  the session with the queryable still declared (``stop(undeclare=False)``): with eclipse-zenoh
  1.10, a complete queryable undeclared beside another one on the key leaves the queriers'
  ``BEST_MATCHING`` route on the undeclared one (every query unanswered, 45 s and more, until
  the querier's session is reopened), while a closed session reroutes them to the other planner
  at once (``tests/test_security.py`` tests the fail-over).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import logging
import math
import resource
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import zenoh

from throwopt.errors import ConfigError
from throwopt.net.transport import (
    PLAN_KEY,
    SessionSettings,
    endpoints_in_effect,
    open_session,
    process_name,
    settings_from_args,
)
from throwopt.net.wire import (
    ErrorCode,
    ErrorReply,
    WireError,
    decode_request,
    encode_error,
    encode_plan,
    error_for_status,
    is_reply_status,
)
from throwopt.net.wire.binary import is_binary
from throwopt.net.wire.plan import PLAN_VERSION_PARAMETER, plan_version
from throwopt.net.wire.stages import ServiceStages, encode_stages
from throwopt.planner.config import WARM_UP_REQUEST
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import PlanStatus
from throwopt.services.lanes import Arrival, RequestLanes
from throwopt.services.plannerfactory import PlannerLike, default_planner_factory, load_factory
from throwopt.services.realtime import RealtimeGrant, normal_priority, realtime_scope
from throwopt.services.replylog import ReplyLog, ServiceStats
from throwopt.services.signals import stop_on_signals

__all__ = ["PlannerLike", "PlannerService", "ServiceStats", "run"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

#: The GIL switch interval of the service process [s] (Python's default is 5 ms): a thread
#: waiting to send a reply gets the GIL within this time instead of 5 ms.
SWITCH_INTERVAL_S = 0.0005
#: The Zenoh encoding of a plan reply: JSON (version 1) or binary (version 2).
PLAN_ENCODINGS = {
    False: zenoh.Encoding.APPLICATION_JSON,
    True: zenoh.Encoding.APPLICATION_OCTET_STREAM,
}


class PlannerService:
    """The queryable and its worker threads, on a session owned by the caller.

    Args:
        session: An open Zenoh session.
        planner_factory: Builds one planner; called once in each worker thread.
        workers: Worker threads (each with its own planner).
        key: The key to serve.
        max_queue: Requests waiting beyond the running ones before ``busy`` is answered.
        name: This server's name in the replies (default ``planner-<host>-<pid>``).
        test_delay_s: Testing only: extra latency before each solve [s], to make a slow planner.
        samples_dtype: dtype of the 1 ms samples on the wire (``"<f4"`` or ``"<f8"``).
        warm_up: Solve :data:`~throwopt.planner.config.WARM_UP_REQUEST` (a throw from rest)
            in each worker before serving, so that the first real query is warm.
        reply_margin_ms: Of a request's ``timeout_ms`` (the querier's whole budget, counted from
            the query's arrival here), this much is kept for what follows the solve: checking
            the plan, encoding and sending the reply, the querier decoding it [ms]. The planner
            gets ``timeout_ms`` less the time the request waited in the queue and this margin;
            a request with nothing left is answered ``planner_timeout`` at once. Measured for a
            mid-throw plan: encode 0.16 ms, decode 0.26 ms, 45 kB on loopback.
        long_request_ms: A request with a longer ``timeout_ms`` than this (or none) is long:
            at most ``workers - 1`` workers (1 with one worker) solve long requests at once.
        summary_interval_s: How often the log gets the replies' summary [s].
        first_per_kind: Error replies of one code (and late replies) logged one by one per
            summary interval.
    """

    def __init__(
        self,
        session: zenoh.Session,
        planner_factory: Callable[[], PlannerLike],
        *,
        workers: int = 2,
        key: str = PLAN_KEY,
        max_queue: int = 64,
        name: str | None = None,
        test_delay_s: float = 0.0,
        samples_dtype: str = "<f4",
        warm_up: bool = True,
        reply_margin_ms: float = 1.0,
        long_request_ms: float = 1000.0,
        summary_interval_s: float = 10.0,
        first_per_kind: int = 5,
    ) -> None:
        if workers < 1:
            raise ConfigError(f"workers={workers} must be >= 1")
        if max_queue < 1:
            raise ConfigError(f"max_queue={max_queue} must be >= 1")
        if not (math.isfinite(test_delay_s) and test_delay_s >= 0.0):
            raise ConfigError(f"test_delay_s={test_delay_s} must be finite and >= 0 s")
        self._session = session
        self._factory = planner_factory
        self.workers = workers
        self.key = key
        self.name = name or process_name("planner")
        self.test_delay_s = float(test_delay_s)
        self.samples_dtype = samples_dtype
        if not (math.isfinite(reply_margin_ms) and reply_margin_ms >= 0.0):
            raise ConfigError(f"reply_margin_ms={reply_margin_ms} must be finite and >= 0 ms")
        self.warm_up = warm_up
        self.reply_margin_ms = float(reply_margin_ms)
        if not (math.isfinite(long_request_ms) and long_request_ms > 0.0):
            raise ConfigError(f"long_request_ms={long_request_ms} must be finite and > 0 ms")
        self._lanes = RequestLanes(max_queue, max(1, workers - 1), float(long_request_ms))
        #: worker index -> the query it is solving; taken by whoever answers it first (the
        #: worker, or stop() once the join has timed out)
        self._in_flight: dict[int, zenoh.Query] = {}
        self._stopping = threading.Event()
        self._threads: list[threading.Thread] = []
        self._ready = threading.Barrier(workers + 1)
        self._queryable: Any = None
        self._lock = threading.Lock()
        self._counts: Counter[str] = Counter()
        self._by_code: Counter[str] = Counter()
        self._start_errors: list[BaseException] = []
        self.replies = ReplyLog(
            logger,
            name=self.name,
            first_per_kind=first_per_kind,
            summary_interval_s=summary_interval_s,
        )

    # -- lifecycle ---------------------------------------------------------------------------

    def start(self, timeout_s: float = 120.0) -> None:
        """Build and warm the planners, then declare the queryable."""
        for index in range(self.workers):
            thread = threading.Thread(
                target=self._worker, args=(index,), name=f"planner-worker-{index}", daemon=True
            )
            thread.start()
            self._threads.append(thread)
        try:
            self._ready.wait(timeout_s)
        except threading.BrokenBarrierError as exc:
            self._stopping.set()
            cause = self._start_errors[0] if self._start_errors else None
            raise ConfigError(f"planner workers did not start within {timeout_s} s: {cause}") from (
                cause or exc
            )
        if self.workers == 1:
            logger.warning(
                "one worker: a long request (a deadline over %g ms, or none) holds it, and "
                "short ones wait behind it; run 2 or more beside a robot",
                self._lanes.long_request_ms,
            )
        self._queryable = self._session.declare_queryable(self.key, self._on_query, complete=True)
        logger.info(
            "planner service %s serving %s with %d workers", self.name, self.key, self.workers
        )

    def stop(self, timeout_s: float = 10.0, *, undeclare: bool = True) -> None:
        """Stop serving: undeclare (unless ``undeclare`` is false: the caller closes the session
        next, see the module docstring), answer queued queries ``shutting_down``, join the
        workers."""
        self._stopping.set()
        if self._queryable is not None and undeclare:
            try:
                self._queryable.undeclare()
            except Exception as exc:  # a closed session: nothing left to undeclare
                logger.debug("undeclare: %s", exc)
            self._queryable = None
        for query, _, _ in self._lanes.drain():
            self._reply_error(query, ErrorReply(ErrorCode.SHUTTING_DOWN, "the service is stopping"))
        deadline_s = time.monotonic() + timeout_s
        for thread in self._threads:
            thread.join(max(0.0, deadline_s - time.monotonic()))
        alive = [t.name for t in self._threads if t.is_alive()]
        if alive:
            logger.warning("workers still running after %.1f s: %s", timeout_s, alive)
        with self._lock:
            unanswered = list(self._in_flight.values())
            self._in_flight.clear()
        for query in unanswered:
            self._reply_error(
                query,
                ErrorReply(
                    ErrorCode.SHUTTING_DOWN,
                    f"the service stopped before this solve finished ({timeout_s:g} s)",
                ),
            )
        self.replies.log_summary(force=True)
        logger.info("planner service %s stopped: %s", self.name, self.stats)

    def __enter__(self) -> PlannerService:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    @property
    def stats(self) -> ServiceStats:
        with self._lock:
            return ServiceStats(
                received=self._counts["received"],
                plan_replies=self._counts["plan"],
                error_replies=self._counts["error"],
                by_code=dict(self._by_code),
                reply_failures=self._counts["reply_failure"],
                late_replies=self._counts["late"],
            )

    # -- serving -----------------------------------------------------------------------------

    def _count(self, name: str, code: str | None = None) -> None:
        with self._lock:
            self._counts[name] += 1
            if code is not None:
                self._by_code[code] += 1

    def _on_query(self, query: zenoh.Query) -> None:
        received_s = time.monotonic()
        received_cpu_s = time.thread_time()
        self._count("received")
        self.replies.query()
        try:
            if self._stopping.is_set():
                self._reply_error(
                    query, ErrorReply(ErrorCode.SHUTTING_DOWN, "the service is stopping")
                )
                return
            payload = query.payload
            if payload is None:
                self._reply_error(
                    query,
                    ErrorReply(
                        ErrorCode.MALFORMED, "the query has no payload; expected a plan request"
                    ),
                )
                return
            try:
                request = decode_request(payload.to_bytes())
                version = plan_version(query.parameters.get(PLAN_VERSION_PARAMETER))
            except WireError as exc:
                self._reply_error(query, ErrorReply.from_wire_error(exc))
                return
            intake_cpu_ms = 1e3 * (time.thread_time() - received_cpu_s)
            arrival = Arrival(received_s, time.monotonic(), intake_cpu_ms, version)
            refused = self._lanes.put((query, request, arrival))
            if refused == "closed":
                self._reply_error(
                    query, ErrorReply(ErrorCode.SHUTTING_DOWN, "the service is stopping")
                )
            elif refused is not None:
                lane = "long" if self._lanes.is_long(request) else "short"
                self._reply_error(
                    query,
                    ErrorReply(
                        ErrorCode.BUSY,
                        f"{self._lanes.capacity} {lane} requests are already waiting; try again",
                    ),
                )
        except Exception as exc:  # never let the Zenoh callback die silently
            logger.exception("query handling failed")
            self._reply_error(
                query, ErrorReply(ErrorCode.INTERNAL, f"query handling failed: {exc}")
            )

    def _worker(self, index: int) -> None:
        try:
            planner = self._factory()
            if self.warm_up:
                start_s = time.perf_counter()
                prepare = getattr(planner, "warm_up", None)
                if callable(prepare):
                    prepare()  # the planner's own: every solver of its fast path built
                plan = planner.solve(WARM_UP_REQUEST)
                logger.info(
                    "worker %d warm in %.0f ms (%s)",
                    index,
                    1e3 * (time.perf_counter() - start_s),
                    plan.status.value,
                )
        except Exception as exc:
            logger.exception("worker %d could not build its planner", index)
            self._start_errors.append(exc)
            self._ready.abort()
            return
        try:
            self._ready.wait()
        except threading.BrokenBarrierError:
            return
        while not self._stopping.is_set():
            taken = self._lanes.get(0.05, index)
            if taken is None:
                continue
            (query, request, arrival), is_long = taken
            received_s = arrival.received_s
            taken_s = time.monotonic()
            with self._lock:
                self._in_flight[index] = query
            try:
                with normal_priority() if is_long else contextlib.nullcontext():
                    outcome, stages = self._serve(planner, request, arrival)
            except Exception as exc:  # never let a worker die: its query would go unanswered
                logger.exception("serving %s failed", request)
                outcome = ErrorReply(ErrorCode.INTERNAL, f"serving the request failed: {exc}")
                stages = None
            finally:
                if is_long:
                    self._lanes.done()
            with self._lock:
                mine = self._in_flight.pop(index, None) is query
            if not mine:
                what = outcome.code.value if isinstance(outcome, ErrorReply) else "plan"
                logger.info("%s reply dropped: answered shutting_down while it was solved", what)
                continue
            done_s = time.monotonic()
            if request.timeout_ms is not None and 1e3 * (done_s - received_s) > request.timeout_ms:
                self._count("late")
                self.replies.late(
                    total_ms=1e3 * (done_s - received_s),
                    queued_ms=1e3 * (taken_s - received_s),
                    serve_ms=1e3 * (done_s - taken_s),
                    timeout_ms=request.timeout_ms,
                )
            if isinstance(outcome, ErrorReply):
                self._reply_error(query, outcome)
            else:
                self._reply_plan(query, outcome, stages)
            self.replies.log_summary()

    def _budgeted(self, request: PlanRequest, waited_ms: float) -> PlanRequest | None:
        """``request`` with the solver's share of its deadline, after ``waited_ms`` here;
        ``None`` if none is left."""
        if request.timeout_ms is None:
            return request
        left_ms = request.timeout_ms - waited_ms - self.reply_margin_ms
        if left_ms <= 0.0:
            return None
        return dataclasses.replace(request, timeout_ms=left_ms)

    def _serve(
        self, planner: PlannerLike, request: PlanRequest, arrival: Arrival
    ) -> tuple[bytes | ErrorReply, ServiceStages | None]:
        """Solve ``request``: the plan reply's payload and its stages, or the error reply."""
        received_s = arrival.received_s
        try:
            if self.test_delay_s > 0.0:
                time.sleep(self.test_delay_s)  # testing only: simulate a slow planner
            solve_start_s = time.monotonic()
            solve_start_cpu_s = time.thread_time()
            waited_ms = 1e3 * (solve_start_s - received_s)
            budgeted = self._budgeted(request, waited_ms)
            if budgeted is None:
                return ErrorReply(
                    ErrorCode.PLANNER_TIMEOUT,
                    f"the request waited {waited_ms:.1f} ms here; its timeout_ms="
                    f"{request.timeout_ms:g} less the {self.reply_margin_ms:g} ms reply "
                    "margin leaves no time to solve",
                    PlanStatus.TIMEOUT,
                ), None
            plan = planner.solve(budgeted)
            solve_end_s = time.monotonic()
            solve_end_cpu_s = time.thread_time()
            self.replies.solved(plan.solve_time_ms)
            logger.debug(
                "%s %.1f ms after arrival (solve %.1f ms of a %s ms budget): %s",
                plan.status.value,
                1e3 * (solve_end_s - received_s),
                plan.solve_time_ms,
                "default" if budgeted.timeout_ms is None else f"{budgeted.timeout_ms:.1f}",
                plan.message,
            )
        except Exception as exc:
            logger.exception("planner raised on %s", request)
            return ErrorReply(ErrorCode.INTERNAL, f"the planner raised: {exc}"), None
        try:
            if not is_reply_status(plan.status):
                return error_for_status(plan), None
            payload = encode_plan(
                plan,
                server=self.name,
                samples_dtype=self.samples_dtype,
                version=arrival.plan_version,
            )
        except Exception as exc:
            logger.exception("cannot encode the plan (%r)", getattr(plan, "status", None))
            return ErrorReply(ErrorCode.INTERNAL, f"cannot encode the plan: {exc}"), None
        stages = ServiceStages(
            received_s=received_s,
            queued_s=arrival.queued_s,
            solve_start_s=solve_start_s,
            solve_end_s=solve_end_s,
            encoded_s=time.monotonic(),
            intake_cpu_ms=arrival.intake_cpu_ms,
            solve_cpu_ms=1e3 * (solve_end_cpu_s - solve_start_cpu_s),
            encode_cpu_ms=1e3 * (time.thread_time() - solve_end_cpu_s),
        )
        return payload, stages

    def _reply_plan(self, query: zenoh.Query, payload: bytes, stages: ServiceStages | None) -> None:
        try:
            query.reply(
                self.key,
                payload,
                encoding=PLAN_ENCODINGS[is_binary(payload)],
                attachment=None if stages is None else encode_stages(stages),
            )
            self._count("plan")
            self.replies.plan()
        except Exception as exc:  # the querier has gone (deadline passed): nothing to answer
            self._count("reply_failure")
            logger.info("plan reply not sent: %s", exc)
        finally:
            _drop(query)

    def _reply_error(self, query: zenoh.Query, error: ErrorReply) -> None:
        error = ErrorReply(error.code, error.message, error.status, self.name)
        try:
            query.reply_err(encode_error(error), encoding=zenoh.Encoding.APPLICATION_JSON)
            self._count("error", error.code.value)
            self.replies.error(error.code.value, error.message)
        except Exception as exc:  # the querier has gone
            self._count("reply_failure")
            logger.info("error reply %s not sent: %s", error.code.value, exc)
        finally:
            _drop(query)


def _drop(query: zenoh.Query) -> None:
    try:
        query.drop()
    except Exception as exc:  # already dropped
        logger.debug("query drop: %s", exc)


# --------------------------------------------------------------------------------------------
# program


def run(args: argparse.Namespace) -> int:
    """Serve until SIGTERM or SIGINT; prints one JSON line ``{"event": "ready", ...}`` when
    serving and ``{"event": "stopped", ...}`` at the end."""
    settings = settings_from_args(args)
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    # before any thread starts: the session's and the workers inherit it
    with realtime_scope(args, "planner") as grant:
        return _run(args, settings, grant)


def _run(args: argparse.Namespace, settings: SessionSettings, grant: RealtimeGrant) -> int:
    """:func:`run` once the process has its scheduling (``grant``)."""
    if args.planner_factory and args.budget_clock != "wall":
        raise ConfigError("--budget-clock is for the default planner, not --planner-factory")
    if args.planner_factory and getattr(args, "robot", None):
        raise ConfigError("--robot is for the default planner, not --planner-factory")
    factory = (
        load_factory(args.planner_factory)
        if args.planner_factory
        else default_planner_factory(args.budget_clock, getattr(args, "robot", None))
    )
    endpoints = endpoints_in_effect(settings)  # listen, connect: the options or --config
    with stop_on_signals(threading.Event(), logger=logger) as stop:
        session = open_session(settings)
        try:
            service = PlannerService(
                session,
                factory,
                workers=args.workers,
                max_queue=args.queue,
                name=args.name,
                test_delay_s=args.test_delay_ms / 1e3,
                samples_dtype="<" + args.samples_dtype,
                long_request_ms=args.long_request_ms,
            )
            service.start()
            try:
                _announce("ready", service, endpoints, grant)
                while not stop.wait(0.2):
                    service.replies.log_summary()  # when due: every summary_interval_s
            finally:
                service.stop(undeclare=False)  # the session's close fails the queriers over
            _announce("stopped", service, endpoints, grant)
        finally:
            session.close()
    return 0


def _announce(
    event: str,
    service: PlannerService,
    endpoints: dict[str, list[str]],
    grant: RealtimeGrant,
) -> None:
    stats = service.stats
    line = {
        "event": event,
        "name": service.name,
        "key": service.key,
        "workers": service.workers,
        "listen": endpoints["listen"],
        "connect": endpoints["connect"],
        "received": stats.received,
        "plan_replies": stats.plan_replies,
        "error_replies": stats.error_replies,
        "realtime": grant.to_json(),
    }
    if event == "stopped":
        usage = resource.getrusage(resource.RUSAGE_SELF)
        line["cpu_s"] = round(usage.ru_utime + usage.ru_stime, 3)
    print(json.dumps(line), flush=True)
    sys.stdout.flush()
