"""Obstacles as scene bodies: the scenario's ``obstacles:`` list, registered in SceneGraph with
proximity and illustration roles.

An obstacle is a real body of the scene, not a constraint on named robot points: SceneGraph
referees it, Meshcat draws it (live and in recordings) and the scene-collision constraint
protects every robot body against it. Each entry has a ``name``, a ``shape`` spelled with
Drake's dimension names (exactly one of ``box: {size}``, ``sphere: {radius}``,
``cylinder: {radius, length}``, ``capsule: {radius, length}``, ``half_space: {}`` — the solid
below the pose's x-y plane, outward normal its +z, within :data:`HALF_SPACE_EXTENT` of the
pose — or ``convex: {file}``, the convex hull of an OBJ/VTK/glTF mesh), a ``pose`` (the scenario's pose format: the shape's centre and
orientation) and optionally a ``trajectory`` (the forms of :mod:`vfi_drake.core.trajectories`)
that moves its centre; the pose then gives only its orientation.

A static obstacle is a body of its own model instance (both named ``name``) welded to the
world, so every plant of the scene has it and the model's welded-to-world filter keeps
obstacles from being checked against each other. A moving obstacle cannot be a plant body
without adding joints to the state, so it is a frame of a second SceneGraph source,
``obstacles``, whose pose :class:`ObstaclePoses` computes from the time; its geometry is
filtered against the world and the other obstacles.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Box,
    Capsule,
    CollisionFilterDeclaration,
    Convex,
    Cylinder,
    FramePoseVector,
    GeometryFrame,
    GeometryInstance,
    GeometrySet,
    IllustrationProperties,
    MakePhongIllustrationProperties,
    ProximityProperties,
    SceneGraph,
    Sphere,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.framework import LeafSystem

from vfi_drake.core.config import require, require_positive
from vfi_drake.core.trajectories import TrajectoryConfig

#: Where a relative ``convex.file`` is looked up (the repository's ``models/`` directory).
MODELS_DIR: Path = Path(__file__).resolve().parents[2] / "models"
#: The SceneGraph source name of the moving obstacles.
MOVING_SOURCE = "obstacles"
#: A half-space is registered as a box this wide and half as deep below its surface:
#: SceneGraph's signed-distance query takes a ``HalfSpace`` only against spheres.
HALF_SPACE_EXTENT = 2.0
DEFAULT_OBSTACLE_RGBA = (0.35, 0.45, 0.75, 0.6)
_MESH_SUFFIXES = (".obj", ".vtk", ".gltf")


@dataclass
class PoseConfig:
    """A pose: translation ``xyz`` (m) and fixed-axis roll-pitch-yaw ``rpy`` (rad)."""

    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("xyz", "rpy"):
            arr = np.asarray(getattr(self, name), float)
            require(arr.shape == (3,) and bool(np.all(np.isfinite(arr))), name, getattr(self, name), "must be 3 finite numbers")

    def transform(self) -> RigidTransform:
        return RigidTransform(RollPitchYaw(np.asarray(self.rpy, float)), np.asarray(self.xyz, float))


@dataclass
class BoxShapeConfig:
    """Drake's ``Box``: full side lengths ``size`` = (width, depth, height) along x, y, z (m)."""

    size: tuple[float, float, float] = (0.1, 0.1, 0.1)

    def __post_init__(self) -> None:
        for i, s in enumerate(self.size):
            require_positive(f"size[{i}]", s)

    def make(self) -> Box:
        return Box(*(float(s) for s in self.size))


@dataclass
class SphereShapeConfig:
    """Drake's ``Sphere`` of ``radius`` (m)."""

    radius: float = 0.05

    def __post_init__(self) -> None:
        require_positive("radius", self.radius)

    def make(self) -> Sphere:
        return Sphere(float(self.radius))


@dataclass
class CylinderShapeConfig:
    """Drake's ``Cylinder``: ``radius`` and ``length`` (m) along its z axis, centred."""

    radius: float = 0.05
    length: float = 0.1

    def __post_init__(self) -> None:
        require_positive("radius", self.radius)
        require_positive("length", self.length)

    def make(self) -> Cylinder:
        return Cylinder(float(self.radius), float(self.length))


@dataclass
class CapsuleShapeConfig:
    """Drake's ``Capsule``: a segment of ``length`` (m, the cylinder part) along z swept by ``radius``."""

    radius: float = 0.05
    length: float = 0.1

    def __post_init__(self) -> None:
        require_positive("radius", self.radius)
        require_positive("length", self.length)

    def make(self) -> Capsule:
        return Capsule(float(self.radius), float(self.length))


