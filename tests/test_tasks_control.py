"""Tasks in the closed loop: moving targets with and without feedforward (a circle through the
controllers' ``task_target`` ports, a trajectory from the scenario), every task kind in both
controllers, and strict priorities — on the QP data alone (no LeafSystem) and closed loop."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem

from scenes import HAND_START, scenario
from vfi_drake.control.config import ControllerConfig
from vfi_drake.control.diagnostics import new_diagnostics
from vfi_drake.control.fallback import VELOCITY_STAGES, StepQp, StepSolvers, run_stages
from vfi_drake.control.priorities import least_squares_level, solve_hierarchy
from vfi_drake.control.qp import VfiQp
from vfi_drake.robot.model import POPPY_JOINTS
from vfi_drake.robot.scene import make_controller, make_controller_plant
from vfi_drake.robot.station import MakePoppyStation
from vfi_drake.runs.closed_loop import simulate

RADIUS, OMEGA = 0.03, 1.0
CENTER = np.array(HAND_START) - [RADIUS, 0.0, 0.0]


class CircleTarget(LeafSystem):
    """``c + r(cos ωt e_x + sin ωt e_z)`` on ``x_d`` and its two derivatives on ``derivatives``."""

    def __init__(self) -> None:
        super().__init__()
        self.DeclareVectorOutputPort("x_d", 3, self._x)
        self.DeclareVectorOutputPort("derivatives", 6, self._d)

    @staticmethod
    def at(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c, s = np.cos(OMEGA * t), np.sin(OMEGA * t)
        x = CENTER + RADIUS * np.array([c, 0.0, s])
        xd = RADIUS * OMEGA * np.array([-s, 0.0, c])
        xdd = -RADIUS * OMEGA**2 * np.array([c, 0.0, s])
        return x, xd, xdd

    def _x(self, context, out: BasicVector) -> None:
        out.SetFromVector(self.at(context.get_time())[0])

    def _d(self, context, out: BasicVector) -> None:
        _, xd, xdd = self.at(context.get_time())
        out.SetFromVector(np.concatenate([xd, xdd]))


def run_circle(mode: str, feedforward: bool, duration: float, time_step: float, **gains) -> tuple[np.ndarray, np.ndarray]:
    """Times and hand-position errors ‖p − x_d‖ of the left hand tracking the circle."""
    s = scenario(mode, constraints=[], duration=duration, time_step=time_step,
                 task={"kind": "point_position", "point": {"frame": "l_hand"}, "target": list(HAND_START)}, **gains)
    builder = DiagramBuilder()
    station = builder.AddSystem(MakePoppyStation(s))
    controller = builder.AddSystem(make_controller(s.mode, make_controller_plant(s), s.controller,
                                                   s.controlled_joints, s))
    circle = builder.AddSystem(CircleTarget())
    builder.Connect(station.GetOutputPort("state"), controller.GetInputPort("state"))
    builder.Connect(controller.GetOutputPort("command"), station.GetInputPort("command"))
    builder.Connect(circle.GetOutputPort("x_d"), controller.GetInputPort("task_target"))
    if feedforward:
        builder.Connect(circle.GetOutputPort("derivatives"), controller.GetInputPort("task_target_derivatives"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    cctx = controller.GetMyContextFromRoot(ctx)
    times, errors = [], []
    for k in range(int(round(duration / time_step)) + 1):
        sim.AdvanceTo(k * time_step)
        diag = controller.GetOutputPort("diagnostics").Eval(cctx)
        assert not diag.fallback
        times.append(ctx.get_time())
        errors.append(float(np.linalg.norm(diag.task_error)))
    return np.array(times), np.array(errors)


def test_velocity_feedforward_removes_the_circles_lag():
    """Eq. (1) without ẋ_d lags a target moving at r·ω by the first-order amplitude
    r·ω/√(η² + ω²); with J q̇ = ẋ_d − η x̃ the lag is gone (what is left is the 50 Hz hold)."""
    eta = 1.0
    t, without = run_circle("velocity", False, 10.0, 0.02, eta=eta)
    _, with_ff = run_circle("velocity", True, 10.0, 0.02, eta=eta)
    steady = t >= 6.0
    lag = RADIUS * OMEGA / np.hypot(eta, OMEGA)
    assert np.median(without[steady]) == pytest.approx(lag, rel=0.05)
    assert with_ff[steady].max() < 0.02 * lag


def test_torque_feedforward_removes_the_circles_lag():
    """Eq. (2) without ẋ_d, ẍ_d lags by |(−ω² + i k_d ω)/(k_p − ω² + i k_d ω)|·r; with them in β
    (and eq. 3's box centred on the target's joint motion) the lag is gone."""
    kp, kd = 25.0, 11.0
    t, without = run_circle("torque", False, 4.0, 0.004, kp=kp, kd=kd, constrained=False)
    _, with_ff = run_circle("torque", True, 4.0, 0.004, kp=kp, kd=kd, constrained=False)
    _, with_ff_eq3 = run_circle("torque", True, 4.0, 0.004, kp=kp, kd=kd)
    steady = t >= 2.5
    w = OMEGA
    lag = RADIUS * abs((-w**2 + 1j * kd * w) / (kp - w**2 + 1j * kd * w))
    assert np.median(without[steady]) == pytest.approx(lag, rel=0.05)
    assert with_ff[steady].max() < 0.02 * lag
    assert with_ff_eq3[steady].max() < 0.05 * lag


def test_a_scenario_trajectory_target_gets_its_feedforward():
    """A point target on a sinusoid from the scenario file (the moving obstacles' trajectory
    forms) is tracked without the η⁻¹ lag."""
    amp, omega = 0.03, 1.2
    task = {"kind": "point_position", "point": {"frame": "l_hand"},
            "trajectory": {"kind": "sinusoid", "start": list(HAND_START), "amplitude": [0.0, 0.0, amp], "omega": omega}}
    log = simulate(scenario("velocity", constraints=[], task=task, duration=6.0, eta=1.0))
    steady = log.t >= 4.0
    lag = amp * omega / np.hypot(1.0, omega)
    assert log.task_error[steady].max() < 0.03 * lag
    assert not log.fallback.any()


# ---------------------------------------------------------------- every kind, both controllers

KIND_TASKS = {
    "point_to_plane": {"kind": "point_to_plane", "point": {"frame": "l_cup", "p": [0, 0, -0.05]},
                       "plane": {"frame": "world", "normal": [0, 0, 1], "p": [0, 0, 0]}, "target_distance": 0.12},
    "point_position": {"kind": "point_position", "point": {"frame": "l_hand"}, "target": [0.12, -0.36, 0.19]},
    "pose": {"kind": "pose", "frame": "l_cup", "p": [0, 0, -0.05], "xyz": [0.12, -0.36, 0.15],
             "rpy": [0.0, 0.0, 0.0], "orientation_weights": [0.1, 0.1, 0.0]},
    "orientation": {"kind": "orientation", "frame": "l_cup", "rpy": [0.15, 0.0, 0.0], "weights": [1, 1, 0]},
    "relative_pose": {"kind": "relative_pose", "frame": "l_hand", "relative_to": "chest", "xyz": [0.0, 0.0, 0.0],
                      "rpy": [0.0, 0.0, 0.0], "orientation_weights": [0.0, 0.0, 0.0]},
    "posture": {"kind": "posture", "positions": {"abs_y": 0.05, "bust_x": -0.05, "l_elbow_y": -0.3}},
    "com": {"kind": "com", "xyz": [0.0, 0.0, 0.0], "weights": [1.0, 1.0, 0.0]},
    "line": {"kind": "line", "frame": "l_cup", "axis": [0, 0, 1], "direction": [0.0, -0.2, 1.0]},
}


@pytest.mark.parametrize("mode", ["velocity", "torque"])
@pytest.mark.parametrize("kind", sorted(KIND_TASKS))
def test_every_kind_drives_its_error_down_in_both_controllers(kind, mode):
    task = dict(KIND_TASKS[kind])
    if kind == "relative_pose":
        # The hand held where it starts relative to the chest, less 3 cm along the chest's x.
        s0 = scenario(mode, constraints=[], task=KIND_TASKS["point_position"], duration=0.1)
        plant = make_controller_plant(s0)
        ctx = plant.CreateDefaultContext()
        plant.SetPositions(ctx, s0.initial_q())
        X = plant.CalcRelativeTransform(ctx, plant.GetFrameByName("chest"), plant.GetFrameByName("l_hand"))
        task["xyz"] = list(X.translation() - [0.03, 0.0, 0.0])
    if kind == "com":
        s0 = scenario(mode, constraints=[], task=task, duration=0.1)
        plant = make_controller_plant(s0)
        ctx = plant.CreateDefaultContext()
        plant.SetPositions(ctx, s0.initial_q())
        task["xyz"] = list(plant.CalcCenterOfMassPositionInWorld(ctx, [plant.GetModelInstanceByName("poppy"),
                                                                      plant.GetModelInstanceByName("cup")])
                           + [0.0, 0.01, 0.0])
    if mode == "velocity":
        s = scenario("velocity", constraints=[], task=task, duration=3.0, eta=2.0)
    else:
        # Without eq. (3)'s box, whose g_error_gain·‖x̃‖ is in the task's units (a centimetre of
        # CoM error barely opens it); the circle test runs the box.
        s = scenario("torque", constraints=[], task=task, duration=1.0, time_step=0.004, kp=36.0, kd=13.0,
                     constrained=False)
    log = simulate(s)
    assert not log.fallback.any()
    assert log.task_error[0] > 1e-3
    assert log.task_error[-1] < 0.1 * log.task_error[0]


# ---------------------------------------------------------------- priorities


def _two_level_qp():
    """Two levels over 3 joints that conflict: level 1 wants u₀ + u₁ = 1, level 2 wants u₂ = 2,
    u₀ = 3 and u₁ = 0; one row u₂ ≤ 1."""
    J1 = np.array([[1.0, 1.0, 0.0]])
    J2 = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    lam = 0.01
    level1 = least_squares_level(J1, -np.array([1.0]), lam)
    level2 = least_squares_level(J2, -np.array([2.0, 3.0, 0.0]), lam)
    A, b = np.array([[0.0, 0.0, 1.0]]), np.array([1.0])
    return level1, level2, A, b


def test_a_lower_level_cannot_disturb_a_higher_one_on_the_qp_data():
    level1, level2, A, b = _two_level_qp()
    qp = VfiQp(3)
    alone = qp.solve(level1.H, level1.f, A, b)
    both = solve_hierarchy([level1, level2], lambda k: VfiQp(3), A, b, None, None, "row", 1e-6)
    assert both.success
    # Level 1's task rate is what it is alone; level 2 gets the best of what is left: on
    # u₀ + u₁ = 1 the closest to (3, 0) is (2, −1); the hard row caps u₂ at 1.
    assert (level1.J @ both.u).item() == pytest.approx((level1.J @ alone.u).item(), abs=1e-5)
    assert both.u[2] <= 1.0 + 1e-6 and both.u[2] == pytest.approx(1.0, abs=1e-5)
    np.testing.assert_allclose(both.u[:2], [2.0, -1.0], atol=1e-3)
    # The weighted stack of the same two levels gives level 1 away (u₀ + u₁ = 5/3).
    stacked = qp.solve(level1.H + level2.H, level1.f + level2.f, A, b)
    assert (level1.J @ stacked.u).item() == pytest.approx(5.0 / 3.0, abs=1e-3)


def test_priorities_go_through_the_fallback_stages():
    """The velocity stages solve every level in the QP proper; an infeasible first level still
    falls back to zero velocity."""
    level1, level2, A, b = _two_level_qp()
    cfg = ControllerConfig()
    for rows_b, solved in ((b, True), (np.array([-1.0]), False)):
        A2 = np.vstack([A, -A]) if not solved else A  # u₂ ≤ −1 and u₂ ≥ 1: infeasible
        b2 = np.concatenate([rows_b, [-1.0]]) if not solved else rows_b
        diag = new_diagnostics(0.0, np.zeros(3), np.zeros(3), {})
        qp = StepQp(level1.H, level1.f, A2, b2, [f"r{i}" for i in range(len(b2))], np.zeros(len(b2), bool),
                    -np.full(3, 10.0), np.full(3, 10.0), cfg, StepSolvers(3, cfg.qp), diag,
                    speed_limit=np.full(3, 10.0), hierarchy=(level1, level2))
        attempt = run_stages(VELOCITY_STAGES, qp)
        assert attempt.solved is solved
        if solved:
            np.testing.assert_allclose(attempt.command, [2.0, -1.0, 1.0], atol=1e-3)
        else:
            np.testing.assert_array_equal(attempt.command, np.zeros(3))


def test_closed_loop_priorities_keep_the_hand_on_target_against_a_posture():
    """The hand's position first, a posture of every controlled joint second (the start, with the
    waist and the upper arm turned): the hand reaches its target as it does alone (its rate each
    step is level 1's optimum at that state, which moves with the configuration the posture
    changes) while the joints end closer to the posture than alone; the weighted stack of the
    same two tasks leaves the hand short."""
    base = scenario("velocity", constraints=[], duration=4.0, eta=2.0)
    q0 = base.initial_q()
    hand = {"kind": "point_position", "point": {"frame": "l_hand"}, "target": [0.13, -0.34, 0.17]}
    q_p = q0.copy()
    q_p[POPPY_JOINTS.index("abs_x")] += 0.2
    q_p[POPPY_JOINTS.index("l_arm_z")] += 0.4
    joints = [POPPY_JOINTS.index(j) for j in base.controlled_joints]
    posture = {"kind": "posture", "positions": {POPPY_JOINTS[i]: float(q_p[i]) for i in joints}}
    runs = {}
    for name, task in (("alone", hand), ("priorities", {"kind": "priorities", "levels": [hand, posture]}),
                       ("weighted", {"kind": "multi", "tasks": [hand, posture]})):
        runs[name] = simulate(scenario("velocity", constraints=[], task=task, duration=4.0, eta=2.0))
        assert not runs[name].fallback.any()
    plant = make_controller_plant(base)
    ctx = plant.CreateDefaultContext()

    def hand_at(q):
        plant.SetPositions(ctx, q)
        return plant.CalcPointsPositions(ctx, plant.GetFrameByName("l_hand"), np.zeros(3), plant.world_frame()).ravel()

    target = np.array(hand["target"])
    err = {n: np.array([np.linalg.norm(hand_at(q) - target) for q in log.q]) for n, log in runs.items()}
    assert err["priorities"][-1] < 1e-3
    np.testing.assert_allclose(err["priorities"], err["alone"], atol=0.02 * err["alone"][0])
    assert err["weighted"][-1] > 0.3 * err["weighted"][0]
    off = {n: float(np.linalg.norm(log.q[-1][joints] - q_p[joints])) for n, log in runs.items()}
    assert off["priorities"] < 0.7 * off["alone"]
