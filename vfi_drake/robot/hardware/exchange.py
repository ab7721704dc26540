"""What the control process and the bus driver process (:mod:`vfi_drake.robot.hardware.driver`)
share: the layout of their two shared arrays, the driver's settings, and the conversion between
raw motor degrees and pypot user degrees (``user = dir · raw − offset``)."""

from __future__ import annotations

from dataclasses import dataclass

#: Per-cycle counters published after the per-servo blocks, in this order.
STATS = ("cycles", "last_cycle", "sync_read", "timeouts", "comm_errors", "write_errors", "overruns",
         "cycle_ms_max", "torque_ack", "torque_fixes")


@dataclass(frozen=True)
class Layout:
    """Offsets into the two shared arrays for ``n`` servos.

    readings: position (n), speed (n), stamp (n), torque read back (n: 1, 0 or NaN), then
    :data:`STATS`. commands: goal (n, NaN = none), torque request (n, NaN = none), goal sequence
    number, torque sequence number.
    """

    n: int

    def readings_size(self) -> int:
        return 4 * self.n + len(STATS)

    def commands_size(self) -> int:
        return 2 * self.n + 2

    def block(self, k: int) -> slice:
        return slice(k * self.n, (k + 1) * self.n)

    def stat(self, name: str) -> int:
        return 4 * self.n + STATS.index(name)


@dataclass(frozen=True)
class DriverSettings:
    """What the driver process needs (plain values: it crosses the process boundary)."""

    joint_names: tuple[str, ...]
    port: str | None
    sync_read: bool | str
    baudrate: int
    timeout_s: float
    period_s: float
    torque_off_at_exit: bool
    torque_retries: int = 3
    probe_every: int = 10  # per-servo reads: cycles before a servo that timed out is asked again
    verify_every: int = 10  # cycles between two read-backs of every servo's torque state


def raw_from_user(spec, user_deg: float) -> float:
    d = 1.0 if spec.orientation == "direct" else -1.0
    return d * (user_deg + spec.offset_deg)


def user_from_raw(spec, raw_deg: float) -> float:
    d = 1.0 if spec.orientation == "direct" else -1.0
    return d * raw_deg - spec.offset_deg


__all__ = ["STATS", "DriverSettings", "Layout", "raw_from_user", "user_from_raw"]
