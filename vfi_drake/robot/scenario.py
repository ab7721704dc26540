"""Scenarios: everything a user tunes about a run, loaded strictly from YAML files in ``diagrams/``.

A scenario names the model parts (table, cup), the initial joint positions, which joints the
controller drives, the control mode (``velocity`` | ``torque``), the time step and duration,
visualisation, the controller (task, constraints, gains, solver) and, for the real robot, the
hardware interface. Unknown or misspelled keys, wrong types and out-of-range values are rejected
with the full path of the field and the bad value (see :mod:`vfi_drake.core.config`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydrake.math import RigidTransform, RollPitchYaw

from vfi_drake.core.config import ConfigError, from_dict, require, require_positive, to_dict
from vfi_drake.control.config import ControllerConfig
from vfi_drake.robot.hardware.config import HardwareConfig
from vfi_drake.robot.model import DEFAULT_TABLE_SIZE, LEFT_ARM_JOINTS, POPPY_JOINTS, TORSO_JOINTS

DIAGRAMS_DIR = Path(__file__).resolve().parents[2] / "diagrams"


@dataclass
class PoseConfig:
    """A pose: translation ``xyz`` (m) and fixed-axis roll-pitch-yaw ``rpy`` (rad)."""

    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("xyz", "rpy"):
            arr = np.asarray(getattr(self, name), float)
            require(arr.shape == (3,) and bool(np.all(np.isfinite(arr))), name, getattr(self, name), "must be 3 finite numbers")

    def transform(self) -> RigidTransform:
        return RigidTransform(RollPitchYaw(np.asarray(self.rpy, float)), np.asarray(self.xyz, float))


@dataclass
class TableConfig:
    """The table: a box whose top face centre is at ``pose``."""

    pose: PoseConfig = field(default_factory=lambda: PoseConfig(xyz=(0.12, -0.20, 0.0)))
    size: tuple[float, float, float] = DEFAULT_TABLE_SIZE

    def __post_init__(self) -> None:
        for i, s in enumerate(self.size):
            require_positive(f"size[{i}]", s)


@dataclass
class CupConfig:
    """The cup, welded to ``frame`` with its base ``base_offset`` metres along the frame's z-axis."""

    frame: str = "l_cup"
    base_offset: float = -0.05

    def __post_init__(self) -> None:
        require(np.isfinite(self.base_offset), "base_offset", self.base_offset, "must be finite")
        require(self.frame in ("l_cup", "r_cup"), "frame", self.frame, "must be 'l_cup' or 'r_cup'")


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
    table: TableConfig | None = field(default_factory=TableConfig)
    cup: CupConfig | None = field(default_factory=CupConfig)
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
    "CupConfig",
    "VisualizationConfig",
    "load_scenario",
    "load_scenario_data",
    "scenario_from_dict",
    "scenario_to_yaml",
    "DIAGRAMS_DIR",
]
