"""Meshcat drawings of the controller's primitives (cup axis, φ_safe cone, planes, torso and
forearm lines), live and into the visualizer's recording, as in the paper's Fig. 6."""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Box, Cylinder, Meshcat, MeshcatCone, MeshcatVisualizer, Rgba
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem

from vfi_drake.constraints.base import ConeConstraintConfig, PlaneConstraintConfig, TorsoArmConstraintConfig
from vfi_drake.core.primitive_configs import find_frame
from vfi_drake.robot.scenario import Scenario

BLUE = Rgba(0.1, 0.3, 1.0, 1.0)
CONE_RED = Rgba(1.0, 0.1, 0.1, 0.25)
PLANE = Rgba(0.2, 0.8, 0.3, 0.18)
LINE = Rgba(0.95, 0.6, 0.1, 0.6)


def _z_to(direction: np.ndarray) -> RotationMatrix:
    """A rotation taking +z to ``direction``."""
    return RotationMatrix.MakeFromOneVector(np.asarray(direction, float), 2)


class PrimitiveDrawer(LeafSystem):
    """Draws the scenario's primitives at every publish, following the robot ``state`` input."""

    ROOT = "/primitives"

    def __init__(self, meshcat: Meshcat, visualizer: MeshcatVisualizer | None, plant: MultibodyPlant,
                 scenario: Scenario) -> None:
        super().__init__()
        self._meshcat = meshcat
        self._visualizer = visualizer
        self._plant = plant
        self._ctx = plant.CreateDefaultContext()
        self._nq = plant.num_positions()
        self._recording = False
        self._moving: list[tuple[str, object, RigidTransform, bool]] = []  # path, frame, X_FG, world-aligned
        ctrl = scenario.controller
        for c in ctrl.constraints:
            if isinstance(c, ConeConstraintConfig):
                frame = find_frame(plant, c.line.frame)
                height = 0.12
                meshcat.SetObject(f"{self.ROOT}/{c.name}/cone", MeshcatCone(height, height * np.tan(c.phi_safe),
                                                                          height * np.tan(c.phi_safe)), CONE_RED)
                self._moving.append((f"{self.ROOT}/{c.name}/cone", frame, RigidTransform(c.line.p), True))
                meshcat.SetObject(f"{self.ROOT}/{c.name}/axis", Cylinder(0.003, height), BLUE)
                X = RigidTransform(_z_to(c.line.direction), np.asarray(c.line.p) + height / 2 * np.asarray(c.line.direction) / np.linalg.norm(c.line.direction))
                self._moving.append((f"{self.ROOT}/{c.name}/axis", frame, X, False))
            elif isinstance(c, PlaneConstraintConfig):
                # A patch of the plane where it matters: around the foot of the constrained
                # point's starting position.
                frame = find_frame(plant, c.plane.frame)
                point_frame = find_frame(plant, c.point.frame)
                plant.SetPositions(self._ctx, scenario.initial_q())
                p0_W = point_frame.CalcPoseInWorld(self._ctx).multiply(np.asarray(c.point.p, float))
                X_WF = frame.CalcPoseInWorld(self._ctx)
                n_F = np.asarray(c.plane.normal, float) / np.linalg.norm(c.plane.normal)
                p0_F = X_WF.inverse().multiply(p0_W)
                foot_F = p0_F - n_F * float(n_F @ (p0_F - np.asarray(c.plane.p, float)))
                meshcat.SetObject(f"{self.ROOT}/{c.name}", Box(0.12, 0.12, 0.001), PLANE)
                self._moving.append((f"{self.ROOT}/{c.name}", frame, RigidTransform(_z_to(n_F), foot_F), False))
            elif isinstance(c, TorsoArmConstraintConfig):
                for key, line, length in (("torso", c.torso_line, 0.5), ("forearm", c.forearm_line, 0.21)):
                    frame = find_frame(plant, line.frame)
                    meshcat.SetObject(f"{self.ROOT}/{c.name}/{key}", Cylinder(0.004, length), LINE)
                    d = np.asarray(line.direction) / np.linalg.norm(line.direction)
                    offset = 0.0 if key == "torso" else length / 2
                    self._moving.append((f"{self.ROOT}/{c.name}/{key}", frame,
                                         RigidTransform(_z_to(d), np.asarray(line.p) + offset * d), False))
        self._state = self.DeclareVectorInputPort("state", plant.num_positions() + plant.num_velocities())
        self.DeclarePeriodicPublishEvent(scenario.visualization.publish_period, 0.0, self._publish)
        self.DeclareForcedPublishEvent(self._publish)

    def set_recording(self, recording: bool) -> None:
        self._recording = recording

    def _publish(self, context) -> None:
        x = self._state.Eval(context)
        if not np.all(np.isfinite(x)):
            return
        self._plant.SetPositions(self._ctx, x[: self._nq])
        recording = self._visualizer.get_mutable_recording() if (self._recording and self._visualizer) else None
        frame_index = recording.frame(context.get_time()) if recording is not None else None
        for path, frame, X_FG, world_aligned in self._moving:
            X_WF = frame.CalcPoseInWorld(self._ctx)
            X_WG = X_WF.multiply(X_FG)
            if world_aligned:
                X_WG = RigidTransform(X_WG.translation())
            self._meshcat.SetTransform(path, X_WG)
            if recording is not None:
                recording.SetTransform(frame_index, path, X_WG)


__all__ = ["PrimitiveDrawer"]
