"""The Poppy upper-body hardware interface: a Drake ``LeafSystem`` between the velocity-level
controller and the servo bus (paper Sec. VI-D runs it on the real robot at 50 Hz).

Data flow at every control period ``dt = 1 / control_rate_hz``::

    command (15 q̇, model rad/s) ──► PoppyHardwareInterface ──► state  (30 = [q, v], measured, model units)
                                          │      ▲           └──► status (7 counters/flags, see HardwareStatus)
                           goal_position  ▼      │ present_position / speed, each with the time it was read
                              (pypot degrees)   bus (the driver process, or a pypot Robot in this process)

The periodic discrete update reads the bus, converts pypot user degrees to model radians with
:mod:`vfi_drake.robot.mapping`, integrates the commanded velocity over one period, clamps the new
goal to the joint limits (minus a margin) and to ``max_speed · dt`` per step, and writes it.

A joint whose reading is older than ``stale_after_periods`` periods, or not finite, is stale.
While any joint is stale the interface stops commanding the arm: it holds the last goal, or goes
compliant (``on_stale``), and warns with the servo's name and id. It resumes once every reading
is fresh again. When a joint has had no good reading for ``bus_lost_after_s`` it ends the run:
the update returns Drake's ``ReachedTermination``, and ``bus_lost`` is set. The safety decisions
are the plain functions of :mod:`vfi_drake.robot.hardware.safety`; this system sequences them.
"""

from __future__ import annotations

import atexit
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem

from vfi_drake.core.config import require
from vfi_drake.robot.hardware.bus import PypotRobotBus, Reading, TorqueReport
from vfi_drake.robot.hardware.config import HardwareConfig, HardwareStatus
from vfi_drake.robot.hardware.moves import move_along, wait_fresh
from vfi_drake.robot.hardware.motors import POPPY_UPPER_BODY_MOTORS, SERVO_MAX_SPEED_RAD_S
from vfi_drake.robot.hardware.updates import UpdateLog
from vfi_drake.robot.hardware.safety import (
    clamp_goal,
    command_is_finite,
    deadline_missed,
    finite_difference_velocity,
    integration_base,
    safe_limits,
    stale_joints,
    watchdog_expired,
)
from vfi_drake.robot.mapping import urdf_from_pypot

logger = logging.getLogger(__name__)

@dataclass
class Measurement:
    """The bus as the interface sees it: model units, and how old each joint's reading is."""

    q: np.ndarray
    v: np.ndarray | None
    age_s: np.ndarray
    stale: np.ndarray
    fault: str | None

    @property
    def fresh(self) -> bool:
        return self.fault is None and not bool(self.stale.any())

    def stale_for(self, since: float, now: float) -> float:
        """How long the bus has been without a good reading: the oldest stale joint's age, or, for
        a reading that is recent but not finite (or a bus fault), the time since ``since``. This
        process may itself have been stalled in between: the age is what the bus measured."""
        ages = self.age_s[self.stale & np.isfinite(self.age_s)]
        young = self.fault is not None or not bool(ages.size) or bool(np.any(~np.isfinite(self.q[self.stale])))
        return max(float(np.max(ages)) if ages.size else 0.0, now - since if young else 0.0)


