"""The control process's side of the bus driver process (:mod:`vfi_drake.robot.hardware.driver`).

:class:`ProcessBus` starts the driver with ``multiprocessing`` (spawn, so the child shares no
threads or locks with Drake), waits until it has connected to the servos, and then exchanges
readings and commands with it through two shared arrays. It never blocks on the serial port:
:meth:`ProcessBus.read` copies the latest readings, :meth:`ProcessBus.write_goals` leaves goals
for the driver's next cycle. pypot is imported only in the driver process.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import time

import numpy as np

from vfi_drake.robot.hardware.bus import Reading, TorqueReport
from vfi_drake.robot.hardware.config import HardwareConfig
from vfi_drake.robot.hardware.driver import driver_main
from vfi_drake.robot.hardware.exchange import STATS, DriverSettings, Layout
from vfi_drake.robot.hardware.motors import POPPY_UPPER_BODY_MOTORS

logger = logging.getLogger(__name__)


class ProcessBus:
    """The Poppy bus behind a driver process (same methods as
    :class:`~vfi_drake.robot.hardware.bus.PypotRobotBus`).

    Raises ``ConnectionError`` (with the driver's message: a missing servo, an adapter without
    SYNC_READ when ``sync_read: true``, a port that cannot be opened) if the driver does not come
    up within ``connect_timeout_s``.
    """

    dummy = False
    robot = None

    def __init__(self, config: HardwareConfig, joint_names, connect_timeout_s: float = 60.0) -> None:
        self.joint_names = tuple(joint_names)
        self.ids = tuple(POPPY_UPPER_BODY_MOTORS[nm].dxl_id for nm in self.joint_names)
        self.config = config
        n = len(self.joint_names)
        self.layout = Layout(n)
        self.settings = DriverSettings(
            joint_names=self.joint_names, port=config.serial_port, sync_read=config.sync_read,
            baudrate=config.baudrate, timeout_s=config.serial_timeout_s, period_s=config.period_s,
            torque_off_at_exit=config.on_shutdown == "compliant", torque_retries=config.shutdown_retries)
        ctx = mp.get_context("spawn")
        self.readings = ctx.Array("d", self.layout.readings_size())
        self.commands = ctx.Array("d", self.layout.commands_size())
        with self.commands.get_lock():
            c = np.frombuffer(self.commands.get_obj(), dtype=float)
            c[:2 * n] = np.nan
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=driver_main, args=(child, self.readings, self.commands, self.settings),
                                   daemon=True, name="vfi-drake-bus-driver")
        self.closed = False
        self.close_report: TorqueReport | None = None
        self.process.start()
        child.close()
        self.info: dict = {}
        t0 = time.monotonic()
        try:
            if not self.conn.poll(connect_timeout_s):
                raise ConnectionError(f"the bus driver did not connect within {connect_timeout_s:g} s")
            kind, payload = self.conn.recv()
        except (EOFError, OSError) as e:
            self.stop_process()
            raise ConnectionError(f"the bus driver exited while connecting (exit code {self.process.exitcode})") from e
        except BaseException:
            self.stop_process()
            raise
        if kind != "ready":
            self.stop_process()
            raise ConnectionError(f"connecting to the Poppy failed: {payload}")
        self.info = {**payload, "startup_s": time.monotonic() - t0}

    # ------------------------------------------------------------------ the Bus methods

    def snapshot(self) -> np.ndarray:
        with self.readings.get_lock():
            return np.frombuffer(self.readings.get_obj(), dtype=float).copy()

    def fault(self) -> str | None:
        if self.closed:
            return "the robot has been shut down"
        if not self.process.is_alive():
            return f"the bus driver process has exited (exit code {self.process.exitcode})"
        return None

    def read(self) -> Reading:
        r = self.snapshot()
        lay = self.layout
        return Reading(r[lay.block(0)], r[lay.block(1)], r[lay.block(2)], self.fault())

    def torque_state(self) -> np.ndarray:
        """Per servo: 1 torque on, 0 off, NaN unknown (as last read back by the driver)."""
        return self.snapshot()[self.layout.block(3)]

    def write_goals(self, goal_deg: np.ndarray) -> None:
        if self.closed:
            raise RuntimeError("the robot has been shut down")
        n = self.layout.n
        with self.commands.get_lock():
            c = np.frombuffer(self.commands.get_obj(), dtype=float)
            c[:n] = np.asarray(goal_deg, dtype=float)
            c[2 * n] += 1

    def set_torque(self, on: bool, wait: bool = True, timeout_s: float | None = None) -> TorqueReport:
        """Ask for torque ``on`` on every servo; with ``wait``, block until the driver has written
        and read it back (or given up on some), and report which servos took it."""
        t0 = time.monotonic()
        n = self.layout.n
        report = TorqueReport(on, attempts=self.settings.torque_retries)
        if self.fault() is not None:
            report.unconfirmed = list(self.joint_names)
            return report
        with self.commands.get_lock():
            c = np.frombuffer(self.commands.get_obj(), dtype=float)
            c[n:2 * n] = float(on)
            c[2 * n + 1] += 1
            seq = c[2 * n + 1]
        if not wait:
            return report
        if timeout_s is None:  # every retry may cost a serial timeout per servo
            timeout_s = 1.0 + self.settings.torque_retries * (n * self.settings.timeout_s + 2 * self.settings.period_s)
        ack = self.layout.stat("torque_ack")
        while self.snapshot()[ack] < seq and self.fault() is None:
            if time.monotonic() - t0 > timeout_s:
                break
            time.sleep(0.002)  # the driver acknowledges within a cycle or two
        state = self.torque_state()
        report.confirmed = [nm for nm, s in zip(self.joint_names, state) if s == float(on)]
        report.unconfirmed = [nm for nm, s in zip(self.joint_names, state) if s != float(on)]
        report.duration_s = time.monotonic() - t0
        return report

    def close(self, hold: bool = True, torque_off: bool = True, retries: int = 3) -> TorqueReport:
        """Hold, release torque (retrying servos that do not read back as off), stop the driver."""
        if self.closed:
            return self.close_report or TorqueReport(not torque_off)
        t0 = time.monotonic()
        report = TorqueReport(not torque_off, attempts=retries)
        try:
            if self.process.is_alive():
                self.conn.send(("close", hold, torque_off, retries))
                timeout = 2.0 + retries * (self.layout.n * self.settings.timeout_s + 2 * self.settings.period_s)
                if self.conn.poll(timeout):
                    kind, payload = self.conn.recv()
                    report = TorqueReport(payload["torque_on"], payload["confirmed"], payload["unconfirmed"],
                                          payload["attempts"], payload["duration_s"])
                else:
                    report.unconfirmed = list(self.joint_names)
                    logger.warning("Poppy hardware: the bus driver did not confirm its shutdown within %.1f s", timeout)
            else:
                report.unconfirmed = list(self.joint_names) if torque_off else []
        except (EOFError, OSError, BrokenPipeError) as e:
            report.unconfirmed = list(self.joint_names) if torque_off else []
            logger.warning("Poppy hardware: the bus driver went away during shutdown: %s", e)
        finally:
            self.closed = True
            self.stop_process()
        report.duration_s = time.monotonic() - t0
        self.close_report = report
        return report

    def stop_process(self) -> None:
        self.process.join(5.0)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(5.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(5.0)
        self.conn.close()

    def stats(self) -> dict:
        r = self.snapshot()
        out = {name: float(r[self.layout.stat(name)]) for name in STATS if name not in ("last_cycle", "torque_ack")}
        for key in ("cycles", "timeouts", "comm_errors", "write_errors", "overruns"):
            out[key] = int(out[key])
        out["sync_read"] = bool(out["sync_read"])
        return {"process": True, **{k: v for k, v in self.info.items() if k != "eeprom_changes"},
                "eeprom_changes": list(self.info.get("eeprom_changes", [])), **out,
                "driver_alive": self.process.is_alive() if not self.closed else None,
                "driver_exitcode": self.process.exitcode}


__all__ = ["ProcessBus"]
