"""Scene-driven collision VFIs: indexing, witness-point Jacobians and drift against finite
differences of SceneGraph's signed distance, filters, the fixed-size block, and the
tunnelling guard (a unit-mixed displacement bound penetrates, the VFI row does not)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from vfi_drake.core.config import ConfigError, from_dict
from vfi_drake.constraints.base import StepState
from vfi_drake.constraints.plane import PlaneConstraint
from vfi_drake.control.config import ControllerConfig
from vfi_drake.runs.closed_loop import build_closed_loop, to_log
from vfi_drake.robot.model import POPPY_JOINTS
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.constraints.scene_collision import SceneCollisionConstraintConfig
from vfi_drake.constraints.scene_geometry import displacement_bound_rhs, tunnelling_margin
from vfi_drake.robot.scene import build_context, make_controller_plant
from vfi_drake.core.vfi import VfiGains


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("whole_body")


@pytest.fixture(scope="module")
def plant(scenario):
    return make_controller_plant(scenario)


@pytest.fixture(scope="module")
def evaluator(scenario, plant):
    cfg = SceneCollisionConstraintConfig(influence_distance=0.08, d_safe=0.01, tunnelling_check="off")
    return cfg.build(plant, build_context(scenario))


def test_scene_model_has_the_controller_plant_indexing(evaluator, plant):
    own = evaluator.plant
    assert (own.num_positions(), own.num_velocities()) == (plant.num_positions(), plant.num_velocities())
    for name in POPPY_JOINTS:
        a, b = own.GetJointByName(name), plant.GetJointByName(name)
        assert (a.position_start(), a.velocity_start()) == (b.position_start(), b.velocity_start())
    q = np.random.default_rng(3).uniform(-0.5, 0.5, plant.num_positions())
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    evaluator.set_state(q)
    own_ctx = evaluator._plant_context
    for frame in ("l_hand", "r_hand", "l_cup", "torso_line"):
        X1 = plant.GetFrameByName(frame).CalcPoseInWorld(ctx)
        X2 = own.GetFrameByName(frame).CalcPoseInWorld(own_ctx)
        np.testing.assert_allclose(X1.GetAsMatrix4(), X2.GetAsMatrix4(), atol=1e-12)


def _random_states(scenario, n, seed):
    rng = np.random.default_rng(seed)
    q0 = scenario.initial_q()
    return [(q0 + rng.normal(0, 0.1, 15), rng.normal(0, 1, 15), rng.normal(0, 1, 15)) for _ in range(n)]


def test_row_jacobians_match_finite_differences_of_signed_distance(scenario, evaluator):
    errors, scales = [], []
    for q, v, _ in _random_states(scenario, 4, 0):
        live = evaluator._live_terms(q, v)
        h = 1e-6
        fd = (evaluator.distances(q + h * v, 0.5) - evaluator.distances(q - h * v, 0.5)) / (2 * h)
        for i, (d, J, _) in live.items():
            if d > 0:
                errors.append(abs(fd[i] - J @ v))
                scales.append(abs(J @ v))
    errors, scales = np.array(errors), np.array(scales)
    assert len(errors) > 50
    # Signed distance is differentiable almost everywhere; witness switches (box edges) are rare.
    assert np.median(errors) < 1e-4
    assert np.mean(errors <= 1e-4 + 0.01 * scales) > 0.95


def test_second_order_drift_matches_finite_differences(scenario, evaluator):
    err_fd, err_fixed, scale = [], [], []
    for q, v, a in _random_states(scenario, 4, 1):
        live = evaluator._live_terms(q, v)
        fd_drift = evaluator.drift_finite_difference(q, v, live)
        h = 1e-4
        d = [evaluator.distances(q + v * t + 0.5 * a * t * t, 0.5) for t in (-h, 0.0, h)]
        ddot = (d[0] - 2 * d[1] + d[2]) / h**2
        for i, (dist, J, fixed) in live.items():
            if dist > 0:
                err_fd.append(abs(ddot[i] - (J @ a + fd_drift[i])))
                err_fixed.append(abs(ddot[i] - (J @ a + fixed)))
                scale.append(abs(ddot[i]))
    err_fd, err_fixed, scale = map(np.array, (err_fd, err_fixed, scale))
    assert np.mean(err_fd <= 1e-3 + 0.05 * scale) > 0.9
    # The fixed-normal drift drops ṅᵀ v_rel, which on box faces is as large as d̈ itself.
    assert np.median(err_fixed / scale) > 10 * np.median(err_fd / scale)


def test_hybrid_drift_uses_the_finite_difference_unless_the_witness_jumps(scenario, evaluator):
    """``hybrid``: finite difference where the witness geometry is continuous over the step, the
    fixed-normal drift where it jumps; it matches second differences of ``d`` like the
    finite difference and never gives the finite difference's jump-sized outliers."""
    err, scale, jumps, worst_fd, worst_hy = [], [], 0, 0.0, 0.0
    for q, v, a in _random_states(scenario, 4, 1):
        witness: dict = {}
        live = evaluator._live_terms(q, v, witness=witness)
        fd = evaluator.drift_finite_difference(q, v, live)
        hy = evaluator.drift_finite_difference(q, v, live, witness)
        jumped = set(evaluator.last_jumps)
        jumps += len(jumped)
        h = 1e-4
        d = [evaluator.distances(q + v * t + 0.5 * a * t * t, 0.5) for t in (-h, 0.0, h)]
        ddot = (d[0] - 2 * d[1] + d[2]) / h**2
        for i, (dist, J, fixed) in live.items():
            if i in jumped:
                assert hy[i] == fixed
            else:
                assert hy[i] == fd[i]
            if dist > 0:
                err.append(abs(ddot[i] - (J @ a + hy[i])))
                scale.append(abs(ddot[i]))
            worst_fd, worst_hy = max(worst_fd, abs(fd[i])), max(worst_hy, abs(hy[i]))
    err, scale = np.array(err), np.array(scale)
    assert np.mean(err <= 1e-3 + 0.05 * scale) > 0.9
    assert worst_hy <= worst_fd


