"""Every robot-shape × obstacle-shape pair is safe (property test), and the cup-against-a-wall case.

For each collision shape the robot uses (on a left-arm body that has it, the cup included) and
each obstacle shape of the ``obstacles:`` list, hypothesis draws an obstacle of random size and
orientation, placed a random gap away from that body in a random approach direction, and a task
gain (the approach speed). The task sends the body's point closest to the obstacle 1 cm into it,
along the normal there — a target it can never reach — so the left arm (its four joints, from
the elbow bent by 1 rad) is pushed into the obstacle. A
``scene_collision`` constraint on the pairs of the obstacle and the arm (d_safe = 5 mm, no named
points; the pairs between bodies that cannot move relative to each other are left out to keep
the runs short) must keep them above ``d_safe − 1 mm`` with zero SceneGraph penetrations, no joint may reverse more than 5 times in the last second above
0.02 rad/s (chatter), and the robot must come to rest (:func:`comes_to_rest`). Derandomized: CI
sees the same examples.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, assume, given, settings
from hypothesis import strategies as st
from pydrake.math import RollPitchYaw, RotationMatrix

from test_scene_obstacles import write_convex_obj
from vfi_drake.constraints.scene_geometry import convex_core
from vfi_drake.core.config import from_dict
from vfi_drake.core.shape_features import pair_features
from vfi_drake.robot.model import LEFT_ARM_JOINTS, POPPY_JOINTS, TORSO_JOINTS
from vfi_drake.robot.obstacles import HALF_SPACE_EXTENT, ObstacleConfig, ShapeConfig
from vfi_drake.robot.scenario import load_scenario_data, scenario_from_dict
from vfi_drake.robot.scene import build_scene_model
from vfi_drake.runs.closed_loop import simulate
from vfi_drake.runs.referee import referee_log

D_SAFE = 0.005
PUSH_DEPTH = 0.01
LEFT_ARM_BODIES = ["l_shoulder", "l_shoulder_motor", "l_upper_arm", "l_forearm", "cup"]
DURATION = 3.5
OBSTACLE_SHAPES = ["box", "sphere", "cylinder", "capsule", "half_space", "convex"]


def base(duration: float = DURATION, scene: dict | None = None, joints: list[str] | None = None) -> dict:
    """The paper's start (left arm forward, cup upright), no table; with ``joints`` (default: the
    left arm) controlled — the left arm from the elbow bent by 1 rad, away from the stretched
    arm's singularity; ``scene``: the scene_collision constraint's fields (default: the pairs of
    the obstacle and of the moving bodies)."""
    data = load_scenario_data("cup_on_table")
    data.update(name="pair", duration=duration, table=None)
    if joints is None:
        data["initial_positions"]["l_elbow_y"] = -1.0
    data["controlled_joints"] = joints or list(LEFT_ARM_JOINTS)
    scene = {"kind": "scene_collision", "name": "obstacle_collision", "d_safe": D_SAFE, "influence_distance": 0.03,
             "bodies": ["obstacle", *LEFT_ARM_BODIES], **(scene or {})}
    data["controller"]["constraints"] = [{"kind": "joint_limits", "name": "joint_limits"}, scene]
    return data


START = scenario_from_dict(base())
START_SCENE = build_scene_model(START)
START_SCENE.set_positions(START.initial_q())


def robot_shapes() -> dict[str, str]:
    """Shape name → a left-arm body (or the cup) carrying it, from the model itself."""
    scene = START_SCENE
    inspector = scene.scene_graph.model_inspector()
    out: dict[str, str] = {}
    for body in ("cup", "l_forearm", "l_upper_arm", "l_shoulder_motor", "l_shoulder"):
        for gid in scene.plant.GetCollisionGeometriesForBody(scene.plant.GetBodyByName(body)):
            out.setdefault(convex_core(inspector.GetShape(gid)).name, body)
    return out


ROBOT_SHAPES = robot_shapes()


def reversals_last_second(log, threshold: float = 0.02) -> dict[str, int]:
    """Per joint, how often its velocity changes sign in the last second (|q̇| above threshold)."""
    n = int(round(1.0 / log.scenario.time_step))
    out = {}
    for j, name in enumerate(POPPY_JOINTS):
        v = log.v[-n:, j]
        signs = np.sign(v[np.abs(v) > threshold])
        out[name] = int(np.count_nonzero(np.diff(signs) != 0))
    return out


def comes_to_rest(log, margins: np.ndarray, still: float = 0.02) -> bool:
    """The robot comes to rest against the obstacle: its fastest joint ends below ``still``
    rad/s, or the obstacle's distance (``margins``, per step) has settled — it changes by less
    than 0.2 mm over the last second — and no joint speeds up over it (what motion is left is
    the slow slide of a body the task pulls along the obstacle's surface). A body that creeps
    into the obstacle or chatters against it does neither."""
    speed = np.abs(log.v).max(axis=1)
    if speed[-1] < still:
        return True
    n = int(round(1.0 / log.scenario.time_step))
    settled = abs(margins[-1] - margins[-n]) < 2e-4
    return bool(settled and speed[-n // 2:].max() <= 1.05 * speed[-n:-n // 2].max())


def obstacle_shape(kind: str, draw, obj_dir) -> dict:
    size = lambda lo, hi: draw(st.floats(lo, hi))  # noqa: E731
    if kind == "box":
        return {"box": {"size": [size(0.02, 0.25), size(0.02, 0.25), size(0.02, 0.25)]}}
    if kind == "sphere":
        return {"sphere": {"radius": size(0.015, 0.08)}}
    if kind in ("cylinder", "capsule"):
        return {kind: {"radius": size(0.01, 0.06), "length": size(0.03, 0.3)}}
    if kind == "half_space":
        return {"half_space": {}}
    path = obj_dir / f"rock_{draw(st.integers(0, 10**6))}.obj"
    return {"convex": {"file": write_convex_obj(path, (size(0.015, 0.08), size(0.015, 0.08), size(0.015, 0.08)))}}


def place(body: str, shape: dict, direction: np.ndarray, rpy, gap: float) -> tuple[dict, np.ndarray, np.ndarray]:
    """The obstacle ``gap`` from ``body`` along ``direction`` (exact feature distances, by
    bisection on the distance along it): its pose, the target, and the body point sent there
    (its closest point to the obstacle, in the body frame)."""
    scene = START_SCENE
    plant, inspector = scene.plant, scene.scene_graph.model_inspector()
    gid = plant.GetCollisionGeometriesForBody(plant.GetBodyByName(body))[0]
    X_WB = plant.EvalBodyPoseInWorld(scene.plant_context, plant.GetBodyByName(body))
    X_WG = X_WB.multiply(inspector.GetPoseInFrame(gid))
    core_A = convex_core(inspector.GetShape(gid))
    trial = ObstacleConfig(name="probe", shape=from_dict(ShapeConfig, shape, "shape"))
    core_B = convex_core(trial.shape.make())
    if "half_space" in shape:  # its surface faces the body: outward normal −direction
        z = -direction
        x = np.cross(z, [0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.cross(z, [1.0, 0.0, 0.0])
        x /= np.linalg.norm(x)
        rot = np.column_stack([x, np.cross(z, x), z])
    else:
        rot = RollPitchYaw(rpy).ToRotationMatrix().matrix()
    offset = trial.shape.offset().translation()

    def distance(s: float) -> float:
        centre = X_WG.translation() + s * direction
        X = np.eye(4)
        X[:3, :3], X[:3, 3] = rot, centre + rot @ offset
        return float(pair_features(core_A, X_WG.GetAsMatrix4(), core_B, X).d.min())

    lo, hi = 0.0, 1.0 + (HALF_SPACE_EXTENT if "half_space" in shape else 0.0)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if distance(mid) < gap else (lo, mid)
    centre = X_WG.translation() + hi * direction
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = rot, centre + rot @ offset
    f = pair_features(core_A, X_WG.GetAsMatrix4(), core_B, X)
    j = int(np.argmin(f.d))
    n = f.n[j]  # from the obstacle towards the body, at their closest points
    aim = f.p_A[j] - core_A.radius * n  # the body's closest point
    pose = {"xyz": [float(x) for x in centre], "rpy": [float(a) for a in RollPitchYaw(RotationMatrix(rot)).vector()]}
    # The body's closest point sent PUSH_DEPTH into the obstacle, along the normal: a target it
    # cannot reach, whose pull the obstacle's row balances exactly where that point touches.
    # (A point elsewhere on the body would be pulled around the contact, a target deeper would
    # make the contact an unstable balance — a stick pushed hard against a ball slips off it —
    # and the arm would slide along the obstacle instead of coming to rest.)
    return pose, aim - (gap + PUSH_DEPTH) * n, X_WB.inverse().multiply(aim)


def pushed_into(body: str, shape: dict, pose: dict, aim_in_body: np.ndarray, target: np.ndarray, eta: float,
                duration: float = DURATION):
    data = base(duration)
    data["obstacles"] = [{"name": "obstacle", "shape": shape, "pose": pose}]
    data["controller"]["eta"] = eta
    # Damped least squares well damped: the closest point may lie near a joint axis, where the
    # paper's λ = 0.01 spins the joint to move it.
    data["controller"]["damping"] = 0.1
    data["controller"]["vfi"] = {"eta": 2.0, "eta1": 1.5, "eta2": 0.3}
    data["controller"]["task"] = {"kind": "point_position", "point": {"frame": body, "p": [float(x) for x in aim_in_body]},
                                  "target": [float(x) for x in target]}
    return scenario_from_dict(data)


def start_clear(scenario) -> bool:
    """No pair of the scene starts within 2 mm of d_safe (the drawn placement may put another
    body of the arm closer to the obstacle than the aimed one)."""
    scene = build_scene_model(scenario)
    scene.set_positions(scenario.initial_q())
    inspector = scene.scene_graph.model_inspector()
    for p in scene.query_object().ComputeSignedDistancePairwiseClosestPoints(D_SAFE + 0.002):
        names = {inspector.GetName(inspector.GetFrameId(g)) for g in (p.id_A, p.id_B)}
        if any("obstacle" in n for n in names):
            return False
    return True


@pytest.mark.parametrize("obstacle", OBSTACLE_SHAPES)
@pytest.mark.parametrize("robot_shape", sorted(ROBOT_SHAPES))
@settings(max_examples=1, derandomize=True, deadline=None, database=None, phases=[Phase.generate],
          suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_every_robot_shape_against_every_obstacle_shape(robot_shape, obstacle, data, tmp_path):
    body = ROBOT_SHAPES[robot_shape]
    shape = obstacle_shape(obstacle, data.draw, tmp_path)
    azimuth = data.draw(st.floats(-math.pi, math.pi), label="azimuth")
    elevation = data.draw(st.floats(-1.0, 1.0), label="elevation")
    direction = np.array([math.cos(elevation) * math.cos(azimuth), math.cos(elevation) * math.sin(azimuth), math.sin(elevation)])
    rpy = [data.draw(st.floats(-math.pi, math.pi), label=f"rpy{i}") for i in range(3)]
    gap = data.draw(st.floats(D_SAFE + 0.003, D_SAFE + 0.025), label="gap")
    eta = data.draw(st.floats(0.5, 10.0), label="task gain")
    pose, target, aim_in_body = place(body, shape, direction, rpy, gap)
    scenario = pushed_into(body, shape, pose, aim_in_body, target, eta)
    assume(start_clear(scenario))
    log = simulate(scenario)
    verdict = referee_log(log)
    assert verdict.penetration_steps == 0, verdict.penetrating_bodies
    assert verdict.worst["obstacle_collision"] >= -1e-3, verdict.closest
    reversals = reversals_last_second(log)
    assert max(reversals.values()) <= 5, reversals
    assert comes_to_rest(log, verdict.margins_of("obstacle_collision")), np.abs(log.v).max(axis=1)[::10].round(4)


def cup_against_a_wall(feature_rows: int):
    """The table stood on edge as a wall 14.2 mm in front of the cup (SceneGraph, at the start;
    test_claims pins it), the hand sent behind it,
    every pair protected at d_safe = 10 mm."""
    data = base(duration=4.0, scene={"name": "collision", "d_safe": 0.01, "influence_distance": 0.06, "bodies": None,
                                     "feature_rows": feature_rows}, joints=list(TORSO_JOINTS + LEFT_ARM_JOINTS))
    data["table"] = {"pose": {"xyz": [0.105, -0.424, 0.22], "rpy": [-math.pi / 2, 0.0, 0.0]}, "size": [0.40, 0.30, 0.02]}
    data["controller"]["task"] = {"kind": "point_position", "point": {"frame": "l_hand"}, "target": [0.105, -0.60, 0.222]}
    log = simulate(scenario_from_dict(data))
    return log, referee_log(log)


def test_the_cup_against_a_wall_holds_still():
    """A cylinder's rims alternate as the closest points against a flat face: with SceneGraph's
    single witness row (no feature rows) the cup creeps into the wall while the arm chatters;
    with the feature rows of its circumscribed prism it holds still at d_safe."""
    log, verdict = cup_against_a_wall(0)
    assert verdict.worst["collision"] < -5e-3 and verdict.closest["collision"] == "cup|table_top"
    log, verdict = cup_against_a_wall(16)
    assert verdict.penetration_steps == 0 and not log.fallback.any()
    assert verdict.worst["collision"] >= -1e-4
    assert max(reversals_last_second(log).values()) <= 5
    assert np.abs(log.v[-1]).max() < 0.02  # at rest against the wall
