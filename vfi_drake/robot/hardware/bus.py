"""What the hardware interface needs from the servo bus, and the in-process implementation of it
on a pypot ``Robot`` (pypot's dummy IO for dry runs, or pypot's own sync threads).

A bus reports each servo's last reading with the wall time (``time.monotonic``, the same clock
in every process on the machine) at which it was read, so the interface can tell how old every
joint's position is. It takes goals, and switches torque with a confirmation of which servos are
known to have taken it. The serial bus in its own process
(:class:`~vfi_drake.robot.hardware.process_bus.ProcessBus`) has the same methods.

Units here are pypot's user degrees (``user = dir · raw − offset``, see
:mod:`vfi_drake.robot.hardware.motors`); the interface converts them to model radians.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from vfi_drake.robot.hardware.link import PYPOT_BUS_LOGGER, BusLogMonitor, has_reading, robot_uses_dummy_io, sync_threads_ok

logger = logging.getLogger(__name__)


class BusLostError(RuntimeError):
    """The servos stopped answering for longer than the configured bound (``bus_lost``)."""


@dataclass
class Reading:
    """One look at the bus, ``n`` servos in the interface's joint order.

    Attributes:
        position_deg: present_position (pypot user degrees), NaN until first read.
        speed_deg_s: present_speed (user degrees/s), or ``None`` when the bus has none (dummy IO).
        stamp: ``time.monotonic()`` of each servo's last good read; ``-inf`` if never read.
        fault: why the bus as a whole is gone (a dead driver, a crashed sync thread), else ``None``.
    """

    position_deg: np.ndarray
    speed_deg_s: np.ndarray | None
    stamp: np.ndarray
    fault: str | None = None


@dataclass
class TorqueReport:
    """Which servos took a torque change and which did not. ``verified`` is False when the bus
    cannot read the torque state back (pypot's own sync loop): ``confirmed`` then means sent."""

    on: bool
    confirmed: list[str] = field(default_factory=list)
    unconfirmed: list[str] = field(default_factory=list)
    attempts: int = 0
    duration_s: float = 0.0
    verified: bool = True

    def as_dict(self) -> dict:
        return {"torque_on": self.on, "confirmed": list(self.confirmed), "unconfirmed": list(self.unconfirmed),
                "attempts": self.attempts, "duration_s": self.duration_s, "verified": self.verified}


class PypotRobotBus:
    """The bus of a pypot ``Robot`` living in this process.

    Per-servo stamps: pypot's sync loop keeps old values when a transfer fails and only logs it,
    so a reading counts as fresh (stamped now) when pypot has read the servo at least once, its
    sync threads are alive, and it logged no bus error since the previous look.
    """

    def __init__(self, robot, joint_names, settle_s: float = 0.06) -> None:
        self.robot = robot
        self.joint_names = tuple(joint_names)
        missing = [nm for nm in self.joint_names if not hasattr(robot, nm)]
        if missing:
            raise ValueError(f"joint_names = {missing!r}: the pypot robot has no motors with these names")
        self.motors = [getattr(robot, nm) for nm in self.joint_names]
        self.ids = tuple(int(getattr(m, "id", -1)) for m in self.motors)
        self.dummy = robot_uses_dummy_io(robot)
        self.settle_s = settle_s
        self.closed = False
        self._monitor = BusLogMonitor()
        self._seen = 0
        self._stamp = np.full(len(self.motors), -np.inf)
        logging.getLogger(PYPOT_BUS_LOGGER).addHandler(self._monitor)

    def read(self) -> Reading:
        n = len(self.motors)
        if self.closed:
            return Reading(np.full(n, np.nan), None, self._stamp.copy(), "the robot has been shut down")
        fault = None if sync_threads_ok(self.robot) else "a pypot sync loop has stopped or crashed"
        pos = np.array([float(m.present_position) if has_reading(m) else np.nan for m in self.motors])
        speed = None if self.dummy else np.array([float(m.present_speed) for m in self.motors])
        errors = self._monitor.count != self._seen
        self._seen = self._monitor.count
        if fault is None and not errors:
            now = time.monotonic()
            self._stamp = np.where(np.isfinite(pos), now, self._stamp)
        return Reading(pos, speed, self._stamp.copy(), fault)

    def write_goals(self, goal_deg: np.ndarray) -> None:
        if self.closed:
            raise RuntimeError("the robot has been shut down")
        for m, g in zip(self.motors, goal_deg):
            if np.isfinite(g):
                m.goal_position = float(g)

    def set_torque(self, on: bool, wait: bool = True) -> TorqueReport:
        # pypot sets goal = present when a motor leaves compliance, so torque-on holds the pose.
        t0 = time.monotonic()
        for m in self.motors:
            m.compliant = not on
        # pypot's loop sends the change on its next cycle and reads nothing back: it is sent,
        # not confirmed, unless the robot is pypot's dummy (no bus to lose it).
        report = TorqueReport(on, list(self.joint_names), attempts=1, verified=self.dummy)
        report.duration_s = time.monotonic() - t0
        return report

    def close(self, hold: bool = True, torque_off: bool = True, retries: int = 1) -> TorqueReport:
        """Hold the present pose, then (``torque_off``) go compliant, then close the robot."""
        t0 = time.monotonic()
        report = TorqueReport(not torque_off, attempts=1, verified=self.dummy)
        if self.closed:
            return report
        self.closed = True
        logging.getLogger(PYPOT_BUS_LOGGER).removeHandler(self._monitor)
        try:
            if hold:
                for m in self.motors:
                    try:
                        p = float(m.present_position)
                        if np.isfinite(p) and not m.compliant:
                            m.goal_position = p
                    except Exception as e:  # noqa: BLE001 - every motor gets its chance
                        logger.warning("Poppy hardware: shutdown could not hold %s: %s", m.name, e)
                time.sleep(self.settle_s)  # pypot's 50 Hz loop sends the hold goal meanwhile
            if torque_off:
                for m in self.motors:
                    try:
                        m.compliant = True
                        report.confirmed.append(m.name)
                    except Exception as e:  # noqa: BLE001
                        report.unconfirmed.append(m.name)
                        logger.warning("Poppy hardware: shutdown could not release %s: %s", m.name, e)
                time.sleep(self.settle_s)
        finally:
            try:
                self.robot.close()
            except Exception as e:  # noqa: BLE001
                logger.warning("Poppy hardware: closing the pypot robot failed: %s", e)
        report.duration_s = time.monotonic() - t0
        return report

    def stats(self) -> dict:
        return {"process": False, "dummy": self.dummy, "pypot_bus_warnings": self._monitor.count}


__all__ = ["BusLostError", "PypotRobotBus", "Reading", "TorqueReport"]
