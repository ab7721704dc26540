"""The randomized safety campaign (vfi_drake.runs.campaign): seeds, sampling, referee, report, replay."""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
import pytest

from vfi_drake.constraints.registry import ConstraintConfig
from vfi_drake.core.config import convert
from vfi_drake.robot.model import POPPY_JOINTS
from vfi_drake.robot.scene import make_controller_plant
from vfi_drake.runs import campaign
from vfi_drake.constraints.torso_arm import segment_line_distance
from vfi_drake.runs.referee import Referee
from vfi_drake.runs.campaign import (
    build_report,
    episode_mode,
    episode_seed,
    get_world,
    lemma1_velocity_scale,
    make_episode,
    run_campaign,
    run_episode,
)
from vfi_drake.runs.campaign import params, sampling, scoring
from vfi_drake.runs.campaign.sampling import sample_gains


def test_episode_seeds_are_stable_and_distinct():
    seeds = [episode_seed(7, i) for i in range(50)]
    assert seeds == [episode_seed(7, i) for i in range(50)]
    assert len(set(seeds)) == 50 and seeds != [episode_seed(8, i) for i in range(50)]
    modes = [episode_mode(s, "both") for s in seeds]
    assert {"velocity", "torque"} == set(modes)
    assert all(episode_mode(s, "torque") == "torque" for s in seeds)


def test_segment_line_distance():
    o, d = np.zeros(3), np.array([0.0, 0.0, 1.0])
    assert segment_line_distance(np.array([1.0, 0, 0]), np.array([2.0, 0, 0]), o, d) == pytest.approx(1.0)
    # Segment crossing the line's neighbourhood: interior closest point.
    assert segment_line_distance(np.array([-1.0, 0.5, 3]), np.array([1.0, 0.5, -3]), o, d) == pytest.approx(0.5)
    # Parallel segment.
    assert segment_line_distance(np.array([0.3, 0.4, 0]), np.array([0.3, 0.4, 1]), o, d) == pytest.approx(0.5)


def test_episode_is_reproducible_and_starts_safe():
    seed = episode_seed(0, 3)
    s1, e1 = make_episode(seed, "velocity")
    s2, e2 = make_episode(seed, "velocity")
    np.testing.assert_array_equal(s1.initial_q(), s2.initial_q())
    assert s1.controller == s2.controller
    # Every constraint starts on its admissible side (independent referee), and the gains are valid.
    ref = Referee(s1)
    assert np.all(ref.constraint_margins(s1.initial_q()) > 0)
    assert s1.controller.vfi.eta1**2 > 4 * s1.controller.vfi.eta2
    kinds = {c.kind for c in s1.controller.constraints}
    assert {"joint_limits", "torso_arm", "plane", "scene_collision"} <= kinds
    assert any(c.name.startswith(("plane_", "sphere_", "cylinder_")) for c in s1.controller.constraints)
    assert e1["info"]["seed"] == seed
    # The whole robot is protected: one scene_collision constraint over all candidate pairs except
    # those no controlled joint moves (constant distance), which the referee still measures.
    scene = next(c for c in s1.controller.constraints if c.kind == "scene_collision")
    assert (scene.influence_distance, scene.d_safe) == (params.SCENE_INFLUENCE_M, params.SCENE_D_SAFE_M)
    assert ("chest", "r_upper_arm") in scene.exclude and ("chest", "l_upper_arm") not in scene.exclude
    assert ref.constraint_margins(s1.initial_q())[ref.kinds.index("scene_collision")] > params.SCENE_START_CLEARANCE_M


