"""Tests of the pypot link and the Poppy hardware interface (vfi_drake.robot.hardware.link and
.interface) on pypot's dummy robot.

The robot is real pypot code (``pypot.robot.from_config(..., use_dummy_io=True)``: pypot motor
objects and its DummyController thread, which moves present_position toward goal_position at
360 deg/s, 50 Hz); nothing of pypot is mocked. The safety logic, the configuration and the motor
table are tested without pypot in test_hardware_safety.py, test_hardware_config.py and
test_hardware_motors.py.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
import types

import numpy as np
import pytest

try:
    import pypot.robot  # noqa: F401
except ImportError as e:  # not installed, or broken on this Python/NumPy
    pytest.skip(f"pypot is not importable ({e}): pip install 'vfi-drake[poppy]' (see docs/hardware.md)",
                allow_module_level=True)

from pydrake.multibody.plant import MultibodyPlant  # noqa: E402
from pydrake.systems.analysis import Simulator  # noqa: E402
from pydrake.systems.framework import DiagramBuilder  # noqa: E402
from pydrake.systems.primitives import ConstantVectorSource  # noqa: E402

from vfi_drake.robot import model  # noqa: E402
from vfi_drake.robot.hardware.config import HardwareConfig, HardwareStatus  # noqa: E402
from vfi_drake.robot.hardware.interface import PoppyHardwareInterface  # noqa: E402
from vfi_drake.robot.hardware.link import connect_poppy, robot_uses_dummy_io  # noqa: E402
from vfi_drake.robot.mapping import pypot_from_urdf, urdf_from_pypot  # noqa: E402

JOINTS = model.POPPY_JOINTS
N = len(JOINTS)
IDX = {name: i for i, name in enumerate(JOINTS)}


@pytest.fixture(scope="module")
def limits():
    plant = MultibodyPlant(0.0)
    model.add_poppy(plant)
    plant.Finalize()
    return model.joint_limits(plant, JOINTS)


class FakeClock:
    """Deterministic wall clock: each call advances by ``step`` (plus any queued extra jumps)."""

    def __init__(self, step: float = 0.02):
        self.t = 100.0
        self.step = step
        self.jumps: list[float] = []

    def __call__(self) -> float:
        self.t += self.step + (self.jumps.pop(0) if self.jumps else 0.0)
        return self.t


@pytest.fixture
def make_interface(limits):
    """Factory: (config overrides, clock) -> (interface, simulator, context); shuts everything down."""
    made = []

    def make(clock=None, sleep=None, **overrides):
        # Unit tests step the simulator back to back: no pacing wait unless a test asks for it.
        kw = dict(dry_run=True, register_atexit=False, shutdown_settle_s=0.0, min_interval_factor=0.0)
        kw.update(overrides)
        cfg = HardwareConfig(**kw)
        robot = connect_poppy(cfg)
        lower, upper = limits
        args = {} if clock is None else {"clock": clock}
        if sleep is not None:
            args["sleep"] = sleep
        hw = PoppyHardwareInterface(robot, JOINTS, lower, upper, cfg, **args)
        made.append(hw)
        sim = Simulator(hw)
        ctx = sim.get_mutable_context()
        return hw, sim, ctx

    yield make
    for hw in made:
        hw.shutdown()


def fix_command(hw, ctx, cmd):
    hw.get_command_input_port().FixValue(ctx, np.asarray(cmd, dtype=float))


def run_updates(hw, sim, k: int) -> None:
    """Advance the simulator over k more periodic updates (not realtime)."""
    t = sim.get_context().get_time()
    sim.AdvanceTo(t + k * hw.dt + 1e-9)


def goal_state(hw, ctx) -> np.ndarray:
    return ctx.get_discrete_state(1).CopyToVector()


def written_goal_rad(hw) -> np.ndarray:
    return np.array([urdf_from_pypot(n, getattr(hw.robot, n).goal_position) for n in JOINTS])


def test_dummy_robot_follows_goal_position():
    """pypot's dummy loop moves present_position to goal_position, monotonically and exactly."""
    robot = connect_poppy(HardwareConfig(dry_run=True))
    try:
        assert robot_uses_dummy_io(robot)
        assert [m.name for m in robot.upper_body] == list(JOINTS)
        m = robot.l_shoulder_y
        start = m.present_position  # pypot's dummy starts at raw 0, i.e. user = -offset
        assert start == pytest.approx(-90.0)
        assert urdf_from_pypot("l_shoulder_y", start) == pytest.approx(0.0)
        m.goal_position = start + 36.0
        seen = [start]
        for _ in range(5000):  # a guard against a dead loop thread, not a timing check
            if m.present_position == pytest.approx(start + 36.0):
                break
            seen.append(m.present_position)
            time.sleep(0.002)
        assert m.present_position == pytest.approx(start + 36.0)
        assert all(a <= b for a, b in zip(seen, seen[1:]))  # toward the goal only, never past it
        assert all(start <= p <= start + 36.0 + 1e-9 for p in seen)
    finally:
        robot.close()


