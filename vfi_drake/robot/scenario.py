"""Scenarios: everything a user tunes about a run, loaded strictly from YAML files in ``diagrams/``.

A scenario names what is in the scene (the cup, the table, the ``obstacles:`` list — a key left
out means the thing is absent), the initial joint positions, which joints the controller drives,
the control mode (``velocity`` | ``torque``), the time step and duration, visualisation, the
collision protection, the controller (task, constraints, gains, solver) and, for the real robot,
the hardware interface. Unknown or misspelled keys, wrong types and out-of-range values are
rejected with the full path of the field and the bad value (see :mod:`vfi_drake.core.config`).

**Collision protection is on by default.** Unless ``collision_protection`` is ``null`` or the
controller already lists a ``scene_collision`` constraint, the scenario adds one, named
``collision_protection``, that keeps every non-filtered pair of collision geometry — the
robot's bodies against each other (self-collision), against the cup and against every static
obstacle — at least ``d_safe`` (5 mm) apart; with moving obstacles it also adds a
``moving_scene_collision``, ``moving_collision_protection`` (unless one is listed).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydrake.math import RigidTransform

from vfi_drake.constraints.moving_scene_collision import MovingSceneCollisionConstraintConfig
from vfi_drake.constraints.scene_collision import SceneCollisionConstraintConfig
from vfi_drake.core.config import ConfigError, from_dict, require, require_positive, to_dict
from vfi_drake.control.config import ControllerConfig
from vfi_drake.robot.hardware.config import HardwareConfig
from vfi_drake.robot.model import DEFAULT_TABLE_SIZE, LEFT_ARM_JOINTS, POPPY_JOINTS, TORSO_JOINTS
from vfi_drake.robot.obstacles import BoxShapeConfig, ObstacleConfig, PoseConfig, ShapeConfig

DIAGRAMS_DIR = Path(__file__).resolve().parents[2] / "diagrams"
#: The names of the scene-collision constraints ``collision_protection`` adds.
PROTECTION_NAME = "collision_protection"
MOVING_PROTECTION_NAME = "moving_collision_protection"
#: The table's body name (``table:`` is sugar for a box obstacle of this name).
TABLE_BODY = "table_top"
TABLE_RGBA = (0.55, 0.40, 0.25, 1.0)


@dataclass
class TableConfig:
    """The table: a box of ``size`` whose top face centre is at ``pose`` — sugar for the box
    obstacle ``table_top`` (:meth:`obstacle`)."""

    pose: PoseConfig = field(default_factory=PoseConfig)
    size: tuple[float, float, float] = DEFAULT_TABLE_SIZE

    def __post_init__(self) -> None:
        for i, s in enumerate(self.size):
            require_positive(f"size[{i}]", s)

    def obstacle(self) -> ObstacleConfig:
        """The table as an obstacle: the box's centre half its thickness below the top face."""
        X = self.pose.transform().multiply(RigidTransform([0.0, 0.0, -0.5 * float(self.size[2])]))
        rpy = tuple(float(a) for a in self.pose.rpy)
        return ObstacleConfig(name=TABLE_BODY, shape=ShapeConfig(box=BoxShapeConfig(size=tuple(self.size))),
                              pose=PoseConfig(xyz=tuple(float(x) for x in X.translation()), rpy=rpy), color=TABLE_RGBA)


@dataclass
class CupConfig:
    """The cup, welded to ``frame`` with its base ``base_offset`` metres along the frame's z-axis."""

    frame: str = "l_cup"
    base_offset: float = -0.05

    def __post_init__(self) -> None:
        require(np.isfinite(self.base_offset), "base_offset", self.base_offset, "must be finite")
        require(self.frame in ("l_cup", "r_cup"), "frame", self.frame, "must be 'l_cup' or 'r_cup'")


