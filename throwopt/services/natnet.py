"""OptiTrack Motive rigid bodies as :class:`~throwopt.operator.recording.ArmFrame` s, through NatNet.

The ``natnet`` package (PyPI, ``natnet>=0.3,<0.4``; ``pip install 'throwopt[natnet]'``) is the
client: :class:`natnet.NatNetClient`, by default in **unicast** mode (it sends ``NAT_CONNECT``
from its command socket to ``server:command_port`` and keeps the subscription alive with
``NAT_KEEPALIVE``; Motive's *Transmission Type* must be *Unicast*; multicast is an option, not
tested here). Its two receiver threads call
:meth:`NatNetSource._on_data_frame` with each :class:`natnet.DataFrame`; the frame is converted
by the pure functions below and queued for the control loop's :meth:`NatNetSource.poll`.

The three rigid bodies (Motive's streaming ids, configurable) and what they give:

* ``upper_arm_id``: its pivot is the shoulder centre (the recording's origin) and its
  orientation the upper arm's ``ua_quat_wxyz``;
* ``forearm_id``: its pivot is the elbow centre (``elbow_m``) and its orientation the forearm's
  ``fa_quat_wxyz``;
* ``hand_id``: its pivot is the hand (``hand_m``).

Set the pivots and the bodies' local axes in Motive so that each body's x runs proximal to
distal and y along the elbow hinge (the recording format's segment axes). Positions are metres
(Motive's streaming unit), taken relative to the shoulder body and rotated into the recording
frame by ``rotation_motive_to_recording_wxyz`` (identity when Motive streams *Up Axis: Z* with
x the operator's frontal direction; ``(cos 45deg, sin 45deg, 0, 0)`` turns Motive's default
Y-up world into z-up). NatNet sends quaternions as ``qx, qy, qz, qw`` (natnet's ``RigidBody.rot``
keeps that order); the recording format's are ``w, x, y, z``.

A body that Motive marks as not tracked (``tracking_valid`` False), that is missing from the
frame or that carries non-finite numbers gives NaN for what it provides (without the shoulder
body every position is NaN): occluded segments are normal input, never an error.

Frame times: ``t_s`` is Motive's own frame timestamp (``suffix.timestamp``) mapped onto the
client clock by :class:`FrameClock`, so that the spacing of the frames is the cameras' and not
the network's jitter.

What is tested (``tests/test_natnet.py``): the whole protocol path through the real natnet 0.3.0
client (connect handshake, unicast keep-alives, frame parsing, threads, shutdown) against a fake
Motive server that speaks NatNet 4.0 over UDP on 127.0.0.1 (``tests/natnet_fake_server.py``),
and the bridge process publishing its frames on Zenoh. What is not: a real Motive server (its
packets beyond what the fake sends, other NatNet versions, multicast, a network between
machines).
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np

from throwopt.errors import ConfigError
from throwopt.operator.recording import ArmFrame
from throwopt.operator.retarget import quat_to_matrix
from throwopt.teleop.clock import Clock

if TYPE_CHECKING:
    from throwopt.teleop.source import ReceivedFrame

__all__ = [
    "DEFAULT_COMMAND_PORT",
    "BodyPose",
    "FrameClock",
    "NatNetSource",
    "RigidBodyIds",
    "arm_frame_from_bodies",
    "tracked_bodies",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

#: Motive's default command port (UDP); its data port is the next one.
DEFAULT_COMMAND_PORT = 1510
IDENTITY_WXYZ = (1.0, 0.0, 0.0, 0.0)
_NAN3 = (math.nan,) * 3
_NAN4 = (math.nan,) * 4


@dataclass(frozen=True, slots=True)
class RigidBodyIds:
    """Motive's streaming ids of the three rigid bodies (distinct, >= 0)."""

    upper_arm: int = 1
    forearm: int = 2
    hand: int = 3

    def __post_init__(self) -> None:
        for name in ("upper_arm", "forearm", "hand"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ConfigError(f"rigid body id {name}={value!r} must be an integer >= 0")
        if len({self.upper_arm, self.forearm, self.hand}) != 3:
            raise ConfigError(
                f"rigid body ids upper_arm={self.upper_arm}, forearm={self.forearm}, "
                f"hand={self.hand} must be distinct"
            )


@dataclass(frozen=True, slots=True)
class BodyPose:
    """One tracked rigid body in Motive's world frame.

    Attributes:
        position_m: Pivot position [m].
        quat_wxyz: Orientation, unit quaternion (w, x, y, z).
    """

    position_m: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]


