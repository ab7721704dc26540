"""The task kinds' example scenario, diagrams/carry_cup_level.yaml (and its torque variant): the
cup carried level to a point, the right hand held relative to it, the torso's posture last, every
collision pair protected — scored by the referee at both levels, at shortened durations."""

from __future__ import annotations

import numpy as np
import pytest

from vfi_drake.control.tasks.pose import PoseTaskConfig
from vfi_drake.control.tasks.posture import PostureTaskConfig
from vfi_drake.control.tasks.priorities import PrioritiesTaskConfig
from vfi_drake.control.tasks.relative_pose import RelativePoseTaskConfig
from vfi_drake.robot.model import POPPY_JOINTS
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.robot.scene import make_controller_plant
from vfi_drake.runs.closed_loop import simulate
from vfi_drake.runs.referee import referee_log


def cup_and_hand(scenario, log):
    """Per logged step: the cup base's distance to its target, the cup's tilt (rad) and the right
    hand's distance to its place relative to the cup."""
    cup_task, hand_task, _ = scenario.controller.task.levels
    plant = make_controller_plant(scenario)
    ctx = plant.CreateDefaultContext()
    W, cup, hand = plant.world_frame(), plant.GetFrameByName("l_cup"), plant.GetFrameByName("r_hand")
    base, tilt, rel = [], [], []
    for q in log.q:
        plant.SetPositions(ctx, q)
        X = plant.CalcRelativeTransform(ctx, W, cup)
        base.append(np.linalg.norm(X @ np.asarray(cup_task.p) - cup_task.xyz))
        tilt.append(np.arccos(np.clip(X.rotation().matrix()[2, 2], -1.0, 1.0)))
        rel.append(np.linalg.norm(plant.CalcRelativeTransform(ctx, cup, hand).translation() - hand_task.xyz))
    return np.array(base), np.array(tilt), np.array(rel)


def test_the_scenario_uses_the_new_kinds_on_every_joint():
    for name in ("carry_cup_level", "carry_cup_level_torque"):
        s = load_scenario(name)
        assert sorted(s.controlled_joints) == sorted(POPPY_JOINTS)
        task = s.controller.task
        assert isinstance(task, PrioritiesTaskConfig)
        assert [type(level) for level in task.levels] == [PoseTaskConfig, RelativePoseTaskConfig, PostureTaskConfig]
        assert task.levels[0].orientation_weights == (1.0, 1.0, 0.0)
        kinds = {c.kind for c in s.controller.constraints}
        assert {"scene_collision", "joint_limits", "cone"} <= kinds
        assert s.collision_protection is None and s.table is not None and s.cup is not None
    assert load_scenario("carry_cup_level_torque").mode == "torque"


@pytest.mark.parametrize("name, duration, base_tol, rel_fraction", [
    ("carry_cup_level", 4.0, 0.005, 0.1),
    ("carry_cup_level_torque", 2.0, 0.015, 0.3),
])
def test_carry_cup_level_respects_every_constraint(name, duration, base_tol, rel_fraction):
    scenario = load_scenario(name).replace(duration=duration)
    log = simulate(scenario)
    verdict = referee_log(log)
    assert verdict.penetration_steps == 0
    assert verdict.violated == [] and verdict.moving_violated == []
    assert verdict.respected
    assert not log.fallback.any()
    base, tilt, rel = cup_and_hand(scenario, log)
    # The cup stays level (its task, not only the 0.1 rad cone) and reaches its point; the right
    # hand comes up from the hip to its place beside the cup.
    assert tilt.max() < 0.01
    assert base[-1] < base_tol < base[0]
    assert rel[-1] < rel_fraction * rel[0]
