"""Geometric primitives of the VFI framework (paper Sec. IV; Marinho et al., T-RO 2019 [17]).

Each primitive is rigidly attached to a pydrake ``Frame`` F and described by constant
coordinates in F:

* :class:`Point` — a point ``p_F``.
* :class:`Line` — a Plücker line (eq. 8) through ``p_F`` with unit direction ``direction_F``;
  its world moment is ``m = o × l`` and is never stored (the math works with ``(o, l)``).
* :class:`Plane` — a plane through ``p_F`` with unit normal ``normal_F``; signed distances
  are positive on the side the normal points to.

Static (world-fixed) primitives use ``plant.world_frame()``. Directions and normals are
normalised on construction, so callers may pass any non-zero vector.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Directions/normals shorter than this cannot be normalised meaningfully.
MIN_VECTOR_NORM = 1e-12


def _as_vec3(name: str, value: Any) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a 3-vector of floats, got {value!r}") from exc
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got shape {arr.shape}: {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return arr


def _as_unit3(name: str, value: Any) -> np.ndarray:
    arr = _as_vec3(name, value)
    norm = float(np.linalg.norm(arr))
    if norm < MIN_VECTOR_NORM:
        raise ValueError(f"{name} must be non-zero (norm >= {MIN_VECTOR_NORM}), got {value!r}")
    return arr / norm


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr


def _check_frame(frame: Any) -> None:
    # Duck-typed so the primitives work with Frame_[float] and the AutoDiff/Expression
    # scalar types alike; what we need later is a frame that knows its body and plant.
    if not (hasattr(frame, "GetParentPlant") and hasattr(frame, "body")):
        raise TypeError(f"frame must be a pydrake Frame, got {type(frame).__name__}: {frame!r}")


@dataclass(frozen=True, eq=False)
class Point:
    """A point rigidly attached to ``frame`` at ``p_F`` (metres, expressed in F)."""

    frame: Any
    p_F: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        _check_frame(self.frame)
        object.__setattr__(self, "p_F", _frozen(_as_vec3("p_F", self.p_F)))


@dataclass(frozen=True, eq=False)
class Line:
    """A Plücker line through ``p_F`` with direction ``direction_F`` (both in F; eq. 8).

    ``direction_F`` is normalised on construction.
    """

    frame: Any
    direction_F: np.ndarray
    p_F: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        _check_frame(self.frame)
        object.__setattr__(self, "direction_F", _frozen(_as_unit3("direction_F", self.direction_F)))
        object.__setattr__(self, "p_F", _frozen(_as_vec3("p_F", self.p_F)))


@dataclass(frozen=True, eq=False)
class Plane:
    """A plane through ``p_F`` with normal ``normal_F`` (both in F); normal normalised.

    The signed point–plane distance is positive on the side ``normal_F`` points to.
    """

    frame: Any
    normal_F: np.ndarray
    p_F: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        _check_frame(self.frame)
        object.__setattr__(self, "normal_F", _frozen(_as_unit3("normal_F", self.normal_F)))
        object.__setattr__(self, "p_F", _frozen(_as_vec3("p_F", self.p_F)))


Primitive = Point | Line | Plane

__all__ = ["MIN_VECTOR_NORM", "Line", "Plane", "Point", "Primitive"]
