"""Issue 16's whole-body benchmark against mink: the MJCF written from our scene is the same
model (forward kinematics, collision hulls, distances), and a short run writes the JSON with both
sides scored by our referee. No assertion here is on time."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
pytest.importorskip("mink")

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import mjcf_export  # noqa: E402
import whole_body  # noqa: E402
from pydrake.geometry import Role  # noqa: E402
from pydrake.multibody.tree import BodyIndex  # noqa: E402

from vfi_drake.robot.scenario import load_scenario  # noqa: E402

FK_TOL = 1e-9


@pytest.fixture(scope="module")
def exported():
    scenario = load_scenario("whole_body")
    mjcf, scene = mjcf_export.scenario_mjcf(scenario, whole_body.task_points(scenario))
    model = mjcf.model()
    return scenario, mjcf, scene, model


def _random_configurations(scene, n: int, seed: int = 0) -> np.ndarray:
    plant = scene.plant
    lo = np.asarray(plant.GetPositionLowerLimits(), float)
    hi = np.asarray(plant.GetPositionUpperLimits(), float)
    lo, hi = np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, plant.num_positions()))


def _mujoco_at(model, mjcf, q):
    data = mujoco.MjData(model)
    data.qpos[mjcf.qpos_index(model)] = q
    mujoco.mj_kinematics(model, data)
    return data


def test_mjcf_has_every_joint_body_and_collision_geometry(exported):
    _, mjcf, scene, model = exported
    plant = scene.plant
    inspector = scene.scene_graph.model_inspector()
    assert model.njnt == plant.num_positions() == len(mjcf.joints)
    assert model.nbody == plant.num_bodies()
    assert model.ngeom == len(inspector.GetAllGeometryIds(Role.kProximity)) == len(mjcf.geom_of)
    for name in mjcf.joints:
        j = plant.GetJointByName(name)
        jid = model.joint(name).id
        np.testing.assert_allclose(model.jnt_range[jid], [j.position_lower_limits()[0], j.position_upper_limits()[0]],
                                   rtol=0, atol=1e-15)


def test_mjcf_forward_kinematics_matches_the_plant(exported):
    """Every body, site and collision hull in the world, MuJoCo vs MultibodyPlant/SceneGraph, on
    random configurations within the joint limits."""
    _, mjcf, scene, model = exported
    plant, ctx = scene.plant, scene.plant_context
    inspector = scene.scene_graph.model_inspector()
    hulls = {gid: mjcf_export.hull_vertices(inspector.GetShape(gid)) for gid in mjcf.geom_of
             if model.geom(mjcf.geom_of[gid]).type == mujoco.mjtGeom.mjGEOM_MESH}
    assert hulls, "the robot's collision meshes are exported as meshes"
    for q in _random_configurations(scene, 20):
        scene.set_positions(q)
        data = _mujoco_at(model, mjcf, q)
        query = scene.query_object()
        for bi in range(1, plant.num_bodies()):
            body = plant.get_body(BodyIndex(bi))
            X = body.EvalPoseInWorld(ctx)
            bid = model.body(body.name()).id
            np.testing.assert_allclose(data.xpos[bid], X.translation(), rtol=0, atol=FK_TOL)
            np.testing.assert_allclose(data.xmat[bid].reshape(3, 3), X.rotation().matrix(), rtol=0, atol=FK_TOL)
        for sname, (fname, p) in mjcf.sites.items():
            X = plant.GetFrameByName(fname).CalcPoseInWorld(ctx)
            sid = model.site(sname).id
            np.testing.assert_allclose(data.site_xpos[sid], X.multiply(np.asarray(p, float)), rtol=0, atol=FK_TOL)
        for gid, gname in mjcf.geom_of.items():
            X_WG = query.GetPoseInWorld(gid)
            g = model.geom(gname)
            if gid in hulls:
                # MuJoCo re-centres a mesh in its own frame: compare the hull's vertices in the world.
                mid = int(g.dataid[0])
                a, n = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
                V_mj = data.geom_xpos[g.id] + model.mesh_vert[a:a + n] @ data.geom_xmat[g.id].reshape(3, 3).T
                V_dk = np.array([X_WG.multiply(v) for v in hulls[gid]])
                assert len(V_mj) == len(V_dk)
                gap = np.min(np.linalg.norm(V_dk[:, None, :] - V_mj[None, :, :], axis=2), axis=1)
                assert gap.max() < 1e-6, gname  # mesh vertices are stored as float32 in MuJoCo
            else:
                np.testing.assert_allclose(data.geom_xpos[g.id], X_WG.translation(), rtol=0, atol=FK_TOL)
                np.testing.assert_allclose(data.geom_xmat[g.id].reshape(3, 3), X_WG.rotation().matrix(),
                                           rtol=0, atol=FK_TOL)


def _hull_distance(VA: np.ndarray, VB: np.ndarray) -> float:
    """The exact distance between the convex hulls of two vertex sets: min ‖Σλᵢaᵢ − Σμⱼbⱼ‖ over
    the two simplices (a QP)."""
    from pydrake.solvers import MathematicalProgram, Solve

    prog = MathematicalProgram()
    lam, mu = prog.NewContinuousVariables(len(VA)), prog.NewContinuousVariables(len(VB))
    for w, n in ((lam, len(VA)), (mu, len(VB))):
        prog.AddBoundingBoxConstraint(0.0, 1.0, w)
        prog.AddLinearEqualityConstraint(np.ones((1, n)), [1.0], w)
    M = np.hstack([VA.T, -VB.T])
    prog.AddQuadraticCost(2.0 * M.T @ M, np.zeros(M.shape[1]), np.concatenate([lam, mu]), is_convex=True)
    result = Solve(prog)
    assert result.is_success()
    x = result.GetSolution(np.concatenate([lam, mu]))
    return float(np.linalg.norm(M @ x))


def test_mujoco_distances_match_scenegraph_on_the_protected_pairs(exported):
    """Separated protected pairs within 5 cm: MuJoCo's mj_geomDistance agrees with SceneGraph's
    distance to 50 µm and, for two hulls, with the exact hull-to-hull distance to 1 µm. SceneGraph's
    convex–convex distance is the looser one (it is off by up to ~15 µm here where MuJoCo is not):
    far below the referee's 1 mm tolerance."""
    scenario, mjcf, scene, model = exported
    inspector = scene.scene_graph.model_inspector()
    pairs = whole_body.protected_pairs(scenario, mjcf)
    gid_of = {name: gid for gid, name in mjcf.geom_of.items()}
    mesh = mujoco.mjtGeom.mjGEOM_MESH
    fromto = np.zeros(6)
    compared = exact = 0
    for q in _random_configurations(scene, 10, seed=1):
        scene.set_positions(q)
        query = scene.query_object()
        data = _mujoco_at(model, mjcf, q)
        for a, b in pairs:
            ga, gb = gid_of[a], gid_of[b]
            d_dk = query.ComputeSignedDistancePairClosestPoints(ga, gb).distance
            if not 1e-3 < d_dk < 0.05:
                continue
            d_mj = mujoco.mj_geomDistance(model, data, model.geom(a).id, model.geom(b).id, 0.2, fromto)
            assert abs(d_mj - d_dk) < 5e-5, (a, b, d_mj, d_dk)
            compared += 1
            if exact < 8 and model.geom(a).type == mesh and model.geom(b).type == mesh:
                VA, VB = ([query.GetPoseInWorld(g).multiply(v) for v in mjcf_export.hull_vertices(inspector.GetShape(g))]
                          for g in (ga, gb))
                assert abs(d_mj - _hull_distance(np.array(VA), np.array(VB))) < 1e-6, (a, b)
                exact += 1
    assert compared > 20 and exact > 0


