"""Opening the Poppy upper body through pypot, and watching pypot's bus.

pypot is an optional dependency (GPL-3.0: used, never copied). It is imported inside
:func:`connect_poppy`, so importing this module never needs it; the other helpers only read
attributes of the pypot objects they are given.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence

from vfi_drake.robot.hardware.config import HardwareConfig
from vfi_drake.robot.hardware.motors import pypot_config

POPPY_INSTALL_HINT = "pip install 'vfi-drake[poppy]'  (or see docs/hardware.md for the lean install)"

#: The logger pypot's Dynamixel code reports bus timeouts and communication errors on.
PYPOT_BUS_LOGGER = "pypot.dynamixel"


def _import_pypot_robot():
    try:
        import pypot.robot  # noqa: PLC0415  (optional dependency, GPL-3.0: used, never copied)
    except ImportError as e:  # pragma: no cover - exercised only without pypot
        raise ImportError(
            f"The Poppy hardware interface needs pypot (>= 5.0.2), which is not installed: {e}. "
            f"Install it with: {POPPY_INSTALL_HINT}"
        ) from e
    return pypot.robot


def connect_poppy(config: HardwareConfig | None = None, joint_names: Sequence[str] | None = None):
    """Open the Poppy upper body through pypot and return the pypot ``Robot``.

    With ``config.dry_run`` the robot uses pypot's dummy IO (``from_config(..., use_dummy_io=True)``):
    real pypot motor objects whose present_position follows goal_position at 360 °/s, updated by
    a 50 Hz thread; no serial port is opened. Otherwise pypot scans ``config.serial_port`` (or all
    ports) for the 15 Dynamixel ids, checks their EEPROM angle limits, and starts its sync loop.
    Motors are left as pypot leaves them (compliant); the interface turns torque on at start-up.
    """
    config = HardwareConfig() if config is None else config
    robot_mod = _import_pypot_robot()
    port = config.serial_port if config.serial_port is not None else "auto"
    sync_read = config.sync_read
    if sync_read == "auto" and not config.dry_run:
        port, sync_read = detect_sync_read(port, pypot_config(joint_names)["motors"].values(), config)
    cfg = pypot_config(joint_names, port=port, sync_read=sync_read)
    robot = robot_mod.from_config(cfg, strict=True, sync=True, use_dummy_io=config.dry_run)
    try:
        wait_for_first_reading(robot, timeout_s=2.0)
    except Exception:
        robot.close()
        raise
    return robot


def detect_sync_read(port: str, motors, config: HardwareConfig) -> tuple[str, bool]:
    """(port, whether its adapter answers SYNC_READ), trying one. pypot's own ``"auto"`` looks up
    the USB vendor id instead, which fails on anything that is not one of two known USB devices."""
    import pypot.dynamixel  # noqa: PLC0415 (optional dependency, GPL-3.0: used, never copied)

    ids = [m["id"] for m in motors]
    if port == "auto":
        port = pypot.dynamixel.find_port(ids, strict=True)
    io = pypot.dynamixel.DxlIO(port, baudrate=config.baudrate, timeout=config.serial_timeout_s, use_sync_read=True)
    try:
        for _ in range(3):
            try:
                if len(io.get_present_position(ids)) == len(ids):
                    return port, True
            except pypot.dynamixel.DxlError:
                pass
        return port, False
    finally:
        io.close()


def has_reading(motor) -> bool:
    """True once pypot has read ``motor``'s present_position from the bus."""
    # pypot keeps register values in the motor's __dict__; present_position appears there only
    # after the first successful bus read (before that the attribute silently reads 0).
    return "present_position" in vars(motor)


def wait_for_first_reading(robot, timeout_s: float = 2.0) -> None:
    """Block until every motor of ``robot`` has been read once from the bus (TimeoutError otherwise)."""
    t0 = time.monotonic()
    while not all(has_reading(m) for m in robot.motors):
        if time.monotonic() - t0 > timeout_s:
            missing = [m.name for m in robot.motors if not has_reading(m)]
            raise TimeoutError(f"pypot returned no present_position for {missing} within {timeout_s} s")
        time.sleep(0.005)


def robot_uses_dummy_io(robot) -> bool:
    """True when every motor controller of ``robot`` is pypot's DummyController (no bus)."""
    controllers = getattr(robot, "_controllers", [])
    return bool(controllers) and all(type(c).__name__ == "DummyController" for c in controllers)


class BusLogMonitor(logging.Handler):
    """Counts pypot's own bus warnings (timeouts, communication errors). pypot's sync loop only
    logs them and keeps the previous register values, so they are the only sign of a stale read.
    Attach it to :data:`PYPOT_BUS_LOGGER`."""

    def __init__(self) -> None:
        super().__init__(level=logging.WARNING)
        self.count = 0
        self.last_message = ""

    def emit(self, record: logging.LogRecord) -> None:
        msg = record.getMessage()
        if "timeout" in msg.lower() or "communication error" in msg.lower():
            self.count += 1
            self.last_message = msg


def sync_threads_ok(robot) -> bool:
    """False if a pypot sync thread (or a sub-loop of it) has stopped or crashed."""

    def ok(c) -> bool:
        if getattr(c, "_crashed", False):
            return False
        running = getattr(c, "running", True)
        if not running:
            return False
        return all(ok(s) for s in getattr(c, "controllers", []))

    return all(ok(c) for c in getattr(robot, "_controllers", []))


__all__ = [
    "POPPY_INSTALL_HINT",
    "PYPOT_BUS_LOGGER",
    "BusLogMonitor",
    "connect_poppy",
    "detect_sync_read",
    "has_reading",
    "robot_uses_dummy_io",
    "sync_threads_ok",
    "wait_for_first_reading",
]
