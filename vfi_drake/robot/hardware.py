"""Poppy Humanoid upper-body hardware interface: a Drake ``LeafSystem`` that talks to the robot
through pypot (paper Sec. VI-D runs the velocity-level controller on the real robot at 50 Hz).

Data flow at every control period ``dt = 1 / control_rate_hz``::

    command (15 q̇, model rad/s) ──► PoppyHardwareInterface ──► state  (30 = [q, v], measured, model units)
                                          │      ▲           └──► status (7 counters/flags, see HardwareStatus)
                           goal_position  ▼      │ present_position / present_speed
                           (pypot degrees)   pypot Robot (Dynamixel bus, or pypot's dummy IO)

The periodic discrete update reads the motors, converts pypot user degrees to model radians with
:mod:`vfi_drake.robot.mapping`, integrates the commanded velocity over one period, clamps the new goal to
the joint limits (minus a margin) and to ``max_speed · dt`` per step, and writes ``goal_position``.
It never uses pypot's ``goal_speed`` or ``minjerk`` (both broken on Python ≥ 3.10 / NumPy 2).

The safety logic lives in plain NumPy functions (:func:`clamp_goal`, :func:`integration_base`,
:func:`command_is_finite`, :func:`watchdog_expired`, :func:`deadline_missed`) so it can be tested
without pypot or Drake; the LeafSystem only sequences them.

:func:`make_hardware_backend` is the station's backend for ``MakePoppyStation(..., hardware=True)``:
it connects, checks the rate against the scenario's ``time_step`` and moves the robot slowly (and
collision-checked) to the scenario's initial positions before the controller starts.

pypot is an optional dependency (``pip install 'vfi-drake[poppy]'``, see docs/hardware.md); it is
imported lazily by :func:`connect_poppy`, so importing this module never needs it.
"""

from __future__ import annotations

import atexit
import logging
import math
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem

from vfi_drake.core.config import ConfigError, require, require_nonnegative, require_positive
from vfi_drake.robot.mapping import JOINT_MAPS

if TYPE_CHECKING:  # only for annotations: scenario.py imports this module
    from pydrake.multibody.plant import MultibodyPlant

    from vfi_drake.robot.scenario import Scenario

logger = logging.getLogger(__name__)

POPPY_INSTALL_HINT = "pip install 'vfi-drake[poppy]'  (or see docs/hardware.md for the lean install)"


# --------------------------------------------------------------------------------------------------
# Motor table (data only).
# Source: the Poppy Humanoid pypot configuration, poppy-project/poppy-humanoid
# software/poppy_humanoid/configuration/poppy_humanoid.json (commit d66c8fbd, same bytes as the
# poppy-humanoid==3.0.0 wheel), as extracted into /work/shared/poppy/poppy_upper_body.json
# (joints[].motor_config). Numbers only; no pypot / poppy code is copied.
# angle_limit_deg is in RAW motor degrees (pypot writes it to the servo EEPROM); offset_deg and
# orientation define pypot's user degrees: user = dir·raw − offset, dir = +1 direct / −1 indirect.
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MotorSpec:
    """One Dynamixel servo of the upper body, as pypot's configuration describes it."""

    dxl_id: int
    model: str  # "MX-64", "MX-28", "AX-12"
    orientation: Literal["direct", "indirect"]
    offset_deg: float
    angle_limit_deg: tuple[float, float]  # raw motor degrees (EEPROM CW/CCW limits)


def _motor(name: str, dxl_id: int, model: str, angle_limit_deg: tuple[float, float]) -> MotorSpec:
    # Orientation and offset come from the joint-angle mapping, the one place they are written,
    # so the configuration sent to pypot and the angle conversion cannot disagree.
    m = JOINT_MAPS[name]
    return MotorSpec(dxl_id, model, "direct" if m.dir > 0 else "indirect", m.offset_deg, angle_limit_deg)


POPPY_UPPER_BODY_MOTORS: dict[str, MotorSpec] = {
    "abs_y": _motor("abs_y", 31, "MX-64", (-50.0, 12.0)),
    "abs_x": _motor("abs_x", 32, "MX-64", (-45.0, 45.0)),
    "abs_z": _motor("abs_z", 33, "MX-28", (-90.0, 90.0)),
    "bust_y": _motor("bust_y", 34, "MX-28", (-67.0, 27.0)),
    "bust_x": _motor("bust_x", 35, "MX-28", (-40.0, 40.0)),
    "head_z": _motor("head_z", 36, "AX-12", (-90.0, 90.0)),
    "head_y": _motor("head_y", 37, "AX-12", (-45.0, 6.0)),
    "l_shoulder_y": _motor("l_shoulder_y", 41, "MX-28", (-120.0, 155.0)),
    "l_shoulder_x": _motor("l_shoulder_x", 42, "MX-28", (-105.0, 110.0)),
    "l_arm_z": _motor("l_arm_z", 43, "MX-28", (-105.0, 105.0)),
    "l_elbow_y": _motor("l_elbow_y", 44, "MX-28", (-148.0, 1.0)),
    "r_shoulder_y": _motor("r_shoulder_y", 51, "MX-28", (-155.0, 120.0)),
    "r_shoulder_x": _motor("r_shoulder_x", 52, "MX-28", (-110.0, 105.0)),
    "r_arm_z": _motor("r_arm_z", 53, "MX-28", (-105.0, 105.0)),
    "r_elbow_y": _motor("r_elbow_y", 54, "MX-28", (-1.0, 148.0)),
}

