"""Tests of the Poppy SDF model, the table and cup models, and vfi_drake.robot.model.

The reference numbers are the extracted Poppy data in ``tests/data/poppy_upper_body.json``
(provenance and CC BY-SA 4.0 attribution in ``tests/data/README.md``).
"""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.geometry import Box, Convex, Mesh, Role, SceneGraph
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import RevoluteJoint, WeldJoint
from pydrake.systems.framework import DiagramBuilder

from vfi_drake.robot import model as vm
from vfi_drake.robot.mapping import pypot_from_urdf

REPO = Path(__file__).resolve().parents[1]
JSON_PATH = Path(__file__).resolve().parent / "data" / "poppy_upper_body.json"
TORSO_BODIES = {"pelvis", "abs_motors", "abdomen", "spine", "bust_motors", "chest"}
PUBLIC_FRAMES = ("l_hand", "l_elbow", "l_forearm_line", "l_cup", "r_hand", "r_elbow", "r_forearm_line", "r_cup", "torso_line")
# A pose within the joint limits that swings the left forearm horizontally through the abdomen:
# upper arm hanging, arm turned 90 deg about its own axis, elbow flexed 90 deg.
FOREARM_THROUGH_TORSO = {**vm.PYPOT_ZERO_Q, "l_arm_z": math.pi / 2, "l_elbow_y": -math.pi / 2}
# Table in front of the robot at hip height, clear of the hanging arms.
X_WT = RigidTransform([0.0, -0.30, 0.0])


@pytest.fixture(scope="module")
def data() -> dict:
    return json.loads(JSON_PATH.read_text())


class Scene:
    """Finalized plant + scene graph with Poppy (and optionally table and cup)."""

    def __init__(self, with_objects: bool) -> None:
        builder = DiagramBuilder()
        self.plant, self.scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        self.poppy = vm.add_poppy(self.plant)
        if with_objects:
            vm.add_table(self.plant, X_WT)
            vm.add_cup(self.plant, self.poppy)
        self.plant.Finalize()
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = self.plant.GetMyContextFromRoot(self.context)
        self.sg_context = self.scene_graph.GetMyContextFromRoot(self.context)

    def set_q(self, values: dict[str, float]) -> None:
        self.plant.SetPositions(self.plant_context, vm.poppy_q(self.plant, values))

    def query(self):
        return self.scene_graph.get_query_output_port().Eval(self.sg_context)

    def body_name(self, query, geometry_id) -> str:
        return self.plant.GetBodyFromFrameId(query.inspector().GetFrameId(geometry_id)).name()

    def penetrating_pairs(self) -> list[tuple[str, str, float]]:
        q = self.query()
        return [(self.body_name(q, p.id_A), self.body_name(q, p.id_B), p.depth) for p in q.ComputePointPairPenetration()]

    def pose(self, frame: str) -> RigidTransform:
        return self.plant.GetFrameByName(frame).CalcPoseInWorld(self.plant_context)


@pytest.fixture(scope="module")
def scene() -> Scene:
    return Scene(with_objects=False)


@pytest.fixture(scope="module")
def scene_objects() -> Scene:
    return Scene(with_objects=True)


PARSE_SCRIPT = """
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.parsing import Parser
from pydrake.geometry import SceneGraph
plant = MultibodyPlant(0.0)
scene_graph = SceneGraph()  # keep a reference: the plant does not own it
plant.RegisterAsSourceForSceneGraph(scene_graph)
for f in ("poppy_upper_body.sdf", "table.sdf", "cup.sdf"):
    Parser(plant).AddModels(r"{models}/" + f)
plant.Finalize()
print(plant.num_actuators())
"""