@dataclass
class HalfSpaceShapeConfig:
    """The solid z ≤ 0 of the obstacle's pose (outward normal +z), as a box
    :data:`HALF_SPACE_EXTENT` wide (module docstring) whose top face is that plane."""

    def make(self) -> Box:
        return Box(HALF_SPACE_EXTENT, HALF_SPACE_EXTENT, 0.5 * HALF_SPACE_EXTENT)

    def offset(self) -> RigidTransform:
        """The box's centre in the obstacle's frame: half its depth below the surface."""
        return RigidTransform([0.0, 0.0, -0.25 * HALF_SPACE_EXTENT])


@dataclass
class ConvexShapeConfig:
    """Drake's ``Convex``: the convex hull of the mesh in ``file`` (OBJ, VTK or glTF; a relative
    path is looked up in the repository's ``models/``), scaled by ``scale``."""

    file: str = ""
    scale: float = 1.0

    def __post_init__(self) -> None:
        require(isinstance(self.file, str) and self.file != "", "file", self.file, "must name a mesh file")
        path = self.path()
        require(path.suffix.lower() in _MESH_SUFFIXES, "file", self.file,
                f"must be an {'/'.join(s[1:].upper() for s in _MESH_SUFFIXES)} mesh (Drake's collision formats; convert STL first)")
        require(path.is_file(), "file", self.file, f"no such file ({path})")
        require_positive("scale", self.scale)

    def path(self) -> Path:
        p = Path(self.file)
        return p if p.is_absolute() else MODELS_DIR / p

    def make(self) -> Convex:
        return Convex(str(self.path()), float(self.scale))


_SHAPE_KEYS = ("box", "sphere", "cylinder", "capsule", "half_space", "convex")


@dataclass
class ShapeConfig:
    """Exactly one of the shapes, under Drake's name for it."""

    box: BoxShapeConfig | None = None
    sphere: SphereShapeConfig | None = None
    cylinder: CylinderShapeConfig | None = None
    capsule: CapsuleShapeConfig | None = None
    half_space: HalfSpaceShapeConfig | None = None
    convex: ConvexShapeConfig | None = None

    def __post_init__(self) -> None:
        given = [k for k in _SHAPE_KEYS if getattr(self, k) is not None]
        require(len(given) == 1, "shape", given or None, f"give exactly one of {list(_SHAPE_KEYS)}")

    @property
    def kind(self) -> str:
        return next(k for k in _SHAPE_KEYS if getattr(self, k) is not None)

    def make(self):
        """The pydrake Shape."""
        return getattr(self, self.kind).make()

    def offset(self) -> RigidTransform:
        """The shape's pose in the obstacle's frame (identity but for a half-space)."""
        return self.half_space.offset() if self.half_space is not None else RigidTransform()


@dataclass
class ObstacleConfig:
    """One entry of the scenario's ``obstacles:`` list (module docstring).

    ``color``: RGBA of its illustration. With ``trajectory`` the obstacle's centre follows it
    (absolute positions, as for ``moving_sphere``) and ``pose.xyz`` must be left at zero.
    """

    name: str
    shape: ShapeConfig
    pose: PoseConfig = field(default_factory=PoseConfig)
    trajectory: TrajectoryConfig | None = None
    color: tuple[float, float, float, float] = DEFAULT_OBSTACLE_RGBA

    def __post_init__(self) -> None:
        require(isinstance(self.name, str) and self.name.strip() != "" and "::" not in self.name, "name", self.name,
                "must be a non-empty name without '::'")
        c = np.asarray(self.color, float)
        require(c.shape == (4,) and bool(np.all((c >= 0) & (c <= 1))), "color", self.color, "must be 4 numbers in [0, 1]")
        if self.trajectory is not None:
            require(not np.any(self.pose.xyz), "pose.xyz", self.pose.xyz,
                    "must be [0, 0, 0] for a moving obstacle (its trajectory gives the position; the pose its orientation)")
            require(self.shape.kind != "half_space", "shape", "half_space", "a half-space cannot move (use moving_plane)")

    @property
    def moving(self) -> bool:
        return self.trajectory is not None

    def pose_at(self, t: float) -> RigidTransform:
        """The obstacle's pose in the world at time ``t``."""
        X = self.pose.transform()
        if self.trajectory is None:
            return X
        return RigidTransform(X.rotation(), np.asarray(self.trajectory.position(t), float))


def _drawn_shape(obstacle: ObstacleConfig):
    """What Meshcat draws, and where in the obstacle's frame: the shape, a thin square patch
    for a half-space (the box below it would hide the robot's lower parts)."""
    if obstacle.shape.kind == "half_space":
        return Box(HALF_SPACE_EXTENT, HALF_SPACE_EXTENT, 0.002), RigidTransform([0.0, 0.0, -0.001])
    return obstacle.shape.make(), RigidTransform()


