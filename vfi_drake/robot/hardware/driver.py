"""The Dynamixel bus in its own process: it owns the serial port and runs the sync loop.

:class:`~vfi_drake.robot.hardware.process_bus.ProcessBus` starts :func:`driver_main` with
``multiprocessing`` (spawn). Nothing else runs in this process, so a slow Drake step, the
garbage collector or the GIL in the control process can never delay a bus transfer past
pyserial's write timeout.

The transfers are pypot's (``pypot.dynamixel.DxlIO``: packets, the flush before each one,
timeouts, SYNC_READ and SYNC_WRITE). The loop around them is this module's own, and pypot's sync
threads are not used, for three reasons:

- a servo that does not answer must cost only its own reading. pypot's loop drops the whole
  cycle, so one silent servo freezes all fifteen;
- an error must never end the loop (in pypot's threads, "instruction packet not entirely sent"
  kills the thread);
- every servo's reading carries the time it was read, so the control process knows how old each
  joint's position is.

Each cycle, once per ``period_s``:

1. Read present position and speed, with one SYNC_READ (USB2AX), or one READ_DATA per servo.
   In per-servo mode a servo that timed out is only retried every ``probe_every`` cycles, so it
   does not cost a timeout in every cycle.
2. Apply a torque request when one is pending. Torque is written, read back, and written again
   (up to ``torque_retries`` times) to the servos that did not read back as requested, because a
   SYNC_WRITE is never answered and may be lost. Every ``verify_every`` cycles the torque state
   is read back again and rewritten where it differs from the last request.
3. Write the goals (one SYNC_WRITE) of the servos whose torque is on, last: pypot flushes the
   port before every transfer, so the next one comes only after the period's wait (at least
   ``SETTLE_S`` after a late cycle) and does not discard it.

Exchange with the control process, through shared arrays (see :class:`Layout`): per servo, the
position and speed in pypot user degrees, the time of the reading and the torque state read back;
and the goals and the torque request. Closing goes through the pipe: hold the present pose, turn
torque off with read-back retries, reply with what was confirmed, and exit. When the control
process disappears (the pipe closes, or it is killed), the driver does the same on its own.
Ctrl-C reaches the whole process group; the driver ignores SIGINT and waits for the control
process to close it. Where the OS allows it, the driver raises its own priority (:data:`NICE`).
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import time

import numpy as np

from vfi_drake.robot.hardware.exchange import STATS, DriverSettings, Layout, raw_from_user, user_from_raw
from vfi_drake.robot.hardware.motors import POPPY_UPPER_BODY_MOTORS

logger = logging.getLogger(__name__)

#: Pause after an unanswered SYNC_WRITE that the next transfer must not flush away (s).
SETTLE_S = 0.002

#: Niceness the driver asks for (it is mostly asleep; when it wakes, it should run at once).
NICE = -10

class DxlLink:
    """pypot's ``DxlIO`` on the Poppy bus: opened, checked and set up for the sync loop."""

    def __init__(self, settings: DriverSettings) -> None:
        import pypot.dynamixel  # noqa: PLC0415 (optional dependency, GPL-3.0: used, never copied)
        from pypot.dynamixel.io.abstract_io import DxlCommunicationError, DxlError, DxlTimeoutError  # noqa: PLC0415

        self.dxl = pypot.dynamixel
        self.DxlError, self.DxlTimeout, self.DxlComm = DxlError, DxlTimeoutError, DxlCommunicationError
        self.s = settings
        self.specs = [POPPY_UPPER_BODY_MOTORS[nm] for nm in settings.joint_names]
        self.ids = [sp.dxl_id for sp in self.specs]
        self.name_of = {sp.dxl_id: nm for nm, sp in zip(settings.joint_names, self.specs)}
        self.eeprom_changes: list[str] = []
        t0 = time.monotonic()
        port = settings.port
        if port is None:
            try:
                port = self.dxl.find_port(self.ids, strict=True)
            except (IndexError, ValueError) as e:
                raise ConnectionError(f"no serial port has all 15 Poppy servos ({e}); set hardware.serial_port") from e
        self.port = port
        self.sync_read = settings.sync_read is not False
        self.io = self.open(self.sync_read)
        try:
            self.check_servos()
            if self.sync_read and not self.sync_read_works():
                if settings.sync_read is True:
                    raise ConnectionError(
                        f"the adapter on {port} does not answer SYNC_READ (a USB2Dynamixel or another plain adapter "
                        f"has none; a USB2AX has it): set hardware.sync_read: false (one read per servo) or 'auto'")
                logger.warning("the adapter on %s does not answer SYNC_READ: reading each servo in turn", port)
                self.io.close()
                self.sync_read = False
                self.io = self.open(False)
            self.check_eeprom()
        except BaseException:
            self.io.close()
            raise
        self.connect_s = time.monotonic() - t0

    def open(self, sync_read: bool):
        try:
            return self.dxl.DxlIO(self.port, baudrate=self.s.baudrate, timeout=self.s.timeout_s,
                                  use_sync_read=sync_read, error_handler_cls=None)
        except Exception as e:  # noqa: BLE001 - the message must say which port
            raise ConnectionError(f"cannot open the serial port {self.port}: {e}") from e

    def label(self, dxl_id: int) -> str:
        return f"{self.name_of[dxl_id]} (id {dxl_id})"

    def retry(self, fn, ids: list[int], tries: int = 3):
        """``fn(ids)``, one value per id, tried again on a bus error or a short answer: one lost
        or late packet must not fail the connection. (A reply that comes after pypot's timeout
        is read as the answer to the next request, which then has the wrong length.)"""
        for k in range(tries):
            try:
                values = fn(ids)
                if len(values) == len(ids):
                    return values
            except (self.DxlError, ValueError, IndexError, TypeError, KeyError):
                if k == tries - 1:
                    raise
        raise ConnectionError(f"no valid answer from {', '.join(self.label(i) for i in ids)} on {self.port}")

    def check_servos(self) -> None:
        found: set[int] = set()
        for _ in range(3):  # a servo that misses one ping is asked again
            try:
                found |= set(self.io.scan([i for i in self.ids if i not in found]))
            except self.DxlError:  # a garbled answer to a ping: ask again
                pass
            if len(found) == len(self.ids):
                break
        missing = [self.label(i) for i in self.ids if i not in found]
        if missing:
            raise ConnectionError(f"servos {', '.join(missing)} did not answer a ping on {self.port}")
        # One servo at a time: with a single id pypot sends READ_DATA, which every adapter has.
        models = {i: self.retry(self.io.get_model, [i])[0] for i in self.ids}
        wrong = [f"{self.label(i)} is a {models[i]}, expected {sp.model}" for i, sp in zip(self.ids, self.specs)
                 if models[i] != sp.model]
        if wrong:
            raise ConnectionError("wrong servo models on the bus: " + "; ".join(wrong))

    def sync_read_works(self, tries: int = 3) -> bool:
        for _ in range(tries):
            try:
                if len(self.io.get_present_position(self.ids)) == len(self.ids):
                    return True
            except self.DxlError:
                pass  # a garbled or missing answer: the next try decides
        return False

    def check_eeprom(self) -> None:
        """Angle limits (raw degrees) as the motor table says, return delay 0; each write is read
        back, because a SYNC_WRITE gets no answer."""
        for i, sp in zip(self.ids, self.specs):
            for _ in range(3):
                (lo, hi) = self.retry(self.io.get_angle_limit, [i])[0]
                delay = self.retry(self.io.get_return_delay_time, [i])[0]
                bad_limits = max(abs(lo - sp.angle_limit_deg[0]), abs(hi - sp.angle_limit_deg[1])) > 1.0
                if not bad_limits and delay == 0:
                    break
                if bad_limits:
                    self.eeprom_changes.append(f"{self.label(i)}: angle limits {lo:g}, {hi:g} -> {sp.angle_limit_deg}")
                    self.io.set_angle_limit({i: sp.angle_limit_deg})
                if delay != 0:
                    self.eeprom_changes.append(f"{self.label(i)}: return delay {delay} -> 0")
                    self.io.set_return_delay_time({i: 0})
                time.sleep(0.01)  # EEPROM writes take a few ms on the servo
            else:
                raise ConnectionError(f"{self.label(i)}: its EEPROM angle limits / return delay could not be set")
        for change in self.eeprom_changes:
            logger.warning("EEPROM %s", change)

    def close(self) -> None:
        try:
            self.io.close()
        except Exception as e:  # noqa: BLE001
            logger.warning("closing %s failed: %s", self.port, e)


