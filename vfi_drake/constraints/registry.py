"""The registry of constraint kinds: the only module that imports them.

A new kind is one module in this package (a config with ``kind``, ``name`` and
``build(plant, context)``, and a :class:`~vfi_drake.constraints.base.Constraint` subclass) plus
one line in :data:`KINDS`. The scenario loader, the controllers, the referee, the recordings
and the logs find every kind through this table.
"""

from __future__ import annotations

import inspect
import typing

from vfi_drake.constraints.base import Constraint
from vfi_drake.constraints.cone import ConeConstraintConfig
from vfi_drake.constraints.cylinder import CylinderConstraintConfig
from vfi_drake.constraints.joint_bounds import JointBoundsConstraintConfig
from vfi_drake.constraints.joint_limits import JointLimitsConstraintConfig
from vfi_drake.constraints.moving_plane import MovingPlaneConstraintConfig
from vfi_drake.constraints.moving_scene_collision import MovingSceneCollisionConstraintConfig
from vfi_drake.constraints.moving_sphere import MovingSphereConstraintConfig
from vfi_drake.constraints.plane import PlaneConstraintConfig
from vfi_drake.constraints.scene_collision import SceneCollisionConstraintConfig
from vfi_drake.constraints.sphere import SphereConstraintConfig
from vfi_drake.constraints.torso_arm import TorsoArmConstraintConfig

#: Scenario ``kind`` → config class, in the order the scenario documentation lists them.
KINDS: dict[str, type] = {
    "plane": PlaneConstraintConfig,
    "sphere": SphereConstraintConfig,
    "cylinder": CylinderConstraintConfig,
    "cone": ConeConstraintConfig,
    "joint_limits": JointLimitsConstraintConfig,
    "joint_bounds": JointBoundsConstraintConfig,
    "torso_arm": TorsoArmConstraintConfig,
    "scene_collision": SceneCollisionConstraintConfig,
    "moving_sphere": MovingSphereConstraintConfig,
    "moving_plane": MovingPlaneConstraintConfig,
    "moving_scene_collision": MovingSceneCollisionConstraintConfig,
}



def constraint_class(config_class: type) -> type[Constraint]:
    """The built constraint class of a kind's config (the return type of its ``build``)."""
    hints = typing.get_type_hints(config_class.build, vars(inspect.getmodule(config_class)))
    built = hints.get("return")
    if not (isinstance(built, type) and issubclass(built, Constraint)):
        raise TypeError(f"{config_class.__name__}.build must be annotated to return a Constraint subclass, not {built!r}")
    return built


def check_kind(config_class: type) -> None:
    """A kind is complete: a ``kind`` literal, a ``name``, and a built class with every method of
    the protocol (``pairs``, ``margin``, and rows through ``row_spec`` or ``rows``)."""
    fields = getattr(config_class, "__dataclass_fields__", {})
    if "kind" not in fields or "name" not in fields:
        raise TypeError(f"{config_class.__name__}: a constraint config needs 'kind' and 'name' fields")
    built = constraint_class(config_class)
    missing = sorted(getattr(built, "__abstractmethods__", ()))
    if missing:
        raise TypeError(f"constraint kind {fields['kind'].default!r}: {built.__name__} does not implement {missing}")
    if built.row_spec is Constraint.row_spec and built.rows is Constraint.rows:
        raise TypeError(f"constraint kind {fields['kind'].default!r}: {built.__name__} defines neither row_spec nor rows")


for _cls in KINDS.values():
    check_kind(_cls)

#: The union the strict loader dispatches on (by each config's ``kind`` literal).
ConstraintConfig = typing.Union[tuple(KINDS.values())]  # noqa: UP007 - built from the table


def config_class(kind: str) -> type:
    """The config class of ``kind``, or a ValueError listing the known kinds."""
    try:
        return KINDS[kind]
    except KeyError:
        raise ValueError(f"constraint kind {kind!r} is unknown (known: {sorted(KINDS)})") from None


__all__ = ["KINDS", "ConstraintConfig", "config_class", "constraint_class", "check_kind"]
