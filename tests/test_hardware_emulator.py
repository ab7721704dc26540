"""The Dynamixel protocol-1 bus emulator of tests/dynamixel_emulator.py: its packets, control
tables and motor model (no serial port), and then the emulator process behind a pty, driven
by pypot's real ``DxlIO``."""

from __future__ import annotations

import time

import pytest

from dynamixel_emulator import (
    CW_LIMIT,
    GOAL,
    MOVING_SPEED,
    PRESENT_POSITION,
    SYNC_READ,
    SYNC_WRITE,
    TORQUE_ENABLE,
    Bus,
    Emulator,
    PacketReader,
    Servo,
    Stats,
    checksum,
    deg_from_ticks,
    packet,
    poppy_servos,
    MODELS,
)

POPPY_IDS = [31, 32, 33, 34, 35, 36, 37, 41, 42, 43, 44, 51, 52, 53, 54]


def status(data: bytes) -> tuple[int, int, bytes]:
    """(id, error, parameters) of one status packet, checksum verified."""
    assert data[:2] == b"\xff\xff" and checksum(data[2:-1]) == data[-1]
    return data[2], data[4], data[5:-1]


def test_packets_checksum_and_reader_splits_a_stream():
    # The Robotis e-manual's example: READ_DATA id 1, address 0x2B, 1 byte -> checksum 0xCC.
    assert packet(1, 0x02, bytes([0x2B, 0x01])) == bytes([0xFF, 0xFF, 0x01, 0x04, 0x02, 0x2B, 0x01, 0xCC])
    stats = Stats()
    reader = PacketReader(stats)
    a, b = packet(1, 0x01), packet(2, 0x02, bytes([36, 2]))
    bad = bytearray(packet(3, 0x01))
    bad[-1] ^= 1
    stream = b"\x00\x13" + a + bytes(bad) + b
    got = reader.feed(stream[:5]) + reader.feed(stream[5:12]) + reader.feed(stream[12:])
    assert got == [(1, 0x01, b""), (2, 0x02, bytes([36, 2]))]
    assert (stats.garbage_bytes, stats.bad_checksums) == (2, 1)
    assert reader.feed(b"\xff") == [] and reader.feed(b"\xff\x07\x02\x01") == []  # incomplete: waits


def test_servo_tick_resolution_first_order_model_limits_and_torque():
    mx = Servo(1, "MX-28", position_deg=0.0, tau_s=0.05, now=0.0)
    ax = Servo(2, "AX-12", position_deg=0.0, now=0.0)
    assert MODELS["MX-28"].ticks == 4096 and MODELS["AX-12"].ticks == 1024
    assert deg_from_ticks(mx.model, 1) - deg_from_ticks(mx.model, 0) == pytest.approx(360 / 4095)
    assert deg_from_ticks(ax.model, 1) - deg_from_ticks(ax.model, 0) == pytest.approx(300 / 1023)
    assert abs(mx.position_deg()) < 360 / 4095 and abs(ax.position_deg()) < 300 / 1023
    # Torque off: a new goal does not move the joint.
    x0 = mx.word(PRESENT_POSITION)
    mx.write(GOAL, (x0 + 100).to_bytes(2, "little"))
    mx.advance(1.0)
    assert mx.word(PRESENT_POSITION) == x0
    # Torque on: first order, 1 - e^-1 of a small step after one time constant.
    mx.write(TORQUE_ENABLE, b"\x01")
    mx.advance(1.05)
    assert mx.word(PRESENT_POSITION) - x0 == pytest.approx(100 * (1 - 1 / 2.718281828), abs=1)
    # A large step is limited by the no-load speed (55 rpm = 330 deg/s for the MX-28) ...
    mx.write(GOAL, (x0 + 1000).to_bytes(2, "little"))
    before = mx.x
    mx.advance(1.06)
    assert (mx.x - before) * 360 / 4095 == pytest.approx(330 * 0.01, rel=1e-6)
    # ... or by moving_speed when set (10 units of 0.114 rpm).
    mx.write(MOVING_SPEED, (10).to_bytes(2, "little"))
    before = mx.x
    mx.advance(1.07)
    assert (mx.x - before) * 360 / 4095 == pytest.approx(10 * 0.114 * 6 * 0.01, rel=1e-6)
    # The goal is clamped to the angle limits; present-value registers are read-only.
    lim = Servo(3, "MX-64", position_deg=0.0, angle_limit_deg=(-10.0, 10.0), tau_s=0.01, now=0.0)
    lim.write(TORQUE_ENABLE, b"\x01")
    lim.write(GOAL, (4000).to_bytes(2, "little"))
    lim.advance(5.0)
    assert lim.word(PRESENT_POSITION) == lim.word(CW_LIMIT + 2)
    lim.write(PRESENT_POSITION, b"\x00\x00")
    assert lim.word(PRESENT_POSITION) == lim.word(CW_LIMIT + 2)


