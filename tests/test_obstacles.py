"""Moving obstacles: trajectories, the obstacle terms ζ/ζ̇ of the rows, and a sphere moving at
0.2 m/s into the resting hand (it retreats; without ζ it is hit)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from scenes import hand_target, scenario
from vfi_drake.core.config import ConfigError, from_dict
from vfi_drake.constraints.base import StepState
from vfi_drake.control.config import ControllerConfig
from vfi_drake.control.diagnostics import STATUS_FALLBACK
from vfi_drake.core.distances import DistanceBatch
from vfi_drake.runs.closed_loop import build_closed_loop, simulate
from vfi_drake.constraints.moving_plane import MovingPlaneConstraintConfig
from vfi_drake.constraints.moving_sphere import MovingSphereConstraintConfig
from vfi_drake.core.trajectories import LinearTrajectoryConfig, PiecewiseTrajectoryConfig, SinusoidTrajectoryConfig
from vfi_drake.core.primitive_configs import PointConfig
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.robot.scene import make_controller_plant
from vfi_drake.core.vfi import VfiGains

R, POINT_R, D_SAFE = 0.05, 0.03, 0.02


@pytest.mark.parametrize("traj", [
    LinearTrajectoryConfig(start=(0, 0, 0), velocity=(0.1, -0.2, 0.3), t_start=0.2, t_stop=2.0),
    SinusoidTrajectoryConfig(start=(0.1, 0, 0), amplitude=(0.05, 0.02, 0), omega=3.0, phase=0.3),
    PiecewiseTrajectoryConfig(times=[0, 1, 2], positions=[(0, 0, 0), (0.1, 0.2, 0), (0.1, 0.3, 0.1)], interpolation="cubic"),
])
def test_trajectory_derivatives_match_finite_differences(traj):
    h = 1e-5
    for t in (0.5, 1.3, 1.7):
        v_fd = (traj.position(t + h) - traj.position(t - h)) / (2 * h)
        a_fd = (traj.velocity_at(t + h) - traj.velocity_at(t - h)) / (2 * h)
        np.testing.assert_allclose(traj.velocity_at(t), v_fd, atol=1e-6)
        np.testing.assert_allclose(traj.acceleration(t), a_fd, atol=1e-4)


def test_trajectory_configs_load_strictly():
    cfg = from_dict(MovingSphereConstraintConfig, {"trajectory": {"kind": "piecewise", "times": [0, 1],
                                                                  "positions": [[0, 0, 0], [1, 0, 0]]}})
    np.testing.assert_allclose(cfg.trajectory.position(0.5), [0.5, 0, 0])
    np.testing.assert_allclose(cfg.trajectory.position(3.0), [1, 0, 0])
    np.testing.assert_allclose(cfg.trajectory.velocity_at(3.0), 0.0)
    with pytest.raises(ConfigError, match="times"):
        from_dict(PiecewiseTrajectoryConfig, {"times": [0, 0], "positions": [[0, 0, 0], [1, 0, 0]]})
    with pytest.raises(ConfigError, match="t_stop"):
        from_dict(LinearTrajectoryConfig, {"t_start": 1.0, "t_stop": 0.5})
    with pytest.raises(ConfigError, match="kind"):
        from_dict(MovingSphereConstraintConfig, {"trajectory": {"kind": "spline"}})


@pytest.mark.parametrize("make", [
    lambda tr: MovingSphereConstraintConfig(point=PointConfig("l_hand"), radius=R, trajectory=tr),
    lambda tr: MovingPlaneConstraintConfig(point=PointConfig("l_hand"), normal=(0.3, -1.0, 0.2), trajectory=tr),
])
def test_rows_rate_and_acceleration_include_obstacle_motion(make):
    scenario = load_scenario("cup_on_table")
    plant = make_controller_plant(scenario)
    traj = SinusoidTrajectoryConfig(start=(0.1, -0.5, 0.2), amplitude=(0.05, 0.1, -0.04), omega=2.0)
    cfg = make(traj)
    c = cfg.build(plant)
    batch = DistanceBatch(plant, c.pairs())
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(0)
    q0, v, a = scenario.initial_q(), rng.normal(0, 1, 15), rng.normal(0, 1, 15)

    def block(t, order=2):
        q = q0 + v * t + 0.5 * a * t * t
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, v + a * t)
        batch.evaluate(ctx)
        return c.rows(None, StepState(t, q, v + a * t, order, VfiGains(), batch.kinematics))

    t, h = 0.7, 1e-5
    blk = block(t)
    D = [block(t + s).D[0] for s in (-h, 0.0, h)]
    rate_fd = (D[2] - D[0]) / (2 * h)
    acc_fd = (D[0] - 2 * D[1] + D[2]) / h**2
    assert blk.rate[0] == pytest.approx(rate_fd, rel=1e-5, abs=1e-8)
    # Keep-out second-order row: A = −J, b = η₁Ḋ + η₂D̃ + bias + ζ̇, and D̈ = J q̈ + bias + ζ̇.
    g = VfiGains()
    J = -blk.A[0]
    drift = blk.b[0] - g.eta1 * blk.rate[0] - g.eta2 * (blk.D[0] - blk.D_safe[0])
    assert J @ a + drift == pytest.approx(acc_fd, rel=1e-3, abs=1e-4)


def _sphere_run(obstacle_velocity: bool):
    base = load_scenario("cup_on_table")
    plant = make_controller_plant(base)
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, base.initial_q())
    hand = plant.GetFrameByName("l_hand").CalcPoseInWorld(ctx).translation()
    # 0.25 m in front of the hand, moving at 0.2 m/s straight at it for 1.5 s: it stops 5 cm past
    # where the hand rests, so the hand must retreat.
    start = hand + np.array([0.0, -0.25, 0.0])
    cc = from_dict(ControllerConfig, {
        "task": {"kind": "point_position", "point": {"frame": "l_hand"}, "target": hand.tolist()},
        "constraints": [
            {"kind": "joint_limits", "name": "joint_limits"},
            {"kind": "moving_sphere", "name": "ball", "point": {"frame": "l_hand"}, "point_radius": POINT_R,
             "radius": R, "d_safe": D_SAFE, "obstacle_velocity": obstacle_velocity,
             "trajectory": {"kind": "linear", "start": start.tolist(), "velocity": [0, 0.2, 0],
                            "t_start": 0.5, "t_stop": 2.0}}]})
    scenario = base.replace(name="ball", duration=3.0, controller=cc, cup=None, table=None)
    log = simulate(scenario)
    assert not log.fallback.any()
    traj = cc.constraints[1].trajectory
    # Referee: true distance from the logged hand positions and the obstacle's trajectory.
    d, p = [], None
    for t, q in zip(log.t, log.q):
        plant.SetPositions(ctx, q)
        p = plant.GetFrameByName("l_hand").CalcPoseInWorld(ctx).translation()
        d.append(np.linalg.norm(p - traj.position(t)) - R - POINT_R)
    return np.array(d), float(np.linalg.norm(p - hand))


def test_hand_retreats_from_a_sphere_moving_into_it():
    d, retreat = _sphere_run(True)
    assert d.min() >= 0.097  # the README's claim: the surfaces stay at least 97 mm apart (d_safe 20 mm)
    assert retreat > 0.05  # the sphere stopped where the hand was: the hand had to get out of the way


def test_without_the_obstacle_velocity_term_the_sphere_hits_the_hand():
    d, _ = _sphere_run(False)
    assert d.min() < D_SAFE - 1e-3
    assert d.min() < -0.070  # the README's claim: not a near miss, the balls overlap by more than 70 mm


def _first_step_against_a_fast_sphere(mode: str, soften: bool):
    """Diagnostics of the first control step with a sphere already 4 cm from d_safe and coming at
    2 m/s: no acceleration within the bounds keeps its row (the rows are infeasible)."""
    s0 = scenario(mode)
    plant = make_controller_plant(s0)
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, s0.initial_q())
    hand = plant.GetFrameByName("l_hand").CalcPoseInWorld(ctx).translation()
    traj = {"kind": "linear", "start": (hand + [0.0, -(R + POINT_R + D_SAFE + 0.04), 0.0]).tolist(),
            "velocity": [0.0, 2.0, 0.0]}
    cons = [{"kind": "joint_limits", "name": "joint_limits"},
            {"kind": "moving_sphere", "name": "ball", "point": {"frame": "l_hand"}, "point_radius": POINT_R,
             "radius": R, "d_safe": D_SAFE, "trajectory": traj}]
    s = scenario(mode, constraints=cons, task=hand_target(hand.tolist()), duration=0.1,
                 soften_moving_on_infeasible=soften, gains={"eta": 1.0, "eta1": 3.0, "eta2": 2.0})
    loop = build_closed_loop(s)
    sim = Simulator(loop.diagram)
    sim.AdvanceTo(0.0)
    c = loop.controller
    return c.GetOutputPort("diagnostics").Eval(c.GetMyContextFromRoot(sim.get_context())), c


@pytest.mark.parametrize("mode", ["velocity", "torque"])
def test_infeasible_moving_row_is_softened_and_static_rows_stay_hard(mode):
    hard, c = _first_step_against_a_fast_sphere(mode, soften=False)
    assert hard.fallback and not hard.moving_softened
    assert np.allclose(hard.u, 0.0)  # at rest: zero velocity / damping-only q̈ = −k q̇ = 0
    soft, c = _first_step_against_a_fast_sphere(mode, soften=True)
    assert soft.fallback and soft.status == STATUS_FALLBACK and soft.moving_softened
    assert "moving rows softened" in soft.solver_status
    assert soft.unsatisfied == ["ball"]  # the one row the command does not meet
    static = np.array([not n.startswith("ball") for n in soft.row_names])
    # Rows are A u ≤ b with slack b − A u: every static row holds, the sphere's row is violated
    # by less than the fallback's (whose slack is b itself, u = 0), and the bounds hold.
    assert np.all(soft.row_slack[static] >= -1e-6)
    ball = soft.row_names.index("ball")
    assert hard.row_slack[ball] < soft.row_slack[ball] < 0.0
    bound = c.config.max_joint_acceleration if mode == "torque" else c._speed
    assert np.all(np.abs(soft.u) <= bound + 1e-6)


def test_sphere_that_jumps_to_speed_does_not_throw_the_hand_through_a_wall():
    """A sphere that steps from rest to 0.6 m/s (a linear trajectory) makes the velocity QP throw
    the hand at the servos' speed limit; the plane 5 mm behind the hand only holds if the command
    is checked at its own curvature — before, a command whose curvature check had no solution was
    kept, and the hand went 18.5 mm through the plane in one 20 ms step."""
    s0 = scenario("velocity")
    plant = make_controller_plant(s0)
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, s0.initial_q())
    hand_frame = plant.GetFrameByName("l_hand")
    hand = hand_frame.CalcPoseInWorld(ctx).translation()
    traj = LinearTrajectoryConfig(start=tuple(hand + [0.0, -0.25, 0.02]), velocity=(0.0, 0.6, 0.0),
                                  t_start=0.2, t_stop=0.6)
    cons = [{"kind": "plane", "name": "wall", "point": {"frame": "l_hand"},
             "plane": {"frame": "world", "normal": [0, -1, 0], "p": (hand + [0, 0.005, 0]).tolist()}, "d_safe": 0.0},
            {"kind": "joint_limits", "name": "joint_limits"},
            {"kind": "moving_sphere", "name": "ball", "point": {"frame": "l_hand"}, "point_radius": POINT_R,
             "radius": R, "d_safe": D_SAFE,
             "trajectory": {"kind": "linear", "start": list(traj.start), "velocity": list(traj.velocity),
                            "t_start": traj.t_start, "t_stop": traj.t_stop}}]
    log = simulate(scenario("velocity", constraints=cons, task=hand_target(hand.tolist()), duration=1.0))
    wall, ball = [], []
    for t, q in zip(log.t, log.q):
        plant.SetPositions(ctx, q)
        p = hand_frame.CalcPoseInWorld(ctx).translation()
        wall.append(hand[1] + 0.005 - p[1])
        ball.append(np.linalg.norm(p - traj.position(t)) - R - POINT_R)
    assert min(wall) > -1e-3
    assert min(ball) > D_SAFE - 1e-3
