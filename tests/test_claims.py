"""The docs' numeric claims that are neither rendered from an artefact (``docs/render.py``) nor
pinned by the test of the behaviour they describe: each test here names the claim it pins, and
its tolerance is the claim's own rounding.

Cheap by design: model queries and arithmetic on the scenarios' configuration, no closed-loop run.
"""

from __future__ import annotations

import math

import pytest

from vfi_drake.constraints.scene_collision import SceneCollisionConstraintConfig
from vfi_drake.constraints.scene_geometry import max_closing_speed_bound, tunnelling_margin
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.robot.scene import build_context, build_scene_model, make_controller_plant
from vfi_drake.runs.campaign import params
from vfi_drake.runs.campaign.world import get_world


@pytest.fixture(scope="module")
def whole_body():
    scenario = load_scenario("whole_body")
    return scenario, make_controller_plant(scenario)


def test_the_whole_body_scene_has_113_candidate_pairs(whole_body):
    """docs/collisions.md: "one row per candidate geometry pair (113 in the Poppy scene)"."""
    scenario, plant = whole_body
    cfg = next(c for c in scenario.controller.constraints if c.kind == "scene_collision")
    constraint = cfg.build(plant, build_context(scenario))
    assert len(constraint.body_pairs) == 113


def test_max_closing_speed_bound_is_the_documented_figure(whole_body):
    """docs/collisions.md: ``max_closing_speed_bound`` gives "27 m/s at 2 rad/s per joint for Poppy
    (all 15 joints)" — to the claim's rounding, 26.5 to 27.5 m/s."""
    scenario, plant = whole_body
    model = build_scene_model(scenario)
    inspector = model.query_object().inspector()
    bound = max_closing_speed_bound(model.plant, inspector, scenario.controlled_joints, 2.0)
    assert len(scenario.controlled_joints) == 15
    assert round(bound) == 27, bound


def test_the_campaign_safety_envelope_figures():
    """docs/reliability.md, "Safety envelope": "At the paper's pose the closest pairs are 22.2 mm
    apart (chest vs held right upper arm)", "the tunnelling margin is 0.045 m per period, i.e.
    2.25 m/s of closing speed at 50 Hz" and "The 13 body pairs that no controlled joint moves
    relative to each other"."""
    world = get_world()
    assert len(world.rigid_pairs) == 13
    base = world.base["velocity"]
    model = world.scene_model
    model.set_positions(base.initial_q())
    query = model.query_object()
    inspector = query.inspector()
    pairs = sorted((r.distance, sorted(inspector.GetName(inspector.GetFrameId(g)).split("::")[-1]
                                       for g in (r.id_A, r.id_B)))
                   for r in query.ComputeSignedDistancePairwiseClosestPoints(params.SCENE_INFLUENCE_M))
    distance, bodies = pairs[0]
    assert round(distance * 1e3, 1) == 22.2 and bodies == ["chest", "r_upper_arm"], pairs[:3]
    margin = params.SCENE_INFLUENCE_M - params.SCENE_D_SAFE_M
    assert round(margin, 4) == 0.045
    assert base.time_step == 0.02 and round(margin / base.time_step, 3) == 2.25
    # the constraint's own check agrees: 2.25 m/s and no acceleration leaves exactly no margin
    assert tunnelling_margin(params.SCENE_INFLUENCE_M, params.SCENE_D_SAFE_M, base.time_step, 2.25) == pytest.approx(0.0, abs=1e-12)


def test_a_drift_error_shifts_the_held_distance_by_e_over_eta2():
    """docs/collisions.md: with the paper's ``eta2 = 0.3`` a drift error shifts the held distance by
    "3.3 mm per 0.001 m/s²", and "the slow root (≈ 0.24 /s)"."""
    gains = load_scenario("cup_on_table_torque").controller.vfi
    assert (gains.eta1, gains.eta2) == (1.5, 0.3)
    assert round(1e-3 / gains.eta2 * 1e3, 1) == 3.3
    assert round((gains.eta1 - math.sqrt(gains.eta1 ** 2 - 4 * gains.eta2)) / 2, 2) == 0.24