def tracked_bodies(rigid_bodies: Sequence[Any]) -> dict[int, BodyPose]:
    """The tracked bodies of a natnet frame's ``rigid_bodies``, by id.

    A body with ``tracking_valid`` False (NatNet >= 2.6 says so), with non-finite numbers or a
    zero quaternion is left out. natnet's ``rot`` is NatNet's wire order ``qx, qy, qz, qw``;
    the quaternion is normalised (NatNet sends float32).
    """
    bodies: dict[int, BodyPose] = {}
    for body in rigid_bodies:
        if body.tracking_valid is False:
            continue
        position = tuple(float(v) for v in body.pos)
        qx, qy, qz, qw = (float(v) for v in body.rot)
        norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        if len(position) != 3 or not all(map(math.isfinite, position)) or not norm > 1e-6:
            continue  # NaN norm fails the test too
        bodies[int(body.id_num)] = BodyPose(
            (position[0], position[1], position[2]),
            (qw / norm, qx / norm, qy / norm, qz / norm),
        )
    return bodies


def _quat_multiply(
    a: tuple[float, float, float, float], b: tuple[float, float, float, float]
) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def arm_frame_from_bodies(
    t_s: float,
    bodies: Mapping[int, BodyPose],
    ids: RigidBodyIds,
    rotation_motive_to_recording_wxyz: tuple[float, float, float, float] = IDENTITY_WXYZ,
) -> ArmFrame:
    """One :class:`ArmFrame` from the tracked bodies (see the module docstring).

    Args:
        t_s: The frame's time [s].
        bodies: Tracked bodies by id (:func:`tracked_bodies`); a missing one is occluded.
        ids: Which body is which segment.
        rotation_motive_to_recording_wxyz: Unit quaternion (w, x, y, z) turning Motive's world
            axes into the recording frame's.
    """
    rotation = quat_to_matrix(rotation_motive_to_recording_wxyz)
    upper = bodies.get(ids.upper_arm)
    fore = bodies.get(ids.forearm)
    hand = bodies.get(ids.hand)

    def relative(body: BodyPose | None) -> tuple[float, float, float]:
        if body is None or upper is None:
            return _NAN3
        x, y, z = rotation @ (np.asarray(body.position_m) - np.asarray(upper.position_m))
        return (float(x), float(y), float(z))

    def orientation(body: BodyPose | None) -> tuple[float, float, float, float]:
        if body is None:
            return _NAN4
        return _quat_multiply(rotation_motive_to_recording_wxyz, body.quat_wxyz)

    return ArmFrame(
        t_s=t_s,
        shoulder_m=(0.0, 0.0, 0.0) if upper is not None else _NAN3,
        elbow_m=relative(fore),
        hand_m=relative(hand),
        ua_quat_wxyz=orientation(upper),
        fa_quat_wxyz=orientation(fore),
    )


