"""The start-up path: from the pose the robot rests in to the scenario's start pose, checked
against SceneGraph (:func:`vfi_drake.robot.scene.build_scene_model`: the robot, the table and
the cup of the scenario).

A robot resting in pypot's zero pose has its arms down. The straight joint-space line to the
start pose swings the left forearm, with the cup, through the table top, about 40 % of the way.
:func:`plan_startup_path` therefore tries the straight line first, then one safe intermediate
pose after another, and takes the first sequence whose segments are all clear.

The intermediate poses, in order:

1. the URDF T-pose (every joint at 0: arms out to the sides, above the table), pulled inside the
   safe limits;
2. the start pose's torso with the T-pose's arms and head;
3. the present torso with the T-pose's arms and head.
"""

from __future__ import annotations

import numpy as np

from vfi_drake.robot.model import POPPY_JOINTS
from vfi_drake.robot.scenario import Scenario
from vfi_drake.robot.scene import build_scene_model

TORSO = ("abs_y", "abs_x", "abs_z", "bust_y", "bust_x")


class PathChecker:
    """Contacts along straight joint-space segments, on one scene model (built once)."""

    def __init__(self, scenario: Scenario) -> None:
        self.scene = build_scene_model(scenario)
        self.inspector = self.scene.scene_graph.model_inspector()

    def name(self, gid) -> str:
        body = self.scene.plant.GetBodyFromFrameId(self.inspector.GetFrameId(gid))
        return body.name() if body is not None else self.inspector.GetName(gid)

    def contacts(self, q: np.ndarray) -> set[tuple[str, str]]:
        self.scene.set_positions(q)
        return {tuple(sorted((self.name(p.id_A), self.name(p.id_B))))
                for p in self.scene.query_object().ComputePointPairPenetration()}

    def new_contacts(self, q_from: np.ndarray, q_to: np.ndarray, max_step_rad: float = 0.02) -> list[tuple[float, str, str]]:
        """Contacts on the line ``q_from → q_to`` not already present at ``q_from``:
        ``[(fraction along the line, body A, body B), ...]``."""
        q_from, q_to = np.asarray(q_from, float), np.asarray(q_to, float)
        already = self.contacts(q_from)
        samples = max(2, int(np.ceil(np.max(np.abs(q_to - q_from)) / max_step_rad)) + 1)
        found = []
        for s in np.linspace(0.0, 1.0, samples)[1:]:
            for a, b in sorted(self.contacts(q_from + s * (q_to - q_from)) - already):
                found.append((float(s), a, b))
        return found


def new_contacts_along(scenario: Scenario, q_from: np.ndarray, q_to: np.ndarray,
                       max_step_rad: float = 0.02) -> list[tuple[float, str, str]]:
    """Contacts (SceneGraph point-pair penetration) on the straight line ``q_from → q_to`` that are
    not already present at ``q_from``: ``[(fraction along the line, body A, body B), ...]``."""
    return PathChecker(scenario).new_contacts(q_from, q_to, max_step_rad)


def intermediate_poses(q_from: np.ndarray, q_to: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> list[np.ndarray]:
    """The candidate intermediate poses of the module docstring, inside ``[lower, upper]``."""
    torso = np.array([j in TORSO for j in POPPY_JOINTS])
    t_pose = np.zeros(len(POPPY_JOINTS))
    candidates = [t_pose, np.where(torso, q_to, t_pose), np.where(torso, q_from, t_pose)]
    return [np.clip(c, lower, upper) for c in candidates]


def plan_startup_path(scenario: Scenario, q_from: np.ndarray, q_to: np.ndarray, lower: np.ndarray,
                      upper: np.ndarray) -> list[np.ndarray]:
    """Waypoints from ``q_from`` ending at ``q_to`` whose straight segments make no new contact.

    Raises ``RuntimeError`` naming the first contact of the straight line when neither it nor any
    intermediate pose gives a clear path.
    """
    checker = PathChecker(scenario)
    direct = checker.new_contacts(q_from, q_to)
    if not direct:
        return [np.asarray(q_to, float)]
    for via in intermediate_poses(np.asarray(q_from, float), np.asarray(q_to, float), lower, upper):
        if checker.contacts(via) or checker.new_contacts(q_from, via) or checker.new_contacts(via, q_to):
            continue
        return [via, np.asarray(q_to, float)]
    s, a, b = direct[0]
    raise RuntimeError(
        f"start-up move refused: the straight joint path to initial_positions puts {a} and {b} in contact at "
        f"{100 * s:.0f}% of the way ({len(direct)} contact sample(s)), and no intermediate pose gives a clear path. "
        f"Move the robot (compliant) closer to the start pose by hand, or set hardware.check_initial_path: false.")


__all__ = ["PathChecker", "TORSO", "intermediate_poses", "new_contacts_along", "plan_startup_path"]