@dataclass
class CollisionProtectionConfig:
    """The implicit self- and obstacle-collision protection (module docstring): a
    ``scene_collision`` constraint with this ``d_safe`` (m), ``influence_distance`` (m) and
    ``exclude`` list (body pairs never checked)."""

    d_safe: float = 0.005
    influence_distance: float = 0.03
    exclude: list[tuple[str, str]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.constraint()  # validates the numbers, naming them

    def constraint(self) -> SceneCollisionConstraintConfig:
        return SceneCollisionConstraintConfig(name=PROTECTION_NAME, d_safe=self.d_safe,
                                              influence_distance=self.influence_distance, exclude=list(self.exclude))

    def moving_constraint(self) -> MovingSceneCollisionConstraintConfig:
        return MovingSceneCollisionConstraintConfig(name=MOVING_PROTECTION_NAME, d_safe=self.d_safe,
                                                    influence_distance=self.influence_distance, exclude=list(self.exclude))

    def added_to(self, constraints: list, moving_obstacles: bool) -> list:
        """``constraints`` with the protection added: ``scene_collision`` unless one is listed,
        and ``moving_scene_collision`` for moving obstacles unless one is listed."""
        kinds = {c.kind for c in constraints}
        extra = [] if "scene_collision" in kinds else [self.constraint()]
        if moving_obstacles and "moving_scene_collision" not in kinds:
            extra.append(self.moving_constraint())
        return [*constraints, *extra]


@dataclass
class VisualizationConfig:
    """Meshcat options (used when the builder is given a Meshcat instance)."""

    publish_period: float = 1.0 / 30.0
    draw_primitives: bool = True
    color_collisions: bool = True

    def __post_init__(self) -> None:
        require_positive("publish_period", self.publish_period)


@dataclass
class Scenario:
    """One run of the Poppy station and its controller."""

    name: str = "poppy"
    mode: Literal["velocity", "torque"] = "velocity"
    time_step: float = 0.02
    duration: float = 10.0
    initial_positions: dict[str, float] = field(default_factory=dict)
    controlled_joints: list[str] = field(default_factory=lambda: list(TORSO_JOINTS + LEFT_ARM_JOINTS))
    table: TableConfig | None = None
    cup: CupConfig | None = None
    obstacles: list[ObstacleConfig] = field(default_factory=list)
    collision_protection: CollisionProtectionConfig | None = field(default_factory=CollisionProtectionConfig)
    plant_joint_limits: bool = False
    visualization: VisualizationConfig = field(default_factory=VisualizationConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    hardware: HardwareConfig | None = None

    def __post_init__(self) -> None:
        require_positive("time_step", self.time_step)
        require_positive("duration", self.duration)
        for joint, value in self.initial_positions.items():
            require(joint in POPPY_JOINTS, "initial_positions", joint, f"unknown joint (known: {list(POPPY_JOINTS)})")
            require(np.isfinite(value), f"initial_positions.{joint}", value, "must be finite")
        for joint in self.controlled_joints:
            require(joint in POPPY_JOINTS, "controlled_joints", joint, f"unknown joint (known: {list(POPPY_JOINTS)})")
        require(len(set(self.controlled_joints)) == len(self.controlled_joints), "controlled_joints",
                self.controlled_joints, "has duplicates")
        require(len(self.controlled_joints) > 0, "controlled_joints", self.controlled_joints, "must not be empty")
        names = [o.name for o in self.scene_obstacles()]
        dup = sorted({n for n in names if names.count(n) > 1})
        require(not dup, "obstacles", dup, f"obstacle names must be unique ({TABLE_BODY!r} is the table's)")
        if self.collision_protection is not None:
            protected = self.collision_protection.added_to(self.controller.constraints, any(o.moving for o in self.obstacles))
            if len(protected) > len(self.controller.constraints):
                self.controller = dataclasses.replace(self.controller, constraints=protected)

    def scene_obstacles(self) -> list[ObstacleConfig]:
        """Every obstacle of the scene: the table (if any) first, then ``obstacles``."""
        return ([self.table.obstacle()] if self.table is not None else []) + list(self.obstacles)

    @property
    def num_steps(self) -> int:
        return int(round(self.duration / self.time_step))

    def initial_q(self) -> np.ndarray:
        """The 15 initial joint positions in POPPY_JOINTS order (radians, model convention)."""
        return np.array([self.initial_positions.get(j, 0.0) for j in POPPY_JOINTS])

    def replace(self, **changes: Any) -> "Scenario":
        return dataclasses.replace(self, **changes)

    def with_controller(self, **changes: Any) -> "Scenario":
        return dataclasses.replace(self, controller=dataclasses.replace(self.controller, **changes))


def scenario_from_dict(data: Any, path: str = "scenario") -> Scenario:
    """Build a :class:`Scenario` from plain data, strictly (errors name the field and value)."""
    return from_dict(Scenario, data, path)


def _resolve(file: str | Path, relative_to: Path | None = None) -> Path:
    path = Path(file)
    if relative_to is not None and not path.is_absolute():
        path = relative_to / path
    if not path.exists() and not path.suffix:
        path = DIAGRAMS_DIR / f"{file}.yaml"
    if not path.exists():
        raise FileNotFoundError(f"scenario file {str(file)!r} not found (looked for {path})")
    return path


def _merge(base: dict, override: dict) -> dict:
    """Deep-merge mappings; lists and scalars in ``override`` replace those in ``base``."""
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def load_scenario_data(file: str | Path, _seen: tuple[Path, ...] = ()) -> dict:
    """The plain data of a scenario file, with its ``base:`` chain merged in (base first)."""
    path = _resolve(file, _seen[-1].parent if _seen else None)
    if path.resolve() in _seen:
        raise ConfigError(f"{path}: 'base' chain loops back to itself")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from None
    require(isinstance(data, dict), str(path), type(data).__name__, "a scenario file must hold a mapping")
    base = data.pop("base", None)
    if base is not None:
        require(isinstance(base, str), f"{path.stem}.base", base, "must be a file name")
        data = _merge(load_scenario_data(base, _seen + (path.resolve(),)), data)
    return data


def load_scenario(file: str | Path) -> Scenario:
    """Load a scenario YAML file; a bare name is looked up in ``diagrams/``.

    A file may start from another with ``base: other.yaml`` (resolved next to it) and override
    any keys; mappings merge key by key, lists are replaced whole.
    """
    path = _resolve(file)
    return scenario_from_dict(load_scenario_data(path), path.stem)


def scenario_to_yaml(scenario: Scenario) -> str:
    return yaml.safe_dump(to_dict(scenario), sort_keys=False)


__all__ = [
    "Scenario",
    "PoseConfig",
    "TableConfig",
    "CollisionProtectionConfig",
    "PROTECTION_NAME",
    "MOVING_PROTECTION_NAME",
    "TABLE_BODY",
    "CupConfig",
    "VisualizationConfig",
    "load_scenario",
    "load_scenario_data",
    "scenario_from_dict",
    "scenario_to_yaml",
    "DIAGRAMS_DIR",
]