def add_static_obstacle(plant: MultibodyPlant, obstacle: ObstacleConfig, *, model_name: str | None = None,
                        body_name: str | None = None, X_BG: RigidTransform | None = None) -> None:
    """Weld a body carrying ``obstacle``'s shape (proximity and illustration) to the world of an
    un-finalized ``plant``, at ``obstacle.pose``. ``X_BG`` places the shape in the body frame
    (identity: the body frame is the shape's centre)."""
    instance = plant.AddModelInstance(model_name or obstacle.name)
    body = plant.AddRigidBody(body_name or obstacle.name, instance, SpatialInertia.Zero())
    X_BG = X_BG if X_BG is not None else RigidTransform()
    if plant.geometry_source_is_registered():  # a plant without SceneGraph (a controller's) has no geometry
        plant.RegisterCollisionGeometry(body, X_BG.multiply(obstacle.shape.offset()), obstacle.shape.make(),
                                        f"{body.name()}_collision", ProximityProperties())
        drawn, X_GD = _drawn_shape(obstacle)
        plant.RegisterVisualGeometry(body, X_BG.multiply(X_GD), drawn, f"{body.name()}_visual",
                                     np.asarray(obstacle.color, float))
    plant.WeldFrames(plant.world_frame(), body.body_frame(), obstacle.pose.transform())


class ObstaclePoses(LeafSystem):
    """The SceneGraph source of the moving obstacles: one frame each, posed at
    :meth:`ObstacleConfig.pose_at` of the context's time."""

    def __init__(self, scene_graph: SceneGraph, obstacles: list[ObstacleConfig]) -> None:
        super().__init__()
        self.obstacles = [o for o in obstacles if o.moving]
        self.source_id = scene_graph.RegisterSource(MOVING_SOURCE)
        self.frame_ids = []
        self.geometry_ids = []
        for o in self.obstacles:
            frame_id = scene_graph.RegisterFrame(self.source_id, GeometryFrame(o.name))
            gid = scene_graph.RegisterGeometry(self.source_id, frame_id, GeometryInstance(RigidTransform(), o.shape.make(), o.name))
            scene_graph.AssignRole(self.source_id, gid, ProximityProperties())
            drawn, X_GD = _drawn_shape(o)
            visual = scene_graph.RegisterGeometry(self.source_id, frame_id, GeometryInstance(X_GD, drawn, f"{o.name}_visual"))
            scene_graph.AssignRole(self.source_id, visual, _illustration(o.color))
            self.frame_ids.append(frame_id)
            self.geometry_ids.append(gid)
        self.DeclareAbstractOutputPort("geometry_pose", lambda: AbstractValue.Make(FramePoseVector()), self._calc)

    def trajectory_of_frame(self) -> dict:
        """SceneGraph frame id → the obstacle's config (its trajectory moves the frame)."""
        return dict(zip(self.frame_ids, self.obstacles))

    def _calc(self, context, output) -> None:
        poses = output.get_mutable_value()
        t = context.get_time()
        for frame_id, o in zip(self.frame_ids, self.obstacles):
            poses.set_value(frame_id, o.pose_at(t))


def _illustration(color) -> IllustrationProperties:
    return MakePhongIllustrationProperties(np.asarray(color, float))


def add_moving_obstacles(builder, scene_graph: SceneGraph, plant: MultibodyPlant,
                         obstacles: list[ObstacleConfig]) -> ObstaclePoses | None:
    """Register the moving ones of ``obstacles`` with ``scene_graph`` as a source of their own,
    connect the system that poses them, and filter them against each other and against the
    static ones (bodies of the finalized ``plant``). ``None`` if none moves."""
    if not any(o.moving for o in obstacles):
        return None
    poses = builder.AddSystem(ObstaclePoses(scene_graph, obstacles))
    poses.set_name("obstacle_poses")
    builder.Connect(poses.get_output_port(0), scene_graph.get_source_pose_port(poses.source_id))
    static = [g for o in obstacles if not o.moving
              for g in plant.GetCollisionGeometriesForBody(plant.GetBodyByName(o.name))]
    decl = CollisionFilterDeclaration().ExcludeWithin(GeometrySet(list(poses.geometry_ids) + static))
    scene_graph.collision_filter_manager().Apply(decl)
    return poses


__all__ = [
    "PoseConfig",
    "BoxShapeConfig",
    "SphereShapeConfig",
    "CylinderShapeConfig",
    "CapsuleShapeConfig",
    "HalfSpaceShapeConfig",
    "ConvexShapeConfig",
    "ShapeConfig",
    "ObstacleConfig",
    "ObstaclePoses",
    "add_static_obstacle",
    "add_moving_obstacles",
    "MOVING_SOURCE",
    "MODELS_DIR",
]
