"""``kind: priorities`` — strict priorities: ``levels``, highest first, each a single task or a
``multi`` stack. Level k is optimised only among the commands that keep every higher level at
its optimum: the controllers solve one QP per level, each level's optimal task rate
``J_j u*_j`` becoming a (tight) equality for the levels below, the VFI rows and bounds hard at
every level (:mod:`vfi_drake.control.priorities`). The target vector is the levels' stacked.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.control.tasks.multi import MultiTaskConfig, StackedTask
from vfi_drake.control.tasks.registry import LeafTaskConfig
from vfi_drake.core.config import require


@dataclass
class PrioritiesTaskConfig:
    """``levels`` (highest priority first) of single tasks or ``multi`` stacks."""

    kind: Literal["priorities"] = "priorities"
    levels: list[LeafTaskConfig | MultiTaskConfig] = field(default_factory=list)

    def __post_init__(self) -> None:
        require(len(self.levels) >= 1, "levels", self.levels, "must hold at least one level")

    def build(self, plant: MultibodyPlant) -> StackedTask:
        built = [level.build(plant) for level in self.levels]
        return StackedTask("priorities", built, [1] * len(built))


__all__ = ["PrioritiesTaskConfig"]
