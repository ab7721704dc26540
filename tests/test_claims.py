"""The docs' numeric claims that are neither rendered from an artefact (``docs/render.py``) nor
pinned by the test of the behaviour they describe: each test here names the claim it pins, and
its tolerance is the claim's own rounding.

Cheap by design: model queries and arithmetic on the scenarios' configuration, no closed-loop run.
"""

from __future__ import annotations

import math
from pathlib import Path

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
    """docs/reliability.md, "Safety envelope": "torso–forearm with d_safe 0.07 m", every pair
    "within 0.05 m" keeping "d_safe = 5 mm"; "At the paper's pose the closest pairs are 22.2 mm
    apart (chest vs held right upper arm)", "the tunnelling margin is 0.045 m per period, i.e.
    2.25 m/s of closing speed at 50 Hz" and "The 13 body pairs that no controlled joint moves
    relative to each other"; the HTML report's "ten episodes closest to a violation"."""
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
    assert (params.SCENE_INFLUENCE_M, params.SCENE_D_SAFE_M) == (0.05, 0.005)  # "within 0.05 m", "d_safe = 5 mm"
    assert round(margin, 4) == 0.045
    assert base.time_step == 0.02 and round(margin / base.time_step, 3) == 2.25
    from vfi_drake.runs.campaign.html_report import WORST_LISTED
    from vfi_drake.runs.campaign.sampling import episode_seed, make_episode

    scenario, _ = make_episode(episode_seed(0, 0), "both")
    by_kind = {c.kind: c for c in scenario.controller.constraints}
    assert by_kind["torso_arm"].d_safe == 0.07
    assert (by_kind["scene_collision"].influence_distance, by_kind["scene_collision"].d_safe) == (0.05, 0.005)
    assert WORST_LISTED == 10  # "The HTML report": "the ten episodes closest to a violation"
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
    """docs/reliability.md, "Random part": "1–4 random planes/spheres/cylinders near the hand, cup
    or elbow"; a moving sphere that "starts at rest 2–12 cm beyond a robot point's safe distance",
    moves "at 0.03–0.2 m/s mean speed" (its path's length over its duration, which is at least
    50 ms) "stopping up to 6 cm past the point's initial safe boundary"; a moving torque start "up
    to 0.5 rad/s a joint" before its scaling into the premise. Every drawn value must lie in its
    stated range and the draws must come within a tenth of the range of both ends (of the upper
    one for "up to"), so a sampler constant that changes fails here.

    The obstacles and moving spheres are drawn 300 times by the sampler's own functions
    (``sample_obstacles``, ``sample_moving_sphere``, which ``make_episode`` calls), from generators
    seeded with the first 300 episode seeds of ``--seed 0``, at the paper's start pose (the ranges
    do not depend on the start); the start velocities from whole episodes (``make_episode``): the
    torque ones among the first 40 of ``--seed 0``, whose obstacle counts are checked too."""
    import numpy as np

    from vfi_drake.runs.campaign.params import ROBOT_POINTS
    from vfi_drake.runs.campaign.sampling import (episode_mode, episode_seed, make_episode, sample_moving_sphere,
                                                  sample_obstacles)

    def spans(values, lo, hi, upper_only=False):
        """Inside [lo, hi] and within a tenth of the range of hi (and of lo)."""
        tenth = (hi - lo) / 10
        return (min(values) >= lo - 1e-9 and max(values) <= hi + 1e-9 and max(values) >= hi - tenth
                and (upper_only or min(values) <= lo + tenth))

    world = get_world()
    q0 = world.base["velocity"].initial_q()
    seeds = [episode_seed(0, index) for index in range(300)]
    counts, kinds, points = [], set(), set()
    for seed in seeds:
        obstacles = sample_obstacles(np.random.default_rng([seed, 2]), world, q0)
        counts.append(len(obstacles))
        kinds |= {o["kind"] for o in obstacles}
        points |= {o["point"]["frame"] for o in obstacles}
    assert set(counts) == {1, 2, 3, 4} and kinds == {"plane", "sphere", "cylinder"}
    assert points == {"l_hand", "l_cup", "l_elbow"} == {frame for frame, _, _ in ROBOT_POINTS.values()}

    frames = {(frame, tuple(p)): (frame, p) for frame, p, _ in ROBOT_POINTS.values()}
    gaps, pushes, speeds = [], [], []
    for seed in seeds:
        rng = np.random.default_rng([seed, 3])
        rng.random()  # the draw that decides whether the episode gets the sphere (MOVING_FRACTION)
        (sphere,) = sample_moving_sphere(rng, world, q0, params.VELOCITY_DURATION_S)
        x0 = world.frame_point(q0, *frames[(sphere["point"]["frame"], tuple(sphere["point"]["p"]))])
        (t0, t1), (c0, c1) = sphere["trajectory"]["times"], sphere["trajectory"]["positions"]
        c0, c1 = np.asarray(c0), np.asarray(c1)
        safe = sphere["radius"] + sphere["point_radius"] + sphere["d_safe"]
        u = (c0 - x0) / np.linalg.norm(c0 - x0)
        gaps.append(np.linalg.norm(c0 - x0) - safe)
        pushes.append(safe - (c1 - x0) @ u)
        np.testing.assert_allclose(np.cross(c1 - x0, u), 0.0, atol=1e-12)  # straight toward the point
        assert t1 - t0 >= 0.05 - 1e-12
        if t1 - t0 > 0.05 + 1e-9:  # the speed drawn; a path held to 50 ms is slower
            speeds.append(np.linalg.norm(c1 - c0) / (t1 - t0))
    assert spans(gaps, 0.02, 0.12), (min(gaps), max(gaps))
    assert spans(pushes, 0.0, 0.06), (min(pushes), max(pushes))
    assert spans(speeds, 0.03, 0.2), (min(speeds), max(speeds))

    starts = []
    for seed in (s for s in seeds[:40] if episode_mode(s, "both") == "torque"):
        _, drawn = make_episode(seed, "both")
        info = drawn["info"]
        assert 1 <= sum(n for kind, n in info["obstacles"].items() if kind in ("plane", "sphere", "cylinder")) <= 4
        if info["initial_speed_rad_s"] > 0:
            shrink = min(1.0, params.PREMISE_SAFETY * info["initial_velocity_premise_scale"])
            assert np.max(np.abs(drawn["v0"])) <= 0.5 * shrink + 1e-9
            starts.append(np.max(np.abs(drawn["v0"])) / shrink)  # the joint velocity as drawn
    assert len(starts) >= 3 and spans(starts, 0.0, 0.5, upper_only=True), starts


