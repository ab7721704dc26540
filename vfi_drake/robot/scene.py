"""The one scene builder: Poppy, its cup and the obstacles of a scenario (the table among them),
into a plant or a small plant + SceneGraph diagram for geometric queries.

Every model of the scene — the station's, the controllers' plants, the scene-collision
constraint's SceneGraph model, the campaign's start checks and the hardware start-up check —
is built here, so they cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.framework import DiagramBuilder

from vfi_drake.constraints.base import BuildContext
from vfi_drake.control.config import ControllerConfig
from vfi_drake.control.factory import controller_for_level
from vfi_drake.core.config import ConfigError, to_dict
from vfi_drake.robot.model import POPPY_JOINTS, add_cup, add_poppy, joint_position_indices, joint_velocity_indices
from vfi_drake.robot.obstacles import ObstaclePoses, add_moving_obstacles, add_static_obstacle
from vfi_drake.robot.scenario import TABLE_BODY, Scenario

#: The model instance name of the robot in every scene (the constraints' ``robot_model``).
ROBOT_MODEL = "poppy"


def add_scene(plant: MultibodyPlant, scenario: Scenario, *, joint_limits: bool = True) -> None:
    """Poppy, its cup and the static obstacles of ``scenario`` (the table first) into an
    un-finalized ``plant``; the moving ones need a SceneGraph (:func:`add_scene_sources`)."""
    poppy = add_poppy(plant)
    if scenario.cup is not None:
        add_cup(plant, poppy, scenario.cup.frame, scenario.cup.base_offset)
    for i, obstacle in enumerate(scenario.obstacles):
        if plant.HasBodyNamed(obstacle.name) or plant.HasModelInstanceNamed(obstacle.name) or obstacle.name == TABLE_BODY:
            raise ConfigError(f"{scenario.name}.obstacles[{i}].name = {obstacle.name!r}: the scene already has a body "
                              "or model of that name")
    for obstacle in scenario.scene_obstacles():
        if not obstacle.moving:
            table = obstacle.name == TABLE_BODY
            add_static_obstacle(plant, obstacle, model_name="table" if table else None)
    if not joint_limits:
        for name in POPPY_JOINTS:
            joint = plant.GetJointByName(name)
            joint.set_position_limits([-np.inf], [np.inf])


def check_joint_order(plant: MultibodyPlant) -> None:
    """The ports promise POPPY_JOINTS order; the SDF declares the joints in that order, and this
    keeps it that way should the model change."""
    expected = np.arange(len(POPPY_JOINTS))
    if not (np.array_equal(joint_position_indices(plant, POPPY_JOINTS), expected)
            and np.array_equal(joint_velocity_indices(plant, POPPY_JOINTS), expected)):
        raise RuntimeError("the Poppy model's joint order no longer matches POPPY_JOINTS")
    if plant.num_actuators():
        acts = [plant.get_joint_actuator(i).joint().name() for i in plant.GetJointActuatorIndices()]
        if acts != list(POPPY_JOINTS):
            raise RuntimeError(f"actuator order {acts} does not match POPPY_JOINTS")


#: Finalized prototypes of the scene's systems, per process, keyed on what ``add_scene`` reads
#: (:func:`scene_key`): parsing the models takes tens of milliseconds a plant (SDFormat's fixed
#: cost per file), a scalar-conversion clone of a finalized prototype about one. A clone is its own
#: system with its own contexts; the prototypes themselves are never handed out.
_PROTOTYPES: dict[tuple, object] = {}


def scene_key(scenario: Scenario, **options) -> str:
    """What :func:`add_scene` builds from ``scenario`` (the cup and the scene's obstacles) and
    ``options``, as a string: equal keys give the same scene."""
    return repr((to_dict(scenario.cup), [to_dict(o) for o in scenario.scene_obstacles()], sorted(options.items())))


def scene_prototype(kind: str, scenario: Scenario, build, **options):
    """This process's prototype ``kind`` of the scene of ``scenario`` built with ``options``:
    ``build()`` on first use. Callers clone it; they never change or hand it out."""
    key = (kind, scene_key(scenario, **options))
    proto = _PROTOTYPES.get(key)
    if proto is None:
        proto = _PROTOTYPES[key] = build()
    return proto


def _build_controller_plant(scenario: Scenario) -> MultibodyPlant:
    plant = MultibodyPlant(time_step=0.0)
    add_scene(plant, scenario)
    plant.Finalize()
    check_joint_order(plant)
    return plant


def make_controller_plant(scenario: Scenario) -> MultibodyPlant:
    """A finalized continuous plant of the same model (cup and table included), for controllers:
    a clone of this process's prototype of the scene."""
    return scene_prototype("controller_plant", scenario, lambda: _build_controller_plant(scenario)).Clone()


def add_scene_sources(builder: DiagramBuilder, scene_graph, plant: MultibodyPlant, scenario: Scenario) -> ObstaclePoses | None:
    """The moving obstacles of ``scenario`` as a SceneGraph source of their own, posed from the
    time, next to the finalized ``plant`` (``None`` if nothing moves)."""
    return add_moving_obstacles(builder, scene_graph, plant, scenario.scene_obstacles())


@dataclass
class SceneModel:
    """A finalized continuous plant of the scene registered with its own SceneGraph, in a small
    diagram with one context: set positions on ``plant_context`` (and the time, for moving
    obstacles), query through ``query_object()``. ``moving_frames`` maps the SceneGraph frame id
    of each moving obstacle to its config (``trajectory``, ``pose_at``)."""

    diagram: object
    plant: MultibodyPlant
    scene_graph: object
    context: object
    plant_context: object
    scene_graph_context: object
    moving_frames: dict = field(default_factory=dict)

    def set_positions(self, q: np.ndarray) -> None:
        self.plant.SetPositions(self.plant_context, q)

    def set_time(self, t: float) -> None:
        self.context.SetTime(float(t))

    def query_object(self):
        return self.scene_graph.get_query_output_port().Eval(self.scene_graph_context)


def _build_scene_model(scenario: Scenario) -> SceneModel:
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_scene(plant, scenario)
    plant.Finalize()
    check_joint_order(plant)
    poses = add_scene_sources(builder, scene_graph, plant, scenario)
    diagram = builder.Build()
    return _scene_model(diagram, plant, scene_graph, poses.trajectory_of_frame() if poses is not None else {})


def _scene_model(diagram, plant: MultibodyPlant, scene_graph, moving_frames: dict) -> SceneModel:
    context = diagram.CreateDefaultContext()
    return SceneModel(diagram, plant, scene_graph, context, plant.GetMyMutableContextFromRoot(context),
                      scene_graph.GetMyMutableContextFromRoot(context), moving_frames)


def build_scene_model(scenario: Scenario) -> SceneModel:
    """The scene of ``scenario`` as a :class:`SceneModel`. Without moving obstacles (their pose
    sources are Python systems, which do not clone) its diagram is a clone of this process's
    prototype of the scene."""
    if any(o.moving for o in scenario.scene_obstacles()):
        return _build_scene_model(scenario)
    proto = scene_prototype("scene_model", scenario, lambda: _build_scene_model(scenario))
    diagram = proto.diagram.Clone()
    return _scene_model(diagram, diagram.GetSubsystemByName(proto.plant.get_name()),
                        diagram.GetSubsystemByName(proto.scene_graph.get_name()), {})


def build_context(scenario: Scenario, controlled_joints: list[str] | None = None) -> BuildContext:
    """What the constraints of ``scenario`` need besides the plant: the controlled joints, the
    control period and a factory of the scene's SceneGraph model."""
    joints = scenario.controlled_joints if controlled_joints is None else controlled_joints
    return BuildContext(controlled_joints=tuple(joints), time_step=float(scenario.time_step),
                        scene_model=lambda: build_scene_model(scenario), robot_model=ROBOT_MODEL)


def make_controller(level: str, plant: MultibodyPlant, config: ControllerConfig, controlled_joints: list[str],
                    scenario: Scenario | None = None):
    """The velocity (eq. 1) or torque (eqs. 2–4) controller for ``level`` on ``plant``; the
    scenario gives the control period and the scene geometry its constraints may need."""
    context = build_context(scenario, controlled_joints) if scenario is not None else None
    return controller_for_level(level, plant, config, controlled_joints, context)


__all__ = ["build_context", "make_controller", "ROBOT_MODEL", "SceneModel", "add_scene", "add_scene_sources", "build_scene_model",
           "check_joint_order", "make_controller_plant", "scene_key", "scene_prototype"]
