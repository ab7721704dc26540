"""One meaning of ``d_safe``: it shrinks the admissible region for keep-in and keep-out alike
(a keep-in plane keeps ``nᵀ(p − o) ≤ −d_safe``); per-joint margins of ``joint_limits``."""

from __future__ import annotations

import numpy as np
import pytest

from scenes import HAND_START, hand_target, plane, scenario
from vfi_drake.constraints.joint_limits import JointLimitsConstraintConfig
from vfi_drake.core.config import ConfigError, from_dict
from vfi_drake.robot.model import joint_limits
from vfi_drake.robot.scene import build_context, make_controller_plant
from vfi_drake.runs.closed_loop import simulate
from vfi_drake.runs.referee import referee_log


def hand_height(log) -> np.ndarray:
    plant = make_controller_plant(log.scenario)
    ctx = plant.CreateDefaultContext()
    z = []
    for q in log.q:
        plant.SetPositions(ctx, q)
        z.append(plant.GetFrameByName("l_hand").CalcPoseInWorld(ctx).translation()[2])
    return np.array(z)


@pytest.mark.parametrize("side", ["keep_in", "keep_out"])
def test_d_safe_shrinks_the_admissible_region_of_a_plane(side):
    """A ceiling 3 cm above the hand, which is sent 12 cm up: kept in, the hand stops d_safe =
    2 cm *below* the plane (it used to end 2 cm above it); the same plane kept out from below
    (normal down) stops it at the same place."""
    ceiling = HAND_START[2] + 0.03
    normal = (0, 0, 1) if side == "keep_in" else (0, 0, -1)
    s = scenario(constraints=[plane("ceiling", normal, (0, 0, ceiling), 0.02, side=side),
                              {"kind": "joint_limits", "name": "joint_limits"}],
                 task=hand_target((HAND_START[0], HAND_START[1], HAND_START[2] + 0.12)), duration=4.0)
    log = simulate(s)
    z = hand_height(log)
    verdict = referee_log(log)
    assert verdict.respected
    assert z.max() <= ceiling - 0.02 + 1e-4
    assert z[-1] == pytest.approx(ceiling - 0.02, abs=2e-3)  # pressed against the shrunk boundary
    assert verdict.worst["ceiling"] == pytest.approx(ceiling - 0.02 - z.max(), abs=1e-9)


def test_keep_in_plane_rows_and_margin_say_the_same():
    s = scenario(constraints=[plane("ceiling", (0, 0, 1), (0, 0, 0.30), 0.02, side="keep_in")])
    plant = make_controller_plant(s)
    (c,) = [cfg.build(plant, build_context(s)) for cfg in s.controller.constraints if cfg.name == "ceiling"]
    spec = c.row_spec()
    assert spec.D_safe[0] == spec.limit[0] == -0.02 and spec.keep_in[0]
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, s.initial_q())
    z = plant.GetFrameByName("l_hand").CalcPoseInWorld(ctx).translation()[2]
    assert c.margin(plant, ctx)[0] == pytest.approx(-(z - 0.30) - 0.02, abs=1e-12)


def test_joint_limits_take_a_margin_per_joint():
    s = scenario(constraints=[])
    plant = make_controller_plant(s)
    cfg = from_dict(JointLimitsConstraintConfig, {"name": "limits", "margin": 0.01, "margins": {"l_elbow_y": 0.1, "abs_y": 0.0}})
    c = cfg.build(plant, build_context(s))
    names = list(s.controlled_joints)
    lo, hi = joint_limits(plant, names)
    expected = np.array([0.1 if n == "l_elbow_y" else 0.0 if n == "abs_y" else 0.01 for n in names])
    np.testing.assert_allclose(c.phi_safe, (hi - lo) / 2 - expected, atol=1e-15)
    ctx = plant.CreateDefaultContext()
    q = s.initial_q()
    plant.SetPositions(ctx, q)
    idx = [plant.GetJointByName(n).position_start() for n in names]
    np.testing.assert_allclose(c.margin(plant, ctx), np.minimum(q[idx] - lo - expected, hi - expected - q[idx]), atol=1e-15)
    with pytest.raises(ConfigError, match=r"limits\.margins: joint 'r_elbow_y' is not one of this constraint's joints"):
        from_dict(JointLimitsConstraintConfig, {"name": "limits", "margins": {"r_elbow_y": 0.1}}).build(plant, build_context(s))
    with pytest.raises(ConfigError, match=r"limits\.margins\.l_elbow_y = 5.0: leaves joint 'l_elbow_y' a half-range"):
        from_dict(JointLimitsConstraintConfig, {"name": "limits", "margins": {"l_elbow_y": 5.0}}).build(plant, build_context(s))
    with pytest.raises(ConfigError, match=r"jl\.margins\.abs_y = -0.1: must be >= 0"):
        from_dict(JointLimitsConstraintConfig, {"margins": {"abs_y": -0.1}}, "jl")
