"""A Dynamixel protocol-1 bus emulator, so the hardware path runs through pypot's real serial
code in the tests without a robot.

The bus lives in its own process (``multiprocessing``, spawn) behind a pseudo-terminal: pypot
opens the pty's slave side as it would open ``/dev/ttyUSB0``, and the emulator reads the master
side. Its own process matters: pypot flushes the port before every packet, and on a pty that
discards whatever the reader has not taken yet. A reader sharing pypot's interpreter (and its
GIL) would be starved exactly then. Here the emulator sits blocked in ``read`` on its own CPU
time, takes each packet as soon as the kernel delivers it, and answers only once a whole,
checksummed instruction packet has been read. A packet that was never read, or only partly, gets
no answer. The reader then sees a timeout, as it would on a real bus.

What is emulated:

- the control tables of the MX-28, MX-64 and AX-12 at the addresses pypot reads and writes
  (model number, id, return delay, angle limits, torque enable, PID / compliance, goal, moving
  speed, torque limit, present position / speed / load, voltage, temperature, current);
- tick resolution: 4096 ticks over 360° (MX), 1024 over 300° (AX-12);
- a first-order motor model: with torque on, the position approaches the goal (clamped to the
  angle limits) with time constant ``tau_s``, no faster than the servo's no-load speed (or its
  ``moving_speed`` register when that is non-zero). With torque off the joint stays where it is;
- PING, READ_DATA, WRITE_DATA, SYNC_WRITE and, for a USB2AX-style adapter, SYNC_READ (one status
  packet from the adapter's id 0xFD, each missing servo's bytes filled with 0xFF). With
  ``sync_read=False`` the adapter is a plain USB2Dynamixel: SYNC_READ is a broadcast that no servo
  answers;
- faults: a whole-bus silence for a given time (no reply, no write taken), and silent servos
  that neither answer nor take writes.

The numbers come from the Dynamixel e-manuals (MX-28, MX-64, AX-12 control tables). No pypot
code is used here: the emulator is the other end of the wire.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import pty
import select
import time
import tty
from dataclasses import dataclass, field

PING, READ_DATA, WRITE_DATA, SYNC_WRITE, SYNC_READ = 0x01, 0x02, 0x03, 0x83, 0x84
BROADCAST = 0xFE
ADAPTER_ID = 0xFD  # the id a USB2AX answers SYNC_READ from


@dataclass(frozen=True)
class Model:
    """What differs between the emulated servo models."""

    number: int  # model number register (address 0)
    ticks: int  # position resolution over ``range_deg``
    range_deg: float
    rpm_per_unit: float  # moving / present speed unit
    no_load_rpm: float
    table_size: int
    pid: bool  # MX: D, I, P gains at 26..28; AX: compliance margins / slopes there
    current: bool  # MX-64: present current at 68


MODELS = {
    "MX-28": Model(29, 4096, 360.0, 0.114, 55.0, 74, True, False),
    "MX-64": Model(310, 4096, 360.0, 0.114, 63.0, 74, True, True),
    "AX-12": Model(12, 1024, 300.0, 0.111, 59.0, 50, False, False),
}

# Addresses (protocol 1; the same for the three models up to 49).
MODEL_NUMBER, FIRMWARE, ID, BAUD, RETURN_DELAY = 0, 2, 3, 4, 5
CW_LIMIT, CCW_LIMIT, STATUS_RETURN = 6, 8, 16
TORQUE_ENABLE, LED, GOAL, MOVING_SPEED, TORQUE_LIMIT = 24, 25, 30, 32, 34
PRESENT_POSITION, PRESENT_SPEED, PRESENT_LOAD, VOLTAGE, TEMPERATURE, MOVING = 36, 38, 40, 42, 43, 46
CURRENT = 68
# Registers the servo computes; a write to them is ignored, as by a real servo.
READ_ONLY = set(range(0, 3)) | set(range(36, 47)) | {68, 69}


def checksum(body: bytes | bytearray) -> int:
    return (~sum(body)) & 0xFF


def packet(dxl_id: int, code: int, params: bytes | bytearray = b"") -> bytes:
    """An instruction (``code`` = instruction) or status (``code`` = error byte) packet."""
    body = bytes([dxl_id, len(params) + 2, code]) + bytes(params)
    return b"\xff\xff" + body + bytes([checksum(body)])


def ticks_from_deg(model: Model, deg: float) -> int:
    """Raw motor degrees (0 at the centre of the range) to ticks."""
    t = round((model.ticks - 1) * (model.range_deg / 2 + deg) / model.range_deg)
    return min(max(int(t), 0), model.ticks - 1)


def deg_from_ticks(model: Model, ticks: float) -> float:
    return model.range_deg * ticks / (model.ticks - 1) - model.range_deg / 2


class Servo:
    """One servo: its control table and a first-order motor model, advanced on the wall clock."""

    def __init__(self, dxl_id: int, model: str, position_deg: float = 0.0,
                 angle_limit_deg: tuple[float, float] | None = None, tau_s: float = 0.03,
                 now: float | None = None) -> None:
        self.model = MODELS[model]
        self.name = model
        m = self.model
        self.table = bytearray(m.table_size)
        self.set_word(MODEL_NUMBER, m.number)
        self.table[FIRMWARE] = 36
        self.table[ID] = dxl_id
        self.table[BAUD] = 1  # 1 Mbaud
        self.table[RETURN_DELAY] = 0
        lo, hi = (0, m.ticks - 1) if angle_limit_deg is None else (ticks_from_deg(m, angle_limit_deg[0]),
                                                                   ticks_from_deg(m, angle_limit_deg[1]))
        self.set_word(CW_LIMIT, lo)
        self.set_word(CCW_LIMIT, hi)
        self.table[11] = 80  # highest temperature limit (°C)
        self.table[12], self.table[13] = 60, 160  # voltage limits (0.1 V)
        self.set_word(14, 1023)  # max torque
        self.table[STATUS_RETURN] = 2
        self.table[17] = self.table[18] = 36
        if m.pid:
            self.table[26], self.table[27], self.table[28] = 0, 0, 32
        else:
            self.table[26], self.table[27], self.table[28], self.table[29] = 1, 1, 32, 32
            self.set_word(48, 32)  # punch
        self.set_word(TORQUE_LIMIT, 1023)
        self.table[VOLTAGE] = 120
        self.table[TEMPERATURE] = 35
        self.tau_s = tau_s
        self.x = float(ticks_from_deg(m, position_deg))  # continuous position (ticks)
        self.v = 0.0  # ticks / s
        self.t = time.monotonic() if now is None else now
        self.set_word(GOAL, int(round(self.x)))  # at power-up the goal is the present position
        self.refresh()

    @property
    def id(self) -> int:
        return self.table[ID]

    def word(self, addr: int) -> int:
        return self.table[addr] | (self.table[addr + 1] << 8)

    def set_word(self, addr: int, value: int) -> None:
        self.table[addr], self.table[addr + 1] = value & 0xFF, (value >> 8) & 0xFF

    def max_speed_ticks(self) -> float:
        m = self.model
        unit = self.word(MOVING_SPEED) & 0x3FF
        rpm = unit * m.rpm_per_unit if unit else m.no_load_rpm
        return min(rpm, m.no_load_rpm) * 6.0 * (m.ticks - 1) / m.range_deg

    def advance(self, now: float) -> None:
        """Move the model to wall time ``now`` and refresh the present-value registers."""
        dt = now - self.t
        self.t = now
        if dt <= 0.0:
            return
        if self.table[TORQUE_ENABLE]:
            lo, hi = self.word(CW_LIMIT), self.word(CCW_LIMIT)
            goal = min(max(self.word(GOAL), lo), hi) if hi > lo else self.word(GOAL)
            step = (goal - self.x) * (1.0 - math.exp(-dt / self.tau_s))
            cap = self.max_speed_ticks() * dt
            step = min(max(step, -cap), cap)
            self.x += step
            self.v = step / dt
        else:
            self.v = 0.0
        self.refresh()

    def refresh(self) -> None:
        m = self.model
        self.set_word(PRESENT_POSITION, min(max(int(round(self.x)), 0), m.ticks - 1))
        units = min(int(round(abs(self.v) * m.range_deg / (m.ticks - 1) / 6.0 / m.rpm_per_unit)), 1023)
        self.set_word(PRESENT_SPEED, units | (1024 if self.v < 0 else 0))
        self.set_word(PRESENT_LOAD, 0)
        self.table[MOVING] = int(abs(self.word(GOAL) - self.x) > 1.0 and bool(self.table[TORQUE_ENABLE]))
        if m.current:
            self.set_word(CURRENT, 2048)  # zero current

    def read(self, addr: int, length: int) -> bytes | None:
        if addr + length > len(self.table):
            return None
        return bytes(self.table[addr:addr + length])

    def write(self, addr: int, data: bytes) -> bool:
        if addr + len(data) > len(self.table):
            return False
        for i, b in enumerate(data):
            if addr + i not in READ_ONLY:
                self.table[addr + i] = b
        self.refresh()
        return True

    def position_deg(self) -> float:
        return deg_from_ticks(self.model, self.word(PRESENT_POSITION))

    def goal_deg(self) -> float:
        return deg_from_ticks(self.model, self.word(GOAL))


@dataclass
class Stats:
    """What the bus saw: packets by instruction, replies, garbage, and when goals were written."""

    packets: dict[int, int] = field(default_factory=dict)
    replies: int = 0
    garbage_bytes: int = 0
    bad_checksums: int = 0
    unanswered: int = 0  # packets that got no reply because of a fault
    goal_writes: list[float] = field(default_factory=list)  # wall times of SYNC_WRITEs to GOAL
    position_reads: list[float] = field(default_factory=list)  # wall times of READ_DATAs of one servo's present position


class Bus:
    """The servos behind one adapter; :meth:`handle` answers one instruction packet."""

    def __init__(self, servos: list[Servo], sync_read: bool = True) -> None:
        self.servos = {s.id: s for s in servos}
        self.sync_read = sync_read
        self.silent: set[int] = set()
        self.silent_until = 0.0
        self.stats = Stats()

    def reachable(self, dxl_id: int, now: float) -> bool:
        return dxl_id in self.servos and dxl_id not in self.silent and now >= self.silent_until

    def handle(self, dxl_id: int, instruction: int, params: bytes, now: float) -> bytes | None:
        """The status packet to send back (``None``: no reply)."""
        st = self.stats
        st.packets[instruction] = st.packets.get(instruction, 0) + 1
        for s in self.servos.values():
            s.advance(now)
        if now < self.silent_until:
            st.unanswered += 1
            return None
        if dxl_id == BROADCAST:
            return self.broadcast(instruction, params, now)
        if dxl_id not in self.servos:
            return None
        if not self.reachable(dxl_id, now):
            st.unanswered += 1
            return None
        servo = self.servos[dxl_id]
        if instruction == PING:
            return packet(dxl_id, 0)
        if instruction == READ_DATA and len(params) == 2:
            if params[0] == PRESENT_POSITION:
                st.position_reads.append(now)
            data = servo.read(params[0], params[1])
            return packet(dxl_id, 0x08) if data is None else packet(dxl_id, 0, data)
        if instruction == WRITE_DATA and len(params) >= 2:
            ok = servo.write(params[0], params[1:])
            return packet(dxl_id, 0 if ok else 0x08)
        return packet(dxl_id, 0x40)  # instruction error

    def broadcast(self, instruction: int, params: bytes, now: float) -> bytes | None:
        if instruction == SYNC_WRITE and len(params) >= 2:
            addr, length = params[0], params[1]
            chunk = length + 1
            body = params[2:]
            if addr == GOAL:
                self.stats.goal_writes.append(now)
            for k in range(0, len(body) - chunk + 1, chunk):
                dxl_id = body[k]
                if self.reachable(dxl_id, now):
                    self.servos[dxl_id].write(addr, body[k + 1:k + chunk])
            return None
        if instruction == SYNC_READ and self.sync_read and len(params) >= 2:
            addr, length = params[0], params[1]
            data = bytearray()
            for dxl_id in params[2:]:
                got = self.servos[dxl_id].read(addr, length) if self.reachable(dxl_id, now) else None
                data += got if got is not None else b"\xff" * length
            return packet(ADAPTER_ID, 0, data)
        self.stats.unanswered += instruction == SYNC_READ
        return None


class PacketReader:
    """Splits the byte stream into instruction packets; bytes before a header, or a packet with a
    bad checksum, are dropped (and counted)."""

    def __init__(self, stats: Stats) -> None:
        self.buf = bytearray()
        self.stats = stats

    def feed(self, data: bytes) -> list[tuple[int, int, bytes]]:
        self.buf += data
        out = []
        while True:
            start = self.buf.find(b"\xff\xff")
            if start < 0:
                keep = 1 if self.buf.endswith(b"\xff") else 0
                self.stats.garbage_bytes += len(self.buf) - keep
                del self.buf[:len(self.buf) - keep]
                return out
            # A third 0xFF is the start of the id-less header: skip to the last 0xFF pair.
            while start + 2 < len(self.buf) and self.buf[start + 2] == 0xFF:
                start += 1
            self.stats.garbage_bytes += start
            del self.buf[:start]
            if len(self.buf) < 4:
                return out
            length = self.buf[3]
            if len(self.buf) < 4 + length:
                return out
            body = bytes(self.buf[2:3 + length])
            chk = self.buf[3 + length]
            del self.buf[:4 + length]
            if length < 2 or checksum(body) != chk:
                self.stats.bad_checksums += 1
                continue
            out.append((body[0], body[2], body[3:]))


def serve(conn, servo_specs: list[dict], sync_read: bool, latency_s: float) -> None:
    """The emulator process: open a pty, report its slave path, then answer packets on the master
    and control requests on ``conn`` until told to stop (or the parent goes away)."""
    try:
        os.nice(-10)  # a servo answers at once; where the OS allows it, so does the emulator
    except OSError:
        pass
    master, slave = pty.openpty()
    tty.setraw(slave)
    # Keeping the slave open here means the master never reads EIO between two openings by pypot.
    now = time.monotonic()
    bus = Bus([Servo(now=now, **spec) for spec in servo_specs], sync_read=sync_read)
    reader = PacketReader(bus.stats)
    conn.send(("ready", os.ttyname(slave)))
    try:
        while True:
            ready, _, _ = select.select([master, conn], [], [])
            if master in ready:
                for dxl_id, instruction, params in reader.feed(os.read(master, 4096)):
                    reply = bus.handle(dxl_id, instruction, params, time.monotonic())
                    if reply is not None:
                        if latency_s:
                            time.sleep(latency_s)  # models the adapter's USB latency, on purpose
                        os.write(master, reply)
                        bus.stats.replies += 1
            if conn in ready:
                try:
                    cmd, args = conn.recv()
                except EOFError:
                    return
                if cmd == "stop":
                    conn.send(("ok", None))
                    return
                conn.send(("ok", control(bus, cmd, args)))
    finally:
        os.close(master)
        os.close(slave)


def control(bus: Bus, cmd: str, args: tuple):
    now = time.monotonic()
    for s in bus.servos.values():
        s.advance(now)
    if cmd == "silence":
        bus.silent_until = now + args[0]
        return bus.silent_until
    if cmd == "silent":
        bus.silent = set(args[0])
        return sorted(bus.silent)
    if cmd == "snapshot":
        return {i: {"position_deg": s.position_deg(), "goal_deg": s.goal_deg(), "torque": bool(s.table[TORQUE_ENABLE]),
                    "cw_limit_deg": deg_from_ticks(s.model, s.word(CW_LIMIT)),
                    "ccw_limit_deg": deg_from_ticks(s.model, s.word(CCW_LIMIT)),
                    "return_delay": s.table[RETURN_DELAY], "model": s.name}
                for i, s in bus.servos.items()}
    if cmd == "stats":
        return bus.stats
    if cmd == "set":
        dxl_id, addr, data = args
        bus.servos[dxl_id].write(addr, bytes(data))
        return None
    raise ValueError(f"unknown emulator command {cmd!r}")


class Emulator:
    """Handle on an emulator process: ``port`` is the device to give pypot.

    ``servos``: dicts with ``dxl_id``, ``model`` ('MX-28', 'MX-64', 'AX-12'), ``position_deg``
    (raw motor degrees), optional ``angle_limit_deg`` and ``tau_s``.
    """

    def __init__(self, servos: list[dict], sync_read: bool = True, latency_s: float = 0.0) -> None:
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=serve, args=(child, servos, sync_read, latency_s), daemon=True,
                                   name="dynamixel-emulator")
        self.process.start()
        child.close()
        if not self.conn.poll(60.0):
            self.process.kill()
            raise RuntimeError("the Dynamixel emulator did not start")
        _, self.port = self.conn.recv()

    def request(self, cmd: str, *args):
        self.conn.send((cmd, args))
        status, value = self.conn.recv()
        return value

    def silence(self, seconds: float) -> None:
        """No servo answers or takes a write for ``seconds`` from now."""
        self.request("silence", seconds)

    def set_silent(self, ids) -> None:
        """These servos stop answering and taking writes (an empty list brings them back)."""
        self.request("silent", list(ids))

    def snapshot(self) -> dict[int, dict]:
        return self.request("snapshot")

    def stats(self) -> Stats:
        return self.request("stats")

    def close(self) -> None:
        if self.process.is_alive():
            try:
                self.request("stop")
            except (EOFError, OSError, BrokenPipeError):
                pass
            self.process.join(5.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(5.0)
        self.conn.close()

    def __enter__(self) -> Emulator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def poppy_servos(q_model: dict[str, float] | None = None, user_deg: dict[str, float] | None = None,
                 **kw) -> list[dict]:
    """The 15 upper-body servos of Poppy (ids, models and angle limits of
    ``vfi_drake.robot.hardware.motors``), resting at model positions ``q_model`` (rad; default:
    every joint at model 0, the URDF T-pose) or at pypot user degrees ``user_deg``."""
    from vfi_drake.robot.hardware.motors import POPPY_UPPER_BODY_MOTORS  # noqa: PLC0415 (the child never needs it)
    from vfi_drake.robot.mapping import pypot_from_urdf  # noqa: PLC0415

    out = []
    for name, spec in POPPY_UPPER_BODY_MOTORS.items():
        user = (user_deg or {}).get(name, pypot_from_urdf(name, (q_model or {}).get(name, 0.0)))
        raw = (user + spec.offset_deg) * (1 if spec.orientation == "direct" else -1)
        out.append({"dxl_id": spec.dxl_id, "model": spec.model, "position_deg": raw,
                    "angle_limit_deg": spec.angle_limit_deg, **kw})
    return out
