"""The arm ``throwopt teleop`` commands: real AK80s on a CAN bus, or the simulated arm.

:class:`ArmConnection` opens the python-can bus (:func:`open_can_bus`) and the driver on it.
The ``virtual`` interface is the simulated arm, in one of two places (``sim_arm``):

* ``"inline"`` (the default): a second virtual bus on the same channel, where
  :class:`throwopt.sim.motors.SimulatedMotors` answer the frames and drive an
  :class:`throwopt.sim.physics.ArmSimulator` that :class:`SimulatedArm` keeps at the loop's
  clock, inside each tick (a tick of a loop that ran late catches up at most 50 ms);
* ``"process"``: :class:`throwopt.sim.process.SimulatedRobotProcess` runs the simulated AK80s
  and the arm's physics in a child process of their own, in real time, and the driver talks to
  them on a :class:`throwopt.sim.loopback.LoopbackBus`, as it would to a real robot on its own
  bus. The control loop's process then holds no physics (its tick's work before a plan request
  fell from 4-10 to 2.5-5 ms, ``docs/handover.md``); but the child must get a CPU within the
  4 ms reply deadline, and on a machine busier than its cores it does not (missed replies, the
  safe state) unless it runs at real-time priority: when the teleop program got ``SCHED_FIFO``
  (:mod:`throwopt.services.realtime`), each thread of the child is raised to the simulated
  arm's priority (``PRIORITIES["sim_arm"]``, above the loop's), as motors that always answer.

Any other interface (``socketcan``, ``pcan``...) talks to real motors.
"""

from __future__ import annotations

import errno
import logging
import math
import uuid
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import can
import numpy as np

from throwopt.errors import ConfigError
from throwopt.motors.ak80 import DEFAULT_FIRMWARE
from throwopt.motors.canlog import LoggedBus
from throwopt.motors.driver import AK80Driver
from throwopt.motors.firsttest import DryRunMotors, ScaledMotors
from throwopt.robot.model import RobotModel
from throwopt.services.realtime import PRIORITIES, RealtimeGrant, apply_realtime_to_process
from throwopt.teleop.clock import Clock

if TYPE_CHECKING:
    from throwopt.sim.motors import SimulatedMotorsStats
    from throwopt.sim.process import RobotSnapshot, SimulatedRobotProcess

__all__ = ["SIM_ARMS", "ArmConnection", "SimulatedArm", "open_can_bus"]

#: Where the simulated arm of the ``virtual`` interface runs (see the module docstring).
SIM_ARMS = ("process", "inline")
#: How long the motors' replies to "enter motor mode" may take [s]: once, at the start (a
#: robot's process may still be settling; the ticks' own replies have ``reply_timeout_s``).
ENTER_TIMEOUT_S = 0.05
#: When the simulated arm gets its ball, after it starts [s]: once the motors hold the arm.
BALL_LOAD_S = 0.5

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())


def open_can_bus(interface: str, channel: str | None, *, bitrate: int | None = None) -> can.BusABC:
    """A python-can bus (``bitrate`` [bit/s] passed on where given: adapters such as ``pcan``
    set it, ``socketcan`` takes it from ``ip link``); a missing interface or adapter is a
    :class:`ConfigError` that says which, with a hint for ``socketcan``."""
    options: dict[str, Any] = {} if bitrate is None else {"bitrate": int(bitrate)}
    try:
        return can.Bus(interface=interface, channel=channel, **options)
    except (can.CanError, OSError, ImportError, NotImplementedError, ValueError) as exc:
        hint = ""
        if interface == "socketcan":
            name = channel or "can0"
            up = f"`sudo ip link set {name} up type can bitrate {bitrate or 1000000}`"
            if getattr(exc, "errno", None) == errno.EAFNOSUPPORT:
                hint = f" (this kernel has no socketcan: `sudo modprobe can_raw`, then {up})"
            else:
                hint = f" (is {name} there and up? `ip link show {name}`; bring it up with {up})"
            hint = hint[:-1] + ", docs/real-arm.md)"
        raise ConfigError(
            f"cannot open the CAN bus (--can-interface {interface}, --can-channel {channel}): "
            f"{type(exc).__name__}: {exc}{hint}"
        ) from exc