def test_dummy_controller_moves_360_deg_s_in_50_hz_ticks(monkeypatch):
    """The dummy's rate, in counted ticks: pypot's DummyController (its own update, on a clock
    this test advances by one period a tick) runs at 50 Hz and moves 360 deg/s, so 36 deg take
    exactly 5 ticks of 7.2 deg."""
    import pypot.robot.controller as controller

    robot = connect_poppy(HardwareConfig(dry_run=True))
    try:
        robot.stop_sync()  # the real-time thread stops; this test ticks a controller itself
        now = [1000.0]
        monkeypatch.setattr(controller, "time", types.SimpleNamespace(time=lambda: now[0]))
        ticker = controller.DummyController(robot.upper_body)
        assert ticker.period == 0.02 and ticker.max_speed == 360.0
        ticker.setup()
        m = robot.l_shoulder_y
        start = m.present_position
        m.goal_position = start + 36.0
        positions = []
        while m.present_position != pytest.approx(start + 36.0) and len(positions) < 50:
            now[0] += ticker.period
            ticker.update()
            positions.append(m.present_position - start)
        np.testing.assert_allclose(positions, [7.2, 14.4, 21.6, 28.8, 36.0], atol=1e-9)
        ticker.update()  # at the goal it stays
        assert m.present_position == pytest.approx(start + 36.0)
    finally:
        robot.close()


def test_ports_and_initial_state(make_interface):
    hw, sim, ctx = make_interface()
    assert hw.num_input_ports() == 1 and hw.num_output_ports() == 2
    assert hw.get_input_port(0).get_name() == "command" and hw.get_input_port(0).size() == N
    assert hw.GetOutputPort("state").size() == 2 * N
    assert hw.GetOutputPort("status").size() == HardwareStatus.SIZE
    fix_command(hw, ctx, np.zeros(N))
    sim.Initialize()
    x = hw.get_state_output_port().Eval(ctx)
    expect = [urdf_from_pypot(n, getattr(hw.robot, n).present_position) for n in JOINTS]
    np.testing.assert_allclose(x[:N], expect, atol=1e-12)
    np.testing.assert_allclose(x[N:], 0.0)
    assert not any(m.compliant for m in hw.robot.upper_body)  # torque engaged at start-up
    assert hw.get_status(ctx) == HardwareStatus()


def test_speed_cap_and_joint_limit_clamp(make_interface):
    hw, sim, ctx = make_interface(max_speed_rad_s=1.0, limit_margin_rad=0.05)
    cmd = np.zeros(N)
    cmd[IDX["l_elbow_y"]] = -20.0  # far beyond the 1 rad/s cap
    cmd[IDX["abs_y"]] = 5.0  # toward its 0.209 rad upper limit
    fix_command(hw, ctx, cmd)
    sim.Initialize()
    run_updates(hw, sim, 1)  # the update at t = 0
    g1 = goal_state(hw, ctx)
    run_updates(hw, sim, 1)
    g2 = goal_state(hw, ctx)
    step = hw.dt * 1.0
    assert g2[IDX["l_elbow_y"]] - g1[IDX["l_elbow_y"]] == pytest.approx(-step)
    np.testing.assert_allclose(written_goal_rad(hw), g2, atol=1e-9)  # goal_position written in pypot deg
    run_updates(hw, sim, 20)
    g = goal_state(hw, ctx)
    assert g[IDX["abs_y"]] == pytest.approx(hw.upper[IDX["abs_y"]] - 0.05)  # stops at limit - margin
    assert np.all(g >= hw.safe_lower - 1e-12) and np.all(g <= hw.safe_upper + 1e-12)
    assert hw.get_status(ctx).clamped >= 20
    # A pypot-level check: the dummy motor's goal is in pypot user degrees.
    assert hw.robot.abs_y.goal_position == pytest.approx(pypot_from_urdf("abs_y", hw.upper[IDX["abs_y"]] - 0.05))


