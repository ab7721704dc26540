"""The per-process Drake objects of the campaign, built once per process (each spawned worker
builds its own)."""

from __future__ import annotations

import gc

import numpy as np

from vfi_drake.constraints.scene_collision import SceneCollisionConstraintConfig
from vfi_drake.robot.model import joint_limits
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.robot.scene import build_context, build_scene_model, make_controller_plant
from vfi_drake.robot.station import MakePoppyStation
from vfi_drake.runs.campaign.params import TORQUE_TIME_STEP_S


class World:
    """The base scenarios, a controller plant for sampling and the referee, and a SceneGraph
    model of the scene (``scene_model``) to reject colliding starts."""

    def __init__(self) -> None:
        self.base = {"velocity": load_scenario("cup_on_table"), "torque": load_scenario("cup_on_table_torque")}
        base = self.base["velocity"]
        self.plant = make_controller_plant(base)
        self.ctx = self.plant.CreateDefaultContext()
        self.lo, self.hi = joint_limits(self.plant, base.controlled_joints)
        self.scene_model = build_scene_model(base)

        self.rigid_pairs = self._rigid_pairs(base.controlled_joints)
        # The stations' plant and SceneGraph prototypes of the episodes' scene (the base scene;
        # torque episodes step at TORQUE_TIME_STEP_S): every episode's station clones them.
        MakePoppyStation(base)
        MakePoppyStation(self.base["torque"].replace(time_step=TORQUE_TIME_STEP_S))

    def _rigid_pairs(self, controlled_joints: list[str]) -> list[list[str]]:
        """Body pairs whose relative pose no controlled joint changes (e.g. the chest and the held
        right arm): their distance is constant, so their rows would be ``0·u ≤ η D̃`` — dropped
        from the controller's scene rows."""
        plant = self.plant
        parent = list(range(plant.num_bodies()))

        def find(i: int) -> int:
            while parent[i] != i:
                i = parent[i]
            return i

        for ji in plant.GetJointIndices():
            j = plant.get_joint(ji)
            if j.name() not in controlled_joints:
                parent[find(int(j.parent_body().index()))] = find(int(j.child_body().index()))
        oracle = SceneCollisionConstraintConfig(tunnelling_check="off").build(plant, build_context(self.base["velocity"]))
        index = {plant.get_body(i).name(): int(i) for i in (plant.GetBodyByName(a).index() for p in oracle.body_pairs
                                                             for a in p)}
        return sorted([a, b] for a, b in set(oracle.body_pairs) if find(index[a]) == find(index[b]))

    def collides(self, q: np.ndarray) -> bool:
        self.scene_model.set_positions(q)
        return bool(self.scene_model.query_object().HasCollisions())

    def frame_point(self, q: np.ndarray, frame: str, p=(0.0, 0.0, 0.0)) -> np.ndarray:
        self.plant.SetPositions(self.ctx, q)
        X = self.plant.GetFrameByName(frame).CalcPoseInWorld(self.ctx) if frame != "world" else None
        return np.asarray(p, float) if X is None else X.multiply(np.asarray(p, float))


_WORLD: World | None = None


def get_world() -> World:
    """This process's :class:`World`, built on first use."""
    global _WORLD
    if _WORLD is None:
        _WORLD = World()
        # The world and the scene prototypes live as long as the process: out of the cyclic
        # garbage collector's scans (a full collection over them took ~0.3 s in a worker's first
        # episode), as the gc module's documentation suggests for long-lived objects.
        gc.collect()
        gc.freeze()
    return _WORLD


__all__ = ["World", "get_world"]