# URDF <limit velocity> per servo model, rad/s (Poppy URDF; MX values = 14.8 V no-load speed, the
# AX-12 value 10 rad/s exceeds the AX-12A datasheet's 59 rpm = 6.2 rad/s, so 6.2 is used here).
SERVO_MAX_SPEED_RAD_S: dict[str, float] = {"MX-64": 8.2, "MX-28": 7.0, "AX-12": 6.2}


def servo_speed_limits(joint_names: Sequence[str]) -> np.ndarray:
    """Per-joint servo no-load speed (rad/s) for ``joint_names``, from :data:`SERVO_MAX_SPEED_RAD_S`."""
    return np.array([SERVO_MAX_SPEED_RAD_S[POPPY_UPPER_BODY_MOTORS[n].model] for n in joint_names])


def pypot_config(
    joint_names: Sequence[str] | None = None,
    port: str = "auto",
    sync_read: bool | str = True,
) -> dict[str, Any]:
    """The pypot ``from_config`` dictionary for the upper-body motors (one controller, one bus)."""
    names = list(_default_joint_names() if joint_names is None else joint_names)
    unknown = [n for n in names if n not in POPPY_UPPER_BODY_MOTORS]
    if unknown:
        raise ConfigError(f"joint_names = {unknown!r}: not upper-body Poppy motors (known: {sorted(POPPY_UPPER_BODY_MOTORS)})")
    motors = {}
    for n in names:
        s = POPPY_UPPER_BODY_MOTORS[n]
        motors[n] = {
            "id": s.dxl_id,
            "type": s.model,
            "orientation": s.orientation,
            "offset": s.offset_deg,
            "angle_limit": list(s.angle_limit_deg),
        }
    return {
        "controllers": {
            "upper_body_controller": {"port": port, "sync_read": sync_read, "attached_motors": ["upper_body"]}
        },
        "motorgroups": {"upper_body": names},
        "motors": motors,
    }


def _default_joint_names() -> tuple[str, ...]:
    from vfi_drake.robot.model import POPPY_JOINTS

    return tuple(POPPY_JOINTS)


# --------------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------------


@dataclass
class HardwareConfig:
    """Settings of the hardware interface; validated on construction (errors name field and value).

    Attributes:
        control_rate_hz: periodic update rate (paper: 50 Hz, the Dynamixel driver limit).
        watchdog_timeout_s: hold (or go compliant) when the command input has not changed for this
            long (wall clock); ``None`` disables the command watchdog (bus errors still hold).
        on_watchdog: ``"hold"`` keeps the last goal with torque on; ``"compliant"`` turns torque off
            (the arms drop!). Either way the interface resumes when fresh commands arrive.
        on_shutdown: what :meth:`PoppyHardwareInterface.shutdown` leaves the motors in:
            ``"compliant"`` (torque off, after holding) or ``"hold"`` (torque on at the present pose).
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
        dry_run: use pypot's dummy IO (no serial bus); :func:`connect_poppy` honours it.
        serial_port: serial device, e.g. ``"/dev/ttyUSB0"``; ``None`` lets pypot scan (``"auto"``).
        sync_read: pypot's Dynamixel SYNC_READ option (``"auto"`` lets pypot decide from the adapter).
        deadline_factor: an update later than this many periods after the previous one counts as
            a missed deadline.
        min_interval_factor: an update sooner than this many periods after the previous one first
            waits (wall clock). Drake's real-time pacing catches up after a stall by running the
            late steps back to back; without the wait, each would send one period's worth of
            motion within a millisecond or two. 0 disables the wait.
        shutdown_settle_s: wall time given to pypot's 50 Hz sync loop to send the hold goal before
            switching compliance / closing the robot.
        register_atexit: call :meth:`PoppyHardwareInterface.shutdown` at interpreter exit.
        move_to_initial: :func:`make_hardware_backend` first moves the robot to the scenario's
            ``initial_positions`` (a straight joint-space line, ``goal_position`` writes only),
            so the controller starts where the simulation does.
        initial_speed_rad_s: joint speed of that move (also capped by ``max_speed_rad_s``).
        initial_tolerance_rad: the move is done when every measured joint is this close.
        check_initial_path: refuse the move when a pose along the line puts collision geometry
            in contact that is not already in contact at the start (SceneGraph, the scenario's
            table and cup included).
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
    sync_read: bool | Literal["auto"] = True
    deadline_factor: float = 1.5
    min_interval_factor: float = 0.9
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
        require(self.sync_read in (True, False, "auto"), "sync_read", self.sync_read, "must be true, false or 'auto'")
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


# --------------------------------------------------------------------------------------------------
# Status
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class HardwareStatus:
    """Counters and flags of the interface; the ``status`` output port is this, as a vector in
    field order (:meth:`to_vector` / :meth:`from_vector`)."""

    nan_commands: int = 0  # updates whose command had a NaN/Inf (rejected: held)
    clamped: int = 0  # updates where a joint limit or the speed cap changed the goal
    watchdog_trips: int = 0  # times the command watchdog fired (stale command)
    missed_deadlines: int = 0  # updates later than deadline_factor periods after the previous one
    bus_errors: int = 0  # updates whose bus read/write raised or returned non-finite values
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


# --------------------------------------------------------------------------------------------------
# Safety logic: plain functions of NumPy arrays
# --------------------------------------------------------------------------------------------------


def command_is_finite(qdot_cmd: np.ndarray) -> bool:
    """True when every commanded velocity is a finite number."""
    return bool(np.all(np.isfinite(qdot_cmd)))


def safe_limits(lower: np.ndarray, upper: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Limits shrunk by ``margin`` on both sides; raises if a joint range is narrower than 2·margin."""
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    lo, hi = lower + margin, upper - margin
    bad = np.flatnonzero(lo > hi)
    if bad.size:
        raise ConfigError(
            f"limit_margin_rad = {margin!r}: larger than half the range of joint(s) {bad.tolist()} "
            f"(ranges {(upper - lower)[bad].tolist()} rad)"
        )
    return lo, hi


