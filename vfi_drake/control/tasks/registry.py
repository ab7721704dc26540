"""The registry of the single task kinds: the only module that imports them.

A new kind is one module in this package (a config with ``kind`` and ``build(plant) -> Task``,
and a :class:`~vfi_drake.control.tasks.base.Task` unless it reuses one) plus one line in
:data:`KINDS`. The composite kinds stack them: ``multi`` (a weighted stack,
:mod:`~vfi_drake.control.tasks.multi`) and ``priorities`` (strict levels,
:mod:`~vfi_drake.control.tasks.priorities`), which take their members' types from here;
``controller.task`` may hold any of them (:data:`vfi_drake.control.config.TaskConfig`).
"""

from __future__ import annotations

import inspect
import typing

from vfi_drake.control.tasks.base import Task
from vfi_drake.control.tasks.com import ComTaskConfig
from vfi_drake.control.tasks.line import LineTaskConfig
from vfi_drake.control.tasks.orientation import OrientationTaskConfig
from vfi_drake.control.tasks.point_position import PointPositionTaskConfig
from vfi_drake.control.tasks.point_to_plane import PointToPlaneTaskConfig
from vfi_drake.control.tasks.pose import PoseTaskConfig
from vfi_drake.control.tasks.posture import PostureTaskConfig
from vfi_drake.control.tasks.relative_pose import RelativePoseTaskConfig

#: Scenario ``kind`` → config class of every single (non-composite) task kind.
KINDS: dict[str, type] = {
    "point_to_plane": PointToPlaneTaskConfig,
    "point_position": PointPositionTaskConfig,
    "pose": PoseTaskConfig,
    "orientation": OrientationTaskConfig,
    "relative_pose": RelativePoseTaskConfig,
    "posture": PostureTaskConfig,
    "com": ComTaskConfig,
    "line": LineTaskConfig,
}


def task_class(config_class: type) -> type[Task]:
    """The built task class of a kind's config (the return type of its ``build``)."""
    hints = typing.get_type_hints(config_class.build, vars(inspect.getmodule(config_class)))
    built = hints.get("return")
    if not (isinstance(built, type) and issubclass(built, Task)):
        raise TypeError(f"{config_class.__name__}.build must be annotated to return a Task subclass, not {built!r}")
    return built


def check_kind(config_class: type) -> None:
    """A kind is complete: a ``kind`` literal and a built class with every method of the protocol."""
    fields = getattr(config_class, "__dataclass_fields__", {})
    if "kind" not in fields:
        raise TypeError(f"{config_class.__name__}: a task config needs a 'kind' field")
    built = task_class(config_class)
    missing = sorted(getattr(built, "__abstractmethods__", ()))
    if missing:
        raise TypeError(f"task kind {fields['kind'].default!r}: {built.__name__} does not implement {missing}")


for _cls in KINDS.values():
    check_kind(_cls)

#: The union of the single kinds the strict loader dispatches on (by each config's ``kind``).
LeafTaskConfig = typing.Union[tuple(KINDS.values())]  # noqa: UP007 - built from the table


__all__ = ["KINDS", "LeafTaskConfig", "check_kind", "task_class"]