def test_the_campaign_draws_half_of_each_mode_and_half_the_torque_starts_moving():
    """docs/reliability.md: with ``--mode both`` "each episode's mode is drawn from its seed
    (about half each)" — 45–55 % velocity over the first 2000 seeds of ``--seed 0`` — and "half the
    torque episodes start moving" (``MOVING_START_FRACTION``)."""
    from vfi_drake.runs.campaign.sampling import episode_mode, episode_seed

    velocity = sum(episode_mode(episode_seed(0, index), "both") == "velocity" for index in range(2000))
    assert 0.45 <= velocity / 2000 <= 0.55, velocity
    assert params.MOVING_START_FRACTION == 0.5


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


ROOT = Path(__file__).resolve().parents[1]


def markdown_table(rel: str, heading: str) -> list[list[str]]:
    """The cells of the first table after ``heading`` in ``rel`` (header row and rule dropped)."""
    text = (ROOT / rel).read_text()
    rows = []
    for line in text[text.index(heading):].splitlines()[1:]:
        if line.startswith("|"):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif rows:
            break
    return rows[2:]


def test_the_hardware_config_table_in_hardware_md_is_hardware_configs_defaults():
    """docs/hardware.md, "`HardwareConfig` fields (defaults)": every field of ``HardwareConfig``
    is listed, in order, with its default; the servos' no-load speeds "MX-64 8.2, MX-28 7.0,
    AX-12 6.2 rad/s" are ``SERVO_MAX_SPEED_RAD_S``; "(80 ms at 50 Hz)" is ``stale_after_s``; the
    bus's "50 Hz loop" (README) runs at ``control_rate_hz``."""
    import dataclasses

    from vfi_drake.robot.hardware.config import HardwareConfig
    from vfi_drake.robot.hardware.motors import SERVO_MAX_SPEED_RAD_S

    rows = markdown_table("docs/hardware.md", "### `HardwareConfig` fields (defaults)")
    fields = [f for f in dataclasses.fields(HardwareConfig) if f.init]
    assert [r[0].strip("`") for r in rows] == [f.name for f in fields]
    cfg = HardwareConfig()
    for (name, default, meaning), f in zip(rows, fields):
        value = getattr(cfg, f.name)
        if isinstance(value, str):
            assert default == f'`"{value}"`', name
        elif isinstance(value, bool) or value is None:
            assert default == str(value), name
        else:
            assert float(default) == value, name
    assert SERVO_MAX_SPEED_RAD_S == {"MX-64": 8.2, "MX-28": 7.0, "AX-12": 6.2}
    # README and hardware.md: "15 Dynamixel servos" (the emulator's too: it builds them from this table)
    from vfi_drake.robot.hardware.motors import POPPY_UPPER_BODY_MOTORS

    assert len(POPPY_UPPER_BODY_MOTORS) == 15
    assert round(cfg.stale_after_s * 1e3) == 80 and cfg.control_rate_hz == 50


