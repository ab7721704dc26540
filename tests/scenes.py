"""Scenario builders shared by the controller, station and experiment tests."""

from __future__ import annotations

import copy

from vfi_drake.robot.scenario import Scenario, load_scenario_data, scenario_from_dict

# The cup-on-table start: left arm held forward, cup upright; the hand is at about
# (0.105, -0.384, 0.222) m and the cup's base 0.05 m below it.
HAND_START = (0.105, -0.384, 0.222)


def base_data(mode: str = "velocity") -> dict:
    data = load_scenario_data("cup_on_table_torque" if mode == "torque" else "cup_on_table")
    return copy.deepcopy(data)


def scenario(mode: str = "velocity", *, constraints: list | None = None, task: dict | None = None,
             duration: float = 4.0, time_step: float | None = None, constrained: bool = True,
             gains: dict | None = None, **controller) -> Scenario:
    """A Poppy scenario derived from the paper's experiment with the given controller pieces."""
    data = base_data(mode)
    data["duration"] = duration
    if time_step is not None:
        data["time_step"] = time_step
    ctrl = data["controller"]
    if constraints is not None:
        ctrl["constraints"] = constraints
    if task is not None:
        ctrl["task"] = task
    if gains is not None:
        ctrl["vfi"] = gains
    ctrl["constrained"] = constrained
    ctrl.update(controller)
    return scenario_from_dict(data)


def hand_target(xyz) -> dict:
    return {"kind": "point_position", "point": {"frame": "l_hand"}, "target": list(xyz)}


def plane(name: str, normal, p, d_safe: float, side: str = "keep_out", frame: str = "l_hand") -> dict:
    return {"kind": "plane", "name": name, "point": {"frame": frame}, "plane": {"frame": "world", "normal": list(normal), "p": list(p)},
            "d_safe": d_safe, "side": side}