def integration_base(
    q_meas: np.ndarray, goal_prev: np.ndarray, mode: str, max_tracking_error: float
) -> np.ndarray:
    """Position the commanded velocity is integrated from.

    ``"measured"``: the measurement. ``"goal"``: the previous goal, kept within
    ``max_tracking_error`` of the measurement (so a blocked joint cannot wind the goal up).
    """
    q_meas = np.asarray(q_meas, dtype=float)
    if mode == "measured":
        return q_meas.copy()
    if mode == "goal":
        return np.clip(np.asarray(goal_prev, dtype=float), q_meas - max_tracking_error, q_meas + max_tracking_error)
    raise ValueError(f"integrate_from = {mode!r}: must be 'goal' or 'measured'")


def clamp_goal(
    q_base: np.ndarray,
    qdot_cmd: np.ndarray,
    dt: float,
    lower: np.ndarray,
    upper: np.ndarray,
    max_step: np.ndarray | float,
) -> tuple[np.ndarray, np.ndarray]:
    """Next goal ``q_base + qdot_cmd·dt``, with the step limited to ``±max_step`` and the result to
    ``[lower, upper]`` (pass limits already shrunk by the margin, see :func:`safe_limits`).

    Returns ``(goal, clamped)`` where ``clamped`` is a boolean mask of the joints that were changed.
    If ``q_base`` itself is outside the limits the goal is the nearest limit, which may be more
    than ``max_step`` away; the speed cap wins then: the goal moves toward the limit by at most
    ``max_step`` per call.
    """
    q_base = np.asarray(q_base, dtype=float)
    qdot_cmd = np.asarray(qdot_cmd, dtype=float)
    max_step = np.broadcast_to(np.asarray(max_step, dtype=float), q_base.shape)
    step_raw = qdot_cmd * dt
    step = np.clip(step_raw, -max_step, max_step)
    target = np.clip(q_base + step, lower, upper)
    # Re-apply the speed cap relative to the base (matters only when q_base is outside the limits).
    goal = np.clip(target, q_base - max_step, q_base + max_step)
    clamped = ~np.isclose(goal, q_base + step_raw, rtol=0.0, atol=1e-12)
    return goal, clamped


def watchdog_expired(now: float, last_change: float, timeout: float | None) -> bool:
    """True when the command has not changed for more than ``timeout`` seconds (``None``: never)."""
    return timeout is not None and (now - last_change) > timeout


def deadline_missed(now: float, previous: float | None, period: float, factor: float = 1.5) -> bool:
    """True when this update is more than ``factor`` periods after the previous one."""
    return previous is not None and (now - previous) > factor * period


def finite_difference_velocity(q_now: np.ndarray, q_prev: np.ndarray, dt: float) -> np.ndarray:
    """Backward-difference velocity; zeros when ``dt`` is not positive."""
    if not dt > 0:
        return np.zeros_like(np.asarray(q_now, dtype=float))
    return (np.asarray(q_now, dtype=float) - np.asarray(q_prev, dtype=float)) / dt


# --------------------------------------------------------------------------------------------------
# pypot connection
# --------------------------------------------------------------------------------------------------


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
    cfg = pypot_config(
        joint_names,
        port=config.serial_port if config.serial_port is not None else "auto",
        sync_read=config.sync_read,
    )
    robot = robot_mod.from_config(cfg, strict=True, sync=True, use_dummy_io=config.dry_run)
    try:
        wait_for_first_reading(robot, timeout_s=2.0)
    except Exception:
        robot.close()
        raise
    return robot


def _has_reading(motor) -> bool:
    # pypot keeps register values in the motor's __dict__; present_position appears there only
    # after the first successful bus read (before that the attribute silently reads 0).
    return "present_position" in vars(motor)


def wait_for_first_reading(robot, timeout_s: float = 2.0) -> None:
    """Block until every motor of ``robot`` has been read once from the bus (TimeoutError otherwise)."""
    t0 = time.monotonic()
    while not all(_has_reading(m) for m in robot.motors):
        if time.monotonic() - t0 > timeout_s:
            missing = [m.name for m in robot.motors if not _has_reading(m)]
            raise TimeoutError(f"pypot returned no present_position for {missing} within {timeout_s} s")
        time.sleep(0.005)


def robot_uses_dummy_io(robot) -> bool:
    """True when every motor controller of ``robot`` is pypot's DummyController (no bus)."""
    controllers = getattr(robot, "_controllers", [])
    return bool(controllers) and all(type(c).__name__ == "DummyController" for c in controllers)


class _BusLogMonitor(logging.Handler):
    """Counts pypot's own bus warnings (timeouts, communication errors). pypot's sync loop only
    logs them and keeps the previous register values, so they are the only sign of a stale read."""

    def __init__(self) -> None:
        super().__init__(level=logging.WARNING)
        self.count = 0
        self.last_message = ""

    def emit(self, record: logging.LogRecord) -> None:
        msg = record.getMessage()
        if "timeout" in msg.lower() or "communication error" in msg.lower():
            self.count += 1
            self.last_message = msg


