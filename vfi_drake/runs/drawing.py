"""Meshcat drawings of a scenario's constraints (cup axis and φ_safe cone, planes, torso and
forearm lines, spheres, cylinders, moving obstacles), live and into the visualizer's recording,
as in the paper's Fig. 6. What each kind shows is its own
:meth:`~vfi_drake.constraints.base.Constraint.drawings`; this system only moves them."""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from vfi_drake.robot.scenario import Scenario
from vfi_drake.robot.scene import build_context, make_controller_plant


class ConstraintDrawer(LeafSystem):
    """Draws every constraint of ``scenario`` at each publish, following the robot ``state``
    input (and the time, for moving obstacles)."""

    ROOT = "/constraints"

    def __init__(self, meshcat: Meshcat, visualizer: MeshcatVisualizer | None, scenario: Scenario) -> None:
        super().__init__()
        self._meshcat = meshcat
        self._visualizer = visualizer
        self._plant = plant = make_controller_plant(scenario)
        self._ctx = plant.CreateDefaultContext()
        self._nq = plant.num_positions()
        self._recording = False
        plant.SetPositions(self._ctx, scenario.initial_q())
        context = build_context(scenario)
        self.constraints = [c.build(plant, context) for c in scenario.controller.constraints]
        self.drawings = [d for c in self.constraints for d in c.draw(meshcat, plant, self._ctx, self.ROOT)]
        self._state = self.DeclareVectorInputPort("state", plant.num_positions() + plant.num_velocities())
        self.DeclarePeriodicPublishEvent(scenario.visualization.publish_period, 0.0, self._publish)
        self.DeclareForcedPublishEvent(self._publish)

    def set_recording(self, recording: bool) -> None:
        self._recording = recording

    def _publish(self, context) -> None:
        x = self._state.Eval(context)
        if not np.all(np.isfinite(x)):
            return
        t = context.get_time()
        self._plant.SetPositions(self._ctx, x[: self._nq])
        recording = self._visualizer.get_mutable_recording() if (self._recording and self._visualizer) else None
        frame_index = recording.frame(t) if recording is not None else None
        for d in self.drawings:
            if d.trajectory is not None:
                X_WG = RigidTransform(d.X_FG.rotation(), np.asarray(d.trajectory.position(t), float))
            else:
                X_WG = d.frame.CalcPoseInWorld(self._ctx).multiply(d.X_FG)
                if d.world_aligned:
                    X_WG = RigidTransform(X_WG.translation())
            self._meshcat.SetTransform(d.path, X_WG)
            if recording is not None:
                recording.SetTransform(frame_index, d.path, X_WG)


__all__ = ["ConstraintDrawer"]