def test_nan_command_rejected_and_holds(make_interface, caplog):
    hw, sim, ctx = make_interface()
    cmd = np.zeros(N)
    cmd[IDX["head_z"]] = 0.5
    fix_command(hw, ctx, cmd)
    sim.Initialize()
    run_updates(hw, sim, 3)
    held = goal_state(hw, ctx).copy()
    bad = cmd.copy()
    bad[IDX["r_arm_z"]] = np.nan
    fix_command(hw, ctx, bad)
    with caplog.at_level(logging.WARNING, logger="vfi_drake.robot.hardware.interface"):
        run_updates(hw, sim, 5)
    np.testing.assert_array_equal(goal_state(hw, ctx), held)  # nothing moved, not even head_z
    np.testing.assert_allclose(written_goal_rad(hw), held, atol=1e-9)
    assert hw.get_status(ctx).nan_commands == 5
    assert sum("non-finite" in r.getMessage() for r in caplog.records) == 1  # warned once
    fix_command(hw, ctx, cmd * 1.01)  # a finite command resumes motion
    run_updates(hw, sim, 1)
    assert goal_state(hw, ctx)[IDX["head_z"]] > held[IDX["head_z"]]


def test_watchdog_holds_when_command_goes_stale(make_interface):
    clock = FakeClock(step=0.02)
    hw, sim, ctx = make_interface(clock=clock, watchdog_timeout_s=0.2)
    cmd = np.zeros(N)
    cmd[IDX["l_arm_z"]] = 0.5
    fix_command(hw, ctx, cmd)
    sim.Initialize()
    run_updates(hw, sim, 30)  # same command for 0.6 s of (fake) wall time
    status = hw.get_status(ctx)
    assert status.watchdog_trips == 1 and status.watchdog_active
    moved = goal_state(hw, ctx)[IDX["l_arm_z"]]
    assert moved == pytest.approx(0.5 * 0.02 * 11, abs=0.011)  # ~0.2 s of motion, then hold
    run_updates(hw, sim, 5)
    assert goal_state(hw, ctx)[IDX["l_arm_z"]] == moved
    # A fresh command releases the watchdog.
    fix_command(hw, ctx, cmd * 1.1)
    run_updates(hw, sim, 1)
    status = hw.get_status(ctx)
    assert not status.watchdog_active and status.watchdog_trips == 1
    assert goal_state(hw, ctx)[IDX["l_arm_z"]] > moved


def test_watchdog_compliant_mode(make_interface):
    hw, sim, ctx = make_interface(clock=FakeClock(0.02), watchdog_timeout_s=0.1, on_watchdog="compliant")
    fix_command(hw, ctx, np.zeros(N))
    sim.Initialize()
    run_updates(hw, sim, 10)
    assert hw.get_status(ctx).watchdog_active
    assert all(m.compliant for m in hw.robot.upper_body)
    fix_command(hw, ctx, np.full(N, 1e-3))
    run_updates(hw, sim, 1)
    assert not hw.get_status(ctx).watchdog_active
    assert not any(m.compliant for m in hw.robot.upper_body)  # torque back on at the present pose


def test_missed_deadlines_counted(make_interface):
    clock = FakeClock(step=0.02)
    hw, sim, ctx = make_interface(clock=clock, watchdog_timeout_s=None)
    fix_command(hw, ctx, np.zeros(N))
    sim.Initialize()
    run_updates(hw, sim, 3)
    clock.jumps = [0.0, 0.015, 0.005]  # 35 ms (late: > 30 ms), then 25 ms (fine)
    run_updates(hw, sim, 3)
    assert hw.get_status(ctx).missed_deadlines == 1


def test_updates_that_come_too_soon_wait(make_interface):
    # Drake's real-time catch-up runs late steps back to back; the interface spaces them out.
    clock = FakeClock(step=0.002)
    waits: list[float] = []

    def sleep(s: float) -> None:
        waits.append(s)
        clock.t += s

    hw, sim, ctx = make_interface(clock=clock, sleep=sleep, watchdog_timeout_s=None, min_interval_factor=0.9)
    fix_command(hw, ctx, np.zeros(N))
    sim.Initialize()
    run_updates(hw, sim, 5)
    wall = hw.update_log()["wall"]
    assert len(wall) >= 5
    assert len(waits) == len(wall) - 1 == hw.paced_waits  # the first update has nothing to wait for
    # Each wait tops the 2 ms the fake clock advanced (one reading) up to 0.9 periods (18 ms).
    np.testing.assert_allclose(waits, 0.9 * hw.dt - 0.002, atol=1e-9)
    assert np.all(np.diff(wall) >= 0.9 * hw.dt - 1e-9)


