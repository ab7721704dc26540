"""Settings and status of the Poppy hardware interface: plain dataclasses, validated on
construction, with no pypot or Drake systems behind them, so a scenario can carry a
``hardware:`` section without loading the hardware path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any, Literal

import numpy as np

from vfi_drake.core.config import require, require_nonnegative, require_positive


@dataclass
class HardwareConfig:
    """Settings of the hardware interface; validated on construction (errors name field and value).

    Attributes:
        control_rate_hz: periodic update rate (paper: 50 Hz, the Dynamixel driver limit).
        watchdog_timeout_s: hold (or go compliant) when the command input has not changed for this
            long (wall clock); ``None`` disables the command watchdog (bus errors still hold).
        on_watchdog: ``"hold"`` keeps the last goal with torque on; ``"compliant"`` turns torque off
            (the arms drop!). Either way the interface resumes when fresh commands arrive.
        on_shutdown: what the interface's ``shutdown()`` leaves the motors in: ``"compliant"``
            (torque off, after holding) or ``"hold"`` (torque on at the present pose).
        max_speed_rad_s: cap on the per-step goal motion, scalar or one value per joint (rad/s);
            the effective cap is also limited by the servo's no-load speed.
        limit_margin_rad: goals stay this far inside the model joint limits.
        integrate_from: ``"goal"`` integrates q̇ from the last goal written (re-anchored to within
            ``max_tracking_error_rad`` of the measurement), so a zero command holds the pose
            against gravity; ``"measured"`` integrates from the measured position (a loaded
            position servo then sags, since goal = measured means zero servo torque).
        max_tracking_error_rad: with ``integrate_from="goal"``, how far the goal may lead the
            measurement (stops wind-up when a joint is blocked).
        velocity_source: ``"present_speed"`` (servo register), ``"finite_difference"`` of the
            measured positions, or ``"auto"`` (finite difference on dummy IO, whose present_speed
            is always 0; present_speed otherwise).
        dry_run: use pypot's dummy IO (no serial bus);
            :func:`~vfi_drake.robot.hardware.link.connect_poppy` honours it.
        serial_port: serial device, e.g. ``"/dev/ttyUSB0"``; ``None`` lets pypot scan every serial
            port for the servos' ids.
        sync_read: whether the USB adapter is read with one SYNC_READ per cycle (a USB2AX has
            it; a USB2Dynamixel has not). ``True`` requires it: the connection fails at once,
            naming this setting, if the adapter does not answer one. ``False`` reads each servo
            in turn (READ_DATA). ``"auto"`` tries SYNC_READ at connect and falls back to per-motor
            reads.
        baudrate: bus speed (Poppy's servos are set to 1 Mbaud).
        serial_timeout_s: pypot's read and write timeout on the serial port.
        bus_process: run the serial bus in its own process
            (:mod:`vfi_drake.robot.hardware.driver`), so that Drake's work never delays a bus
            transfer. ``False`` runs pypot's own sync threads inside this process (the older path,
            kept for comparison).
        stale_after_periods: a servo's reading older than this many control periods is stale.
            While any reading is stale the interface stops commanding the arm (``on_stale``).
        on_stale: ``"hold"`` keeps the last goal (torque on); ``"compliant"`` turns torque off.
            Either way control resumes once every reading is fresh again (the run then ends
            ``degraded``).
        bus_lost_after_s: a joint without a good reading for this long ends the run (``bus_lost``).
            The age is the bus's own, so a stall of the control process alone does not count.
        fresh_timeout_s: before the start-up move and before the first control update, wait at
            most this long for a fresh, finite reading of every joint.
        startup_bus_timeout_s: during the start-up move, stale readings hold the goal and are
            retried until a joint has had no good reading for this long.
        shutdown_retries: at shutdown, torque-off is sent again (up to this many times) to servos
            whose torque state did not read back as off.
        deadline_factor: an update later than this many periods after the previous one counts as
            a missed deadline.
        min_interval_factor: an update sooner than this many periods after the previous one first
            waits (wall clock). Drake's real-time pacing catches up after a stall by running the
            late steps back to back; without the wait, each would send one period's worth of
            motion within a millisecond or two. At 1 (the default) the goal never advances faster
            than the commanded velocity, and a backlog (the first controller step alone takes a
            few hundred ms) is never drained: Drake stays behind the wall clock by it. Below 1 a
            backlog drains at ``1 / min_interval_factor`` of real time, the robot moving that
            much faster than commanded meanwhile. 0 disables the wait.
        shutdown_settle_s: wall time given to pypot's 50 Hz sync loop to send the hold goal before
            switching compliance / closing the robot.
        register_atexit: call the interface's ``shutdown()`` at interpreter exit.
        move_to_initial: :func:`~vfi_drake.robot.hardware.startup.make_hardware_backend` first
            moves the robot to the scenario's ``initial_positions`` (a straight joint-space line,
            ``goal_position`` writes only), so the controller starts where the simulation does.
        initial_speed_rad_s: joint speed of that move (also capped by ``max_speed_rad_s``).
        initial_tolerance_rad: the move is done when every measured joint is this close.
        check_initial_path: check the start-up path with SceneGraph (the scenario's table and
            cup included): a pose along it may not put collision geometry in contact that is not
            already in contact where the segment starts. When the straight line is not clear, the
            move goes through a safe intermediate pose (see
            :func:`vfi_drake.robot.hardware.path.plan_startup_path`); with none clear it is
            refused.
    """

    control_rate_hz: float = 50.0
    watchdog_timeout_s: float | None = 0.2
    on_watchdog: Literal["hold", "compliant"] = "hold"
    on_shutdown: Literal["compliant", "hold"] = "compliant"
    max_speed_rad_s: float | tuple[float, ...] = 1.0
    limit_margin_rad: float = 0.02
    integrate_from: Literal["goal", "measured"] = "goal"
    max_tracking_error_rad: float = 0.2
    velocity_source: Literal["auto", "present_speed", "finite_difference"] = "auto"
    dry_run: bool = False
    serial_port: str | None = None
    sync_read: bool | Literal["auto"] = "auto"
    baudrate: int = 1_000_000
    serial_timeout_s: float = 0.05
    bus_process: bool = True
    stale_after_periods: float = 4.0
    on_stale: Literal["hold", "compliant"] = "hold"
    bus_lost_after_s: float = 1.0
    fresh_timeout_s: float = 2.0
    startup_bus_timeout_s: float = 1.0
    shutdown_retries: int = 3
    deadline_factor: float = 1.5
    min_interval_factor: float = 1.0
    shutdown_settle_s: float = 0.06
    register_atexit: bool = True
    move_to_initial: bool = True
    initial_speed_rad_s: float = 0.3
    initial_tolerance_rad: float = 0.03
    check_initial_path: bool = True

    def __post_init__(self) -> None:
        require_positive("control_rate_hz", self.control_rate_hz)
        require(self.control_rate_hz <= 1000.0, "control_rate_hz", self.control_rate_hz, "must be <= 1000 (Dynamixel bus)")
        if self.watchdog_timeout_s is not None:
            require_positive("watchdog_timeout_s", self.watchdog_timeout_s)
        for name, allowed in (
            ("on_watchdog", ("hold", "compliant")),
            ("on_shutdown", ("compliant", "hold")),
            ("on_stale", ("hold", "compliant")),
            ("integrate_from", ("goal", "measured")),
            ("velocity_source", ("auto", "present_speed", "finite_difference")),
        ):
            value = getattr(self, name)
            require(value in allowed, name, value, f"must be one of {list(allowed)}")
        if isinstance(self.max_speed_rad_s, (list, tuple, np.ndarray)):
            self.max_speed_rad_s = tuple(float(x) for x in self.max_speed_rad_s)
            for i, x in enumerate(self.max_speed_rad_s):
                require_positive(f"max_speed_rad_s[{i}]", x)
        else:
            require(not isinstance(self.max_speed_rad_s, bool), "max_speed_rad_s", self.max_speed_rad_s, "must be a number")
            require_positive("max_speed_rad_s", self.max_speed_rad_s)
        require_nonnegative("limit_margin_rad", self.limit_margin_rad)
        require_positive("max_tracking_error_rad", self.max_tracking_error_rad)
        require(isinstance(self.dry_run, bool), "dry_run", self.dry_run, "must be true or false")
        require(
            self.serial_port is None or (isinstance(self.serial_port, str) and self.serial_port != ""),
            "serial_port", self.serial_port, "must be None or a device path such as '/dev/ttyUSB0'",
        )
        require(self.sync_read in (True, False, "auto") and (self.sync_read == "auto" or isinstance(self.sync_read, bool)),
                "sync_read", self.sync_read, "must be true, false or 'auto'")
        require(isinstance(self.baudrate, int) and not isinstance(self.baudrate, bool) and self.baudrate > 0,
                "baudrate", self.baudrate, "must be a positive integer")
        require_positive("serial_timeout_s", self.serial_timeout_s)
        require(isinstance(self.bus_process, bool), "bus_process", self.bus_process, "must be true or false")
        require_finite_gt("stale_after_periods", self.stale_after_periods, 1.0)
        require_positive("bus_lost_after_s", self.bus_lost_after_s)
        require_positive("fresh_timeout_s", self.fresh_timeout_s)
        require_positive("startup_bus_timeout_s", self.startup_bus_timeout_s)
        require(isinstance(self.shutdown_retries, int) and not isinstance(self.shutdown_retries, bool)
                and self.shutdown_retries >= 1, "shutdown_retries", self.shutdown_retries, "must be an integer >= 1")
        require_finite_gt("deadline_factor", self.deadline_factor, 1.0)
        require_nonnegative("min_interval_factor", self.min_interval_factor)
        require(self.min_interval_factor <= 1.0, "min_interval_factor", self.min_interval_factor, "must be <= 1")
        require_nonnegative("shutdown_settle_s", self.shutdown_settle_s)
        require(isinstance(self.register_atexit, bool), "register_atexit", self.register_atexit, "must be true or false")
        require(isinstance(self.move_to_initial, bool), "move_to_initial", self.move_to_initial, "must be true or false")
        require_positive("initial_speed_rad_s", self.initial_speed_rad_s)
        require_positive("initial_tolerance_rad", self.initial_tolerance_rad)
        require(isinstance(self.check_initial_path, bool), "check_initial_path", self.check_initial_path,
                "must be true or false")

    @property
    def period_s(self) -> float:
        return 1.0 / self.control_rate_hz

    @property
    def stale_after_s(self) -> float:
        """Age (s) beyond which a servo's reading is stale."""
        return self.stale_after_periods * self.period_s

    def max_speed_vector(self, n: int) -> np.ndarray:
        """``max_speed_rad_s`` as an ``n``-vector (error if a per-joint tuple has the wrong length)."""
        if isinstance(self.max_speed_rad_s, tuple):
            require(len(self.max_speed_rad_s) == n, "max_speed_rad_s", self.max_speed_rad_s, f"must have {n} entries")
            return np.array(self.max_speed_rad_s, dtype=float)
        return np.full(n, float(self.max_speed_rad_s))


