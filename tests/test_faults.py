"""Fault injection (docs/reliability.md, "Faults"): each fault has a documented, asserted outcome.

Controller faults run the paper's cup_on_table scenario (velocity, 50 Hz) in closed loop; the
referee is vfi_drake.runs.referee.Referee (distances recomputed from logged joint positions)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from vfi_drake.constraints.plane import PlaneConstraintConfig
from vfi_drake.control.diagnostics import STATUS_FALLBACK, STATUS_NONFINITE, STATUS_OK
from vfi_drake.robot.scene import make_controller
from vfi_drake.runs.closed_loop import build_closed_loop
from vfi_drake.runs.referee import Referee, Verdict
from vfi_drake.robot.model import POPPY_JOINTS
from vfi_drake.core.primitive_configs import PlaneConfig, PointConfig
from vfi_drake.control.qp import QpConfig
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.robot.scene import make_controller_plant

N = len(POPPY_JOINTS)
CUP_BASE = PointConfig("l_cup", (0.0, 0.0, -0.05))


@pytest.fixture(scope="module")
def paper():
    return load_scenario("cup_on_table")


def verdict(scenario, rows, since: float = -1.0) -> Verdict:
    """The referee's verdict on the logged steps at t ≥ since."""
    kept = [r for r in rows if r[0] >= since]
    return Referee(scenario).score(np.array([r[0] for r in kept]), np.array([r[1][:N] for r in kept]))


def margins(scenario, rows, since: float = -1.0) -> np.ndarray:
    """Worst referee margin of each constraint over the logged steps at t ≥ since (m or rad)."""
    return np.array(list(verdict(scenario, rows, since).worst.values()))


def test_contradictory_constraints_added_mid_run_fall_back_to_zero_velocity(paper):
    s = paper.replace(duration=2.0)
    loop = build_closed_loop(s)
    sim = Simulator(loop.diagram)
    sim.AdvanceTo(1.0)
    # Cup base both ≥ 1 m above and ≥ 1 m below z = 0: no velocity satisfies both rows.
    up = PlaneConstraintConfig(name="above", point=CUP_BASE, plane=PlaneConfig(normal=(0, 0, 1), p=(0, 0, 1.0)))
    down = PlaneConstraintConfig(name="below", point=CUP_BASE, plane=PlaneConfig(normal=(0, 0, -1), p=(0, 0, -1.0)))
    loop.controller.add_constraint(up)
    loop.controller.add_constraint(down)
    sim.AdvanceTo(2.0)  # no exception inside the simulator
    after = [r for r in loop.logger.rows if r[0] > 1.0 + 1e-9]
    before = [r for r in loop.logger.rows if r[0] <= 1.0]
    assert all(r[4].status == STATUS_OK for r in before)
    assert after and all(r[4].status == STATUS_FALLBACK and r[4].fallback for r in after)
    assert all(np.all(r[2] == 0.0) for r in after)  # zero joint velocity
    assert {"above", "below"} <= set(after[-1][4].unsatisfied)
    q_stop = after[1][1][:N]
    np.testing.assert_allclose(after[-1][1][:N], q_stop)  # the robot stays put
    loop.controller.remove_constraint("above")
    loop.controller.remove_constraint("below")
    sim.AdvanceTo(2.5)  # and recovers when the conflict goes away
    assert loop.logger.rows[-1][4].status == STATUS_OK


def test_solver_failure_max_iter_1_gives_fallback_not_exception(paper):
    # Both the solver and its retry fail: one OSQP iteration, no second solver.
    s = paper.with_controller(qp=QpConfig(max_iter=1, retry_solver="none")).replace(duration=0.5)
    loop = build_closed_loop(s)
    Simulator(loop.diagram).AdvanceTo(0.5)
    diags = [r[4] for r in loop.logger.rows]
    assert diags and all(d.status == STATUS_FALLBACK for d in diags)
    assert all(np.all(r[2] == 0.0) for r in loop.logger.rows)
    np.testing.assert_allclose(loop.logger.rows[-1][1][:N], s.initial_q())  # never moved
    assert all(m >= 0 for m in margins(s, loop.logger.rows))


def test_stalled_first_solver_is_retried_and_the_robot_moves_normally(paper):
    # OSQP stopped after one iteration every step: the Clarabel retry solves each QP, so
    # the run is the normal one — no fallback, the task progresses, constraints hold.
    s = paper.with_controller(qp=QpConfig(max_iter=1)).replace(duration=0.5)
    loop = build_closed_loop(s)
    Simulator(loop.diagram).AdvanceTo(0.5)
    diags = [r[4] for r in loop.logger.rows]
    assert diags and not any(d.fallback for d in diags)
    assert all(d.solver_status.startswith("SolutionFound (after osqp") for d in diags)
    assert np.linalg.norm(loop.logger.rows[-1][1][:N] - s.initial_q()) > 1e-3  # it moved
    assert all(m >= 0 for m in margins(s, loop.logger.rows))


