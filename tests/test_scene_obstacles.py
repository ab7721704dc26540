"""Obstacles as scene bodies (vfi_drake/robot/obstacles.py): the scenario's ``obstacles:`` list in
SceneGraph with both roles, drawn in Meshcat, moved when they move, protected by the implicit
collision protection and scored by the referee; keys left out add nothing."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.geometry import Meshcat, MeshcatParams, Role
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from vfi_drake.core.config import ConfigError
from vfi_drake.robot.scenario import (MOVING_PROTECTION_NAME, PROTECTION_NAME, Scenario, load_scenario,
                                      load_scenario_data, scenario_from_dict)
from vfi_drake.robot.scene import build_scene_model, make_controller_plant
from vfi_drake.robot.station import MakePoppyStation
from vfi_drake.runs.closed_loop import simulate
from vfi_drake.runs.referee import referee_log

ICOSAHEDRON_FACES = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
                     (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5),
                     (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]


def write_convex_obj(path, scale=(0.03, 0.02, 0.025)) -> str:
    """An icosahedron stretched along its axes (convex, every vertex on the hull), as an OBJ."""
    g = (1 + 5**0.5) / 2
    V = np.array([(-1, g, 0), (1, g, 0), (-1, -g, 0), (1, -g, 0), (0, -1, g), (0, 1, g), (0, -1, -g), (0, 1, -g),
                  (g, 0, -1), (g, 0, 1), (-g, 0, -1), (-g, 0, 1)], float) / np.hypot(1, g) * np.asarray(scale)
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in V] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in ICOSAHEDRON_FACES]
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def every_shape(obj: str) -> list[dict]:
    return [
        {"name": "shelf", "shape": {"box": {"size": [0.24, 0.20, 0.02]}}, "pose": {"xyz": [0.105, -0.40, 0.12]}},
        {"name": "ball", "shape": {"sphere": {"radius": 0.04}}, "pose": {"xyz": [0.0, -0.46, 0.22]}},
        {"name": "pole", "shape": {"cylinder": {"radius": 0.015, "length": 0.4}}, "pose": {"xyz": [0.20, -0.40, 0.20]}},
        {"name": "bar", "shape": {"capsule": {"radius": 0.02, "length": 0.3}},
         "pose": {"xyz": [0.105, -0.30, 0.32], "rpy": [0.0, math.pi / 2, 0.0]}},
        {"name": "floor", "shape": {"half_space": {}}, "pose": {"xyz": [0.0, 0.0, -0.25]}},
        {"name": "rock", "shape": {"convex": {"file": obj}}, "pose": {"xyz": [-0.15, -0.35, 0.05], "rpy": [0.3, 0.2, 0.1]}},
        {"name": "drone", "shape": {"sphere": {"radius": 0.03}},
         "trajectory": {"kind": "linear", "start": [0.30, -0.30, 0.40], "velocity": [0.0, 0.0, -0.1]}},
    ]


@pytest.fixture(scope="module")
def obj(tmp_path_factory) -> str:
    return write_convex_obj(tmp_path_factory.mktemp("mesh") / "rock.obj")


def test_every_shape_is_in_scenegraph_with_both_roles_and_drawn_in_meshcat(obj):
    scenario = scenario_from_dict({"obstacles": every_shape(obj), "time_step": 0.01})
    meshcat = Meshcat(MeshcatParams(host="localhost", port=0))
    station = MakePoppyStation(scenario, meshcat)
    builder = DiagramBuilder()
    builder.AddSystem(station)
    src = builder.AddSystem(ConstantVectorSource(np.zeros(15)))
    builder.Connect(src.get_output_port(), station.GetInputPort("command"))
    sim = Simulator(builder.Build())
    sim.AdvanceTo(0.5)
    qo = station.GetOutputPort("query_object").Eval(station.GetMyContextFromRoot(sim.get_context()))
    inspector = qo.inspector()
    for o in scenario.obstacles:
        mine = [g for g in inspector.GetAllGeometryIds() if inspector.GetName(g).split("::")[-1].startswith(o.name)]
        roles = {r for g in mine for r in (Role.kProximity, Role.kIllustration) if inspector.GetProperties(g, r) is not None}
        assert roles == {Role.kProximity, Role.kIllustration}, o.name
        prox = next(g for g in mine if inspector.GetProperties(g, Role.kProximity) is not None)
        if o.moving:
            np.testing.assert_allclose(qo.GetPoseInWorld(prox).translation(), [0.30, -0.30, 0.35], atol=1e-12)
            assert meshcat.HasPath(f"/drake/visualizer/{o.name}")
        else:
            centre = qo.GetPoseInWorld(prox).translation()
            expected = o.pose.xyz if o.shape.kind != "half_space" else (0.0, 0.0, -0.25 - 0.5)
            np.testing.assert_allclose(centre, expected, atol=1e-12)
            assert meshcat.HasPath(f"/drake/visualizer/{o.name}/{o.name}")
    # The referee's SceneGraph query covers them: the drone reaches the hand's height later on.
    assert station.GetOutputPort("collisions").Eval(station.GetMyContextFromRoot(sim.get_context())) == []


def test_the_scene_model_moves_a_moving_obstacle_with_its_time(obj):
    scenario = scenario_from_dict({"obstacles": every_shape(obj)[-1:]})
    scene = build_scene_model(scenario)
    (frame_id, drone), = scene.moving_frames.items()
    inspector = scene.scene_graph.model_inspector()
    (gid,) = [g for g in inspector.GetGeometries(frame_id, Role.kProximity)]
    for t in (0.0, 1.0, 2.5):
        scene.set_time(t)
        np.testing.assert_allclose(scene.query_object().GetPoseInWorld(gid).translation(), drone.pose_at(t).translation())
    np.testing.assert_allclose(drone.pose_at(2.5).translation(), [0.30, -0.30, 0.15])


def test_keys_left_out_add_nothing():
    plant = make_controller_plant(Scenario())
    assert not plant.HasBodyNamed("table_top") and not plant.HasBodyNamed("cup")
    bare = scenario_from_dict({"name": "bare"})
    assert bare.table is None and bare.cup is None and bare.obstacles == []
    with_table = scenario_from_dict({"table": {"pose": {"xyz": [0.1, -0.3, 0.05]}}})
    plant = make_controller_plant(with_table)
    X = plant.GetBodyByName("table_top").EvalPoseInWorld(plant.CreateDefaultContext())
    # ``table:`` is the box obstacle table_top, its top face centre at the pose.
    np.testing.assert_allclose(X.translation(), [0.1, -0.3, 0.05 - 0.01], atol=1e-15)
    (obstacle,) = with_table.scene_obstacles()
    assert obstacle.name == "table_top" and obstacle.shape.box.size == (0.40, 0.30, 0.02)


def test_collision_protection_is_on_by_default_and_documented_off():
    default = Scenario()
    (protection,) = [c for c in default.controller.constraints if c.kind == "scene_collision"]
    assert protection.name == PROTECTION_NAME and protection.d_safe == 0.005
    off = scenario_from_dict({"collision_protection": None})
    assert off.controller.constraints == []
    own = scenario_from_dict({"controller": {"constraints": [{"kind": "scene_collision", "name": "mine", "d_safe": 0.02}]}})
    assert [c.name for c in own.controller.constraints] == ["mine"]
    tuned = scenario_from_dict({"collision_protection": {"d_safe": 0.01, "influence_distance": 0.04}})
    assert [(c.name, c.d_safe, c.influence_distance) for c in tuned.controller.constraints] == [(PROTECTION_NAME, 0.01, 0.04)]
    moving = scenario_from_dict({"obstacles": [{"name": "drone", "shape": {"sphere": {"radius": 0.03}},
                                                "trajectory": {"kind": "linear", "velocity": [0.0, 0.0, -0.1]}}]})
    assert [c.kind for c in moving.controller.constraints] == ["scene_collision", "moving_scene_collision"]
    assert moving.controller.constraints[1].name == MOVING_PROTECTION_NAME
    # Replacing the constraints keeps the protection the scenario asks for.
    assert [c.name for c in default.with_controller(constraints=[]).controller.constraints] == [PROTECTION_NAME]
    # The paper's files say what they use: their 15 rows, no implicit protection.
    assert PROTECTION_NAME not in [c.name for c in load_scenario("cup_on_table").controller.constraints]


@pytest.mark.parametrize("entry, match", [
    ({"name": "x", "shape": {}}, r"obstacles\[0\]\.shape.*exactly one"),
    ({"name": "x", "shape": {"box": {"size": [0.1, 0.1, 0.1]}, "sphere": {"radius": 0.1}}}, r"obstacles\[0\]\.shape.*exactly one"),
    ({"name": "x", "shape": {"sphere": {"radius": -0.1}}}, r"obstacles\[0\]\.shape\.sphere\.radius = -0.1"),
    ({"name": "x", "shape": {"cylinder": {"radius": 0.1}}}, None),
    ({"name": "x", "shape": {"box": {"size": [0.1, 0.0, 0.1]}}}, r"obstacles\[0\]\.shape\.box\.size\[1\] = 0.0"),
    ({"name": "x", "shape": {"convex": {"file": "meshes/nope.obj"}}}, r"obstacles\[0\]\.shape\.convex\.file = 'meshes/nope.obj': no such file"),
    ({"name": "x", "shape": {"convex": {"file": "poppy.stl"}}}, r"convex\.file = 'poppy.stl': must be an OBJ/VTK/GLTF mesh"),
    ({"name": "", "shape": {"sphere": {"radius": 0.1}}}, r"obstacles\[0\]\.name = ''"),
    ({"name": "x", "shape": {"sphere": {"radius": 0.1}}, "pose": {"xyz": [0.1, 0, 0]},
      "trajectory": {"kind": "linear"}}, r"obstacles\[0\]\.pose\.xyz = \(0.1, 0.0, 0.0\): must be \[0, 0, 0\] for a moving obstacle"),
    ({"name": "x", "shape": {"half_space": {}}, "trajectory": {"kind": "linear"}}, r"a half-space cannot move"),
    ({"name": "x", "shape": {"sphere": {"radius": 0.1}}, "color": [1, 0, 0]}, r"obstacles\[0\]\.color"),
])
def test_bad_obstacles_are_rejected_naming_the_field(entry, match):
    if match is None:  # a cylinder's length has a default; the shape is valid
        scenario_from_dict({"obstacles": [entry]})
        return
    with pytest.raises(ConfigError, match=match):
        scenario_from_dict({"obstacles": [entry]})


def test_obstacle_scenarios_round_trip_through_yaml(obj):
    import yaml

    from vfi_drake.core.config import to_dict
    from vfi_drake.robot.scenario import scenario_to_yaml

    scenario = scenario_from_dict({"obstacles": every_shape(obj), "table": {}, "cup": {}})
    again = scenario_from_dict(yaml.safe_load(scenario_to_yaml(scenario)))
    assert to_dict(again) == to_dict(scenario) and [o.name for o in again.scene_obstacles()][:2] == ["table_top", "shelf"]


def test_obstacle_names_are_unique_and_free():
    ball = {"name": "ball", "shape": {"sphere": {"radius": 0.05}}, "pose": {"xyz": [0.5, 0.0, 0.0]}}
    with pytest.raises(ConfigError, match=r"obstacles = \['ball'\]: obstacle names must be unique"):
        scenario_from_dict({"obstacles": [ball, ball]})
    with pytest.raises(ConfigError, match=r"obstacles = \['table_top'\]"):
        scenario_from_dict({"table": {}, "obstacles": [{**ball, "name": "table_top"}]})
    with pytest.raises(ConfigError, match=r"obstacles\[0\]\.name = 'chest': the scene already has a body"):
        make_controller_plant(scenario_from_dict({"obstacles": [{**ball, "name": "chest"}]}))


def test_a_scene_of_obstacles_is_protected_and_refereed():
    """diagrams/obstacles.yaml: the left hand sent below a shelf, between a pole, a bar and a
    ball. The implicit protection (no named points) keeps every pair ≥ d_safe − 1 mm with zero
    SceneGraph penetrations; the unprotected QP goes through the shelf and the pole, and the
    referee says so."""
    scenario = load_scenario("obstacles").replace(duration=4.0)
    log = simulate(scenario)
    verdict = referee_log(log)
    assert verdict.respected and verdict.penetration_steps == 0 and not log.fallback.any()
    assert verdict.worst[PROTECTION_NAME] >= -1e-3
    log = simulate(scenario.with_controller(constrained=False))
    verdict = referee_log(log)
    assert PROTECTION_NAME in verdict.violated and verdict.penetration_steps > 50
    assert {"cup–shelf", "l_forearm–pole"} <= set(verdict.penetrating_bodies)


def test_a_moving_obstacle_is_avoided_and_refereed():
    data = load_scenario_data("cup_on_table")
    data.update(name="drone", duration=3.0, table=None, collision_protection={})
    data["controller"]["constraints"] = [{"kind": "joint_limits", "name": "joint_limits"}]
    data["controller"]["task"] = {"kind": "point_position", "point": {"frame": "l_hand"}, "target": [0.105, -0.384, 0.222]}
    data["obstacles"] = [{"name": "drone", "shape": {"sphere": {"radius": 0.03}},
                          "trajectory": {"kind": "linear", "start": [0.105, -0.384, 0.40], "velocity": [0.0, 0.0, -0.15],
                                         "t_start": 0.2, "t_stop": 1.6}}]
    scenario = scenario_from_dict(data)
    verdict = referee_log(simulate(scenario))
    assert verdict.respected and verdict.worst[MOVING_PROTECTION_NAME] >= -1e-3
    verdict = referee_log(simulate(scenario.with_controller(constrained=False)))
    assert verdict.moving_violated == [MOVING_PROTECTION_NAME] and "cup–drone" in verdict.penetrating_bodies