class SyncLoop:
    """The cycle of the module docstring, on a :class:`DxlLink`, publishing to shared arrays."""

    def __init__(self, link: DxlLink, readings, commands, settings: DriverSettings, conn) -> None:
        self.link, self.readings, self.commands, self.s, self.conn = link, readings, commands, settings, conn
        n = len(link.ids)
        self.layout = Layout(n)
        self.pos = np.full(n, np.nan)
        self.speed = np.full(n, np.nan)
        self.stamp = np.full(n, -np.inf)
        self.torque = np.full(n, np.nan)  # as read back
        self.torque_cmd = np.zeros(n, dtype=bool)  # what was last written
        self.goal = np.full(n, np.nan)
        self.torque_seq = 0.0
        self.skip = np.zeros(n, dtype=int)  # per-servo mode: cycles to wait before the next retry
        self.counts = dict.fromkeys(STATS, 0.0)
        self.counts["sync_read"] = float(link.sync_read)
        self.parent = os.getppid()
        self.stop = False

    # ------------------------------------------------------------------ bus transfers

    def read_state(self) -> None:
        link, ids = self.link, self.link.ids
        now_ids = list(range(len(ids)))
        if link.sync_read:
            got = self.sync_read_positions(now_ids)
        else:
            got = {}
            for k in now_ids:
                if self.skip[k] > 0:
                    self.skip[k] -= 1
                    continue
                try:
                    vals = link.io.get_present_position_speed_load([ids[k]])
                    if len(vals) == 1:
                        got[k] = vals[0]
                        continue
                    self.counts["comm_errors"] += 1
                except link.DxlTimeout:
                    self.counts["timeouts"] += 1
                    self.skip[k] = self.s.probe_every
                except (link.DxlError, OSError, ValueError):
                    self.counts["comm_errors"] += 1
        now = time.monotonic()
        for k, (p, v, _load) in got.items():
            sp = link.specs[k]
            self.pos[k] = user_from_raw(sp, p)
            self.speed[k] = (1.0 if sp.orientation == "direct" else -1.0) * v
            self.stamp[k] = now

    def sync_read_positions(self, ks: list[int]) -> dict:
        link = self.link
        for _ in range(2):  # a second SYNC_READ without the servos the first one named as lost
            ids = [link.ids[k] for k in ks]
            try:
                vals = link.io.get_present_position_speed_load(ids)
                if len(vals) == len(ids):
                    return dict(zip(ks, vals))
                self.counts["comm_errors"] += 1
                return {}
            except link.DxlTimeout as e:
                self.counts["timeouts"] += 1
                lost = set(e.ids) if isinstance(e.ids, list) else set(ids)
                ks = [k for k in ks if link.ids[k] not in lost]
                if not ks or len(lost) == len(ids):
                    return {}
            except (link.DxlError, OSError, ValueError):
                self.counts["comm_errors"] += 1
                return {}
        return {}

    def write_goals(self) -> None:
        link = self.link
        ks = [k for k in range(len(link.ids)) if self.torque_cmd[k] and np.isfinite(self.goal[k])]
        if not ks:
            return
        try:
            link.io.set_goal_position({link.ids[k]: raw_from_user(link.specs[k], self.goal[k]) for k in ks})
        except (link.DxlError, OSError, ValueError):
            self.counts["write_errors"] += 1

    def read_torque(self, ks: list[int]) -> dict[int, bool]:
        link, out = self.link, {}
        if link.sync_read and len(ks) > 1:
            ids = [link.ids[k] for k in ks]
            try:
                return dict(zip(ks, link.io.is_torque_enabled(ids)))
            except (link.DxlError, OSError, ValueError):
                pass  # fall through: one servo at a time tells which one is missing
        for k in ks:
            try:
                out[k] = bool(link.io.is_torque_enabled([link.ids[k]])[0])
            except (link.DxlError, OSError, ValueError, IndexError):
                self.counts["timeouts"] += 1
        return out

    def write_torque(self, ks: list[int], on: bool) -> None:
        """One torque write to servos ``ks``; before torque on, the goal register is made the pose,
        since the servo moves to it as soon as torque is on."""
        link = self.link
        if on:
            for k in ks:
                if not np.isfinite(self.goal[k]):
                    self.goal[k] = self.pos[k]
            hold = [k for k in ks if np.isfinite(self.goal[k])]
            try:
                link.io.set_goal_position({link.ids[k]: raw_from_user(link.specs[k], self.goal[k]) for k in hold})
            except (link.DxlError, OSError, ValueError):
                self.counts["write_errors"] += 1
            time.sleep(SETTLE_S)
        try:
            (link.io.enable_torque if on else link.io.disable_torque)([link.ids[k] for k in ks])
        except (link.DxlError, OSError, ValueError):
            self.counts["write_errors"] += 1
        # pypot flushes the port before the next transfer; give the unanswered SYNC_WRITE time to
        # leave first (on a USB adapter it is gone within 0.1 ms, a pty can need longer).
        time.sleep(SETTLE_S)
        for k in ks:
            self.torque_cmd[k] = on

    def apply_torque(self, ks: list[int], on: bool, retries: int) -> list[int]:
        """Write torque ``on`` to servos ``ks`` until each reads back so; return those that never did."""
        pending = list(ks)
        for _ in range(retries):
            if not pending:
                break
            self.write_torque(pending, on)
            state = self.read_torque(pending)
            for k in pending:
                self.torque[k] = float(state[k]) if k in state else np.nan
            pending = [k for k in pending if state.get(k) is not on]
        return pending

    def reconcile_torque(self) -> None:
        """Read the torque state back (all servos every ``verify_every`` cycles with SYNC_READ, one
        servo per cycle without) and write it again where it is not what was asked: a lost
        SYNC_WRITE is put right within a fraction of a second."""
        link, n = self.link, self.layout.n
        c = int(self.counts["cycles"])
        if link.sync_read:
            if c % self.s.verify_every:
                return
            ks = list(range(n))
            try:
                state = dict(zip(ks, link.io.is_torque_enabled([link.ids[k] for k in ks])))
            except (link.DxlError, OSError, ValueError):
                return  # a silent servo: the per-cycle read already marks it stale
        else:
            k = c % n
            if self.skip[k] > 0:
                return
            state = self.read_torque([k])
        for k, v in state.items():
            self.torque[k] = float(v)
        wrong = [k for k, v in state.items() if bool(v) != bool(self.torque_cmd[k])]
        for on in (True, False):
            ks = [k for k in wrong if bool(self.torque_cmd[k]) is on]
            if ks:
                self.write_torque(ks, on)
                self.counts["torque_fixes"] += len(ks)

    # ------------------------------------------------------------------ shared arrays

    def take_commands(self) -> None:
        lay = self.layout
        with self.commands.get_lock():
            c = np.frombuffer(self.commands.get_obj(), dtype=float).copy()
        goal = c[lay.block(0)]
        self.goal = np.where(np.isfinite(goal), goal, self.goal)
        seq = c[2 * lay.n + 1]
        if seq != self.torque_seq:
            req = c[lay.block(1)]
            for on in (False, True):
                ks = [k for k in range(lay.n) if np.isfinite(req[k]) and bool(req[k]) is on]
                if ks:
                    self.apply_torque(ks, on, self.s.torque_retries)
            self.torque_seq = seq
            self.counts["torque_ack"] = seq

    def publish(self) -> None:
        lay = self.layout
        with self.readings.get_lock():
            r = np.frombuffer(self.readings.get_obj(), dtype=float)
            r[lay.block(0)] = self.pos
            r[lay.block(1)] = self.speed
            r[lay.block(2)] = self.stamp
            r[lay.block(3)] = self.torque
            for name, v in self.counts.items():
                r[lay.stat(name)] = v

    # ------------------------------------------------------------------ loop

    def cycle(self) -> None:
        t0 = time.monotonic()
        self.read_state()
        self.take_commands()
        # The torque read-back before the goals: a transfer right after the unanswered goal
        # SYNC_WRITE would discard it (pypot flushes the port before every transfer).
        self.reconcile_torque()
        self.write_goals()
        self.counts["cycles"] += 1
        self.counts["last_cycle"] = time.monotonic()
        self.counts["cycle_ms_max"] = max(self.counts["cycle_ms_max"], 1e3 * (self.counts["last_cycle"] - t0))
        self.publish()

    def run(self) -> None:
        next_t = time.monotonic()
        while not self.stop:
            self.cycle()
            next_t += self.s.period_s
            now = time.monotonic()
            if now > next_t:  # late: start the next cycle now rather than in a burst of catch-ups
                self.counts["overruns"] += 1
                # ... but not before the cycle's unanswered goal SYNC_WRITE has left: pypot flushes
                # the port before every transfer, which would discard it.
                next_t = now + SETTLE_S
            self.serve_until(next_t)

    def serve_until(self, deadline: float) -> None:
        while not self.stop:
            wait = deadline - time.monotonic()
            if os.getppid() != self.parent:
                self.finish(hold=True, torque_off=self.s.torque_off_at_exit, retries=self.s.torque_retries)
                return
            if wait <= 0:
                return
            try:
                if not self.conn.poll(wait):
                    return
                msg = self.conn.recv()
            except (EOFError, OSError):
                self.finish(hold=True, torque_off=self.s.torque_off_at_exit, retries=self.s.torque_retries)
                return
            if msg[0] == "close":
                report = self.finish(*msg[1:])
                try:
                    self.conn.send(("closed", report))
                except (OSError, BrokenPipeError):
                    pass  # the control process is gone: nobody is left to tell

    def finish(self, hold: bool, torque_off: bool, retries: int) -> dict:
        """Hold the present pose, then release torque with read-back retries; stop the loop."""
        t0 = time.monotonic()
        self.stop = True
        self.read_state()
        if hold:
            self.goal = np.where(np.isfinite(self.pos), self.pos, self.goal)
            for _ in range(2):  # twice: a SYNC_WRITE gets no answer and can be lost
                self.write_goals()
                time.sleep(self.s.period_s)
        failed: list[int] = []
        ks = list(range(self.layout.n))
        if torque_off:
            failed = self.apply_torque(ks, False, retries)
        self.publish()
        names = self.s.joint_names
        return {"torque_on": not torque_off, "confirmed": [names[k] for k in ks if k not in failed] if torque_off else [],
                "unconfirmed": [names[k] for k in failed], "attempts": retries, "duration_s": time.monotonic() - t0,
                "write_errors": int(self.counts["write_errors"]), "timeouts": int(self.counts["timeouts"])}