def test_models_parse_without_warnings() -> None:
    # Drake logs parser warnings to stderr through spdlog; a subprocess captures them reliably.
    res = subprocess.run(
        [sys.executable, "-c", PARSE_SCRIPT.format(models=vm.MODELS_DIR)], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 0, res.stderr
    assert res.stderr.strip() == ""
    assert res.stdout.strip() == "15"


def test_models_dir_and_missing_file() -> None:
    assert vm.MODELS_DIR == REPO / "models"
    with pytest.raises(FileNotFoundError, match="not_a_model.sdf"):
        vm.model_file("not_a_model.sdf")


def test_joints_and_actuators(scene: Scene) -> None:
    plant = scene.plant
    assert vm.POPPY_JOINTS == vm.TORSO_JOINTS + vm.HEAD_JOINTS + vm.LEFT_ARM_JOINTS + vm.RIGHT_ARM_JOINTS
    assert len(vm.POPPY_JOINTS) == 15 and plant.num_positions() == 15 and plant.num_velocities() == 15
    assert plant.num_actuators() == 15
    assert plant.num_model_instances() == 3  # world, default, poppy
    assert plant.GetModelInstanceName(scene.poppy) == "poppy"
    actuated = {plant.get_joint_actuator(i).joint().name() for i in plant.GetJointActuatorIndices()}
    assert actuated == set(vm.POPPY_JOINTS)
    for name in vm.POPPY_JOINTS:
        assert isinstance(plant.GetJointByName(name), RevoluteJoint)
    weld = plant.GetJointByName("world_to_pelvis")
    assert isinstance(weld, WeldJoint) and weld.parent_body().index() == plant.world_body().index()
    np.testing.assert_array_equal(vm.joint_position_indices(plant, vm.POPPY_JOINTS), np.arange(15))
    np.testing.assert_array_equal(vm.joint_velocity_indices(plant, vm.POPPY_JOINTS), np.arange(15))


def test_limits_match_json(scene: Scene, data: dict) -> None:
    plant = scene.plant
    lower, upper = vm.joint_limits(plant, vm.POPPY_JOINTS)
    assert [j["name"] for j in data["joints"]] == list(vm.POPPY_JOINTS) == data["upper_body_joint_order"]
    for k, j in enumerate(data["joints"]):
        lim = j["limit"]
        if j["urdf_from_pypot"]["extra_sign"] == -1:
            # r_shoulder_x: URDF limits are in the raw motor frame, the model uses the flipped
            # URDF coordinate (json joint_angle_mapping.urdf_limits_for_flipped_joint).
            assert (lower[k], upper[k]) == (-lim["upper"], -lim["lower"])
        else:
            assert (lower[k], upper[k]) == (lim["lower"], lim["upper"])
        # Either way the model limits are exactly the pypot user limits of the motor config.
        user = sorted(pypot_from_urdf(j["name"], x) for x in (lower[k], upper[k]))
        np.testing.assert_allclose(user, sorted(j["pypot_user_limits_deg"]), atol=1e-9)
        joint = plant.GetJointByName(j["name"])
        np.testing.assert_array_equal(joint.velocity_upper_limits(), [lim["velocity"]])
        np.testing.assert_array_equal(joint.velocity_lower_limits(), [-lim["velocity"]])
        actuator = next(plant.get_joint_actuator(i) for i in plant.GetJointActuatorIndices()
                        if plant.get_joint_actuator(i).joint().name() == j["name"])
        assert actuator.effort_limit() == lim["effort"]
    # The left and right arms are mirror images, so their limit ranges agree.
    lo, up = dict(zip(vm.POPPY_JOINTS, lower)), dict(zip(vm.POPPY_JOINTS, upper))
    assert (lo["l_shoulder_x"], up["l_shoulder_x"]) == (lo["r_shoulder_x"], up["r_shoulder_x"])


def test_mass_and_inertia(scene: Scene, data: dict) -> None:
    plant = scene.plant
    bodies = [plant.get_body(i) for i in plant.GetBodyIndices(scene.poppy)]
    upper_mass = sum(b.default_mass() for b in bodies if b.name() != "pelvis")
    assert abs(upper_mass - 1.531141) < 1e-3
    assert abs(upper_mass - data["mass_summary_kg"]["upper_body_excluding_pelvis_inertial"]) < 1e-3
    for link in data["links"]:
        body = plant.GetBodyByName(link["name"])
        inertial = link["inertial"]
        assert body.default_mass() == pytest.approx(inertial["mass_kg"], rel=1e-12)
        M = body.default_spatial_inertia()
        np.testing.assert_allclose(M.get_com(), inertial["com_origin"]["xyz"], atol=1e-12)
        I = inertial["inertia_kgm2"]
        I_com = np.array([[I["ixx"], I["ixy"], I["ixz"]], [I["ixy"], I["iyy"], I["iyz"]], [I["ixz"], I["iyz"], I["izz"]]])
        I_Bcm = M.Shift(M.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
        np.testing.assert_allclose(I_Bcm, I_com, atol=1e-12)


@pytest.mark.parametrize("pose", ["at_urdf_zero", "at_pypot_zero"])
def test_joint_frames_fk_match_json(scene: Scene, data: dict, pose: str) -> None:
    values = {} if pose == "at_urdf_zero" else vm.PYPOT_ZERO_Q
    scene.set_q(values)
    pelvis = scene.plant.GetFrameByName("pelvis")
    np.testing.assert_allclose(scene.pose("pelvis").GetAsMatrix4(), np.eye(4), atol=1e-15)
    for name, ref in data["derived_geometry"][pose]["joint_frames"].items():
        joint = scene.plant.GetJointByName(name)
        X_PJ = joint.frame_on_child().CalcPose(scene.plant_context, pelvis)
        np.testing.assert_allclose(X_PJ.translation(), ref["origin_in_pelvis_m"], atol=1e-3, err_msg=name)
        X_PJp = joint.frame_on_parent().CalcPose(scene.plant_context, pelvis)
        np.testing.assert_allclose(X_PJp.translation(), ref["origin_in_pelvis_m"], atol=1e-3, err_msg=name)
        axis = X_PJ.rotation().matrix() @ joint.revolute_axis()
        np.testing.assert_allclose(axis, ref["axis_in_pelvis"], atol=1e-3, err_msg=name)


def test_pypot_zero_q_matches_json(data: dict) -> None:
    ref = data["derived_geometry"]["pypot_zero_q_rad"]
    for name, q in vm.PYPOT_ZERO_Q.items():
        assert q == pytest.approx(ref[name], abs=1e-6), name


def test_no_self_collision_at_pypot_zero(scene_objects: Scene) -> None:
    scene_objects.set_q(vm.PYPOT_ZERO_Q)
    assert scene_objects.penetrating_pairs() == []
    query = scene_objects.query()
    assert not query.HasCollisions()
    distances = query.ComputeSignedDistancePairwiseClosestPoints(1.0)
    closest = min(distances, key=lambda d: d.distance)
    pair = (scene_objects.body_name(query, closest.id_A), scene_objects.body_name(query, closest.id_B))
    print(f"min clearance at pypot zero: {closest.distance * 1e3:.1f} mm between {pair}")
    # The hulls of the respondable meshes (models/README.md quotes this figure).
    assert closest.distance == pytest.approx(0.0220, abs=5e-5) and set(pair) == {"chest", "l_upper_arm"}
    # The table is in the scene and checked against the robot.
    names = {scene_objects.body_name(query, d.id_A) for d in distances} | {scene_objects.body_name(query, d.id_B) for d in distances}
    assert {"table_top", "cup"} <= names


@pytest.mark.parametrize("pose", ["at_urdf_zero", "at_pypot_zero"])
def test_the_shoulder_mounts_are_filtered_against_the_chest_because_their_hulls_overlap(scene: Scene, pose: str) -> None:
    from vfi_drake.constraints.scene_geometry import convex_core
    from vfi_drake.core.shape_features import pair_features

    scene.set_q({} if pose == "at_urdf_zero" else vm.PYPOT_ZERO_Q)
    inspector = scene.scene_graph.model_inspector()

    def hull(body):
        (gid,) = scene.plant.GetCollisionGeometriesForBody(scene.plant.GetBodyByName(body))
        return convex_core(inspector.GetShape(gid)), scene.pose(body).multiply(inspector.GetPoseInFrame(gid)).GetAsMatrix4()

    for s in ("l", "r"):
        assert pair_features(*hull("chest"), *hull(f"{s}_shoulder")).d.min() < 0.0
        assert 0.0 < pair_features(*hull("chest"), *hull(f"{s}_shoulder_motor")).d.min() < 0.01


def test_no_self_collision_at_urdf_zero(scene: Scene) -> None:
    scene.set_q({})
    assert scene.penetrating_pairs() == []


def test_forearm_through_torso_collides(scene: Scene) -> None:
    for name in ("l_arm_z", "l_elbow_y"):
        lower, upper = vm.joint_limits(scene.plant, [name])
        assert lower[0] <= FOREARM_THROUGH_TORSO[name] <= upper[0]
    scene.set_q(FOREARM_THROUGH_TORSO)
    pairs = scene.penetrating_pairs()
    hits = {a if b == "l_forearm" else b for a, b, _ in pairs if "l_forearm" in (a, b)}
    assert hits & TORSO_BODIES, pairs


def test_generated_sdf_is_up_to_date(data: dict) -> None:
    spec = importlib.util.spec_from_file_location("build_poppy_model", REPO / "models" / "build_poppy_model.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up in sys.modules
    try:
        spec.loader.exec_module(module)
    finally:
        del sys.modules[spec.name]
    assert module.build_sdf(data) == (REPO / "models" / "poppy_upper_body.sdf").read_text(), (
        "models/poppy_upper_body.sdf is stale: run `python models/build_poppy_model.py`"
    )


def test_public_frames(scene: Scene, data: dict) -> None:
    plant = scene.plant
    for name in PUBLIC_FRAMES:
        frame = plant.GetFrameByName(name, scene.poppy)
        expected_body = "chest" if name == "torso_line" else f"{name[0]}_forearm"
        assert frame.body().name() == expected_body, name
    scene.set_q({})
    assert np.allclose(scene.pose("torso_line").rotation().col(2), [0, 0, 1], atol=1e-9)
    for s in ("l", "r"):
        # Elbow frame at the elbow joint; hand on the forearm line's +z axis at the forearm tip.
        joint = plant.GetJointByName(f"{s}_elbow_y")
        np.testing.assert_allclose(
            scene.pose(f"{s}_elbow").translation(),
            joint.frame_on_child().CalcPoseInWorld(scene.plant_context).translation(), atol=1e-12)
        X_LH = plant.GetFrameByName(f"{s}_hand").CalcPose(scene.plant_context, plant.GetFrameByName(f"{s}_forearm_line"))
        np.testing.assert_allclose(X_LH.translation()[:2], [0, 0], atol=1e-12)
        link = next(l for l in data["links"] if l["name"] == f"{s}_forearm")
        assert X_LH.translation()[2] == pytest.approx(link["collision"]["mesh"]["bbox_max_m"][1], abs=2e-3)
        # Cup axis: up when the upper arm hangs and the elbow is flexed 90 deg (forearm forward).
        elbow = -math.pi / 2 if s == "l" else math.pi / 2
        scene.set_q({**vm.PYPOT_ZERO_Q, f"{s}_elbow_y": elbow})
        along = scene.pose(f"{s}_forearm_line").rotation().col(2)
        np.testing.assert_allclose(along, [0, -1, 0], atol=5e-3)  # forward
        cup = scene.pose(f"{s}_cup")
        np.testing.assert_allclose(cup.rotation().col(2), [0, 0, 1], atol=1e-9)
        np.testing.assert_allclose(cup.translation(), scene.pose(f"{s}_hand").translation(), atol=1e-12)
        scene.set_q({})


def test_table_and_cup_placement() -> None:
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    poppy = vm.add_poppy(plant)
    X = RigidTransform(RotationMatrix.MakeZRotation(0.3), [0.1, -0.4, 0.05])
    table = vm.add_table(plant, X)
    cup = vm.add_cup(plant, poppy)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    assert plant.GetModelInstanceName(table) == "table" and plant.GetModelInstanceName(cup) == "cup"
    np.testing.assert_allclose(plant.GetFrameByName("table_top").CalcPoseInWorld(context).GetAsMatrix4(), X.GetAsMatrix4(), atol=1e-15)
    inspector = scene_graph.model_inspector()
    (gid,) = plant.GetCollisionGeometriesForBody(plant.GetBodyByName("table_top"))
    box = inspector.GetShape(gid)
    assert isinstance(box, Box) and (box.width(), box.depth(), box.height()) == pytest.approx((0.40, 0.30, 0.02))
    # Box centre half a thickness below the top face.
    np.testing.assert_allclose(inspector.GetPoseInFrame(gid).translation(), [0, 0, -0.01], atol=1e-15)
    X_cup = plant.GetFrameByName("cup").CalcPose(context, plant.GetFrameByName("l_cup"))
    np.testing.assert_allclose(X_cup.GetAsMatrix4(), np.eye(4), atol=1e-15)
    assert plant.GetBodyByName("cup").default_mass() == pytest.approx(0.02)


def test_table_custom_size() -> None:
    plant = MultibodyPlant(0.0)
    scene_graph = SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    vm.add_table(plant, RigidTransform([0.0, -0.3, 0.1]), size=(0.5, 0.6, 0.04))
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    (gid,) = plant.GetCollisionGeometriesForBody(plant.GetBodyByName("table_top"))
    box = inspector.GetShape(gid)
    assert (box.width(), box.depth(), box.height()) == pytest.approx((0.5, 0.6, 0.04))
    np.testing.assert_allclose(inspector.GetPoseInFrame(gid).translation(), [0, 0, -0.02], atol=1e-15)
    with pytest.raises(ValueError):
        vm.add_table(plant, RigidTransform(), size=(0.5, -1.0, 0.02))


def test_poppy_q_and_errors(scene: Scene) -> None:
    q = vm.poppy_q(scene.plant, {"l_elbow_y": -0.5, "head_z": 0.25})
    assert q.shape == (15,)
    idx = vm.joint_position_indices(scene.plant, ["l_elbow_y", "head_z"])
    np.testing.assert_array_equal(q[idx], [-0.5, 0.25])
    assert np.count_nonzero(q) == 2
    with pytest.raises(ValueError, match="l_wrist"):
        vm.poppy_q(scene.plant, {"l_wrist": 0.1})
    with pytest.raises(ValueError, match="head_z"):
        vm.poppy_q(scene.plant, {"head_z": float("nan")})
    with pytest.raises(ValueError, match="nope"):
        vm.joint_limits(scene.plant, ["nope"])
    with pytest.raises(ValueError, match="nope"):
        vm.joint_velocity_indices(scene.plant, ["nope"])


# --------------------------------------------------------------------------- the Poppy meshes


def _converter():
    spec = importlib.util.spec_from_file_location("convert_meshes", REPO / "models" / "convert_meshes.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _obj_vertices(path: Path) -> np.ndarray:
    return np.array([[float(x) for x in line.split()[1:4]] for line in path.read_text().splitlines() if line.startswith("v ")])


def test_links_show_the_visual_meshes_and_collide_as_their_respondable_hulls(scene: Scene, data: dict) -> None:
    inspector = scene.scene_graph.model_inspector()
    for link in data["links"]:
        body = scene.plant.GetBodyByName(link["name"])
        (collision,) = scene.plant.GetCollisionGeometriesForBody(body)
        shape = inspector.GetShape(collision)
        assert isinstance(shape, Convex), link["name"]
        path = Path(str(shape.source().path()))
        assert path == vm.MODELS_DIR / "meshes" / f"{link['name']}_respondable.obj"
        # SceneGraph takes the hull of the respondable mesh: its corners are mesh vertices (all of
        # them but for the chest's and the abdomen's concave notches), its box the mesh's.
        hull = shape.GetConvexHull()
        V = _obj_vertices(path)
        H = np.array([hull.vertex(i) for i in range(hull.num_vertices())])
        assert np.min(np.linalg.norm(H[:, None] - V[None], axis=2), axis=1).max() < 1e-6
        assert (len(H) == len(V)) == (link["name"] not in ("chest", "abdomen")), (link["name"], len(H), len(V))
        np.testing.assert_allclose(H.min(axis=0), link["collision"]["mesh"]["bbox_min_m"], atol=2e-6)
        np.testing.assert_allclose(H.max(axis=0), link["collision"]["mesh"]["bbox_max_m"], atol=2e-6)
        visuals = scene.plant.GetVisualGeometriesForBody(body)
        (visual,) = [g for g in visuals if inspector.GetProperties(g, Role.kIllustration) is not None]
        mesh = inspector.GetShape(visual)
        assert isinstance(mesh, Mesh) and Path(str(mesh.source().path())).name == f"{link['name']}_visual.obj"
        # Decimated (vertex clustering pulls corners in by up to half a cell), it still spans the
        # original's bounding box to a few millimetres.
        W = _obj_vertices(vm.MODELS_DIR / "meshes" / f"{link['name']}_visual.obj")
        np.testing.assert_allclose(W.min(axis=0), link["visual"]["mesh"]["bbox_min_m"], atol=5e-3)
        np.testing.assert_allclose(W.max(axis=0), link["visual"]["mesh"]["bbox_max_m"], atol=5e-3)


def test_the_shipped_meshes_stay_small() -> None:
    meshes = sorted((vm.MODELS_DIR / "meshes").glob("*.obj"))
    assert len(meshes) == 32
    assert sum(p.stat().st_size for p in meshes) < 1_000_000
    limit = _converter().MAX_VISUAL_TRIANGLES
    for p in meshes:
        faces = sum(1 for line in p.read_text().splitlines() if line.startswith("f "))
        assert faces <= (limit if p.stem.endswith("_visual") else 400), p.name


def test_the_stl_converter_reads_binary_and_ascii_and_decimates(tmp_path: Path) -> None:
    conv = _converter()
    # A closed tetrahedron-like fan: a sphere sampled as an STL soup (repeated vertices).
    phi, theta = np.meshgrid(np.linspace(0, np.pi, 40), np.linspace(0, 2 * np.pi, 80))
    P = 0.05 * np.stack([np.sin(phi) * np.cos(theta), np.sin(phi) * np.sin(theta), np.cos(phi)], -1)
    tris = np.concatenate([np.stack([P[:-1, :-1], P[1:, :-1], P[1:, 1:]], 2).reshape(-1, 3, 3),
                           np.stack([P[:-1, :-1], P[1:, 1:], P[:-1, 1:]], 2).reshape(-1, 3, 3)]).astype(np.float32)
    binary = tmp_path / "src" / "ball_visual.STL"
    binary.parent.mkdir()
    header = b"binary stl".ljust(80, b" ")
    rec = np.zeros(len(tris), dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]))
    rec["v"] = tris
    binary.write_bytes(header + np.uint32(len(tris)).tobytes() + rec.tobytes())
    ascii_stl = tmp_path / "src" / "ball_respondable.stl"
    body = "".join("facet normal 0 0 0\n outer loop\n" + "".join(f"  vertex {float(x)!r} {float(y)!r} {float(z)!r}\n" for x, y, z in t)
                   + " endloop\nendfacet\n" for t in tris[:200])
    ascii_stl.write_text("solid ball\n" + body + "endsolid ball\n")
    np.testing.assert_array_equal(conv.read_stl(binary), tris.astype(np.float64))
    np.testing.assert_allclose(conv.read_stl(ascii_stl), tris[:200], atol=1e-7)
    written = conv.convert(binary.parent, tmp_path / "out")
    assert sorted(p.name for p in written) == ["ball_respondable.obj", "ball_visual.obj"]
    V = _obj_vertices(tmp_path / "out" / "ball_visual.obj")
    faces = [line for line in (tmp_path / "out" / "ball_visual.obj").read_text().splitlines() if line.startswith("f ")]
    assert len(tris) > conv.MAX_VISUAL_TRIANGLES >= len(faces) > 0.5 * conv.MAX_VISUAL_TRIANGLES
    np.testing.assert_allclose(np.linalg.norm(V, axis=1), 0.05, atol=2e-3)  # still the ball
    with pytest.raises(ValueError, match="neither a binary STL"):
        (tmp_path / "bad.stl").write_bytes(b"\x00" * 100)
        conv.read_stl(tmp_path / "bad.stl")