PYPOT_BUS_LOGGER = "pypot.dynamixel"


def _sync_threads_ok(robot) -> bool:
    """False if a pypot sync thread (or a sub-loop of it) has stopped or crashed."""

    def ok(c) -> bool:
        if getattr(c, "_crashed", False):
            return False
        running = getattr(c, "running", True)
        if not running:
            return False
        return all(ok(s) for s in getattr(c, "controllers", []))

    return all(ok(c) for c in getattr(robot, "_controllers", []))


# --------------------------------------------------------------------------------------------------
# The Drake system
# --------------------------------------------------------------------------------------------------


class PoppyHardwareInterface(LeafSystem):
    """Velocity-command hardware interface to the Poppy upper body (see module docstring).

    Ports:
        input ``command``: ``n`` joint velocities q̇ (model rad/s), ``n = len(joint_names)`` (15).
        output ``state``: ``2n`` = [q, v] measured, model rad and rad/s (one period old at most).
        output ``status``: :class:`HardwareStatus` as a 7-vector (decode with ``from_vector``).

    Discrete state groups: 0 = [q, v] (2n), 1 = last goal written (n, model rad), 2 = status (7),
    3 = watchdog memory [last command (n), wall time it changed, wall time of last update] (n + 2).

    Args:
        robot: a pypot ``Robot`` (from :func:`connect_poppy`) holding motors named ``joint_names``.
        joint_names: model joint names in port order (``vfi_drake.robot.model.POPPY_JOINTS``).
        lower, upper: model joint limits (rad).
        config: :class:`HardwareConfig`.
        clock: wall-clock source (seconds), ``time.monotonic`` by default (tests may inject one).
        sleep: how to wait for ``min_interval_factor`` (``time.sleep``; same clock as ``clock``).
    """

    def __init__(
        self,
        robot,
        joint_names: Sequence[str],
        lower: Sequence[float],
        upper: Sequence[float],
        config: HardwareConfig | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        super().__init__()
        from vfi_drake.robot.mapping import pypot_from_urdf, urdf_from_pypot

        self._to_model = urdf_from_pypot
        self._to_pypot = pypot_from_urdf
        self.config = HardwareConfig() if config is None else config
        self.joint_names = tuple(joint_names)
        n = len(self.joint_names)
        self.n = n
        lower = np.asarray(lower, dtype=float).ravel()
        upper = np.asarray(upper, dtype=float).ravel()
        require(lower.shape == (n,), "lower", lower.tolist(), f"must have {n} entries (one per joint)")
        require(upper.shape == (n,), "upper", upper.tolist(), f"must have {n} entries (one per joint)")
        require(bool(np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))), "lower/upper", (lower, upper), "must be finite")
        self.lower, self.upper = lower, upper
        self.safe_lower, self.safe_upper = safe_limits(lower, upper, self.config.limit_margin_rad)
        self.dt = self.config.period_s
        cap = self.config.max_speed_vector(n)
        known = [nm in POPPY_UPPER_BODY_MOTORS for nm in self.joint_names]
        servo = np.array([
            SERVO_MAX_SPEED_RAD_S[POPPY_UPPER_BODY_MOTORS[nm].model] if k else np.inf
            for nm, k in zip(self.joint_names, known)
        ])
        self.max_speed = np.minimum(cap, servo)
        self.max_step = self.max_speed * self.dt

        self.robot = robot
        missing = [nm for nm in self.joint_names if not hasattr(robot, nm)]
        require(not missing, "joint_names", missing, "the pypot robot has no motors with these names")
        self._motors = [getattr(robot, nm) for nm in self.joint_names]
        self._dummy_io = robot_uses_dummy_io(robot)
        vs = self.config.velocity_source
        self._use_present_speed = vs == "present_speed" or (vs == "auto" and not self._dummy_io)
        # Affine mapping: velocity conversion is the linear part of urdf_from_pypot.
        self._speed_gain = np.array([
            self._to_model(nm, 1.0) - self._to_model(nm, 0.0) for nm in self.joint_names
        ])
        self._clock = clock
        self._sleep = sleep
        self.paced_waits = 0  # updates that waited because they came too soon (Drake catching up)
        self._closed = False
        self._engaged = False
        self._warned: set[str] = set()
        self._bus_log = _BusLogMonitor()
        self._bus_log_seen = 0
        logging.getLogger(PYPOT_BUS_LOGGER).addHandler(self._bus_log)
        self._start_goal: np.ndarray | None = None  # last goal of move_to, seeds the first update
        # The status as last computed, kept outside Drake's context: a run's caller (or a Ctrl-C
        # handler) can still read it after the simulator and its context are gone.
        self.last_status = HardwareStatus()
        # One row per update: [sim t, wall t, q (n), goal (n), status (7)]; bounded (2 h at 50 Hz).
        self._log: deque[np.ndarray] = deque(maxlen=360_000)

        self._qv_index = self.DeclareDiscreteState(2 * n)
        self._goal_index = self.DeclareDiscreteState(np.full(n, np.nan))  # NaN: no goal written yet
        self._status_index = self.DeclareDiscreteState(HardwareStatus().to_vector())
        self._aux_index = self.DeclareDiscreteState(n + 2)
        self.DeclareVectorInputPort("command", n)
        self.DeclareStateOutputPort("state", self._qv_index)
        self.DeclareStateOutputPort("status", self._status_index)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(self.dt, 0.0, self._update)

        if self.config.register_atexit:
            atexit.register(self.shutdown)

    # ---------------------------------------------------------------- helpers

    def _warn_once(self, key: str, msg: str, *args) -> None:
        if key not in self._warned:
            self._warned.add(key)
            logger.warning(msg, *args)

    def read_positions_deg(self) -> np.ndarray:
        """present_position of the motors (pypot user degrees); raises on a stopped bus."""
        if self._closed:
            raise RuntimeError("the robot has been shut down")
        if not _sync_threads_ok(self.robot):
            raise RuntimeError("a pypot sync loop has stopped or crashed")
        if self._bus_log.count != self._bus_log_seen:
            self._bus_log_seen = self._bus_log.count
            raise RuntimeError(f"pypot reported a bus error: {self._bus_log.last_message}")
        unread = [m.name for m in self._motors if not _has_reading(m)]
        if unread:
            raise RuntimeError(f"no present_position read yet from {unread}")
        return np.array([float(m.present_position) for m in self._motors])

    def read_speeds_deg_s(self) -> np.ndarray:
        return np.array([float(m.present_speed) for m in self._motors])

    def measure(self) -> tuple[np.ndarray, np.ndarray | None]:
        """(q, v) in model units; v is None when present_speed is not used. Raises on bus errors
        or non-finite readings."""
        deg = self.read_positions_deg()
        if not np.all(np.isfinite(deg)):
            raise ValueError(f"non-finite present_position from motors {[n for n, d in zip(self.joint_names, deg) if not np.isfinite(d)]}")
        q = np.array([self._to_model(nm, d) for nm, d in zip(self.joint_names, deg)])
        v = None
        if self._use_present_speed:
            sp = self.read_speeds_deg_s()
            if not np.all(np.isfinite(sp)):
                raise ValueError("non-finite present_speed")
            v = self._speed_gain * sp
        return q, v

    def write_goal(self, goal_rad: np.ndarray) -> None:
        """Write goal_position (pypot degrees) for every motor. Never uses goal_speed / minjerk."""
        if self._closed:
            raise RuntimeError("the robot has been shut down")
        for m, nm, g in zip(self._motors, self.joint_names, goal_rad):
            m.goal_position = float(self._to_pypot(nm, float(g)))

    def set_compliant(self, compliant: bool) -> None:
        for m in self._motors:
            m.compliant = compliant

    def engage(self) -> None:
        """Turn torque on at the present pose (pypot sets goal = present when leaving compliance)."""
        if self._closed:
            return
        if any(m.compliant for m in self._motors):
            self.set_compliant(False)
        self._engaged = True

    # ---------------------------------------------------------------- events

    def _initialize(self, context, discrete_state) -> EventStatus:
        n = self.n
        status = HardwareStatus.from_vector(discrete_state.get_vector(self._status_index).CopyToVector())
        now = self._clock()
        try:
            q, v = self.measure()
            self.engage()
        except Exception as e:  # noqa: BLE001 - any bus failure must not crash the loop
            self._warn_once("bus_init", "Poppy hardware: reading the motors at start-up failed: %s", e)
            status = _replace(status, bus_errors=status.bus_errors + 1, bus_ok=False)
            self.last_status = status
            discrete_state.get_mutable_vector(self._status_index).SetFromVector(status.to_vector())
            return EventStatus.Succeeded()
        v = np.zeros(n) if v is None else v
        goal = q
        if self._start_goal is not None and np.all(np.abs(self._start_goal - q) <= self.config.max_tracking_error_rad):
            # Continue from the goal the start-up move left the servos holding: re-seeding with the
            # measurement would drop a loaded joint by its steady-state sag.
            goal = self._start_goal.copy()
        discrete_state.get_mutable_vector(self._qv_index).SetFromVector(np.concatenate([q, v]))
        discrete_state.get_mutable_vector(self._goal_index).SetFromVector(goal)
        aux = np.concatenate([np.full(n, np.nan), [now, np.nan]])
        discrete_state.get_mutable_vector(self._aux_index).SetFromVector(aux)
        discrete_state.get_mutable_vector(self._status_index).SetFromVector(_replace(status, bus_ok=True).to_vector())
        return EventStatus.Succeeded()

    def _update(self, context, discrete_state) -> EventStatus:
        n, cfg = self.n, self.config
        now = self._clock()
        qv_prev = discrete_state.get_vector(self._qv_index).CopyToVector()
        goal_prev = discrete_state.get_vector(self._goal_index).CopyToVector()
        status = HardwareStatus.from_vector(discrete_state.get_vector(self._status_index).CopyToVector())
        aux = discrete_state.get_vector(self._aux_index).CopyToVector()
        last_cmd, t_change, t_prev = aux[:n], aux[n], aux[n + 1]
        prev_update = None if np.isnan(t_prev) else float(t_prev)
        if prev_update is not None:
            wait = prev_update + cfg.min_interval_factor * self.dt - now
            if wait > 0.0:
                self.paced_waits += 1
                self._sleep(wait)
                now = self._clock()
        if np.isnan(t_change):
            t_change = now

        if deadline_missed(now, prev_update, self.dt, cfg.deadline_factor):
            status = _replace(status, missed_deadlines=status.missed_deadlines + 1)
            self._warn_once("deadline", "Poppy hardware: control update late (%.1f ms after the previous one, period %.1f ms)",
                            1e3 * (now - prev_update), 1e3 * self.dt)

        def finish(qv, goal, status, last_cmd=last_cmd, t_change=t_change):
            self.last_status = status
            self._log.append(np.concatenate([[context.get_time(), now], qv[:n], goal, status.to_vector()]))
            discrete_state.get_mutable_vector(self._qv_index).SetFromVector(qv)
            discrete_state.get_mutable_vector(self._goal_index).SetFromVector(goal)
            discrete_state.get_mutable_vector(self._status_index).SetFromVector(status.to_vector())
            discrete_state.get_mutable_vector(self._aux_index).SetFromVector(
                np.concatenate([last_cmd, [t_change, now]]))
            return EventStatus.Succeeded()

        # 1. measure
        try:
            q, v = self.measure()
            if not self._engaged and not status.watchdog_active:
                self.engage()
        except Exception as e:  # noqa: BLE001
            self._warn_once("bus", "Poppy hardware: bus read failed, holding the last goal: %s", e)
            status = _replace(status, bus_errors=status.bus_errors + 1, bus_ok=False)
            if np.all(np.isfinite(goal_prev)):
                self._try_write(goal_prev)
            return finish(np.concatenate([qv_prev[:n], np.zeros(n)]), goal_prev, status)
        goal_prev = np.where(np.isfinite(goal_prev), goal_prev, q)  # first update: hold where we are
        if v is None:
            dt_meas = self.dt if prev_update is None else now - prev_update
            v = finite_difference_velocity(q, qv_prev[:n], dt_meas) if status.bus_ok and prev_update is not None else np.zeros(n)
        status = _replace(status, bus_ok=True)
        qv = np.concatenate([q, v])

        # 2. command
        port = self.get_input_port(0)
        if not port.HasValue(context):
            self._warn_once("unconnected", "Poppy hardware: the command port is not connected, holding position")
            status_ref = [status]
            self._try_write(goal_prev, status_ref)
            return finish(qv, goal_prev, status_ref[0])
        cmd = np.asarray(port.Eval(context), dtype=float)
        if not command_is_finite(cmd):
            status = _replace(status, nan_commands=status.nan_commands + 1)
            self._warn_once("nan", "Poppy hardware: non-finite joint-velocity command rejected, holding (first: %s)", cmd)
            status_ref = [status]
            self._try_write(goal_prev, status_ref)
            return finish(qv, goal_prev, status_ref[0])
        if not np.array_equal(cmd, last_cmd):
            last_cmd, t_change = cmd.copy(), now

        # 3. watchdog
        if watchdog_expired(now, t_change, cfg.watchdog_timeout_s):
            if not status.watchdog_active:
                status = _replace(status, watchdog_trips=status.watchdog_trips + 1, watchdog_active=True)
                logger.warning("Poppy hardware: command unchanged for %.3f s, watchdog -> %s", now - t_change, cfg.on_watchdog)
                if cfg.on_watchdog == "compliant":
                    self._try(lambda: self.set_compliant(True))
                    self._engaged = False
            if cfg.on_watchdog == "hold":
                status_ref = [status]
                self._try_write(goal_prev, status_ref)
                status = status_ref[0]
                return finish(qv, goal_prev, status)
            return finish(qv, q, status)  # compliant: the goal follows the measurement
        if status.watchdog_active:
            logger.info("Poppy hardware: fresh command, watchdog released")
            status = _replace(status, watchdog_active=False)
            if not self._engaged:
                self._try(self.engage)
                goal_prev = q

        # 4. integrate, clamp, write
        base = integration_base(q, goal_prev, cfg.integrate_from, cfg.max_tracking_error_rad)
        goal, clamped = clamp_goal(base, cmd, self.dt, self.safe_lower, self.safe_upper, self.max_step)
        if clamped.any():
            status = _replace(status, clamped=status.clamped + 1)
        status_ref = [status]
        self._try_write(goal, status_ref)
        return finish(qv, goal, status_ref[0], last_cmd, t_change)

    def _try(self, fn) -> bool:
        try:
            fn()
            return True
        except Exception as e:  # noqa: BLE001
            self._warn_once("bus_write", "Poppy hardware: bus write failed: %s", e)
            return False

    def _try_write(self, goal: np.ndarray, status_ref: list | None = None) -> None:
        if not self._try(lambda: self.write_goal(goal)) and status_ref is not None:
            s = status_ref[0]
            status_ref[0] = _replace(s, bus_errors=s.bus_errors + 1, bus_ok=False)

    # ---------------------------------------------------------------- accessors

    def get_command_input_port(self):
        return self.GetInputPort("command")

    def get_state_output_port(self):
        return self.GetOutputPort("state")

    def get_status_output_port(self):
        return self.GetOutputPort("status")

    def get_status(self, context) -> HardwareStatus:
        """Decode the status output for ``context`` (this system's context)."""
        return HardwareStatus.from_vector(self.get_status_output_port().Eval(context))

    def update_log(self) -> dict[str, np.ndarray]:
        """What the periodic updates saw: ``t`` (sim s), ``wall`` (s), measured ``q`` and written
        ``goal`` (N×n, model rad), ``status`` (N×7, :class:`HardwareStatus` vectors)."""
        n = self.n
        rows = np.array(self._log) if self._log else np.zeros((0, 2 + 2 * n + HardwareStatus.SIZE))
        return {"t": rows[:, 0], "wall": rows[:, 1], "q": rows[:, 2:2 + n], "goal": rows[:, 2 + n:2 + 2 * n],
                "status": rows[:, 2 + 2 * n:]}

    def timing_summary(self) -> dict[str, float | None]:
        """Wall-clock update intervals (ms): median, max, and the configured period."""
        wall = np.array([r[1] for r in self._log])
        dt = np.diff(wall) * 1e3
        return {
            "period_ms": 1e3 * self.dt,
            "update_interval_ms_median": float(np.median(dt)) if dt.size else None,
            "update_interval_ms_max": float(np.max(dt)) if dt.size else None,
            "update_interval_ms_min": float(np.min(dt)) if dt.size else None,
            "updates": int(wall.size),
            "paced_waits": self.paced_waits,
        }

    # ---------------------------------------------------------------- start-up move

    def move_to(self, q_target: Sequence[float], speed_rad_s: float, tolerance_rad: float = 0.03,
                timeout_s: float | None = None, sleep: Callable[[float], None] = time.sleep) -> np.ndarray:
        """Blocking, speed-limited move to ``q_target`` (model rad), before the controller runs.

        The goal walks along the straight joint-space line from the present pose at
        ``min(speed_rad_s, max_speed)`` and is written once per period as plain ``goal_position``
        (pypot's ``goto_position``/minjerk and ``goal_speed`` are broken, and an unpaced goal jump
        would make the servos move at full speed). Returns the measured pose; raises
        ``TimeoutError`` (holding the present pose) when the joints do not arrive in time, and
        ``ConfigError`` when the target is outside the safe joint limits.
        """
        target = np.asarray(q_target, dtype=float).ravel()
        require(target.shape == (self.n,) and bool(np.all(np.isfinite(target))), "q_target", target.tolist(),
                f"must be {self.n} finite joint positions")
        # A target inside the limits but within the margin (the scenario's r_elbow_y = 0 is 1° from
        # its stop) is pulled in by at most the tolerance; anything further out is a config error.
        inside = np.clip(target, self.safe_lower, self.safe_upper)
        off = np.abs(inside - target)
        outside = {nm: float(x) for nm, x, d in zip(self.joint_names, target, off) if d > tolerance_rad}
        require(not outside, "initial_positions", outside,
                f"outside the joint limits less limit_margin_rad = {self.config.limit_margin_rad}")
        if np.any(off > 0):
            logger.info("Poppy hardware: start pose pulled inside the limit margin for %s",
                        [nm for nm, d in zip(self.joint_names, off) if d > 0])
        target = inside
        q, _ = self.measure()
        self.engage()
        step = np.minimum(speed_rad_s, self.max_speed) * self.dt
        goal = np.clip(q, self.safe_lower, self.safe_upper)
        if timeout_s is None:
            timeout_s = float(np.max(np.abs(target - goal) / (step / self.dt))) + 2.0
        t0 = time.monotonic()
        while True:
            goal = goal + np.clip(target - goal, -step, step)
            self.write_goal(goal)
            sleep(self.dt)
            q, _ = self.measure()
            if np.array_equal(goal, target) and np.all(np.abs(q - target) <= tolerance_rad):
                break
            if time.monotonic() - t0 > timeout_s:
                self._try(lambda: self.write_goal(q))
                worst = int(np.argmax(np.abs(q - target)))
                raise TimeoutError(
                    f"start-up move: {self.joint_names[worst]} is {abs(q[worst] - target[worst]):.3f} rad from its "
                    f"target after {timeout_s:.1f} s (blocked, or the servo is too weak / compliant?)")
        self._start_goal = goal.copy()
        return q

    # ---------------------------------------------------------------- shutdown

    @property
    def closed(self) -> bool:
        return self._closed

    def shutdown(self) -> None:
        """Hold the present pose, then go compliant or keep torque (``config.on_shutdown``), then
        close the pypot robot. Safe to call more than once, and from ``atexit`` / ``finally``."""
        if self._closed:
            return
        self._closed = True
        if self.config.register_atexit:
            atexit.unregister(self.shutdown)
        logging.getLogger(PYPOT_BUS_LOGGER).removeHandler(self._bus_log)
        motors = self._motors
        try:
            for m in motors:  # hold: goal = present (both pypot user degrees, no conversion needed)
                try:
                    p = float(m.present_position)
                    if math.isfinite(p) and not m.compliant:
                        m.goal_position = p
                except Exception as e:  # noqa: BLE001
                    logger.warning("Poppy hardware: shutdown could not hold %s: %s", m.name, e)
            time.sleep(self.config.shutdown_settle_s)
            if self.config.on_shutdown == "compliant":
                for m in motors:
                    try:
                        m.compliant = True
                    except Exception as e:  # noqa: BLE001
                        logger.warning("Poppy hardware: shutdown could not release %s: %s", m.name, e)
                time.sleep(self.config.shutdown_settle_s)
        finally:
            try:
                self.robot.close()
            except Exception as e:  # noqa: BLE001
                logger.warning("Poppy hardware: closing the pypot robot failed: %s", e)

    def __enter__(self) -> PoppyHardwareInterface:
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()