class PoppyHardwareInterface(LeafSystem):
    """Velocity-command hardware interface to the Poppy upper body (see module docstring).

    Ports:
        input ``command``: ``n`` joint velocities q̇ (model rad/s), ``n = len(joint_names)`` (15).
        output ``state``: ``2n`` = [q, v] measured, model rad and rad/s (one period old at most).
        output ``status``: :class:`HardwareStatus` as a 7-vector (decode with ``from_vector``).

    Discrete state groups: 0 = [q, v] (2n), 1 = last goal written (n, model rad), 2 = status (7),
    3 = watchdog memory [last command (n), wall time it changed, wall time of last update] (n + 2).

    Args:
        bus: a bus (:class:`~vfi_drake.robot.hardware.process_bus.ProcessBus`,
            :class:`~vfi_drake.robot.hardware.bus.PypotRobotBus`), or a pypot ``Robot`` holding
            motors named ``joint_names`` (wrapped in a ``PypotRobotBus``).
        joint_names: model joint names in port order (``vfi_drake.robot.model.POPPY_JOINTS``).
        lower, upper: model joint limits (rad).
        config: :class:`HardwareConfig`.
        clock: wall-clock source (seconds), ``time.monotonic`` by default (tests may inject one);
            the bus stamps its readings with ``time.monotonic``.
        sleep: how to wait for ``min_interval_factor`` (``time.sleep``; same clock as ``clock``).
    """

    def __init__(self, bus, joint_names: Sequence[str], lower: Sequence[float], upper: Sequence[float],
                 config: HardwareConfig | None = None, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        super().__init__()
        self.config = HardwareConfig() if config is None else config
        self.joint_names = tuple(joint_names)
        n = self.n = len(self.joint_names)
        lower = np.asarray(lower, dtype=float).ravel()
        upper = np.asarray(upper, dtype=float).ravel()
        require(lower.shape == (n,), "lower", lower.tolist(), f"must have {n} entries (one per joint)")
        require(upper.shape == (n,), "upper", upper.tolist(), f"must have {n} entries (one per joint)")
        require(bool(np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))), "lower/upper", (lower, upper), "must be finite")
        self.lower, self.upper = lower, upper
        self.safe_lower, self.safe_upper = safe_limits(lower, upper, self.config.limit_margin_rad)
        self.dt = self.config.period_s
        servo = np.array([SERVO_MAX_SPEED_RAD_S[POPPY_UPPER_BODY_MOTORS[nm].model] if nm in POPPY_UPPER_BODY_MOTORS
                          else np.inf for nm in self.joint_names])
        self.max_speed = np.minimum(self.config.max_speed_vector(n), servo)
        self.max_step = self.max_speed * self.dt
        if not (hasattr(bus, "read") and hasattr(bus, "write_goals")):
            try:
                bus = PypotRobotBus(bus, self.joint_names, self.config.shutdown_settle_s)
            except ValueError as e:
                require(False, "joint_names", str(e), "the pypot robot has no motors with these names")
        self.bus = bus
        self.ids = tuple(POPPY_UPPER_BODY_MOTORS[nm].dxl_id if nm in POPPY_UPPER_BODY_MOTORS else -1
                         for nm in self.joint_names)
        vs = self.config.velocity_source
        self._use_present_speed = vs == "present_speed" or (vs == "auto" and not bus.dummy)
        # The joint-angle mapping is affine: model = gain · pypot + bias (NaN passes through).
        self._bias = np.array([urdf_from_pypot(nm, 0.0) for nm in self.joint_names])
        self._gain = np.array([urdf_from_pypot(nm, 1.0) for nm in self.joint_names]) - self._bias
        self._clock, self._sleep = clock, sleep
        self.paced_waits = 0  # updates that waited because they came too soon (Drake catching up)
        self.updates = 0
        self.stale_episodes = 0
        self.bus_lost = False
        self.bus_lost_reason = ""
        self._stale_since: float | None = None
        self._closed = False
        self._engaged = False
        self._warned: set[str] = set()
        self._start_goal: np.ndarray | None = None  # last goal of the start-up move, seeds control
        self.listeners: list[Callable[[str, PoppyHardwareInterface], None]] = []
        self.phase_times: dict[str, float] = {}
        self.startup_path: list[np.ndarray] = []  # the start-up move's waypoints (model rad)
        self.startup_steps = 0  # periods of the start-up move ...
        self.startup_holds = 0  # ... and those that held on a stale reading
        self.torque_reports: list[TorqueReport] = []
        self.shutdown_report: TorqueReport | None = None
        # Kept outside Drake's context: a run's caller (or a Ctrl-C handler) can still read it
        # after the simulator and its context are gone.
        self.last_status = HardwareStatus()
        self.log = UpdateLog(n)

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

    # ---------------------------------------------------------------- bus access

    @property
    def robot(self):
        """The pypot ``Robot`` when the bus is one in this process (dry run), else ``None``."""
        return getattr(self.bus, "robot", None)

    def notify(self, event: str) -> None:
        """Call the listeners, synchronously, in the thread of the event: ``startup_step`` (each
        period of the start-up move), ``startup_done``, ``control_start`` (before the first
        reading of the control phase), ``update`` (after each control update), ``stale``,
        ``recovered``, ``bus_lost`` and ``shutdown``."""
        for fn in list(self.listeners):
            fn(event, self)

    def label(self, k: int) -> str:
        return f"{self.joint_names[k]} (id {self.ids[k]})"

    def look(self, now: float | None = None) -> Measurement:
        """Read the bus: positions (and present_speed velocities) in model units, per-joint age."""
        r: Reading = self.bus.read()
        now = time.monotonic() if now is None else now
        q = self._gain * r.position_deg + self._bias
        v = None
        if self._use_present_speed and r.speed_deg_s is not None:
            v = self._gain * r.speed_deg_s
        age = now - r.stamp
        stale = stale_joints(age, q, self.config.stale_after_s)
        if v is not None:
            stale |= ~np.isfinite(v)
        return Measurement(q, v, age, stale, r.fault)

    def describe_stale(self, m: Measurement) -> str:
        if m.fault is not None:
            return m.fault
        parts = [f"{self.label(k)} {'never read' if not np.isfinite(m.age_s[k]) else f'{1e3 * m.age_s[k]:.0f} ms old'}"
                 for k in np.flatnonzero(m.stale)]
        return "no fresh reading from " + ", ".join(parts) + f" (bound {1e3 * self.config.stale_after_s:.0f} ms)"

    def measure(self) -> tuple[np.ndarray, np.ndarray | None]:
        """(q, v) in model units; v is None when present_speed is not used. Raises
        ``RuntimeError`` when any reading is stale or the bus is gone."""
        m = self.look()
        if not m.fresh:
            raise RuntimeError(self.describe_stale(m))
        return m.q, m.v

    def write_goal(self, goal_rad: np.ndarray) -> None:
        """Write goal_position (pypot degrees) for every motor. Never uses goal_speed / minjerk."""
        if self._closed:
            raise RuntimeError("the robot has been shut down")
        self.bus.write_goals((np.asarray(goal_rad, dtype=float) - self._bias) / self._gain)

    def retry_write(self, goal_rad: np.ndarray) -> bool:
        try:
            self.write_goal(goal_rad)
            return True
        except Exception as e:  # noqa: BLE001 - a failed write is counted, never fatal
            self._warn_once("bus_write", "Poppy hardware: bus write failed: %s", e)
            return False

    def set_torque(self, on: bool, wait: bool = True) -> TorqueReport:
        report = self.bus.set_torque(on, wait=wait)
        self.torque_reports.append(report)
        if wait and report.unconfirmed and report.verified:
            logger.warning("Poppy hardware: torque %s not confirmed on %s", "on" if on else "off",
                           ", ".join(self.label(self.joint_names.index(nm)) for nm in report.unconfirmed))
        self._engaged = on
        return report

    def engage(self) -> None:
        """Turn torque on, holding the present pose (goal = measured position first)."""
        if self._closed or self._engaged:
            return
        m = self.look()
        if np.all(np.isfinite(m.q)):
            self.retry_write(np.clip(m.q, self.lower, self.upper))
        report = self.set_torque(True)
        if report.unconfirmed and hasattr(self.bus, "torque_state"):
            # The driver keeps writing torque to servos that do not read back as on; give it a
            # moment, so that the start-up move does not walk the goal away from a limp servo.
            t0 = time.monotonic()
            while not np.all(self.bus.torque_state() == 1.0) and time.monotonic() - t0 < 1.0:
                time.sleep(0.005)

    def set_start_goal(self, goal: np.ndarray) -> None:
        """The goal the servos hold after the start-up move; the first control update continues
        from it, so a loaded joint does not drop by its steady-state sag."""
        self._start_goal = np.asarray(goal, dtype=float).copy()

    def move_to(self, q_target: Sequence[float], speed_rad_s: float, tolerance_rad: float = 0.03,
                sleep: Callable[[float], None] = time.sleep) -> np.ndarray:
        """Blocking straight-line move to ``q_target`` (see :func:`~.moves.move_along`)."""
        return move_along(self, [np.asarray(q_target, dtype=float)], speed_rad_s, tolerance_rad,
                          self.config.startup_bus_timeout_s, sleep)

    def _warn_once(self, key: str, msg: str, *args) -> None:
        if key not in self._warned:
            self._warned.add(key)
            logger.warning(msg, *args)

    # ---------------------------------------------------------------- events

    def _initialize(self, context, discrete_state) -> EventStatus:
        n = self.n
        self.notify("control_start")
        # Never start control on a pose that was not just read: wait for every joint.
        m = wait_fresh(self, self.config.fresh_timeout_s)
        self.engage()
        v = np.zeros(n) if m.v is None else m.v
        goal = m.q
        if self._start_goal is not None and np.all(np.abs(self._start_goal - m.q) <= self.config.max_tracking_error_rad):
            goal = self._start_goal.copy()
        now = self._clock()
        self.phase_times["control_start"] = time.monotonic()
        discrete_state.get_mutable_vector(self._qv_index).SetFromVector(np.concatenate([m.q, v]))
        discrete_state.get_mutable_vector(self._goal_index).SetFromVector(goal)
        discrete_state.get_mutable_vector(self._aux_index).SetFromVector(np.concatenate([np.full(n, np.nan), [now, now]]))
        status = replace(self.last_status, bus_ok=True)
        discrete_state.get_mutable_vector(self._status_index).SetFromVector(status.to_vector())
        return EventStatus.Succeeded()

    def _update(self, context, discrete_state) -> EventStatus:
        if self.bus_lost or self._closed:
            # Drake runs the update again on every later AdvanceTo; the run is over.
            return EventStatus.ReachedTermination(self, self.bus_lost_reason or "the robot has been shut down")
        n, cfg = self.n, self.config
        now = self._clock()
        qv_prev = discrete_state.get_vector(self._qv_index).CopyToVector()
        goal_prev = discrete_state.get_vector(self._goal_index).CopyToVector()
        status = HardwareStatus.from_vector(discrete_state.get_vector(self._status_index).CopyToVector())
        aux = discrete_state.get_vector(self._aux_index).CopyToVector()
        last_cmd, t_change, prev_update = aux[:n], aux[n], float(aux[n + 1])
        wait = prev_update + cfg.min_interval_factor * self.dt - now
        if wait > 0.0 and self.updates > 0:  # the first update follows the initialization at once
            self.paced_waits += 1
            self._sleep(wait)
            now = self._clock()
        if np.isnan(t_change):
            t_change = now
        if self.updates > 0 and deadline_missed(now, prev_update, self.dt, cfg.deadline_factor):
            status = replace(status, missed_deadlines=status.missed_deadlines + 1)
            self._warn_once("deadline", "Poppy hardware: control update late (%.1f ms after the previous one, period %.1f ms)",
                            1e3 * (now - prev_update), 1e3 * self.dt)
        m = self.look()

        def finish(qv, goal, status, last_cmd=last_cmd, t_change=t_change, stale=False):
            self.last_status = status
            self.updates += 1
            self.phase_times["control_end"] = time.monotonic()
            self.log.append(context.get_time(), now, qv, goal, status, stale, float(np.max(m.age_s)))
            discrete_state.get_mutable_vector(self._qv_index).SetFromVector(qv)
            discrete_state.get_mutable_vector(self._goal_index).SetFromVector(goal)
            discrete_state.get_mutable_vector(self._status_index).SetFromVector(status.to_vector())
            discrete_state.get_mutable_vector(self._aux_index).SetFromVector(np.concatenate([last_cmd, [t_change, now]]))
            if self.bus_lost:
                self.notify("bus_lost")
                return EventStatus.ReachedTermination(self, self.bus_lost_reason)
            self.notify("update")
            return EventStatus.Succeeded()

        # 1. measure: stale readings stop the commanding
        if not m.fresh:
            return finish(*self._stale_update(m, qv_prev, goal_prev, status), stale=True)
        q = m.q
        recovered = self._stale_since is not None
        if recovered:
            logger.warning("Poppy hardware: fresh readings again after %.0f ms: control resumes",
                           1e3 * (time.monotonic() - self._stale_since))
            self._stale_since = None
            self.notify("recovered")
        if not self._engaged and not status.watchdog_active:
            self.engage()
            goal_prev = q.copy()
        goal_prev = np.where(np.isfinite(goal_prev), goal_prev, q)
        v = m.v
        if v is None:
            v = finite_difference_velocity(q, qv_prev[:n], now - prev_update) if status.bus_ok else np.zeros(n)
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

        # 3. command watchdog
        if watchdog_expired(now, t_change, cfg.watchdog_timeout_s):
            if not status.watchdog_active:
                status = replace(status, watchdog_trips=status.watchdog_trips + 1, watchdog_active=True)
                logger.warning("Poppy hardware: command unchanged for %.3f s, watchdog -> %s", now - t_change, cfg.on_watchdog)
                if cfg.on_watchdog == "compliant":
                    self.set_torque(False, wait=False)
            if cfg.on_watchdog == "hold":
                return finish(qv, goal_prev, self._write_counting_errors(goal_prev, status), last_cmd, t_change)
            return finish(qv, q, status, last_cmd, t_change)  # compliant: the goal follows the measurement
        if status.watchdog_active:
            logger.info("Poppy hardware: fresh command, watchdog released")
            status = replace(status, watchdog_active=False)
            if not self._engaged:
                self.engage()
                goal_prev = q

        # 4. integrate, clamp, write
        base = integration_base(q, goal_prev, cfg.integrate_from, cfg.max_tracking_error_rad)
        goal, clamped = clamp_goal(base, cmd, self.dt, self.safe_lower, self.safe_upper, self.max_step)
        if clamped.any():
            status = replace(status, clamped=status.clamped + 1)
        return finish(qv, goal, self._write_counting_errors(goal, status), last_cmd, t_change)

    def _stale_update(self, m: Measurement, qv_prev, goal_prev, status):
        """An update with a stale joint: hold (or go compliant), warn, and once a joint has had no
        good reading for ``bus_lost_after_s``, declare the bus lost. The state keeps the last
        fresh values."""
        n, cfg = self.n, self.config
        now = time.monotonic()
        status = replace(status, bus_errors=status.bus_errors + 1, bus_ok=False)
        if self._stale_since is None:
            self._stale_since = now
            self.stale_episodes += 1
            logger.warning("Poppy hardware: %s: %s the arm", self.describe_stale(m),
                           "holding" if cfg.on_stale == "hold" else "releasing (compliant)")
            if cfg.on_stale == "compliant":
                self.set_torque(False, wait=False)
            self.notify("stale")
        goal = np.where(np.isfinite(goal_prev), goal_prev, qv_prev[:n])
        if cfg.on_stale == "hold" and np.all(np.isfinite(goal)) and not self.retry_write(goal):
            status = replace(status, bus_ok=False)
        fresh = ~m.stale & np.isfinite(m.q) & (m.fault is None)
        q = np.where(fresh, m.q, qv_prev[:n])
        stale_for = m.stale_for(self._stale_since, now)
        if stale_for >= cfg.bus_lost_after_s:
            self.bus_lost = True
            self.bus_lost_reason = f"bus lost: {self.describe_stale(m)}, none for {stale_for:.2f} s"
            logger.error("Poppy hardware: %s; ending the run", self.bus_lost_reason)
        return np.concatenate([q, np.zeros(n)]), goal, status

    def _write_counting_errors(self, goal: np.ndarray, status: HardwareStatus) -> HardwareStatus:
        """Write ``goal``; ``status`` with one more bus error if the write failed."""
        if self.retry_write(goal):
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
        """What the periodic updates saw (:meth:`~.updates.UpdateLog.arrays`)."""
        return self.log.arrays()

    def stale_at(self, t: np.ndarray) -> np.ndarray:
        """Whether the state at each sim time of ``t`` came from a stale reading."""
        return self.log.stale_at(t)

    def timing_summary(self) -> dict[str, float | int | None]:
        """Update intervals (ms), stale updates, the control phase's real-time factor, waits."""
        return {**self.log.timing(self.dt), "paced_waits": self.paced_waits, "stale_episodes": self.stale_episodes}

    # ---------------------------------------------------------------- shutdown

    @property
    def closed(self) -> bool:
        return self._closed

    def shutdown(self) -> None:
        """Hold the present pose, then go compliant or keep torque (``config.on_shutdown``), with
        torque-off retried on servos that did not read back as off; then close the bus. Safe to
        call more than once, and from ``atexit`` / ``finally``."""
        if self._closed:
            return
        self._closed = True
        self.phase_times["shutdown_start"] = time.monotonic()
        if self.config.register_atexit:
            atexit.unregister(self.shutdown)
        torque_off = self.config.on_shutdown == "compliant"
        try:
            report = self.bus.close(hold=True, torque_off=torque_off, retries=self.config.shutdown_retries)
        except Exception as e:  # noqa: BLE001 - shutdown must finish and say what it could not do
            logger.warning("Poppy hardware: closing the bus failed: %s", e)
            report = TorqueReport(not torque_off, [], list(self.joint_names) if torque_off else [])
        self.shutdown_report = report
        if report.unconfirmed:
            logger.warning("Poppy hardware: torque-off not confirmed on %s after %d tries: they may still hold "
                           "torque; cut the power before touching the robot",
                           ", ".join(self.label(self.joint_names.index(nm)) for nm in report.unconfirmed),
                           self.config.shutdown_retries)
        self.phase_times["shutdown_end"] = time.monotonic()
        self.notify("shutdown")

    def __enter__(self) -> PoppyHardwareInterface:
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()


__all__ = ["Measurement", "PoppyHardwareInterface"]