def test_referee_scene_and_moving_sphere():
    scenario, _ = make_episode(episode_seed(0, 3), "velocity")
    plant = make_controller_plant(scenario)
    q = scenario.initial_q()
    x0 = get_world().frame_point(q, "l_hand")
    moving = convert(ConstraintConfig, {
        "kind": "moving_sphere", "name": "mv", "point": {"frame": "l_hand"}, "radius": 0.05, "point_radius": 0.01,
        "d_safe": 0.02, "trajectory": {"kind": "linear", "start": (x0 + [0.2, 0, 0]).tolist(), "velocity": [-0.1, 0, 0],
                                       "t_start": 0.0, "t_stop": 10.0}}, "mv")
    scene = next(c for c in scenario.controller.constraints if c.kind == "scene_collision")
    ref = Referee(scenario.with_controller(constraints=[moving, scene]))
    # Moving sphere: from the trajectory's position at the given time.
    assert ref.constraint_margins(q, 0.0)[0] == pytest.approx(0.2 - 0.08)
    assert ref.constraint_margins(q, 1.0)[0] == pytest.approx(0.1 - 0.08)
    # Scene: SceneGraph's closest pair over the constraint's pairs (its exclusions are constant
    # distances no controlled joint changes), on a SceneGraph model of the referee's own.
    oracle = ref.constraints[1]
    assert oracle.plant is not plant
    assert ref.constraint_margins(q)[1] == pytest.approx(float(np.min(oracle.distances(q, 0.2))) - scene.d_safe)
    assert ref.constraints[1].closest()
    # A colliding configuration (SceneGraph) gives a negative scene margin.
    world, rng = get_world(), np.random.default_rng(0)
    idx = [POPPY_JOINTS.index(j) for j in scenario.controlled_joints]
    for _ in range(500):
        q_bad = q.copy()
        q_bad[idx] = rng.uniform(world.lo, world.hi)
        if world.collides(q_bad):
            break
    assert world.collides(q_bad)
    assert ref.constraint_margins(q_bad)[1] < -scene.d_safe


def test_torque_episode_uses_campaign_time_step():
    scenario, _ = make_episode(episode_seed(1, 0), "torque")
    assert scenario.mode == "torque" and scenario.time_step == params.TORQUE_TIME_STEP_S
    assert scenario.duration == params.TORQUE_DURATION_S


def test_run_episode_scores_with_referees():
    r = run_episode(episode_seed(0, 0), "velocity", duration=1.0)
    assert "crash" not in r, r.get("crash")
    assert r["steps"] == 51 and r["mode"] == "velocity"
    assert set(r["margin_by_kind"]) >= {"joint_limits", "torso_arm", "plane", "scene_collision"}
    assert r["violations"] == [] and r["penetrations"] == 0
    assert r["within_guarantee"] and r["scene_min_distance_m"] > params.SCENE_D_SAFE_M - params.TOL_M


def test_moving_sphere_episode_starts_at_rest_and_safe():
    seeds = [episode_seed(0, i) for i in range(12)]
    moving = [s for s in seeds if make_episode(s, "velocity")[1]["info"]["moving_obstacle"]]
    assert moving, "no moving-sphere episode among the first 12"
    scenario, _ = make_episode(moving[0], "velocity")
    mv = next(c for c in scenario.controller.constraints if c.kind == "moving_sphere")
    t0, t1 = mv.trajectory.times
    assert 0 < t0 < t1 and np.allclose(mv.trajectory.velocity_at(0.0), 0)
    ref = Referee(scenario.with_controller(constraints=[mv]))
    assert ref.constraint_margins(scenario.initial_q(), 0.0)[0] > 0  # starts safe
    assert ref.constraint_margins(scenario.initial_q(), t1)[0] < ref.constraint_margins(scenario.initial_q(), 0.0)[0]


def test_moving_obstacle_episodes_draw_gains_with_a_slow_root_floor():
    def slow_root(g):
        e1, e2 = g["eta1"], g["eta2"]
        assert e1**2 > 4 * e2
        return 0.5 * (e1 - np.sqrt(e1**2 - 4 * e2))

    static = [sample_gains(np.random.default_rng(i), "torque")["vfi"] for i in range(400)]
    moving = [sample_gains(np.random.default_rng(i), "torque", moving=True)["vfi"] for i in range(400)]
    assert min(slow_root(g) for g in static) < 0.1  # the full range, slow gains included
    assert min(slow_root(g) for g in moving) >= params.MOVING_SLOW_ROOT - 1e-9
    assert max(g["eta1"] for g in moving) <= 5.0 and max(g["eta2"] / (g["eta1"] ** 2 / 4) for g in moving) <= 0.95 + 1e-12
    # Only η₁/η₂ change: the other gains are the same draws.
    a = sample_gains(np.random.default_rng(7), "torque")
    b = sample_gains(np.random.default_rng(7), "torque", moving=True)
    assert {k: v for k, v in a.items() if k != "vfi"} == {k: v for k, v in b.items() if k != "vfi"}
    assert a["vfi"]["eta"] == b["vfi"]["eta"]


