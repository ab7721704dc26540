"""The Poppy "station": one builder, the same exported ports for every backend.

``MakePoppyStation(scenario, meshcat=None, hardware=False)`` returns a Diagram with

- input ``command``: joint velocities (``velocity`` mode, and the real robot) or joint torques
  (``torque`` mode), 15 entries in :data:`~vfi_drake.robot.model.POPPY_JOINTS` order;
- output ``state``: ``[q, v]`` (30), the same order;
- output ``query_object``: SceneGraph's QueryObject, for any geometric query;
- output ``collisions``: the penetrating collision-geometry pairs (a list of
  :class:`CollisionPair`) — SceneGraph is the referee for every safety claim.

The scene is :func:`~vfi_drake.robot.scene.add_scene`'s: the robot, the cup and every obstacle
of the scenario (moving ones posed by their own SceneGraph source), so they are referee'd,
drawn in Meshcat and recorded like the robot. Moving obstacles are not bodies of the physics
plant: in torque mode they exert no contact forces (the station's SceneGraph filters them
against the plant's geometry, so ``query_object`` does not pair them with it there), and the
referee still sees them (:class:`CollisionReferee`).

Backends: ``velocity`` mode is kinematic (the commanded q̇ is integrated at ``time_step`` and
positions drive SceneGraph, like a position-controlled servo); ``torque`` mode is a discrete
MultibodyPlant with actuators; ``hardware=True`` replaces the backend with the pypot interface
(:mod:`vfi_drake.robot.hardware`) and SceneGraph follows the measured positions. Controllers own a
separate plant (:func:`make_controller_plant`), so the station exposes no internals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    CollisionFilterDeclaration,
    GeometrySet,
    Meshcat,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    QueryObject,
    Role,
    SceneGraph,
)
from pydrake.multibody.tree import BodyIndex
from pydrake.multibody.plant import (AddMultibodyPlant, ContactModel, ContactResults, MultibodyPlant,
                                     MultibodyPlantConfig)
from pydrake.systems.framework import BasicVector, Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.rendering import MultibodyPositionToGeometryPose

from vfi_drake.robot.model import POPPY_JOINTS
from vfi_drake.robot.scenario import Scenario
from vfi_drake.robot.scene import add_scene, add_scene_sources, check_joint_order, scene_prototype


@dataclass(frozen=True)
class CollisionPair:
    """Two bodies whose collision geometries penetrate by ``depth`` metres."""

    body_a: str
    body_b: str
    depth: float


def physics_config(time_step: float) -> MultibodyPlantConfig:
    """The torque backend's discrete plant: Drake's defaults (SAP) except two settings that
    compute the same ``x_{n+1}`` bit for bit with less work (tests/test_station.py holds both):

    - ``use_sampled_output_ports=False``. Sampled output ports make every step store the plant's
      outputs as state (contact results, reaction forces, ...), through an unrestricted update;
      the station exports only the state, which is the same either way, and its referee reads
      the contact results at the step's own state (:class:`CollisionReferee`);
    - ``contact_model="point"`` instead of the default hydroelastic with point-contact fallback:
      no collision geometry of the scenes is hydroelastic, so the default falls back to point
      pairs for every pair anyway, after a per-pair hydroelastic lookup (about 1 µs a step
      without contact, 9 µs with the robot slumped into itself and the table)."""
    return MultibodyPlantConfig(time_step=time_step, use_sampled_output_ports=False, contact_model="point")


class KinematicJointIntegrator(LeafSystem):
    """Velocity-mode backend: ``q ← q + Δt·q̇_cmd`` every ``time_step``; ``v`` = the last command.

    The state output is discrete, so a direct-feedthrough controller on it forms no algebraic
    loop — the same timing as a servo that receives one goal per control period.
    """

    def __init__(self, q0: np.ndarray, time_step: float) -> None:
        super().__init__()
        n = len(q0)
        self._n = n
        self._dt = time_step
        self.DeclareVectorInputPort("command", n)
        state = self.DeclareDiscreteState(np.concatenate([q0, np.zeros(n)]))
        self.DeclarePeriodicDiscreteUpdateEvent(time_step, 0.0, self._update)
        self.DeclareStateOutputPort("state", state)

    def _update(self, context, discrete_state) -> None:
        x = context.get_discrete_state_vector().value()
        cmd = self.get_input_port(0).Eval(context)
        if not np.all(np.isfinite(cmd)):
            bad = [POPPY_JOINTS[i] if self._n == len(POPPY_JOINTS) else str(i) for i in np.flatnonzero(~np.isfinite(cmd))]
            raise ValueError(f"station command has non-finite joint velocities for {bad}: {cmd}")
        q = x[: self._n] + self._dt * cmd
        discrete_state.get_mutable_vector().SetFromVector(np.concatenate([q, cmd]))


class CollisionReferee(LeafSystem):
    """Reports every penetrating pair of collision geometry (SceneGraph's point-pair query).

    With ``contact_results`` (the torque station's referee) the pairs are read from the discrete
    plant's contact results instead: the plant's step runs SceneGraph's same point-pair query
    at the same poses (point contact, :func:`physics_config`; :func:`uses_point_contact_only`
    checks at build time that every contact is a point pair), and the
    referee at a step's time evaluates the results the step then reuses from its cache, so the
    query runs once a step instead of twice, with the same pairs, order and depths (tests/
    test_station.py). Those results depend on the command too: a read at a step's time adds no
    work (the step evaluates the command there), a read between steps would evaluate the
    controller at an extra time, so the station's Meshcat painter reads its own query-only
    referee. The moving obstacles are filtered out of the torque plant's SceneGraph (they are no
    bodies of it, and exert no contact forces); with ``moving_ids`` (their geometry ids) the
    ``moving_query`` input gives their pairs there: the query object of a copy of the station's
    SceneGraph, posed by the same sources (the plant's poses, the obstacles' pose system), in
    which every pair without a moving obstacle is filtered out instead (:class:`PoppyStation`).
    """

    def __init__(self, plant: MultibodyPlant, scene_graph: SceneGraph, moving_ids=None,
                 contact_results: bool = False) -> None:
        super().__init__()
        self._plant = plant
        self._inspector = scene_graph.model_inspector()
        self._query = self.DeclareAbstractInputPort("query_object", AbstractValue.Make(QueryObject()))
        if contact_results and not uses_point_contact_only(plant, scene_graph):
            raise ValueError("contact_results: the plant's contact results hold point pairs only with point "
                             "contact or no hydroelastic collision geometry, and no deformable body")
        self._contacts = (self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
                          if contact_results else None)
        self._moving_ids = None if moving_ids is None else set(moving_ids)
        if moving_ids is not None:
            self._moving_query = self.DeclareAbstractInputPort("moving_query", AbstractValue.Make(QueryObject()))
        self.DeclareAbstractOutputPort("collisions", lambda: AbstractValue.Make([]), self._calc)

    @property
    def reads_contact_results(self) -> bool:
        """Whether the pairs come from the plant's contact results (see the class docstring)."""
        return self._contacts is not None

    def body_name(self, geometry_id) -> str:
        body = self._plant.GetBodyFromFrameId(self._inspector.GetFrameId(geometry_id))
        return body.name() if body is not None else self._inspector.GetName(geometry_id)

    def _calc(self, context, output) -> None:
        if self._contacts is not None:
            results = self._contacts.EvalAbstract(context).get_value()
            found = [results.point_pair_contact_info(i).point_pair() for i in range(results.num_point_pair_contacts())]
        else:
            found = self._query.Eval(context).ComputePointPairPenetration()
        pairs = [CollisionPair(self.body_name(p.id_A), self.body_name(p.id_B), float(p.depth)) for p in found]
        if self._moving_ids is not None:
            pairs += self._moving_pairs(context)
        output.set_value(pairs)

    def _moving_pairs(self, context) -> list[CollisionPair]:
        moving = self._moving_ids
        return [CollisionPair(self.body_name(p.id_A), self.body_name(p.id_B), float(p.depth))
                for p in self._moving_query.Eval(context).ComputePointPairPenetration()
                if p.id_A in moving or p.id_B in moving]


def uses_point_contact_only(plant: MultibodyPlant, scene_graph: SceneGraph) -> bool:
    """Whether every contact of ``plant`` is a point pair of SceneGraph's point-pair query: no
    body is deformable, and the contact model is point contact or no collision geometry has a
    hydroelastic compliance type (so the hydroelastic-with-fallback model falls back for every
    pair)."""
    if plant.deformable_model().num_bodies() != 0:
        return False
    if plant.get_contact_model() == ContactModel.kPoint:
        return True
    inspector = scene_graph.model_inspector()
    for gid in inspector.GetAllGeometryIds(Role.kProximity):
        props = inspector.GetProximityProperties(gid)
        if props is not None and props.HasProperty("hydroelastic", "compliance_type"):
            return False
    return True


class CollisionPainter(LeafSystem):
    """Turns colliding bodies red in Meshcat (live and in recordings), as in the paper's Fig. 6."""

    RED = [1.0, 0.1, 0.1, 1.0]

    def __init__(self, meshcat: Meshcat, visualizer: MeshcatVisualizer, plant: MultibodyPlant,
                 scene_graph: SceneGraph, period: float, prefix: str = "visualizer") -> None:
        super().__init__()
        self._meshcat = meshcat
        self._visualizer = visualizer
        self._prefix = prefix
        inspector = scene_graph.model_inspector()
        # Meshcat's "color" property recolours a whole subtree, so one path per body suffices;
        # the body's first illustration colour is what it returns to.
        self._paths: dict[str, tuple[str, list[float]]] = {}
        for gid in inspector.GetAllGeometryIds(Role.kIllustration):
            body = plant.GetBodyFromFrameId(inspector.GetFrameId(gid))
            if body is None or body.name() in self._paths:
                continue
            frame_path = inspector.GetName(inspector.GetFrameId(gid)).replace("::", "/")
            props = inspector.GetIllustrationProperties(gid)
            rgba = props.GetPropertyOrDefault("phong", "diffuse", None) if props is not None else None
            color = [rgba.r(), rgba.g(), rgba.b(), rgba.a()] if rgba is not None else [0.9, 0.9, 0.9, 1.0]
            self._paths[body.name()] = (f"/drake/{prefix}/{frame_path}", color)
        self._red: set[str] = set()
        self._recording = False
        self._input = self.DeclareAbstractInputPort("collisions", AbstractValue.Make([]))
        self.DeclarePeriodicPublishEvent(period, 0.0, self._publish)
        self.DeclareForcedPublishEvent(self._publish)

    def set_recording(self, recording: bool) -> None:
        """Also write colour changes into the visualizer's recording (call with StartRecording)."""
        self._recording = recording

    def _publish(self, context) -> None:
        pairs = self._input.Eval(context)
        now = {p.body_a for p in pairs} | {p.body_b for p in pairs}
        changed = (now - self._red) | (self._red - now)
        if not changed:
            return
        recording = self._visualizer.get_mutable_recording() if self._recording else None
        frame = recording.frame(context.get_time()) if recording is not None else None
        for body in changed:
            if body not in self._paths:
                continue
            path, color = self._paths[body]
            value = self.RED if body in now else color
            self._meshcat.SetProperty(path, "color", value)
            if recording is not None:
                recording.SetProperty(frame, path, "color", value)
        self._red = now


def _build_physics_pair(scenario: Scenario) -> Diagram:
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(physics_config(scenario.time_step), builder)
    add_scene(plant, scenario, joint_limits=scenario.plant_joint_limits)
    plant.Finalize()
    check_joint_order(plant)
    return builder.Build()


def _physics_pair(builder: DiagramBuilder, scenario: Scenario) -> tuple[MultibodyPlant, SceneGraph]:
    """The torque backend's discrete plant and its SceneGraph in ``builder``, wired as
    ``AddMultibodyPlant`` wires them: clones of this process's prototype of the scene (parsing
    the models again costs tens of milliseconds; a clone about one)."""
    proto = scene_prototype("physics_pair", scenario, lambda: _build_physics_pair(scenario),
                            time_step=float(scenario.time_step), joint_limits=bool(scenario.plant_joint_limits))
    plant = builder.AddSystem(proto.GetSubsystemByName("plant").Clone())
    scene_graph = builder.AddSystem(proto.GetSubsystemByName("scene_graph").Clone())
    plant.set_name("plant")
    scene_graph.set_name("scene_graph")
    builder.Connect(plant.get_geometry_pose_output_port(), scene_graph.get_source_pose_port(plant.get_source_id()))
    builder.Connect(scene_graph.get_query_output_port(), plant.get_geometry_query_input_port())
    return plant, scene_graph


def _build_kinematic_pair(scenario: Scenario) -> tuple[MultibodyPlant, SceneGraph]:
    scene_graph = SceneGraph()
    plant = MultibodyPlant(time_step=0.0)
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    add_scene(plant, scenario)
    plant.Finalize()
    check_joint_order(plant)
    return plant, scene_graph


def _kinematic_pair(builder: DiagramBuilder, scenario: Scenario) -> tuple[MultibodyPlant, SceneGraph]:
    """The kinematic backends' plant (a source of poses only, in no diagram) and the SceneGraph
    it is registered with, in ``builder``: clones of this process's prototype of the scene."""
    plant, scene_graph = scene_prototype("kinematic_pair", scenario, lambda: _build_kinematic_pair(scenario))
    return plant.Clone(), builder.AddSystem(scene_graph.Clone())


class PoppyStation(Diagram):
    """The station Diagram (see the module docstring for its ports)."""

    def __init__(self, scenario: Scenario, meshcat: Meshcat | None = None, hardware: bool = False) -> None:
        super().__init__()
        builder = DiagramBuilder()
        q0 = scenario.initial_q()
        n = len(POPPY_JOINTS)
        self.scenario = scenario
        self.hardware_interface = None
        moving_scene_graph = None  # the torque referee's view of the moving obstacles
        if scenario.mode == "torque" and not hardware:
            plant, scene_graph = _physics_pair(builder, scenario)
            self.obstacle_poses = add_scene_sources(builder, scene_graph, plant, scenario)
            if self.obstacle_poses is not None:
                moving_scene_graph = self._moving_obstacle_scene_graph(builder, plant, scene_graph)
                # The plant's contact query must not meet geometry it does not own (its step
                # stops with an error); the referee sees the moving ones in the copy above.
                own = [g for b in range(plant.num_bodies())
                       for g in plant.GetCollisionGeometriesForBody(plant.get_body(BodyIndex(b)))]
                scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeBetween(
                    GeometrySet(list(self.obstacle_poses.geometry_ids)), GeometrySet(own)))
            plant.SetDefaultPositions(q0)
            builder.ExportInput(plant.get_actuation_input_port(), "command")
            builder.ExportOutput(plant.get_state_output_port(), "state")
        else:
            plant, scene_graph = _kinematic_pair(builder, scenario)
            self.obstacle_poses = add_scene_sources(builder, scene_graph, plant, scenario)
            if hardware:
                # Here rather than at the top so that importing the station (and vfi_drake) never
                # loads the hardware path; pypot itself is imported only when the robot is opened.
                from vfi_drake.robot.hardware.startup import make_hardware_backend

                backend = builder.AddSystem(make_hardware_backend(scenario, plant))
                self.hardware_interface = backend
            else:
                backend = builder.AddSystem(KinematicJointIntegrator(q0, scenario.time_step))
            backend.set_name("backend")
            to_pose = builder.AddSystem(MultibodyPositionToGeometryPose(plant, input_multibody_state=True))
            builder.Connect(backend.GetOutputPort("state"), to_pose.get_input_port())
            builder.Connect(to_pose.get_output_port(), scene_graph.get_source_pose_port(plant.get_source_id()))
            builder.ExportInput(backend.GetInputPort("command"), "command")
            builder.ExportOutput(backend.GetOutputPort("state"), "state")
            # MultibodyPositionToGeometryPose keeps only a reference: the station owns the plant.
            self._kinematic_plant = plant
        physics = scenario.mode == "torque" and not hardware
        # The torque plant's step runs the referee's query at the same poses: the referee reads it.
        shared = physics and uses_point_contact_only(plant, scene_graph)
        referee = self._add_referee(builder, plant, scene_graph, moving_scene_graph, contact_results=shared)
        builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
        builder.ExportOutput(referee.get_output_port(0), "collisions")
        self.visualizer = None
        self.painter = None
        if meshcat is not None:
            params = MeshcatVisualizerParams(publish_period=scenario.visualization.publish_period, role=Role.kIllustration)
            self.visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)
            if scenario.visualization.color_collisions:
                painter = builder.AddSystem(CollisionPainter(meshcat, self.visualizer, plant, scene_graph,
                                                             scenario.visualization.publish_period))
                painter_referee = (self._add_referee(builder, plant, scene_graph, moving_scene_graph)
                                   if referee.reads_contact_results else referee)
                builder.Connect(painter_referee.get_output_port(0), painter.get_input_port(0))
                self.painter = painter
        self.referee = referee
        self.scene_graph = scene_graph
        self._n = n
        builder.BuildInto(self)

    def _moving_obstacle_scene_graph(self, builder, plant: MultibodyPlant, scene_graph: SceneGraph) -> SceneGraph:
        """A copy of the torque station's ``scene_graph`` (before the moving obstacles are
        filtered against the plant's geometry there), posed by the same sources, in which only
        pairs with a moving obstacle are left: the referee's view of them."""
        copy = builder.AddSystem(scene_graph.Clone())
        copy.set_name("moving_obstacle_scene_graph")
        poses = self.obstacle_poses
        builder.Connect(plant.get_geometry_pose_output_port(), copy.get_source_pose_port(plant.get_source_id()))
        builder.Connect(poses.get_output_port(0), copy.get_source_pose_port(poses.source_id))
        moving = set(poses.geometry_ids)
        rest = [g for g in copy.model_inspector().GetAllGeometryIds(Role.kProximity) if g not in moving]
        if rest:
            copy.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(GeometrySet(rest)))
        return copy

    def _add_referee(self, builder, plant, scene_graph, moving_scene_graph, contact_results: bool = False):
        """A :class:`CollisionReferee` of ``scene_graph`` (and the moving obstacles' copy of it),
        reading the plant's contact results with ``contact_results``."""
        moving_ids = None if moving_scene_graph is None else list(self.obstacle_poses.geometry_ids)
        referee = builder.AddSystem(CollisionReferee(plant, scene_graph, moving_ids=moving_ids,
                                                     contact_results=contact_results))
        builder.Connect(scene_graph.get_query_output_port(), referee.get_input_port(0))
        if contact_results:
            builder.Connect(plant.get_contact_results_output_port(), referee.GetInputPort("contact_results"))
        if moving_scene_graph is not None:
            builder.Connect(moving_scene_graph.get_query_output_port(), referee.GetInputPort("moving_query"))
        return referee


def MakePoppyStation(scenario: Scenario, meshcat: Meshcat | None = None, hardware: bool = False) -> PoppyStation:
    """Build the station for ``scenario`` (simulated, or the real robot with ``hardware=True``)."""
    if hardware and scenario.mode != "velocity":
        raise ValueError(f"mode = {scenario.mode!r}: the Poppy hardware path takes joint velocities (mode 'velocity')")
    return PoppyStation(scenario, meshcat, hardware)


__all__ = [
    "MakePoppyStation",
    "PoppyStation",
    "CollisionPair",
    "CollisionReferee",
    "CollisionPainter",
    "KinematicJointIntegrator",
    "physics_config",
    "uses_point_contact_only",
]
