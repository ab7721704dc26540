"""``kind: moving_scene_collision`` — the scene-collision VFIs (:mod:`~vfi_drake.constraints.scene_collision`)
of every pair between the robot (and what it carries) and a *moving* obstacle of the scene's
``obstacles:`` list, a SceneGraph frame posed by the obstacle's trajectory.

The row of a pair is the scene-collision row with the obstacle's motion added, as for the
moving point obstacles (:mod:`vfi_drake.constraints.moving`): ``ḋ = J_d q̇ + ζ`` with
``ζ = ±n̂ᵀċ`` and ``d̈ = J_d q̈ + n̂ᵀ(a_robot) + ζ̇`` with ``ζ̇ = ±n̂ᵀc̈`` (the obstacle translates;
the normal's rotation is left out, the fixed-normal drift). Lemma 1 covers static obstacles
only, so these rows are ``moving``: the referee reports them apart and the controllers soften
them first when the QP has no solution. Pairs with moving obstacles get witness rows only
(no feature rows).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.constraints.base import BuildContext
from vfi_drake.constraints.scene_collision import SceneCollisionConstraint, SceneCollisionConstraintConfig
from vfi_drake.core.config import ConfigError


@dataclass
class MovingSceneCollisionConstraintConfig(SceneCollisionConstraintConfig):
    """The fields of ``scene_collision``, for the pairs with a moving obstacle."""

    kind: Literal["moving_scene_collision"] = "moving_scene_collision"
    name: str = "moving_scene_collision"

    def build(self, plant: MultibodyPlant, context: BuildContext | None = None) -> MovingSceneCollisionConstraint:
        if context is None or context.scene_model is None:
            raise ConfigError(f"{self.name}: a moving_scene_collision constraint needs the scene's SceneGraph model "
                              "(build it with a BuildContext that has scene_model)")
        return MovingSceneCollisionConstraint(self, plant, context)


class MovingSceneCollisionConstraint(SceneCollisionConstraint):
    """Scene-collision rows of the pairs with a moving obstacle, with the obstacle's motion."""

    kind: ClassVar[str] = "moving_scene_collision"
    moving: ClassVar[bool] = True
    covers_moving: ClassVar[bool] = True


__all__ = ["MovingSceneCollisionConstraintConfig", "MovingSceneCollisionConstraint"]
