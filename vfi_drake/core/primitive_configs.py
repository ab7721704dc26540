"""Typed configs naming geometric primitives by frame name, resolved against a plant.

Scenario files describe points, lines and planes by the *name* of the frame they are fixed in
(``world`` for static ones, or any body/frame of the model such as ``l_hand``, ``l_cup``,
``torso_line``). :meth:`resolve` turns a config into the math core's :class:`~vfi_drake.Point`,
:class:`~vfi_drake.Line` or :class:`~vfi_drake.Plane` for a given plant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import FrameIndex

from vfi_drake.core.config import ConfigError, require
from vfi_drake.core.primitives import Line, Plane, Point


def finite_vec3(name: str, value) -> tuple[float, float, float]:
    """``value`` as a tuple of 3 floats; ``ConfigError`` naming ``name`` unless it is 3 finite numbers."""
    arr = np.asarray(value, dtype=float)
    require(arr.shape == (3,) and bool(np.all(np.isfinite(arr))), name, value, "must be 3 finite numbers")
    return tuple(float(x) for x in arr)


def find_frame(plant: MultibodyPlant, name: str, field_name: str = "frame"):
    """The plant frame called ``name`` (``world`` is the world frame).

    Raises ``ConfigError`` naming the field and the unknown name, with the names that exist.
    """
    if name == "world":
        return plant.world_frame()
    matches = [f for f in (plant.get_frame(FrameIndex(i)) for i in range(plant.num_frames())) if f.name() == name]
    if len(matches) == 1:
        return matches[0]
    if len(matches) > 1:
        raise ConfigError(f"{field_name} = {name!r}: ambiguous, {len(matches)} frames have this name")
    known = sorted({plant.get_frame(FrameIndex(i)).name() for i in range(plant.num_frames())})
    raise ConfigError(f"{field_name} = {name!r}: no such frame in the plant (known: {known})")


@dataclass
class PointConfig:
    """A point fixed at ``p`` (metres) in the frame called ``frame``."""

    frame: str = "world"
    p: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        self.p = finite_vec3("p", self.p)

    def resolve(self, plant: MultibodyPlant, field_name: str = "point") -> Point:
        return Point(find_frame(plant, self.frame, f"{field_name}.frame"), self.p)


@dataclass
class LineConfig:
    """A Plücker line through ``p`` with direction ``direction``, fixed in frame ``frame``."""

    frame: str = "world"
    direction: tuple[float, float, float] = (0.0, 0.0, 1.0)
    p: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        self.direction = finite_vec3("direction", self.direction)
        self.p = finite_vec3("p", self.p)
        require(float(np.linalg.norm(self.direction)) > 1e-9, "direction", self.direction, "must not be zero-length")

    def resolve(self, plant: MultibodyPlant, field_name: str = "line") -> Line:
        return Line(find_frame(plant, self.frame, f"{field_name}.frame"), self.direction, self.p)


@dataclass
class PlaneConfig:
    """A plane through ``p`` with normal ``normal`` (pointing to the admissible side)."""

    frame: str = "world"
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    p: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        self.normal = finite_vec3("normal", self.normal)
        self.p = finite_vec3("p", self.p)
        require(float(np.linalg.norm(self.normal)) > 1e-9, "normal", self.normal, "must not be zero-length")

    def resolve(self, plant: MultibodyPlant, field_name: str = "plane") -> Plane:
        return Plane(find_frame(plant, self.frame, f"{field_name}.frame"), self.normal, self.p)


__all__ = ["PointConfig", "LineConfig", "PlaneConfig", "find_frame", "finite_vec3"]