def test_the_controller_defaults_the_readme_states():
    """README: "`g_error_gain = 0.3 = k_p` by default"; "`max_joint_acceleration·Δt` (50 rad/s²
    by default)"; `controller.discrete_correction` and `vfi.braking` "default on"; the static rows
    "at twice their gains" in the soft stage; "Failure behaviour": every solve checked to
    "≤ 1e-6 relative", the retry solver Clarabel and the default solver "Drake's OSQP"; "below
    `‖l_a × l_b‖ < 1e-6` the parallel formula"; live page: amber within "3 cm for metres, 0.05 rad
    for angles"; the torque experiment's "30 s run"; "the default 5 mm protection" (and
    docs/collisions.md's influence 3 cm)."""
    from vfi_drake.control.config import ControllerConfig
    from vfi_drake.control.qp import QpConfig
    from vfi_drake.core.geometry import PARALLEL_EPS
    from vfi_drake.core.vfi import VfiGains
    from vfi_drake.robot.scenario import CollisionProtectionConfig
    from vfi_drake.runs.drawing import INFLUENCE_BY_UNIT

    c = ControllerConfig()
    assert c.g_error_gain == 0.3 == c.kp
    assert c.max_joint_acceleration == 50.0
    assert c.discrete_correction is True and VfiGains(eta1=1.5, eta2=0.3).braking is True
    assert c.softened_static_gain_scale == 2.0 and c.soften_moving_on_infeasible and c.relax_eq3_on_infeasible
    qp = QpConfig()
    assert qp.tolerance == 1e-6 and qp.retry_solver == "clarabel" and qp.solver == "osqp"
    assert PARALLEL_EPS == 1e-6
    assert INFLUENCE_BY_UNIT == {"m": 0.03, "rad": 0.05}
    assert load_scenario("cup_on_table_torque").duration == 30.0
    protection = CollisionProtectionConfig()
    assert (protection.d_safe, protection.influence_distance) == (0.005, 0.03)


def test_the_whole_body_scenario_as_the_docs_state_it():
    """README ("Whole upper body") and docs/collisions.md ("Whole upper body"): "all 15
    joints", d_safe = 10 mm, influence 6 cm, one `multi` task, the cup "to 2 cm above the table",
    the right-hand target "(0.12, −0.12, 0.06) m", "12 s" runs, velocity at 50 Hz and the torque
    variant "1 kHz, `drift: hybrid`, `eta1: 20`, `eta2: 80` on the collision rows", the paper's
    gains 1.5/0.3 elsewhere. (``tests/test_whole_body.py`` pins its "6 s torque" run and the "2 cm"
    of the hands.)"""
    velocity, torque = load_scenario("whole_body"), load_scenario("whole_body_torque")
    assert len(velocity.controlled_joints) == 15 and (velocity.duration, velocity.time_step) == (12.0, 0.02)
    assert (torque.duration, torque.time_step) == (12.0, 0.001)
    task = velocity.controller.task
    assert task.kind == "multi"
    table, hand = task.tasks
    assert table.target_distance == 0.02 and tuple(hand.target) == (0.12, -0.12, 0.06)
    for scenario in (velocity, torque):
        scene = next(c for c in scenario.controller.constraints if c.kind == "scene_collision")
        assert (scene.d_safe, scene.influence_distance) == (0.01, 0.06)
    scene = next(c for c in torque.controller.constraints if c.kind == "scene_collision")
    assert (scene.drift, scene.eta1, scene.eta2) == ("hybrid", 20.0, 80.0)
    assert (torque.controller.vfi.eta1, torque.controller.vfi.eta2) == (1.5, 0.3)


def test_the_scene_collision_defaults_collisions_md_states():
    """docs/collisions.md: "`hybrid` (default)" drift, `jump_tolerance` "(1e-4 m / rad)", `feature_zone` "(default 1 cm: what
    another feature can close in a period at 0.5 m/s and 50 Hz)", `feature_rows` "(default 16)",
    `max_closing_speed` "(m/s, default 0.5)", and a half-space as "a box 2 m wide and 1 m deep below
    its surface"."""
    from vfi_drake.robot.obstacles import HALF_SPACE_EXTENT, HalfSpaceShapeConfig

    c = SceneCollisionConstraintConfig(name="x")
    assert c.drift == "hybrid"
    assert c.jump_tolerance == 1e-4 and c.feature_rows == 16 and c.max_closing_speed == 0.5
    assert c.feature_zone == 0.01 == round(0.5 * 0.02, 12)
    assert HALF_SPACE_EXTENT == 2.0
    box, offset = HalfSpaceShapeConfig().make(), HalfSpaceShapeConfig().offset()
    assert (box.width(), box.depth(), box.height()) == (2.0, 2.0, 1.0)
    assert tuple(offset.translation()) == (0.0, 0.0, -0.5)  # its top face is the surface