def _replace(status: HardwareStatus, **kw) -> HardwareStatus:
    return replace(status, **kw)


# --------------------------------------------------------------------------------------------------
# The station backend
# --------------------------------------------------------------------------------------------------

_capture_lists: list[list[PoppyHardwareInterface]] = []


@contextmanager
def capture_backends() -> Iterator[list[PoppyHardwareInterface]]:
    """Collect every interface :func:`make_hardware_backend` creates inside the ``with`` block.

    ``experiment.simulate`` builds (and owns) the station, so this is how a caller reaches the
    robot it opened: to read the status after the run, or to be sure it is shut down when the
    run failed before ``simulate``'s own ``finally`` was entered.
    """
    made: list[PoppyHardwareInterface] = []
    _capture_lists.append(made)
    try:
        yield made
    finally:
        _capture_lists.remove(made)


def check_rate(scenario: Scenario, config: HardwareConfig) -> None:
    """The interface must run at the scenario's control period: the controller and the step logger
    are periodic at ``time_step``, and a different servo rate would integrate q̇ over the wrong
    interval. Neither silently wins; a mismatch is a ``ConfigError``."""
    require(
        math.isclose(config.period_s, scenario.time_step, rel_tol=1e-9, abs_tol=1e-12),
        "hardware.control_rate_hz", config.control_rate_hz,
        f"must equal 1 / time_step = {1.0 / scenario.time_step:g} Hz (time_step = {scenario.time_step})",
    )