def test_witness_jump_test():
    """The hybrid drift's jump test: a witness point moving across a face (as on the cup's flat
    base over the table top) is a jump; motion of order fd_step, or the pair reported the other
    way round, is not."""
    from vfi_drake.constraints.scene_geometry import witness_jump

    w0 = (1, np.zeros(3), np.zeros(3), np.array([0.0, 0.0, 1.0]))
    assert not witness_jump(w0, (1, np.full(3, 1e-6), np.zeros(3), np.array([0.0, 1e-6, 1.0])), 1e-4)
    assert witness_jump(w0, (1, np.array([0.02, 0.0, 0.0]), np.zeros(3), w0[3]), 1e-4)
    # The same pair reported the other way round: points swap, the normal flips.
    assert not witness_jump(w0, (2, np.zeros(3), np.zeros(3), -w0[3]), 1e-4)


def test_scene_rows_take_their_own_second_order_gains(scenario, plant):
    q, v, _ = _random_states(scenario, 1, 4)[0]
    base = SceneCollisionConstraintConfig(influence_distance=0.08, tunnelling_check="off", drift="fixed_normal")
    stiff = SceneCollisionConstraintConfig(influence_distance=0.08, tunnelling_check="off", drift="fixed_normal",
                                           eta1=20.0, eta2=80.0)
    gains = VfiGains(eta=0.36, eta1=1.5, eta2=0.3)
    b0 = base.build(plant, build_context(scenario)).rows(None, StepState(0.0, q, v, 2, gains))
    b1 = stiff.build(plant, build_context(scenario)).rows(None, StepState(0.0, q, v, 2, gains))
    live = ~np.isnan(b0.measure)
    expected = 20.0 * b0.rate + 80.0 * (b0.D - b0.D_safe) + (b0.b - 1.5 * b0.rate - 0.3 * (b0.D - b0.D_safe))
    np.testing.assert_allclose(b1.b[live], expected[live], rtol=1e-9, atol=1e-12)
    with pytest.raises(ConfigError, match="eta1"):
        SceneCollisionConstraintConfig(eta1=20.0)
    with pytest.raises(ConfigError, match="eta1"):
        SceneCollisionConstraintConfig(eta1=1.0, eta2=1.0)