def require_finite_gt(field: str, value: float, bound: float) -> None:
    require(
        isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > bound,
        field, value, f"must be a finite number > {bound}",
    )


@dataclass(frozen=True)
class HardwareStatus:
    """Counters and flags of the interface; the ``status`` output port is this, as a vector in
    field order (:meth:`to_vector` / :meth:`from_vector`)."""

    nan_commands: int = 0  # updates whose command had a NaN/Inf (rejected: held)
    clamped: int = 0  # updates where a joint limit or the speed cap changed the goal
    watchdog_trips: int = 0  # times the command watchdog fired (stale command)
    missed_deadlines: int = 0  # updates later than deadline_factor periods after the previous one
    bus_errors: int = 0  # updates whose reading was stale (too old or non-finite) or whose write failed
    watchdog_active: bool = False  # currently holding (or compliant) because of the watchdog
    bus_ok: bool = True  # last update read the bus successfully

    SIZE = 7

    def to_vector(self) -> np.ndarray:
        return np.array([float(getattr(self, f.name)) for f in fields(self)])

    @classmethod
    def from_vector(cls, v: Sequence[float]) -> HardwareStatus:
        v = np.asarray(v, dtype=float).ravel()
        names = [f.name for f in fields(cls)]
        require(v.size == len(names), "status", v, f"must have {len(names)} entries")
        kw: dict[str, Any] = {}
        for name, x in zip(names, v):
            kw[name] = bool(x) if name in ("watchdog_active", "bus_ok") else int(round(x))
        return cls(**kw)


__all__ = ["HardwareConfig", "HardwareStatus", "require_finite_gt"]