def new_contacts_along(scenario: Scenario, q_from: np.ndarray, q_to: np.ndarray,
                       max_step_rad: float = 0.02) -> list[tuple[float, str, str]]:
    """Contacts (SceneGraph point-pair penetration) on the straight line ``q_from → q_to`` that are
    not already present at ``q_from``: ``[(fraction along the line, body A, body B), ...]``."""
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    from vfi_drake.robot.station import add_scene  # lazy: station imports scenario, which imports us

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_scene(plant, scenario)
    plant.Finalize()
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    plant_ctx = plant.GetMyMutableContextFromRoot(ctx)
    sg_ctx = scene_graph.GetMyContextFromRoot(ctx)
    inspector = scene_graph.model_inspector()

    def name(gid) -> str:
        body = plant.GetBodyFromFrameId(inspector.GetFrameId(gid))
        return body.name() if body is not None else inspector.GetName(gid)

    def contacts(q: np.ndarray) -> set[tuple[str, str]]:
        plant.SetPositions(plant_ctx, q)
        query = scene_graph.get_query_output_port().Eval(sg_ctx)
        return {tuple(sorted((name(p.id_A), name(p.id_B)))) for p in query.ComputePointPairPenetration()}

    q_from, q_to = np.asarray(q_from, float), np.asarray(q_to, float)
    already = contacts(q_from)
    samples = max(2, int(np.ceil(np.max(np.abs(q_to - q_from)) / max_step_rad)) + 1)
    found = []
    for s in np.linspace(0.0, 1.0, samples)[1:]:
        for a, b in sorted(contacts(q_from + s * (q_to - q_from)) - already):
            found.append((float(s), a, b))
    return found