class SimulatedArm:
    """The driver and the simulated motors, with the physics kept at the loop's clock.

    Each call first advances the physics to ``clock.now_s()`` (in the simulator's own steps),
    then lets the motors answer the frames waiting on the virtual bus: the robot runs in real
    time without a second thread competing for the GIL with the control loop. The ball is put
    into the head ``ball_load_s`` after the start, once the motors hold the arm (as in
    ``throwopt simulate``).
    """

    def __init__(
        self,
        driver: AK80Driver,
        motors: Any,
        simulator: Any,
        clock: Clock,
        *,
        ball_load_s: float = 0.5,
    ) -> None:
        self.driver = driver
        self.motors = motors
        self.simulator = simulator
        self.clock = clock
        self._last_s = clock.now_s()
        self._load_ball_at_s: float | None = self._last_s + ball_load_s

    def _catch_up(self) -> None:
        now_s = self.clock.now_s()
        elapsed_s = min(now_s - self._last_s, 0.05)  # a stalled loop does not explode physics
        if elapsed_s > 0.0:
            self.simulator.advance(elapsed_s)
        self._last_s = now_s
        if self._load_ball_at_s is not None and now_s >= self._load_ball_at_s:
            self.simulator.load_ball()
            self._load_ball_at_s = None

    def send_commands(self, commands: Sequence[Any]) -> None:
        self._catch_up()
        self.driver.send_commands(commands)
        self.motors.poll(timeout_s=0.0)

    def collect_replies(
        self, *, timeout_s: float | None = None, check_faults: bool = True
    ) -> tuple[Any, ...]:
        return self.driver.collect_replies(timeout_s=timeout_s, check_faults=check_faults)

    def safe_stop(self) -> tuple[int, ...]:
        sent = self.driver.safe_stop()
        self.motors.poll(timeout_s=0.0)
        return sent

    def send_special(self, frame: Any) -> None:
        self._catch_up()
        self.driver.send_special(frame)
        self.motors.poll(timeout_s=0.0)

    def enter_motor_mode(self) -> tuple[Any, ...]:
        from throwopt.motors.ak80 import SpecialFrame

        self.driver.send_special(SpecialFrame.ENTER_MOTOR_MODE)
        self.motors.poll(timeout_s=0.0)
        return self.driver.collect_replies(timeout_s=0.05)