def test_the_requirements_the_docs_state():
    """README: "Python ≥ 3.11"; docs/reliability.md: Ray "(Ray ≥ 2.61)"; docs/hardware.md: the
    `poppy` extra `pypot>=5.0.2,<6`; benchmarks/README.md: "Drake 1.51" (the oldest Drake the
    package accepts)."""
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["requires-python"] == ">=3.11"
    assert "drake>=1.51" in project["dependencies"]
    extras = project["optional-dependencies"]
    assert extras["cluster"] == ["ray>=2.61"] and extras["poppy"] == ["pypot>=5.0.2,<6"]


@pytest.mark.parametrize("rel, heading", [("README.md", "3. **Read the outcome**"),
                                          ("docs/hardware.md", "### Outcomes and exit codes")])
def test_the_hardware_outcome_tables_give_the_runs_exit_codes(rel, heading):
    """README ("Hardware") and docs/hardware.md ("Outcomes and exit codes"): each outcome's exit
    code is ``hardware_run.EXIT_CODES``'s (1 instead where a constraint was violated: completed,
    degraded, bus_lost); "older than 4 periods" / "1 s" are ``HardwareConfig``'s
    ``stale_after_periods`` and ``bus_lost_after_s``; the warnings' example "`l_elbow_y (id 44)`"
    (both files) is the motor table's id."""
    import re

    from vfi_drake.robot.hardware.config import HardwareConfig
    from vfi_drake.runs.hardware_run import EXIT_CODES

    rows = markdown_table(rel, heading)
    codes = {r[0].strip("`"): r[-1] for r in rows}
    assert set(codes) == set(EXIT_CODES)
    for outcome, cell in codes.items():
        numbers = [int(n) for n in re.findall(r"\d+", cell)]
        assert numbers[0] == EXIT_CODES[outcome], (outcome, cell)
        assert numbers[1:] == ([1] if outcome in ("completed", "degraded", "bus_lost") else []), (outcome, cell)
    cfg = HardwareConfig()
    assert cfg.stale_after_periods == 4.0 and cfg.bus_lost_after_s == 1.0 and cfg.control_rate_hz == 50.0
    from vfi_drake.robot.hardware.motors import POPPY_UPPER_BODY_MOTORS

    assert POPPY_UPPER_BODY_MOTORS["l_elbow_y"].dxl_id == 44


def test_the_models_meshes_are_as_the_readme_counts_them():
    """README ("Models and attribution"): "the 16 links' visual meshes (decimated to ≤ 1500
    triangles) and their low-poly collision ("respondable") meshes"."""
    meshes = ROOT / "models" / "meshes"
    visual = sorted(meshes.glob("*_visual.obj"))
    respondable = sorted(meshes.glob("*_respondable.obj"))
    assert len(visual) == 16 == len(respondable)
    assert [p.name.replace("_visual", "") for p in visual] == [p.name.replace("_respondable", "") for p in respondable]
    for path in visual:
        assert sum(line.startswith("f ") for line in path.read_text().splitlines()) <= 1500, path.name