class FrameClock:
    """Maps Motive's frame timestamps [s] onto the client clock [s].

    ``t = server_s + offset`` with ``offset`` the smallest ``arrival_s - server_s`` seen (the
    least delayed frame), allowed to grow by ``max_drift`` per second of server time so that a
    server clock slower than the client's is followed too. So ``t <= arrival_s`` always and the
    frames keep Motive's spacing. A timestamp that goes back (Motive restarted) or is not finite
    restarts the mapping at ``arrival_s``. :meth:`stamp` returns None for a repeated timestamp
    or a frame that would not come strictly after the previous one: the detector needs
    increasing times.
    """

    def __init__(self, *, max_drift: float = 1e-4) -> None:
        if not (math.isfinite(max_drift) and max_drift >= 0.0):
            raise ConfigError(f"max_drift={max_drift} must be >= 0 (s per s)")
        self.max_drift = float(max_drift)
        self._last_server_s: float | None = None
        self._offset_s = 0.0
        self._last_t_s: float | None = None

    def stamp(self, server_s: float, arrival_s: float) -> float | None:
        """The client-clock time of a frame stamped ``server_s`` that arrived at ``arrival_s``."""
        if not math.isfinite(server_s):
            self._last_server_s = None
            t_s = float(arrival_s)
        else:
            delay_s = arrival_s - server_s
            last = self._last_server_s
            if last is not None and server_s == last:
                return None  # the same frame again
            if last is None or server_s < last:
                self._offset_s = delay_s
            else:
                self._offset_s = min(delay_s, self._offset_s + self.max_drift * (server_s - last))
            self._last_server_s = server_s
            t_s = server_s + self._offset_s
        if self._last_t_s is not None and not t_s > self._last_t_s:
            return None
        self._last_t_s = t_s
        return t_s


