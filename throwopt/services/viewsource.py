"""Where ``throwopt view`` gets what it draws: a recorded session (``teleop --record DIR``)
read into a :class:`~throwopt.sim.scene.SceneTrack`, or a running teleop client heard over
Zenoh (:class:`LiveTrack`).

**A recorded session.** The ticks of ``session.mcap`` give the time, the command, the measured
position and alpha; each ``/plan/query`` with a usable plan gives its path (the frames'
setpoints and the release, :func:`throwopt.services.telemetry.plan_path`), shown from the tick
at which its reply was written (the messages' log times put it on the ticks' clock);
``mocap.csv`` gives the operator's arm, put on the ticks' clock by ``session.json``'s
``mocap_arrival_offset_s``.

**Live.** :class:`LiveTrack` subscribes to one client's telemetry (``throwopt/v1/telemetry/
<name>``: the command and alpha; the executed path drawn live is the command's, the telemetry
carries no measured position), its plans (``throwopt/v1/telemetry/<name>/plan``) and the
operator's mocap (``throwopt/v1/mocap/*``, as ``throwopt bridge`` or a ``--source zenoh``
setup publishes it; a teleop client replaying a recording or its synthetic operator puts no
mocap on the network, and the operator is then not drawn). Frames and plans are stamped with
the client's time of the last tick heard when they arrive.
"""

from __future__ import annotations

import json
import logging
import math
import threading
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from throwopt.errors import ConfigError
from throwopt.net.transport import KEY_PREFIX, telemetry_key
from throwopt.net.wire import WireError, decode_arm_frame, decode_telemetry
from throwopt.operator.recording import ArmFrame, Recording, read_recording
from throwopt.robot.model import RobotModel
from throwopt.services.session import MCAP_FILE, MOCAP_FILE, SESSION_FILE
from throwopt.services.telemetry import PLAN_PATH_SCHEMA
from throwopt.sim.scene import DEFAULT_OPERATOR_OFFSET_M, PlannedPath, SceneTrack

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["LiveTrack", "planned_path", "read_session_track"]


def _vector(values: Any, n: int) -> list[float]:
    if not isinstance(values, list) or len(values) != n:
        return [math.nan] * n
    return [math.nan if v is None else float(v) for v in values]


def planned_path(model: RobotModel, path: dict[str, Any], shown_from_s: float) -> PlannedPath:
    """A plan's path message (:func:`throwopt.services.telemetry.plan_path`) as drawn.

    Raises:
        ValueError, TypeError: it is not one, or its rows do not fit ``model``.
    """
    if path.get("schema") != PLAN_PATH_SCHEMA:
        raise ValueError(f"not a {PLAN_PATH_SCHEMA} message")
    q = np.asarray(path.get("q_rad"), dtype=float)
    if q.ndim != 2 or q.shape[1] != model.nq or q.shape[0] == 0:
        raise ValueError(f"q_rad must be (K, {model.nq}), got {q.shape}")
    index = path.get("release_index", q.shape[0])
    if not isinstance(index, int) or isinstance(index, bool):
        raise ValueError(f"release_index must be an integer, got {index!r}")
    position, velocity = path.get("release_ball_position_m"), path.get("release_ball_velocity_mps")
    return PlannedPath.from_frames(
        model,
        shown_from_s,
        str(path.get("status", "")),
        q,
        index,
        None if position is None else np.asarray(position, dtype=float),
        None if velocity is None else np.asarray(velocity, dtype=float),
    )