def test_stale_reading_holds_and_reports(make_interface, caplog):
    hw, sim, ctx = make_interface(watchdog_timeout_s=None)
    cmd = np.zeros(N)
    cmd[IDX["bust_y"]] = 0.3
    fix_command(hw, ctx, cmd)
    sim.Initialize()
    run_updates(hw, sim, 3)
    q_before = hw.get_state_output_port().Eval(ctx)[:N].copy()
    goal_before = goal_state(hw, ctx).copy()
    # A non-finite reading in a real pypot motor object (pypot stores registers in __dict__) is
    # stale: nothing is commanded, and the warning names the motor and its id.
    hw.robot.r_elbow_y.__dict__["present_position"] = float("nan")
    with caplog.at_level(logging.WARNING, logger="vfi_drake.robot.hardware.interface"):
        run_updates(hw, sim, 2)
    status = hw.get_status(ctx)
    assert status.bus_errors == 2 and not status.bus_ok
    assert any("r_elbow_y (id 54)" in r.getMessage() and "holding" in r.getMessage() for r in caplog.records)
    np.testing.assert_array_equal(goal_state(hw, ctx), goal_before)
    fresh = np.arange(N) != IDX["r_elbow_y"]
    np.testing.assert_array_equal(hw.get_state_output_port().Eval(ctx)[N:], 0.0)
    assert hw.get_state_output_port().Eval(ctx)[IDX["r_elbow_y"]] == q_before[IDX["r_elbow_y"]]  # its last good value
    assert np.all(np.isfinite(hw.get_state_output_port().Eval(ctx)[:N][fresh]))
    hw.robot.r_elbow_y.__dict__["present_position"] = 0.0
    run_updates(hw, sim, 1)
    assert hw.get_status(ctx).bus_ok and hw.get_status(ctx).bus_errors == 2
    assert hw.stale_episodes == 1 and list(hw.update_log()["stale"]) == [False] * 4 + [True] * 2 + [False]
    # pypot's sync loop only logs bus timeouts and keeps the old values: after such a warning
    # the readings are not stamped again (they age until pypot reads cleanly).
    stamp = hw.bus.read().stamp.copy()
    logging.getLogger("pypot.dynamixel.error").warning("Timeout after sending <packet> to motors [54]")
    np.testing.assert_array_equal(hw.bus.read().stamp, stamp)
    assert np.all(hw.bus.read().stamp > stamp)  # the next clean look stamps them again
    # A stopped pypot sync loop is a bus fault: every joint is stale.
    hw.robot.close()
    run_updates(hw, sim, 1)
    assert hw.get_status(ctx).bus_errors == 3 and not hw.get_status(ctx).bus_ok


@pytest.mark.parametrize("on_shutdown", ["compliant", "hold"])
def test_shutdown_leaves_motors_in_configured_state(make_interface, on_shutdown):
    hw, sim, ctx = make_interface(on_shutdown=on_shutdown, shutdown_settle_s=0.03)
    fix_command(hw, ctx, np.zeros(N))
    sim.Initialize()
    run_updates(hw, sim, 2)
    with hw:
        pass  # context-manager exit shuts down
    assert hw.closed
    hw.shutdown()  # second call is a no-op
    motors = hw.robot.upper_body
    if on_shutdown == "compliant":
        assert all(m.compliant for m in motors)
    else:
        assert not any(m.compliant for m in motors)
        for m in motors:
            assert m.goal_position == pytest.approx(m.present_position)
    assert not hw.robot._syncing  # pypot robot closed
    # After a shutdown the update ends the simulation (Drake's ReachedTermination) and does not
    # touch the robot.
    t = sim.get_context().get_time()
    goals = [m.goal_position for m in motors]
    status = sim.AdvanceTo(t + 0.1)
    assert status.reason() == status.ReturnReason.kReachedTerminationCondition
    assert [m.goal_position for m in motors] == goals


def test_shutdown_on_exception_path(limits):
    cfg = HardwareConfig(dry_run=True, shutdown_settle_s=0.0)  # registers atexit, unregisters on shutdown
    robot = connect_poppy(cfg)
    with pytest.raises(KeyboardInterrupt):
        with PoppyHardwareInterface(robot, JOINTS, *limits, cfg) as hw:
            raise KeyboardInterrupt
    assert hw.closed and all(m.compliant for m in robot.upper_body)