def make_hardware_backend(scenario: Scenario, plant: MultibodyPlant) -> PoppyHardwareInterface:
    """The station's hardware backend: connect the robot (pypot dummy IO with ``dry_run``), build
    the interface with ``plant``'s joint limits, and (``move_to_initial``) bring the robot slowly
    to ``scenario.initial_positions`` so the controller starts where the simulation does.

    ``scenario.hardware`` configures it (``HardwareConfig()`` when ``None``); its rate must match
    ``scenario.time_step`` (:func:`check_rate`). Anything failing after the robot is opened shuts
    it down again (Ctrl-C during the move included) before the error propagates.
    """
    from vfi_drake.robot.model import POPPY_JOINTS, joint_limits

    config = scenario.hardware if scenario.hardware is not None else HardwareConfig()
    require(isinstance(config, HardwareConfig), "hardware", config, "must be a HardwareConfig")
    check_rate(scenario, config)
    lower, upper = joint_limits(plant, POPPY_JOINTS)
    robot = connect_poppy(config, POPPY_JOINTS)
    try:
        hw = PoppyHardwareInterface(robot, POPPY_JOINTS, lower, upper, config)
    except BaseException:
        robot.close()
        raise
    try:
        for made in _capture_lists:
            made.append(hw)
        if config.move_to_initial:
            q0 = scenario.initial_q()
            q_now, _ = hw.measure()
            if config.check_initial_path:
                hits = new_contacts_along(scenario, q_now, q0)
                if hits:
                    s, a, b = hits[0]
                    raise RuntimeError(
                        f"start-up move refused: the straight joint path to initial_positions puts {a} and {b} "
                        f"in contact at {100 * s:.0f}% of the way ({len(hits)} contact sample(s)). Move the robot "
                        f"(compliant) closer to the start pose by hand, or set hardware.check_initial_path: false.")
            logger.info("Poppy hardware: moving to the initial positions (max %.3f rad at %.2f rad/s)",
                        float(np.max(np.abs(q0 - q_now))), config.initial_speed_rad_s)
            hw.move_to(q0, config.initial_speed_rad_s, config.initial_tolerance_rad)
    except BaseException:
        hw.shutdown()
        raise
    return hw


__all__ = [
    "POPPY_UPPER_BODY_MOTORS",
    "SERVO_MAX_SPEED_RAD_S",
    "HardwareConfig",
    "HardwareStatus",
    "MotorSpec",
    "PoppyHardwareInterface",
    "capture_backends",
    "check_rate",
    "clamp_goal",
    "make_hardware_backend",
    "new_contacts_along",
    "command_is_finite",
    "connect_poppy",
    "wait_for_first_reading",
    "deadline_missed",
    "finite_difference_velocity",
    "integration_base",
    "pypot_config",
    "robot_uses_dummy_io",
    "safe_limits",
    "servo_speed_limits",
    "watchdog_expired",
]