def test_filters_and_exclusions(scenario, plant):
    cfg = SceneCollisionConstraintConfig(exclude=[("chest", "l_upper_arm")], tunnelling_check="off")
    c = cfg.build(plant, build_context(scenario))
    names = set(c.row_names)
    assert not any("chest|l_upper_arm" in n or "l_upper_arm|chest" in n for n in names)
    assert any("chest|r_upper_arm" in n for n in names)
    # Adjacent links and the torso group are filtered by the model.
    for a, b in (("l_upper_arm", "l_forearm"), ("chest", "head"), ("l_forearm", "cup")):
        assert (a, b) not in c.body_pairs and (b, a) not in c.body_pairs
    c.set_state(scenario.initial_q())
    assert all({c._gid_body[p.id_A].name(), c._gid_body[p.id_B].name()} != {"chest", "l_upper_arm"}
               for p in c.query(0.5))
    # SceneGraph itself excludes the pair (the filter is applied to the scene's context).
    qo = c.plant.get_geometry_query_input_port().Eval(c._plant_context)
    raw = {frozenset((c._gid_body[p.id_A].name(), c._gid_body[p.id_B].name()))
           for p in qo.ComputeSignedDistancePairwiseClosestPoints(0.5)}
    assert frozenset(("chest", "l_upper_arm")) not in raw
    with pytest.raises(ConfigError, match="no_such_body"):
        SceneCollisionConstraintConfig(exclude=[("chest", "no_such_body")]).build(plant, build_context(scenario))
    with pytest.raises(ConfigError, match="influence_distance"):
        from_dict(SceneCollisionConstraintConfig, {"influence_distance": 0.01, "d_safe": 0.02})


def test_fixed_size_block_pads_inactive_rows(scenario, evaluator, plant):
    sizes = set()
    for q, v, _ in _random_states(scenario, 3, 2):
        for order in (1, 2):
            blk = evaluator.rows(None, StepState(0.0, q, v, order, VfiGains()))
            sizes.add(blk.A.shape)
            inactive = np.isnan(blk.measure)
            assert inactive.any() and (~inactive).any()
            assert np.all(blk.A[inactive] == 0.0) and np.all(blk.b[inactive] == 1.0)
            # Pair rows keep their names; feature rows are named after the feature they hold.
            k = evaluator._n_pair_rows
            assert blk.names[:k] == evaluator.row_names[:k] and len(blk.names) == evaluator.num_rows
            assert all(n == evaluator.row_names[k + j] or (n.startswith(f"{evaluator.name}[") and ": " in n)
                       for j, n in enumerate(blk.names[k:]))
    assert sizes == {(evaluator.num_rows, plant.num_velocities())}


def test_tunnelling_guard():
    assert tunnelling_margin(0.05, 0.01, 0.02, 0.5) == pytest.approx(0.03)
    assert tunnelling_margin(0.02, 0.01, 0.02, 1.0) < 0
    scenario = load_scenario("whole_body").replace(time_step=0.1)
    plant = make_controller_plant(scenario)
    cfg = SceneCollisionConstraintConfig(influence_distance=0.03, d_safe=0.01, max_closing_speed=0.5)
    with pytest.warns(UserWarning, match="influence_distance"):
        cfg.build(plant, build_context(scenario))
    with pytest.raises(ConfigError, match="influence_distance"):
        SceneCollisionConstraintConfig(influence_distance=0.03, d_safe=0.01, tunnelling_check="error").build(
            plant, build_context(scenario))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        SceneCollisionConstraintConfig(influence_distance=0.08, d_safe=0.01).build(plant, build_context(scenario))
    # The displacement bound with Δt gives the VFI row; without it the gain grows by 1/Δt.
    assert displacement_bound_rhs(np.array([0.1]), 2.0, 0.01)[0] == pytest.approx(0.2)
    assert displacement_bound_rhs(np.array([0.1]), 2.0, 0.01, scale_by_period=False)[0] == pytest.approx(20.0)


class _UnitMixedPlane(PlaneConstraint):
    """The peer-library bug: a per-step displacement bound whose right side lacks Δt."""

    period = 0.01

    def rows(self, data, step):
        blk = super().rows(data, step)
        blk.b[:] = displacement_bound_rhs(blk.D - blk.D_safe, step.gains.eta, self.period, scale_by_period=False)
        return blk