class ArmConnection:
    """The motors the teleop program commands and the buses it opened for them.

    Args:
        model: The robot.
        clock: The control loop's clock (the simulated arm's physics follows it).
        interface: The python-can interface; ``virtual`` is the simulated arm (starting at
            rest at q = 0, clipped to the joint limits), on a channel of its own unless
            ``channel`` names one.
        channel: The python-can channel.
        bitrate: The bus's bit rate [bit/s] (:func:`open_can_bus`).
        sim_arm: Where the simulated arm runs, one of :data:`SIM_ARMS` (``virtual`` only).
        realtime: What the teleop program got (:func:`throwopt.services.realtime.apply_realtime`);
            under ``SCHED_FIFO`` the simulated arm's process gets its own, higher, priority.
        can_log: A file that gets every frame the driver sends and receives
            (:class:`throwopt.motors.canlog.LoggedBus`; the format by its suffix).
        torque_scale: Below 1, every command's torque reduced
            (:class:`throwopt.motors.firsttest.ScaledMotors`).
        dry_run: Never enable a motor (:class:`throwopt.motors.firsttest.DryRunMotors`).

    Attributes:
        motors: What the client commands: the driver, or the :class:`SimulatedArm`.
        simulated: The simulated motors, with their ``stats`` (None on a real bus).
        robot_process: The simulated robot's process (``sim_arm="process"``), else None.
        robot_realtime: What the simulated robot's process got (None without one).
        rest_q_rad: Where the simulated arm starts, and the start position when the motors do
            not report one [rad].
    """

    def __init__(
        self,
        model: RobotModel,
        clock: Clock,
        *,
        interface: str,
        channel: str | None,
        bitrate: int | None = None,
        sim_arm: str = "inline",
        realtime: RealtimeGrant | None = None,
        can_log: str | None = None,
        torque_scale: float = 1.0,
        dry_run: bool = False,
    ) -> None:
        from throwopt.sim.motors import SimulatedMotors
        from throwopt.sim.physics import ArmSimulator

        if sim_arm not in SIM_ARMS:
            raise ConfigError(f"sim_arm={sim_arm!r} must be one of {', '.join(SIM_ARMS)}")
        self.model = model
        self.rest_q_rad = np.clip(np.zeros(model.nv), model.min_q_rad, model.max_q_rad)
        self.simulated: Any = None
        self.robot_process: SimulatedRobotProcess | None = None
        self.robot_realtime: RealtimeGrant | None = None
        self._buses: list[Any] = []
        self._is_in_motor_mode = False
        self._can_log = can_log
        if interface == "virtual" and sim_arm == "process":
            try:
                self._open_robot_process(model, realtime)
            except BaseException:
                self.close()
                raise
            self._first_test(torque_scale, dry_run)
            return
        channel = channel or (
            f"throwopt-teleop-{uuid.uuid4().hex}" if interface == "virtual" else None
        )
        try:
            client_bus = self._logged(open_can_bus(interface, channel, bitrate=bitrate))
            self._buses.append(client_bus)
            driver = AK80Driver.for_robot(client_bus, model)
            self.motors: Any = driver
            if interface == "virtual":
                from throwopt.motors.mounting import MountedSimulator

                motor_bus = can.Bus(interface="virtual", channel=channel)
                self._buses.append(motor_bus)
                simulator = ArmSimulator(model, self.rest_q_rad, with_ball=False)
                # the simulated motors are mounted as the configuration says
                mounted = any(not m.is_identity for m in driver.mountings)
                self.simulated = SimulatedMotors(
                    motor_bus,
                    MountedSimulator(simulator, driver.mountings) if mounted else simulator,
                    can_ids=model.arm.can_ids,
                    models=[a or "AK80-9" for a in model.actuators],
                    table=None if model.arm.firmware is None else list(model.arm.firmware),
                )
                self.motors = SimulatedArm(driver, self.simulated, simulator, clock)
            self._first_test(torque_scale, dry_run)
        except BaseException:
            self.close()
            raise

    def _first_test(self, torque_scale: float, dry_run: bool) -> None:
        """The motors wrapped for a reduced torque or a dry run (throwopt.motors.firsttest)."""
        if torque_scale != 1.0:
            self.motors = ScaledMotors(self.motors, torque_scale, self.model.max_tau_nm.tolist())
        if dry_run:
            self.motors = DryRunMotors(self.motors)

    def _logged(self, bus: can.BusABC) -> Any:
        """``bus``, through a :class:`LoggedBus` with ``can_log``."""
        if self._can_log is None:
            return bus
        try:
            return LoggedBus(bus, self._can_log)
        except BaseException:
            bus.shutdown()
            raise

    def _open_robot_process(self, model: RobotModel, realtime: RealtimeGrant | None) -> None:
        """The simulated arm in a child process, and the driver on a bus to it."""
        from throwopt.sim.process import SimulatedRobotError, SimulatedRobotProcess

        process = SimulatedRobotProcess(
            [float(x) for x in self.rest_q_rad],
            with_ball=False,
            ball_load_s=BALL_LOAD_S,
            urdf=str(model.urdf_path),
            can_ids=model.arm.can_ids,
            models=[a or "AK80-9" for a in model.actuators],
        )
        self.robot_process = process
        try:
            process.start()
        except SimulatedRobotError as exc:
            raise ConfigError(f"the simulated arm's process did not start: {exc}") from exc
        if realtime is not None and realtime.is_realtime and process.pid is not None:
            self.robot_realtime = apply_realtime_to_process(
                process.pid, "auto", priority=PRIORITIES["sim_arm"]
            )
        raw = process.open_bus()  # the process closes it at its stop
        bus = self._logged(raw)
        if bus is not raw:
            self._buses.append(bus)  # its log is closed here, first
        # the process's motors are mounted on their joints as +1 with no offset, on the
        # codec's default table: the driver takes them as such
        self.motors = AK80Driver.for_robot(bus, model, table=DEFAULT_FIRMWARE, is_mounted=False)
        self.simulated = _ProcessMotors(process)

    def enter_motor_mode(self) -> np.ndarray:
        """Put the motors into motor mode; returns the arm's position from their replies
        [rad] (see :func:`measured_position`). From here on the motors count as in motor mode,
        even when one of them does not answer."""
        self._is_in_motor_mode = True
        base = self.motors
        while hasattr(base, "inner"):  # a first test's wrapper (throwopt.motors.firsttest)
            base = base.inner
        if isinstance(base, AK80Driver):
            replies = self.motors.enter_motor_mode(timeout_s=ENTER_TIMEOUT_S)
        else:
            replies = self.motors.enter_motor_mode()
        return measured_position(self.model, replies, self.rest_q_rad)

    def safe_stop(self) -> None:
        """Take the motors out of motor mode: nobody commands them once the program ends."""
        self.motors.safe_stop()
        self._is_in_motor_mode = False

    def stop_if_in_motor_mode(self) -> None:
        """On a way out by an error: take the motors out of motor mode if they are in it (they
        must not keep the last command); a failure to is logged, never raised over the error."""
        if not self._is_in_motor_mode:
            return
        logger.error("teleop stopped on an error: taking the motors out of motor mode")
        try:
            self.motors.safe_stop()
        except Exception:  # the original error is the one to see; this one is logged
            logger.exception("could not take the motors out of motor mode")

    def close(self) -> None:
        """Shut the buses down, and stop the simulated robot's process if one runs."""
        for bus in self._buses:
            bus.shutdown()
        self._buses.clear()
        if self.robot_process is not None:
            self.robot_process.stop()
            self.robot_process = None