def test_the_prism_of_a_cylinder_lies_at_most_half_a_millimetre_outside_it():
    """README ("Beyond the paper"): a cylinder's prism on its circumscribed polygon is "≤ 0.5 mm
    outside it"; ``tests/test_shape_features.py::test_a_cylinder_is_its_circumscribed_prism_within_the_excess``
    checks the prism against this bound."""
    from vfi_drake.core.shape_features import CYLINDER_EXCESS

    assert CYLINDER_EXCESS <= 0.5e-3


def test_the_cup_tilted_to_the_cone_puts_its_rim_2_5_mm_below_its_base():
    """README ("The experiment, as set up here"): the cup stops 5 mm above the table, since
    "touching within the 0.1 rad cone would otherwise put the tilted rim 2.5 mm into it" — the
    cup's radius times sin(φ_safe), to the claim's rounding."""
    from pydrake.geometry import Cylinder

    scenario = load_scenario("cup_on_table")
    model = build_scene_model(scenario)
    inspector = model.query_object().inspector()
    cup = model.plant.GetBodyByName("cup")
    shapes = [inspector.GetShape(g) for g in model.plant.GetCollisionGeometriesForBody(cup)]
    radius = next(s.radius() for s in shapes if isinstance(s, Cylinder))
    phi_safe = next(c.phi_safe for c in scenario.controller.constraints if c.kind == "cone")
    assert phi_safe == 0.1
    assert round(radius * math.sin(phi_safe) * 1e3, 1) == 2.5


def test_the_cups_prism_has_16_sides():
    """docs/collisions.md: the cylinder's prism within ``CYLINDER_EXCESS`` = 0.5 mm has "16 sides
    for the cup" (radius 25 mm, length 80 mm, ``models/cup.sdf``)."""
    from vfi_drake.core.shape_features import CYLINDER_EXCESS, cylinder_core

    assert CYLINDER_EXCESS == 0.5e-3
    core = cylinder_core(0.025, 0.08)
    assert len(core.vertices) == 2 * 16


def test_the_campaign_defaults_reliability_md_states():
    """docs/reliability.md, "Randomized campaign": "velocity episodes 5 s at 50 Hz; torque episodes
    2 s at 2 ms"; "in 35 % of the episodes a moving sphere"; starts "at least d_safe + 2 mm"
    from every scene pair; a moving start "scaled down where needed to 0.9 of the largest one that
    meets Lemma 1's premise"; "judged at 1 mm / 1e-3 rad"; the slow root "at least 1/s" with a
    moving obstacle; the soft stage's static rows "2" times faster (``softened_static_gain_scale``)."""
    from vfi_drake.control.config import ControllerConfig

    world = get_world()
    assert params.VELOCITY_DURATION_S == 5.0 and world.base["velocity"].time_step == 0.02
    assert params.TORQUE_DURATION_S == 2.0 and params.TORQUE_TIME_STEP_S == 0.002
    assert params.MOVING_FRACTION == 0.35
    assert params.SCENE_START_CLEARANCE_M == 0.002
    assert params.PREMISE_SAFETY == 0.9
    assert params.TOL_M == 1e-3 and params.TOL_RAD == 1e-3
    assert params.MOVING_SLOW_ROOT == 1.0
    assert ControllerConfig().softened_static_gain_scale == 2.0


