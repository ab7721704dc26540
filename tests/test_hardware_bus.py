"""``vfi-drake hardware`` end to end on an emulated Dynamixel bus (tests/dynamixel_emulator.py).

Everything between the controller and the servos is real: the interface, the bus driver process
(:mod:`vfi_drake.robot.hardware.driver`), pypot's ``DxlIO`` and pyserial on a pty. On the other
end of the pty is the emulator process with 15 servos (MX-28, MX-64 and AX-12, with the Poppy
ids). Faults are injected when the run reaches a state, through the interface's events
(``capture_backends(on_event=...)``), never after a timer. A listener that needs the fault to
have taken effect waits for that state (a stale reading) before it lets the run go on.

Each run takes 4–8 s (a start-up move of about a second, 1.5–3 s of control at 50 Hz, the
report). Five back-to-back runs under CPU load are ``test_five_runs_under_cpu_load``.
"""

from __future__ import annotations

import dataclasses
import io
import logging
import multiprocessing as mp
import os
import signal
import time

import numpy as np
import pytest

pytest.importorskip("pypot.dynamixel", reason="pypot is not installed (pip install 'vfi-drake[poppy]')")

from dynamixel_emulator import SYNC_READ, SYNC_WRITE, WRITE_DATA, Emulator, poppy_servos  # noqa: E402

from vfi_drake.robot.hardware.config import HardwareConfig, HardwareStatus  # noqa: E402
from vfi_drake.robot.hardware.motors import POPPY_UPPER_BODY_MOTORS  # noqa: E402
from vfi_drake.robot.hardware.process_bus import ProcessBus  # noqa: E402
from vfi_drake.robot.hardware.startup import capture_backends  # noqa: E402
from vfi_drake.robot.mapping import urdf_from_pypot  # noqa: E402
from vfi_drake.robot.model import POPPY_JOINTS  # noqa: E402
from vfi_drake.robot.scenario import load_scenario  # noqa: E402
from vfi_drake.runs import hardware_run
from vfi_drake.runs.hardware_run import EXIT_CODES  # noqa: E402
from vfi_drake.runs.closed_loop import simulate  # noqa: E402

ID_OF = {nm: POPPY_UPPER_BODY_MOTORS[nm].dxl_id for nm in POPPY_JOINTS}
CALM = dict(stale_after_periods=50.0)


def bus_scenario(port: str, duration: float = 1.5, **hw):
    """The hardware scenario on ``port``, with a quicker start-up move than the robot default.

    A reading counts as stale after 10 periods (200 ms) rather than the default 4, and faults
    last 0.5 s or more: these tests share two cores with other work, and under load the bus
    processes were seen to fall more than 100 ms behind. Tests of runs without a fault use
    :data:`CALM` (stale after 1 s), so that only an injected fault can make a run degraded.
    """
    scenario = load_scenario(hardware_run.DEFAULT_SCENARIO)
    fast = dict(serial_port=port, register_atexit=False, initial_speed_rad_s=1.5, stale_after_periods=10.0)
    return scenario.replace(hardware=dataclasses.replace(scenario.hardware, **{**fast, **hw}), duration=duration)


def run_on(tmp_path, scenario, on_event=None):
    """``hardware_run.run``: (exit code, summary entry, interface, what it printed)."""
    stream = io.StringIO()
    with capture_backends(on_event) as made:
        code, summary = hardware_run.run(scenario, tmp_path / "hw", stream=stream)
    return code, summary[scenario.name], (made[0] if made else None), stream.getvalue()


def servo_q(snapshot: dict) -> np.ndarray:
    """The emulated servos' positions, in model radians."""
    out = []
    for nm in POPPY_JOINTS:
        spec = POPPY_UPPER_BODY_MOTORS[nm]
        d = 1.0 if spec.orientation == "direct" else -1.0
        out.append(urdf_from_pypot(nm, d * snapshot[spec.dxl_id]["position_deg"] - spec.offset_deg))
    return np.array(out)