class _ProcessMotors:
    """The simulated motors' counters, read from the robot's process."""

    def __init__(self, process: SimulatedRobotProcess) -> None:
        self.process = process

    @property
    def stats(self) -> SimulatedMotorsStats:
        """The counters now (the last ones seen once the process has stopped)."""
        from throwopt.sim.motors import SimulatedMotorsStats
        from throwopt.sim.process import SimulatedRobotError

        snapshot: RobotSnapshot | None
        try:
            snapshot = self.process.snapshot()
        except SimulatedRobotError:
            snapshot = self.process.final_snapshot
        return SimulatedMotorsStats(**(snapshot.motors if snapshot is not None else {}))


def measured_position(
    model: RobotModel, replies: Sequence[Any], fallback: np.ndarray
) -> np.ndarray:
    """The arm's position from the motors' replies to "enter motor mode" [rad] (inside the
    joint limits); ``fallback`` when they do not give one position per joint."""
    q = np.array([float(getattr(r, "position_rad", math.nan)) for r in replies])
    if q.shape != (model.nv,) or not np.all(np.isfinite(q)):
        logger.warning(
            "no position per joint from the motors at the start: starting at %s", fallback
        )
        return np.array(fallback, dtype=float)
    return np.clip(q, model.min_q_rad, model.max_q_rad)
