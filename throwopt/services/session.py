"""A teleop session recorded (``throwopt teleop --record DIR``), for looking at after the run
and for replaying it (``throwopt simulate DIR``).

``DIR`` gets:

* ``mocap.csv``: every mocap frame the client received, in the recording format
  (``DESIGN.md``): ``simulate``, ``detect``, ``calibrate`` and ``bridge`` read it;
* ``session.mcap``: what the client did, in MCAP (JSON messages with JSON schemas), which
  Foxglove and the ``mcap`` tools open: ``/teleop/tick`` every tick (time, alpha, the joint
  command sent, the measured position, the events with their values), ``/teleop/status``
  (each status published), ``/plan/query`` (each plan query: the request, the plan's status,
  solve time, round trip, deadline, message, the release);
* ``can.blf``: every CAN frame sent and received (``--can-log`` unless given elsewhere;
  ``throwopt replay-can``);
* ``robot.toml`` and ``robot.urdf``: the robot in effect (``--robot`` and the flags given over
  it: :func:`throwopt.robot.robotfile.robot_file_text`) and a copy of its URDF, which the
  ``robot.toml`` names: ``simulate DIR`` runs this arm unless ``--robot`` says otherwise, and the
  folder stays whole when it is moved;
* ``session.json``: what was recorded: the command line, the files, the counts, and
  ``mocap_arrival_offset_s``, the median of each kept frame's arrival on the client's clock
  less its own time (what puts ``mocap.csv`` on the ticks' clock).

MCAP because it is one file per run that the robotics tools read (Foxglove plots the JSON
fields over time, the ``mcap`` CLI lists and filters it) and that a Python reader (``mcap``)
gives back message by message; the mocap stays a CSV so that every ``throwopt`` command that
takes a recording takes it. :func:`read_ticks` reads the ticks back.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from throwopt.errors import ConfigError
from throwopt.experiment.trials import SESSION_MOCAP_FILE
from throwopt.jsonio import to_jsonable
from throwopt.net.wire import Telemetry
from throwopt.operator.recording import ArmFrame, Recording, write_recording
from throwopt.robot.robotfile import RobotFile, robot_file_text
from throwopt.teleop.source import MocapSource, ReceivedFrame

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = [
    "MOCAP_FILE",
    "ROBOT_FILE",
    "ROBOT_URDF_FILE",
    "SESSION_FILE",
    "SessionRecorder",
    "read_ticks",
    "session_robot_file",
]

MOCAP_FILE = SESSION_MOCAP_FILE
MCAP_FILE = "session.mcap"
CAN_FILE = "can.blf"
SESSION_FILE = "session.json"
ROBOT_FILE = "robot.toml"
ROBOT_URDF_FILE = "robot.urdf"

_SCHEMAS = {
    "/teleop/tick": {
        "type": "object",
        "properties": {
            "t_s": {"type": "number"},
            "alpha": {"type": ["number", "null"]},
            "q_cmd_rad": {"type": "array", "items": {"type": ["number", "null"]}},
            "measured_q_rad": {"type": ["array", "null"]},
            "mode": {"type": "string"},
            "events": {"type": "array", "items": {"type": "string"}},
            "values": {"type": "array", "items": {"type": "object"}},
        },
    },
    "/teleop/status": {"type": "object"},
    "/plan/query": {"type": "object"},
}


class _Tap:
    """A mocap source whose frames are also kept for ``mocap.csv``: those in time order (a
    frame not after the last one kept, a duplicate or a second publisher's late one, is left
    out, as the client's intake drops it)."""

    def __init__(self, source: MocapSource, frames: list[ArmFrame], offsets: list[float]) -> None:
        self._source = source
        self._frames = frames
        self._offsets = offsets  # each kept frame's arrival less its time [s]

    def poll(self, now_s: float) -> Sequence[ReceivedFrame]:
        received = self._source.poll(now_s)
        for r in received:
            t = r.frame.t_s
            if math.isfinite(t) and (not self._frames or t > self._frames[-1].t_s):
                self._frames.append(r.frame)
                self._offsets.append(r.arrival_s - t)
        return received

    def __getattr__(self, name: str) -> Any:
        return getattr(self._source, name)


class SessionRecorder:
    """Writes one session into ``directory`` (the module docstring says what); ``robot``: the
    robot in effect, written at once (``None``: no ``robot.toml``).

    Raises:
        ConfigError: ``directory`` holds a recorded session already, or cannot be made or
            written.
    """

    def __init__(
        self, directory: str | Path, *, argv: Sequence[str] = (), robot: RobotFile | None = None
    ) -> None:
        self.directory = Path(directory)
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"--record {directory}: cannot make the folder ({exc})") from exc
        for name in (MOCAP_FILE, MCAP_FILE, SESSION_FILE, ROBOT_FILE):
            if (self.directory / name).exists():
                raise ConfigError(
                    f"--record {directory}: it holds a recorded session already ({name}); "
                    "give a new folder"
                )
        self._has_robot = robot is not None
        if robot is not None:
            _write_robot(self.directory, robot)
        self._argv = list(argv)
        self._lock = threading.Lock()
        self._frames: list[ArmFrame] = []
        self._arrival_offsets: list[float] = []
        self._stream = open(self.directory / MCAP_FILE, "wb")
        self._writer = Writer(self._stream, compression=CompressionType.NONE)
        self._writer.start(profile="", library="throwopt")
        self._channels: dict[str, int] = {}
        for topic, schema in _SCHEMAS.items():
            schema_id = self._writer.register_schema(
                name=topic.strip("/").replace("/", "."),
                encoding="jsonschema",
                data=json.dumps(schema).encode(),
            )
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_id
            )
        self.counts = {topic: 0 for topic in _SCHEMAS}
        self._closed = False
        self._failed = False

    @property
    def can_log_path(self) -> str:
        return str(self.directory / CAN_FILE)

    def tap(self, source: MocapSource) -> MocapSource:
        """``source``, its frames kept for ``mocap.csv``."""
        return _Tap(source, self._frames, self._arrival_offsets)

    def _write(self, topic: str, payload: dict[str, Any]) -> None:
        """One message; a failed write (a full disk) is logged once and ends the recording
        of messages, never the run."""
        with self._lock:
            if self._closed or self._failed:
                return
            try:
                data = json.dumps(to_jsonable(payload), allow_nan=False).encode()
                now_ns = time.time_ns()
                self._writer.add_message(
                    channel_id=self._channels[topic],
                    log_time=now_ns,
                    publish_time=now_ns,
                    data=data,
                )
            except (OSError, ValueError, TypeError) as exc:
                self._failed = True
                logger.error("--record: writing %s failed (%s); no more messages", topic, exc)
                return
            self.counts[topic] += 1

    def tick(self, sample: Telemetry, measured_q_rad: Any) -> None:
        """One tick: its telemetry sample and the position the motors measured."""
        self._write(
            "/teleop/tick",
            {
                "t_s": sample.t_s,
                "alpha": _finite(sample.alpha),
                "q_cmd_rad": [_finite(q) for q in sample.q_cmd_rad],
                "measured_q_rad": None
                if measured_q_rad is None
                else [_finite(float(q)) for q in measured_q_rad],
                "mode": sample.mode,
                "events": list(sample.events),
                "values": [
                    {k: (_finite(v) if isinstance(v, float) else v) for k, v in vals.items()}
                    for vals in sample.values
                ],
            },
        )

    def status(self, state: str, details: dict[str, Any]) -> None:
        self._write("/teleop/status", {"state": state, **details})

    def query(self, payload: dict[str, Any]) -> None:
        self._write("/plan/query", payload)

    def close(self) -> dict[str, Any]:
        """Finish the files; what was written (also in ``session.json``)."""
        with self._lock:
            if self._closed:
                return {}
            self._closed = True
            try:
                self._writer.finish()
            except (OSError, ValueError) as exc:
                logger.error("--record: finishing %s failed: %s", MCAP_FILE, exc)
            self._stream.close()
        files = {"mcap": MCAP_FILE}
        if self._has_robot:
            files |= {"robot": ROBOT_FILE, "urdf": ROBOT_URDF_FILE}
        if self._frames:
            write_recording(
                self.directory / MOCAP_FILE,
                Recording.from_frames(self._frames, source=str(self.directory / MOCAP_FILE)),
            )
            files["mocap"] = MOCAP_FILE
        if (self.directory / CAN_FILE).exists():
            files["can"] = CAN_FILE
        summary = {
            "argv": self._argv,
            "files": files,
            "frames": len(self._frames),
            "messages": dict(self.counts),
        }
        offsets = [o for o in self._arrival_offsets if math.isfinite(o)]
        if offsets:  # the frames' times to the ticks' clock (`throwopt view`)
            summary["mocap_arrival_offset_s"] = sorted(offsets)[len(offsets) // 2]
        (self.directory / SESSION_FILE).write_text(json.dumps(summary, indent=1) + "\n")
        return summary


def _write_robot(directory: Path, robot: RobotFile) -> None:
    """``robot.toml`` (``robot`` as its text) naming ``robot.urdf`` (a copy of its URDF)."""
    urdf = directory / ROBOT_URDF_FILE
    try:
        urdf.write_bytes(robot.urdf_path.read_bytes())
        copy = replace(robot, urdf_path=urdf.resolve())
        (directory / ROBOT_FILE).write_text(robot_file_text(copy, folder=directory))
    except OSError as exc:
        raise ConfigError(f"--record {directory}: cannot write the robot file ({exc})") from exc


def session_robot_file(directory: str | Path) -> Path | None:
    """The robot file a recorded session ran with (``DIR/robot.toml``), ``None`` if it has none
    (a session recorded without one)."""
    path = Path(directory) / ROBOT_FILE
    return path if path.is_file() else None


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


def read_ticks(directory: str | Path) -> list[dict[str, Any]]:
    """The ``/teleop/tick`` messages of a recorded session, in order.

    Raises:
        ConfigError: no recorded session there.
    """
    path = Path(directory) / MCAP_FILE
    if not path.is_file():
        raise ConfigError(f"{directory}: no recorded session ({MCAP_FILE} missing)")
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        return [
            json.loads(message.data)
            for _, _, message in reader.iter_messages(topics=["/teleop/tick"])
        ]