def test_bus_instructions_sync_read_adapters_and_faults():
    servos = [Servo(i, "MX-28", position_deg=0.0, now=0.0) for i in (41, 42)] + [Servo(36, "AX-12", now=0.0)]
    bus = Bus(servos, sync_read=True)
    assert status(bus.handle(41, 0x01, b"", 0.0)) == (41, 0, b"")
    assert status(bus.handle(36, 0x02, bytes([0, 2]), 0.0)) == (36, 0, bytes([12, 0]))  # model 12
    assert bus.handle(99, 0x01, b"", 0.0) is None  # nobody has id 99
    # SYNC_WRITE: goal + torque for two servos, no reply.
    assert bus.handle(0xFE, SYNC_WRITE, bytes([TORQUE_ENABLE, 1, 41, 1, 42, 1]), 0.0) is None
    assert bus.handle(0xFE, SYNC_WRITE, bytes([GOAL, 2, 41, 0x00, 0x09, 42, 0x00, 0x07]), 0.0) is None
    assert (bus.servos[41].word(GOAL), bus.servos[42].word(GOAL)) == (0x900, 0x700)
    assert bus.stats.goal_writes == [0.0]
    # SYNC_READ (USB2AX): one packet from the adapter; a silent servo's bytes are 0xFF.
    sid, err, data = status(bus.handle(0xFE, SYNC_READ, bytes([GOAL, 2, 41, 42]), 0.0))
    assert (sid, err, data) == (0xFD, 0, bytes([0x00, 0x09, 0x00, 0x07]))
    bus.silent = {42}
    assert status(bus.handle(0xFE, SYNC_READ, bytes([GOAL, 2, 41, 42]), 0.0))[2] == bytes([0x00, 0x09, 0xFF, 0xFF])
    assert bus.handle(42, 0x01, b"", 0.0) is None
    bus.handle(0xFE, SYNC_WRITE, bytes([GOAL, 2, 42, 0x00, 0x01]), 0.0)
    assert bus.servos[42].word(GOAL) == 0x700  # a silent servo takes no write either
    # A plain adapter (USB2Dynamixel) has no SYNC_READ: nobody answers.
    assert Bus(servos, sync_read=False).handle(0xFE, SYNC_READ, bytes([GOAL, 2, 41]), 0.0) is None
    # Bus silence: nothing answers, nothing is written, until it ends.
    bus.silent, bus.silent_until = set(), 1.0
    assert bus.handle(41, 0x01, b"", 0.5) is None
    assert status(bus.handle(41, 0x01, b"", 1.0))[0] == 41


@pytest.fixture(scope="module")
def dxl():
    pytest.importorskip("pypot.dynamixel", reason="pypot is not installed (pip install 'vfi-drake[poppy]')")
    import pypot.dynamixel

    return pypot.dynamixel


def wait_until(predicate, timeout_s: float = 60.0):
    """Poll until ``predicate()`` is truthy; the timeout only turns a hang into a failure, so it
    is far longer than any loaded machine needs."""
    deadline = time.monotonic() + timeout_s
    while not (value := predicate()):
        assert time.monotonic() < deadline, "condition not reached"
        time.sleep(0.005)
    return value


def test_pypot_dxlio_talks_to_the_emulated_poppy_bus(dxl):
    with Emulator(poppy_servos()) as emu:
        io = dxl.DxlIO(emu.port, use_sync_read=True)
        try:
            assert io.scan(POPPY_IDS) == POPPY_IDS
            models = io.get_model(POPPY_IDS)
            assert models.count("MX-64") == 2 and models.count("AX-12") == 2 and models.count("MX-28") == 11
            limits = dict(zip(POPPY_IDS, io.get_angle_limit(POPPY_IDS)))
            assert limits[44] == pytest.approx((-148.0, 1.0), abs=0.1)  # l_elbow_y, in raw degrees
            pos = io.get_present_position(POPPY_IDS)  # one SYNC_READ
            assert all(abs(p) < 0.2 for p in pos)
            # A SYNC_WRITE has no reply, and pypot flushes the port before its next transfer: on
            # a loaded machine that flush can discard the write before the emulator has read it.
            # So after each write, wait for the emulator to take it (over its control pipe, no
            # pypot transfer in between) before pypot reads it back.
            io.enable_torque(POPPY_IDS)
            wait_until(lambda: all(s["torque"] for s in emu.snapshot().values()))
            assert all(io.is_torque_enabled(POPPY_IDS))
            io.set_goal_position({41: 30.0, 36: -20.0})
            wait_until(lambda: (lambda s: abs(s[41]["goal_deg"] - 30.0) < 0.2 and abs(s[36]["goal_deg"] + 20.0) < 0.3)(
                emu.snapshot()))
            wait_until(lambda: all(abs(a - b) < 0.3 for a, b in zip(io.get_present_position([41, 36]), (30.0, -20.0))))
            snap = emu.snapshot()
            assert snap[41]["position_deg"] == pytest.approx(30.0, abs=0.3) and snap[36]["torque"]
            # A silent servo: SYNC_READ names it (pypot reads its 0xFF bytes as a timeout) ...
            emu.set_silent([44])
            with pytest.raises(dxl.io.abstract_io.DxlTimeoutError) as err:
                io.get_present_position(POPPY_IDS)
            assert err.value.ids == [44]
            # ... and a READ_DATA to it times out after pypot's 50 ms.
            with pytest.raises(dxl.io.abstract_io.DxlTimeoutError):
                io.get_present_position([44])
            emu.set_silent([])
            assert io.ping(44)
            stats = emu.stats()
            assert stats.packets[SYNC_READ] >= 4 and stats.garbage_bytes == 0 and stats.bad_checksums == 0
        finally:
            io.close()


def test_an_adapter_without_sync_read_answers_per_motor_reads_only(dxl):
    with Emulator(poppy_servos(), sync_read=False) as emu:
        io = dxl.DxlIO(emu.port, use_sync_read=True)
        try:
            with pytest.raises(dxl.io.abstract_io.DxlTimeoutError):
                io.get_present_position(POPPY_IDS)
        finally:
            io.close()
        io = dxl.DxlIO(emu.port, use_sync_read=False)
        try:
            assert len(io.get_present_position(POPPY_IDS)) == 15  # 15 READ_DATA round trips
        finally:
            io.close()