def _wall_run(unit_mixed: bool) -> np.ndarray:
    """Velocity control at 10 ms, large VFI eta, the cup base driven 5 cm into a wall (z = 0)."""
    base = load_scenario("cup_on_table")
    wall = {"kind": "plane", "name": "wall", "point": {"frame": "l_cup", "p": [0, 0, -0.05]}, "plane": {},
            "d_safe": 0.002}
    cc = from_dict(ControllerConfig, {
        "eta": 10.0, "vfi": {"eta": 20.0},
        "task": {"kind": "point_to_plane", "point": {"frame": "l_cup", "p": [0, 0, -0.05]}, "plane": {},
                 "target_distance": -0.05},
        "constraints": [wall]})
    scenario = base.replace(name="wall", time_step=0.01, duration=1.0, controller=cc, table=None)
    loop = build_closed_loop(scenario)
    if unit_mixed:
        ctrl = loop.controller
        ctrl.remove_constraint("wall")
        w = cc.constraints[0]
        ctrl.add_constraint(_UnitMixedPlane(w, w.point.resolve(ctrl.plant), w.plane.resolve(ctrl.plant)))
    sim = Simulator(loop.diagram)
    sim.Initialize()
    sim.AdvanceTo(scenario.duration)
    log = to_log(scenario, loop.logger.rows, 0.0, loop.controller)
    if not unit_mixed:
        assert not log.fallback.any()
    # (The unit-mixed row, once through the wall, asks for a retreat faster than the servos'
    # speed limit allows: it then also falls back — part of how that bug fails.)
    plant = make_controller_plant(scenario)
    ctx = plant.CreateDefaultContext()
    z = []
    for q in log.q:
        plant.SetPositions(ctx, q)
        z.append(plant.GetFrameByName("l_cup").CalcPoseInWorld(ctx).multiply([0.0, 0.0, -0.05])[2])
    return np.array(z)


def test_rate_bound_does_not_tunnel_but_unit_mixed_bound_does():
    # ηΔt = 0.2: the VFI row brings the point to d_safe and no further.
    z = _wall_run(False)
    assert z.min() >= 0.002 - 1e-6
    assert z[-1] == pytest.approx(0.002, abs=1e-4)
    # The unscaled displacement bound lets the distance drop by η·d̃ = 20·d̃ per step: it
    # overshoots through the wall.
    z_bug = _wall_run(True)
    assert z_bug.min() < -2e-3  # the docs' claim: more than 2 mm through the wall


# --------------------------------------------------------------------------- feature rows


def _feature_distances(evaluator, q, keys) -> dict:
    evaluator.set_state(q)
    return {f[6]: f[0] for f in evaluator.features.features({k[0] for k in keys}, np.inf)}


def test_feature_rows_jacobian_and_drift_match_finite_differences(scenario, plant):
    # A wide feature zone, so that many features of the random states are checked.
    evaluator = SceneCollisionConstraintConfig(influence_distance=0.08, d_safe=0.01, feature_zone=0.07,
                                               tunnelling_check="off").build(plant, build_context(scenario))
    rate_err, drift_err, drift_scale, n = [], [], [], 0
    for q, v, a in _random_states(scenario, 6, 4):
        live = evaluator._live_terms(q, v)
        slots = [i for i in live if i in evaluator.features.featured]
        if not slots:
            continue
        pair_distance = {i: live[i][0] for i in slots}
        d, J, drift, labels, fslots = evaluator.features.terms(q, v, slots, 40, True, evaluator.config.d_safe + evaluator.config.feature_zone, evaluator.config.fd_step, pair_distance)
        evaluator.set_state(q, v)
        keys = [f[6] for f in evaluator.features.features(slots, 0.08, 40, pair_distance)]
        assert [k[0] for k in keys] == fslots and len(labels) == len(d)
        h = 1e-5
        # Along the path q(t) = q + v t + ½ a t²: ḋ = J v and d̈ = J a + drift.
        F = [_feature_distances(evaluator, q + v * t + 0.5 * a * t * t, keys) for t in (-h, 0.0, h)]
        for j, key in enumerate(keys):
            if all(key in Fk for Fk in F):
                n += 1
                rate_err.append(abs((F[2][key] - F[0][key]) / (2 * h) - J[j] @ v))
                ddot = (F[2][key] - 2 * F[1][key] + F[0][key]) / h**2
                drift_err.append(abs(ddot - (J[j] @ a + drift[j])))
                drift_scale.append(abs(ddot))
    assert n > 30
    assert max(rate_err) < 1e-7  # each feature is smooth: no witness switches
    drift_err, drift_scale = np.array(drift_err), np.array(drift_scale)
    assert np.median(drift_err) < 1e-3 and np.mean(drift_err <= 1e-3 + 0.02 * drift_scale) > 0.95