@pytest.mark.parametrize("mode", ["velocity", "torque"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_state_gives_status_2_and_finite_command(paper, mode, bad):
    s = load_scenario("cup_on_table_torque") if mode == "torque" else paper
    c = make_controller(mode, make_controller_plant(s), s.controller, s.controlled_joints, s)
    ctx = c.CreateDefaultContext()
    x = np.concatenate([s.initial_q(), np.zeros(N)])
    c.GetInputPort("state").FixValue(ctx, x)
    good = c.GetOutputPort("command").Eval(ctx).copy()
    assert c.GetOutputPort("status").Eval(ctx)[0] == STATUS_OK
    x_bad = x.copy()
    x_bad[3] = bad
    c.GetInputPort("state").FixValue(ctx, x_bad)
    cmd = c.GetOutputPort("command").Eval(ctx)
    assert c.GetOutputPort("status").Eval(ctx)[0] == STATUS_NONFINITE
    assert np.all(np.isfinite(cmd))
    if mode == "velocity":
        assert np.all(cmd == 0.0)
    else:
        # Gravity compensation at the last finite configuration (control/torque.py): the
        # actuator torques u with B u = −τ_g(q_last), so that at rest there M v̇ = τ_g + B u = 0.
        plant = make_controller_plant(s)
        pctx = plant.CreateDefaultContext()
        plant.SetPositions(pctx, s.initial_q())
        tau_g = plant.CalcGravityGeneralizedForces(pctx)
        assert np.linalg.norm(tau_g) > 0  # the command is not trivially zero
        B = plant.MakeActuationMatrix()
        np.testing.assert_allclose(B @ cmd, -tau_g, rtol=1e-12, atol=1e-12 * np.abs(tau_g).max())
        vdot = np.linalg.solve(plant.CalcMassMatrix(pctx), tau_g + B @ cmd - plant.CalcBiasTerm(pctx))
        np.testing.assert_allclose(vdot, 0.0, atol=1e-9)
    c.GetInputPort("state").FixValue(ctx, x)  # the state comes back: normal operation
    np.testing.assert_allclose(c.GetOutputPort("command").Eval(ctx), good)


def test_state_jump_sensor_glitch_is_followed_and_constraints_recover(paper):
    s = paper.replace(duration=4.0)
    loop = build_closed_loop(s)
    sim = Simulator(loop.diagram)
    sim.AdvanceTo(1.0)
    backend = loop.station.GetSubsystemByName("backend")
    bctx = backend.GetMyMutableContextFromRoot(sim.get_mutable_context())
    x = bctx.get_discrete_state_vector().CopyToVector()
    x[POPPY_JOINTS.index("l_elbow_y")] -= 0.3  # the measured elbow jumps by 0.3 rad (within limits)
    bctx.SetDiscreteState(x)
    sim.AdvanceTo(4.0)
    rows = [r for r in loop.logger.rows if r[0] > 1.0]
    # The controller is memoryless: it acts on the jumped state at once, without a fallback.
    assert all(r[4].status == STATUS_OK for r in rows)
    scores = verdict(s, rows)
    m = scores.constraint_margins()  # (steps, constraints)
    cone = scores.names.index("cup_cone")
    # The jump tilts the cup outside its cone; the VFI (D̃ < 0 ⇒ Ḋ ≥ η|D̃|) brings it back
    # without ever getting worse, then keeps it inside, while every other constraint holds.
    assert m[0, cone] < -0.05
    back = int(np.argmax(m[:, cone] >= 0.0))
    assert back > 0 and np.all(np.diff(m[: back + 1, cone]) >= -1e-6)
    assert np.all(m[back:, cone] >= -1e-3)
    others = np.delete(m, cone, axis=1)
    assert np.all(others >= -1e-3)


def test_control_period_ten_times_larger_than_tuned(paper):
    # Gains tuned for 20 ms run at 200 ms. η·Δt = 0.072 keeps the discrete VFI a contraction for
    # linear distances (the planes hold, to 1 mm), but the cone's f = 2 − 2cos φ is curved: a
    # 200 ms step on its linearisation overshoots, unless the rows account for the period
    # (ControllerConfig.discrete_correction, the default; see vfi.vfi_rhs). The README's claims,
    # pinned here: with the correction φ ≤ 0.09997 rad; without it the cup tilts to 0.118 rad
    # (to 1 mrad) against φ_safe = 0.1. In both cases no fallback, no penetration, and the task
    # converges.
    def run(correction: bool):
        s = paper.replace(time_step=0.2, duration=20.0).with_controller(discrete_correction=correction)
        loop = build_closed_loop(s)
        Simulator(loop.diagram).AdvanceTo(s.duration)
        rows = loop.logger.rows
        assert len(rows) == 101
        assert all(r[4].status == STATUS_OK for r in rows)
        assert all(not r[3] for r in rows)  # no SceneGraph penetration
        assert abs(rows[-1][4].task_error[0]) < 5e-3
        return dict(zip([c.name for c in s.controller.constraints], margins(s, rows)))

    corrected = run(True)
    assert all(v >= -1e-3 for v in corrected.values()), corrected
    assert 0.1 - corrected["cup_cone"] <= 0.09997
    plain = run(False)
    assert 0.1175 <= 0.1 - plain.pop("cup_cone") < 0.1185  # the overshoot the correction removes
    assert all(v >= -1e-3 for v in plain.values()), plain


# ------------------------------------------------------------------ hardware (pypot dummy robot)


@pytest.fixture
def hardware():
    pytest.importorskip("pypot.robot", reason="pypot not installed (pip install 'vfi-drake[poppy]')")
    from pydrake.multibody.plant import MultibodyPlant

    from vfi_drake.robot import model
    from vfi_drake.robot.hardware.config import HardwareConfig
    from vfi_drake.robot.hardware.interface import PoppyHardwareInterface
    from vfi_drake.robot.hardware.link import connect_poppy

    plant = MultibodyPlant(0.0)
    model.add_poppy(plant)
    plant.Finalize()
    lower, upper = model.joint_limits(plant, POPPY_JOINTS)
    made = []

    def make():
        cfg = HardwareConfig(dry_run=True, register_atexit=False, shutdown_settle_s=0.0, watchdog_timeout_s=None)
        hw = PoppyHardwareInterface(connect_poppy(cfg), POPPY_JOINTS, lower, upper, cfg)
        made.append(hw)
        return hw

    yield make
    for hw in made:
        hw.shutdown()


def test_hardware_bus_stops_answering_holds_and_reports(hardware):
    hw = hardware()
    sim = Simulator(hw)
    ctx = sim.get_mutable_context()
    hw.get_command_input_port().FixValue(ctx, np.full(N, 0.1))
    sim.AdvanceTo(0.1)
    goal = ctx.get_discrete_state(1).CopyToVector().copy()
    hw.robot.close()  # pypot's sync loop stops: the bus no longer answers
    sim.AdvanceTo(0.2)  # no exception
    status = hw.get_status(ctx)
    assert not status.bus_ok and status.bus_errors >= 4
    np.testing.assert_array_equal(ctx.get_discrete_state(1).CopyToVector(), goal)  # holds the last goal
    assert np.all(hw.get_state_output_port().Eval(ctx)[N:] == 0.0)  # reports zero velocity


def test_hardware_out_of_range_position_is_reported_and_goal_walks_back(hardware):
    from vfi_drake.robot.mapping import pypot_from_urdf

    hw = hardware()
    sim = Simulator(hw)
    ctx = sim.get_mutable_context()
    hw.get_command_input_port().FixValue(ctx, np.zeros(N))
    sim.Initialize()
    i = POPPY_JOINTS.index("l_elbow_y")
    out_of_range = hw.upper[i] + 0.5
    motor = hw.robot.l_elbow_y
    motor.__dict__["present_position"] = pypot_from_urdf("l_elbow_y", out_of_range)
    sim.AdvanceTo(0.021)
    # The reading passes through unchanged (pypot's dummy motor keeps moving toward its goal in
    # its own thread, so it is somewhere between), and is flagged by the clamp counter ...
    q_read = hw.get_state_output_port().Eval(ctx)[i]
    assert q_read > hw.upper[i]
    assert hw.get_status(ctx).clamped >= 1
    # ... while the goal written heads back toward the range (at most max_tracking_error_rad
    # behind the reading, then the speed cap: clamp_goal), so the motor returns within limits.
    assert ctx.get_discrete_state(1).CopyToVector()[i] < q_read
    sim.AdvanceTo(1.0)
    assert hw.get_state_output_port().Eval(ctx)[i] <= hw.upper[i] + 1e-3


def test_hardware_keyboard_interrupt_during_advance_leaves_motors_safe(hardware):
    from pydrake.systems.framework import DiagramBuilder, LeafSystem

    class Interrupt(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclarePeriodicPublishEvent(0.1, 0.1, self._boom)

        def _boom(self, context):
            raise KeyboardInterrupt  # Ctrl-C arriving in the middle of Simulator.AdvanceTo

    hw = hardware()
    builder = DiagramBuilder()
    builder.AddSystem(hw)
    builder.AddSystem(Interrupt())
    builder.ExportInput(hw.get_command_input_port(), "command")
    diagram = builder.Build()
    sim = Simulator(diagram)
    diagram.get_input_port(0).FixValue(sim.get_mutable_context(), np.zeros(N))
    with pytest.raises(KeyboardInterrupt):
        try:
            sim.AdvanceTo(1.0)
        finally:  # what vfi_drake.runs.closed_loop.simulate does around AdvanceTo
            hw.shutdown()
    assert sim.get_context().get_time() < 0.2
    assert hw.closed and all(m.compliant for m in hw.robot.upper_body)  # on_shutdown="compliant"
    assert not hw.robot._syncing