def read_session_track(
    directory: str | Path,
    model: RobotModel,
    *,
    operator_offset_m: Sequence[float] = DEFAULT_OPERATOR_OFFSET_M,
) -> SceneTrack:
    """A recorded session (the module docstring says what of it) as a track.

    Raises:
        ConfigError: no recorded session in ``directory``, an unreadable one, or one without
            a tick holding a joint position.
    """
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    folder = Path(directory)
    path = folder / MCAP_FILE
    if not path.is_file():
        raise ConfigError(f"{directory}: no recorded session ({MCAP_FILE} missing)")
    ticks: list[tuple[int, dict[str, Any]]] = []
    queries: list[tuple[int, dict[str, Any]]] = []
    try:
        with open(path, "rb") as stream:
            for _, channel, message in make_reader(stream).iter_messages(
                topics=["/teleop/tick", "/plan/query"]
            ):
                payload = json.loads(message.data)
                if not isinstance(payload, dict):
                    raise ValueError(f"a {channel.topic} message is not a JSON object")
                target = ticks if channel.topic == "/teleop/tick" else queries
                target.append((int(message.log_time), payload))
    except (McapError, OSError, ValueError, KeyError, EOFError) as exc:
        raise ConfigError(f"{path}: not a readable recorded session ({exc})") from exc
    # one row per tick time, in time order (a tick without a time is not drawn)
    rows: dict[float, tuple[int, dict[str, Any]]] = {}
    for log_time, tick in ticks:
        t = tick.get("t_s")
        if isinstance(t, int | float) and math.isfinite(t) and t not in rows:
            rows[float(t)] = (log_time, tick)
    if not rows:
        raise ConfigError(f"{path}: the session holds no tick")
    times = sorted(rows)
    n = model.nq
    log_ns = np.array([rows[t][0] for t in times], dtype=float)
    try:
        q_cmd = np.array([_vector(rows[t][1].get("q_cmd_rad"), n) for t in times])
        measured = np.array([_vector(rows[t][1].get("measured_q_rad"), n) for t in times])
        alpha = np.array(
            [
                math.nan if rows[t][1].get("alpha") is None else float(rows[t][1]["alpha"])
                for t in times
            ]
        )
    except (TypeError, ValueError) as exc:
        raise ConfigError(
            f"{path}: a tick's joint positions or alpha are not numbers ({exc})"
        ) from exc
    mode = [str(rows[t][1].get("mode", "")) for t in times]
    if not np.any(np.all(np.isfinite(q_cmd), axis=1) | np.all(np.isfinite(measured), axis=1)):
        raise ConfigError(f"{path}: no tick holds a joint position (command or measured)")
    plans = []
    for log_time, query in queries:
        plan = query.get("path")
        if not isinstance(plan, dict):
            continue
        shown = float(np.interp(float(log_time), log_ns, np.asarray(times)))
        try:
            plans.append(planned_path(model, plan, shown))
        except (TypeError, ValueError) as exc:
            logger.warning("%s: a plan query's path is not drawn (%s)", path, exc)
    operator, offset_s = _operator(folder, times[0])
    return SceneTrack.build(
        model,
        times,
        q_cmd,
        measured_q_rad=measured,
        alpha=alpha,
        mode=mode,
        operator=operator,
        operator_clock_offset_s=offset_s,
        operator_offset_m=operator_offset_m,
        plans=plans,
    )


def _operator(folder: Path, first_tick_s: float) -> tuple[Recording | None, float]:
    """The session's mocap and the offset from its clock to the ticks' (the recorded one, or
    else the first frame at the first tick)."""
    if not (folder / MOCAP_FILE).is_file():
        return None, 0.0
    recording = read_recording(folder / MOCAP_FILE)
    if len(recording) == 0:
        return None, 0.0
    offset = None
    try:
        summary = json.loads((folder / SESSION_FILE).read_text())
        value = summary.get("mocap_arrival_offset_s")
        if isinstance(value, int | float) and math.isfinite(value):
            offset = float(value)
    except (OSError, ValueError, AttributeError):
        pass
    if offset is None:
        offset = first_tick_s - float(recording.t_s[0])
    return recording, offset