def test_mink_collision_limit_covers_our_protected_pairs(exported):
    scenario, mjcf, _, _ = exported
    pairs = whole_body.protected_pairs(scenario, mjcf)
    run = whole_body.MinkRun(scenario, mjcf, pairs, "daqp")
    assert len(run.collision.geom_id_pairs) == len(pairs) == len(set(map(frozenset, pairs)))
    cfg = whole_body.scene_constraint(scenario)
    assert run.collision.minimum_distance_from_collisions == cfg.d_safe
    assert run.collision.collision_detection_distance == cfg.influence_distance


def test_our_side_is_the_closed_loop_of_vfi_drake_whole_body():
    """The benchmark steps our controller through its ports and integrates as the station does:
    the same trajectory as the closed loop ``vfi-drake whole-body`` simulates."""
    from vfi_drake.runs.closed_loop import simulate

    scenario = load_scenario("whole_body").replace(duration=0.1)
    log = simulate(scenario)
    ours = whole_body.OursRun(scenario, scenario.controller.qp.solver)
    whole_body.run_interleaved([ours], scenario.num_steps, scenario.time_step)
    np.testing.assert_allclose(np.array(ours.log.t), np.asarray(log.t), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.array(ours.log.q), np.asarray(log.q), rtol=0, atol=1e-12)


GOAL_KEYS = {"goal", "run", "ours_median_us", "peer_median_us", "ratio", "target", "status",
             "ours_min_distance_mm", "peer_min_distance_mm", "ours_penetrations", "peer_penetrations"}


def test_smoke_run_writes_the_json_with_both_sides_scored(tmp_path):
    out = tmp_path / "wb.json"
    steps = 5
    whole_body.main(["--duration", str(steps * 0.02), "--solvers", "daqp", "--mink-solvers", "daqp",
                     "--json", str(out), "--quiet"])
    rep = json.loads(out.read_text())
    assert rep["command"].startswith("python benchmarks/whole_body.py")
    assert rep["commit"]
    assert {"cpu", "load_avg_1min", "uptime_before", "uptime_after", "loadavg_before", "loadavg_after"} <= set(rep["machine"])
    assert rep["model_differences"]
    assert set(rep["runs"]) == {"ours/daqp", "mink/daqp"}
    for r in rep["runs"].values():
        assert r["steps"] == steps + 1
        assert r["step_us"]["n"] == steps - 1
        assert np.isfinite(r["min_distance_mm"]) and np.isfinite(r["mujoco_min_distance_mm"])
        assert abs(r["min_distance_mm"] - r["mujoco_min_distance_mm"]) < 1e-2
        assert r["penetration_steps"] >= 0
    (g,) = rep["goals"]
    assert GOAL_KEYS <= set(g)
    cpu = [rep["runs"][k]["step_cpu_us"]["median"] for k in ("ours/daqp", "mink/daqp")]
    assert g["cpu_ratio"] == pytest.approx(cpu[0] / cpu[1])
    assert isinstance(g["ours_violated"], str) and isinstance(g["peer_violated"], str)
    assert g["run"] == "ours/daqp vs mink/daqp" and g["status"] in {"met", "not met"}
    assert g["ratio"] == pytest.approx(g["ours_median_us"] / g["peer_median_us"])
    assert g["ours_min_distance_mm"] == rep["runs"]["ours/daqp"]["min_distance_mm"]
    assert g["peer_min_distance_mm"] == rep["runs"]["mink/daqp"]["min_distance_mm"]