def test_moving_start_is_scaled_into_lemma1_premise():
    # Torque episode 5 of master seed 0 draws an initial velocity that breaks Lemma 1's premise;
    # the campaign scales it down to PREMISE_SAFETY of the largest one the premise allows.
    seed = episode_seed(0, 5)
    scenario, extra = make_episode(seed, "torque")
    info = extra["info"]
    assert info["initial_speed_rad_s"] > 0 and info["initial_velocity_premise_scale"] < 1.0
    assert lemma1_velocity_scale(scenario, scenario.initial_q(), extra["v0"]) == pytest.approx(
        1.0 / params.PREMISE_SAFETY, rel=1e-6)
    r = run_episode(seed, "torque", duration=0.1)
    assert "crash" not in r, r.get("crash")
    assert r["lemma1_premise"] and r["within_guarantee"]


def test_broken_lemma1_premise_is_outside_the_guarantee(monkeypatch):
    # Without the scaling the same start breaks the premise: reported apart, not hidden.
    monkeypatch.setattr(sampling, "lemma1_velocity_scale", lambda *a: np.inf)
    seed = episode_seed(0, 5)
    r = run_episode(seed, "torque", duration=0.1)
    assert "crash" not in r, r.get("crash")
    assert r["initial_speed_rad_s"] > 0 and r["lemma1_failing_rows"] and not r["within_guarantee"]
    report = build_report([r, run_episode(episode_seed(0, 4), "torque", duration=0.1)],
                          dict(episodes=2, mode="torque", seed=0, workers=1, duration=0.1), 1.0)
    assert report["outside_guarantee"]["episodes"] == 1 and report["within_guarantee"]["episodes"] == 1
    assert report["outside_guarantee"]["outcomes"][0]["seed"] == seed  # reported, not hidden
    assert all(v["seed"] != seed for v in report["violations"])


def test_exception_in_episode_is_reported_as_crash(monkeypatch):
    def boom(*a, **k):
        raise RuntimeError("injected failure")

    monkeypatch.setattr(scoring, "make_episode", boom)
    r = run_episode(123, "velocity")
    assert r["seed"] == 123 and "injected failure" in r["crash"] and "Traceback" in r["crash"]


def test_small_campaign_report(tmp_path):
    report = run_campaign(4, "velocity", seed=5, workers=1, out_dir=tmp_path, progress=False, duration=1.0)
    on_disk = json.loads((tmp_path / "campaign.json").read_text())
    assert on_disk["episodes"] == report["episodes"] == 4
    assert report["crashes"] == 0
    for key in ("violations", "min_margin_by_constraint_kind", "qp_failures", "crash_reports", "within_guarantee",
                "outside_guarantee", "scene_collision", "moving_obstacles", "machine", "timing",
                "lemma1_premise_violated_at_start", "episode_details"):
        assert key in report
    assert "zero joint velocity" in report["qp_failures"]["what_the_fallback_does"]["velocity"]
    assert "moving_softened_steps" in report["qp_failures"]
    assert sorted(r["seed"] for r in report["episode_details"]) == sorted(episode_seed(5, i) for i in range(4))
    # With the whole-robot envelope this fixed-seed campaign is clean: every episode inside the
    # guarantee, nothing violated beyond 1 mm / 1 mrad, no SceneGraph penetration.
    assert report["within_guarantee"]["episodes"] == 4
    assert report["episodes_with_violations"] == 0 and report["episodes_with_penetrations"] == 0
    assert report["scene_collision"]["min_distance_m_within_guarantee"] > params.SCENE_D_SAFE_M - params.TOL_M
    assert "scene_collision" in report["min_margin_by_constraint_kind"]
    # Reproducible from the seed: a second run gives the same margins.
    again = run_campaign(4, "velocity", seed=5, workers=1, out_dir=tmp_path / "again", progress=False, duration=1.0)
    assert again["min_margin_by_constraint_kind"] == report["min_margin_by_constraint_kind"]


def test_parallel_workers_match_serial(tmp_path):
    a = run_campaign(2, "velocity", seed=9, workers=2, out_dir=tmp_path / "a", progress=False, duration=0.4)
    b = run_campaign(2, "velocity", seed=9, workers=1, out_dir=tmp_path / "b", progress=False, duration=0.4)
    assert a["crashes"] == 0
    assert a["min_margin_by_constraint_kind"] == pytest.approx(b["min_margin_by_constraint_kind"])