class LiveTrack:
    """One teleop client's last ``window_s`` of telemetry, its plans and the operator's mocap,
    heard over Zenoh (session not owned; thread-safe).

    Args:
        session: The Zenoh session.
        model: The robot the client drives.
        client: The client's name (``teleop --name``); None: the first heard.
        window_s: How much is kept [s].
        operator_offset_m: Where the operator's shoulder is drawn (base frame) [m].
    """

    def __init__(
        self,
        session: zenoh.Session,
        model: RobotModel,
        *,
        client: str | None = None,
        window_s: float = 10.0,
        operator_offset_m: Sequence[float] = DEFAULT_OPERATOR_OFFSET_M,
    ) -> None:
        self.model = model
        self.client = client
        self.window_s = float(window_s)
        self.operator_offset_m = tuple(float(v) for v in operator_offset_m)
        self.rejected = 0
        self._lock = threading.Lock()
        self._ticks: deque[tuple[float, tuple[float, ...], float, str]] = deque()
        self._frames: deque[tuple[float, ArmFrame]] = deque()
        self._plans: deque[PlannedPath] = deque(maxlen=4)
        telemetry = telemetry_key(client) if client else f"{KEY_PREFIX}/telemetry/*"
        self._subscribers = [
            session.declare_subscriber(telemetry, self._on_telemetry),
            session.declare_subscriber(f"{telemetry}/plan", self._on_plan),
            session.declare_subscriber(f"{KEY_PREFIX}/mocap/*", self._on_mocap),
        ]

    @property
    def last_t_s(self) -> float:
        with self._lock:
            return self._ticks[-1][0] if self._ticks else math.nan

    def _on_telemetry(self, sample: zenoh.Sample) -> None:
        try:
            tick = decode_telemetry(sample.payload.to_bytes())
        except WireError as exc:
            self.rejected += 1
            logger.warning("telemetry sample rejected: %s", exc)
            return
        if len(tick.q_cmd_rad) != self.model.nq or not math.isfinite(tick.t_s):
            self.rejected += 1
            return
        with self._lock:
            if self.client is None:
                self.client = tick.client
            if tick.client != self.client:
                return
            if self._ticks and tick.t_s <= self._ticks[-1][0]:
                if tick.t_s < self._ticks[-1][0] - 1.0:  # the client started again
                    self._ticks.clear()
                    self._frames.clear()
                    self._plans.clear()
                else:
                    return
            self._ticks.append((tick.t_s, tick.q_cmd_rad, tick.alpha, tick.mode))
            while self._ticks and self._ticks[0][0] < tick.t_s - self.window_s:
                self._ticks.popleft()

    def _on_plan(self, sample: zenoh.Sample) -> None:
        client = str(sample.key_expr).split("/")[-2]
        try:
            path = json.loads(sample.payload.to_bytes())
            if not isinstance(path, dict):
                raise ValueError("not an object")
            with self._lock:
                if self.client is not None and client != self.client:
                    return
                shown = self._ticks[-1][0] if self._ticks else -math.inf
            plan = planned_path(self.model, path, shown)
        except (TypeError, ValueError) as exc:
            self.rejected += 1
            logger.warning("plan path rejected: %s", exc)
            return
        with self._lock:
            self._plans.append(plan)

    def _on_mocap(self, sample: zenoh.Sample) -> None:
        try:
            _, frame = decode_arm_frame(sample.payload.to_bytes())
        except WireError as exc:
            self.rejected += 1
            logger.warning("mocap sample rejected: %s", exc)
            return
        with self._lock:
            if not self._ticks:
                return
            t = self._ticks[-1][0]
            if self._frames and t <= self._frames[-1][0]:
                self._frames[-1] = (t, frame)
            else:
                self._frames.append((t, frame))
            while self._frames and self._frames[0][0] < t - self.window_s:
                self._frames.popleft()

    def snapshot(self, *, last_s: float | None = None) -> SceneTrack | None:
        """What was heard so far (the last ``last_s`` [s] of it, if given: what a frame
        draws, without the forward kinematics of the whole window), as a track; None before
        the first tick."""
        with self._lock:
            ticks = list(self._ticks)
            frames = list(self._frames)
            plans = list(self._plans)
        if not ticks:
            return None
        if last_s is not None:
            since = ticks[-1][0] - last_s
            ticks = [tick for tick in ticks if tick[0] >= since]
            frames = [frame for frame in frames if frame[0] >= since] or frames[-1:]
        operator = None
        if frames:
            operator = Recording.from_frames(
                [ArmFrame(t, f.shoulder_m, f.elbow_m, f.hand_m) for t, f in frames],
                source="live",
            )
        return SceneTrack.build(
            self.model,
            [t for t, _, _, _ in ticks],
            np.array([q for _, q, _, _ in ticks], dtype=float),
            alpha=[a for _, _, a, _ in ticks],
            mode=[m for _, _, _, m in ticks],
            operator=operator,
            operator_offset_m=self.operator_offset_m,
            plans=plans,
        )

    def close(self) -> None:
        for subscriber in self._subscribers:
            subscriber.undeclare()