def goals_in_control(stats, hw) -> int:
    """How many goal SYNC_WRITEs the emulated bus took between the run's first and last control
    update (the bus stamps each on the same monotonic clock as the interface's phase stamps)."""
    t = np.array(stats.goal_writes)
    return int(np.count_nonzero((t >= hw.phase_times["control_start"]) & (t <= hw.phase_times["control_end"])))


def wait_until(predicate, timeout_s: float = 60.0):
    """Poll until ``predicate()`` is truthy; the timeout only turns a hang into a failure, so it
    is far longer than any loaded machine needs."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "state not reached"
        time.sleep(0.002)


def test_nominal_run_through_pypot_serial_code(tmp_path):
    with Emulator(poppy_servos()) as emu:  # resting in the URDF T-pose
        scenario = bus_scenario(emu.port, duration=2.0, sync_read=True, **CALM)
        code, entry, hw, text = run_on(tmp_path, scenario)
        snap = emu.snapshot()
        stats = emu.stats()
    assert code == 0 and entry["outcome"] == "completed", text
    assert entry["constraints_respected"] and entry["stale_steps"] == 0 and entry["scored_steps"] == entry["steps"] == 101
    bus = entry["hardware"]["bus"]
    assert bus["process"] and bus["sync_read"] and bus["driver_exitcode"] == 0 and bus["write_errors"] == 0
    assert entry["hardware"]["bus_errors"] == 0
    # The log's last positions are the servos' own (they hold where they were read, then go limp).
    np.testing.assert_allclose(hw.update_log()["q"][-1], servo_q(snap), atol=5e-3)
    assert not any(s["torque"] for s in snap.values())  # torque off on all 15 ...
    assert entry["hardware"]["shutdown"]["unconfirmed"] == [] and len(entry["hardware"]["shutdown"]["confirmed"]) == 15
    # ... the task went the way it does in simulation ...
    sim = simulate(scenario)
    assert abs(entry["final_task_error_m"] - sim.task_error[-1]) < 0.01
    # ... a goal went out for each of the 50 Hz control updates (counted on the bus: the driver
    # process writes one a cycle of its own 50 Hz loop; 0.9 leaves room for a few late cycles) ...
    assert goals_in_control(stats, hw) >= 0.9 * hw.updates, (goals_in_control(stats, hw), hw.updates)
    # ... and the real-time factor covers the control phase only: it is the update log's, whose
    # first and last updates lie within the control phase, which comes after the start-up move
    # (its periods counted) and before the shutdown.
    log = hw.update_log()
    assert entry["realtime_factor"] == pytest.approx((log["t"][-1] - log["t"][0]) / (log["wall"][-1] - log["wall"][0]))
    stamps = hw.phase_times
    assert stamps["control_start"] <= log["wall"][0] and log["wall"][-1] <= stamps["control_end"]
    order = ["connect_start", "startup_done", "control_start", "control_end", "shutdown_start", "shutdown_end"]
    assert sorted(order, key=stamps.__getitem__) == order and hw.startup_steps > 25  # > 0.5 s of 20 ms periods
    assert entry["wall_time_s"] == entry["phases"]["control_s"] == stamps["control_end"] - stamps["control_start"]


def test_start_from_rest_goes_through_a_safe_intermediate_pose(tmp_path):
    with Emulator(poppy_servos(user_deg=dict.fromkeys(POPPY_JOINTS, 0.0))) as emu:  # pypot zero pose, arms down
        code, entry, hw, text = run_on(tmp_path, bus_scenario(emu.port, duration=1.0, **CALM))
    assert code == 0 and entry["outcome"] == "completed", text
    assert len(hw.startup_path) == 2 and np.allclose(hw.startup_path[0][[7, 8, 11, 12]], 0.0)  # via the T-pose
    assert entry["hardware"]["updates"] >= 50 and entry["scenegraph_collisions"] == 0
    scenario = bus_scenario("unused")
    np.testing.assert_allclose(hw.update_log()["q"][0], scenario.initial_q(), atol=0.04)


def test_bus_silence_after_the_start_up_move_delays_control_until_fresh(tmp_path):
    def on_event(event, hw):
        if event == "startup_done":
            emu.silence(0.6)
            wait_until(lambda: not hw.look().fresh)  # the readings have gone stale

    with Emulator(poppy_servos()) as emu:
        scenario = bus_scenario(emu.port, duration=1.0)
        code, entry, hw, text = run_on(tmp_path, scenario, on_event)
    # (On a heavily loaded machine a later reading may still come late: then ``degraded``.)
    assert (code, entry["outcome"]) in ((0, "completed"), (3, "degraded")), text
    # Control began on the pose the robot was in (not zeros), on fresh readings, and the first
    # update did not count as late (against an unset previous time, or the silence before it).
    log = hw.update_log()
    np.testing.assert_allclose(log["q"][0], scenario.initial_q(), atol=0.04)
    assert not log["stale"][:10].any() and HardwareStatus.from_vector(log["status"][0]).missed_deadlines == 0
    assert entry["hardware"]["bus"]["timeouts"] > 0  # the silence was seen by the driver


def test_bus_silence_mid_run_holds_then_resumes_degraded(tmp_path, caplog):
    def on_event(event, hw):
        if event == "update" and hw.updates == 20:
            emu.silence(0.6)
            wait_until(lambda: not hw.look().fresh)

    with Emulator(poppy_servos()) as emu, caplog.at_level(logging.WARNING):
        code, entry, hw, text = run_on(tmp_path, bus_scenario(emu.port, duration=1.5), on_event)
    assert code == 3 and entry["outcome"] == "degraded", text
    log = hw.update_log()
    stale = np.flatnonzero(log["stale"])
    assert len(stale) >= 5 and stale[0] >= 20 and (~log["stale"][stale[0]:]).any()  # held, then resumed
    # Nothing was commanded while stale: the goal stayed put.
    assert np.ptp(log["goal"][stale], axis=0).max() == 0.0
    assert entry["stale_steps"] == len(stale) and entry["scored_steps"] == entry["steps"] - len(stale)
    assert any("holding the arm" in r.getMessage() and "(id " in r.getMessage() for r in caplog.records)
    assert any("control resumes" in r.getMessage() for r in caplog.records)


def test_silent_servo_mid_run_ends_bus_lost_and_names_it(tmp_path, caplog):
    def on_event(event, hw):
        if event == "update" and hw.updates == 30:
            emu.set_silent([ID_OF["l_elbow_y"]])

    with Emulator(poppy_servos()) as emu, caplog.at_level(logging.WARNING):
        code, entry, hw, text = run_on(tmp_path, bus_scenario(emu.port, duration=3.0), on_event)
        snap = emu.snapshot()
    assert code == 4 and entry["outcome"] == "bus_lost", text
    assert "l_elbow_y (id 44)" in entry["error"]
    assert any("l_elbow_y (id 44)" in r.getMessage() and "holding" in r.getMessage() for r in caplog.records)
    # The run ended about bus_lost_after_s (1 s) after the servo went silent, not at 3 s.
    assert entry["steps"] < 120 and entry["stale_steps"] >= 25
    assert entry["scored_steps"] == entry["steps"] - entry["stale_steps"]
    # Torque-off was retried; the silent servo could not confirm it and is named.
    shutdown = entry["hardware"]["shutdown"]
    assert shutdown["unconfirmed"] == ["l_elbow_y"] and len(shutdown["confirmed"]) == 14
    assert snap[44]["torque"] and not any(s["torque"] for i, s in snap.items() if i != 44)
    assert any("torque-off not confirmed on l_elbow_y (id 44)" in r.getMessage() for r in caplog.records)


def test_adapter_without_sync_read(tmp_path):
    with Emulator(poppy_servos(), sync_read=False) as emu:
        # sync_read: true (the scenario file's setting) fails at connect, naming the setting: the
        # driver's own message, not the connect timeout's ...
        code, entry, hw, text = run_on(tmp_path / "a", bus_scenario(emu.port, sync_read=True))
        assert code == 2 and entry["outcome"] == "error" and "hardware.sync_read" in entry["error"], text
        assert "does not answer SYNC_READ" in entry["error"] and "did not connect within" not in entry["error"]
        # ... after the driver's three SYNC_READ tries (the bus's packet counts), with nothing
        # written to any servo: no EEPROM set-up, no torque, no start-up move, no interface.
        seen = emu.stats()
        assert 1 <= seen.packets.get(SYNC_READ, 0) <= 3, seen.packets
        assert WRITE_DATA not in seen.packets and SYNC_WRITE not in seen.packets and not seen.goal_writes
        assert not any(s["torque"] for s in emu.snapshot().values()) and hw is None
        # ... and 'auto' falls back to one READ_DATA per servo, with goals still at 50 Hz.
        code, entry, hw, text = run_on(tmp_path / "b", bus_scenario(emu.port, sync_read="auto", **CALM))
        stats = emu.stats()
    assert code == 0 and entry["outcome"] == "completed", text
    assert entry["hardware"]["bus"]["sync_read"] is False and entry["stale_steps"] == 0
    # Goals still go out on the driver's cycles while it reads each servo in turn: one goal
    # SYNC_WRITE after each round of 15 per-servo position reads, counted on the bus within the
    # control phase. How many rounds fit in it depends on the machine's load, so their number is
    # not asserted. An unanswered SYNC_WRITE that the emulator's process has not read before the
    # driver's next transfer is discarded by pypot's flush, so a tenth may be lost on a loaded
    # machine (the driver leaves the period's wait, at least SETTLE_S, after it).
    t = np.array(stats.position_reads)
    rounds = np.count_nonzero((t >= hw.phase_times["control_start"]) & (t <= hw.phase_times["control_end"])) // 15
    goals = goals_in_control(stats, hw)
    assert rounds >= 3 and 0.9 * rounds - 1 <= goals <= rounds + 1, (rounds, goals, hw.updates)


def test_ctrl_c_when_the_run_reaches_control(tmp_path):
    def on_event(event, hw):
        if event == "update" and hw.updates == 25:
            os.kill(os.getpid(), signal.SIGINT)  # what Ctrl-C does; raised here, in the run

    with Emulator(poppy_servos()) as emu:
        code, entry, hw, text = run_on(tmp_path, bus_scenario(emu.port, duration=5.0, **CALM), on_event)
        snap = emu.snapshot()
    assert code == 130 and entry["outcome"] == "interrupted", text
    assert entry["hardware"]["updates"] == 25 and not any(s["torque"] for s in snap.values())
    assert entry["hardware"]["shutdown"]["unconfirmed"] == []
    assert len((tmp_path / "hw" / "cup_on_table_hardware_hardware.csv").read_text().splitlines()) == 26


def test_bus_silence_during_the_start_up_move_is_held_and_retried(tmp_path):
    def on_event(event, hw):
        if event == "startup_step" and hw.startup_steps == 20:  # mid-move
            emu.silence(0.5)
            wait_until(lambda: not hw.look().fresh)

    with Emulator(poppy_servos()) as emu:
        code, entry, hw, text = run_on(tmp_path, bus_scenario(emu.port, duration=0.5), on_event)
    assert (code, entry["outcome"]) in ((0, "completed"), (3, "degraded")), text  # degraded: a loaded machine
    assert entry["hardware"]["startup_holds"] >= 5 and entry["hardware"]["updates"] >= 25


def test_on_stale_compliant_releases_the_servos_that_still_answer(tmp_path):
    seen = {}

    def on_event(event, hw):
        if event == "update" and hw.updates == 20:
            emu.set_silent([ID_OF["r_arm_z"]])
        if event == "bus_lost":  # the release was asked for at the first stale update
            wait_until(lambda: sum(s["torque"] for s in emu.snapshot().values()) == 1)
            seen.update(emu.snapshot())

    with Emulator(poppy_servos()) as emu:
        code, entry, hw, text = run_on(tmp_path, bus_scenario(emu.port, duration=3.0, on_stale="compliant",
                                                              bus_lost_after_s=0.5), on_event)
    assert code == 4 and entry["outcome"] == "bus_lost", text
    assert seen[ID_OF["r_arm_z"]]["torque"] and entry["hardware"]["shutdown"]["unconfirmed"] == ["r_arm_z"]


def test_connect_checks_the_servos_and_sets_their_eeprom():
    factory = [dict(spec, angle_limit_deg=None) for spec in poppy_servos()]  # limits 0..4095 ticks
    with Emulator(factory) as emu:
        emu.set_silent([ID_OF["l_elbow_y"]])
        with pytest.raises(ConnectionError, match=r"l_elbow_y \(id 44\) did not answer a ping"):
            ProcessBus(HardwareConfig(serial_port=emu.port), POPPY_JOINTS)
        emu.set_silent([])
        bus = ProcessBus(HardwareConfig(serial_port=emu.port), POPPY_JOINTS)
        try:
            assert len(bus.info["eeprom_changes"]) == 15 and bus.info["sync_read"]
            snap = emu.snapshot()
            assert (snap[44]["cw_limit_deg"], snap[44]["ccw_limit_deg"]) == pytest.approx((-148.0, 1.0), abs=0.1)
        finally:
            bus.close()
    with pytest.raises(ConnectionError, match="cannot open the serial port /nonexistent"):
        ProcessBus(HardwareConfig(serial_port="/nonexistent"), POPPY_JOINTS)


def control_process(port: str, conn) -> None:
    """A control process that opens the bus, turns torque on, reports, and then hangs."""
    bus = ProcessBus(HardwareConfig(serial_port=port), POPPY_JOINTS)
    bus.write_goals(bus.read().position_deg)
    conn.send(bus.set_torque(True).unconfirmed)
    while True:
        time.sleep(1.0)  # until killed


def test_the_driver_releases_the_servos_when_the_control_process_dies():
    ctx = mp.get_context("spawn")
    with Emulator(poppy_servos()) as emu:
        mine, theirs = ctx.Pipe()
        # Not a daemon: a daemonic process may not start the driver process.
        proc = ctx.Process(target=control_process, args=(emu.port, theirs))
        proc.start()
        try:
            assert mine.poll(60.0), "the control process did not come up"
            assert mine.recv() == []
            assert all(s["torque"] for s in emu.snapshot().values())
            os.kill(proc.pid, signal.SIGKILL)  # no atexit, no finally: the driver is on its own
            wait_until(lambda: not any(s["torque"] for s in emu.snapshot().values()))
        finally:
            proc.kill()
            proc.join(5.0)


def burn(seconds: float) -> None:
    """Keep one CPU busy (a stand-in for another process loading the machine)."""
    t = time.monotonic()
    while time.monotonic() - t < seconds:
        pass


def test_five_runs_under_cpu_load(tmp_path):
    """Issue 17's soak: five emulated runs back to back with every core kept busy by another
    process. The claim is that the bus I/O cannot be starved to death: the driver process never
    dies and every run ends with an honest outcome. How stale the readings get depends on how
    loaded the machine already is (a starved run may honestly end degraded, or bus_lost), so
    the outcome is not pinned beyond that."""
    ctx = mp.get_context("spawn")
    burners = [ctx.Process(target=burn, args=(120.0,), daemon=True) for _ in range(os.cpu_count() or 2)]
    for b in burners:
        b.start()
    results = []
    try:
        for k in range(5):
            with Emulator(poppy_servos()) as emu:
                # The default stale bound (4 periods): under full load a run may end degraded.
                code, entry, hw, text = run_on(tmp_path / str(k), bus_scenario(emu.port, duration=3.0,
                                                                               stale_after_periods=4.0))
            results.append((code, entry["outcome"], entry["hardware"]["bus"], entry.get("stale_steps")))
    finally:
        for b in burners:
            b.kill()
    print(results)
    for code, outcome, bus, _ in results:
        assert outcome in ("completed", "degraded", "bus_lost") and code == EXIT_CODES[outcome]
        assert bus["driver_exitcode"] == 0  # the bus loop never died; it was closed
