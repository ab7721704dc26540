"""``kind: com`` — the centre of mass of the moving bodies, from MultibodyPlant:
``x̃ = p_Scm − p_d`` (``CalcCenterOfMassPositionInWorld``), ``J`` =
``CalcJacobianCenterOfMassTranslationalVelocity``, ``J̇v`` =
``CalcBiasCenterOfMassTranslationalAcceleration`` (w.r.t. v, in the world). Target vector ``xyz``.

The system S is the model instances named in ``models``, by default every instance with a body
that is not welded to the world (the robot and what it carries, not the table)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, ModelInstanceIndex

from vfi_drake.control.tasks.base import Target, Task, TaskEvaluation, TaskInput, check_weights
from vfi_drake.core.config import ConfigError
from vfi_drake.core.primitive_configs import finite_vec3
from vfi_drake.core.trajectories import TrajectoryConfig, Vec3


def moving_model_instances(plant: MultibodyPlant) -> list[ModelInstanceIndex]:
    """Model instances with at least one body not welded to the world."""
    welded = {int(b.index()) for b in plant.GetBodiesWeldedTo(plant.world_body())}
    out = []
    for i in range(plant.num_model_instances()):
        mi = ModelInstanceIndex(i)
        if any(int(b) not in welded for b in plant.GetBodyIndices(mi)):
            out.append(mi)
    return out


class ComTask(Task):
    """``p_Scm − p_d`` of the model instances ``instances`` (module docstring)."""

    def __init__(self, plant: MultibodyPlant, instances: list[ModelInstanceIndex], target: Target, weights) -> None:
        super().__init__("com", 3, target, weights)
        self.instances = list(instances)

    def unweighted(self, data: TaskInput) -> TaskEvaluation:
        plant, ctx, W = data.plant, data.context, data.plant.world_frame()
        target = self.target.at(data.t)
        p = plant.CalcCenterOfMassPositionInWorld(ctx, self.instances)
        J = plant.CalcJacobianCenterOfMassTranslationalVelocity(ctx, self.instances, JacobianWrtVariable.kV, W, W)
        drift = (plant.CalcBiasCenterOfMassTranslationalAcceleration(ctx, self.instances, JacobianWrtVariable.kV, W, W)
                 if data.drift else None)
        ev = TaskEvaluation(p - target.x, J, drift)
        if target.moving:
            ev.target_rate, ev.target_acceleration = target.rate, target.acceleration
        return ev


@dataclass
class ComTaskConfig:
    """Drive the centre of mass of ``models`` (model instance names; ``null``: every moving
    one) to ``xyz`` (m, world), or along ``trajectory``; ``weights`` per world axis (``[1, 1, 0]``:
    its ground projection only)."""

    kind: Literal["com"] = "com"
    xyz: Vec3 = (0.0, 0.0, 0.0)
    weights: Vec3 = (1.0, 1.0, 1.0)
    models: list[str] | None = None
    trajectory: TrajectoryConfig | None = None

    def __post_init__(self) -> None:
        self.xyz = finite_vec3("xyz", self.xyz)
        self.weights = check_weights("weights", self.weights, 3)

    def build(self, plant: MultibodyPlant) -> ComTask:
        if self.models is None:
            instances = moving_model_instances(plant)
        else:
            instances = []
            for name in self.models:
                if not plant.HasModelInstanceNamed(name):
                    known = [plant.GetModelInstanceName(ModelInstanceIndex(i)) for i in range(plant.num_model_instances())]
                    raise ConfigError(f"task.models: model instance {name!r} does not exist (known: {known})")
                instances.append(plant.GetModelInstanceByName(name))
        motions = [] if self.trajectory is None else [(0, self.trajectory)]
        x0 = self.xyz if self.trajectory is None else self.trajectory.position(0.0)
        return ComTask(plant, instances, Target("com", x0, motions), self.weights)


__all__ = ["ComTask", "ComTaskConfig", "moving_model_instances"]