def test_the_hardware_figures_hardware_md_states():
    """docs/hardware.md: the hardware scenario is "`base: cup_on_table.yaml` (the velocity CQP at
    50 Hz)" and `--duration` "overrides the scenario's (20 s)"; the ports `command` (15), `state`
    (30) and the 7-vector `status`; the driver "sets niceness −10"; the start-up line "is sampled
    every 0.02 rad"; connect tries SYNC_READ "3 tries"; the driver retries a silent servo and
    reads the torque state back "every 10 cycles"; "`r_elbow_y = 0` is 1° from its stop, so it
    starts at 0.0025 rad"; the emulator's
    "4096 ticks over 360° for the MX, 1024 over 300° for the AX-12", its "time constant 30 ms" and
    the id its USB2AX answers SYNC_READ from (0xFD);
    and "The CQP moves both joints (−0.20 and −0.15 rad in the first 5 s)" (abs_x, bust_x) —
    the first 5 s of the hardware scenario, simulated."""
    import inspect
    import sys

    import numpy as np

    from vfi_drake.robot.hardware.config import HardwareStatus
    from vfi_drake.robot.hardware.driver import NICE, DxlLink
    from vfi_drake.robot.hardware.path import PathChecker
    from vfi_drake.robot.model import POPPY_JOINTS
    from vfi_drake.runs.closed_loop import simulate

    hardware = load_scenario("cup_on_table_hardware")
    assert hardware.mode == "velocity" and hardware.controller.constrained and hardware.time_step == 0.02
    assert hardware.duration == 20.0 and HardwareStatus.SIZE == 7 and len(POPPY_JOINTS) == 15
    import dataclasses

    from vfi_drake.robot.hardware.exchange import DriverSettings

    defaults = {f.name: f.default for f in dataclasses.fields(DriverSettings)}
    assert defaults["probe_every"] == 10 == defaults["verify_every"]  # "every 10 cycles"
    plant = make_controller_plant(hardware)
    lower = plant.GetJointByName("r_elbow_y").position_lower_limits()[0]
    assert hardware.initial_positions.get("r_elbow_y", 0.0) == 0.0 and round(math.degrees(lower), 6) == -1.0
    from vfi_drake.robot.hardware.config import HardwareConfig

    assert round(lower + HardwareConfig().limit_margin_rad, 4) == 0.0025  # "so it starts at 0.0025 rad"
    assert NICE == -10 and inspect.signature(DxlLink.sync_read_works).parameters["tries"].default == 3
    assert inspect.signature(PathChecker.new_contacts).parameters["max_step_rad"].default == 0.02
    sys.path.insert(0, str(ROOT / "tests"))
    try:
        from dynamixel_emulator import ADAPTER_ID, MODELS, Servo
    finally:
        sys.path.remove(str(ROOT / "tests"))
    assert (MODELS["MX-28"].ticks, MODELS["MX-28"].range_deg) == (4096, 360.0) == (MODELS["MX-64"].ticks, MODELS["MX-64"].range_deg)
    assert (MODELS["AX-12"].ticks, MODELS["AX-12"].range_deg) == (1024, 300.0)
    assert inspect.signature(Servo).parameters["tau_s"].default == 0.03
    assert ADAPTER_ID == 0xFD  # the adapters table: the emulated USB2AX "answers from id 0xFD"
    log = simulate(hardware.replace(duration=5.0))
    moved = {j: log.q[-1, POPPY_JOINTS.index(j)] - log.q[0, POPPY_JOINTS.index(j)] for j in ("abs_x", "bust_x")}
    assert {j: round(float(v), 2) for j, v in moved.items()} == {"abs_x": -0.20, "bust_x": -0.15}, moved
    assert np.all(np.isfinite(log.q))


def test_the_readme_task_table_gives_each_kinds_rows():
    """README, "Tasks": the table's "rows" column — `point_to_plane` 1, `point_position` 3, `pose`
    6, `orientation` 3, `relative_pose` 6, `posture` n (one per named joint), `com` 3, `line` 1, and
    the stacks Σ of their members — and every kind the code has is in it."""
    from vfi_drake import TASK_KINDS
    from vfi_drake.core.config import from_dict
    from vfi_drake.control.tasks.registry import KINDS

    rows = {r[0].strip("`"): r[1] for r in markdown_table("README.md", "\n## Tasks\n")}
    assert set(rows) == set(TASK_KINDS)
    plant = make_controller_plant(load_scenario("cup_on_table"))
    point = {"frame": "l_cup", "p": [0.0, 0.0, -0.05]}
    examples = {
        "point_to_plane": {"point": point, "plane": {"frame": "world", "normal": [0, 0, 1], "p": [0, 0, 0]},
                           "target_distance": 0.0},
        "point_position": {"point": {"frame": "r_hand"}, "target": [0.1, -0.2, 0.1]},
        "pose": {"frame": "l_cup", "xyz": [0.1, -0.3, 0.1], "rpy": [0, 0, 0]},
        "orientation": {"frame": "l_hand", "rpy": [0, 0, 0]},
        "relative_pose": {"frame": "r_hand", "relative_to": "l_cup", "xyz": [0, -0.15, 0.02], "rpy": [0, 0, 0]},
        "posture": {"positions": {"abs_y": 0.0, "bust_x": 0.0}},
        "com": {"xyz": [0.0, 0.0, 0.2]},
        "line": {"frame": "l_cup", "axis": [0, 0, 1], "direction": [0, 0, 1]},
    }
    assert set(examples) == set(KINDS)
    for kind, data in examples.items():
        size = from_dict(KINDS[kind], data, kind).build(plant).size
        assert rows[kind] == ("n" if kind == "posture" else str(size)), (kind, size)
        if kind == "posture":
            assert size == len(data["positions"])
    assert rows["multi"] == rows["priorities"] == "Σ"