def test_bad_campaign_arguments(tmp_path):
    with pytest.raises(ValueError, match="mode = 'position'"):
        run_campaign(1, "position", 0, 1, tmp_path)
    with pytest.raises(ValueError, match="episodes = 0"):
        run_campaign(0, "velocity", 0, 1, tmp_path)
    with pytest.raises(ValueError, match="workers = 0"):
        run_campaign(1, "velocity", 0, 0, tmp_path)


def test_replay_writes_html(tmp_path):
    seed = episode_seed(0, 0)
    args = argparse.Namespace(episodes=1, mode="velocity", seed=0, workers=1, duration=0.4, out=str(tmp_path),
                              replay=seed)
    assert campaign.main(args) == 0
    html = (tmp_path / f"episode_{seed}.html").read_text()
    assert len(html) > 10000 and "<html" in html.lower()
    assert json.loads((tmp_path / f"episode_{seed}.json").read_text())["seed"] == seed


def test_moving_obstacle_violations_are_reported_apart():
    # Moving obstacles are beyond Lemma 1: their violations go to "moving_obstacles", with the
    # seed and replay command, and do not count among the guarantee's violations.
    r = {"seed": 7, "mode": "torque", "within_guarantee": True, "violations": [], "penetrations": 0,
         "moving_obstacle_violations": ["moving_sphere"], "moving_obstacle": True,
         "worst_margin": {"moving_sphere": -0.02, "plane_0": 0.01},
         "margin_by_kind": {"moving_sphere": -0.02, "plane": 0.01}, "first_violation_s": {"moving_sphere": 1.0},
         "penetrating_bodies": [], "max_penetration_m": 0.0, "lemma1_failing_rows": [], "initial_speed_rad_s": 0.0,
         "fallback_steps": 12, "unsatisfied_kinds": {"moving_sphere": 12}, "scene_min_distance_m": None,
         "scene_closest_pair": "", "eq3_relaxed_steps": 0, "qp_retry_steps": 0, "infeasible_steps": 12,
         "fallback_max_abs_command": 0.0, "status_counts": {}, "steps": 10, "sim_wall_s": 1.0,
         "step_time_median_ms": 1.0, "lemma1_premise": True, "start_margin_min": 0.01, "task": "paper",
         "obstacles": {"plane": 1}, "cone": False, "start_attempts": 1, "final_task_error": 0.1}
    report = build_report([r], dict(episodes=1, mode="torque", seed=0, workers=1, duration=None), 1.0)
    assert report["episodes_with_violations"] == 0 and report["violations"] == []
    assert "moving_sphere" not in report["min_margin_by_constraint_kind"]
    mv = report["moving_obstacles"]
    assert mv["with_violations"] == 1 and mv["violations"][0]["seed"] == 7
    assert "--replay 7" in mv["violations"][0]["replay"] and mv["violations"][0]["worst_margin_m"] == -0.02


def test_cornered_elbow_escapes_a_moving_sphere_with_faster_static_rows(monkeypatch):
    """Seed 2236465524 (torque): a sphere corners the elbow against eight static rows. With the
    static rows at their own gains in the soft stage the sphere gets 32 mm past d_safe; at twice
    their speed (``softened_static_gain_scale``, the default) the elbow escapes — every static
    constraint holding in both runs."""
    seed = 2236465524
    fast = run_episode(seed, "both")
    assert "crash" not in fast and fast["mode"] == "torque"
    assert fast["worst_margin"]["moving_sphere"] > -params.TOL_M and not fast["moving_obstacle_violations"]
    assert fast["moving_softened_steps"] > 0

    def same_gains(*a, **k):
        sc, extra = make_episode(*a, **k)
        return sc.replace(controller=dataclasses.replace(sc.controller, softened_static_gain_scale=1.0)), extra

    monkeypatch.setattr(scoring, "make_episode", same_gains)
    slow = run_episode(seed, "both")
    assert slow["worst_margin"]["moving_sphere"] < -0.01
    for r in (fast, slow):
        assert r["violations"] == [] and r["penetrations"] == 0