def test_feature_rows_are_exact_distances_of_the_pair(scenario, evaluator):
    # The smallest feature of a separated pair is the pair's distance (SceneGraph's value may be
    # up to 1e-4 m larger: tests/test_shape_features.py).
    checked = 0
    for q, v, _ in _random_states(scenario, 6, 5):
        live = evaluator._live_terms(q, v)
        for i in [i for i in live if i in evaluator.features.featured and live[i][0] > 1e-4]:
            feats = evaluator.features.features([i], 0.1)
            assert feats[0][0] <= live[i][0] + 1e-9 and feats[0][0] >= live[i][0] - 1e-4
            checked += 1
    assert checked > 20


def test_feature_rows_hold_the_campaign_episode_that_crept():
    # Campaign episode 460889627 (velocity): with box stand-ins for the links, the left upper
    # arm's box rocked on the chest box between a vertex–face and an edge–edge witness and, with
    # SceneGraph's single witness row per pair, crept 1.9 mm below d_safe = 5 mm. The links are
    # the hulls of their collision meshes now, and the episode no longer rocks box on box (the
    # creep of a single witness row is tests/test_shape_pairs.py's cup against a wall); with the
    # feature rows it holds d_safe.
    from vfi_drake.runs.campaign import make_episode
    from vfi_drake.runs.closed_loop import run_closed_loop
    from vfi_drake.runs.referee import Referee

    sc, extra = make_episode(460889627, "both")
    sc = sc.replace(duration=4.0)
    loop, _ = run_closed_loop(sc, initial_velocity=extra["v0"])
    rows = loop.logger.rows
    verdict = Referee(sc).score(np.array([r[0] for r in rows]), np.array([r[1][:15] for r in rows]))
    assert verdict.worst["scene_collision"] > -1e-4


def test_batched_point_rows_are_drakes_per_body_jacobians(scenario, evaluator):
    """SceneKinematics' rows ``Σ n̂ᵀ J_p`` and ``Σ n̂ᵀ a_p`` (one Jacobian per branch, one bias
    call) equal Drake's per-body translational Jacobians and bias accelerations of the points,
    and its point rates equal ``n̂ᵀ(J_pA − J_pB) v``."""
    from pydrake.multibody.tree import JacobianWrtVariable

    plant, ctx, kin = evaluator.plant, evaluator._plant_context, evaluator.kinematics
    bodies = sorted({b for b in evaluator._gid_body.values() if b is not None}, key=lambda b: int(b.index()))
    rng = np.random.default_rng(8)
    W, jw = plant.world_frame(), JacobianWrtVariable.kV
    for q, v, _ in _random_states(scenario, 3, 5):
        evaluator.set_state(q, v)
        m = 40
        which = rng.integers(0, len(bodies), m)
        p_B = rng.normal(scale=0.05, size=(m, 3))
        n = rng.normal(size=(m, 3))
        rows = rng.integers(0, 12, m)
        slots = np.array([kin.slot(bodies[i]) for i in which])
        J, bias = kin.normal_rows(rows, slots, p_B, n, 12, with_bias=True)
        J0, _ = kin.normal_rows(rows, slots, p_B, n, 12)
        J_ref, bias_ref = np.zeros_like(J), np.zeros(12)
        for e in range(m):
            frame = bodies[which[e]].body_frame()
            Jp = plant.CalcJacobianTranslationalVelocity(ctx, jw, frame, p_B[e], W, W)
            ap = plant.CalcBiasTranslationalAcceleration(ctx, jw, frame, p_B[e], W, W)[:, 0]
            J_ref[rows[e]] += n[e] @ Jp
            bias_ref[rows[e]] += n[e] @ ap
        np.testing.assert_allclose(J, J_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(J0, J_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(bias, bias_ref, rtol=1e-9, atol=1e-12)
        X = [kin.pose(bodies[i]) for i in which]
        p_W = np.array([Xe[:3, :3] @ p + Xe[:3, 3] for Xe, p in zip(X, p_B)])
        np.testing.assert_allclose(kin.to_body(slots, p_W), p_B, atol=1e-14)
        half = m // 2
        rate = kin.point_rates(slots[:half], p_W[:half], slots[half:], p_W[half:], n[:half])
        J_A, _ = kin.normal_rows(np.arange(half), slots[:half], p_B[:half], n[:half], half)
        J_B, _ = kin.normal_rows(np.arange(half), slots[half:], p_B[half:], n[:half], half)
        np.testing.assert_allclose(rate, (J_A - J_B) @ v, rtol=0, atol=1e-12)
