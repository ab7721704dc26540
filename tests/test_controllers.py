"""Closed-loop tests of the VFI controllers on the Poppy station: the paper's claims at both levels.

Each safety claim is scored by the referee (distances recomputed from logged positions) and by
SceneGraph; each is paired with the same scene run without constraints (the paper's QP) to show
that the constraint is what prevents the violation.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from scenes import hand_target, plane, scenario
from vfi_drake.control.diagnostics import STATUS_FALLBACK, STATUS_NONFINITE, STATUS_OK
from vfi_drake.control.torque import VfiTorqueController
from vfi_drake.robot.scene import make_controller
from vfi_drake.runs.closed_loop import build_closed_loop, simulate, variant
from vfi_drake.runs.referee import referee_log
from vfi_drake.runs.reports import summarize
from vfi_drake.robot.model import POPPY_JOINTS
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.robot.scene import make_controller_plant

FAST = {"eta": 1.0, "eta1": 3.0, "eta2": 2.0}


def hand_heights(log) -> np.ndarray:
    s = log.scenario
    plant = make_controller_plant(s)
    ctx = plant.CreateDefaultContext()
    hand = plant.GetFrameByName("l_hand")
    out = []
    for q in log.q:
        plant.SetPositions(ctx, q)
        out.append(hand.CalcPoseInWorld(ctx).translation()[2])
    return np.array(out)


@pytest.mark.parametrize("mode,time_step,duration", [("velocity", 0.02, 8.0), ("torque", 0.002, 6.0)])
def test_plane_in_the_way_stops_the_hand_at_d_safe(mode, time_step, duration):
    wall_z, d_safe = 0.12, 0.02
    cons = [plane("wall", (0, 0, 1), (0, 0, wall_z), d_safe)]
    kw = dict(constraints=cons, task=hand_target((0.105, -0.384, 0.0)), duration=duration, time_step=time_step,
              gains=FAST, eta=1.0, kd=3.0, kp=2.0)
    cqp = simulate(scenario(mode, **kw))
    z = hand_heights(cqp) - wall_z
    assert z.min() >= d_safe - 1e-3, f"hand crossed d_safe: min distance {z.min():.5f}"
    assert abs(z[-1] - d_safe) <= 1e-3, f"hand did not come to rest at d_safe: {z[-1]:.5f}"
    qp = simulate(scenario(mode, constrained=False, **kw))
    assert (hand_heights(qp) - wall_z).min() < 0.0, "without the VFI the hand should go through the plane"


def test_cup_cone_joint_limits_and_planes_velocity():
    s = load_scenario("cup_on_table")
    cqp = summarize(s, simulate(s))
    assert cqp["max_cup_angle_rad"] <= 0.1 + 1e-3
    assert cqp["max_joint_limit_violation_rad"] <= 1e-3
    assert cqp["min_plane_distance_m"] >= 0.01 - 1e-3
    assert cqp["final_task_error_m"] <= 5e-3
    assert cqp["scenegraph_collisions"] == 0
    qp = summarize(variant(s, False), simulate(variant(s, False)))
    assert qp["max_cup_angle_rad"] > 0.1 + 1e-3
    assert qp["max_joint_limit_violation_rad"] > 1e-3
    assert qp["final_task_error_m"] <= 5e-3


def test_cup_cone_and_joint_limits_torque_short():
    s = load_scenario("cup_on_table_torque").replace(duration=8.0, time_step=0.002)
    cqp = summarize(s, simulate(s))
    assert cqp["max_cup_angle_rad"] <= 0.1 + 1e-3
    assert cqp["max_joint_limit_violation_rad"] <= 1e-3
    assert cqp["min_plane_distance_m"] >= 0.01 - 1e-3
    assert cqp["scenegraph_collisions"] == 0
    qp = summarize(variant(s, False), simulate(variant(s, False)))
    assert qp["max_cup_angle_rad"] > 0.1 + 1e-3


@pytest.mark.parametrize("mode,time_step", [("velocity", 0.02), ("torque", 0.002)])
def test_torso_arm_distance_stays_above_d_safe(mode, time_step):
    # A target in front of the chest pulls the forearm towards the torso line. d_safe is 0.12 m
    # here rather than the paper's 0.07 m because, with physics, the forearm capsule already
    # touches the torso boxes at about 0.07 m: the margin shows the VFI, not the contact, acting.
    d_safe = 0.12
    cons = [{"kind": "torso_arm", "name": "torso_arm", "d_safe": d_safe}]
    kw = dict(constraints=cons, task=hand_target((-0.05, -0.05, 0.1)), duration=6.0, time_step=time_step,
              gains=FAST, eta=1.0, kd=3.0, kp=2.0)
    s = scenario(mode, **kw)
    # The referee's torso_arm margin is the segment–line distance minus d_safe.
    cqp = referee_log(simulate(s)).margins_of("torso_arm") + d_safe
    assert cqp.min() >= d_safe - 1e-3
    s_qp = scenario(mode, constrained=False, **kw)
    qp = referee_log(simulate(s_qp)).margins_of("torso_arm") + d_safe
    assert qp.min() < d_safe - 0.02


def _run_with_initial_velocity(constrained: bool, v0: float = 0.3, duration: float = 1.5):
    s = scenario("torque", constraints=[], task=hand_target((0.105, -0.384, 0.222)), duration=duration,
                 time_step=0.002, constrained=constrained, k=10.0, g_error_gain=0.0)
    loop = build_closed_loop(s)
    sim = Simulator(loop.diagram)
    plant = loop.station.GetSubsystemByName("plant")
    v = np.zeros(len(POPPY_JOINTS))
    # With the arm held straight out, l_arm_z spins the forearm about the upper arm's axis:
    # the hand (the task point) barely moves, so this velocity lives in the task's null space.
    v[POPPY_JOINTS.index("l_arm_z")] = v0
    plant.SetVelocities(plant.GetMyMutableContextFromRoot(sim.get_mutable_context()), v)
    ctx = loop.station.GetMyContextFromRoot(sim.get_context())
    sim.AdvanceTo(duration)
    return np.linalg.norm(loop.station.GetOutputPort("state").Eval(ctx)[15:])


def test_torque_joint_velocities_decay_once_task_velocity_vanishes():
    # Eq. (3): with g(x̃̇) → 0 the bounds collapse to q̈ = −k q̇ and the robot stops; the
    # unconstrained QP keeps the null-space motion going.
    # The hand target is the start position to within a millimetre, so what remains in the CQP
    # is the task's own slow convergence (|q̇| of a few mrad/s).
    v0 = 0.3
    v_cqp = _run_with_initial_velocity(True, v0)
    v_qp = _run_with_initial_velocity(False, v0)
    assert v_cqp < 0.02 * v0, v_cqp
    assert v_qp > 0.9 * v0, v_qp


@pytest.mark.parametrize("mode,time_step", [("velocity", 0.02), ("torque", 0.002)])
def test_infeasible_constraints_give_fallback_and_status(mode, time_step):
    # Above z = 0.30 and below z = 0.10 at once: no command satisfies both rows.
    cons = [plane("above", (0, 0, 1), (0, 0, 0.30), 0.0), plane("below", (0, 0, 1), (0, 0, 0.10), 0.0, side="keep_in")]
    s = scenario(mode, constraints=cons, task=hand_target((0.105, -0.384, 0.0)), duration=0.2, time_step=time_step)
    log = simulate(s)
    assert np.all(log.status == STATUS_FALLBACK)
    assert np.all(np.isfinite(log.command))
    loop = build_closed_loop(s)
    sim = Simulator(loop.diagram)
    sim.AdvanceTo(time_step)
    diag = loop.controller.GetOutputPort("diagnostics").Eval(loop.controller.GetMyContextFromRoot(sim.get_context()))
    assert set(diag.unsatisfied) == {"above", "below"}
    if mode == "velocity":
        assert np.all(log.command == 0.0)


@pytest.mark.parametrize("mode", ["velocity", "torque"])
def test_nonfinite_state_gives_finite_command_and_status(mode):
    s = load_scenario("cup_on_table" if mode == "velocity" else "cup_on_table_torque")
    plant = make_controller_plant(s)
    ctrl = make_controller(mode, plant, s.controller, s.controlled_joints, s)
    ctx = ctrl.CreateDefaultContext()
    x = np.concatenate([s.initial_q(), np.zeros(15)])
    ctrl.GetInputPort("state").FixValue(ctx, x)
    first = ctrl.GetOutputPort("command").Eval(ctx).copy()
    assert ctrl.GetOutputPort("status").Eval(ctx)[0] == STATUS_OK
    x_bad = x.copy()
    x_bad[3] = np.nan
    ctrl.GetInputPort("state").FixValue(ctx, x_bad)
    cmd = ctrl.GetOutputPort("command").Eval(ctx)
    assert np.all(np.isfinite(cmd)) and np.all(np.isfinite(first))
    assert ctrl.GetOutputPort("status").Eval(ctx)[0] == STATUS_NONFINITE
    if mode == "velocity":
        assert np.all(cmd == 0)
    else:
        assert isinstance(ctrl, VfiTorqueController)
        # Gravity compensation at the last finite configuration.
        pctx = plant.CreateDefaultContext()
        plant.SetPositions(pctx, s.initial_q())
        np.testing.assert_allclose(cmd, -plant.CalcGravityGeneralizedForces(pctx), atol=1e-9)


def test_constraints_added_and_removed_without_rebuilding():
    s = load_scenario("cup_on_table")
    plant = make_controller_plant(s)
    ctrl = make_controller("velocity", plant, s.controller, s.controlled_joints, s)
    ctx = ctrl.CreateDefaultContext()
    x = np.concatenate([s.initial_q(), np.zeros(15)])
    ctrl.GetInputPort("state").FixValue(ctx, x)
    n_rows = len(ctrl.GetOutputPort("diagnostics").Eval(ctx).row_names)
    assert n_rows == 15  # the paper's 15 rows
    ctrl.remove_constraint("cup_cone")
    ctx2 = ctrl.CreateDefaultContext()
    ctrl.GetInputPort("state").FixValue(ctx2, x)
    names = ctrl.GetOutputPort("diagnostics").Eval(ctx2).row_names
    assert len(names) == 14 and "cup_cone" not in names
    with pytest.raises(ValueError, match="cup_cone"):
        ctrl.remove_constraint("cup_cone")
    from vfi_drake.constraints.cone import ConeConstraintConfig

    ctrl.add_constraint(ConeConstraintConfig(name="cup_cone", phi_safe=0.2))
    ctx3 = ctrl.CreateDefaultContext()
    ctrl.GetInputPort("state").FixValue(ctx3, x)
    assert "cup_cone" in ctrl.GetOutputPort("diagnostics").Eval(ctx3).row_names
    with pytest.raises(ValueError, match="already in use"):
        ctrl.add_constraint(ConeConstraintConfig(name="cup_cone"))


def _kkt_residuals(cfg, H, f, A, b, lb, ub, u):
    """Independent optimality check of ``u`` for ``min ½uᵀHu + fᵀu s.t. A u ≤ b, lb ≤ u ≤ ub``:
    the rows (bounds included) active to ``cfg.tolerance``, their least-squares multipliers
    ``λ`` for ``Hu + f + G_actᵀλ = 0``, and OSQP's dual-residual scale
    ``max(|Hu|∞, |G_actᵀλ|∞, |f|∞)``. Returns ``(worst scaled slack, stationarity residual,
    min λ, scale)``."""
    G, h = A, b
    if lb is not None:
        n = len(u)
        G, h = np.vstack([A, np.eye(n), -np.eye(n)]), np.concatenate([b, ub, -lb])
    finite = np.isfinite(h)
    G, h = G[finite], h[finite]
    slack = (h - G @ u) / (1.0 + np.abs(h))
    act = slack <= cfg.tolerance
    g = H @ u + f
    lam = np.linalg.lstsq(G[act].T, -g, rcond=None)[0] if act.any() else np.zeros(0)
    pull = G[act].T @ lam
    scale = max(np.abs(H @ u).max(), np.abs(pull).max(initial=0.0), np.abs(f).max())
    return float(slack.min(initial=np.inf)), float(np.abs(g + pull).max()), float(lam.min(initial=0.0)), scale


def test_lemma1_report_and_solver_accuracy(monkeypatch):
    from vfi_drake.control import qp as qp_module

    solves = []
    solve = qp_module.VfiQp.solve

    def recording(self, H, f, A, b, lb=None, ub=None, description="VFI rows", initial_guess=None):
        result = solve(self, H, f, A, b, lb, ub, description, initial_guess)
        solves.append((self.config, *(None if m is None else np.array(m, float) for m in (H, f, A, b, lb, ub)),
                       result.u.copy(), result.success))
        return result

    monkeypatch.setattr(qp_module.VfiQp, "solve", recording)
    s = load_scenario("cup_on_table_torque").replace(duration=0.05)
    log = simulate(s)
    assert log.lemma1 and all(isinstance(v, bool) for v in log.lemma1.values())
    assert len(log.lemma1) == 15
    assert np.all(log.status == STATUS_OK)
    # Accuracy: every QP the controller solved (at least one a step) is solved to the solver
    # settings, checked here from the QP data alone — H convex, A u ≤ b and the bounds met to
    # ``tolerance``, and the KKT conditions to OSQP's own dual-residual criterion
    # ``eps_abs + eps_rel·scale`` (``eps_abs = eps_rel = eps``): stationarity with multipliers
    # λ ≥ 0 on the active rows, so the solution is the (convex) QP's optimum.
    assert len(solves) >= len(log.status)
    for cfg, H, f, A, b, lb, ub, u, success in solves:
        assert success
        np.testing.assert_allclose(H, H.T, rtol=0, atol=1e-12 * np.abs(H).max())
        assert np.linalg.eigvalsh(H).min() >= -1e-12 * np.abs(H).max()
        worst_slack, stationarity, lam_min, scale = _kkt_residuals(cfg, H, f, A, b, lb, ub, u)
        assert worst_slack >= -cfg.tolerance
        assert stationarity <= cfg.eps * (1.0 + scale)
        assert lam_min >= -cfg.eps * (1.0 + scale)


def test_qp_only_mode_drops_every_row():
    s = variant(load_scenario("cup_on_table"), False).replace(duration=0.1)
    log = simulate(s)
    assert log.rows.names == []


def test_torque_relaxes_eq3_box_before_falling_back():
    # At rest with no task error, eq. (3)'s box is closed (q̈ = 0), but the hand starts 1 cm on
    # the wrong side of a keep-out plane: the VFI row needs q̈ ≠ 0. Safety rows win over eq. (3):
    # the box is dropped for that step instead of falling back to damping.
    hand_z = 0.222
    cons = [plane("floor", (0, 0, 1), (0, 0, hand_z + 0.01), 0.0)]
    kw = dict(constraints=cons, task=hand_target((0.105, -0.384, hand_z)), duration=1.0, time_step=0.002,
              gains=FAST, g_error_gain=0.0)
    relaxed = simulate(scenario("torque", **kw))
    assert np.all(relaxed.status == STATUS_OK)
    assert (hand_heights(relaxed)[-1] - (hand_z + 0.01)) > -2e-3  # pushed back towards the plane
    strict = simulate(scenario("torque", relax_eq3_on_infeasible=False, **kw))
    assert np.all(strict.status[:10] == STATUS_FALLBACK)


def test_discrete_correction_keeps_the_cone_at_a_long_control_period():
    s = load_scenario("cup_on_table").replace(time_step=0.2, duration=20.0)
    with_correction = summarize(s, simulate(s))
    assert with_correction["max_cup_angle_rad"] <= 0.1 + 1e-3
    without = s.with_controller(discrete_correction=False)
    assert summarize(without, simulate(without))["max_cup_angle_rad"] > 0.1 + 5e-3


def test_curvature_is_rechecked_at_the_new_command():
    # Campaign episode 2912056582 (velocity): the arm is pinned by the cone, joint limits and
    # scene rows, and l_arm_z chatters by a whole acceleration-box step (1 rad/s) every period,
    # nearly tangent to the cone. The correction's curvature at the last command then missed
    # up to 5e-3 of f = 2 − 2cos φ per step (3.7 mrad past φ_safe); re-checked at the new
    # command (one SQP step) the cone holds.
    from vfi_drake.runs.campaign import make_episode
    from vfi_drake.runs.closed_loop import run_closed_loop
    from vfi_drake.runs.referee import Referee

    sc, extra = make_episode(2912056582, "both")
    loop, _ = run_closed_loop(sc, initial_velocity=extra["v0"])
    rows = loop.logger.rows
    scores = Referee(sc).score(np.array([r[0] for r in rows]), np.array([r[1][:15] for r in rows]))
    margins = scores.constraint_margins()  # (steps, constraints)
    cone = scores.names.index("cup_cone")
    assert margins[:, cone].min() > -1e-4
    assert margins.min() > -1e-3


def test_curvature_screen_leaves_every_command_as_the_finite_difference_recheck_gives_it(monkeypatch):
    """The re-check's screen (exact curvature, no second kinematics pass) only skips commands
    that the finite-difference re-check passes: with and without it, the campaign episode above
    (cone, joint limits, torso–arm and SceneGraph rows, re-checks that bind) gives the same
    commands bit for bit."""
    from vfi_drake.control import velocity
    from vfi_drake.runs.campaign import make_episode
    from vfi_drake.runs.closed_loop import run_closed_loop

    sc, extra = make_episode(2912056582, "both")
    sc = sc.replace(duration=min(sc.duration, 4.0))
    screened, _ = run_closed_loop(sc, initial_velocity=extra["v0"])
    monkeypatch.setattr(velocity.VfiVelocityController, "_curvature_screen", lambda self, *a: None)
    plain, _ = run_closed_loop(sc, initial_velocity=extra["v0"])
    a = np.array([r[2] for r in screened.logger.rows])
    b = np.array([r[2] for r in plain.logger.rows])
    assert a.shape == b.shape and len(a) > 100
    np.testing.assert_array_equal(a, b)


def test_screen_with_exact_curvatures_or_bounds_gives_the_same_commands(monkeypatch):
    """On the paper's scene (every row a plain VFI row of one pair) the screen takes every row's
    exact curvature when the bias comes from the joints' twists, and otherwise the bounds first
    (exact values only where a bound cannot clear a row): both, and no screen at all, give the
    same commands bit for bit."""
    from vfi_drake.control import velocity
    from vfi_drake.core.kinematics import FrameKinematics
    from vfi_drake.runs.closed_loop import run_closed_loop

    sc = load_scenario("cup_on_table").replace(duration=6.0)
    runs = {}
    loop_exact, _ = run_closed_loop(sc)
    assert loop_exact.controller._batch.kinematics.bias_from_twists and loop_exact.controller._batch.bounds_curvature
    runs["exact"] = loop_exact
    monkeypatch.setattr(FrameKinematics, "bias_from_twists", property(lambda self: False))
    runs["bounds"], _ = run_closed_loop(sc)
    monkeypatch.setattr(velocity.VfiVelocityController, "_curvature_screen", lambda self, *a: None)
    runs["none"], _ = run_closed_loop(sc)
    cmds = {k: np.array([r[2] for r in loop.logger.rows]) for k, loop in runs.items()}
    assert len(cmds["exact"]) > 200
    np.testing.assert_array_equal(cmds["exact"], cmds["bounds"])
    np.testing.assert_array_equal(cmds["exact"], cmds["none"])


def test_velocity_controller_starts_osqp_at_its_velocity():
    """QpConfig.warm_start: Drake's OSQP gets the controlled joints' velocity (in closed loop the
    last command) as its start, and the command is the cold start's to OSQP's accuracy."""
    import dataclasses

    s = load_scenario("cup_on_table")
    plant = make_controller_plant(s)
    commands, guesses = {}, []
    for warm in (True, False):
        cfg = dataclasses.replace(s.controller, qp=dataclasses.replace(s.controller.qp, warm_start=warm))
        ctrl = make_controller("velocity", plant, cfg, s.controlled_joints, s)
        main = ctrl._solvers.main
        real = main._solver

        class Spy:
            def Solve(self, prog, guess, options):
                guesses.append((warm, None if guess is None else np.array(guess)))
                return real.Solve(prog, guess, options)

        main._solver = Spy()
        ctx = ctrl.CreateDefaultContext()
        v = np.zeros(15)
        cols = [plant.GetJointByName(j).velocity_start() for j in s.controlled_joints]
        v[cols] = np.linspace(-0.02, 0.02, len(cols))
        ctrl.GetInputPort("state").FixValue(ctx, np.concatenate([s.initial_q(), v]))
        commands[warm] = ctrl.GetOutputPort("command").Eval(ctx).copy()
        assert ctrl.GetOutputPort("status").Eval(ctx)[0] == STATUS_OK
    first_warm = next(g for w, g in guesses if w)
    np.testing.assert_array_equal(first_warm, v[cols])
    assert all(g is None for w, g in guesses if not w)
    np.testing.assert_allclose(commands[True], commands[False], atol=1e-5)


def test_torque_command_is_eq4_at_the_step_state():
    """τ = n + M q̈ (eq. 4), whichever way it is computed: the plant's forward dynamics under
    the command give the QP's accelerations on the controlled joints."""
    s = load_scenario("cup_on_table_torque")
    plant = make_controller_plant(s)
    ctrl = make_controller("torque", plant, s.controller, s.controlled_joints, s)
    assert ctrl._one_pass  # gravity is the Poppy plant's only force element
    ctx = ctrl.CreateDefaultContext()
    rng = np.random.default_rng(5)
    pctx = plant.CreateDefaultContext()
    cols = [plant.GetJointByName(j).velocity_start() for j in s.controlled_joints]
    B = plant.MakeActuationMatrix()
    for _ in range(3):
        x = np.concatenate([s.initial_q() + rng.uniform(-0.05, 0.05, 15), rng.uniform(-0.3, 0.3, 15)])
        ctrl.GetInputPort("state").FixValue(ctx, x)
        tau = ctrl.GetOutputPort("command").Eval(ctx)
        diag = ctrl.GetOutputPort("diagnostics").Eval(ctx)
        plant.SetPositionsAndVelocities(pctx, x)
        M = plant.CalcMassMatrix(pctx)
        n = plant.CalcBiasTerm(pctx) - plant.CalcGravityGeneralizedForces(pctx)
        vdot = np.linalg.solve(M, B @ tau - n)
        np.testing.assert_allclose(vdot[cols], diag.u, atol=1e-8)


def test_one_pass_inverse_dynamics_only_where_gravity_is_the_only_force_element():
    from types import SimpleNamespace

    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import MultibodyForces, RevoluteSpring

    from chains import add_chain

    for spring in (False, True):
        plant = MultibodyPlant(0.0)
        joints = add_chain(plant)
        if spring:
            plant.AddForceElement(RevoluteSpring(joints[2], 0.3, 5.0))
        plant.Finalize()
        probe = SimpleNamespace(_plant=plant, _forces=MultibodyForces(plant))
        # A spring's torque would be compensated by the one pass, which eq. (4) does not ask.
        assert VfiTorqueController._check_inverse_dynamics(probe) is (not spring)