def test_the_status_codes_and_the_fault_table_figures():
    """README ("Failure behaviour"): on a failed solve "`status` becomes 1", a non-finite state
    "gives status 2"; docs/reliability.md's fault table: "status 0" / "status 1" / "Status 2", and
    for the control period ten times the tuned one "η·Δt = 0.072" (the paper's η = 0.36 at the
    row's `time_step: 0.2`). The outcomes themselves are ``tests/test_faults.py``'s."""
    from vfi_drake.control.diagnostics import STATUS_FALLBACK, STATUS_NONFINITE, STATUS_OK

    assert (STATUS_OK, STATUS_FALLBACK, STATUS_NONFINITE) == (0, 1, 2)
    velocity = load_scenario("cup_on_table")
    assert velocity.time_step == 0.02 and round(velocity.controller.eta * 10 * velocity.time_step, 3) == 0.072


def test_the_wall_in_front_of_the_cup_is_14_2_mm_away():
    """docs/collisions.md, "the cup against a wall": "the table stood on edge 14.2 mm in front of
    the cup" — SceneGraph's distance of the cup to that box at the start of
    ``tests/test_shape_pairs.py::test_the_cup_against_a_wall_holds_still`` (its table pose and size,
    the paper's start pose), to the claim's rounding."""
    from vfi_drake.robot.scenario import load_scenario_data, scenario_from_dict

    data = load_scenario_data("cup_on_table")
    data["table"] = {"pose": {"xyz": [0.105, -0.424, 0.22], "rpy": [-math.pi / 2, 0.0, 0.0]}, "size": [0.40, 0.30, 0.02]}
    scenario = scenario_from_dict(data)
    model = build_scene_model(scenario)
    model.set_positions(scenario.initial_q())
    query = model.query_object()
    inspector = query.inspector()
    gaps = {frozenset(inspector.GetName(inspector.GetFrameId(g)).split("::")[-1] for g in (r.id_A, r.id_B)): r.distance
            for r in query.ComputeSignedDistancePairwiseClosestPoints(0.05)}
    assert round(gaps[frozenset(("cup", "table_top"))] * 1e3, 1) == 14.2, gaps


def test_the_campaign_executors_as_reliability_md_states(monkeypatch):
    """docs/reliability.md, "Executors": `local` with "W = 1: in the calling process"; `ray`: "Ray
    tasks of one CPU each", a local instance "with W CPUs", and "A task whose worker dies is
    retried once". Ray's own calls are recorded by a stand-in module, so no Ray instance starts."""
    import sys
    import types

    from vfi_drake.runs.campaign.executors import RayExecutor, SerialExecutor, make_executor

    assert isinstance(make_executor("local", 1), SerialExecutor)
    calls = {}
    fake = types.ModuleType("ray")
    fake.init = lambda **kw: calls.setdefault("init", kw)
    fake.remote = lambda **kw: calls.setdefault("remote", kw) and (lambda fn: fn)
    fake.is_initialized = lambda: False
    monkeypatch.setitem(sys.modules, "ray", fake)
    RayExecutor(3, None)
    assert calls["init"]["num_cpus"] == 3 and calls["init"]["address"] == "local"
    assert calls["remote"] == {"num_cpus": 1, "max_retries": 1}


def test_the_driver_sets_a_return_delay_of_0():
    """docs/hardware.md, "At connect the driver also ... checks the EEPROM angle limits against the
    motor table and the return delay time (0)": ``DxlLink.check_eeprom`` on a stand-in bus whose
    servos report a return delay of 250 writes 0 to each and lists the change (the emulated
    servos start at 0, so the bus tests do not reach this)."""
    from vfi_drake.robot.hardware.driver import DxlLink
    from vfi_drake.robot.hardware.motors import POPPY_UPPER_BODY_MOTORS

    class Bus:
        def __init__(self, specs):
            self.limits = {sp.dxl_id: tuple(sp.angle_limit_deg) for sp in specs}
            self.delay = dict.fromkeys(self.limits, 250)

        def get_angle_limit(self, ids):
            return [self.limits[i] for i in ids]

        def get_return_delay_time(self, ids):
            return [self.delay[i] for i in ids]

        def set_return_delay_time(self, values):
            self.delay.update(values)

    link = DxlLink.__new__(DxlLink)  # its __init__ opens a serial port
    link.specs = list(POPPY_UPPER_BODY_MOTORS.values())
    link.ids = [sp.dxl_id for sp in link.specs]
    link.name_of = dict(zip(link.ids, POPPY_UPPER_BODY_MOTORS))
    link.eeprom_changes, link.DxlError, link.port = [], RuntimeError, "stand-in"
    link.io = Bus(link.specs)
    link.check_eeprom()
    assert set(link.io.delay.values()) == {0} and len(link.eeprom_changes) == 15
    assert link.eeprom_changes[0].endswith("return delay 250 -> 0")