def _closed_loop(limits, cmd, duration, **overrides):
    """``cmd`` held for ``duration`` s of simulated time at real-time rate 1 on the dummy robot:
    the first reading, the last state output, the goal before the first update, the interface's
    update log, its status, and the dummy motors' positions once they have reached the last goal."""
    cfg = HardwareConfig(dry_run=True, register_atexit=False, shutdown_settle_s=0.0, **overrides)
    robot = connect_poppy(cfg)
    builder = DiagramBuilder()
    hw = builder.AddSystem(PoppyHardwareInterface(robot, JOINTS, *limits, cfg))
    src = builder.AddSystem(ConstantVectorSource(cmd))
    builder.Connect(src.get_output_port(), hw.get_command_input_port())
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.set_target_realtime_rate(1.0)
    ctx = hw.GetMyContextFromRoot(sim.get_mutable_context())
    try:
        sim.Initialize()
        q0 = hw.get_state_output_port().Eval(ctx)[:N].copy()
        g0 = goal_state(hw, ctx).copy()
        sim.AdvanceTo(duration)
        x = hw.get_state_output_port().Eval(ctx).copy()
        status = hw.get_status(ctx)
        goal = written_goal_rad(hw)
        present = lambda: np.array([urdf_from_pypot(n, getattr(robot, n).present_position) for n in JOINTS])
        for _ in range(5000):  # the dummy loop catches up with the last goal (a guard, not a timing check)
            if np.allclose(present(), goal, atol=1e-9):
                break
            time.sleep(0.002)
        settled = present()
    finally:
        hw.shutdown()
    return q0, x, g0, hw.log.arrays(), status, settled


def test_closed_loop_realtime_moves_dummy_motors(limits):
    """At real-time rate the loop runs one update a period of simulated time, integrates the
    command into the goals it writes to pypot, and pypot's dummy motors reach those goals."""
    cmd = np.zeros(N)
    cmd[IDX["l_shoulder_y"]] = 0.4
    cmd[IDX["r_shoulder_y"]] = -0.4
    cmd[IDX["abs_z"]] = 0.2
    q0, x, g0, log, status, settled = _closed_loop(limits, cmd, 1.0, watchdog_timeout_s=None)
    dt = HardwareConfig().period_s
    assert len(log["t"]) == 50 and not log["stale"].any()  # one update a period over 1 s, all fresh
    moving = [IDX[name] for name in ("l_shoulder_y", "r_shoulder_y", "abs_z")]
    # the goal written each update is the previous one plus the command's period of motion
    steps = np.diff(np.vstack([g0, log["goal"]]), axis=0)
    np.testing.assert_allclose(steps[:, moving], np.tile(cmd[moving] * dt, (50, 1)), atol=1e-12)
    np.testing.assert_allclose(settled[moving] - q0[moving], cmd[moving] * 1.0, atol=1e-9)  # the motors got there
    for i in moving:  # the last reading is on the way, in the commanded direction
        assert 0.0 < (x[i] - q0[i]) / cmd[i] <= 1.0 + 1e-9 and x[N + i] * cmd[i] >= 0.0, JOINTS[i]
    others = [i for i in range(N) if cmd[i] == 0.0 and JOINTS[i] not in ("l_elbow_y", "r_elbow_y")]
    np.testing.assert_allclose(settled[others] - q0[others], 0.0, atol=1e-9)
    assert status.nan_commands == 0 and status.bus_errors == 0 and status.watchdog_trips == 0


def test_closed_loop_constant_command_trips_default_watchdog(limits):
    """The default watchdog (0.2 s, hold) in a real-time loop: the goal follows the command until
    the first update whose wall time (as the interface logged it) is more than 0.2 s after the
    command last changed, then holds for the rest of the run."""
    cmd = np.zeros(N)
    cmd[IDX["head_z"]] = 0.5
    assert HardwareConfig().watchdog_timeout_s == 0.2 and HardwareConfig().on_watchdog == "hold"
    q0, x, g0, log, status, settled = _closed_loop(limits, cmd, 0.6)
    assert status.watchdog_trips == 1 and status.watchdog_active
    active = log["status"][:, [f.name for f in dataclasses.fields(HardwareStatus)].index("watchdog_active")].astype(bool)
    np.testing.assert_array_equal(active, log["wall"] - log["wall"][0] > 0.2)
    assert active[-1] and not active[0]
    i = IDX["head_z"]
    steps = np.diff(np.concatenate([[g0[i]], log["goal"][:, i]]))
    np.testing.assert_allclose(steps, np.where(active, 0.0, cmd[i] * HardwareConfig().period_s), atol=1e-12)
    assert settled[i] - q0[i] == pytest.approx(log["goal"][-1, i] - g0[i], abs=1e-9)  # moved, then held