class NatNetSource:
    """A mocap source (``poll``) fed by a natnet 0.3 client (unicast by default).

    Args:
        clock: The client clock (frame times and arrivals).
        server: Motive's address.
        local_address: This machine's address on Motive's network (the command socket binds
            to it; natnet binds its data socket to all interfaces on a free port).
        command_port: Motive's command port (UDP).
        use_multicast: Receive frames from Motive's multicast group instead (natnet binds
            ``multicast_address:data_port`` and joins it on ``local_address``). Not tested
            here: this machine allows no multicast. Default: unicast.
        multicast_address, data_port: Motive's multicast group and data port (multicast
            only; ``data_port`` defaults to ``command_port + 1``).
        upper_arm_id, forearm_id, hand_id: Motive's rigid body streaming ids.
        rotation_motive_to_recording_wxyz: Unit quaternion (w, x, y, z) from Motive's world
            axes to the recording frame's.
        connect_timeout_s: How long to wait for Motive's server info [s].
        max_frames: Frames kept between two polls (the oldest are dropped).

    Raises:
        ConfigError: natnet is missing, a value is out of range, or no server answered.
    """

    def __init__(
        self,
        clock: Clock,
        *,
        server: str = "127.0.0.1",
        local_address: str = "127.0.0.1",
        command_port: int = DEFAULT_COMMAND_PORT,
        use_multicast: bool = False,
        multicast_address: str = "239.255.42.99",
        data_port: int | None = None,
        upper_arm_id: int = 1,
        forearm_id: int = 2,
        hand_id: int = 3,
        rotation_motive_to_recording_wxyz: Sequence[float] = IDENTITY_WXYZ,
        connect_timeout_s: float = 5.0,
        max_frames: int = 1024,
    ) -> None:
        try:
            import natnet  # type: ignore[import-not-found,unused-ignore]
        except ImportError as exc:
            raise ConfigError(
                f"NatNet needs the 'natnet' package: pip install 'throwopt[natnet]' ({exc})"
            ) from exc
        data_port = (
            command_port + 1 if isinstance(command_port, int) and data_port is None else data_port
        )
        for name, port in (("command_port", command_port), ("data_port", data_port)):
            if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
                raise ConfigError(f"{name}={port!r} must be an integer in [1, 65535]")
        if not (math.isfinite(connect_timeout_s) and connect_timeout_s > 0.0):
            raise ConfigError(f"connect_timeout_s={connect_timeout_s} must be > 0 s")
        rotation = tuple(float(v) for v in rotation_motive_to_recording_wxyz)
        if len(rotation) != 4 or not abs(math.sqrt(sum(v * v for v in rotation)) - 1.0) < 1e-6:
            raise ConfigError(
                f"rotation_motive_to_recording_wxyz={rotation} must be a unit quaternion "
                "(w, x, y, z)"
            )
        self.ids = RigidBodyIds(upper_arm_id, forearm_id, hand_id)
        self.server = server
        self.command_port = command_port
        self.use_multicast = bool(use_multicast)
        self._rotation_wxyz: tuple[float, float, float, float] = (
            rotation[0],
            rotation[1],
            rotation[2],
            rotation[3],
        )
        from throwopt.teleop.source import QueueSource

        self._clock = clock
        self._queue = QueueSource(clock, max_frames=max_frames)
        self._frame_clock = FrameClock()
        self._lock = threading.Lock()
        #: Frames queued, frames dropped (time not increasing), callbacks that failed.
        self.frames = 0
        self.dropped = 0
        self.errors = 0
        #: Motive's frame number and timestamp [s] of the newest frame (None before one).
        self.latest_frame_number: int | None = None
        self.latest_server_s: float | None = None
        transmission = "Multicast" if use_multicast else "Unicast"
        mode = f"multicast {multicast_address}:{data_port}" if use_multicast else "unicast"
        where = f"NatNet server {server}:{command_port} (UDP, {mode}, local {local_address})"
        self._client = natnet.NatNetClient(
            server_ip_address=server,
            local_ip_address=local_address,
            multicast_address=multicast_address,
            command_port=command_port,
            data_port=data_port,
            use_multicast=bool(use_multicast),
        )
        try:
            self._client.connect(timeout=connect_timeout_s)
        except TimeoutError as exc:  # natnet has shut its sockets
            raise ConfigError(
                f"no answer from the {where} within {connect_timeout_s} s: is Motive running "
                f"with streaming on and Transmission Type {transmission!r}, and is the address "
                "right?"
            ) from exc
        except (natnet.NatNetError, OSError) as exc:
            self._client.shutdown()
            raise ConfigError(f"cannot connect to the {where}: {exc}") from exc
        info = self._client.server_info
        self.application_name = str(info.application_name)
        self.server_version = str(info.server_version)
        self.protocol_version = str(info.nat_net_protocol_version)
        logger.info(
            "connected to %s: %s %s, NatNet %s",
            where,
            self.application_name,
            self.server_version,
            self.protocol_version,
        )
        self._client.on_data_frame_received_event.handlers.append(self._on_data_frame)
        # natnet's receiver threads inherit daemon-ness from the thread that starts them: started
        # from a daemon thread, a source nobody closes cannot keep the interpreter from exiting
        starter = threading.Thread(target=self._client.run_async, name="natnet-start", daemon=True)
        starter.start()
        starter.join()

    # ------------------------------------------------------------------ natnet's threads
    def _on_data_frame(self, data_frame: Any) -> None:
        try:
            with self._lock:
                arrival_s = self._clock.now_s()
                server_s = float(data_frame.suffix.timestamp)
                t_s = self._frame_clock.stamp(server_s, arrival_s)
                self.latest_frame_number = int(data_frame.prefix.frame_number)
                self.latest_server_s = server_s
                if t_s is None:
                    self.dropped += 1
                    return
                frame = arm_frame_from_bodies(
                    t_s, tracked_bodies(data_frame.rigid_bodies), self.ids, self._rotation_wxyz
                )
                self._queue.push(frame)
                self.frames += 1
        except Exception:  # an exception would end natnet's receiver thread for good
            self.errors += 1
            logger.exception("NatNet frame not converted")

    # ------------------------------------------------------------------ the control loop's side
    def poll(self, now_s: float) -> Sequence[ReceivedFrame]:
        """Every frame that arrived since the last poll, oldest first."""
        return self._queue.poll(now_s)

    def describe(self) -> dict[str, Any]:
        """The server and what it said about itself (for logs and status lines)."""
        return {
            "server": self.server,
            "command_port": self.command_port,
            "multicast": self.use_multicast,
            "application": self.application_name,
            "server_version": self.server_version,
            "natnet_version": self.protocol_version,
            "bodies": {
                "upper_arm": self.ids.upper_arm,
                "forearm": self.ids.forearm,
                "hand": self.ids.hand,
            },
        }

    @property
    def is_running(self) -> bool:
        """True while natnet's receiver threads run."""
        return bool(self._client.running_asynchronously)

    def close(self) -> None:
        """Stop natnet's threads (joined, within about 0.1 s) and close its sockets. Idempotent."""
        self._client.shutdown()
        handlers = self._client.on_data_frame_received_event.handlers
        if self._on_data_frame in handlers:
            handlers.remove(self._on_data_frame)

    def __enter__(self) -> NatNetSource:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()