def test_the_soft_stage_runs_the_static_rows_at_2eta1_4eta2():
    """README ("Moving-obstacle rows give way first"): in the torque soft stage "the static rows at
    twice their gains `(2η₁, 4η₂)`"; docs/reliability.md: "the static rows therefore use `(2η₁,
    4η₂)`". The stage (``fallback.soften_moving_rows_fast_static``) on a one-joint stand-in QP
    asks the controller for the static rows at exactly those gains."""
    import dataclasses
    from types import SimpleNamespace

    import numpy as np

    from vfi_drake.control.config import ControllerConfig
    from vfi_drake.control.fallback import Attempt, soften_moving_rows_fast_static
    from vfi_drake.core.vfi import VfiGains

    asked = []
    config = dataclasses.replace(ControllerConfig(), vfi=VfiGains(eta1=1.5, eta2=0.3))
    A, b, moving = np.array([[1.0], [-1.0]]), np.array([-1.0, 5.0]), np.array([True, False])
    qp = SimpleNamespace(constrained=True, config=config, n=1, A=A, b=b, moving=moving, H=np.eye(1), f=np.zeros(1),
                         names=["ball", "wall"], diag=SimpleNamespace(solve_time_s=0.0, solver_status="infeasible"),
                         static_rows_at=lambda gains: asked.append((gains.eta1, gains.eta2)) or (A, b))
    failed = Attempt(result=SimpleNamespace(success=False, u=None), A=A, b=b, moving=moving, lb=None, ub=None)
    assert soften_moving_rows_fast_static(qp, failed) is not None
    assert asked == [(2 * 1.5, 4 * 0.3)]


def test_the_readme_priorities_example_is_carry_cup_levels_task():
    """README ("Tasks"): the YAML example is the task of `diagrams/carry_cup_level.yaml` ("the
    torso's posture last (the YAML above)"): its levels' kinds and every figure it gives (the
    yaw −1.5708 is −π/2 to its rounding)."""
    import re

    import yaml

    text = (ROOT / "README.md").read_text()
    block = re.search(r"```yaml\n(.*?)```", text[text.index("\n## Tasks\n"):], re.DOTALL).group(1)
    levels = yaml.safe_load(block)["controller"]["task"]["levels"]
    scenario = yaml.safe_load((ROOT / "diagrams" / "carry_cup_level.yaml").read_text())["controller"]["task"]
    assert yaml.safe_load(block)["controller"]["task"]["kind"] == scenario["kind"] == "priorities"
    assert len(levels) == len(scenario["levels"])
    for mine, theirs in zip(levels, scenario["levels"]):
        for key, value in mine.items():
            assert key in theirs, key
            if key == "rpy" and value[2] == -1.5708:
                assert round(theirs[key][2], 4) == -1.5708 and theirs[key][:2] == value[:2]
            else:
                assert theirs[key] == value, (key, value, theirs[key])


def test_reproduce_exits_0_only_when_the_cqp_runs_hold(monkeypatch, capsys):
    """README ("Quickstart"): `reproduce` "exits with status 0 only when both CQP runs respect every
    constraint and reach the task" — ``main``'s return value (the CLI's exit status) from
    ``reproduce``'s verdict, here stubbed (the runs themselves: ``tests/test_reproduce.py``)."""
    import argparse

    from vfi_drake.runs import reproduce

    args = argparse.Namespace(mode="both", out="unused", no_html=True, duration_scale=1.0)
    monkeypatch.setattr(reproduce, "summary_table", lambda summary: "")
    for ok, status in ((True, 0), (False, 1)):
        monkeypatch.setattr(reproduce, "reproduce", lambda *a, ok=ok, **k: ({}, ok))
        assert reproduce.main(args) == status


def test_a_replay_that_differs_from_the_stream_exits_1(monkeypatch, tmp_path, capsys):
    """docs/reliability.md, "Replays, bit for bit": with the campaign's stream in `--out` the replay
    "says `bit-identical` (or `DIFFERS`, exit code 1)". The episode run is stubbed (a record with a
    given trajectory digest); the real replay is ``tests/test_campaign_executors.py``'s."""
    import argparse
    import json

    from vfi_drake.runs.campaign import runner
    from vfi_drake.runs.campaign.stream import STREAM_NAME

    seed, campaign = 7, {"mode": "both", "duration": None, "solver": None}
    (tmp_path / STREAM_NAME).write_text(json.dumps({"seed": seed, "campaign": campaign, "trajectory_sha256": "a" * 64}) + "\n")
    args = argparse.Namespace(out=str(tmp_path), replay=seed, **{k: v for k, v in campaign.items()})
    for digest, word, status in (("a" * 64, "bit-identical", 0), ("b" * 64, "DIFFERS", 1)):
        record = {"mode": "velocity", "within_guarantee": True, "violations": [], "penetrations": 0, "fallback_steps": 0,
                  "trajectory_sha256": digest}
        monkeypatch.setattr(runner, "run_episode", lambda *a, record=record, **k: record)
        assert runner.main(args) == status
        assert word in capsys.readouterr().out