def test_the_campaign_draws_within_the_ranges_reliability_md_states():
    """docs/reliability.md, "Random part": "1–4 random planes/spheres/cylinders", a moving sphere's
    "0.03–0.2 m/s mean speed" (its path's length over its duration, which is at least 50 ms), a moving torque start "up to
    0.5 rad/s a joint" — checked on the first 12 seeds of ``--seed 0 --mode both``, which draw
    both modes, moving spheres and moving starts."""
    from vfi_drake.runs.campaign.sampling import episode_seed, make_episode

    modes, speeds, starts = set(), [], []
    for index in range(12):
        scenario, drawn = make_episode(episode_seed(0, index), "both")
        info = drawn["info"]
        modes.add(info["mode"])
        static = sum(n for kind, n in info["obstacles"].items() if kind in ("plane", "sphere", "cylinder"))
        assert 1 <= static <= 4, info
        for c in scenario.controller.constraints:
            if c.kind == "moving_sphere":
                (t0, t1), (c0, c1) = c.trajectory.times, c.trajectory.positions
                speeds.append((math.dist(c0, c1), math.dist(c0, c1) / (t1 - t0)))
        if info["initial_speed_rad_s"] > 0:
            starts.append(max(abs(v) for v in drawn["v0"]))
    assert modes == {"velocity", "torque"} and speeds and starts
    # the path takes at least 50 ms, so only a path shorter than 0.2 m/s · 50 ms = 1 cm can be slower
    assert all(s <= 0.2 + 1e-9 and (s >= 0.03 - 1e-9 or length < 0.01) for length, s in speeds), speeds
    assert max(starts) <= 0.5 + 1e-9, starts


def test_the_experiment_as_the_readme_sets_it_up():
    """README, "The experiment, as set up here" and "Results": the chain is "5 torso joints + 4
    left-arm joints (9 DOF)"; the start has the "elbow 2° flexed, 3° from its 1° hyper-extension
    limit" and the shoulder at 2°; "the cup stops 5 mm above the table"; "Cup cone φ_safe = 0.1 rad;
    four lateral planes around a 10 cm × 10 cm target region, d_π,safe = 0.01 m"; "torso–forearm
    d_safe = 0.07 m"; velocity inputs "η = 0.36, λ = 0.01, 50 Hz"; torque "1 kHz, kd = η₁ = 1.5,
    kp = η₂ = 0.3", eq. 3's k = 10; the 15 rows of Sec. VI-D."""
    velocity, torque = load_scenario("cup_on_table"), load_scenario("cup_on_table_torque")
    torso = ("abs_y", "abs_x", "abs_z", "bust_y", "bust_x")
    joints = velocity.controlled_joints
    assert len(joints) == 9 and tuple(joints[:5]) == torso and all(j.startswith("l_") for j in joints[5:])
    plant = make_controller_plant(velocity)
    elbow = plant.GetJointByName("l_elbow_y")
    q0 = velocity.initial_positions
    assert round(math.degrees(q0["l_elbow_y"]), 6) == -2.0 and round(math.degrees(q0["l_shoulder_y"]), 6) == 2.0
    assert round(math.degrees(elbow.position_upper_limits()[0]), 6) == 1.0
    c = velocity.controller
    assert c.task.target_distance == 0.005
    by_name = {k.name: k for k in c.constraints}
    assert by_name["cup_cone"].phi_safe == 0.1 and by_name["torso_arm"].d_safe == 0.07
    planes = [by_name[f"lateral_{i}"] for i in range(1, 5)]
    assert all(p.d_safe == 0.01 for p in planes)
    xs = sorted(p.plane.p[0] for p in planes if p.plane.normal[0] != 0)
    ys = sorted(p.plane.p[1] for p in planes if p.plane.normal[1] != 0)
    assert round(xs[1] - xs[0], 6) == 0.1 and round(ys[1] - ys[0], 6) == 0.1
    assert (c.eta, c.damping, velocity.time_step) == (0.36, 0.01, 0.02)
    t = torque.controller
    assert torque.time_step == 0.001 and (t.kd, t.kp) == (1.5, 0.3) == (t.vfi.eta1, t.vfi.eta2) and t.k == 10.0
    # the 15 rows: the cone, four planes, one joint-limit row per controlled joint, torso–arm
    assert set(by_name) == {"cup_cone", "lateral_1", "lateral_2", "lateral_3", "lateral_4", "joint_limits", "torso_arm"}
    assert 1 + 4 + len(joints) + 1 == 15 and velocity.collision_protection is None