def driver_main(conn, readings, commands, settings: DriverSettings) -> None:
    """Entry point of the driver process (see the module docstring)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # multiprocessing terminates a daemon child with SIGTERM when the control process exits:
    # turn that into a normal exit so the servos are still released below.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    try:
        # A larger share of the CPU when the loop wakes, where the OS allows it (root, or
        # CAP_SYS_NICE); an ordinary user keeps the normal priority.
        os.nice(NICE)
    except OSError:
        pass  # not allowed here: the normal priority it is
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(levelname)s vfi-drake bus driver: %(message)s"))
    logging.getLogger().addHandler(handler)
    logging.getLogger().setLevel(logging.WARNING)
    try:
        link = DxlLink(settings)
    except BaseException as e:  # noqa: BLE001 - reported to the control process, which raises it
        conn.send(("error", f"{type(e).__name__}: {e}"))
        return
    loop = SyncLoop(link, readings, commands, settings, conn)
    try:
        # Start from the torque state the servos are in (a previous run may have left it on).
        state = loop.read_torque(list(range(len(link.ids))))
        for k, v in state.items():
            loop.torque[k], loop.torque_cmd[k] = float(v), bool(v)
        loop.cycle()
        conn.send(("ready", {"port": link.port, "sync_read": link.sync_read, "connect_s": link.connect_s,
                             "eeprom_changes": link.eeprom_changes}))
        loop.run()
    finally:
        if not loop.stop:
            loop.finish(hold=True, torque_off=settings.torque_off_at_exit, retries=settings.torque_retries)
        link.close()


__all__ = ["DxlLink", "SyncLoop", "driver_main"]