def test_the_campaigns_commits_are_before_and_after_the_mesh_geometry():
    """docs/reliability.md, "Results": the 1000-episode campaign's commit "has the scene obstacles
    and their defaults (566eda0) but not the Poppy's mesh collision geometry (d01cd68)"; the
    200-episode one's "has the Poppy's mesh collision geometry". The commits are the campaign
    reports' (``machine.git_commit``), checked against this repository's history (skipped
    where the checkout has no history to check, e.g. a shallow clone)."""
    import json
    import shutil
    import subprocess

    def git(*args):
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)

    if shutil.which("git") is None or git("cat-file", "-e", "d01cd68^{commit}").returncode != 0:
        pytest.skip("no git history in this checkout")
    commit = {name: json.loads((ROOT / "docs" / "results" / name / "campaign.json").read_text())["machine"]["git_commit"]
              for name in ("campaign", "campaign_head")}
    is_ancestor = lambda a, b: git("merge-base", "--is-ancestor", a, b).returncode == 0
    assert is_ancestor("566eda0", commit["campaign"]) and not is_ancestor("d01cd68", commit["campaign"])
    assert is_ancestor("d01cd68", commit["campaign_head"]) and is_ancestor("566eda0", commit["campaign_head"])


def test_the_scene_collision_block_has_a_fixed_size_and_pads_with_0u_le_1(whole_body):
    """docs/collisions.md: "The block has a fixed size: one row per candidate geometry pair (113 in
    the Poppy scene)" plus "a fixed block of extra rows" of `feature_rows` (16) features, and
    "Pairs beyond the influence distance become padding rows `0·u ≤ 1`": at the whole-body start
    the controller's diagnostics list 113 + 16 scene-collision rows, and every padded one (no
    measured distance) has slack b − A u = 1 exactly, whatever the command."""
    import numpy as np

    from vfi_drake import make_controller

    scenario, plant = whole_body
    controller = make_controller(scenario.mode, plant, scenario.controller, scenario.controlled_joints, scenario)
    context = controller.CreateDefaultContext()
    controller.GetInputPort("state").FixValue(context, np.concatenate([scenario.initial_q(), np.zeros(plant.num_velocities())]))
    diag = controller.GetOutputPort("diagnostics").Eval(context)
    cfg = next(c for c in scenario.controller.constraints if c.kind == "scene_collision")
    rows = np.array([n.startswith(cfg.name + "[") for n in diag.row_names])
    assert cfg.feature_rows == 16 and rows.sum() == 113 + 16
    padded = rows & np.isnan(diag.row_measure)
    assert padded.sum() > 0 and np.all(diag.row_slack[padded] == 1.0) and np.abs(diag.u).max() > 0


def test_the_driver_sends_the_hold_goal_twice_before_torque_off():
    """docs/hardware.md, "`shutdown()`": "the bus holds every servo at its present position, sends
    that twice, then turns torque off" — ``driver.SyncLoop.finish`` on a stand-in loop (no bus):
    two goal writes of the read pose, then the torque request with ``shutdown_retries``."""
    from types import SimpleNamespace

    import numpy as np

    from vfi_drake.robot.hardware.driver import SyncLoop

    events = []
    loop = SimpleNamespace(stop=False, pos=np.array([0.1, np.nan]), goal=np.array([0.0, 0.5]), counts={"write_errors": 0, "timeouts": 0},
                           s=SimpleNamespace(period_s=0.0, joint_names=("a", "b")), layout=SimpleNamespace(n=2),
                           read_state=lambda: events.append("read"),
                           write_goals=lambda: events.append(("goal", tuple(loop.goal))),
                           apply_torque=lambda ks, on, retries: events.append(("torque", on, retries)) or [],
                           publish=lambda: events.append("publish"))
    report = SyncLoop.finish(loop, hold=True, torque_off=True, retries=3)
    assert events == ["read", ("goal", (0.1, 0.5)), ("goal", (0.1, 0.5)), ("torque", False, 3), "publish"]
    assert report["confirmed"] == ["a", "b"] and loop.stop
