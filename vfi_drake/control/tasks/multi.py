"""``kind: multi`` — several tasks stacked into one weighted least-squares objective, e.g. one
per hand for whole-body control.

The controllers take one task (eqs. 1–2: ``min ‖J u + η x̃‖² + λ²‖u‖²``); stacking the members'
rows ``x̃ = [w₁x̃₁; w₂x̃₂; …]``, ``J = [w₁J₁; w₂J₂; …]`` (each with its own weights) makes that one
objective over all of them: a conflict between members is settled by their weights. Strict
priorities instead are ``kind: priorities``. The target vector is the members' stacked.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.control.tasks.base import Task, TaskEvaluation, TaskInput
from vfi_drake.control.tasks.registry import LeafTaskConfig
from vfi_drake.core.config import require


class StackedTarget:
    """The members' targets as one vector (what :meth:`Task.set_target` and the ports see)."""

    def __init__(self, label: str, tasks: list[Task]) -> None:
        self.label = label
        self._tasks = tasks

    @property
    def size(self) -> int:
        return sum(t.target.size for t in self._tasks)

    @property
    def x_d(self) -> np.ndarray:
        return np.concatenate([t.x_d for t in self._tasks])

    @property
    def follows_trajectory(self) -> bool:
        return any(t.target.follows_trajectory for t in self._tasks)

    def set(self, x_d, rate=None, acceleration=None) -> None:
        def split(name, value):
            if value is None:
                return [None] * len(self._tasks)
            arr = np.asarray(value, dtype=float).reshape(-1)
            if arr.shape != (self.size,):
                raise ValueError(f"task target {name} = {np.asarray(value).tolist()!r}: needs {self.size} finite "
                                 f"numbers ({self.label})")
            bounds = np.cumsum([0] + [t.target.size for t in self._tasks])
            return [arr[a:b] for a, b in zip(bounds[:-1], bounds[1:])]

        for task, x, r, a in zip(self._tasks, split("x_d", x_d), split("rate", rate), split("acceleration", acceleration)):
            task.set_target(x, r, a)


class StackedTask(Task):
    """Members' rows one after the other; ``level_sizes``: how many members each priority level
    takes (``None``: one level). ``slices``: the members' row ranges."""

    def __init__(self, kind: str, tasks: list[Task], level_sizes: list[int] | None = None) -> None:
        super().__init__(kind, sum(t.size for t in tasks), StackedTarget(kind, tasks))
        self.tasks = list(tasks)
        self.slices: list[slice] = []
        start = 0
        for t in tasks:
            self.slices.append(slice(start, start + t.size))
            start += t.size
        self._pair_slices: list[slice] = []
        start = 0
        for t in tasks:
            n = len(t.pairs())
            self._pair_slices.append(slice(start, start + n))
            start += n
        sizes = [len(tasks)] if level_sizes is None else list(level_sizes)
        if sum(sizes) != len(tasks):
            raise ValueError(f"{kind} task: levels take {sum(sizes)} members, there are {len(tasks)}")
        self._levels: list[slice] = []
        member = 0
        for n in sizes:
            self._levels.append(slice(self.slices[member].start, self.slices[member + n - 1].stop))
            member += n

    @property
    def levels(self) -> list[slice]:
        return list(self._levels)

    def pairs(self) -> list:
        return [p for t in self.tasks for p in t.pairs()]

    def unweighted(self, data: TaskInput) -> TaskEvaluation:
        parts = [t.evaluate(data.part(sl)) for t, sl in zip(self.tasks, self._pair_slices)]
        return TaskEvaluation.stack(parts, data.plant.num_velocities())


@dataclass
class MultiTaskConfig:
    """Stack ``tasks`` (any single kinds, each with its weights) into one task."""

    kind: Literal["multi"] = "multi"
    tasks: list[LeafTaskConfig] = field(default_factory=list)

    def __post_init__(self) -> None:
        require(len(self.tasks) > 0, "tasks", self.tasks, "must hold at least one task")

    def build(self, plant: MultibodyPlant) -> StackedTask:
        return StackedTask("multi", [t.build(plant) for t in self.tasks])


__all__ = ["MultiTaskConfig", "StackedTarget", "StackedTask"]
