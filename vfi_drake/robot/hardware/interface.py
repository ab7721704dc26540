"""The Poppy upper-body hardware interface: a Drake ``LeafSystem`` that talks to the robot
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
The safety decisions are the plain functions of :mod:`vfi_drake.robot.hardware.safety`; this
system only sequences them.
"""

from __future__ import annotations

import atexit
import logging
import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem

from vfi_drake.core.config import require
from vfi_drake.robot.hardware.config import HardwareConfig, HardwareStatus
from vfi_drake.robot.hardware.link import (
    PYPOT_BUS_LOGGER,
    BusLogMonitor,
    has_reading,
    robot_uses_dummy_io,
    sync_threads_ok,
)
from vfi_drake.robot.hardware.motors import POPPY_UPPER_BODY_MOTORS, SERVO_MAX_SPEED_RAD_S
from vfi_drake.robot.hardware.safety import (
    clamp_goal,
    command_is_finite,
    deadline_missed,
    finite_difference_velocity,
    integration_base,
    safe_limits,
    watchdog_expired,
)
from vfi_drake.robot.mapping import pypot_from_urdf, urdf_from_pypot

logger = logging.getLogger(__name__)


class PoppyHardwareInterface(LeafSystem):
    """Velocity-command hardware interface to the Poppy upper body (see module docstring).

    Ports:
        input ``command``: ``n`` joint velocities q̇ (model rad/s), ``n = len(joint_names)`` (15).
        output ``state``: ``2n`` = [q, v] measured, model rad and rad/s (one period old at most).
        output ``status``: :class:`HardwareStatus` as a 7-vector (decode with ``from_vector``).

    Discrete state groups: 0 = [q, v] (2n), 1 = last goal written (n, model rad), 2 = status (7),
    3 = watchdog memory [last command (n), wall time it changed, wall time of last update] (n + 2).

    Args:
        robot: a pypot ``Robot`` (from :func:`~vfi_drake.robot.hardware.link.connect_poppy`)
            holding motors named ``joint_names``.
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
        self._bus_log = BusLogMonitor()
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
        if not sync_threads_ok(self.robot):
            raise RuntimeError("a pypot sync loop has stopped or crashed")
        if self._bus_log.count != self._bus_log_seen:
            self._bus_log_seen = self._bus_log.count
            raise RuntimeError(f"pypot reported a bus error: {self._bus_log.last_message}")
        unread = [m.name for m in self._motors if not has_reading(m)]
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
            status = replace(status, bus_errors=status.bus_errors + 1, bus_ok=False)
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
        discrete_state.get_mutable_vector(self._status_index).SetFromVector(replace(status, bus_ok=True).to_vector())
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
            status = replace(status, missed_deadlines=status.missed_deadlines + 1)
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
            status = replace(status, bus_errors=status.bus_errors + 1, bus_ok=False)
            if np.all(np.isfinite(goal_prev)):
                self._try(lambda: self.write_goal(goal_prev))
            return finish(np.concatenate([qv_prev[:n], np.zeros(n)]), goal_prev, status)
        goal_prev = np.where(np.isfinite(goal_prev), goal_prev, q)  # first update: hold where we are
        if v is None:
            dt_meas = self.dt if prev_update is None else now - prev_update
            v = finite_difference_velocity(q, qv_prev[:n], dt_meas) if status.bus_ok and prev_update is not None else np.zeros(n)
        status = replace(status, bus_ok=True)
        qv = np.concatenate([q, v])

        # 2. command
        port = self.get_input_port(0)
        if not port.HasValue(context):
            self._warn_once("unconnected", "Poppy hardware: the command port is not connected, holding position")
            return finish(qv, goal_prev, self._write_counting_errors(goal_prev, status))
        cmd = np.asarray(port.Eval(context), dtype=float)
        if not command_is_finite(cmd):
            status = replace(status, nan_commands=status.nan_commands + 1)
            self._warn_once("nan", "Poppy hardware: non-finite joint-velocity command rejected, holding (first: %s)", cmd)
            return finish(qv, goal_prev, self._write_counting_errors(goal_prev, status))
        if not np.array_equal(cmd, last_cmd):
            last_cmd, t_change = cmd.copy(), now

        # 3. watchdog
        if watchdog_expired(now, t_change, cfg.watchdog_timeout_s):
            if not status.watchdog_active:
                status = replace(status, watchdog_trips=status.watchdog_trips + 1, watchdog_active=True)
                logger.warning("Poppy hardware: command unchanged for %.3f s, watchdog -> %s", now - t_change, cfg.on_watchdog)
                if cfg.on_watchdog == "compliant":
                    self._try(lambda: self.set_compliant(True))
                    self._engaged = False
            if cfg.on_watchdog == "hold":
                return finish(qv, goal_prev, self._write_counting_errors(goal_prev, status))
            return finish(qv, q, status)  # compliant: the goal follows the measurement
        if status.watchdog_active:
            logger.info("Poppy hardware: fresh command, watchdog released")
            status = replace(status, watchdog_active=False)
            if not self._engaged:
                self._try(self.engage)
                goal_prev = q

        # 4. integrate, clamp, write
        base = integration_base(q, goal_prev, cfg.integrate_from, cfg.max_tracking_error_rad)
        goal, clamped = clamp_goal(base, cmd, self.dt, self.safe_lower, self.safe_upper, self.max_step)
        if clamped.any():
            status = replace(status, clamped=status.clamped + 1)
        return finish(qv, goal, self._write_counting_errors(goal, status), last_cmd, t_change)

    def _try(self, fn) -> bool:
        try:
            fn()
            return True
        except Exception as e:  # noqa: BLE001
            self._warn_once("bus_write", "Poppy hardware: bus write failed: %s", e)
            return False

    def _write_counting_errors(self, goal: np.ndarray, status: HardwareStatus) -> HardwareStatus:
        """Write ``goal``; ``status`` with one more bus error if the write failed."""
        if self._try(lambda: self.write_goal(goal)):
            return status
        return replace(status, bus_errors=status.bus_errors + 1, bus_ok=False)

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


__all__ = ["PoppyHardwareInterface"]
